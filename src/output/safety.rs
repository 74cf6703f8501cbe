//! What `--force` may replace, and how a replacement happens (`docs/outputs.md`, "Replacing an
//! output directory").
//!
//! - [`Guard`]: directories that are never replaced, whatever they hold: `/`, the home
//!   directory, the current directory and its ancestors, the scenario's directory, every
//!   directory holding a file the scenario references, and (for `merge`) the input directories;
//!   also any ancestor of one of these. Paths are compared canonicalized.
//! - [`check_replaceable`]: a directory is replaceable only if kairos wrote it: its
//!   `manifest.json` says `"generator": "kairos"` and it holds nothing beyond the files that
//!   manifest lists, `plots/` and the sweep's own temporary files; or it is a sweep in progress
//!   (`sweep.json` of format [`SWEEP_FORMAT`] and only the sweep's own files); or it is empty.
//! - [`replace`]: the new output is complete in a sibling partial; the old one is renamed aside
//!   (`.NAME.old-PID`), the new one renamed in, then the old one deleted. The file-system steps
//!   go through [`Steps`] so that every failure point can be injected in tests.
//! - [`clean_stale`]: partials (`.NAME.partial-PID`, `.NAME.old-PID`) left by processes that no
//!   longer exist are removed at the start of the next write to `NAME`; an old output set aside
//!   by a process that died before renaming the new one in is put back under `NAME`.

use std::collections::BTreeSet;
use std::io;
use std::path::{Path, PathBuf};

/// `sweep.json`'s `format`, which `experiment::sweep::FORMAT` names too (the one definition sits
/// here, below `experiment`, so that both can use it).
pub const SWEEP_FORMAT: &str = "kairos.sweep.v1";

/// The value of `"generator"` in every `manifest.json` kairos writes.
pub const GENERATOR: &str = "kairos";

/// The files of a sweep directory (besides `plots/` and their temporary siblings).
pub const SWEEP_FILES: [&str; 6] = [
    "aggregate.csv",
    "aggregate.json",
    "manifest.json",
    "runs.jsonl",
    "scenario.resolved.toml",
    "sweep.json",
];

/// Why a directory may not be replaced (exit 2: nothing was touched).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Refused(pub String);

/// Directories that are never replaced.
#[derive(Clone, Debug, Default)]
pub struct Guard {
    /// Canonical path and why it is protected.
    protected: Vec<(PathBuf, String)>,
}

impl Guard {
    /// `/`, `$HOME` and the current directory.
    pub fn base() -> Guard {
        let mut g = Guard::default();
        g.add(Path::new("/"), "the root directory");
        if let Some(h) = std::env::var_os("HOME").filter(|h| !h.is_empty()) {
            g.add(Path::new(&h), "the home directory");
        }
        if let Ok(c) = std::env::current_dir() {
            g.add(&c, "the current directory");
        }
        g
    }

    /// [`Guard::base`] plus the scenario's directory and the directory of every file the
    /// scenario references: every string value of `text` (the scenario TOML after `--set`)
    /// that, resolved against `dir`, names an existing file.
    pub fn for_scenario(scenario: &Path, dir: &Path, text: &str) -> Guard {
        let mut g = Guard::base();
        let sdir = scenario
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        g.add(sdir, "the scenario's directory");
        if let Ok(doc) = toml::from_str::<toml::Table>(text) {
            let mut strings = Vec::new();
            collect_strings(&toml::Value::Table(doc), &mut strings);
            let base = if dir.as_os_str().is_empty() {
                Path::new(".")
            } else {
                dir
            };
            for s in strings {
                if s.is_empty() || s.len() > 4096 {
                    continue;
                }
                let p = base.join(&s);
                if p.is_file()
                    && let Some(parent) = p.parent()
                {
                    g.add(
                        parent,
                        &format!("the directory of `{s}`, which the scenario references"),
                    );
                }
            }
        }
        g
    }

    /// Protects `path` (if it exists) and, implicitly, its ancestors.
    pub fn add(&mut self, path: &Path, why: &str) {
        if let Ok(c) = std::fs::canonicalize(path) {
            self.protected.push((c, why.to_string()));
        }
    }

