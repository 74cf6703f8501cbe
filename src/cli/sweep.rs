//! `kairos sweep` and `kairos merge` (see `docs/sweeps.md` and `docs/cluster.md`).
//!
//! Exit codes as for `run`: 0 success (failed runs inside a sweep are recorded, not fatal);
//! 2 bad input (scenario, grid, flags, the sweep size, an output directory holding something
//! else, that `--force` may not replace or that cannot be created, a `runs.jsonl` line whose
//! checksum does not match); 1 I/O error while writing.

use std::io::IsTerminal;
use std::path::PathBuf;

use super::exit::{Failure, fail};
use crate::experiment::sweep::{self as sw, Shard, SweepOptions, SweepReport};
use crate::output::plot::Format;

/// Arguments of `kairos sweep`.
#[derive(clap::Args, Debug)]
pub struct SweepArgs {
    /// The scenario file (TOML); its `[sweep]` table gives defaults for --runs, --grid, --jobs.
    pub scenario: PathBuf,
    /// Replications (seeds) per grid point (default: `[sweep] runs`).
    #[arg(long)]
    pub runs: Option<u64>,
    /// A grid key and its values, `--grid network.loss=0,0.1,0.3` (repeatable; the grid is the
    /// Cartesian product; replaces the same key of `[sweep.grid]`).
    #[arg(long = "grid", value_name = "key=v1,v2,...")]
    pub grid: Vec<String>,
    /// Worker threads (default: `[sweep] jobs`, else the number of CPUs).
    #[arg(long, short)]
    pub jobs: Option<usize>,
    /// Output directory (kept for resume: the same command again continues it).
    #[arg(long)]
    pub out: PathBuf,
    /// Master seed (overrides `simulation.seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override a scenario key before the grid: `--set network.model=delay` (repeatable).
    #[arg(long = "set", value_name = "dotted.key=value")]
    pub set: Vec<String>,
    /// Run only shard I of N (0-based). Default: from SLURM_ARRAY_TASK_ID/SLURM_ARRAY_TASK_COUNT
    /// or JOB_COMPLETION_INDEX/KAIROS_SHARD_COUNT when set; `--shard 0/1` runs everything.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Discard an existing output directory that holds another sweep, if kairos wrote it
    /// (docs/outputs.md); the new sweep replaces it when complete.
    #[arg(long)]
    pub force: bool,
    /// Lift the soft resource limits (sweep size, event rates, output rows; see
    /// docs/limits.md). Limits that protect correctness stay.
    #[arg(long)]
    pub allow_large: bool,
    /// No progress bar and no summary line.
    #[arg(long, short)]
    pub quiet: bool,
    /// Do not draw plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Plot format.
    #[arg(long, default_value = "svg", value_parser = ["svg", "png"])]
    pub plot_format: String,
}

/// Arguments of `kairos merge`.
#[derive(clap::Args, Debug)]
pub struct MergeArgs {
    /// The shard directories of one sweep.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// The merged directory (the files a single-machine sweep writes).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing output directory, if kairos wrote it (docs/outputs.md).
    #[arg(long)]
    pub force: bool,
    /// No summary line.
    #[arg(long, short)]
    pub quiet: bool,
    /// Do not draw plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Plot format.
    #[arg(long, default_value = "svg", value_parser = ["svg", "png"])]
    pub plot_format: String,
}

/// Draws the plots (unless `no_plots`) and writes `report.html` of an aggregated sweep (a shard
/// has no aggregates: neither).
fn plots(report: &SweepReport, no_plots: bool, format: &str) -> Result<(), Failure> {
    if !report.aggregated {
        return Ok(());
    }
    if !no_plots {
        crate::output::plot_sweep::draw_sweep(&report.dir, Format::parse(format))
            .map_err(Failure::DrawPlots)?;
    }
    crate::output::report::write_report(&report.dir, !no_plots)?;
    Ok(())
}

/// `kairos sweep`; returns the exit code.
pub fn sweep(a: SweepArgs) -> i32 {
    let shard = match &a.shard {
        Some(s) => match Shard::parse(s) {
            Ok(s) => Some(s),
            Err(e) => return fail(e),
        },
        None => match Shard::from_env(|k| std::env::var(k).ok()) {
            Ok(Some((s, var))) => {
                if !a.quiet {
                    eprintln!("shard {}/{} (from {var})", s.index, s.count);
                }
                Some(s)
            }
            Ok(None) => None,
            Err(e) => return fail(e),
        },
    };
    let opts = SweepOptions {
        scenario: a.scenario,
        set: a.set,
        grid: a.grid,
        runs: a.runs,
        seed: a.seed,
        jobs: a.jobs,
        shard,
        out: a.out,
        force: a.force,
        progress: !a.quiet && std::io::stderr().is_terminal(),
        allow_large: a.allow_large,
    };
    let (mut report, staged) = match sw::sweep_staged(&opts) {
        Ok(r) => r,
        Err(e) => return fail(e),
    };
    // `[outputs] plots = false` in the scenario turns the sweep's plots off too (the scenario
    // was read and checked by the sweep: a failure to read it again changes nothing here).
    let plots_off =
        crate::scenario::load(&opts.scenario, &opts.set).is_ok_and(|l| !l.outputs.plots);
    if let Err(e) = plots(&report, a.no_plots || plots_off, &a.plot_format) {
        return fail(e);
    }
    if let Some(dir) = staged {
        match dir.commit() {
            Ok(p) => report.dir = p,
            Err(e) => return fail(e),
        }
    }
    if !a.quiet {
        let what = match opts.shard.filter(|s| s.count > 1) {
            Some(s) => format!(
                "shard {}/{}: {} of {} runs",
                s.index, s.count, report.shard_runs, report.total_runs
            ),
            None => format!("{} runs", report.total_runs),
        };
        eprintln!(
            "sweep: {what} ({} run now, {} already done, {} failed)",
            report.ran, report.skipped, report.failed
        );
        eprintln!("wrote {}", report.dir.display());
    }
    0
}

/// `kairos merge`; returns the exit code.
pub fn merge(a: MergeArgs) -> i32 {
    let (mut report, dir) = match sw::merge_staged(&a.dirs, &a.out, a.force) {
        Ok(r) => r,
        Err(e) => return fail(e),
    };
    if let Err(e) = plots(&report, a.no_plots, &a.plot_format) {
        return fail(e);
    }
    match dir.commit() {
        Ok(p) => report.dir = p,
        Err(e) => return fail(e),
    }
    if !a.quiet {
        eprintln!(
            "merge: {} runs from {} directories ({} failed)",
            report.total_runs,
            a.dirs.len(),
            report.failed
        );
        eprintln!("wrote {}", report.dir.display());
    }
    0
}
