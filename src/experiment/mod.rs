//! Runs: check a scenario, run it once, collect its files and summary.
//!
//! [`prepare`] validates without running (what `kairos check` and `kairos explain` call) and
//! returns the [`Resolved`] scenario; [`run`] runs a resolved scenario once and returns the
//! output files as bytes, in memory, so that the caller writes them atomically and sweeps can
//! keep only summaries.

pub mod control;
pub mod loops;
pub mod network;
pub mod network_section;
pub mod nodes;
pub mod oscillator;
pub mod pbasc;
pub mod plant;
pub mod sampling;
pub mod sweep;

use crate::kernel::Kernel;
use crate::output::Trace;
use crate::scenario::{Kind, Loaded, ScenarioError};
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
    Simulation(String),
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
    Controllers(String),
    /// A file streamed into the output directory during the run could not be written (exit
    /// code 1; the partial directory is removed).
    #[error("{0}")]
    Output(#[from] crate::output::OutputError),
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
/// files it collected. [`run`] adds the standard files ([`finish_files`]) to make the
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

/// A scenario parsed and validated once, with what every run of it shares (robots read from
/// their URDF files, matrices built, the resolved TOML): the stage between
/// [`crate::scenario::load`] and [`run`]. `kairos run` prepares once and runs once; a sweep
/// prepares each grid point once and runs all its replications from it.
pub struct Resolved {
    loaded: Loaded,
    resolved_toml: String,
    scenario: Prepared,
}

/// The validated scenario of each kind, as its `run` takes it.
pub enum Prepared {
    /// `kind = "oscillator"`.
    Oscillator(oscillator::OscillatorScenario),
    /// `kind = "plant"`: the scenario and its robot.
    Plant(plant::Prepared),
    /// `kind = "network"`.
    Network(network::NetworkScenario),
    /// `kind = "pbasc"`: the scenario, its robot and the loop's gains.
    Pbasc(pbasc::Prepared),
    /// `kind = "control"`: the resolved loops and their built plants.
    Control(control::Prepared),
}

impl Resolved {
    /// The kind.
    pub fn kind(&self) -> Kind {
        self.loaded.kind
    }
    /// The scenario as loaded (its text, directory, `[outputs]`).
    pub fn loaded(&self) -> &Loaded {
        &self.loaded
    }
    /// The resolved scenario as TOML, every default filled in (what `kairos explain` prints
    /// and each run writes as `scenario.resolved.toml`).
    pub fn resolved_toml(&self) -> &str {
        &self.resolved_toml
    }
    /// The validated scenario of its kind.
    pub fn prepared(&self) -> &Prepared {
        &self.scenario
    }
}

impl std::fmt::Debug for Resolved {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Resolved")
            .field("kind", &self.loaded.kind)
            .field("path", &self.loaded.path)
            .finish_non_exhaustive()
    }
}

/// Parses and validates once (URDF files read, FMUs checked); nothing runs. What `kairos
/// check` and `kairos explain` call, and what [`run`] takes.
pub fn prepare(l: &Loaded) -> Result<Resolved, ScenarioError> {
    prepare_here(l).map_err(|e| l.relocate(e))
}

fn prepare_here(l: &Loaded) -> Result<Resolved, ScenarioError> {
    let (scenario, resolved_toml) = match l.kind {
        Kind::Oscillator => {
            let s = oscillator::prepare(l)?;
            let t = s.resolved_toml()?;
            (Prepared::Oscillator(s), t)
        }
        Kind::Pbasc => {
            let p = pbasc::prepare(l)?;
            let t = to_toml(l, &p.s)?;
            (Prepared::Pbasc(p), t)
        }
        Kind::Plant => {
            let p = plant::prepare(l)?;
            let t = to_toml(l, &p.s)?;
            (Prepared::Plant(p), t)
        }
        Kind::Network => {
            let s = network::prepare(l)?;
            let t = to_toml(l, &s)?;
            (Prepared::Network(s), t)
        }
        Kind::Control => {
            let p = control::prepare(l)?;
            let t = to_toml(l, &p.s)?;
            (Prepared::Control(p), t)
        }
    };
    Ok(Resolved {
        loaded: l.clone(),
        resolved_toml,
        scenario,
    })
}