    /// Refuses `target` if it is a protected directory or an ancestor of one.
    pub fn check(&self, target: &Path) -> Result<(), Refused> {
        let Ok(t) = std::fs::canonicalize(target) else {
            return Ok(());
        };
        for (p, why) in &self.protected {
            if p.starts_with(&t) {
                let what = if *p == t {
                    why.clone()
                } else {
                    format!("an ancestor of {} ({why})", p.display())
                };
                return Err(Refused(format!(
                    "refusing to write over {}: it is {what}; kairos never replaces it (nothing was touched)",
                    target.display()
                )));
            }
        }
        Ok(())
    }
}

fn collect_strings(v: &toml::Value, out: &mut Vec<String>) {
    match v {
        toml::Value::String(s) => out.push(s.clone()),
        toml::Value::Array(a) => a.iter().for_each(|x| collect_strings(x, out)),
        toml::Value::Table(t) => t.values().for_each(|x| collect_strings(x, out)),
        _ => {}
    }
}

/// Whether `name` is a sweep's temporary file `.X.tmp-PID` (X one of [`SWEEP_FILES`] or
/// `report.html`); its PID.
pub fn sweep_temp_pid(name: &str) -> Option<u32> {
    let rest = name.strip_prefix('.')?;
    let (file, pid) = rest.rsplit_once(".tmp-")?;
    if !SWEEP_FILES.contains(&file) && file != super::report::REPORT {
        return None;
    }
    pid.parse().ok()
}

/// Refuses `dir` unless kairos wrote it (module doc); the error names the directory and the
/// first foreign entry (in byte order of the names).
pub fn check_replaceable(dir: &Path) -> Result<(), Refused> {
    let refuse = |what: String| {
        Refused(format!(
            "refusing to replace {}: {what}; --force replaces only a directory kairos wrote (docs/outputs.md). Nothing was touched",
            dir.display()
        ))
    };
    let md = std::fs::metadata(dir).map_err(|e| refuse(format!("cannot inspect it ({e})")))?;
    if !md.is_dir() {
        return Err(refuse("it is not a directory".into()));
    }
    let manifest = dir.join("manifest.json");
    let mut allowed: BTreeSet<String> = BTreeSet::new();
    let sweep;
    match std::fs::symlink_metadata(&manifest) {
        Ok(m) if m.is_file() => {
            let v = read_small_json(&manifest);
            if v.get("generator").and_then(|g| g.as_str()) != Some(GENERATOR) {
                return Err(refuse(
                    "its manifest.json does not say \"generator\": \"kairos\" (first foreign file: manifest.json)".into(),
                ));
            }
            allowed.insert("manifest.json".into());
            if let Some(files) = v.get("files_sha256").and_then(|f| f.as_object()) {
                allowed.extend(files.keys().cloned());
            }
            sweep = v.get("sweep_id").is_some();
        }
        Ok(_) => {
            return Err(refuse(
                "first foreign file: manifest.json (not a file)".into(),
            ));
        }
        Err(_) => {
            let sj = dir.join("sweep.json");
            sweep = true;
            if std::fs::symlink_metadata(&sj).is_ok_and(|m| m.is_file()) {
                let v = read_small_json(&sj);
                if v.get("format").and_then(|f| f.as_str()) != Some(SWEEP_FORMAT) {
                    return Err(refuse(
                        "its sweep.json is not a kairos sweep description (first foreign file: sweep.json)".into(),
                    ));
                }
                // A sweep in progress: the sweep's own files only.
                allowed.extend(SWEEP_FILES.iter().map(|s| s.to_string()));
            }
            // Without sweep.json (a sweep that died before writing it, or an empty directory):
            // the sweep's temporary files only.
        }
    }
    if let Some(foreign) = first_foreign(dir, "", &allowed, sweep)
        .map_err(|e| refuse(format!("cannot list it ({e})")))?
    {
        return Err(refuse(format!(
            "it holds {foreign}, which kairos did not write (first foreign file)"
        )));
    }
    Ok(())
}

