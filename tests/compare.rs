//! `kairos plot --compare`: overlays named by each run's description (else its directory
//! name), refusal of mixed kinds, and the output-directory rules (never into an input).

use crate::scenarios::kairos;
use std::path::{Path, PathBuf};

/// Runs `scenarios/<name>.toml` for 1 s into `dir/<sub>` with `sets`.
fn run(dir: &Path, name: &str, sub: &str, sets: &[&str]) -> PathBuf {
    let out = dir.join(sub);
    let mut c = kairos();
    c.args(["run", &format!("scenarios/{name}.toml"), "--quiet", "--out"])
        .arg(&out)
        .args(["--set", "simulation.duration=1 s"]);
    for s in sets {
        c.args(["--set", s]);
    }
    let o = c.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

fn compare(dirs: &[&Path], out: &Path, extra: &[&str]) -> std::process::Output {
    let mut c = kairos();
    c.args(["plot", "--compare"])
        .args(dirs)
        .arg("--out")
        .arg(out)
        .args(extra);
    c.output().unwrap()
}

/// Every file of `dir` with its bytes.
fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn pbasc_against_fsp_overlays_every_figure_with_each_runs_name() {
    let t = tempfile::tempdir().unwrap();
    let a = run(
        t.path(),
        "pbasc_nominal",
        "a",
        &["simulation.description=adaptive run"],
    );
    // No description: the legend falls back to the directory name.
    let b = run(
        t.path(),
        "fsp_nominal",
        "fixed_dir",
        &["simulation.description="],
    );
    let out = t.path().join("cmp");
    let o = compare(&[&a, &b], &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "compare_trajectory.svg",
        "compare_tracking_error.svg",
        "compare_sampling_intervals.svg",
        "compare_mac_delay_cdf.svg",
    ] {
        let svg = std::fs::read_to_string(out.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(
            svg.contains("adaptive run"),
            "{f}: no legend entry for run a"
        );
        assert!(svg.contains("fixed_dir"), "{f}: no legend entry for run b");
    }
    // Its manifest lists every figure, so --force can replace it; the inputs are unchanged.
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(m["generator"], "kairos");
    assert_eq!(m["files_sha256"].as_object().unwrap().len(), 4);
    let before = snapshot(&a);
    let o = compare(&[&a, &b], &out, &["--force", "--format", "png"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join("compare_trajectory.png").exists());
    assert!(
        !out.join("compare_trajectory.svg").exists(),
        "replaced whole"
    );
    assert_eq!(snapshot(&a), before);
}

#[test]
fn control_runs_overlay_each_loops_outputs() {
    let t = tempfile::tempdir().unwrap();
    let a = run(t.path(), "dc_servo_pid", "a", &[]);
    let b = run(
        t.path(),
        "dc_servo_pid",
        "b",
        &["simulation.description=second"],
    );
    let out = t.path().join("cmp");
    let o = compare(&[&a, &b], &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("summary.json")).unwrap()).unwrap();
    for l in s["loops"].as_array().unwrap() {
        let f = out.join(format!(
            "compare_loop_{}_outputs.svg",
            l["name"].as_str().unwrap()
        ));
        let svg = std::fs::read_to_string(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert!(svg.contains("second"));
    }
}

#[test]
fn runs_of_different_kinds_are_refused_naming_both() {
    let t = tempfile::tempdir().unwrap();
    let a = run(t.path(), "pbasc_ideal", "a", &[]);
    let b = run(t.path(), "wifi_saturation", "b", &[]);
    let out = t.path().join("cmp");
    let o = compare(&[&a, &b], &out, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("\"pbasc\"") && err.contains("\"network\""),
        "{err}"
    );
    assert!(!out.exists());
}

#[test]
fn the_output_may_not_be_an_input_nor_inside_one() {
    let t = tempfile::tempdir().unwrap();
    let a = run(t.path(), "pbasc_ideal", "a", &[]);
    let b = run(t.path(), "fsp_ideal", "b", &[]);
    let before = snapshot(&b);
    for (out, force) in [
        (b.clone(), true),
        (b.join("cmp"), false),
        (t.path().to_path_buf(), true),
    ] {
        let extra: &[&str] = if force { &["--force"] } else { &[] };
        let o = compare(&[&a, &b], &out, extra);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{}: {err}", out.display());
        assert!(err.contains("input directory of --compare"), "{err}");
    }
    assert_eq!(snapshot(&b), before);
    assert!(!b.join("cmp").exists());
}
