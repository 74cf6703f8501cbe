"""Python controllers for `kind = "control"` loops (`docs/python.md`, "Python controllers"):
the same runs as the built-in laws they are written after, called at the same instants, and
clear errors for every misuse."""

import math
import re
import subprocess
import sys

import numpy as np
import pytest

import kairos
from test_kairos import ROOT, SCEN

PERIOD_NS = 6_000_000  # dc_servo_pid: sampler period
COMPUTE_NS = 2_000_000  # dc_servo_pid: the controller task's `compute` segment


def pythonised(name, loops=None):
    """The bundled scenario `name` with the controller table of each loop in `loops` (all when
    None) replaced by `kind = "python"`, as a Scenario read next to the bundled files; and its
    text."""
    lines = (SCEN / f"{name}.toml").read_text().splitlines()
    out, skipping, loop = [], False, -1
    for line in lines:
        if line == "[[loops]]":
            loop += 1
        if skipping and line.startswith("["):
            skipping = False
        if not skipping:
            out.append(line)
        if line == "[loops.controller]" and (loops is None or loop in loops):
            out.append('kind = "python"')
            skipping = True
    text = "\n".join(out) + "\n"
    return kairos.Scenario.from_toml(text, base_dir=SCEN), text


def listing_8_1(K, Ti, Td, N, b, h):
    """Åström & Wittenmark, Computer-Controlled Systems, listing 8.1 (no limits, no tracking),
    with y_old starting at the first measurement (docs/control-loops.md, kind = "pid")."""
    ad = Td / (Td + N * h)
    bd = K * Td * N / (Td + N * h)
    bi = K * h / Ti

    def pid(t, y, r, state):
        y, r = float(y[0]), float(r[0])
        I, D, y_old = state.get("I", 0.0), state.get("D", 0.0), state.get("y_old", y)
        P = K * (b * r - y)
        D = ad * D + bd * (y_old - y)
        v = P + I + D
        u = v
        I = I + bi * (r - y)
        state.update(I=I, D=D, y_old=y, calls=state.get("calls", 0) + 1)
        return u

    return pid


def servo_pid():
    # The parameters of scenarios/dc_servo_pid.toml, read from the resolved scenario.
    c = kairos.check(SCEN / "dc_servo_pid.toml")["loops"][0]["controller"]
    secs = lambda d: float(d.split()[0]) * {"s": 1.0, "ms": 1e-3}[d.split()[1]]
    return listing_8_1(c["k"], secs(c["ti"]), secs(c["td"]), c["n"], c["b"], PERIOD_NS / 1e9)


def rel_close(a, b, rel=1e-12):
    return abs(a - b) <= rel * max(abs(a), abs(b), 1e-300)


def assert_same_loops(got, want):
    assert len(got["loops"]) == len(want["loops"])
    for g, w in zip(got["loops"], want["loops"]):
        for k in ("samples_sent", "samples_received", "controls_sent", "controls_applied"):
            assert g[k] == w[k], (g["name"], k)
        assert rel_close(g["cost"]["integral"], w["cost"]["integral"]), (g["cost"], w["cost"])
        assert rel_close(g["cost"]["mean"], w["cost"]["mean"])
        for go, wo in zip(g["outputs"], w["outputs"]):
            assert rel_close(go["iae"], wo["iae"]) and rel_close(go["ise"], wo["ise"]), (go, wo)


def assert_same_trace(got, want):
    t, w = got.table("trace"), want.table("trace")
    assert list(t) == list(w)
    for name in w:
        scale = max(1.0, float(np.max(np.abs(w[name]))))
        assert np.allclose(t[name], w[name], rtol=1e-12, atol=1e-12 * scale), name


