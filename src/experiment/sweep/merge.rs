//! `kairos merge`: the directories of the shards of one sweep, checked to be shards of the same
//! sweep that together hold every run, combined into exactly the files a single-machine sweep
//! writes.

use std::path::{Path, PathBuf};

use super::plan::Meta;
use super::store::{Rows, count_failed, read_rows, write_results};
use super::{SweepError, SweepReport};
use crate::output::OutputDir;
use crate::output::safety::Guard;

/// Why `kairos merge` refuses its input directories (bad input: nothing was written).
#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    /// No directory was given.
    #[error("merge: no directories given")]
    NoDirectories,
    /// An input has no readable `sweep.json`.
    #[error("{}: not a sweep directory ({source})", .dir.display())]
    NotASweep {
        /// The input directory.
        dir: PathBuf,
        /// Why its `sweep.json` cannot be read.
        source: std::io::Error,
    },
    /// An input's `sweep.json` does not parse.
    #[error("{}: {source}", .path.display())]
    BadMeta {
        /// The `sweep.json`.
        path: PathBuf,
        /// The parse error.
        source: serde_json::Error,
    },
    /// An input is another sweep than the first (sweep id or runs per point).
    #[error(
        "{} belongs to a different sweep than {} (sweep_id or runs per point differ)",
        .dir.display(),
        .first.display()
    )]
    DifferentSweep {
        /// The input directory.
        dir: PathBuf,
        /// The first input directory.
        first: PathBuf,
    },
    /// An input's resolved scenario is not the first's.
    #[error(
        "{}: scenario.resolved.toml differs from {}",
        .dir.display(),
        .first.display()
    )]
    ScenarioDiffers {
        /// The input directory.
        dir: PathBuf,
        /// The first input directory.
        first: PathBuf,
    },
    /// An input's `runs.jsonl` ends with a torn line (its shard was interrupted).
    #[error(
        "{} ends with a torn line: that shard was interrupted; rerun its command to resume it, then merge",
        .path.display()
    )]
    Torn {
        /// The `runs.jsonl`.
        path: PathBuf,
    },
    /// Two inputs hold different rows for one run.
    #[error(
        "point {point} replication {replication} differs between directories (nondeterminism or mixed versions)"
    )]
    RunDiffers {
        /// The run's point.
        point: u64,
        /// The run's replication.
        replication: u64,
    },
    /// The inputs together miss runs of the sweep.
    #[error(
        "merge: {missing} of {total} runs are missing (first: point {point} replication {replication}); a shard is missing or unfinished (rerun its command to resume it)"
    )]
    Missing {
        /// The runs missing.
        missing: usize,
        /// The runs of the sweep.
        total: u64,
        /// The first missing run's point.
        point: u64,
        /// The first missing run's replication.
        replication: u64,
    },
}

/// Merges the directories of the shards of one sweep into `out`: exactly the files a
/// single-machine sweep writes (plots aside, which the caller draws).
pub fn merge(dirs: &[PathBuf], out: &Path, force: bool) -> Result<SweepReport, SweepError> {
    let (mut report, dir) = merge_staged(dirs, out, force)?;
    report.dir = dir.commit()?;
    Ok(report)
}

/// [`merge`] but the last step: the merged files are complete in the partial of the returned
/// [`OutputDir`] (`report.dir`), which the caller commits after drawing the plots into it.
pub fn merge_staged(
    dirs: &[PathBuf],
    out: &Path,
    force: bool,
) -> Result<(SweepReport, OutputDir), SweepError> {
    if dirs.is_empty() {
        return Err(MergeError::NoDirectories.into());
    }
    let mut meta: Option<Meta> = None;
    let mut resolved: Option<Vec<u8>> = None;
    let mut rows = Rows::new();
    for d in dirs {
        let mp = d.join("sweep.json");
        let bytes = read_input(d, "sweep.json")?;
        let m: Meta = serde_json::from_slice(&bytes)
            .map_err(|source| MergeError::BadMeta { path: mp, source })?;
        let r = read_input(d, "scenario.resolved.toml")?;
        if let Some(first) = &meta {
            if m.sweep_id != first.sweep_id || m.runs_per_point != first.runs_per_point {
                return Err(MergeError::DifferentSweep {
                    dir: d.clone(),
                    first: dirs[0].clone(),
                }
                .into());
            }
            if resolved.as_deref() != Some(r.as_slice()) {
                return Err(MergeError::ScenarioDiffers {
                    dir: d.clone(),
                    first: dirs[0].clone(),
                }
                .into());
            }
        } else {
            meta = Some(m.clone());
            resolved = Some(r);
        }
        let rp = d.join("runs.jsonl");
        let (got, _, torn) = read_rows(&m, &rp)?;
        if torn {
            return Err(MergeError::Torn { path: rp }.into());
        }
        for (gk, line) in got {
            match rows.get(&gk) {
                Some(prev) if *prev != line => {
                    return Err(MergeError::RunDiffers {
                        point: gk.0,
                        replication: gk.1,
                    }
                    .into());
                }
                _ => {
                    rows.insert(gk, line);
                }
            }
        }
    }
    let mut meta = meta.expect("at least one directory");
    meta.shard = None;
    let missing: Vec<(u64, u64)> = (0..meta.points)
        .flat_map(|g| (0..meta.runs_per_point).map(move |k| (g, k)))
        .filter(|gk| !rows.contains_key(gk))
        .collect();
    if let Some(&(g, k)) = missing.first() {
        return Err(MergeError::Missing {
            missing: missing.len(),
            total: meta.total_runs,
            point: g,
            replication: k,
        }
        .into());
    }
    // Written to a partial that then replaces `out`: a merge is all or nothing, and `--force`
    // replaces only what kairos wrote, never an input directory.
    let mut guard = Guard::base();
    for d in dirs {
        guard.add(d, "an input directory of this merge");
    }
    let dir = OutputDir::create(out, force, &guard)?;
    let resolved = String::from_utf8_lossy(resolved.as_deref().unwrap_or_default()).into_owned();
    write_results(dir.tmp_path(), &meta, &resolved, &rows)?;
    let failed = count_failed(&rows);
    let report = SweepReport {
        dir: dir.tmp_path().to_path_buf(),
        total_runs: meta.total_runs,
        shard_runs: meta.total_runs,
        ran: 0,
        skipped: rows.len() as u64,
        failed,
        aggregated: true,
    };
    Ok((report, dir))
}

/// File `name` of the merge's input directory `dir`: a regular file (a symbolic link is
/// followed; a FIFO would block the merge, a device such as `/dev/zero` never end) of at most
/// [`crate::output::chart::MAX_JSON_READ_BACK`] bytes, else `dir` is not a sweep directory.
fn read_input(dir: &Path, name: &str) -> Result<Vec<u8>, MergeError> {
    use crate::output::chart::{MAX_JSON_READ_BACK, PlotError, read_run_file};
    let path = dir.join(name);
    let source = match read_run_file(&path, MAX_JSON_READ_BACK) {
        Ok(Some(b)) => return Ok(b),
        Ok(None) => std::io::Error::new(std::io::ErrorKind::NotFound, format!("it has no {name}")),
        Err(PlotError::Io { source, .. }) => source,
        Err(e) => std::io::Error::new(std::io::ErrorKind::InvalidInput, e.to_string()),
    };
    Err(MergeError::NotASweep {
        dir: dir.to_path_buf(),
        source,
    })
}
