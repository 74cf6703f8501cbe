//! The toolkit the kinds build their runs from: the run options and errors, what a kind's run
//! returns ([`Outcome`]) and the standard files added to it ([`finish_files`]), the kernel
//! driver with its progress and cancel ([`drive_with`]), the checks every kind makes
//! ([`check_analysis`], [`limits_log_grid`]), robots read from URDF ([`load_robot`]) and the
//! files a run streams or collects ([`RunFiles`], [`stream_trace`], [`network_files`]). The
//! kinds import from here, never from the dispatcher in `mod.rs`.

use crate::kernel::Kernel;
use crate::output::Trace;
use crate::scenario::{Loaded, ScenarioError};
use crate::time::SimTime;

/// What one run needs besides the scenario.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Overrides `simulation.seed`.
    pub seed: Option<u64>,
    /// Audit mode: seeded random order of simultaneous events.
    pub shuffle_ties: Option<u64>,
    /// Replication index (0 for a single run; sweeps number their runs).
    pub run_index: u64,
    /// Show a progress bar on stderr.
    pub progress: bool,
    /// Produce output files (false in sweeps: summary only).
    pub outputs: bool,
    /// The directory being written (`OutputDir::tmp_path`), if any: the large files
    /// (every `trace*.csv`, `frames.pcap`) are then streamed into it during the run
    /// ([`crate::output::FileStream`]) instead of being returned in [`RunResult::files`]; they
    /// are listed in [`RunResult::streamed`]. The bytes are the same either way.
    pub stream_dir: Option<std::path::PathBuf>,
    /// Simulated time done, in ns, added to as the run advances (200 slices of its duration):
    /// a sweep sums it over its running runs for its ETA. `None`: not reported.
    pub sim_progress: Option<std::sync::Arc<std::sync::atomic::AtomicU64>>,
    /// Set by another thread to stop the run at the next of its 200 slices
    /// ([`RunError::Interrupted`]): the Python module's Ctrl-C. `None`: never.
    pub cancel: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    /// The laws of the loops whose controller is `kind = "python"`, by loop name (the Python
    /// module's `controllers=`). Every such loop needs one (else [`RunError::Scenario`] at
    /// `loops.<i>.controller.kind`), and every name must be such a loop (else
    /// [`RunError::Controllers`]). Empty: none.
    pub controllers: ExternalLaws,
}

/// Makes a fresh law for one run (each run, and each clone of the options, starts from a new
/// law and its own state).
pub type LawFactory =
    std::sync::Arc<dyn Fn() -> Box<dyn crate::control::law::ExternalLaw> + Send + Sync>;

/// Caller-supplied control laws by loop name ([`RunOptions::controllers`]).
#[derive(Clone, Default)]
pub struct ExternalLaws(std::collections::BTreeMap<String, LawFactory>);

impl ExternalLaws {
    /// Supplies the law of loop `name` (replacing an earlier one).
    pub fn insert(&mut self, name: impl Into<String>, factory: LawFactory) {
        self.0.insert(name.into(), factory);
    }
    /// The factory of loop `name`'s law.
    pub fn get(&self, name: &str) -> Option<&LawFactory> {
        self.0.get(name)
    }
    /// The loop names, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.0.keys().map(String::as_str)
    }
    /// No law supplied.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