def test_a_python_pid_after_listing_8_1_gives_the_pid_loop():
    want = kairos.run(SCEN / "dc_servo_pid.toml")
    scen, _ = pythonised("dc_servo_pid")
    holder = {}

    def fn(t, y, r, state):
        holder["state"] = state
        return pid(t, y, r, state)

    pid = servo_pid()
    got = kairos.run(scen, controllers={"servo": fn})
    assert_same_loops(got.summary, want.summary)
    assert_same_trace(got, want)
    assert holder["state"]["calls"] == got.summary["loops"][0]["samples_received"] > 300


def test_python_state_feedback_gives_the_periodic_and_event_triggered_loops():
    want = kairos.run(SCEN / "pendulum_etc.toml")
    scen, _ = pythonised("pendulum_etc")
    resolved = kairos.check(SCEN / "pendulum_etc.toml")["loops"]
    calls = {}

    def state_feedback(name, K):
        # u = -K y, summed in output order as kind = "state_feedback" does.
        def fn(t, y, r, state):
            calls[name] = calls.get(name, 0) + 1
            u = [0.0] * len(K)
            for i, row in enumerate(K):
                for j, k in enumerate(row):
                    u[i] -= k * float(y[j])
            return np.array(u)

        return fn

    fns = {lp["name"]: state_feedback(lp["name"], lp["controller"]["k"]) for lp in resolved}
    got = kairos.run(scen, controllers=fns)
    assert_same_loops(got.summary, want.summary)
    assert_same_trace(got, want)
    sent = {lp["name"]: lp["samples_received"] for lp in got.summary["loops"]}
    assert calls == sent
    # The event-triggered loop computes on far fewer samples than the periodic one.
    assert 3 * calls["etc"] < calls["periodic"]


def first_call_after(t_s):
    """The first computation instant of dc_servo_pid after t_s, in ns: k * period + compute."""
    k = 0
    while k * PERIOD_NS + COMPUTE_NS <= round(t_s * 1e9):
        k += 1
    return k * PERIOD_NS + COMPUTE_NS


def test_an_exception_in_the_controller_stops_the_run_at_the_time_of_that_call():
    scen, _ = pythonised("dc_servo_pid")
    seen = []

    def fn(t, y, r, state):
        seen.append(t)
        if t > 0.5:
            raise ValueError("too late for this loop")
        return 0.0

    with pytest.raises(kairos.SimulationError) as ei:
        kairos.run(scen, controllers={"servo": fn})
    msg = str(ei.value)
    assert "'servo'" in msg and "too late for this loop" in msg and "ValueError" in msg, msg
    m = re.search(r"t = (\d+)\.(\d{9}) s", msg)
    assert m, msg
    t_ns = int(m.group(1)) * 1_000_000_000 + int(m.group(2))
    assert t_ns == first_call_after(0.5) == 506_000_000
    assert seen[-1] == t_ns / 1e9
    assert isinstance(ei.value.__cause__, ValueError)
    assert str(ei.value.__cause__) == "too late for this loop"


def test_a_keyboard_interrupt_raised_in_the_controller_is_re_raised():
    scen, _ = pythonised("dc_servo_pid")

    def fn(t, y, r, state):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        kairos.run(scen, controllers={"servo": fn})


@pytest.mark.parametrize(
    "value, says",
    [
        ([1.0, 2.0], "returned 2 values; the plant has 1 input"),
        (np.zeros(3), "returned 3 values"),
        ((), "returned 0 values"),
        ("1.0", "not numeric"),
        (["x"], "not numeric"),
        (np.array(["1.0"]), "not numeric"),
        (None, "returned None"),
        (np.zeros((1, 1)), "shape [1, 1]"),
        (math.nan, "not finite: u1 = NaN"),
        ([math.inf], "not finite: u1 = inf"),
    ],
    ids=["list2", "array3", "empty", "str", "list_of_str", "str_array", "none", "2d", "nan", "inf"],
)
def test_a_bad_return_value_stops_the_run_with_the_loop_and_the_time(value, says):
    scen, _ = pythonised("dc_servo_pid")
    with pytest.raises(kairos.SimulationError) as ei:
        kairos.run(scen, controllers={"servo": lambda t, y, r, s: value})
    msg = str(ei.value)
    assert says in msg and "'servo'" in msg, msg
    # The first call: the first sample, computed for 2 ms.
    assert f"t = 0.{COMPUTE_NS:09d} s" in msg, msg


