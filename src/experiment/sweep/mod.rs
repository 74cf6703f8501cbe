//! Parameter sweeps and seeded Monte Carlo: many runs of one scenario, in parallel, resumable,
//! shardable across machines, with byte-identical results (`docs/sweeps.md`, `docs/cluster.md`).
//!
//! A sweep is a scenario, a grid (the Cartesian product of value lists, one list per dotted
//! scenario key) and a number `N` of replications per grid point. [`sweep`] runs it into a
//! directory; [`merge()`] combines the directories of the shards of one sweep.
//!
//! # Guarantees
//! - **Canonical order.** Grid keys are sorted (byte order of the dotted key); grid point `g`
//!   enumerates the product with the *last* key varying fastest, each key's values in the order
//!   listed. `runs.jsonl` rows are in (point, replication) order, and `aggregate.csv` /
//!   `aggregate.json` rows in (point, metric name) order. No file holds wall-clock time, a host
//!   name or a thread count, so the files are byte-identical for any `--jobs`, any sharding
//!   (after [`merge()`]) and any interruption/resume history.
//! - **Seeds (counter-based, [`run_index`]).** Replication `k` of grid point `g` runs with the
//!   master seed `S` (`--seed`, else that point's `simulation.seed`) and the run index
//!   `r = LE-u64(SHA-256("kairos.sweep.v1" || 0x00 || point key || 0x00 || k (u64 LE))[0..8])`,
//!   where the point key is the lines `key=<value as compact JSON>` of that point (keys sorted)
//!   joined by `\n`. Every component stream is then keyed by `(S, r, component key)`
//!   ([`crate::rng`]). So a run's numbers depend only on the master seed, the *values* of its
//!   grid point and `k`: adding values anywhere in a list, adding keys' values, reordering a
//!   list or raising `N` never changes an existing run's numbers (its point *index* may change
//!   when values are inserted before it; appending to the end of the last key's list keeps it).
//!   With `seeds = "common"` in `[sweep]`, `r = k` instead: common random numbers, replication
//!   `k` sees the same streams at every grid point (and `k = 0` equals `kairos run`).
//! - **Resume.** `runs.jsonl` is appended (one `write` per line, then flushed) as runs finish;
//!   the same command again reads it, truncates a torn last line, skips completed runs (failed
//!   runs count as completed: they are deterministic) and runs the rest. The directory's
//!   `sweep.json` identifies the sweep (scenario hash, grid, seeds); a different sweep is refused.
//! - **Shards.** Shard `I` of `N` runs the runs whose global number `g * runs + k` is `I mod N`.
//! - **Failures.** A run that fails (divergence) is a row with `"status": "failed"` and its
//!   `"error"`; it is counted and the sweep goes on. An invalid grid point is an input error
//!   before anything runs.
//!
//! # Parts
//! One job each (`docs/architecture.md`): `seeds` (run indices, shards), `plan` (the grid and
//! its points, each point's scenario checked, the sweep id), `exec` (the runs on a thread pool,
//! the progress bar), `store` (the directory, `runs.jsonl` and its checksums, atomic writes),
//! `aggregate` (statistics per point and metric), `merge` (`kairos merge`) and [`stats`]. This
//! module holds the option, error and report types they share, and runs a sweep with them.

mod aggregate;
mod exec;
mod merge;
mod plan;
mod seeds;
pub mod stats;
mod store;

use std::path::PathBuf;

use serde_json::Value;

use crate::output::safety::{self, Refused, WriteError};
use crate::output::{OutputDir, OutputError};
use crate::scenario::{self, Loaded, ScenarioError};

pub use aggregate::{AggregateError, aggregate};
pub use exec::{flatten_metrics, fmt_eta, fmt_rate};
pub use merge::MergeError;
pub use merge::{merge, merge_staged};
pub use plan::{
    Axis, AxisMeta, GridArgError, GridKeyError, HARD_MAX_POINTS, HARD_MAX_RUNS, MAX_POINTS,
    MAX_RUNS, Meta, Plan, PlanError, SizeLimit, SweepTable, parse_grid_arg, parse_sweep_table,
    plan, sweep_id,
};
pub use seeds::{FORMAT, SeedMode, Shard, ShardError, point_key, run_index};
pub use store::{ChecksumError, DirError, MAX_ROW_BYTES, RowFault, Rows, RowsError, with_checksum};

