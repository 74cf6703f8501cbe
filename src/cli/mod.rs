//! The `kairos` command line.
//!
//! Exit codes, the same for `run`, `sweep` and `merge`: 0 success; 2 bad input (scenario parse
//! or validation, a resource limit (`docs/limits.md`), bad flags, an output directory that exists
//! without `--force`, that `--force` may not replace (`docs/outputs.md`) or that cannot be
//! created, e.g. under a regular file or without permission; `kairos plot` of a directory with
//! nothing to plot); 1 simulation failure or an I/O error while writing (divergence, disk full).
//! The code is decided from the error alone, in [`exit::exit_code`].

pub mod exit;
pub mod sweep;

use std::io::IsTerminal;
use std::path::PathBuf;

use clap::{Parser, Subcommand};

use crate::experiment::{self, RunOptions};
use crate::output::OutputDir;
use crate::output::safety::Guard;
use crate::scenario;
use exit::{Failure, fail};

/// kairos: a deterministic discrete-event co-simulator for networked control systems.
#[derive(Parser, Debug)]
#[command(name = "kairos", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run a scenario and write its output directory.
    Run {
        /// The scenario file (TOML).
        scenario: PathBuf,
        /// Output directory (default: out/<scenario name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Master seed (overrides `simulation.seed`).
        #[arg(long)]
        seed: Option<u64>,
        /// Override a scenario key: `--set network.loss=0.3` (repeatable).
        #[arg(long = "set", value_name = "dotted.key=value")]
        set: Vec<String>,
        /// Replace an existing output directory, if kairos wrote it (docs/outputs.md).
        #[arg(long)]
        force: bool,
        /// Lift the soft resource limits (event rates, output rows, sweep size; see
        /// docs/limits.md). Limits that protect correctness stay.
        #[arg(long)]
        allow_large: bool,
        /// Audit: break ties between simultaneous events in a seeded random order.
        #[arg(long, value_name = "SEED")]
        shuffle_ties: Option<u64>,
        /// No progress bar.
        #[arg(long, short)]
        quiet: bool,
        /// Do not draw plots.
        #[arg(long)]
        no_plots: bool,
        /// Plot format.
        #[arg(long, default_value = "svg", value_parser = ["svg", "png"])]
        plot_format: String,
    },
    /// Parse and validate a scenario without running it.
    Check {
        /// The scenario file.
        scenario: PathBuf,
        /// Override a scenario key (as for `run`).
        #[arg(long = "set", value_name = "dotted.key=value")]
        set: Vec<String>,
        /// Lift the soft resource limits (event rates, output rows, sweep size; see
        /// docs/limits.md). Limits that protect correctness stay.
        #[arg(long)]
        allow_large: bool,
    },
    /// Print the resolved scenario with every default filled in.
    Explain {
        /// The scenario file.
        scenario: PathBuf,
        /// Override a scenario key (as for `run`).
        #[arg(long = "set", value_name = "dotted.key=value")]
        set: Vec<String>,
        /// Lift the soft resource limits (event rates, output rows, sweep size; see
        /// docs/limits.md). Limits that protect correctness stay.
        #[arg(long)]
        allow_large: bool,
    },
    /// Print the JSON Schema of the scenario format.
    Schema,
    /// Run a scenario many times: a grid of parameter values x N seeds, in parallel, resumable.
    Sweep(sweep::SweepArgs),
    /// Merge the shard directories of one sweep into the files a single machine would write.
    Merge(sweep::MergeArgs),
    /// Redraw the plots and report.html of a finished run or sweep directory, or overlay runs
    /// (--compare).
    Plot {
        /// A run or sweep output directory (its plots are redrawn in place).
        #[arg(required_unless_present = "compare", conflicts_with = "compare")]
        dir: Option<PathBuf>,
        /// Overlay two or more run directories of one kind into --out (docs/outputs.md,
        /// "Comparing runs").
        #[arg(long, num_args = 2.., value_name = "DIR", requires = "out")]
        compare: Vec<PathBuf>,
        /// The directory the --compare figures go to (written atomically, never inside an
        /// input).
        #[arg(long, value_name = "DIR", requires = "compare")]
        out: Option<PathBuf>,
        /// Replace an existing --out that kairos wrote.
        #[arg(long, requires = "compare")]
        force: bool,
        /// Plot format.
        #[arg(long, default_value = "svg", value_parser = ["svg", "png"])]
        format: String,
    },
}