/// The largest `manifest.json` or `sweep.json` [`check_replaceable`] reads.
pub const MAX_DESCRIPTION_BYTES: u64 = 64 << 20;

/// The JSON in the regular file `path`, or `Null` if it is larger than
/// [`MAX_DESCRIPTION_BYTES`] (checked before reading), unreadable or not JSON.
fn read_small_json(path: &Path) -> serde_json::Value {
    std::fs::symlink_metadata(path)
        .ok()
        .filter(|m| m.is_file() && m.len() <= MAX_DESCRIPTION_BYTES)
        .and_then(|_| std::fs::read(path).ok())
        .filter(|b| b.len() as u64 <= MAX_DESCRIPTION_BYTES)
        .and_then(|b| serde_json::from_slice(&b).ok())
        .unwrap_or(serde_json::Value::Null)
}

/// The names of the plots `kairos run` / `kairos plot` draw into a run directory (`.svg` or
/// `.png`): these, `joint<J>_trajectory`, `schedule_<node>` beside a listed
/// `schedule_<node>.csv`, and `loop_<name>_{outputs,error,control,samples}` of a
/// `kind = "control"` loop.
pub const RUN_PLOTS: [&str; 9] = [
    "channel_timeline",
    "energy",
    "joint_positions",
    "loops",
    "mac_delay_cdf",
    "position",
    "sampling_intervals",
    "throughput_per_node",
    "tracking_error",
];

/// Whether `name` is a plot kairos draws into a run directory whose listed files are `allowed`.
fn is_run_plot(name: &str, allowed: &BTreeSet<String>) -> bool {
    let Some(stem) = name
        .strip_suffix(".svg")
        .or_else(|| name.strip_suffix(".png"))
    else {
        return false;
    };
    RUN_PLOTS.contains(&stem)
        || stem
            .strip_prefix("joint")
            .and_then(|r| r.strip_suffix("_trajectory"))
            .is_some_and(|j| !j.is_empty() && j.bytes().all(|b| b.is_ascii_digit()))
        || (stem.starts_with("schedule_") && allowed.contains(&format!("{stem}.csv")))
        || (allowed.contains("samples.csv") && is_control_loop_plot(stem))
}

/// `loop_<name>_outputs`, `loop_<name>_error`, `loop_<name>_control` or `loop_<name>_samples`,
/// `<name>` a loop name
/// (letters, digits, `_`, `-`).
fn is_control_loop_plot(stem: &str) -> bool {
    let Some(rest) = stem.strip_prefix("loop_") else {
        return false;
    };
    ["_outputs", "_error", "_control", "_samples"]
        .iter()
        .any(|suffix| {
            rest.strip_suffix(suffix).is_some_and(|name| {
                !name.is_empty()
                    && name
                        .bytes()
                        .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
            })
        })
}

/// The first entry under `dir` (relative name `prefix` + entry) that is not allowed.
fn first_foreign(
    dir: &Path,
    prefix: &str,
    allowed: &BTreeSet<String>,
    sweep: bool,
) -> io::Result<Option<String>> {
    let mut names: Vec<(String, std::fs::FileType)> = Vec::new();
    for e in std::fs::read_dir(dir)? {
        let e = e?;
        let name = e.file_name().to_string_lossy().into_owned();
        names.push((name, e.file_type()?));
    }
    names.sort_by(|a, b| a.0.cmp(&b.0));
    for (name, ty) in names {
        let rel = format!("{prefix}{name}");
        if ty.is_file() {
            let ok = allowed.contains(&rel)
                || prefix == "plots/"
                || (prefix.is_empty() && is_run_plot(&name, allowed))
                || (prefix.is_empty() && name == super::report::REPORT)
                || (sweep && prefix.is_empty() && sweep_temp_pid(&name).is_some());
            if !ok {
                return Ok(Some(rel));
            }
        } else if ty.is_dir() {
            let sub = format!("{rel}/");
            let listed = allowed.iter().any(|a| a.starts_with(&sub));
            if rel == "plots" || listed {
                if let Some(f) = first_foreign(&dir.join(&name), &sub, allowed, false)? {
                    return Ok(Some(f));
                }
            } else {
                return Ok(Some(format!("{rel}/")));
            }
        } else {
            // Symbolic links and special files: kairos writes none.
            return Ok(Some(rel));
        }
    }
    Ok(None)
}

