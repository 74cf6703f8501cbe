//! Every bundled scenario's output directory, pinned file by file (SHA-256).
//!
//! A guard for refactors: the loop engine, the channel model and the output code may be
//! restructured, but a run of a bundled scenario must keep writing the same bytes. Each test runs
//! one `scenarios/*.toml` through the real binary (plots included) and compares the SHA-256 of
//! every file it wrote with `tests/data/pinned_outputs.tsv`.
//!
//! The pins are not a model of what is right (the closed-form, textbook and conservation tests
//! are): they say only "nothing changed". A deliberate change to an output is made by rerunning
//! with `KAIROS_UPDATE_PINS=1`, which rewrites the lines of the scenarios that ran, and by
//! saying in the commit and in the docs which files changed and why.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

const PINS: &str = "tests/data/pinned_outputs.tsv";

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Relative path -> SHA-256 of every file below `dir`.
fn hash_tree(dir: &Path) -> BTreeMap<String, String> {
    fn walk(base: &Path, dir: &Path, out: &mut BTreeMap<String, String>) {
        let mut entries: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                walk(base, &p, out);
            } else {
                let rel = p.strip_prefix(base).unwrap().to_string_lossy().into_owned();
                let bytes = std::fs::read(&p).unwrap();
                out.insert(rel, kairos::output::sha256_hex(&bytes));
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

/// scenario -> (file -> sha256) from the pin file.
fn read_pins() -> BTreeMap<String, BTreeMap<String, String>> {
    let text = std::fs::read_to_string(root().join(PINS)).unwrap_or_default();
    let mut pins: BTreeMap<String, BTreeMap<String, String>> = BTreeMap::new();
    for line in text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.is_empty())
    {
        let f: Vec<&str> = line.split('\t').collect();
        assert_eq!(f.len(), 3, "{PINS}: bad line {line:?}");
        pins.entry(f[0].into())
            .or_default()
            .insert(f[1].into(), f[2].into());
    }
    pins
}

static UPDATE_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn check_scenario(name: &str) {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join(name);
    let scenario = root().join("scenarios").join(format!("{name}.toml"));
    let res = assert_cmd::Command::cargo_bin("kairos")
        .unwrap()
        .env_remove("KAIROS_GIT_REV")
        .arg("run")
        .arg(&scenario)
        .arg("--out")
        .arg(&out)
        .arg("-q")
        .output()
        .unwrap();
    assert!(
        res.status.success(),
        "{name}: {}",
        String::from_utf8_lossy(&res.stderr)
    );
    let got = hash_tree(&out);
    if std::env::var_os("KAIROS_UPDATE_PINS").is_some() {
        let _g = UPDATE_LOCK.lock().unwrap();
        let mut pins = read_pins();
        pins.insert(name.into(), got);
        let mut text = String::from(
            "# scenario\tfile\tsha256 (tests/pinned_outputs.rs; KAIROS_UPDATE_PINS=1 rewrites)\n",
        );
        for (s, files) in &pins {
            for (f, h) in files {
                text.push_str(&format!("{s}\t{f}\t{h}\n"));
            }
        }
        std::fs::write(root().join(PINS), text).unwrap();
        return;
    }
    let want = read_pins()
        .remove(name)
        .unwrap_or_else(|| panic!("{name}: no pins in {PINS}"));
    let mut diffs = Vec::new();
    for (f, h) in &want {
        match got.get(f) {
            None => diffs.push(format!("{f}: missing")),
            Some(g) if g != h => diffs.push(format!("{f}: {g} (pinned {h})")),
            _ => {}
        }
    }
    for f in got.keys().filter(|f| !want.contains_key(*f)) {
        diffs.push(format!("{f}: not pinned"));
    }
    assert!(
        diffs.is_empty(),
        "{name}: outputs differ from {PINS}:\n  {}",
        diffs.join("\n  ")
    );
}

macro_rules! pinned {
    ($($name:ident),* $(,)?) => {
        $(
            #[test]
            fn $name() {
                check_scenario(stringify!($name));
            }
        )*

        #[test]
        fn every_bundled_scenario_is_pinned() {
            let listed: Vec<&str> = vec![$(stringify!($name)),*];
            let mut bundled: Vec<String> = std::fs::read_dir(root().join("scenarios"))
                .unwrap()
                .filter_map(|e| {
                    let p = e.unwrap().path();
                    (p.extension()? == "toml")
                        .then(|| p.file_stem().unwrap().to_string_lossy().into_owned())
                })
                .collect();
            bundled.sort();
            assert_eq!(bundled, listed, "add the new scenario to tests/pinned_outputs.rs");
        }
    };
}

pinned!(
    arm_pid_wifi,
    dc_servo_pid,
    dc_servo_wifi,
    fsp_ideal,
    fsp_nominal,
    multi_loop,
    oscillator,
    pbasc_arm_freeswing,
    pbasc_control,
    pbasc_delay,
    pbasc_ideal,
    pbasc_loss,
    pbasc_nodes,
    pbasc_nominal,
    pendulum_etc,
    sweep_disturbance,
    sweep_loss,
    sweep_oscillator_delay,
    wifi_disturbance_timing,
    wifi_saturation,
);