/// Entry point; returns the process exit code.
pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return code;
        }
    };
    match cli.command {
        Command::Run {
            scenario,
            out,
            seed,
            set,
            force,
            allow_large,
            shuffle_ties,
            quiet,
            no_plots,
            plot_format,
        } => {
            let loaded = match load(&scenario, &set, allow_large) {
                Ok(l) => l,
                Err(e) => return fail(e),
            };
            let out = out.unwrap_or_else(|| {
                PathBuf::from("out").join(
                    scenario
                        .file_stem()
                        .map(|s| s.to_string_lossy().into_owned())
                        .unwrap_or_else(|| "run".into()),
                )
            });
            // Validate (once, for the run too) before touching the file system.
            let resolved = match experiment::prepare(&loaded) {
                Ok(r) => r,
                Err(e) => return fail(e),
            };
            let guard = Guard::for_scenario(&loaded.path, &loaded.dir, &loaded.text);
            let mut dir = match OutputDir::create(&out, force, &guard) {
                Ok(d) => d,
                Err(e) => return fail(e),
            };
            let opts = RunOptions {
                seed,
                shuffle_ties,
                run_index: 0,
                progress: !quiet && std::io::stderr().is_terminal(),
                outputs: true,
                stream_dir: Some(dir.tmp_path().to_path_buf()),
                sim_progress: None,
                cancel: None,
                controllers: Default::default(),
            };
            let result = match experiment::run(&resolved, &opts) {
                Ok(r) => r,
                Err(e) => return fail(e),
            };
            for (name, _) in &result.streamed {
                dir.adopt(name);
            }
            for (name, bytes) in &result.files {
                if let Err(e) = dir.write(name, bytes) {
                    return fail(e);
                }
            }
            let plots = !no_plots && loaded.outputs.plots;
            if plots {
                let fmt = crate::output::plot::Format::parse(&plot_format);
                if let Err(e) = experiment::draw_plots(dir.tmp_path(), fmt) {
                    return fail(Failure::DrawPlots(e));
                }
            }
            if let Err(e) = crate::output::report::write_report(dir.tmp_path(), plots) {
                return fail(e);
            }
            match dir.commit() {
                Ok(p) => {
                    if !quiet {
                        eprintln!("{}", result.headline);
                        eprintln!("wrote {}", p.display());
                    }
                    0
                }
                Err(e) => fail(e),
            }
        }
        Command::Check {
            scenario,
            set,
            allow_large,
        } => match load(&scenario, &set, allow_large).and_then(|l| experiment::prepare(&l)) {
            Ok(_) => {
                println!("{}: ok", scenario.display());
                0
            }
            Err(e) => fail(e),
        },
        Command::Explain {
            scenario,
            set,
            allow_large,
        } => match load(&scenario, &set, allow_large).and_then(|l| experiment::prepare(&l)) {
            Ok(r) => {
                print!("{}", r.resolved_toml());
                0
            }
            Err(e) => fail(e),
        },
        Command::Schema => {
            print!("{}", experiment::json_schema());
            0
        }
        Command::Sweep(a) => sweep::sweep(a),
        Command::Merge(a) => sweep::merge(a),
        Command::Plot {
            dir,
            compare,
            out,
            force,
            format,
        } => {
            let fmt = crate::output::plot::Format::parse(&format);
            if !compare.is_empty() {
                let Some(out) = out else {
                    return fail(Failure::Usage("kairos plot --compare needs --out DIR"));
                };
                return match crate::output::plot_compare::compare(&compare, &out, force, fmt) {
                    Ok(files) => {
                        for f in files {
                            println!("{}", out.join(f).display());
                        }
                        0
                    }
                    Err(e) => fail(e),
                };
            }
            let Some(dir) = dir else {
                return fail(Failure::Usage(
                    "kairos plot: give DIR, or --compare DIR... --out DIR",
                ));
            };
            if !dir.is_dir() {
                return fail(Failure::NotADirectory(dir));
            }
            match experiment::draw_plots(&dir, fmt) {
                Ok(files) if files.is_empty() => fail(Failure::NothingToPlot(dir)),
                Ok(files) => {
                    for f in files {
                        println!("{}", dir.join(f).display());
                    }
                    // A sweep directory gets its report only once it is aggregated.
                    let shard =
                        dir.join("runs.jsonl").exists() && !dir.join("aggregate.json").exists();
                    if !shard {
                        match crate::output::report::write_report(&dir, true) {
                            Ok(f) => println!("{}", dir.join(f).display()),
                            Err(e) => return fail(e),
                        }
                    }
                    0
                }
                Err(e) => fail(Failure::Redraw(e)),
            }
        }
    }
}

/// [`scenario::load`] with `--allow-large` applied.
fn load(
    path: &std::path::Path,
    set: &[String],
    allow_large: bool,
) -> Result<scenario::Loaded, scenario::ScenarioError> {
    scenario::load(path, set).map(|mut l| {
        l.allow_large = allow_large;
        l
    })
}
