"""Cost of a Python controller per call (docs/performance.md, "Python controllers").

Times `scenarios/dc_servo_pid.toml` run from Python twice: with its Rust `kind = "pid"`
controller, and with the same PID (Åström & Wittenmark's listing 8.1) written in Python as a
`kind = "python"` controller (python/tests/test_controllers.py checks that the two runs are
the same). Each is the best of `--repeat` runs (timeit); the difference divided by the
number of controller calls (`samples_received`) is the cost of one Python call: the GIL taken,
y and r made into numpy arrays, the function run, u read back.

    python python/benches/bench_controller.py [--duration "20 s"] [--repeat 7]
"""

import argparse
import pathlib
import sys
import timeit

import kairos

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
from test_controllers import pythonised, servo_pid  # noqa: E402

SCEN = HERE.parents[1] / "scenarios"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", default="20 s", help="simulated time of each run")
    ap.add_argument("--repeat", type=int, default=7, help="runs of each; the best is kept")
    a = ap.parse_args()
    sets = {"simulation.duration": a.duration}
    scen, _ = pythonised("dc_servo_pid")

    def rust():
        return kairos.run(SCEN / "dc_servo_pid.toml", set=sets)

    def python():
        return kairos.run(scen, set=sets, controllers={"servo": servo_pid()})

    calls = python().summary["loops"][0]["samples_received"]
    assert calls == rust().summary["loops"][0]["samples_received"]
    t_rust = min(timeit.repeat(rust, number=1, repeat=a.repeat))
    t_py = min(timeit.repeat(python, number=1, repeat=a.repeat))
    print(f"dc_servo_pid, {a.duration}, {calls} controller calls, best of {a.repeat}")
    print(f"  rust pid:       {t_rust * 1e3:8.2f} ms")
    print(f"  python pid:     {t_py * 1e3:8.2f} ms")
    print(f"  per Python call: {(t_py - t_rust) / calls * 1e6:6.2f} us")


if __name__ == "__main__":
    main()
