//! End-to-end runs of bundled scenarios through the CLI, against closed forms.

use assert_cmd::Command;
use nalgebra::{DMatrix, Matrix2, Vector2};
use std::path::Path;

pub fn kairos() -> Command {
    Command::cargo_bin("kairos").expect("binary built")
}

/// Runs the bundled scenario `scenarios/<name>.toml` in process with `extra` TOML appended and
/// `sets` (`--set` overrides) applied; returns (summary, files by name).
pub fn run_bundled_with(
    name: &str,
    extra: &str,
    sets: &[&str],
) -> (
    serde_json::Value,
    std::collections::BTreeMap<String, Vec<u8>>,
) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios")
        .join(format!("{name}.toml"));
    let mut text = std::fs::read_to_string(&path).unwrap();
    text.push_str(extra);
    run_text(&path, text, sets)
}

/// Runs the scenario `text` (as if read from `path`) in process with `sets` applied and every
/// output file kept; returns (summary, files by name).
pub fn run_text(
    path: &Path,
    text: String,
    sets: &[&str],
) -> (
    serde_json::Value,
    std::collections::BTreeMap<String, Vec<u8>>,
) {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let l = kairos::scenario::load_str(path, text, &sets).unwrap_or_else(|e| panic!("{e}"));
    let r = kairos::experiment::run(
        &kairos::experiment::prepare(&l).unwrap_or_else(|e| panic!("{e}")),
        &kairos::experiment::RunOptions {
            outputs: true,
            ..Default::default()
        },
    )
    .unwrap_or_else(|e| panic!("{e}"));
    (r.summary, r.files.into_iter().collect())
}

/// Reads a trace.csv into (header, rows).
pub fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect())
        .collect();
    (header, rows)
}

/// exp(A) by scaling and squaring with a 20-term Taylor series (ample for ||A|| small).
fn expm(a: &DMatrix<f64>) -> DMatrix<f64> {
    let n = a.nrows();
    let norm = a.amax() * n as f64;
    let s = if norm > 0.5 {
        (norm / 0.5).log2().ceil() as i32
    } else {
        0
    };
    let a = a / 2f64.powi(s);
    let mut term = DMatrix::identity(n, n);
    let mut sum = DMatrix::identity(n, n);
    for k in 1..=20 {
        term = &term * &a / k as f64;
        sum += &term;
    }
    for _ in 0..s {
        sum = &sum * &sum;
    }
    sum
}

#[test]
fn oscillator_matches_the_zoh_discretisation_at_sampling_instants() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("osc");
    kairos()
        .args(["run", "scenarios/oscillator.toml", "--quiet", "--out"])
        .arg(&out)
        .assert()
        .success();
    let (header, rows) = read_csv(&out.join("trace.csv"));
    assert_eq!(header, ["t", "x_m", "v_m_per_s", "u_n"]);
    // Parameters of scenarios/oscillator.toml.
    let (m, c, k, gain, r, period) = (1.0, 0.4, 4.0, 3.0, 0.25, 0.1);
    // Continuous model x' = A x + B u; ZOH over T: [Phi Gamma; 0 I] = exp([A B; 0 0] T).
    let mut aug = DMatrix::zeros(3, 3);
    aug[(0, 1)] = 1.0;
    aug[(1, 0)] = -k / m;
    aug[(1, 1)] = -c / m;
    aug[(1, 2)] = 1.0 / m;
    let e = expm(&(aug * period));
    let phi = Matrix2::new(e[(0, 0)], e[(0, 1)], e[(1, 0)], e[(1, 1)]);
    let gamma = Vector2::new(e[(0, 2)], e[(1, 2)]);
    let mut x = Vector2::new(1.0, 0.0);
    let mut checked = 0;
    // log period 10 ms: every 10th row is a sampling instant k * 100 ms.
    for (i, row) in rows.iter().enumerate().step_by(10) {
        let t = row[0];
        assert!((t - (i / 10) as f64 * period).abs() < 1e-12);
        assert!(
            (row[1] - x[0]).abs() < 1e-8 && (row[2] - x[1]).abs() < 1e-8,
            "t = {t}: simulated ({}, {}) vs closed form ({}, {})",
            row[1],
            row[2],
            x[0],
            x[1]
        );
        let u = gain * (r - x[0]);
        x = phi * x + gamma * u;
        checked += 1;
    }
    assert_eq!(checked, 101);
}

#[test]
fn same_scenario_and_seed_give_byte_identical_output_directories() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["a", "b"] {
        kairos()
            .args([
                "run",
                "scenarios/oscillator.toml",
                "--quiet",
                "--no-plots",
                "--out",
            ])
            .arg(dir.path().join(name))
            .assert()
            .success();
    }
    let list = |d: &Path| {
        let mut v: Vec<_> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        v.sort();
        v
    };
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    assert_eq!(list(&a), list(&b));
    assert!(list(&a).len() >= 4);
    for f in list(&a) {
        assert_eq!(
            std::fs::read(a.join(&f)).unwrap(),
            std::fs::read(b.join(&f)).unwrap(),
            "{f:?} differs"
        );
    }
}