/// Whether process `pid` may still be running: on Linux, whether `/proc/PID` exists (if
/// `/proc` is not mounted, every process counts as alive); elsewhere always `true`, so a
/// partial is never removed unless its owner is provably gone.
pub fn pid_alive(pid: u32) -> bool {
    if pid == std::process::id() {
        return true;
    }
    if cfg!(target_os = "linux") && Path::new("/proc/self").exists() {
        Path::new("/proc").join(pid.to_string()).exists()
    } else {
        true
    }
}

/// The parent directory and file name of `target` (`.` for a bare name).
pub fn split(target: &Path) -> (PathBuf, String) {
    let parent = target
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .to_path_buf();
    let name = target
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    (parent, name)
}

/// `.NAME.partial-PID` next to `target`.
pub fn partial_path(target: &Path, pid: u32) -> PathBuf {
    let (parent, name) = split(target);
    parent.join(format!(".{name}.partial-{pid}"))
}

/// `.NAME.old-PID` next to `target`.
pub fn old_path(target: &Path, pid: u32) -> PathBuf {
    let (parent, name) = split(target);
    parent.join(format!(".{name}.old-{pid}"))
}

/// `.NAME.tmp-PID` in `dir`: the temporary file through which [`write_atomic`] writes
/// `dir/NAME` (what [`sweep_temp_pid`] recognises).
pub fn temp_path(dir: &Path, name: &str, pid: u32) -> PathBuf {
    dir.join(format!(".{name}.tmp-{pid}"))
}

/// Why [`write_atomic`] failed: the path it failed on (the temporary file, or `dir/NAME` for
/// the rename) and the error; shown as `PATH: ERROR`.
#[derive(Debug, thiserror::Error)]
#[error("{}: {source}", .path.display())]
pub struct WriteError {
    /// The path the failing step worked on.
    pub path: PathBuf,
    /// The error.
    pub source: io::Error,
}

/// Replaces the file `dir/name` with `bytes` in one step: writes them to [`temp_path`] (this
/// process's PID), syncs that file to disk, then renames it over `dir/name`. A reader, or a
/// run after a crash, finds the old file or the new one, never a part of one; a temporary file
/// left by a process that died is removed by the next sweep that opens `dir`. On an error the
/// temporary file is removed. Used for the files written in place into an existing directory
/// (a sweep's files, `report.html`); a run's directory is made atomic as a whole instead
/// ([`super::OutputDir`]).
pub fn write_atomic(dir: &Path, name: &str, bytes: &[u8]) -> Result<(), WriteError> {
    use std::io::Write;
    let tmp = temp_path(dir, name, std::process::id());
    let path = dir.join(name);
    let fail = |at: &Path, source: io::Error| {
        let _ = std::fs::remove_file(&tmp);
        WriteError {
            path: at.to_path_buf(),
            source,
        }
    };
    let mut f = std::fs::File::create(&tmp).map_err(|e| fail(&tmp, e))?;
    f.write_all(bytes).map_err(|e| fail(&tmp, e))?;
    f.sync_all().map_err(|e| fail(&tmp, e))?;
    drop(f);
    std::fs::rename(&tmp, &path).map_err(|e| fail(&path, e))
}

