//! The errors that reach the command line and their exit codes, decided in one place
//! ([`exit_code`]): 2 for bad input found before anything ran or was written, 1 for a
//! failure of the simulation or of writing its outputs (see the module doc of [`super`]).

use std::path::PathBuf;

use crate::experiment::RunError;
use crate::experiment::sweep::{ShardError, SweepError};
use crate::output::OutputError;
use crate::output::chart::PlotError;
use crate::output::plot_compare::CompareError;
use crate::output::report::ReportError;
use crate::scenario::ScenarioError;

/// Why a `kairos` command failed. Its message is what the command prints on stderr.
#[derive(Debug, thiserror::Error)]
pub enum Failure {
    /// The scenario does not parse or validate (`file:line:column` form).
    #[error("{0}")]
    Scenario(#[from] ScenarioError),
    /// The run failed.
    #[error("{0}")]
    Run(#[from] RunError),
    /// The output directory could not be created, written or committed.
    #[error("{0}")]
    Output(#[from] OutputError),
    /// A sweep or merge stopped.
    #[error("{0}")]
    Sweep(#[from] SweepError),
    /// `kairos plot --compare` failed.
    #[error("{0}")]
    Compare(#[from] CompareError),
    /// `--shard`, or the cluster scheduler's environment, gives no shard.
    #[error("{0}")]
    Shard(#[from] ShardError),
    /// The plots of a run or sweep just written could not be drawn.
    #[error("drawing plots: {0}")]
    DrawPlots(PlotError),
    /// `kairos plot DIR` could not redraw the plots of `DIR`.
    #[error("{0}")]
    Redraw(PlotError),
    /// `report.html` could not be written.
    #[error("writing the report: {0}")]
    Report(#[from] ReportError),
    /// `kairos plot` without the arguments it needs.
    #[error("{0}")]
    Usage(&'static str),
    /// `kairos plot DIR` of something that is not a directory.
    #[error("{}: not a run or sweep directory", .0.display())]
    NotADirectory(PathBuf),
    /// `kairos plot DIR` of a directory with nothing to plot.
    #[error(
        "{}: nothing to plot (no trace.csv, loops.csv, packets.csv, summary.json network figures, schedules or runs.jsonl)",
        .0.display()
    )]
    NothingToPlot(PathBuf),
}

/// The process exit code of `f`: 2 for bad input (a scenario, a flag, an output directory
/// that exists without `--force`, may not be replaced or cannot be created, a sweep's bad
/// input, a directory with nothing to plot, a file of the directory `kairos plot` redraws that
/// cannot be read: malformed, not a regular file, too large), 1 for a failure while
/// simulating, drawing or writing.
pub fn exit_code(f: &Failure) -> i32 {
    const INPUT: i32 = 2;
    const FAILED: i32 = 1;
    let input = |yes: bool| if yes { INPUT } else { FAILED };
    match f {
        Failure::Scenario(_)
        | Failure::Run(RunError::Scenario(_))
        | Failure::Shard(_)
        | Failure::Usage(_)
        | Failure::NotADirectory(_)
        | Failure::NothingToPlot(_) => INPUT,
        Failure::Run(_) => FAILED,
        Failure::Output(e) => input(e.is_input()),
        Failure::Sweep(e) => input(e.is_input()),
        Failure::Compare(e) => input(e.is_input()),
        // The files of the directory `kairos plot` was given are its input; the plots of a
        // run just written are kairos's own files.
        Failure::Redraw(e) => input(e.is_input()),
        Failure::DrawPlots(_) | Failure::Report(_) => FAILED,
    }
}

/// Prints `f` on stderr and returns its exit code.
pub fn fail(f: impl Into<Failure>) -> i32 {
    let f = f.into();
    eprintln!("{f}");
    exit_code(&f)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::sweep::{DirError, PlanError, RowsError};

    #[test]
    fn bad_input_exits_2_and_failures_while_running_or_writing_exit_1() {
        let io = || std::io::Error::other("disk full");
        let path = || PathBuf::from("out");
        assert_eq!(exit_code(&Failure::Usage("kairos plot: give DIR")), 2);
        assert_eq!(exit_code(&Failure::NothingToPlot(path())), 2);
        // A file of the directory `kairos plot` redraws is input; drawing is not.
        let fifo = PlotError::NotRegular(path());
        assert_eq!(exit_code(&Failure::Redraw(fifo)), 2);
        assert_eq!(exit_code(&Failure::Redraw(PlotError::Draw("x".into()))), 1);
        let ours = PlotError::NotRegular(path());
        assert_eq!(exit_code(&Failure::DrawPlots(ours)), 1);
        assert_eq!(exit_code(&OutputError::Exists(path()).into()), 2);
        let write = OutputError::Io {
            path: path(),
            source: io(),
        };
        assert_eq!(exit_code(&write.into()), 1);
        assert_eq!(exit_code(&SweepError::from(PlanError::ZeroRuns).into()), 2);
        let foreign = DirError::Foreign {
            dir: path(),
            holds: "notes.txt".into(),
            force: false,
        };
        assert_eq!(exit_code(&SweepError::from(foreign).into()), 2);
        let shard = RowsError::NotInShard {
            path: path(),
            point: 0,
            replication: 1,
        };
        assert_eq!(exit_code(&SweepError::from(shard).into()), 2);
        let create = OutputError::Create {
            path: path(),
            source: io(),
        };
        assert_eq!(exit_code(&SweepError::from(create).into()), 2);
        let sweep_io = SweepError::Io {
            path: path(),
            source: io(),
        };
        assert_eq!(exit_code(&sweep_io.into()), 1);
        let sweep_write = OutputError::Io {
            path: path(),
            source: io(),
        };
        assert_eq!(exit_code(&SweepError::from(sweep_write).into()), 1);
        assert_eq!(exit_code(&ShardError::NoSlash("3".into()).into()), 2);
        assert_eq!(exit_code(&RunError::Interrupted.into()), 1);
        assert_eq!(
            exit_code(&Failure::DrawPlots(PlotError::Draw("x".into()))),
            1
        );
        assert_eq!(exit_code(&CompareError::TooFew.into()), 2);
        assert_eq!(
            exit_code(&CompareError::Draw(PlotError::Draw("x".into())).into()),
            1
        );
    }

    #[test]
    fn messages_keep_their_prefixes() {
        let f = Failure::DrawPlots(PlotError::NotARunDir(PathBuf::from("d")));
        assert_eq!(f.to_string(), "drawing plots: d is not a run directory");
        let f = Failure::Redraw(PlotError::NotARunDir(PathBuf::from("d")));
        assert_eq!(f.to_string(), "d is not a run directory");
    }
}