/// What `kairos sweep` needs.
#[derive(Clone, Debug)]
pub struct SweepOptions {
    /// The scenario file.
    pub scenario: PathBuf,
    /// `--set dotted.key=value` overrides, applied before the grid.
    pub set: Vec<String>,
    /// `--grid key=v1,v2,...` (replaces the same key of `[sweep.grid]`).
    pub grid: Vec<String>,
    /// `--runs N` (else `[sweep] runs`).
    pub runs: Option<u64>,
    /// `--seed` (else each point's `simulation.seed`).
    pub seed: Option<u64>,
    /// `--jobs J` (else `[sweep] jobs`, else the number of CPUs).
    pub jobs: Option<usize>,
    /// Run one shard only (`None` or `count == 1`: the whole sweep).
    pub shard: Option<Shard>,
    /// Output directory.
    pub out: PathBuf,
    /// Replace an existing directory that holds something else than this sweep.
    pub force: bool,
    /// Show a progress bar on stderr.
    pub progress: bool,
    /// `--allow-large`: lift the soft limits (sweep size, and those of every point's scenario).
    pub allow_large: bool,
}

/// Why a sweep or a merge stopped. Bad input (exit code 2, [`SweepError::is_input`]) is found
/// before a run starts or is a directory that holds something else than this sweep; the rest
/// are I/O failures while running or writing (exit code 1). The messages are the user-facing
/// text (scenario errors keep their `file:line:column` form).
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// The scenario, or `[sweep]` in it, does not load or validate (located; boxed, as in
    /// [`SweepError::GridPoint`], so that the error stays small).
    #[error("{0}")]
    Scenario(Box<ScenarioError>),
    /// One grid point's scenario does not load or validate.
    #[error("grid point {point} ({}): {source}", show_grid(.grid))]
    GridPoint {
        /// The point's number in canonical order.
        point: u64,
        /// The point's grid keys and values, in key order.
        grid: Vec<(String, toml::Value)>,
        /// The scenario error of that point (boxed: the variant stays small).
        source: Box<ScenarioError>,
    },
    /// A `--grid` argument does not parse.
    #[error("{0}")]
    GridArg(#[from] GridArgError),
    /// The plan is refused: flags, sizes.
    #[error("{0}")]
    Plan(#[from] PlanError),
    /// The output directory holds something else than this sweep, or cannot be created.
    #[error("{0}")]
    Dir(#[from] DirError),
    /// `runs.jsonl` is refused (altered, foreign, too large, another shard's).
    #[error("{0}")]
    Rows(#[from] RowsError),
    /// `kairos merge` refuses its input directories.
    #[error("{0}")]
    Merge(#[from] MergeError),
    /// `--force` may not replace the output directory (nothing was touched).
    #[error("{0}")]
    Refused(#[from] Refused),
    /// The output directory could not be resolved, staged or committed.
    #[error("{0}")]
    Output(#[from] OutputError),
    /// Reading or writing a file of the sweep failed.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A whole file could not be written atomically.
    #[error("{0}")]
    Write(#[from] WriteError),
    /// The thread pool of the runs could not be started.
    #[error("cannot start {jobs} threads: {source}")]
    Threads {
        /// The threads asked for.
        jobs: usize,
        /// The error.
        source: rayon::ThreadPoolBuildError,
    },
    /// The aggregates could not be computed.
    #[error("{0}")]
    Aggregate(#[from] AggregateError),
}

impl SweepError {
    /// True for bad input (exit code 2): the scenario, the grid, the flags, a directory that
    /// holds something else or cannot be created, a `runs.jsonl` or a merge input that is
    /// refused; false for a failure while running or writing (exit code 1).
    pub fn is_input(&self) -> bool {
        match self {
            SweepError::Scenario(_)
            | SweepError::GridPoint { .. }
            | SweepError::GridArg(_)
            | SweepError::Plan(_)
            | SweepError::Dir(_)
            | SweepError::Rows(_)
            | SweepError::Merge(_)
            | SweepError::Refused(_) => true,
            SweepError::Output(e) => e.is_input(),
            SweepError::Aggregate(e) => e.is_input(),
            SweepError::Io { .. } | SweepError::Write(_) | SweepError::Threads { .. } => false,
        }
    }
}

impl From<ScenarioError> for SweepError {
    fn from(e: ScenarioError) -> Self {
        SweepError::Scenario(Box::new(e))
    }
}

/// A grid point's values as `key = value, ...` (the values in TOML form).
fn show_grid(grid: &[(String, toml::Value)]) -> String {
    grid.iter()
        .map(|(k, v)| format!("{k} = {v}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// What a sweep or merge did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SweepReport {
    /// The directory written.
    pub dir: PathBuf,
    /// Runs of the whole sweep (points x runs per point).
    pub total_runs: u64,
    /// Runs of this shard (all of them when not sharded).
    pub shard_runs: u64,
    /// Runs executed by this invocation.
    pub ran: u64,
    /// Runs found already completed in `runs.jsonl`.
    pub skipped: u64,
    /// Failed runs among this shard's runs.
    pub failed: u64,
    /// Whether aggregates were written (the whole sweep is present).
    pub aggregated: bool,
}

/// Runs (or resumes) a sweep into `opts.out`; with `--force`, into a partial that then replaces
/// the old directory ([`crate::output::safety::replace`]).
pub fn sweep(opts: &SweepOptions) -> Result<SweepReport, SweepError> {
    let (mut report, staged) = sweep_staged(opts)?;
    if let Some(dir) = staged {
        report.dir = dir.commit()?;
    }
    Ok(report)
}

/// [`sweep`] but the last step: with `--force` and an existing directory, the new sweep is
/// complete in the partial of the returned [`OutputDir`] (`report.dir`), which the caller
/// commits after drawing the plots into it. Without `--force` the sweep is written (resumed) in
/// place and `None` is returned.
pub fn sweep_staged(opts: &SweepOptions) -> Result<(SweepReport, Option<OutputDir>), SweepError> {
    let mut plan = plan(opts)?;
    let target = crate::output::resolve(&opts.out)?;
    safety::clean_stale_and_say(&target);
    let exists = std::fs::symlink_metadata(&target).is_ok();
    if exists {
        // Written into in place (resume) or replaced (--force): never one of these.
        plan.guard.check(&target)?;
    }
    let mut staged = None;
    let out = if opts.force && exists {
        let d = OutputDir::create(&target, true, &plan.guard)?;
        let p = d.tmp_path().to_path_buf();
        staged = Some(d);
        p
    } else {
        target
    };
    store::open_dir(&out, &plan.meta, opts.force)?;
    let runs_path = out.join("runs.jsonl");
    let mut rows = store::resume_rows(&plan.meta, &runs_path)?;
    let shard = plan.meta.shard;
    let mine = |g: u64, k: u64| shard.is_none_or(|s| s.contains(g * plan.meta.runs_per_point + k));
    let total_mine = (0..plan.meta.points)
        .flat_map(|g| (0..plan.meta.runs_per_point).map(move |k| (g, k)))
        .filter(|&(g, k)| mine(g, k))
        .count() as u64;
    if let Some(&(g, k)) = rows.keys().find(|&&(g, k)| !mine(g, k)) {
        return Err(RowsError::NotInShard {
            path: runs_path.clone(),
            point: g,
            replication: k,
        }
        .into());
    }
    let todo: Vec<(u64, u64)> = (0..plan.meta.points)
        .flat_map(|g| (0..plan.meta.runs_per_point).map(move |k| (g, k)))
        .filter(|&(g, k)| mine(g, k) && !rows.contains_key(&(g, k)))
        .collect();
    let skipped = rows.len() as u64;
    store::write_identity(&out, &plan.meta, &plan.resolved_toml, todo.is_empty())?;
    let ran = todo.len() as u64;
    if !todo.is_empty() {
        rows.extend(exec::run_all(
            &plan,
            &todo,
            &runs_path,
            opts.progress,
            skipped,
        )?);
    }
    // Every run of this shard is present: rewrite in canonical order.
    plan.points.clear();
    let failed = store::count_failed(&rows);
    let aggregated = store::write_results(&out, &plan.meta, &plan.resolved_toml, &rows)?;
    if aggregated {
        check_plot_names(&plan.base, plan.meta.plots.as_deref(), &rows)?;
    }
    let report = SweepReport {
        dir: out,
        total_runs: plan.meta.total_runs,
        shard_runs: total_mine,
        ran,
        skipped,
        failed,
        aggregated,
    };
    Ok((report, staged))
}

/// Checks `[sweep] plots` against the metrics the runs produced (the numeric leaves of their
/// summaries, known once they ran): an unknown name is an error located at `sweep.plots.<i>`
/// that lists the valid names. The sweep's files are complete by then; the same command again
/// (with the name fixed) only draws the plots.
fn check_plot_names(
    base: &Loaded,
    plots: Option<&[String]>,
    rows: &Rows,
) -> Result<(), SweepError> {
    let Some(plots) = plots else {
        return Ok(());
    };
    let mut names = std::collections::BTreeSet::new();
    for line in rows.values() {
        if let Ok(v) = serde_json::from_str::<Value>(line)
            && let Some(m) = v["metrics"].as_object()
        {
            names.extend(m.keys().cloned());
        }
    }
    for (i, p) in plots.iter().enumerate() {
        if !names.contains(p) {
            let list: Vec<&str> = names.iter().map(String::as_str).collect();
            let hint = scenario::diag::closest(p, &list)
                .map(|s| format!(" (did you mean `{s}`?)"))
                .unwrap_or_default();
            return Err(base
                .source()
                .error_key(
                    &format!("sweep.plots.{i}"),
                    format!(
                        "unknown metric `{p}`{hint}; the runs' metrics are: {}. The sweep's files are written; fix the name and run the same command again to draw the plots",
                        list.join(", ")
                    ),
                )
                .into());
        }
    }
    Ok(())
}