@pytest.mark.parametrize("value", [0.5, 1, np.float64(0.5), np.array(0.5), [0.5], (0.5,),
                                   np.array([0.5]), np.array([1], dtype=np.int64)],
                         ids=["float", "int", "np_float", "0d", "list", "tuple", "array", "int_array"])
def test_every_documented_form_of_u_is_accepted(value):
    scen, _ = pythonised("dc_servo_pid")
    r = kairos.run(scen, controllers={"servo": lambda t, y, r, s: value},
                   set={"simulation.duration": "0.1 s"})
    u = r.table("trace")["servo.u1"]
    assert u[0] == 0.0 and u[-1] == float(np.asarray(value).ravel()[0])


def test_a_python_loop_without_its_function_is_a_scenario_error_at_its_key():
    scen, text = pythonised("dc_servo_pid")
    line = text.splitlines().index('kind = "python"') + 1
    for controllers in (None, {}):
        with pytest.raises(kairos.ScenarioError) as ei:
            kairos.run(scen, controllers=controllers)
        e = ei.value
        assert e.key == "loops.0.controller.kind" and e.line == line, (e.key, e.line)
        assert 'controllers={"servo": fn}' in e.message
    # It is a valid scenario all the same.
    assert kairos.check(scen)["loops"][0]["controller"] == {"kind": "python"}


def test_controllers_naming_no_python_loop_and_non_callables_are_refused():
    scen, _ = pythonised("dc_servo_pid")
    fn = lambda t, y, r, s: 0.0
    with pytest.raises(ValueError, match="`sevro` names no loop"):
        kairos.run(scen, controllers={"servo": fn, "sevro": fn})
    with pytest.raises(ValueError, match='kind = "pid", not "python"'):
        kairos.run(SCEN / "dc_servo_pid.toml", controllers={"servo": fn})
    with pytest.raises(ValueError, match='kind = "oscillator"'):
        kairos.run(SCEN / "oscillator.toml", controllers={"servo": fn})
    with pytest.raises(TypeError, match=r"controllers\['servo'\] must be callable"):
        kairos.run(scen, controllers={"servo": 0.5})
    with pytest.raises(TypeError, match="dict"):
        kairos.run(scen, controllers=[("servo", fn)])


def test_the_state_dict_is_one_per_loop_and_kept_across_calls():
    scen, _ = pythonised("pendulum_etc")
    states = {}

    def counting(name):
        def fn(t, y, r, state):
            states.setdefault(name, []).append(id(state))
            state["calls"] = state.get("calls", 0) + 1
            state["last_t"] = t
            return [0.0]

        return fn

    got = kairos.run(scen, controllers={n: counting(n) for n in ("periodic", "etc")},
                     set={"simulation.duration": "0.5 s"})
    for lp in got.summary["loops"]:
        ids = states[lp["name"]]
        assert len(set(ids)) == 1
        assert len(ids) == lp["samples_received"] == lp["controls_sent"]
    assert states["periodic"][0] != states["etc"][0]


def test_a_sweep_of_a_python_loop_is_refused_at_its_key(tmp_path):
    _, text = pythonised("dc_servo_pid")
    path = tmp_path / "servo_python.toml"
    path.write_text(text)
    with pytest.raises(kairos.ScenarioError, match=r"loops\.0\.controller\.kind.*sweep"):
        kairos.sweep(path, runs=1)