#[test]
fn an_existing_output_directory_is_kept_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("keep"), "x").unwrap();
    kairos()
        .args(["run", "scenarios/oscillator.toml", "--quiet", "--out"])
        .arg(&out)
        .assert()
        .code(2);
    assert!(out.join("keep").exists());
    // --force replaces only a directory kairos wrote: this one is refused, untouched.
    let force = |out: &Path| {
        kairos()
            .args([
                "run",
                "scenarios/oscillator.toml",
                "--quiet",
                "--no-plots",
                "--force",
                "--out",
            ])
            .arg(out)
            .assert()
    };
    force(&out).code(2);
    assert_eq!(std::fs::read_to_string(out.join("keep")).unwrap(), "x");
    // A kairos output is replaced.
    let run = dir.path().join("run");
    force(&run).success();
    std::fs::write(run.join("trace.csv"), "old").unwrap();
    force(&run).success();
    assert!(
        std::fs::read_to_string(run.join("trace.csv"))
            .unwrap()
            .starts_with("t,")
    );
}

#[test]
fn version_and_check() {
    kairos()
        .arg("--version")
        .assert()
        .success()
        .stdout(predicates::str::contains(env!("CARGO_PKG_VERSION")));
    kairos()
        .args(["check", "scenarios/oscillator.toml"])
        .assert()
        .success();
}

#[test]
fn free_swing_conserves_energy_and_names_its_columns() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("fs");
    kairos()
        .args([
            "run",
            "scenarios/pbasc_arm_freeswing.toml",
            "--quiet",
            "--no-plots",
            "--out",
        ])
        .arg(&out)
        .assert()
        .success();
    let (header, rows) = read_csv(&out.join("trace.csv"));
    assert_eq!(
        &header[..9],
        ["t", "q1", "q2", "q3", "q4", "qd1", "qd2", "qd3", "qd4"]
    );
    let e = header.iter().position(|h| h == "total_energy_j").unwrap();
    let e0 = rows[0][e];
    let drift = rows.iter().map(|r| (r[e] - e0).abs()).fold(0.0, f64::max) / e0.abs();
    assert!(drift < 1e-8, "relative energy drift {drift}");
    assert_eq!(rows.len(), 2001, "2 s at 1 ms, both ends included");
}

/// `kairos run` streams every `trace*.csv` and `frames.pcap` into the output directory during
/// the run (`RunOptions::stream_dir`); a library run returns every file in memory. The two
/// must agree byte for byte, manifest included, and the streamed run must leave nothing else
/// behind. One scenario of each kind that writes a trace.
#[test]
fn streamed_outputs_equal_the_in_memory_files() {
    let cases: [(&str, &[&str]); 4] = [
        ("pbasc_delay", &[]),
        (
            "multi_loop",
            &[
                "loops.count=3",
                "loops.traces=\"all\"",
                "simulation.duration=\"2 s\"",
            ],
        ),
        ("oscillator", &[]),
        ("pbasc_arm_freeswing", &[]),
    ];
    for (name, sets) in cases {
        let (_, files) = run_bundled_with(name, "", sets);
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("run");
        let mut cmd = kairos();
        cmd.arg("run")
            .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("scenarios/{name}.toml")))
            .arg("--out")
            .arg(&out)
            .args(["-q", "--no-plots"]);
        for s in sets {
            cmd.args(["--set", s]);
        }
        cmd.assert().success();
        // report.html is written by the CLI from the directory's files after them; a library
        // run returns none.
        let mut on_disk: Vec<String> = std::fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n != "report.html")
            .collect();
        on_disk.sort();
        let in_memory: Vec<String> = files.keys().cloned().collect();
        assert_eq!(on_disk, in_memory, "{name}: file sets differ");
        assert!(files.contains_key("trace.csv"), "{name}");
        if name.starts_with("pbasc_d") || name == "multi_loop" {
            assert!(files.contains_key("frames.pcap"), "{name}");
        }
        for (f, bytes) in &files {
            let disk = std::fs::read(out.join(f)).unwrap();
            assert!(
                disk == *bytes,
                "{name}: {f} differs ({} vs {} bytes)",
                disk.len(),
                bytes.len()
            );
        }
        // Nothing but the run directory was created next to it.
        assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 1, "{name}");
    }
}

/// A streamed file that cannot be written fails the run with the path in the message (no
/// panic, no half result).
#[test]
fn an_unwritable_stream_directory_fails_the_run_with_its_path() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/pbasc_nominal.toml");
    let l = kairos::scenario::load(&path, &[]).unwrap();
    let missing = tempfile::tempdir().unwrap().path().join("no/such/dir");
    let err = kairos::experiment::run(
        &kairos::experiment::prepare(&l).unwrap(),
        &kairos::experiment::RunOptions {
            outputs: true,
            stream_dir: Some(missing.clone()),
            ..Default::default()
        },
    )
    .expect_err("the run must fail");
    assert!(
        matches!(err, kairos::experiment::RunError::Output(_)),
        "{err:?}"
    );
    let msg = err.to_string();
    assert!(
        msg.contains("trace.csv") && msg.contains("no/such/dir"),
        "{msg}"
    );
}
