//! `kairos merge`: the directories of the shards of one sweep, checked to be shards of the same
//! sweep that together hold every run, combined into exactly the files a single-machine sweep
//! writes.

use std::path::{Path, PathBuf};

use super::plan::Meta;
use super::store::{Rows, count_failed, io_err, read_rows, write_results};
use super::{SweepError, SweepReport};
use crate::output::OutputDir;
use crate::output::safety::Guard;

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
        return Err(SweepError::Input("merge: no directories given".into()));
    }
    let mut meta: Option<Meta> = None;
    let mut resolved: Option<Vec<u8>> = None;
    let mut rows = Rows::new();
    for d in dirs {
        let mp = d.join("sweep.json");
        let bytes = std::fs::read(&mp).map_err(|e| {
            SweepError::Input(format!("{}: not a sweep directory ({e})", d.display()))
        })?;
        let m: Meta = serde_json::from_slice(&bytes)
            .map_err(|e| SweepError::Input(format!("{}: {e}", mp.display())))?;
        let r = std::fs::read(d.join("scenario.resolved.toml"))
            .map_err(|e| io_err(&d.join("scenario.resolved.toml"), e))?;
        if let Some(first) = &meta {
            if m.sweep_id != first.sweep_id || m.runs_per_point != first.runs_per_point {
                return Err(SweepError::Input(format!(
                    "{} belongs to a different sweep than {} (sweep_id or runs per point differ)",
                    d.display(),
                    dirs[0].display()
                )));
            }
            if resolved.as_deref() != Some(r.as_slice()) {
                return Err(SweepError::Input(format!(
                    "{}: scenario.resolved.toml differs from {}",
                    d.display(),
                    dirs[0].display()
                )));
            }
        } else {
            meta = Some(m.clone());
            resolved = Some(r);
        }
        let rp = d.join("runs.jsonl");
        let (got, _, torn) = read_rows(&m, &rp)?;
        if torn {
            return Err(SweepError::Input(format!(
                "{} ends with a torn line: that shard was interrupted; rerun its command to resume it, then merge",
                rp.display()
            )));
        }
        for (gk, line) in got {
            match rows.get(&gk) {
                Some(prev) if *prev != line => {
                    return Err(SweepError::Input(format!(
                        "point {} replication {} differs between directories (nondeterminism or mixed versions)",
                        gk.0, gk.1
                    )));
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
        return Err(SweepError::Input(format!(
            "merge: {} of {} runs are missing (first: point {g} replication {k}); a shard is missing or unfinished (rerun its command to resume it)",
            missing.len(),
            meta.total_runs
        )));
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