def test_ctrl_c_interrupts_a_run_with_a_python_controller(tmp_path):
    # Each call sleeps 1 ms: 100 s at 6 ms per sample takes far longer than the 0.5 s before
    # SIGINT.
    code = (
        "import kairos, signal, threading, os, time, sys\n"
        f"sys.path.insert(0, {str(ROOT / 'python' / 'tests')!r})\n"
        "from test_controllers import pythonised\n"
        "scen, _ = pythonised('dc_servo_pid')\n"
        "def fn(t, y, r, state):\n"
        "    time.sleep(0.001)\n"
        "    return 0.0\n"
        "threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT)).start()\n"
        "t0 = time.time()\n"
        "try:\n"
        "    kairos.run(scen, controllers={'servo': fn},\n"
        "               set={'simulation.duration': '100 s', 'simulation.log_period': '1 s'})\n"
        "    print('finished')\n"
        "except KeyboardInterrupt:\n"
        "    print('interrupted after', round(time.time() - t0, 1))\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                       timeout=120)
    assert p.stdout.startswith("interrupted after"), p.stdout + p.stderr
    assert float(p.stdout.split()[-1]) < 30
    assert list(tmp_path.iterdir()) == []


def test_to_pandas_equals_the_table_column_by_column():
    r = kairos.run(SCEN / "dc_servo_pid.toml")
    for name in ("trace", "samples"):
        df, t = r.to_pandas(name), r.table(name)
        assert list(df.columns) == list(t)
        for c in t:
            col = df[c].to_numpy()
            if t[c].dtype.kind == "U":
                # pandas keeps text as its own string (or object) dtype: compare the values.
                assert [str(v) for v in col] == list(t[c]), c
            else:
                assert col.dtype == t[c].dtype, c
                assert np.array_equal(col, t[c], equal_nan=t[c].dtype.kind == "f"), c
    assert r.to_pandas("samples")["loop"].tolist() == ["servo"] * len(r.table("samples")["seq"])


def test_a_python_law_on_a_urdf_plant_gives_the_discrete_lti_loop():
    # scenarios/arm_pid_wifi.toml: the 4-DOF arm (a urdf plant: y = q, u = the joint torques)
    # under its discrete_lti PID; the same law written in Python gives the same run.
    want = kairos.run(SCEN / "arm_pid_wifi.toml")
    c = kairos.check(SCEN / "arm_pid_wifi.toml")["loops"][0]["controller"]
    A, B, C, D = (np.array(c[k], dtype=float) for k in ("a", "b", "c", "d"))
    text = (SCEN / "arm_pid_wifi.toml").read_text()
    start = text.index("[loops.controller]")
    end = text.index("[[loops.reference]]")
    text = text[:start] + '[loops.controller]\nkind = "python"\n\n' + text[end:]
    scen = kairos.Scenario.from_toml(text, base_dir=SCEN)

    def fn(t, y, r, state):
        x = state.get("x", np.zeros(A.shape[0]))
        e = np.asarray(r, dtype=float) - np.asarray(y, dtype=float)
        assert e.shape == (4,)
        u = C @ x + D @ e
        state["x"] = A @ x + B @ e
        return u

    got = kairos.run(scen, controllers={"arm": fn})
    # numpy sums the products in its own order: the controls differ by rounding, and the
    # integrator's adaptive steps (rtol 1e-8, the default) then differ, so the runs agree to
    # the integrator's tolerance, not bit for bit.
    g, w = got.summary["loops"][0], want.summary["loops"][0]
    for k in ("samples_sent", "samples_received", "controls_sent", "controls_applied"):
        assert g[k] == w[k], k
    assert rel_close(g["cost"]["integral"], w["cost"]["integral"], 1e-6), (g["cost"], w["cost"])
    for go, wo in zip(g["outputs"], w["outputs"]):
        assert rel_close(go["ise"], wo["ise"], 1e-6) and rel_close(go["iae"], wo["iae"], 1e-6)
    t, w = got.table("trace"), want.table("trace")
    assert list(t) == list(w)
    for name in w:
        scale = max(1.0, float(np.max(np.abs(w[name]))))
        assert np.allclose(t[name], w[name], rtol=1e-6, atol=1e-6 * scale), name