/// Removes the partials of `target` whose process is gone (`alive` says which are not):
/// `.NAME.partial-PID` directories are deleted; a `.NAME.old-PID` is renamed back to `NAME` if
/// `NAME` is missing (its process died between the two renames of [`replace`]), else deleted.
/// Returns one line per action, for stderr.
pub fn clean_stale(target: &Path, alive: &dyn Fn(u32) -> bool) -> Vec<String> {
    let (parent, name) = split(target);
    let mut said = Vec::new();
    let Ok(rd) = std::fs::read_dir(&parent) else {
        return said;
    };
    let partial = format!(".{name}.partial-");
    let old = format!(".{name}.old-");
    let mut found: Vec<(String, bool, u32)> = Vec::new();
    for e in rd.flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        let (is_old, pid) = if let Some(p) = n.strip_prefix(&partial) {
            (false, p)
        } else if let Some(p) = n.strip_prefix(&old) {
            (true, p)
        } else {
            continue;
        };
        let Ok(pid) = pid.parse::<u32>() else {
            continue;
        };
        if !e.file_type().is_ok_and(|t| t.is_dir()) || alive(pid) {
            continue;
        }
        found.push((n, is_old, pid));
    }
    found.sort();
    for (n, is_old, pid) in found {
        let p = parent.join(&n);
        if is_old && std::fs::symlink_metadata(target).is_err() {
            if std::fs::rename(&p, target).is_ok() {
                said.push(format!(
                    "restored {} from {} (process {pid}, which was replacing it, no longer exists)",
                    target.display(),
                    p.display()
                ));
            }
            continue;
        }
        if std::fs::remove_dir_all(&p).is_ok() {
            said.push(format!(
                "removed {}, left by process {pid}, which no longer exists",
                p.display()
            ));
        }
    }
    said
}

/// [`clean_stale`] with [`pid_alive`], each line printed on stderr.
pub fn clean_stale_and_say(target: &Path) {
    for line in clean_stale(target, &pid_alive) {
        eprintln!("{line}");
    }
}

/// The file-system steps of [`replace`].
pub trait Steps {
    /// `rename(2)`.
    fn rename(&mut self, from: &Path, to: &Path) -> io::Result<()>;
    /// Deletes a directory tree.
    fn remove_dir_all(&mut self, path: &Path) -> io::Result<()>;
}

/// The real file system.
pub struct RealFs;

impl Steps for RealFs {
    fn rename(&mut self, from: &Path, to: &Path) -> io::Result<()> {
        std::fs::rename(from, to)
    }
    fn remove_dir_all(&mut self, path: &Path) -> io::Result<()> {
        std::fs::remove_dir_all(path)
    }
}

