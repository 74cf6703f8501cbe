//! `kairos sweep` and `kairos merge` through the CLI: determinism for any --jobs and sharding,
//! resume after a kill and after a torn line, refusal of a changed sweep, failed runs, seeds
//! stable under grid growth, and the coverage of the 95% confidence intervals.

use assert_cmd::Command;
use std::path::{Path, PathBuf};

const DEMO: &str = "scenarios/sweep_oscillator_delay.toml";
const FILES: [&str; 5] = [
    "runs.jsonl",
    "aggregate.csv",
    "aggregate.json",
    "sweep.json",
    "manifest.json",
];

fn kairos() -> Command {
    Command::cargo_bin("kairos").expect("binary built")
}

/// A short (1 s) version of the demo over a 3 x 2 grid.
fn small_args(out: &Path) -> Vec<String> {
    [
        "sweep",
        DEMO,
        "--quiet",
        "--no-plots",
        "--set",
        "simulation.duration=\"1 s\"",
        "--grid",
        "network.delay.max=5 ms,20 ms,40 ms",
        "--grid",
        "controller.gain_n_per_m=1.0,3.0",
        "--runs",
        "7",
        "--out",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([out.display().to_string()])
    .collect()
}

fn read(dir: &Path, name: &str) -> Vec<u8> {
    std::fs::read(dir.join(name)).unwrap_or_else(|e| panic!("{}/{name}: {e}", dir.display()))
}

fn assert_same_files(a: &Path, b: &Path) {
    for f in FILES {
        assert!(
            read(a, f) == read(b, f),
            "{f} differs between {a:?} and {b:?}"
        );
    }
}

fn rows(dir: &Path) -> Vec<serde_json::Value> {
    String::from_utf8(read(dir, "runs.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn jobs_1_and_jobs_2_write_identical_files_in_canonical_order() {
    let t = tempfile::tempdir().unwrap();
    let (a, b) = (t.path().join("j1"), t.path().join("j2"));
    kairos()
        .args(small_args(&a))
        .args(["--jobs", "1"])
        .assert()
        .success();
    kairos()
        .args(small_args(&b))
        .args(["--jobs", "2"])
        .assert()
        .success();
    assert_same_files(&a, &b);
    let r = rows(&a);
    assert_eq!(r.len(), 3 * 2 * 7);
    for (i, row) in r.iter().enumerate() {
        assert_eq!(row["point"], (i / 7) as u64);
        assert_eq!(row["replication"], (i % 7) as u64);
        assert_eq!(row["status"], "ok");
    }
    // Keys sorted, last key fastest: point 1 is (gain 1.0, max 20 ms).
    assert_eq!(r[7]["grid"]["controller.gain_n_per_m"], 1.0);
    assert_eq!(r[7]["grid"]["network.delay.max"], "20 ms");
    // Every aggregate row is computed from 7 runs.
    let agg: serde_json::Value = serde_json::from_slice(&read(&a, "aggregate.json")).unwrap();
    assert_eq!(agg["points"].as_array().unwrap().len(), 6);
    assert_eq!(agg["points"][0]["metrics"]["x_final_m"]["count"], 7);
}

#[test]
fn three_shards_merged_equal_the_unsharded_sweep_byte_for_byte() {
    let t = tempfile::tempdir().unwrap();
    let whole = t.path().join("whole");
    kairos().args(small_args(&whole)).assert().success();
    let shard = |i: u64| t.path().join(format!("shard{i}"));
    kairos()
        .args(small_args(&shard(0)))
        .args(["--shard", "0/3"])
        .assert()
        .success();
    kairos()
        .args(small_args(&shard(1)))
        .args(["--shard", "1/3", "--jobs", "2"])
        .assert()
        .success();
    // Shard 2 from a Slurm job array's variables (array 1-3: task id 3 is shard 2).
    kairos()
        .args(small_args(&shard(2)))
        .env("SLURM_ARRAY_TASK_ID", "3")
        .env("SLURM_ARRAY_TASK_COUNT", "3")
        .env("SLURM_ARRAY_TASK_MIN", "1")
        .assert()
        .success();
    let n: usize = (0..3).map(|i| rows(&shard(i)).len()).sum();
    assert_eq!(n, 42);
    assert!(!shard(0).join("aggregate.csv").exists());
    // A missing shard is refused, nothing is written.
    let partial = t.path().join("partial");
    kairos()
        .args(["merge", "--quiet", "--no-plots", "--out"])
        .arg(&partial)
        .arg(shard(0))
        .arg(shard(1))
        .assert()
        .code(2);
    assert!(!partial.exists());
    let merged = t.path().join("merged");
    kairos()
        .args(["merge", "--quiet", "--no-plots", "--out"])
        .arg(&merged)
        .args([shard(2), shard(0), shard(1)])
        .assert()
        .success();
    assert_same_files(&whole, &merged);
    assert!(read(&whole, "scenario.resolved.toml") == read(&merged, "scenario.resolved.toml"));
}

/// 400 runs of the 10 s demo one at a time (a few ms each), killed after 20 rows.
fn long_cmd(out: &Path) -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_kairos"));
    c.args([
        "sweep",
        DEMO,
        "--quiet",
        "--no-plots",
        "--jobs",
        "1",
        "--runs",
        "80",
        "--out",
    ])
    .arg(out);
    c
}

fn line_count(p: &Path) -> usize {
    std::fs::read(p)
        .map(|b| b.iter().filter(|&&c| c == b'\n').count())
        .unwrap_or(0)
}

#[test]
fn a_killed_sweep_resumes_to_the_uninterrupted_result() {
    let t = tempfile::tempdir().unwrap();
    let reference = t.path().join("reference");
    assert!(long_cmd(&reference).status().unwrap().success());
    let total = line_count(&reference.join("runs.jsonl"));
    assert_eq!(total, 5 * 80);

    let out = t.path().join("killed");
    let mut child = long_cmd(&out).spawn().unwrap();
    let runs = out.join("runs.jsonl");
    let t0 = std::time::Instant::now();
    while line_count(&runs) < 20 {
        assert!(t0.elapsed().as_secs() < 60, "the sweep did not start");
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    assert!(
        child.try_wait().unwrap().is_none(),
        "the sweep finished before it could be killed"
    );
    child.kill().unwrap();
    child.wait().unwrap();
    let done = line_count(&runs);
    assert!(done < total, "killed after {done} of {total} runs");
    assert!(!out.join("manifest.json").exists());
    assert!(!out.join("aggregate.csv").exists());

    let rerun = long_cmd(&out).output().unwrap();
    assert!(rerun.status.success());
    assert_same_files(&reference, &out);
}

#[test]
fn a_torn_last_line_is_detected_and_redone() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("s");
    kairos().args(small_args(&out)).assert().success();
    let full = read(&out, "runs.jsonl");
    let agg = read(&out, "aggregate.csv");
    // Cut the file in the middle of its fifth-last line, as a crash during a write would.
    let ends: Vec<usize> = full
        .iter()
        .enumerate()
        .filter(|(_, c)| **c == b'\n')
        .map(|(i, _)| i)
        .collect();
    let cut = (ends[ends.len() - 6] + ends[ends.len() - 5]) / 2;
    std::fs::write(out.join("runs.jsonl"), &full[..cut]).unwrap();
    std::fs::remove_file(out.join("manifest.json")).unwrap();
    let o = kairos()
        .args(small_args(&out))
        .args(["--jobs", "2"])
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(read(&out, "runs.jsonl") == full);
    assert!(read(&out, "aggregate.csv") == agg);
    // Without --quiet the summary says how much was redone: 5 runs (4 whole lines + the torn one).
    std::fs::write(out.join("runs.jsonl"), &full[..cut]).unwrap();
    let args: Vec<String> = small_args(&out)
        .into_iter()
        .filter(|a| a != "--quiet")
        .collect();
    let o = kairos().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("5 run now, 37 already done"), "{err}");
}

#[test]
fn a_different_sweep_or_a_foreign_directory_is_refused_and_a_complete_one_is_kept() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("s");
    kairos().args(small_args(&out)).assert().success();
    let before = read(&out, "runs.jsonl");
    // Same command again: nothing to run, same bytes.
    kairos().args(small_args(&out)).assert().success();
    assert!(read(&out, "runs.jsonl") == before);
    // Another scenario value: refused with exit 2, nothing touched.
    let o = kairos()
        .args(small_args(&out))
        .args(["--set", "plant.mass_kg=2.0"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("different sweep"));
    assert!(read(&out, "runs.jsonl") == before);
    // Fewer runs would drop rows: refused.
    let mut fewer = small_args(&out);
    let i = fewer.iter().position(|a| a == "--runs").unwrap();
    fewer[i + 1] = "3".into();
    kairos().args(&fewer).assert().code(2);
    // --force starts over.
    kairos().args(&fewer).arg("--force").assert().success();
    assert_eq!(rows(&out).len(), 3 * 2 * 3);
    // A directory with other files is not a sweep directory.
    let foreign = t.path().join("foreign");
    std::fs::create_dir(&foreign).unwrap();
    std::fs::write(foreign.join("notes.txt"), "mine").unwrap();
    kairos().args(small_args(&foreign)).assert().code(2);
    assert_eq!(
        std::fs::read_to_string(foreign.join("notes.txt")).unwrap(),
        "mine"
    );
}

#[test]
fn an_invalid_grid_point_aborts_before_anything_runs() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("bad");
    let o = kairos()
        .args(["sweep", DEMO, "--quiet", "--runs", "2", "--grid"])
        .arg("network.loss=0.0,1.5")
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("grid point 1") && err.contains("network.loss"),
        "{err}"
    );
    assert!(!out.exists());
    // No run count anywhere.
    let o = kairos()
        .args(["sweep", "scenarios/oscillator.toml", "--quiet", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(!out.exists());
}

#[test]
fn failed_runs_are_recorded_counted_and_do_not_stop_the_sweep() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("f");
    // RK4 with a 1 ms step diverges for k = 1e12 N/m (|λ| h = 1e3 >> 2.8, the RK4 stability
    // limit on the imaginary axis), so the ODE reports non-finite states.
    kairos()
        .args([
            "sweep",
            "scenarios/oscillator.toml",
            "--quiet",
            "--runs",
            "2",
        ])
        .args([
            "--set",
            "simulation.integrator={method=\"rk4\",step=\"1 ms\"}",
        ])
        .args(["--grid", "plant.stiffness_n_per_m=4.0,1e12,5.0", "--out"])
        .arg(&out)
        .assert()
        .success();
    let r = rows(&out);
    let status: Vec<&str> = r.iter().map(|x| x["status"].as_str().unwrap()).collect();
    assert_eq!(status, ["ok", "ok", "failed", "failed", "ok", "ok"]);
    assert!(r[2]["error"].as_str().unwrap().contains("NaN or infinite"));
    let agg: serde_json::Value = serde_json::from_slice(&read(&out, "aggregate.json")).unwrap();
    assert_eq!(agg["points"][1]["failed"], 2);
    assert_eq!(agg["points"][1]["metrics"], serde_json::json!({}));
    assert_eq!(agg["points"][2]["metrics"]["x_final_m"]["count"], 2);
    let m: serde_json::Value = serde_json::from_slice(&read(&out, "manifest.json")).unwrap();
    assert_eq!(m["runs"]["failed"], 2);
}

