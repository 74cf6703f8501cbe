//! The resume store: a sweep directory and its files. Each `runs.jsonl` row ends with the
//! SHA-256 of its own bytes ([`with_checksum`]) and is checked against the sweep when read back
//! ([`read_rows`]: a torn last line is cut off, an altered or foreign line refused). A directory
//! is opened only if it is new, empty, or holds this very sweep ([`open_dir`]). Every whole file
//! is written atomically ([`safety::write_atomic`]) and `manifest.json` last
//! ([`write_results`]), so a directory is complete exactly when it has its manifest.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use serde_json::Value;

use super::SweepError;
use super::aggregate::aggregate;
use super::plan::Meta;
use super::seeds::Shard;
use crate::output::safety;
use crate::output::{record_bytes, sha256_hex};

/// The member a `runs.jsonl` line ends with: `,"sha256":"<64 hex digits>"}`.
const CHECKSUM_PREFIX: &str = ",\"sha256\":\"";

/// Appends the checksum member to the compact JSON object `body` (`{...}`): the line becomes
/// `body` without its closing `}`, then `,"sha256":"<hex>"}`, where `<hex>` is the lower-case
/// SHA-256 of the bytes of `body`. The hash covers the exact bytes written (no float is
/// parsed back and printed again), so the check is exact.
pub fn with_checksum(body: &str) -> String {
    let sum = sha256_hex(body.as_bytes());
    let open = body.strip_suffix('}').unwrap_or(body);
    format!("{open}{CHECKSUM_PREFIX}{sum}\"}}")
}

/// Why a `runs.jsonl` line fails its checksum (`verify_checksum`).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ChecksumError {
    /// The line does not end in a checksum.
    #[error("it has no `sha256` checksum at its end (docs/sweeps.md)")]
    Missing,
    /// The checksum is not the line's.
    #[error(
        "its sha256 {got} does not match the SHA-256 of the rest of the line ({want}): the line was altered"
    )]
    Mismatch {
        /// The checksum written.
        got: String,
        /// The SHA-256 of the rest of the line.
        want: String,
    },
}

/// Checks the checksum of a `runs.jsonl` line ([`with_checksum`]).
fn verify_checksum(line: &str) -> Result<(), ChecksumError> {
    let Some(i) = line.rfind(CHECKSUM_PREFIX) else {
        return Err(ChecksumError::Missing);
    };
    let got = &line[i + CHECKSUM_PREFIX.len()..];
    let got = got.strip_suffix("\"}").unwrap_or(got);
    let body = format!("{}}}", &line[..i]);
    let want = sha256_hex(body.as_bytes());
    if got != want {
        return Err(ChecksumError::Mismatch {
            got: got.to_string(),
            want,
        });
    }
    Ok(())
}

/// `runs.jsonl` lines by (point, replication).
pub type Rows = BTreeMap<(u64, u64), String>;

/// The I/O error `source` on `path` (shown as `PATH: ERROR`).
pub(super) fn io_err(path: &Path, source: std::io::Error) -> SweepError {
    SweepError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Why a line of `runs.jsonl` is not a row of this sweep.
#[derive(Debug, thiserror::Error)]
pub enum RowFault {
    /// The line is not UTF-8.
    #[error("{0}")]
    NotUtf8(std::str::Utf8Error),
    /// The line is not JSON.
    #[error("not JSON: {0}")]
    NotJson(serde_json::Error),
    /// The row has no `point`.
    #[error("no `point`")]
    NoPoint,
    /// The row has no `replication`.
    #[error("no `replication`")]
    NoReplication,
    /// The point or replication is not one of this sweep's.
    #[error(
        "point {point} replication {replication} is outside this sweep ({points} points x {runs} runs)"
    )]
    Outside {
        /// The row's point.
        point: u64,
        /// The row's replication.
        replication: u64,
        /// The sweep's grid points.
        points: u64,
        /// The sweep's runs per point.
        runs: u64,
    },
    /// The row's `run_index` is not the one derived for its point and replication.
    #[error("point {point} replication {replication}: run_index differs from the derivation")]
    RunIndex {
        /// The row's point.
        point: u64,
        /// The row's replication.
        replication: u64,
    },
    /// The row's `grid` is not its point's values in `sweep.json`.
    #[error("point {point} replication {replication}: grid values differ from sweep.json")]
    Grid {
        /// The row's point.
        point: u64,
        /// The row's replication.
        replication: u64,
    },
    /// The row's `status` is neither `ok` nor `failed`.
    #[error("point {point} replication {replication}: bad `status`")]
    Status {
        /// The row's point.
        point: u64,
        /// The row's replication.
        replication: u64,
    },
}