impl std::fmt::Debug for ExternalLaws {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_set().entries(self.names()).finish()
    }
}

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The scenario is invalid (exit code 2).
    #[error("{0}")]
    Scenario(#[from] ScenarioError),
    /// The run was stopped from outside ([`RunOptions::cancel`]); nothing was written.
    #[error("interrupted")]
    Interrupted,
    /// The simulation failed (exit code 1): divergence, a handler error.
    #[error("simulation failed: {0}")]
    Simulation(#[from] SimulationError),
    /// A caller-supplied law ([`RunOptions::controllers`]) failed, or returned a non-finite
    /// control, at `time`: the run stopped there (exit code 1; nothing is returned).
    #[error("simulation failed: loop '{loop_name}': its controller failed at t = {time}: {source}")]
    Controller {
        /// The loop's name.
        loop_name: String,
        /// The simulated time of the failing computation.
        time: SimTime,
        /// The law's error (the Python module's: the Python exception).
        source: crate::control::law::ExternalLawError,
    },
    /// [`RunOptions::controllers`] names a loop the scenario does not have, or one whose
    /// controller is not `kind = "python"`. Nothing ran.
    #[error("{0}")]
    Controllers(#[from] ControllersError),
    /// A file streamed into the output directory during the run could not be written (exit
    /// code 1; the partial directory is removed).
    #[error("{0}")]
    Output(#[from] crate::output::OutputError),
}

/// The event kernel's counts, the `kernel` entry of the control and PBASC kinds'
/// `summary.json`.
#[derive(Debug, serde::Serialize)]
pub struct KernelFigures {
    /// Events delivered to handlers.
    pub events: u64,
    /// Events that fired at the same instant as the event before them.
    pub same_time_ties: u64,
}

impl From<crate::kernel::RunStats> for KernelFigures {
    fn from(s: crate::kernel::RunStats) -> Self {
        KernelFigures {
            events: s.events,
            same_time_ties: s.same_time_ties,
        }
    }
}

/// A plant integrator's counters (`ode::SegmentStats`), the `ode` entry of a summary.
#[derive(Debug, serde::Serialize)]
pub struct OdeFigures {
    /// Accepted steps.
    pub steps: u64,
    /// Rejected steps.
    pub rejected_steps: u64,
    /// Evaluations of the right-hand side.
    pub rhs_evals: u64,
    /// Jacobian evaluations.
    pub jacobians: u64,
}

impl From<crate::ode::SegmentStats> for OdeFigures {
    fn from(s: crate::ode::SegmentStats) -> Self {
        OdeFigures {
            steps: s.steps,
            rejected_steps: s.rejected,
            rhs_evals: s.rhs_evals,
            jacobians: s.jacobians,
        }
    }
}

/// Why the laws of [`RunOptions::controllers`] do not fit the scenario ([`RunError::Controllers`];
/// nothing ran).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ControllersError {
    /// A name is no loop of this `kind = "control"` scenario.
    #[error(
        "controllers: `{name}` names no loop of this scenario (its loops: {})",
        .loops.join(", ")
    )]
    NoSuchLoop {
        /// The name given.
        name: String,
        /// The scenario's loops, in order.
        loops: Vec<String>,
    },
    /// The loop's controller is a built-in one, which a function cannot replace.
    #[error(
        "controllers: loop `{name}` has controller kind = \"{kind}\", not \"python\": a function replaces only a controller = {{ kind = \"python\" }}"
    )]
    NotPython {
        /// The loop's name.
        name: String,
        /// Its controller's kind (`pid`, ...).
        kind: &'static str,
    },
    /// The scenario is not `kind = "control"`: it has no loops.
    #[error(
        "controllers: `{name}` names no loop: only kind = \"control\" scenarios have loops with controller kind = \"python\" (this one is kind = \"{}\")",
        format!("{:?}", .kind).to_lowercase()
    )]
    NoLoops {
        /// The name given (the first).
        name: String,
        /// The scenario's kind.
        kind: crate::scenario::Kind,
    },
}