#[test]
fn existing_runs_keep_their_numbers_when_the_grid_grows_or_runs_are_added() {
    let t = tempfile::tempdir().unwrap();
    let args = |out: &Path, values: &str, runs: &str| -> Vec<String> {
        [
            "sweep",
            DEMO,
            "--quiet",
            "--no-plots",
            "--set",
            "simulation.duration=\"1 s\"",
            "--grid",
            values,
            "--runs",
            runs,
            "--out",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([out.display().to_string()])
        .collect()
    };
    let small = t.path().join("small");
    let big = t.path().join("big");
    kairos()
        .args(args(&small, "network.delay.max=10 ms,20 ms", "3"))
        .assert()
        .success();
    // A value inserted in front and one appended, more runs.
    kairos()
        .args(args(&big, "network.delay.max=5 ms,10 ms,20 ms,40 ms", "5"))
        .assert()
        .success();
    // The point number moves when a value is inserted in front; the line's checksum covers it
    // (docs/sweeps.md), so it moves too. Everything else must stay.
    let key = |r: &serde_json::Value| {
        let mut r = r.clone();
        r.as_object_mut().unwrap().remove("point");
        r.as_object_mut().unwrap().remove("sha256");
        r
    };
    let big_rows: Vec<serde_json::Value> = rows(&big).iter().map(key).collect();
    for r in rows(&small) {
        assert!(big_rows.contains(&key(&r)), "row changed: {r}");
    }
    // Raising --runs resumes the same directory: it then equals a fresh 5-run sweep.
    let fresh = t.path().join("fresh");
    kairos()
        .args(args(&fresh, "network.delay.max=10 ms,20 ms", "5"))
        .assert()
        .success();
    kairos()
        .args(args(&small, "network.delay.max=10 ms,20 ms", "5"))
        .assert()
        .success();
    assert_same_files(&fresh, &small);
}

/// The per-direction mean delay of a uniform [0, 20 ms] link has expectation 10 ms exactly
/// (integer-uniform law, `src/net/link/mod.rs`). A 1 s run at a 100 ms period averages 10 delays
/// per direction (every packet sent before 0.9 s arrives within 40 ms; the one sent at 1 s is
/// still in flight whatever its delay, so no bias). With 5 runs per grid point the Student
/// interval uses t(0.975; 4) = 2.776; 200 grid points (the controller gain does not touch the
/// delay streams) x 2 directions give 400 independent intervals, so the number covering 10 ms
/// is Binomial(400, 0.95): mean 380, sd 4.4. We accept [366, 394]; a correct interval lands
/// outside with probability 0.0012 (exact binomial tails). A normal 1.96 quantile would cover
/// only ~88% (about 351 of 400) and an interval with t(0.975; 1) nearly 100%, both rejected.
/// Seeded: the outcome is fixed, the bounds say how far from 95% the implementation may be.
#[test]
fn ninety_five_percent_intervals_cover_a_known_mean_at_the_nominal_rate() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("ci");
    let gains: Vec<String> = (0..200)
        .map(|i| format!("{:.3}", 1.0 + i as f64 * 0.01))
        .collect();
    kairos()
        .args(["sweep", DEMO, "--quiet", "--no-plots", "--runs", "5"])
        .args(["--set", "simulation.duration=\"1 s\""])
        .args(["--grid", "network.delay.max=20 ms"])
        .arg("--grid")
        .arg(format!("controller.gain_n_per_m={}", gains.join(",")))
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let agg: serde_json::Value = serde_json::from_slice(&read(&out, "aggregate.json")).unwrap();
    let points = agg["points"].as_array().unwrap();
    assert_eq!(points.len(), 200);
    let mut covered = 0;
    let mut n = 0;
    for p in points {
        for d in 0..2 {
            let s = &p["metrics"][format!("network.directions.{d}.delay_mean_s")];
            assert_eq!(s["count"], 5);
            let (lo, hi) = (
                s["ci95_low"].as_f64().unwrap(),
                s["ci95_high"].as_f64().unwrap(),
            );
            n += 1;
            if lo <= 0.010 && 0.010 <= hi {
                covered += 1;
            }
        }
    }
    assert_eq!(n, 400);
    eprintln!("{covered} of 400 intervals cover 10 ms");
    assert!(
        (366..=394).contains(&covered),
        "{covered} of 400 intervals cover 10 ms"
    );
    // And the runs really average 10 delays each.
    let r = rows(&out);
    assert_eq!(r[0]["metrics"]["network.directions.0.delivered"], 10);
    assert_eq!(r[0]["metrics"]["network.directions.1.delivered"], 10);
}

#[test]
fn kairos_plot_on_a_sweep_directory_draws_metric_versus_grid_key() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("p");
    kairos().args(small_args(&out)).assert().success();
    let o = kairos().arg("plot").arg(&out).output().unwrap();
    assert!(o.status.success());
    let listed = String::from_utf8_lossy(&o.stdout);
    let want: PathBuf = out.join("plots/x_rms_at_samples_m-vs-network_delay_max.svg");
    assert!(listed.contains(&want.display().to_string()), "{listed}");
    let svg = std::fs::read_to_string(&want).unwrap();
    // Two gain values: two lines, two shaded bands.
    assert!(svg.contains("gain_n_per_m 1"), "short legend");
    assert!(
        !svg.contains("controller.gain_n_per_m=1"),
        "raw dotted legend"
    );
    assert!(svg.matches("<polygon").count() >= 2, "CI bands");
}
