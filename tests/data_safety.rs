//! Data safety of output directories (`docs/outputs.md`, "Replacing an output directory"):
//! `--force` never deletes what kairos did not write, nor the current, parent, home or scenario
//! directory; a genuine kairos output is still replaced, atomically; stale partials are cleaned;
//! sweep rows are checksummed; the sweep size is bounded; exit codes agree.

use std::path::{Path, PathBuf};

use crate::guard::{expect_input_error, kairos_bounded};

const TINY: &str = "simulation.duration=\"0.1 s\"";

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// A user's project: `proj/osc.toml` (the bundled oscillator) and `proj/notes.txt`.
fn project() -> (tempfile::TempDir, PathBuf) {
    let t = tempfile::tempdir().unwrap();
    let proj = t.path().join("proj");
    std::fs::create_dir(&proj).unwrap();
    std::fs::copy(repo("scenarios/oscillator.toml"), proj.join("osc.toml")).unwrap();
    std::fs::write(proj.join("notes.txt"), "my notes").unwrap();
    (t, proj)
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

fn run_args(scenario: &str, out: &str) -> Vec<String> {
    [
        "run",
        scenario,
        "--quiet",
        "--no-plots",
        "--set",
        TINY,
        "--out",
        out,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

fn sweep_args(scenario: &str, out: &str, runs: u32) -> Vec<String> {
    let runs = runs.to_string();
    [
        "sweep",
        scenario,
        "--quiet",
        "--no-plots",
        "--set",
        TINY,
        "--runs",
        &runs,
        "--out",
        out,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

fn merge_args(input: &str, out: &str) -> Vec<String> {
    ["merge", input, "--quiet", "--no-plots", "--out", out]
        .iter()
        .map(|s| s.to_string())
        .collect()
}

fn with(mut v: Vec<String>, extra: &[&str]) -> Vec<String> {
    v.extend(extra.iter().map(|s| s.to_string()));
    v
}

fn ok(cwd: &Path, args: &[String]) {
    let o = kairos_bounded(cwd).args(args).output().unwrap();
    assert!(
        o.status.success(),
        "kairos {args:?}: {:?}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
}

fn refused(cwd: &Path, args: &[String], needles: &[&str]) -> String {
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    expect_input_error(cwd, &a, needles)
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let b = std::fs::read(&p).unwrap();
                out.push((p, b));
            }
        }
    }
    out.sort();
    out
}

fn assert_untouched(before: &[(PathBuf, Vec<u8>)], root: &Path, what: &str) {
    assert!(
        snapshot(root) == before,
        "{what}: files under {root:?} changed"
    );
}

/// A sweep directory `proj/s` to merge from.
fn shard(proj: &Path) -> PathBuf {
    ok(proj, &sweep_args("osc.toml", "s", 2));
    proj.join("s")
}

#[test]
fn force_never_replaces_the_current_or_parent_directory() {
    let (t, proj) = project();
    shard(&proj);
    let before = snapshot(t.path());
    let cases = [
        (run_args("osc.toml", "."), "current directory"),
        (run_args("osc.toml", ".."), "ancestor"),
        (sweep_args("osc.toml", ".", 2), "current directory"),
        (sweep_args("osc.toml", "..", 2), "ancestor"),
        (merge_args("s", "."), "current directory"),
        (merge_args("s", ".."), "ancestor"),
    ];
    for (args, why) in cases {
        let args = with(args, &["--force"]);
        refused(&proj, &args, &[why, "nothing was touched"]);
        assert_untouched(&before, t.path(), &format!("{args:?}"));
    }
    // Without --force as well (a sweep writes into an existing directory in place).
    refused(
        &proj,
        &sweep_args("osc.toml", ".", 2),
        &["current directory"],
    );
    refused(&proj, &run_args("osc.toml", "."), &["already exists"]);
    assert_untouched(&before, t.path(), "without --force");
}

#[test]
fn force_never_replaces_the_scenario_directory_or_a_directory_holding_an_input() {
    let (t, proj) = project();
    let shard = shard(&proj);
    let before = snapshot(t.path());
    let top = t.path();
    refused(
        top,
        &with(run_args("proj/osc.toml", "proj"), &["--force"]),
        &["scenario's directory", "proj"],
    );
    refused(
        top,
        &with(sweep_args("proj/osc.toml", "proj", 2), &["--force"]),
        &["scenario's directory"],
    );
    // merge has no scenario: its input directories and their ancestors are protected.
    refused(
        top,
        &with(merge_args("proj/s", "proj"), &["--force"]),
        &["input directory"],
    );
    refused(
        top,
        &with(merge_args(&s(&shard), &s(&shard)), &["--force"]),
        &["input directory"],
    );
    assert_untouched(&before, top, "scenario directory");
}

#[test]
fn force_never_replaces_a_directory_holding_a_referenced_urdf() {
    let t = tempfile::tempdir().unwrap();
    let proj = t.path();
    std::fs::create_dir(proj.join("robots")).unwrap();
    std::fs::copy(
        repo("scenarios/robots/pbasc_arm.urdf"),
        proj.join("robots/pbasc_arm.urdf"),
    )
    .unwrap();
    std::fs::copy(
        repo("scenarios/pbasc_arm_freeswing.toml"),
        proj.join("arm.toml"),
    )
    .unwrap();
    let before = snapshot(proj);
    for args in [
        run_args("arm.toml", "robots"),
        sweep_args("arm.toml", "robots", 1),
    ] {
        let args = with(args, &["--force"]);
        refused(proj, &args, &["robots/pbasc_arm.urdf", "references"]);
        assert_untouched(&before, proj, &format!("{args:?}"));
    }
}

#[test]
fn force_never_replaces_the_home_directory_even_if_kairos_wrote_it() {
    let (t, proj) = project();
    let home = t.path().join("home");
    // A genuine kairos output that happens to be $HOME.
    for args in [
        run_args("osc.toml", &s(&home)),
        sweep_args("osc.toml", &s(&home), 2),
    ] {
        let _ = std::fs::remove_dir_all(&home);
        ok(&proj, &args);
        let before = snapshot(&home);
        let o = kairos_bounded(&proj)
            .env("HOME", &home)
            .args(with(args.clone(), &["--force"]))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains("home directory"), "{err}");
        assert_untouched(&before, &home, "home");
    }
    // merge into a home directory that holds a merged sweep.
    let shard = shard(&proj);
    let _ = std::fs::remove_dir_all(&home);
    ok(&proj, &merge_args(&s(&shard), &s(&home)));
    let before = snapshot(&home);
    let o = kairos_bounded(&proj)
        .env("HOME", &home)
        .args(merge_args(&s(&shard), &s(&home)))
        .arg("--force")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("home directory"));
    assert_untouched(&before, &home, "home (merge)");
}

#[test]
fn a_strangers_file_in_a_kairos_output_stops_force() {
    let (t, proj) = project();
    let shard = shard(&proj);
    let cases = [
        run_args("osc.toml", "o"),
        sweep_args("osc.toml", "o", 2),
        merge_args(&s(&shard), "o"),
    ];
    for args in cases {
        let o = proj.join("o");
        let _ = std::fs::remove_dir_all(&o);
        ok(&proj, &args);
        std::fs::write(o.join("thesis.tex"), "mine").unwrap();
        let before = snapshot(t.path());
        refused(
            &proj,
            &with(args.clone(), &["--force"]),
            &["thesis.tex", "o", "kairos did not write"],
        );
        assert_untouched(&before, t.path(), &format!("{args:?}"));
    }
    // A directory of someone else's files, and an old-style manifest without the generator.
    let mine = proj.join("mine");
    std::fs::create_dir(&mine).unwrap();
    std::fs::write(mine.join("manifest.json"), "{\"files_sha256\": {}}").unwrap();
    let before = snapshot(&mine);
    refused(
        &proj,
        &with(run_args("osc.toml", "mine"), &["--force"]),
        &["generator"],
    );
    assert_untouched(&before, &mine, "mine");
}

fn manifest(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap()
}

fn siblings(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn a_kairos_output_is_still_replaced_and_says_it_was_written_by_kairos() {
    let (_t, proj) = project();
    // run: the seed shows which run the directory holds.
    ok(&proj, &run_args("osc.toml", "o"));
    assert_eq!(manifest(&proj.join("o"))["generator"], "kairos");
    assert_eq!(manifest(&proj.join("o"))["seed"], 1);
    ok(
        &proj,
        &with(run_args("osc.toml", "o"), &["--force", "--seed", "5"]),
    );
    assert_eq!(manifest(&proj.join("o"))["seed"], 5);
    // Plots are part of a kairos output.
    ok(
        &proj,
        &with(
            run_args("osc.toml", "o")
                .into_iter()
                .filter(|a| a != "--no-plots")
                .collect(),
            &["--force"],
        ),
    );
    assert!(proj.join("o/position.svg").is_file());
    ok(
        &proj,
        &with(run_args("osc.toml", "o"), &["--force", "--seed", "6"]),
    );
    assert_eq!(manifest(&proj.join("o"))["seed"], 6);
    // sweep: 2 then 3 runs per point.
    ok(&proj, &sweep_args("osc.toml", "s", 2));
    assert_eq!(manifest(&proj.join("s"))["generator"], "kairos");
    ok(&proj, &with(sweep_args("osc.toml", "s", 3), &["--force"]));
    assert_eq!(manifest(&proj.join("s"))["runs"]["total"], 3);
    // merge, twice.
    ok(&proj, &merge_args("s", "m"));
    ok(&proj, &with(merge_args("s", "m"), &["--force"]));
    assert_eq!(manifest(&proj.join("m"))["runs"]["total"], 3);
    assert_eq!(
        siblings(&proj),
        ["m", "notes.txt", "o", "osc.toml", "s"],
        "no partial left beside the outputs"
    );
}

#[test]
fn force_through_a_symlink_replaces_the_directory_behind_it_and_keeps_the_link() {
    let (_t, proj) = project();
    ok(&proj, &run_args("osc.toml", "real"));
    std::os::unix::fs::symlink("real", proj.join("link")).unwrap();
    ok(
        &proj,
        &with(run_args("osc.toml", "link"), &["--force", "--seed", "9"]),
    );
    let link = proj.join("link");
    assert!(std::fs::symlink_metadata(&link).unwrap().is_symlink());
    assert_eq!(std::fs::read_link(&link).unwrap(), Path::new("real"));
    assert_eq!(manifest(&proj.join("real"))["seed"], 9);
    // A symlink to a user's directory is refused like the directory itself.
    std::fs::create_dir(proj.join("docs")).unwrap();
    std::fs::write(proj.join("docs/a.txt"), "a").unwrap();
    std::os::unix::fs::symlink("docs", proj.join("l2")).unwrap();
    refused(
        &proj,
        &with(run_args("osc.toml", "l2"), &["--force"]),
        &["a.txt"],
    );
    assert!(proj.join("docs/a.txt").exists());
    assert_eq!(
        siblings(&proj),
        ["docs", "l2", "link", "notes.txt", "osc.toml", "real"]
    );
}

fn dead_pid() -> u64 {
    std::fs::read_to_string("/proc/sys/kernel/pid_max")
        .unwrap()
        .trim()
        .parse::<u64>()
        .unwrap()
        + 1
}

#[test]
fn stale_partials_of_dead_processes_are_removed_and_live_ones_kept() {
    let (_t, proj) = project();
    let dead = dead_pid();
    let live = std::process::id();
    let leave = |d: &str| {
        std::fs::create_dir(proj.join(d)).unwrap();
        std::fs::write(proj.join(d).join("trace.csv"), "t\n").unwrap();
    };
    for d in [
        format!(".o.partial-{dead}"),
        format!(".o.partial-{live}"),
        format!(".other.partial-{dead}"),
    ] {
        leave(&d);
    }
    let o = kairos_bounded(&proj)
        .args(run_args("osc.toml", "o"))
        .output()
        .unwrap();
    assert!(o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!(".o.partial-{dead}")) && err.contains("no longer exists"),
        "{err}"
    );
    // An old output set aside by a dead process, with the name in place: removed.
    leave(&format!(".o.old-{dead}"));
    let o = kairos_bounded(&proj)
        .args(with(run_args("osc.toml", "o"), &["--force"]))
        .output()
        .unwrap();
    assert!(o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(&format!(".o.old-{dead}")), "{err}");
    assert_eq!(
        siblings(&proj),
        [
            format!(".o.partial-{live}"),
            format!(".other.partial-{dead}"),
            "notes.txt".into(),
            "o".into(),
            "osc.toml".into()
        ]
    );
    // An old output set aside by a process that died before renaming the new one in is put
    // back under its name.
    std::fs::rename(proj.join("o"), proj.join(format!(".o.old-{dead}"))).unwrap();
    let o = kairos_bounded(&proj)
        .args(run_args("osc.toml", "o"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "restored, so it exists");
    assert!(String::from_utf8_lossy(&o.stderr).contains("restored"));
    assert_eq!(manifest(&proj.join("o"))["generator"], "kairos");
}

#[test]
fn a_sweep_resumes_over_its_own_leftover_temporary_files() {
    let (_t, proj) = project();
    let s = proj.join("s");
    std::fs::create_dir(&s).unwrap();
    let dead = dead_pid();
    std::fs::write(s.join(format!(".sweep.json.tmp-{dead}")), "{\"form").unwrap();
    ok(&proj, &sweep_args("osc.toml", "s", 2));
    assert_eq!(manifest(&s)["runs"]["total"], 2);
    assert!(!s.join(format!(".sweep.json.tmp-{dead}")).exists());
    // Inside a sweep directory too.
    std::fs::write(s.join(format!(".runs.jsonl.tmp-{dead}")), "x").unwrap();
    ok(&proj, &sweep_args("osc.toml", "s", 3));
    assert!(!s.join(format!(".runs.jsonl.tmp-{dead}")).exists());
    // A stranger's file is still refused.
    let f = proj.join("f");
    std::fs::create_dir(&f).unwrap();
    std::fs::write(f.join("notes.txt"), "x").unwrap();
    refused(
        &proj,
        &sweep_args("osc.toml", "f", 2),
        &["not a sweep directory", "notes.txt"],
    );
}

#[test]
fn an_oversized_sweep_is_refused_at_once_with_nothing_written() {
    let (_t, proj) = project();
    let t0 = std::time::Instant::now();
    refused(
        &proj,
        &sweep_args("osc.toml", "big", 100_000_000),
        &[
            "--runs 100000000",
            "100000000 runs",
            "1000000",
            "--allow-large",
        ],
    );
    // A 10^4 x 10^4 grid: refused with or without --allow-large.
    let values: Vec<String> = (1..=10_000).map(|i| i.to_string()).collect();
    let grid = [
        format!("simulation.seed={}", values.join(",")),
        format!("sampling.period={}", values.join(" ms,") + " ms"),
    ];
    for flag in [None, Some("--allow-large")] {
        let mut args = sweep_args("osc.toml", "big", 2);
        for g in &grid {
            args.push("--grid".into());
            args.push(g.clone());
        }
        args.extend(flag.map(String::from));
        refused(
            &proj,
            &args,
            &["10000 x 10000 = 100000000 grid points", "--grid"],
        );
    }
    refused(
        &proj,
        &with(
            sweep_args("osc.toml", "big", 100_000_000),
            &["--allow-large"],
        ),
        &["even with --allow-large"],
    );
    assert!(!proj.join("big").exists());
    assert_eq!(siblings(&proj), ["notes.txt", "osc.toml"]);
    assert!(t0.elapsed().as_secs() < 10, "{:?}", t0.elapsed());
}

#[test]
fn a_runs_jsonl_line_with_a_wrong_checksum_is_refused_by_resume_and_merge() {
    let (_t, proj) = project();
    ok(&proj, &sweep_args("osc.toml", "s", 4));
    let runs = proj.join("s/runs.jsonl");
    let text = std::fs::read_to_string(&runs).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    // Each line ends with its checksum: the SHA-256 of the line without that member
    // (docs/sweeps.md).
    for l in &lines {
        let (body, sum) = l.rsplit_once(",\"sha256\":\"").unwrap();
        use sha2::Digest;
        let want = sha2::Sha256::digest(format!("{body}}}").as_bytes());
        let want: String = want.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(sum, format!("{want}\"}}"));
    }
    // Alter a metric of line 3, keeping its old checksum at the end.
    let (_, old_sum) = lines[2].rsplit_once(",\"sha256\":\"").unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&lines[2]).unwrap();
    v.as_object_mut().unwrap().remove("sha256");
    let m = v["metrics"].as_object_mut().unwrap();
    let (name, x) = m
        .iter()
        .next()
        .map(|(k, x)| (k.clone(), x.clone()))
        .unwrap();
    m.insert(name, serde_json::json!(x.as_f64().unwrap() + 1.0));
    let body = v.to_string();
    lines[2] = format!("{},\"sha256\":\"{old_sum}", &body[..body.len() - 1]);
    std::fs::write(&runs, lines.join("\n") + "\n").unwrap();
    refused(
        &proj,
        &merge_args("s", "m"),
        &["runs.jsonl line 3", "sha256"],
    );
    assert!(!proj.join("m").exists());
    std::fs::remove_file(proj.join("s/manifest.json")).unwrap();
    refused(
        &proj,
        &sweep_args("osc.toml", "s", 4),
        &["runs.jsonl line 3", "sha256"],
    );
    // Even as the last line.
    let last = lines.remove(2);
    lines.push(last);
    std::fs::write(&runs, lines.join("\n") + "\n").unwrap();
    refused(
        &proj,
        &sweep_args("osc.toml", "s", 4),
        &["runs.jsonl line 4"],
    );
}

#[test]
fn an_output_directory_that_cannot_be_created_is_exit_2_for_run_sweep_and_merge() {
    let (_t, proj) = project();
    let shard = shard(&proj);
    std::fs::write(proj.join("file"), "x").unwrap();
    for args in [
        run_args("osc.toml", "file/o"),
        sweep_args("osc.toml", "file/o", 2),
        merge_args(&s(&shard), "file/o"),
    ] {
        refused(&proj, &args, &["file/o"]);
    }
    assert_eq!(std::fs::read_to_string(proj.join("file")).unwrap(), "x");
}

#[test]
fn plot_of_a_directory_with_nothing_to_plot_is_exit_2() {
    let t = tempfile::tempdir().unwrap();
    std::fs::create_dir(t.path().join("empty")).unwrap();
    refused(
        t.path(),
        &["plot".into(), "empty".into()],
        &["nothing to plot"],
    );
    refused(t.path(), &["plot".into(), "missing".into()], &["missing"]);
}

#[test]
fn allow_large_is_accepted_by_run_check_explain_and_sweep() {
    let (_t, proj) = project();
    for cmd in ["check", "explain"] {
        ok(
            &proj,
            &[cmd.into(), "osc.toml".into(), "--allow-large".into()],
        );
    }
    ok(&proj, &with(run_args("osc.toml", "o"), &["--allow-large"]));
    ok(
        &proj,
        &with(sweep_args("osc.toml", "s", 1), &["--allow-large"]),
    );
}

/// Every file a bundled scenario's run writes (the pinned list, plots included) belongs to a
/// kairos output: a directory of exactly those files, with a manifest listing the non-plot
/// ones, is replaceable, and one more file is not.
#[test]
fn every_file_a_bundled_scenario_writes_counts_as_a_kairos_output() {
    use kairos::output::safety::check_replaceable;
    let pins = std::fs::read_to_string(repo("tests/data/pinned_outputs.tsv")).unwrap();
    let mut by_scenario: std::collections::BTreeMap<&str, Vec<&str>> = Default::default();
    for line in pins.lines().filter(|l| !l.starts_with('#')) {
        let f: Vec<&str> = line.split('\t').collect();
        by_scenario.entry(f[0]).or_default().push(f[1]);
    }
    assert!(by_scenario.len() >= 10, "{by_scenario:?}");
    let t = tempfile::tempdir().unwrap();
    for (name, files) in by_scenario {
        let d = t.path().join(name);
        std::fs::create_dir(&d).unwrap();
        let mut listed = serde_json::Map::new();
        for f in &files {
            std::fs::write(d.join(f), "x").unwrap();
            let plot = f.ends_with(".svg") || f.ends_with(".png");
            if !plot && *f != "manifest.json" {
                listed.insert(f.to_string(), "00".into());
            }
        }
        let manifest = serde_json::json!({"generator": "kairos", "files_sha256": listed});
        std::fs::write(d.join("manifest.json"), manifest.to_string()).unwrap();
        if let Err(e) = check_replaceable(&d) {
            panic!("{name}: {e}");
        }
        std::fs::write(d.join("figure.svg"), "mine").unwrap();
        let e = check_replaceable(&d).unwrap_err().0;
        assert!(e.contains("figure.svg"), "{name}: {e}");
    }
}

#[test]
fn a_runs_jsonl_that_is_a_device_or_far_too_large_is_refused_before_it_is_read() {
    let (_t, proj) = project();
    ok(&proj, &sweep_args("osc.toml", "s", 4));
    let runs = proj.join("s/runs.jsonl");
    // A sparse file beyond 64 MiB (the floor of the limit; 4 runs could write at most 4 MiB).
    let f = std::fs::OpenOptions::new().write(true).open(&runs).unwrap();
    f.set_len(65 * 1024 * 1024).unwrap();
    drop(f);
    std::fs::remove_file(proj.join("s/manifest.json")).unwrap();
    refused(
        &proj,
        &sweep_args("osc.toml", "s", 4),
        &["runs.jsonl is 68157440 bytes", "nothing was read"],
    );
    std::fs::remove_file(&runs).unwrap();
    std::os::unix::fs::symlink("/dev/zero", &runs).unwrap();
    refused(
        &proj,
        &sweep_args("osc.toml", "s", 4),
        &["runs.jsonl is not a regular file"],
    );
}