/// Why a sweep's `runs.jsonl` is refused (bad input: it was not written by this sweep, or was
/// altered).
#[derive(Debug, thiserror::Error)]
pub enum RowsError {
    /// `runs.jsonl` is a device, a FIFO or a directory; nothing was read.
    #[error(
        "{} is not a regular file; a sweep's runs.jsonl is one (nothing was read)",
        .path.display()
    )]
    NotAFile {
        /// The file.
        path: PathBuf,
    },
    /// `runs.jsonl` is larger than this sweep's rows can be ([`MAX_ROW_BYTES`] per run);
    /// nothing was read.
    #[error(
        "{} is {} bytes, more than this sweep's {} runs can have written ({limit} bytes at {max_row} bytes per row, docs/limits.md); nothing was read",
        .path.display(),
        .len,
        .runs,
        max_row = MAX_ROW_BYTES
    )]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its length in bytes.
        len: u64,
        /// The runs of the sweep.
        runs: u64,
        /// The largest length accepted, in bytes.
        limit: u64,
    },
    /// A whole line fails its checksum.
    #[error(
        "{} line {line}: {source}; remove the line to have that run redone",
        .path.display()
    )]
    Checksum {
        /// The file.
        path: PathBuf,
        /// The 1-based line number.
        line: usize,
        /// How the checksum fails.
        source: ChecksumError,
    },
    /// A line other than the last is not a row of this sweep.
    #[error(
        "{} line {line} is corrupt or belongs to another sweep: {fault}",
        .path.display()
    )]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// The 1-based line number.
        line: usize,
        /// What is wrong with it.
        #[source]
        fault: RowFault,
    },
    /// A row of a sharded sweep's directory is another shard's.
    #[error(
        "{}: point {point} replication {replication} is not in this shard",
        .path.display()
    )]
    NotInShard {
        /// The file.
        path: PathBuf,
        /// The row's point.
        point: u64,
        /// The row's replication.
        replication: u64,
    },
}

/// Why a sweep's output directory is not opened (bad input: nothing was run).
#[derive(Debug, thiserror::Error)]
pub enum DirError {
    /// The output path exists and is not a directory.
    #[error("{} exists and is not a directory", .path.display())]
    NotADirectory {
        /// The output path.
        path: PathBuf,
    },
    /// Its `sweep.json` does not parse.
    #[error(
        "{}: not a kairos sweep description ({source}); pass --force to replace the directory",
        .path.display()
    )]
    NotASweep {
        /// The `sweep.json`.
        path: PathBuf,
        /// The parse error.
        source: serde_json::Error,
    },
    /// It holds another sweep (another sweep id).
    #[error(
        "{} holds a different sweep (the scenario, --set, the grid, --seed, the seed mode or the kairos version changed); nothing was run. Use another --out, or --force to discard it",
        .dir.display()
    )]
    DifferentSweep {
        /// The directory.
        dir: PathBuf,
    },
    /// It holds another shard of this sweep, or the whole sweep when a shard runs (or the
    /// reverse).
    #[error(
        "{} holds {} but this command runs {}; use another --out",
        .dir.display(),
        show_shard(*.held),
        show_shard(*.wanted)
    )]
    OtherShard {
        /// The directory.
        dir: PathBuf,
        /// The shard it holds (`None`: the whole sweep).
        held: Option<Shard>,
        /// The shard this command runs.
        wanted: Option<Shard>,
    },
    /// It holds more runs per point than this command asks for.
    #[error(
        "{} holds a sweep with {held} runs per point; --runs {wanted} would drop runs (raise --runs, or use another --out)",
        .dir.display()
    )]
    FewerRuns {
        /// The directory.
        dir: PathBuf,
        /// Its runs per point.
        held: u64,
        /// This command's runs per point.
        wanted: u64,
    },
    /// It has no `sweep.json` and holds something else than a dead sweep's temporary files.
    #[error(
        "output directory {} exists and is not a sweep directory (it holds {holds}); nothing was run. Use another --out{}",
        .dir.display(),
        if *.force { "" } else { ", or --force to replace it if kairos wrote it" }
    )]
    Foreign {
        /// The directory.
        dir: PathBuf,
        /// The first name in it (byte order) that is not a dead sweep's temporary file.
        holds: String,
        /// Whether `--force` was given (then the hint to pass it is left out).
        force: bool,
    },
    /// The directory cannot be created.
    #[error(
        "cannot create the output directory {}: {source} (nothing was written)",
        .dir.display()
    )]
    Create {
        /// The directory.
        dir: PathBuf,
        /// The error.
        source: std::io::Error,
    },
}

