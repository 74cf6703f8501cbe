//! A run or sweep directory handed back to kairos (`kairos plot DIR`, `kairos plot --compare`,
//! `kairos merge`) is input too: a file of it that is not a regular file (a FIFO would block
//! the read, a device such as `/dev/zero` never ends), a malformed CSV or values near the end
//! of f64's range must end in a clear error or a drawn plot, never a hang or an abort.
//! Each command runs under the time limit of `tests/guard.rs`, so a command that blocks fails
//! the test instead of stalling the suite.

use crate::guard::kairos_bounded;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// `kairos` in the repository's root, under [`crate::guard`]'s time and memory limits (a
/// command that blocks is killed, and the test sees no exit code).
fn kairos() -> assert_cmd::Command {
    kairos_bounded(Path::new(env!("CARGO_MANIFEST_DIR")))
}

/// Runs `kairos CMD --quiet --out OUT --set simulation.duration=DURATION` and asserts success.
fn kairos_ok(cmd: &[&str], out: &Path, duration: &str) {
    let mut c = kairos();
    c.args(cmd)
        .args(["--quiet", "--out"])
        .arg(out)
        .args(["--set", &format!("simulation.duration=\"{duration}\"")]);
    let o = c.output().unwrap();
    assert!(o.status.success(), "{cmd:?}: {}", stderr(&o));
}

/// `scenarios/dc_servo_pid.toml` for 0.2 s into `dir/<sub>`.
fn run_into(dir: &Path, sub: &str) -> PathBuf {
    let out = dir.join(sub);
    kairos_ok(&["run", "scenarios/dc_servo_pid.toml"], &out, "0.2 s");
    out
}

