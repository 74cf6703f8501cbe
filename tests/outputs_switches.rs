//! `[outputs]` (`docs/outputs.md`): each switch removes its files and nothing else; the
//! summaries are always written and do not depend on the switches; a bad key exits 2 there.

use std::collections::BTreeSet;
use std::path::Path;

use crate::guard::{expect_input_error, kairos_bounded};

fn scenario(name: &str) -> String {
    std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("scenarios")
            .join(format!("{name}.toml")),
    )
    .unwrap()
}

/// Runs `text` (written as `<dir>/<name>.toml`, next to a copy of the bundled robots) into
/// `<dir>/<name>`; returns the file names written.
fn run_into(dir: &Path, name: &str, text: &str) -> BTreeSet<String> {
    std::fs::write(dir.join(format!("{name}.toml")), text).unwrap();
    kairos_bounded(dir)
        .args(["run", &format!("{name}.toml"), "--out", name, "--quiet"])
        .assert()
        .success();
    std::fs::read_dir(dir.join(name))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect()
}

fn summary(dir: &Path, name: &str) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join(name).join("summary.json")).unwrap()).unwrap()
}

#[test]
fn each_switch_removes_its_files_and_leaves_the_summary_alone() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path();
    let base =
        scenario("wifi_disturbance_timing").replace("duration = \"20 s\"", "duration = \"2 s\"");
    let all = run_into(d, "all", &base);
    for f in [
        "summary.json",
        "packets.csv",
        "frames.pcap",
        "manifest.json",
    ] {
        assert!(all.contains(f), "{f} in {all:?}");
    }
    assert!(all.iter().any(|f| f.ends_with(".svg")), "plots by default");
    let off = format!("{base}\n[outputs]\npackets = false\npcap = false\nplots = false\n");
    let none = run_into(d, "off", &off);
    // report.html is always written too (with a note that plots are off), and not listed.
    let want: BTreeSet<String> = [
        "summary.json",
        "scenario.resolved.toml",
        "manifest.json",
        "report.html",
    ]
    .map(String::from)
    .into();
    assert_eq!(none, want);
    assert_eq!(summary(d, "all"), summary(d, "off"));
    // The manifest lists exactly the files written.
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("off/manifest.json")).unwrap()).unwrap();
    let listed: BTreeSet<String> = m["files_sha256"]
        .as_object()
        .unwrap()
        .keys()
        .cloned()
        .collect();
    assert_eq!(
        listed,
        ["summary.json", "scenario.resolved.toml"]
            .map(String::from)
            .into()
    );
    // The resolved scenario keeps the switches: running it writes the same set.
    let resolved = std::fs::read_to_string(d.join("off/scenario.resolved.toml")).unwrap();
    assert!(resolved.contains("[outputs]"), "{resolved}");
    assert_eq!(run_into(d, "again", &resolved), want);
}

#[test]
fn trace_and_samples_switches_on_a_loop_kind() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path();
    let base = scenario("dc_servo_pid");
    let all = run_into(d, "all", &base);
    assert!(
        all.contains("trace.csv") && all.contains("samples.csv"),
        "{all:?}"
    );
    let off = format!("{base}\n[outputs]\ntrace = false\nsamples = false\n");
    let some = run_into(d, "off", &off);
    assert!(
        !some.contains("trace.csv") && !some.contains("samples.csv"),
        "{some:?}"
    );
    assert!(some.iter().any(|f| f.starts_with("schedule_")), "{some:?}");
    assert_eq!(summary(d, "all"), summary(d, "off"));
}

#[test]
fn a_bad_outputs_key_exits_2_at_the_key() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path();
    std::fs::write(
        d.join("bad.toml"),
        format!("{}\n[outputs]\npcapp = false\n", scenario("dc_servo_pid")),
    )
    .unwrap();
    expect_input_error(d, &["check", "bad.toml"], &["pcapp"]);
    std::fs::write(
        d.join("bad.toml"),
        format!("{}\n[outputs]\ntrace = 1\n", scenario("dc_servo_pid")),
    )
    .unwrap();
    expect_input_error(d, &["check", "bad.toml"], &["outputs.trace"]);
}