/// Runs a prepared scenario once: simulates, then adds the standard files to the kind's.
pub fn run(r: &Resolved, opts: &RunOptions) -> Result<RunResult, RunError> {
    let l = &r.loaded;
    if l.kind != Kind::Control
        && let Some(name) = opts.controllers.names().next()
    {
        return Err(RunError::Controllers(format!(
            "controllers: `{name}` names no loop: only kind = \"control\" scenarios have loops \
             with controller kind = \"python\" (this one is kind = \"{}\")",
            format!("{:?}", l.kind).to_lowercase()
        )));
    }
    let o = match &r.scenario {
        Prepared::Oscillator(s) => oscillator::run(l, s, opts),
        Prepared::Pbasc(p) => pbasc::run(l, p, opts),
        Prepared::Plant(p) => plant::run(l, p, opts),
        Prepared::Network(s) => network::run(l, s, opts),
        Prepared::Control(p) => control::run(l, p, opts),
    }
    .map_err(|e| match e {
        RunError::Scenario(e) => RunError::Scenario(l.relocate(e)),
        other => other,
    })?;
    let out = finish_files(l, &r.resolved_toml, o.seed, &o.summary, o.files);
    Ok(RunResult {
        summary: o.summary,
        files: out.files,
        streamed: out.streamed,
        headline: o.headline,
    })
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

/// The JSON Schema (draft 2020-12) of the scenario format, as `kairos schema` prints it and
/// `docs/kairos.schema.json` stores it (a test keeps the two equal).
///
/// One document for every kind: `oneOf` the five kind schemas, each of which pins
/// `simulation.kind` to its name with a `const`, so a validator (or an editor such as Taplo)
/// picks the kind's keys from that one value. The kind schemas are derived from the same serde
/// structures that read the files (`schemars` follows the serde attributes: defaults, renames,
/// tags, `deny_unknown_fields` as `additionalProperties: false`), so they cannot disagree on
/// key names. Semantic rules (T_min <= T_max, 0 < rho < rho_0, ...) are not in the schema:
/// `kairos check` enforces them.
pub fn json_schema() -> String {
    // Stable bytes: serde_json's map is sorted (no `preserve_order`).
    let mut s =
        serde_json::to_string_pretty(&json_schema_value()).expect("a JSON value serialises");
    s.push('\n');
    s
}

/// [`json_schema`] as a JSON value.
pub fn json_schema_value() -> serde_json::Value {
    use serde_json::{Value, json};
    let mut generator = schemars::generate::SchemaSettings::draft2020_12().into_generator();
    let kinds: [(&str, Value); 5] = [
        (
            "oscillator",
            generator
                .subschema_for::<oscillator::OscillatorScenario>()
                .to_value(),
        ),
        (
            "plant",
            generator.subschema_for::<plant::PlantScenario>().to_value(),
        ),
        (
            "network",
            generator
                .subschema_for::<network::NetworkScenario>()
                .to_value(),
        ),
        (
            "pbasc",
            generator.subschema_for::<pbasc::PbascScenario>().to_value(),
        ),
        (
            "control",
            generator
                .subschema_for::<control::ControlScenario>()
                .to_value(),
        ),
    ];
    let mut defs = generator.take_definitions(true);
    let mut one_of = Vec::new();
    for (kind, reference) in kinds {
        // `{"$ref": "#/$defs/PbascScenario"}`: pin `simulation.kind` inside that definition.
        let name = reference["$ref"]
            .as_str()
            .and_then(|r| r.strip_prefix("#/$defs/"))
            .expect("scenario structs are named definitions")
            .to_string();
        if let Some(sim) = defs
            .get_mut(&name)
            .and_then(|d| d.pointer_mut("/properties/simulation"))
        {
            let base = sim.clone();
            *sim = json!({
                "allOf": [base],
                "properties": { "kind": { "const": kind } },
                "required": ["kind"],
            });
        }
        one_of.push(reference);
    }
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "kairos scenario",
        "description": "A kairos scenario file (TOML). `simulation.kind` selects the kind: oscillator, plant, network, pbasc or control. Every key is documented in docs/scenario-format.md; `kairos check FILE` validates a file, including the semantic rules this schema cannot express.",
        "type": "object",
        "required": ["simulation"],
        "oneOf": one_of,
        "$defs": Value::Object(defs),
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
        let bad = |e: std::io::Error| RunError::Simulation(format!("frames.pcap: {e}"));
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

/// Draws every plot of the run or sweep in `dir` ([`crate::output::plot::draw_run`]), the
/// schedule charts with the rows and deadlines of the node CPUs of the run's
/// `scenario.resolved.toml` ([`schedule_tasks`]); returns the files written.
pub fn draw_plots(
    dir: &std::path::Path,
    fmt: crate::output::plot::Format,
) -> Result<Vec<String>, String> {
    crate::output::plot::draw_run(dir, fmt, &schedule_tasks(dir))
}

/// Node name -> its tasks and handlers, for the schedule charts of the run in `dir`: the
/// kernel configurations its `scenario.resolved.toml` gives (`kind = "pbasc"`: `[nodes.plant]`
/// and `[nodes.controller]` for the nodes that have a `schedule_<node>.csv`; `kind =
/// "control"`: every `[nodes.<node>]`). Empty when the file is missing or of another kind.
pub fn schedule_tasks(
    dir: &std::path::Path,
) -> std::collections::BTreeMap<String, crate::output::plot_schedule::NodeTasks> {
    let Ok(text) = std::fs::read_to_string(dir.join("scenario.resolved.toml")) else {
        return Default::default();
    };
    let kind = toml::from_str::<toml::Table>(&text)
        .ok()
        .and_then(|t| Some(t.get("simulation")?.get("kind")?.as_str()?.to_string()));
    let cfgs = match kind.as_deref() {
        Some("control") => control::node_configs(&text),
        Some("pbasc") => {
            let mut names: Vec<String> = std::fs::read_dir(dir)
                .into_iter()
                .flatten()
                .filter_map(|e| e.ok())
                .filter_map(|e| {
                    let n = e.file_name().to_string_lossy().into_owned();
                    Some(
                        n.strip_prefix("schedule_")?
                            .strip_suffix(".csv")?
                            .to_string(),
                    )
                })
                .collect();
            names.sort();
            nodes::node_configs(&text, &names)
        }
        _ => Vec::new(),
    };
    cfgs.iter()
        .map(|c| {
            (
                c.name.clone(),
                crate::output::plot_schedule::NodeTasks::of(c),
            )
        })
        .collect()
}

/// Writes a run's files (all held in memory, as a library run returns them) into the
/// directory `out` the way `kairos run` does: atomically, under the data-safety rules of
/// `--force` (`docs/outputs.md`), with the plots drawn when `plots` is given and
/// `[outputs] plots` is on, and `report.html` last. Returns the directory written, or the exit code the CLI would give
/// and the message.
pub fn write_run_dir(
    l: &Loaded,
    out: &std::path::Path,
    force: bool,
    files: &[(String, Vec<u8>)],
    plots: Option<crate::output::plot::Format>,
) -> Result<std::path::PathBuf, (i32, String)> {
    use crate::output::OutputDir;
    use crate::output::safety::Guard;
    let guard = Guard::for_scenario(&l.path, &l.dir, &l.text);
    let err = |e: crate::output::OutputError| (e.exit_code(), e.to_string());
    let mut dir = OutputDir::create(out, force, &guard).map_err(err)?;
    for (name, bytes) in files {
        dir.write(name, bytes).map_err(err)?;
    }
    let fmt = plots.filter(|_| l.outputs.plots);
    if let Some(fmt) = fmt {
        draw_plots(dir.tmp_path(), fmt).map_err(|e| (1, format!("drawing plots: {e}")))?;
    }
    crate::output::report::write_report(dir.tmp_path(), fmt.is_some())
        .map_err(|e| (1, format!("writing the report: {e}")))?;
    dir.commit().map_err(err)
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
    match e.source.downcast_ref::<crate::ode::OdeError>() {
        Some(ode) => RunError::Simulation(format!("component '{}': {ode}", e.component)),
        None => RunError::Simulation(format!(
            "component '{}' at t = {}: {}",
            e.component, e.time, e.source
        )),
    }
}