/// A new directory `to` with a copy of every regular file of `from`.
fn copy_files(from: &Path, to: &Path) {
    std::fs::create_dir(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_file() {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

fn plot(dir: &Path) -> Output {
    let mut c = kairos();
    c.arg("plot").arg(dir);
    c.output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[cfg(unix)]
fn mkfifo(p: &Path) {
    let s = Command::new("mkfifo").arg(p).status().unwrap();
    assert!(s.success(), "mkfifo {}", p.display());
}

/// Every file `kairos plot` reads of a control run, replaced by a FIFO, by a link to
/// `/dev/zero` and by a directory: exit 2 naming the file, nothing read.
#[cfg(unix)]
#[test]
fn plot_refuses_a_fifo_a_device_or_a_directory_in_place_of_a_file() {
    let t = tempfile::tempdir().unwrap();
    let base = run_into(t.path(), "base");
    let mut case = 0;
    for name in ["trace.csv", "summary.json", "samples.csv"] {
        for how in ["fifo", "dev_zero", "directory"] {
            case += 1;
            let dir = t.path().join(format!("case{case}"));
            copy_files(&base, &dir);
            let p = dir.join(name);
            std::fs::remove_file(&p).unwrap();
            match how {
                "fifo" => mkfifo(&p),
                "dev_zero" => std::os::unix::fs::symlink("/dev/zero", &p).unwrap(),
                _ => std::fs::create_dir(&p).unwrap(),
            }
            let o = plot(&dir);
            let err = stderr(&o);
            assert_eq!(o.status.code(), Some(2), "{name} as {how}: {err}");
            assert!(
                err.contains(&format!("{name}: not a regular file")),
                "{name} as {how}: {err}"
            );
        }
    }
}

/// `kairos merge` of a sweep directory whose `sweep.json` or `scenario.resolved.toml` is a
/// FIFO: exit 2, "not a sweep directory", naming the file; nothing written.
#[cfg(unix)]
#[test]
fn merge_refuses_a_fifo_in_an_input_directory() {
    let t = tempfile::tempdir().unwrap();
    let sweep = t.path().join("sweep");
    kairos_ok(
        &["sweep", "scenarios/dc_servo_pid.toml", "--runs", "2"],
        &sweep,
        "0.1 s",
    );
    for name in ["sweep.json", "scenario.resolved.toml"] {
        let dir = t.path().join(format!("in_{name}"));
        copy_files(&sweep, &dir);
        std::fs::remove_file(dir.join(name)).unwrap();
        mkfifo(&dir.join(name));
        let out = t.path().join(format!("merged_{name}"));
        let mut c = kairos();
        c.arg("merge").arg(&dir).arg("--out").arg(&out);
        let o = c.output().unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains("not a sweep directory"), "{name}: {err}");
        assert!(
            err.contains(&format!("{name}: not a regular file")),
            "{err}"
        );
        assert!(!out.exists(), "{name}: the merge wrote {}", out.display());
    }
}

/// A malformed `trace.csv` (a short row; bytes that are not UTF-8) is exit 2 naming the file
/// and where in it.
#[test]
fn plot_of_a_malformed_trace_is_exit_2_at_the_file() {
    let t = tempfile::tempdir().unwrap();
    let dir = run_into(t.path(), "run");
    let trace = dir.join("trace.csv");
    let text = std::fs::read_to_string(&trace).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines[3] = "0.002,1";
    std::fs::write(&trace, lines.join("\n")).unwrap();
    let o = plot(&dir);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("trace.csv") && err.contains("line: 4"),
        "{err}"
    );
    std::fs::write(&trace, [0xff, 0xfe, b',', b'a', b'\n']).unwrap();
    let o = plot(&dir);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("trace.csv") && err.contains("UTF-8"), "{err}");
}

/// Values of ±1e308 in one column of `trace.csv`: the axis span would overflow to infinity,
/// on which the plotting library's tick search never ends; the plots are drawn.
#[test]
fn plot_of_values_near_the_end_of_f64s_range_is_drawn() {
    let t = tempfile::tempdir().unwrap();
    let dir = run_into(t.path(), "run");
    let trace = dir.join("trace.csv");
    let text = std::fs::read_to_string(&trace).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = header
        .iter()
        .position(|h| *h == "servo.y1")
        .expect("servo.y1 column");
    let mut out = String::new();
    for (i, line) in text.lines().enumerate() {
        let mut cells: Vec<String> = line.split(',').map(str::to_string).collect();
        if i == 5 {
            cells[col] = "1e308".into();
        } else if i == 6 {
            cells[col] = "-1e308".into();
        }
        out.push_str(&cells.join(","));
        out.push('\n');
    }
    std::fs::write(&trace, out).unwrap();
    let svg = dir.join("loop_servo_outputs.svg");
    std::fs::remove_file(&svg).unwrap();
    let o = plot(&dir);
    assert!(o.status.success(), "{}", stderr(&o));
    let drawn = std::fs::read_to_string(&svg).unwrap();
    assert!(drawn.contains("<svg"), "{}", svg.display());
}

/// `kairos sweep --out DIR` over a directory whose `sweep.json` is a FIFO: exit 2, the
/// directory refused as holding a file kairos did not write, nothing run.
#[cfg(unix)]
#[test]
fn sweep_refuses_an_output_directory_whose_sweep_json_is_a_fifo() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("sweep");
    std::fs::create_dir(&dir).unwrap();
    mkfifo(&dir.join("sweep.json"));
    let mut c = kairos();
    c.args([
        "sweep",
        "scenarios/dc_servo_pid.toml",
        "--runs",
        "2",
        "--quiet",
        "--out",
    ])
    .arg(&dir)
    .args(["--set", "simulation.duration=\"0.1 s\""]);
    let o = c.output().unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("it holds sweep.json"), "{err}");
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["sweep.json"], "nothing else written");
}

/// A `frames.pcap` whose transmitter address names node 4 294 967 295 (every occurrence of
/// one station's address rewritten): the channel timeline leaves that node's frames out
/// instead of drawing a row for every node id below it, which took more memory than the
/// guard allows.
#[test]
fn plot_of_a_pcap_naming_an_impossible_node_is_drawn() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("run");
    kairos_ok(
        &["run", "scenarios/wifi_disturbance_timing.toml"],
        &dir,
        "0.3 s",
    );
    let pcap = dir.join("frames.pcap");
    let bytes = std::fs::read(&pcap).unwrap();
    let (from, to) = ([2u8, 0, 0, 0, 0, 1], [2u8, 0, 0xff, 0xff, 0xff, 0xff]);
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    let mut n = 0;
    while i < bytes.len() {
        if bytes[i..].starts_with(&from) {
            out.extend_from_slice(&to);
            i += from.len();
            n += 1;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    assert!(n > 0, "node 1's address is in the pcap");
    std::fs::write(&pcap, out).unwrap();
    let o = plot(&dir);
    assert!(o.status.success(), "{:?}: {}", o.status, stderr(&o));
    let svg = std::fs::read_to_string(dir.join("channel_timeline.svg")).unwrap();
    assert!(svg.contains("<svg"));
}