/// `shard I/N`, or `the whole sweep` for none.
fn show_shard(s: Option<Shard>) -> String {
    s.map_or("the whole sweep".to_string(), |s| {
        format!("shard {}/{}", s.index, s.count)
    })
}

/// Why a `runs.jsonl` row is not accepted.
enum RowError {
    /// Not a row (a torn write, when it is the last line).
    Bad(RowFault),
    /// A whole row whose checksum does not match: refused wherever it is.
    Checksum(ChecksumError),
}

impl From<RowFault> for RowError {
    fn from(f: RowFault) -> Self {
        RowError::Bad(f)
    }
}

/// Checks one `runs.jsonl` row against the sweep and returns its (point, replication).
fn validate_row(meta: &Meta, line: &str) -> Result<(u64, u64), RowError> {
    let v: Value = serde_json::from_str(line).map_err(RowFault::NotJson)?;
    verify_checksum(line).map_err(RowError::Checksum)?;
    let g = v["point"].as_u64().ok_or(RowFault::NoPoint)?;
    let k = v["replication"].as_u64().ok_or(RowFault::NoReplication)?;
    let (point, replication) = (g, k);
    if g >= meta.points || k >= meta.runs_per_point {
        return Err(RowFault::Outside {
            point,
            replication,
            points: meta.points,
            runs: meta.runs_per_point,
        }
        .into());
    }
    if v["run_index"].as_u64() != Some(meta.run_index(g, k)) {
        return Err(RowFault::RunIndex { point, replication }.into());
    }
    if v["grid"] != Value::Object(meta.point_grid(g)) {
        return Err(RowFault::Grid { point, replication }.into());
    }
    match v["status"].as_str() {
        Some("ok") | Some("failed") => {}
        _ => return Err(RowFault::Status { point, replication }.into()),
    }
    Ok((g, k))
}

/// The longest `runs.jsonl` row a sweep is assumed to write: 1 MiB (a row is one run's key and
/// flattened metrics; the largest bundled sweep writes a few kB per row).
pub const MAX_ROW_BYTES: u64 = 1024 * 1024;

/// The size a sweep's `runs.jsonl` may have: [`MAX_ROW_BYTES`] per planned run, at least
/// 64 MiB.
fn runs_jsonl_limit(meta: &Meta) -> u64 {
    meta.total_runs
        .saturating_mul(MAX_ROW_BYTES)
        .max(64 * 1024 * 1024)
}