/// Why a simulation failed ([`RunError::Simulation`]).
#[derive(Debug, thiserror::Error)]
pub enum SimulationError {
    /// An event could not be scheduled.
    #[error("{0}")]
    Schedule(#[from] crate::kernel::ScheduleError),
    /// The 802.11b network could not be built or run.
    #[error("{0}")]
    Network(#[from] crate::net::wifi::WifiConfigError),
    /// A linear plant could not be built.
    #[error("{0}")]
    Lti(#[from] crate::lti::LtiError),
    /// A controller, trigger or scattering transform could not be built.
    #[error("{0}")]
    Control(#[from] crate::control::ControlError),
    /// A matrix of the scenario does not have the shape its use needs.
    #[error("{0}")]
    Matrix(#[from] crate::scenario::MatrixError),
    /// A matrix given as rows of unequal length.
    #[error("{0}")]
    RaggedRows(#[from] super::control::RaggedRows),
    /// A node's kernel could not be built.
    #[error("nodes.{node}: {source}")]
    Node {
        /// The node's name.
        node: String,
        /// Why.
        source: crate::node::NodeConfigError,
    },
    /// The plant's integration failed at the end of the run.
    #[error("plant: {0}")]
    Plant(crate::ode::OdeError),
    /// A component's integration failed during the run.
    #[error("component '{component}': {source}")]
    ComponentOde {
        /// The component's name.
        component: String,
        /// Why.
        source: crate::ode::OdeError,
    },
    /// A component's handler failed during the run.
    #[error("component '{component}' at t = {time}: {source}")]
    Handler {
        /// The component's name.
        component: String,
        /// The simulated time of the failing event.
        time: SimTime,
        /// The handler's error, as the kernel reports it ([`crate::kernel::SimError`]).
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// An FMU plant could not be instantiated or initialized.
    #[error("FMU plant of loop '{loop_name}' ({}): {source}", .path.display())]
    Fmu {
        /// The loop's name.
        loop_name: String,
        /// The FMU file.
        path: std::path::PathBuf,
        /// Why.
        source: crate::fmu::FmuError,
    },
    /// An FMU plant failed during the run.
    #[error("loop '{loop_name}': FMU plant: {failure}")]
    FmuFailed {
        /// The loop's name.
        loop_name: String,
        /// When and why.
        failure: crate::fmu::FmuFailure,
    },
    /// A URDF robot plant's integration failed during the run.
    #[error("loop '{loop_name}': robot plant: {source}")]
    RobotFailed {
        /// The loop's name.
        loop_name: String,
        /// Why.
        source: crate::ode::OdeError,
    },
    /// An LTI plant's state or cost left the range of f64.
    #[error(
        "loop '{loop_name}': the LTI plant's state or cost is no longer finite at t = {time} \
         (checked at every log_period): the loop grows past the range of f64 (unstable: check \
         the gains and the plant), or a matrix overflows e^(A h) (its exponentials are computed \
         only where the 1-norm of [[A, B, G], [0, 0]] h, or of the cost's block, is at most \
         1e10); no output was written"
    )]
    LtiNotFinite {
        /// The loop's name.
        loop_name: String,
        /// The instant it was seen.
        time: SimTime,
    },
    /// `frames.pcap` could not be streamed.
    #[error("frames.pcap: {0}")]
    Pcap(std::io::Error),
    /// A `kind = "control"` loop run as `pbasc` lacks the urdf plant or the pbasc controller.
    #[error("a pbasc loop needs a urdf plant and the pbasc controller")]
    PbascLoop,
}

/// Why [`write_run_dir`](super::write_run_dir) failed; the messages are those of `kairos run`.
#[derive(Debug, thiserror::Error)]
pub enum WriteRunError {
    /// The directory could not be created, written or committed.
    #[error("{0}")]
    Output(#[from] crate::output::OutputError),
    /// A plot could not be drawn.
    #[error("drawing plots: {0}")]
    Plots(crate::output::chart::PlotError),
    /// `report.html` could not be written.
    #[error("writing the report: {0}")]
    Report(#[from] crate::output::report::ReportError),
}

/// The result of one run.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// `summary.json` content.
    pub summary: serde_json::Value,
    /// Output files (name, bytes), in the order they should be written.
    pub files: Vec<(String, Vec<u8>)>,
    /// Files already written into [`RunOptions::stream_dir`] (name, SHA-256 hex); empty
    /// without it. `manifest.json` covers them as well.
    pub streamed: Vec<(String, String)>,
    /// A one-line human summary for the terminal.
    pub headline: String,
}

/// What a kind's run returns: the summary, the console line, the seed it ran with and the
/// files it collected. [`super::run`] adds the standard files ([`finish_files`]) to make the
/// [`RunResult`].
#[derive(Debug)]
pub struct Outcome {
    /// `summary.json` content.
    pub summary: serde_json::Value,
    /// A one-line human summary for the terminal.
    pub headline: String,
    /// The master seed of the run (`--seed`, else `simulation.seed`).
    pub seed: u64,
    /// The kind's own files, in memory or streamed.
    pub files: RunFiles,
}

/// Serialises a resolved scenario to TOML.
pub fn to_toml<T: serde::Serialize>(l: &Loaded, v: &T) -> Result<String, ScenarioError> {
    toml::to_string(v).map_err(|e| {
        l.source().error_at(
            None,
            None,
            format!("cannot serialise the resolved scenario: {e}"),
        )
    })
}

/// The standard files of every run: summary, resolved scenario and manifest (hashes of all).
pub fn finish_files(
    l: &Loaded,
    resolved_toml: &str,
    seed: u64,
    summary: &serde_json::Value,
    mut out: RunFiles,
) -> RunFiles {
    use crate::output::{json_bytes, sha256_hex};
    // `[outputs]`: the files switched off are not written (nor listed in the manifest). The
    // kinds skip building them too; this keeps the rule in one place.
    out.files.retain(|(name, _)| l.outputs.keeps(name));
    out.push("summary.json", json_bytes(summary));
    out.push("scenario.resolved.toml", resolved_toml.as_bytes().to_vec());
    let mut hashes = serde_json::Map::new();
    for (name, bytes) in &out.files {
        hashes.insert(name.clone(), sha256_hex(bytes).into());
    }
    for (name, sha) in &out.streamed {
        hashes.insert(name.clone(), sha.clone().into());
    }
    let manifest = serde_json::json!({
        "generator": crate::output::safety::GENERATOR,
        "kairos_version": env!("CARGO_PKG_VERSION"),
        "git_revision": option_env!("KAIROS_GIT_REV").unwrap_or("unknown"),
        "scenario_file": l.path.file_name().map(|f| f.to_string_lossy().into_owned()),
        "scenario_sha256": sha256_hex(resolved_toml.as_bytes()),
        "seed": seed,
        "files_sha256": hashes,
        "note": "no wall-clock time is recorded in any output file, so same scenario + seed gives byte-identical directories",
    });
    out.push("manifest.json", json_bytes(&manifest));
    out
}

/// Runs a kernel to `end`, with a progress bar on stderr when `progress` is set and the run
/// takes longer than a second of wall time. The run is cut into 200 slices of simulated time
/// (`run_until` at each slice end); since the world advances only at events, the result is
/// identical to one `run_until(end)`.
pub fn drive<M, W>(k: &mut Kernel<M, W>, end: SimTime, progress: bool) -> Result<(), RunError> {
    drive_reporting(k, end, progress, None, None)
}

/// [`drive_reporting`] with what `opts` asks: its progress bar, its sweep counter and its
/// cancel flag (the call every kind makes).
pub fn drive_with<M, W>(
    k: &mut Kernel<M, W>,
    end: SimTime,
    opts: &RunOptions,
) -> Result<(), RunError> {
    drive_reporting(
        k,
        end,
        opts.progress,
        opts.sim_progress.as_deref(),
        opts.cancel.as_deref(),
    )
}

/// [`drive`], also adding the simulated time done to `sim_progress` after each of the 200
/// slices (the sweep's ETA). The slices do not change the run (see [`drive`]).
///
/// A failed handler becomes one message: "simulation failed: component 'plant': ..." with one
/// time. An integration failure already names the instant of the last finite state (more
/// useful than that of the event that found it), so the event time is left out then.
pub fn drive_reporting<M, W>(
    k: &mut Kernel<M, W>,
    end: SimTime,
    progress: bool,
    sim_progress: Option<&std::sync::atomic::AtomicU64>,
    cancel: Option<&std::sync::atomic::AtomicBool>,
) -> Result<(), RunError> {
    let fail = sim_failure;
    // However the run is sliced below, components look ahead no further than its end.
    k.set_horizon(end);
    let unreported = std::sync::atomic::AtomicU64::new(0);
    let sim_progress = sim_progress.or(cancel.map(|_| &unreported));
    if let (false, Some(done)) = (progress, sim_progress) {
        let slices = 200u64;
        let mut last = 0u64;
        for i in 1..=slices {
            let t = if i == slices {
                end
            } else {
                SimTime::from_nanos(end.as_nanos() / slices * i)
            };
            if cancel.is_some_and(|c| c.load(std::sync::atomic::Ordering::Relaxed)) {
                return Err(RunError::Interrupted);
            }
            let reason = k.run_until(t).map_err(fail)?;
            done.fetch_add(t.as_nanos() - last, std::sync::atomic::Ordering::Relaxed);
            last = t.as_nanos();
            if reason == crate::kernel::StopReason::Stopped {
                break;
            }
        }
        return Ok(());
    }
    if !progress {
        return k.run_until(end).map(|_| ()).map_err(fail);
    }
    let start = std::time::Instant::now();
    let bar = indicatif::ProgressBar::hidden();
    bar.set_length(end.as_nanos() / 1_000_000);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} simulated {pos}/{len} ms [{bar:40}] {percent}% eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let slices = 200u64;
    for i in 1..=slices {
        let t = SimTime::from_nanos(end.as_nanos() / slices * i);
        let t = if i == slices { end } else { t };
        let reason = k.run_until(t).map_err(fail)?;
        if bar.is_hidden() && start.elapsed().as_secs_f64() > 1.0 {
            bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
        }
        bar.set_position(t.as_nanos() / 1_000_000);
        if reason == crate::kernel::StopReason::Stopped {
            break;
        }
    }
    bar.finish_and_clear();
    Ok(())
}

/// The log grid of a run with `loops` loops against the row limits (`docs/limits.md`; soft,
/// lifted by [`Loaded::allow_large`]).
pub fn limits_log_grid(
    l: &Loaded,
    sim: &crate::scenario::Simulation,
    loops: u64,
) -> Result<(), ScenarioError> {
    crate::scenario::limits::check_log_grid(
        &l.source(),
        l.allow_large,
        sim.duration,
        sim.log_period,
        loops,
    )
}

/// Loads the robot of `[plant]`: `urdf` relative to the scenario file, optional gravity
/// (m/s²). Errors are located at `plant.urdf`.
pub fn load_robot(
    l: &Loaded,
    urdf: &std::path::Path,
    gravity_m_per_s2: Option<[f64; 3]>,
) -> Result<crate::dynamics::Chain, ScenarioError> {
    load_robot_at(l, "plant.urdf", urdf, gravity_m_per_s2)
}

/// [`load_robot`] with errors located at `key`.
pub fn load_robot_at(
    l: &Loaded,
    key: &str,
    urdf: &std::path::Path,
    gravity_m_per_s2: Option<[f64; 3]>,
) -> Result<crate::dynamics::Chain, ScenarioError> {
    let src = l.source();
    let path = l.dir.join(urdf);
    if !path.exists() {
        return Err(src.error_key(
            key,
            format!(
                "URDF file {} does not exist (paths are relative to the scenario file)",
                path.display()
            ),
        ));
    }
    let mut chain = crate::dynamics::Chain::from_urdf_file(&path)
        .map_err(|e| src.error_key(key, e.to_string()))?;
    if let Some(g) = gravity_m_per_s2 {
        chain.set_gravity(nalgebra::Vector3::new(g[0], g[1], g[2]));
    }
    Ok(chain)
}

/// `[analysis] warmup` lies inside the run: 0 ≤ warmup < duration; and `[outputs]
/// schedule_window` too: start < end ≤ duration.
pub fn check_analysis(l: &Loaded, sim: &crate::scenario::Simulation) -> Result<(), ScenarioError> {
    if let Some([a, b]) = l.outputs.schedule_window {
        crate::scenario::require(
            &l.source(),
            a < b && b <= sim.duration,
            "outputs.schedule_window",
            format!(
                "[{a}, {b}] must satisfy start < end <= the run's duration ({})",
                sim.duration
            ),
        )?;
    }
    let w = l.analysis.warmup;
    crate::scenario::require(
        &l.source(),
        w < sim.duration,
        "analysis.warmup",
        format!(
            "{w} is not before the end of the run ({}): the statistics would count nothing",
            sim.duration
        ),
    )
}

/// Whether the run writes its traces: files are written (`RunOptions::outputs`) and
/// `[outputs] trace` is on.
pub fn trace_on(l: &Loaded, opts: &RunOptions) -> bool {
    opts.outputs && l.outputs.trace
}

/// `packets.csv` and `frames.pcap` of a network model that keeps those logs (none for link
/// models without a packet log), each if `[outputs]` asks for it.
pub fn network_files(
    l: &Loaded,
    logs: crate::net::NetLogs<'_>,
    stream_dir: Option<&std::path::Path>,
    out: &mut RunFiles,
) -> Result<(), RunError> {
    use crate::output::network as files;
    if let Some(packets) = logs.packets.filter(|_| l.outputs.packets) {
        out.push("packets.csv", files::packets_csv(packets));
    }
    if let Some(frames) = logs.frames.filter(|_| l.outputs.pcap) {
        let bad = |e: std::io::Error| RunError::Simulation(SimulationError::Pcap(e));
        match stream_dir {
            Some(dir) => {
                let mut st = crate::output::FileStream::create(&dir.join("frames.pcap"))?;
                files::pcap_chunks(frames, crate::output::STREAM_CHUNK, &mut |b| st.write(b))
                    .map_err(bad)?;
                out.streamed.push(("frames.pcap".to_string(), st.finish()?));
            }
            None => out.push("frames.pcap", files::pcap_bytes(frames).map_err(bad)?),
        }
    }
    Ok(())
}

/// The output files of a run as it collects them: in memory (name, bytes), or already streamed
/// into [`RunOptions::stream_dir`] (name, SHA-256 hex).
#[derive(Debug, Default)]
pub struct RunFiles {
    /// In memory (name, bytes), in the order they should be written.
    pub files: Vec<(String, Vec<u8>)>,
    /// Streamed (name, SHA-256 hex).
    pub streamed: Vec<(String, String)>,
}

impl RunFiles {
    /// Adds a file held in memory.
    pub fn push(&mut self, name: impl Into<String>, bytes: Vec<u8>) {
        self.files.push((name.into(), bytes));
    }
    /// Adds `schedule_<node>.csv` of a node CPU.
    pub fn push_schedule(&mut self, cpu: &crate::component::cpu::NodeCpu) {
        self.push(
            format!("schedule_{}.csv", cpu.name()),
            cpu.schedule_csv().into_bytes(),
        );
    }
    /// Adds a finished trace: its SHA-256 if it was streamed ([`stream_trace`]), else its text.
    pub fn push_trace(&mut self, name: String, trace: &mut Trace) -> Result<(), RunError> {
        match trace.finish_stream() {
            Some(sha) => self.streamed.push((name, sha?)),
            None => self.files.push((name, std::mem::take(trace).into_bytes())),
        }
        Ok(())
    }
}

/// Starts streaming `trace` into the file `name` of [`RunOptions::stream_dir`], if the run
/// writes files and has that directory; otherwise the trace stays in memory.
pub fn stream_trace(
    l: &Loaded,
    trace: &mut Trace,
    opts: &RunOptions,
    name: &str,
) -> Result<(), RunError> {
    if !trace_on(l, opts) {
        trace.set_recording(false);
        return Ok(());
    }
    if let Some(dir) = &opts.stream_dir {
        trace.stream_to(&dir.join(name))?;
    }
    Ok(())
}

/// The [`RunError`] of a failed kernel run: the component, then one time (see
/// [`drive_reporting`]).
fn sim_failure(e: crate::kernel::SimError) -> RunError {
    let e = match e
        .source
        .downcast::<crate::component::control_loop::ControllerFailed>()
    {
        Ok(f) => {
            return RunError::Controller {
                loop_name: f.loop_name,
                time: f.time,
                source: f.source,
            };
        }
        Err(source) => crate::kernel::SimError { source, ..e },
    };
    RunError::Simulation(match e.source.downcast::<crate::ode::OdeError>() {
        Ok(ode) => SimulationError::ComponentOde {
            component: e.component,
            source: *ode,
        },
        Err(source) => SimulationError::Handler {
            component: e.component,
            time: e.time,
            source,
        },
    })
}
