"""The Python module against the CLI (`docs/python.md`): the same summary, the same tables,
the same directory byte for byte; located errors; no files unless asked."""

import hashlib
import json
import os
import pathlib
import re
import shutil
import subprocess

import numpy as np
import pytest

import kairos

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCEN = ROOT / "scenarios"


def kairos_bin():
    exe = ROOT / "target" / "release" / "kairos"
    if not exe.exists():
        subprocess.run(["cargo", "build", "--release", "-q"], cwd=ROOT, check=True)
    return str(exe)


def cli_run(tmp, scenario, *args):
    out = tmp / "cli"
    subprocess.run([kairos_bin(), "run", str(scenario), "--out", str(out), "--quiet", *args],
                   check=True)
    return out


def test_summary_equals_the_cli_summary_with_a_seed_and_an_override(tmp_path):
    sets = {"network.loss.post_mac": 0.1}
    r = kairos.run(SCEN / "pbasc_nominal.toml", seed=7, set=sets)
    out = cli_run(tmp_path, SCEN / "pbasc_nominal.toml", "--seed", "7", "--set",
                  "network.loss.post_mac=0.1", "--no-plots")
    assert r.summary == json.loads((out / "summary.json").read_text())
    assert r.summary["seed"] == 7
    assert r.summary["replies_lost"] + r.summary["samples_lost"] > 0


def test_trace_table_equals_the_csv_column_by_column(tmp_path):
    r = kairos.run(SCEN / "dc_servo_pid.toml")
    out = cli_run(tmp_path, SCEN / "dc_servo_pid.toml", "--no-plots")
    lines = (out / "trace.csv").read_text().splitlines()
    head = lines[0].split(",")
    t = r.table("trace")
    assert list(t) == head
    for j, name in enumerate(head):
        col = np.array([float(l.split(",")[j]) for l in lines[1:]])
        assert t[name].dtype == np.float64
        assert np.array_equal(t[name], col), name
    s = r.table("samples")
    assert s["loop"].dtype.kind == "U" and set(s["loop"]) == {"servo"}
    assert s["seq"].dtype == np.int64
    sched = r.table("schedule:servo.controller")
    assert len(sched[next(iter(sched))]) > 0


def digest(d):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.iterdir())}


def test_write_equals_the_cli_directory_byte_for_byte(tmp_path):
    # Both read the scenario from the same copy, so the manifest names the same file.
    scen = tmp_path / "wifi_disturbance_timing.toml"
    shutil.copy(SCEN / "wifi_disturbance_timing.toml", scen)
    r = kairos.run(scen)
    written = pathlib.Path(r.write(tmp_path / "py"))
    out = cli_run(tmp_path, scen)
    assert digest(written) == digest(out)
    assert any(n.endswith(".svg") for n in digest(out))
    # Nothing is replaced unless asked, and only a kairos directory with force.
    with pytest.raises(kairos.SimulationError, match="exists"):
        r.write(tmp_path / "py")
    r.write(tmp_path / "py", force=True)
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("my data")
    with pytest.raises(kairos.SimulationError):
        r.write(tmp_path / "mine", force=True)
    assert (tmp_path / "mine" / "notes.txt").read_text() == "my data"


def test_nothing_is_written_by_a_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    kairos.run(SCEN / "oscillator.toml")
    assert list(tmp_path.iterdir()) == []


def test_check_returns_the_resolved_scenario():
    d = kairos.check(SCEN / "dc_servo_pid.toml", set={"simulation.duration": "1 s"})
    assert d["simulation"]["kind"] == "control"
    assert d["simulation"]["duration"] == "1 s"
    assert d["loops"][0]["controller"]["kind"] == "pid"


def bad_files():
    return sorted((ROOT / "tests" / "bad_scenarios").glob("*.toml"))


@pytest.mark.parametrize("path", bad_files(), ids=lambda p: p.name)
def test_bad_scenarios_raise_scenario_error_at_the_line_and_key_they_declare(path):
    # Each file's first line: `# expect: line N, key K[, says "TEXT"]`.
    first = path.read_text().splitlines()[0]
    m = re.match(r'# expect: line (\d+), key ([^,\s]+)(?:, says "(.*)")?', first)
    assert m, first
    with pytest.raises(kairos.ScenarioError) as ei:
        kairos.check(path)
    e = ei.value
    assert e.line == int(m.group(1)), (e.line, str(e))
    assert e.key == m.group(2), (e.key, str(e))
    if m.group(3):
        assert m.group(3) in str(e)
    assert e.path.endswith(path.name) and e.message


def test_scenario_from_text_finds_its_files_next_to_base_dir():
    text = (SCEN / "pbasc_arm_freeswing.toml").read_text()
    r = kairos.run(kairos.Scenario.from_toml(text, base_dir=SCEN),
                   set={"simulation.duration": "0.2 s"})
    assert r.summary["kind"] == "plant"
    with pytest.raises(kairos.ScenarioError) as ei:
        kairos.run(kairos.Scenario.from_toml(text, base_dir="/nonexistent"))
    assert ei.value.key == "plant.urdf"


def test_a_bad_override_names_the_key():
    with pytest.raises(kairos.ScenarioError) as ei:
        kairos.run(SCEN / "oscillator.toml", set={"simulation.duration": "-1 s"})
    assert "duration" in str(ei.value)


@pytest.mark.parametrize("jobs", [1, 2])
def test_sweep_equals_the_cli_sweep_whatever_jobs(tmp_path, jobs):
    scen = SCEN / "sweep_oscillator_delay.toml"
    rows = kairos.sweep(scen, runs=3, jobs=jobs)
    subprocess.run([kairos_bin(), "sweep", str(scen), "--runs", "3", "--jobs", "1", "--quiet",
                    "--no-plots", "--out", str(tmp_path / "cli")], check=True)
    with open(tmp_path / "cli" / "aggregate.csv") as f:
        import csv

        cli = list(csv.DictReader(f))
    assert len(rows) == len(cli) > 0
    for a, b in zip(rows, cli):
        assert {k: ("" if v is None else str(v)) for k, v in a.items()}.keys() == b.keys()
        for k in b:
            if a[k] is None:
                assert b[k] == ""
            elif isinstance(a[k], float):
                assert a[k] == float(b[k]), (k, a[k], b[k])
            else:
                assert str(a[k]) == b[k], (k, a[k], b[k])
    assert rows.dir is None and rows.aggregate["points"]
    # No temporary directory is left behind.
    import glob
    import tempfile

    assert not glob.glob(os.path.join(tempfile.gettempdir(), f"kairos-py-sweep-{os.getpid()}-*"))


def test_ctrl_c_interrupts_a_long_run(tmp_path):
    # A 500 s PBASC run takes far longer than the 0.5 s before SIGINT.
    code = (
        "import kairos, signal, threading, os, time\n"
        "threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT)).start()\n"
        "t0 = time.time()\n"
        "try:\n"
        f"    kairos.run({str(SCEN / 'pbasc_nominal.toml')!r}, set={{'simulation.duration': '500 s'}})\n"
        "    print('finished')\n"
        "except KeyboardInterrupt:\n"
        "    print('interrupted after', round(time.time() - t0, 1))\n"
    )
    import sys

    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                       timeout=120)
    assert p.stdout.startswith("interrupted after"), p.stdout + p.stderr
    assert float(p.stdout.split()[-1]) < 30
    assert list(tmp_path.iterdir()) == []