/// Reads `runs.jsonl`. A torn or unparsable *last* line is reported by the returned length of
/// the good prefix; an invalid line elsewhere is an error.
pub(super) fn read_rows(meta: &Meta, path: &Path) -> Result<(Rows, u64, bool), SweepError> {
    let mut text = Vec::new();
    match std::fs::metadata(path) {
        Ok(md) => {
            // Checked before reading: a device or FIFO (`runs.jsonl -> /dev/zero`) or a file
            // far larger than the sweep's own rows could be is refused, not read into memory.
            let limit = runs_jsonl_limit(meta);
            if !md.is_file() {
                return Err(RowsError::NotAFile {
                    path: path.to_path_buf(),
                }
                .into());
            }
            if md.len() > limit {
                return Err(RowsError::TooLarge {
                    path: path.to_path_buf(),
                    len: md.len(),
                    runs: meta.total_runs,
                    limit,
                }
                .into());
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((Rows::new(), 0, false)),
        Err(e) => return Err(io_err(path, e)),
    }
    match std::fs::File::open(path) {
        Ok(f) => {
            f.take(runs_jsonl_limit(meta))
                .read_to_end(&mut text)
                .map_err(|e| io_err(path, e))?;
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((Rows::new(), 0, false)),
        Err(e) => return Err(io_err(path, e)),
    }
    let mut rows = Rows::new();
    let mut good = 0usize;
    let mut torn = false;
    let mut start = 0usize;
    let mut line_no = 0;
    while start < text.len() {
        line_no += 1;
        let end = text[start..].iter().position(|&b| b == b'\n');
        let (line, next) = match end {
            Some(e) => (&text[start..start + e], start + e + 1),
            None => (&text[start..], text.len()),
        };
        let is_last = next >= text.len();
        let parsed = std::str::from_utf8(line)
            .map_err(|e| RowError::Bad(RowFault::NotUtf8(e)))
            .and_then(|s| validate_row(meta, s).map(|gk| (gk, s.to_string())));
        match parsed {
            Ok((gk, s)) if end.is_some() => {
                rows.entry(gk).or_insert(s);
                good = next;
            }
            // No newline: the process died while writing this line.
            Ok(_) => torn = true,
            Err(RowError::Checksum(source)) => {
                return Err(RowsError::Checksum {
                    path: path.to_path_buf(),
                    line: line_no,
                    source,
                }
                .into());
            }
            Err(RowError::Bad(_)) if is_last => torn = true,
            Err(RowError::Bad(fault)) => {
                return Err(RowsError::Corrupt {
                    path: path.to_path_buf(),
                    line: line_no,
                    fault,
                }
                .into());
            }
        }
        start = next;
    }
    Ok((rows, good as u64, torn))
}

/// Opens `out` for the sweep `meta`: a missing directory is created; an existing one is resumed
/// only if its `sweep.json` describes this very sweep (same sweep id and shard, no more runs per
/// point than `meta`), or if it is empty or holds only a dead sweep's temporary files; anything
/// else is refused before a run starts. Temporary files of dead processes are removed.
/// (`force` only changes the hint of the refusal: the caller has staged a fresh directory
/// then.)
pub(super) fn open_dir(out: &Path, meta: &Meta, force: bool) -> Result<(), SweepError> {
    let meta_path = out.join("sweep.json");
    if out.exists() {
        if !out.is_dir() {
            return Err(DirError::NotADirectory {
                path: out.to_path_buf(),
            }
            .into());
        }
        // A `sweep.json` that is not a regular file (a FIFO would block this read) is no
        // sweep's: the directory is then refused as holding a file kairos did not write.
        let read = crate::output::chart::read_run_file(
            &meta_path,
            crate::output::chart::MAX_JSON_READ_BACK,
        );
        match read {
            Ok(Some(bytes)) => {
                let old: Meta =
                    serde_json::from_slice(&bytes).map_err(|source| DirError::NotASweep {
                        path: meta_path.clone(),
                        source,
                    })?;
                let dir = out.to_path_buf();
                if old.sweep_id != meta.sweep_id {
                    return Err(DirError::DifferentSweep { dir }.into());
                }
                if old.shard != meta.shard {
                    return Err(DirError::OtherShard {
                        dir,
                        held: old.shard,
                        wanted: meta.shard,
                    }
                    .into());
                }
                if old.runs_per_point > meta.runs_per_point {
                    return Err(DirError::FewerRuns {
                        dir,
                        held: old.runs_per_point,
                        wanted: meta.runs_per_point,
                    }
                    .into());
                }
            }
            _ => {
                // No sweep.json: an empty directory, or a sweep that died before its first
                // sweep.json was in place (its temporary files only).
                let mut names: Vec<(String, bool)> = Vec::new();
                for e in std::fs::read_dir(out).map_err(|e| io_err(out, e))? {
                    let e = e.map_err(|e| io_err(out, e))?;
                    let is_file = e.file_type().is_ok_and(|t| t.is_file());
                    names.push((e.file_name().to_string_lossy().into_owned(), is_file));
                }
                names.sort();
                if let Some((n, _)) = names
                    .iter()
                    .find(|(n, f)| !*f || safety::sweep_temp_pid(n).is_none())
                {
                    return Err(DirError::Foreign {
                        dir: out.to_path_buf(),
                        holds: n.clone(),
                        force,
                    }
                    .into());
                }
            }
        }
        clean_sweep_temps(out);
    }
    std::fs::create_dir_all(out).map_err(|source| DirError::Create {
        dir: out.to_path_buf(),
        source,
    })?;
    Ok(())
}

/// The rows of a sweep being resumed ([`read_rows`]); a torn last line is cut off the file, so
/// that the rows appended next start on a line of their own.
pub(super) fn resume_rows(meta: &Meta, runs_path: &Path) -> Result<Rows, SweepError> {
    let (rows, good_len, torn) = read_rows(meta, runs_path)?;
    if torn {
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(runs_path)
            .map_err(|e| io_err(runs_path, e))?;
        f.set_len(good_len).map_err(|e| io_err(runs_path, e))?;
    }
    Ok(rows)
}

/// Writes the sweep's identity (`sweep.json`) and its resolved base scenario into `out`; when
/// runs are still to do (`complete` false), removes `manifest.json` and the aggregates, so the
/// directory reads as incomplete until [`write_results`] has written them again.
pub(super) fn write_identity(
    out: &Path,
    meta: &Meta,
    resolved_toml: &str,
    complete: bool,
) -> Result<(), SweepError> {
    safety::write_atomic(out, "sweep.json", &record_bytes(meta))?;
    safety::write_atomic(out, "scenario.resolved.toml", resolved_toml.as_bytes())?;
    if !complete {
        for f in ["manifest.json", "aggregate.csv", "aggregate.json"] {
            let _ = std::fs::remove_file(out.join(f));
        }
    }
    Ok(())
}

/// Removes the sweep's temporary files (`.runs.jsonl.tmp-PID`, ...) in `dir` left by processes
/// that no longer exist (one line on stderr each).
fn clean_sweep_temps(dir: &Path) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    let mut dead: Vec<PathBuf> = rd
        .flatten()
        .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
        .filter(|e| {
            safety::sweep_temp_pid(&e.file_name().to_string_lossy())
                .is_some_and(|pid| !safety::pid_alive(pid))
        })
        .map(|e| e.path())
        .collect();
    dead.sort();
    for p in dead {
        if std::fs::remove_file(&p).is_ok() {
            eprintln!(
                "removed {}, left by a process that no longer exists",
                p.display()
            );
        }
    }
}

pub(super) fn count_failed(rows: &Rows) -> u64 {
    rows.values()
        .filter(|l| l.contains("\"status\":\"failed\""))
        .count() as u64
}

/// A sweep directory's `manifest.json`.
#[derive(Debug, serde::Serialize)]
struct Manifest<'a> {
    /// The kairos version that wrote it.
    kairos_version: &'static str,
    /// The sweep's id.
    sweep_id: &'a str,
    /// The shard the directory holds (`null`: the whole sweep).
    shard: Option<Shard>,
    /// [`safety::GENERATOR`].
    generator: &'static str,
    /// The directory's runs.
    runs: RunCounts,
    /// The SHA-256 of each other file, by name.
    files_sha256: BTreeMap<&'a str, String>,
    /// What the file means.
    note: &'static str,
}

/// The runs of a sweep directory.
#[derive(Debug, serde::Serialize)]
struct RunCounts {
    /// All of them.
    total: usize,
    /// Those with `"status": "ok"`.
    ok: u64,
    /// Those with `"status": "failed"`.
    failed: u64,
}

/// Writes canonical `runs.jsonl`, the aggregates (whole sweep only) and `manifest.json`.
/// Returns whether aggregates were written.
pub(super) fn write_results(
    out: &Path,
    meta: &Meta,
    resolved_toml: &str,
    rows: &Rows,
) -> Result<bool, SweepError> {
    let mut runs = String::new();
    for line in rows.values() {
        runs.push_str(line);
        runs.push('\n');
    }
    let meta_bytes = record_bytes(meta);
    let mut files: Vec<(&str, Vec<u8>)> = vec![
        ("runs.jsonl", runs.into_bytes()),
        ("scenario.resolved.toml", resolved_toml.as_bytes().to_vec()),
        ("sweep.json", meta_bytes),
    ];
    let aggregated = !meta.is_sharded();
    if aggregated {
        let (csv, json) = aggregate(meta, rows)?;
        files.push(("aggregate.csv", csv));
        files.push(("aggregate.json", json));
    }
    files.sort_by(|a, b| a.0.cmp(b.0));
    let mut files_sha256 = BTreeMap::new();
    for (name, bytes) in &files {
        safety::write_atomic(out, name, bytes)?;
        files_sha256.insert(*name, sha256_hex(bytes));
    }
    let failed = count_failed(rows);
    let manifest = Manifest {
        kairos_version: env!("CARGO_PKG_VERSION"),
        sweep_id: &meta.sweep_id,
        shard: meta.shard,
        generator: safety::GENERATOR,
        runs: RunCounts {
            total: rows.len(),
            ok: rows.len() as u64 - failed,
            failed,
        },
        files_sha256,
        note: "written last: a sweep directory is complete when this file exists; no wall-clock time, host or thread count is recorded",
    };
    safety::write_atomic(out, "manifest.json", &record_bytes(&manifest))?;
    Ok(aggregated)
}