/// Puts the complete directory `partial` under the name `target`, replacing what is there:
/// 1. `target` -> `old` (if `target` exists); 2. `partial` -> `target`; 3. delete `old`.
///
/// A failure at 1 leaves everything as it was; at 2, `old` is renamed back; at 3, the old
/// output stays at `old` (a warning; [`clean_stale`] removes it on the next write). A kill at
/// any instant leaves `target` complete (old or new), except between steps 1 and 2, where the
/// old output is complete at `old` and [`clean_stale`] puts it back. Returns warnings.
pub fn replace(
    fs: &mut dyn Steps,
    partial: &Path,
    target: &Path,
    old: &Path,
) -> io::Result<Vec<String>> {
    let exists = std::fs::symlink_metadata(target).is_ok();
    if !exists {
        fs.rename(partial, target)?;
        return Ok(Vec::new());
    }
    fs.rename(target, old)?;
    if let Err(e) = fs.rename(partial, target) {
        if let Err(back) = fs.rename(old, target) {
            return Err(io::Error::new(
                e.kind(),
                format!(
                    "{e}; and putting the old output back failed too ({back}): it is complete at {}",
                    old.display()
                ),
            ));
        }
        return Err(e);
    }
    match fs.remove_dir_all(old) {
        Ok(()) => Ok(Vec::new()),
        Err(e) => Ok(vec![format!(
            "could not delete the replaced output {} ({e}); the next write to {} removes it",
            old.display(),
            target.display()
        )]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Real steps that stop at step `fail_at`: `crash` makes that step and every later one fail
    /// without touching anything (the process died there); otherwise only that step fails.
    struct Faulty {
        n: usize,
        fail_at: usize,
        crash: bool,
    }

    impl Faulty {
        fn step(&mut self) -> io::Result<()> {
            let n = self.n;
            self.n += 1;
            if n == self.fail_at || (self.crash && n > self.fail_at) {
                return Err(io::Error::other(format!("injected failure at step {n}")));
            }
            Ok(())
        }
    }

    impl Steps for Faulty {
        fn rename(&mut self, from: &Path, to: &Path) -> io::Result<()> {
            self.step()?;
            std::fs::rename(from, to)
        }
        fn remove_dir_all(&mut self, path: &Path) -> io::Result<()> {
            self.step()?;
            std::fs::remove_dir_all(path)
        }
    }

    fn output(dir: &Path, tag: &str) {
        std::fs::create_dir_all(dir.join("plots")).unwrap();
        std::fs::write(dir.join("a.csv"), tag).unwrap();
        std::fs::write(dir.join("plots/p.svg"), tag).unwrap();
    }

    /// "old", "new" or a description of what is wrong.
    fn which(dir: &Path) -> String {
        let a = std::fs::read_to_string(dir.join("a.csv"));
        let p = std::fs::read_to_string(dir.join("plots/p.svg"));
        match (a, p) {
            (Ok(a), Ok(p)) if a == p => a,
            other => format!("incomplete: {other:?}"),
        }
    }

    #[test]
    fn every_failure_point_leaves_a_complete_old_or_new_output() {
        // Three steps (two renames and a delete); fail_at 3 is the run without failure.
        for crash in [false, true] {
            for fail_at in 0..4 {
                let t = tempfile::tempdir().unwrap();
                let target = t.path().join("out");
                let partial = partial_path(&target, 4242);
                let old = old_path(&target, 4242);
                output(&target, "old");
                output(&partial, "new");
                let mut fs = Faulty {
                    n: 0,
                    fail_at,
                    crash,
                };
                let r = replace(&mut fs, &partial, &target, &old);
                let ctx = format!("crash {crash} fail_at {fail_at}: {r:?}");
                match (crash, fail_at) {
                    (_, 0) => {
                        assert!(r.is_err(), "{ctx}");
                        assert_eq!(which(&target), "old", "{ctx}");
                    }
                    (false, 1) => {
                        // The new one could not go in: the old one is back.
                        assert!(r.is_err(), "{ctx}");
                        assert_eq!(which(&target), "old", "{ctx}");
                        assert!(!old.exists(), "{ctx}");
                    }
                    (true, 1) => {
                        // Died between the renames: the old one is complete aside.
                        assert!(!target.exists(), "{ctx}");
                        assert_eq!(which(&old), "old", "{ctx}");
                    }
                    (_, 2) => {
                        assert_eq!(r.as_ref().map(Vec::len).ok(), Some(1), "{ctx}");
                        assert_eq!(which(&target), "new", "{ctx}");
                        assert_eq!(which(&old), "old", "{ctx}");
                    }
                    (_, _) => {
                        assert_eq!(r.as_ref().map(Vec::len).ok(), Some(0), "{ctx}");
                        assert_eq!(which(&target), "new", "{ctx}");
                        assert!(!old.exists() && !partial.exists(), "{ctx}");
                    }
                }
                // Recovery on the next write (process 4242 is gone): the name holds a complete
                // output and nothing is left beside it.
                let said = clean_stale(&target, &|_| false);
                let w = which(&target);
                assert!(
                    w == "old" || w == "new",
                    "{ctx}: after recovery {w} ({said:?})"
                );
                let left: Vec<String> = std::fs::read_dir(t.path())
                    .unwrap()
                    .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                    .collect();
                assert_eq!(left, ["out"], "{ctx}: {said:?}");
            }
        }
    }

    #[test]
    fn a_missing_target_is_a_single_rename() {
        let t = tempfile::tempdir().unwrap();
        let target = t.path().join("out");
        let partial = partial_path(&target, 7);
        output(&partial, "new");
        let mut fs = Faulty {
            n: 0,
            fail_at: 99,
            crash: false,
        };
        replace(&mut fs, &partial, &target, &old_path(&target, 7)).unwrap();
        assert_eq!(fs.n, 1);
        assert_eq!(which(&target), "new");
    }

    #[test]
    fn live_partials_are_kept_and_dead_ones_removed() {
        let t = tempfile::tempdir().unwrap();
        let target = t.path().join("out");
        output(&target, "cur");
        output(&partial_path(&target, 10), "x");
        output(&partial_path(&target, 11), "x");
        output(&old_path(&target, 12), "x");
        // Someone else's directory with a similar name is not a partial.
        std::fs::create_dir(t.path().join(".out.partial-abc")).unwrap();
        let said = clean_stale(&target, &|pid| pid == 11);
        assert_eq!(said.len(), 2, "{said:?}");
        assert!(!partial_path(&target, 10).exists());
        assert!(partial_path(&target, 11).exists());
        assert!(!old_path(&target, 12).exists());
        assert!(t.path().join(".out.partial-abc").exists());
        assert_eq!(which(&target), "cur");
    }

    #[test]
    fn only_kairos_outputs_are_replaceable() {
        let t = tempfile::tempdir().unwrap();
        let d = t.path().join("run");
        std::fs::create_dir_all(d.join("plots")).unwrap();
        std::fs::write(d.join("trace.csv"), "t\n").unwrap();
        std::fs::write(d.join("plots/x.svg"), "").unwrap();
        std::fs::write(d.join("position.svg"), "").unwrap();
        std::fs::write(d.join("joint2_trajectory.png"), "").unwrap();
        let manifest = |generator: &str| {
            format!(r#"{{"generator": "{generator}", "files_sha256": {{"trace.csv": "00"}}}}"#)
        };
        std::fs::write(d.join("manifest.json"), manifest("kairos")).unwrap();
        check_replaceable(&d).unwrap();
        std::fs::write(d.join("manifest.json"), manifest("other")).unwrap();
        assert!(check_replaceable(&d).unwrap_err().0.contains("generator"));
        std::fs::write(d.join("manifest.json"), manifest("kairos")).unwrap();
        std::fs::write(d.join("notes.txt"), "mine").unwrap();
        let e = check_replaceable(&d).unwrap_err().0;
        assert!(
            e.contains("notes.txt") && e.contains(&d.display().to_string()),
            "{e}"
        );
        std::fs::remove_file(d.join("notes.txt")).unwrap();
        // A picture of the user's next to a kairos plot.
        std::fs::write(d.join("diagram.svg"), "").unwrap();
        assert!(check_replaceable(&d).unwrap_err().0.contains("diagram.svg"));
        std::fs::remove_file(d.join("diagram.svg")).unwrap();
        std::fs::create_dir(d.join("plots/sub")).unwrap();
        assert!(check_replaceable(&d).unwrap_err().0.contains("plots/sub/"));
        // A sweep in progress: sweep.json and its own files, temporary ones included.
        let s = t.path().join("sweep");
        std::fs::create_dir(&s).unwrap();
        std::fs::write(s.join(".sweep.json.tmp-99"), "").unwrap();
        check_replaceable(&s).unwrap();
        std::fs::write(s.join("sweep.json"), r#"{"format": "kairos.sweep.v1"}"#).unwrap();
        std::fs::write(s.join("runs.jsonl"), "").unwrap();
        check_replaceable(&s).unwrap();
        std::fs::write(s.join(".runs.jsonl.tmp-x"), "").unwrap();
        assert!(
            check_replaceable(&s)
                .unwrap_err()
                .0
                .contains(".runs.jsonl.tmp-x")
        );
        // Not a directory.
        assert!(check_replaceable(&d.join("trace.csv")).is_err());
    }

    #[test]
    fn the_guard_protects_ancestors_and_referenced_files() {
        let t = tempfile::tempdir().unwrap();
        let proj = t.path().join("proj");
        std::fs::create_dir_all(proj.join("robots")).unwrap();
        std::fs::write(proj.join("robots/arm.urdf"), "<robot/>").unwrap();
        std::fs::create_dir_all(proj.join("out")).unwrap();
        let scen = proj.join("s.toml");
        let g = Guard::for_scenario(
            &scen,
            &proj,
            "[plant]\nurdf = \"robots/arm.urdf\"\nname = \"out\"\n",
        );
        assert!(g.check(&proj).is_err());
        assert!(g.check(t.path()).is_err());
        let e = g.check(&proj.join("robots")).unwrap_err().0;
        assert!(e.contains("robots/arm.urdf"), "{e}");
        // `out` names a directory, not a file: not a reference.
        g.check(&proj.join("out")).unwrap();
        assert!(g.check(Path::new("/")).is_err());
    }
}
