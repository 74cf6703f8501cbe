//! Runs: check a scenario, run it once, collect its files and summary.
//!
//! [`prepare`] validates without running (what `kairos check` and `kairos explain` call) and
//! returns the [`Resolved`] scenario; [`run`] runs a resolved scenario once and returns the
//! output files as bytes, in memory, so that the caller writes them atomically and sweeps can
//! keep only summaries.

pub mod common;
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

pub use common::{
    ControllersError, ExternalLaws, LawFactory, Outcome, RunError, RunOptions, RunResult,
    SimulationError, WriteRunError,
};

use crate::scenario::{Kind, Loaded, ScenarioError};
use common::{finish_files, to_toml};

/// A scenario parsed and validated once, with what every run of it shares (robots read from
/// their URDF files, matrices built, the resolved TOML): the stage between
/// [`crate::scenario::load`] and [`run`]. `kairos run` prepares once and runs once; a sweep
/// prepares each grid point once and runs all its replications from it.
pub struct Resolved {
    loaded: Loaded,
    resolved_toml: String,
    scenario: Prepared,
}

/// The validated scenario of each kind, as its `run` takes it (boxed: the kinds differ much
/// in size).
pub enum Prepared {
    /// `kind = "oscillator"`.
    Oscillator(Box<oscillator::OscillatorScenario>),
    /// `kind = "plant"`: the scenario and its robot.
    Plant(Box<plant::Prepared>),
    /// `kind = "network"`.
    Network(Box<network::NetworkScenario>),
    /// `kind = "pbasc"`: the scenario, its robot and the loop's gains.
    Pbasc(Box<pbasc::Prepared>),
    /// `kind = "control"`: the resolved loops and their built plants.
    Control(Box<control::Prepared>),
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
            (Prepared::Oscillator(Box::new(s)), t)
        }
        Kind::Pbasc => {
            let p = pbasc::prepare(l)?;
            let t = to_toml(l, &p.s)?;
            (Prepared::Pbasc(Box::new(p)), t)
        }
        Kind::Plant => {
            let p = plant::prepare(l)?;
            let t = to_toml(l, &p.s)?;
            (Prepared::Plant(Box::new(p)), t)
        }
        Kind::Network => {
            let s = network::prepare(l)?;
            let t = to_toml(l, &s)?;
            (Prepared::Network(Box::new(s)), t)
        }
        Kind::Control => {
            let p = control::prepare(l)?;
            let t = to_toml(l, &p.s)?;
            (Prepared::Control(Box::new(p)), t)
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
        return Err(ControllersError::NoLoops {
            name: name.to_string(),
            kind: l.kind,
        }
        .into());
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

/// Draws every plot of the run or sweep in `dir` ([`crate::output::plot::draw_run`]), the
/// schedule charts with the rows and deadlines of the node CPUs of the run's
/// `scenario.resolved.toml` ([`schedule_tasks`]); returns the files written.
pub fn draw_plots(
    dir: &std::path::Path,
    fmt: crate::output::plot::Format,
) -> Result<Vec<String>, crate::output::chart::PlotError> {
    crate::output::plot::draw_run(dir, fmt, &schedule_tasks(dir))
}

/// Node name -> its tasks and handlers, for the schedule charts of the run in `dir`: the
/// kernel configurations its `scenario.resolved.toml` gives (`kind = "pbasc"`: `[nodes.plant]`
/// and `[nodes.controller]` for the nodes that have a `schedule_<node>.csv`; `kind =
/// "control"`: every `[nodes.<node>]`). Empty when the file is missing or of another kind.
pub fn schedule_tasks(
    dir: &std::path::Path,
) -> std::collections::BTreeMap<String, crate::output::plot_schedule::NodeTasks> {
    let Some(text) = crate::output::chart::resolved_toml(dir) else {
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
/// `[outputs] plots` is on, and `report.html` last. Returns the directory written.
pub fn write_run_dir(
    l: &Loaded,
    out: &std::path::Path,
    force: bool,
    files: &[(String, Vec<u8>)],
    plots: Option<crate::output::plot::Format>,
) -> Result<std::path::PathBuf, WriteRunError> {
    use crate::output::OutputDir;
    use crate::output::safety::Guard;
    let guard = Guard::for_scenario(&l.path, &l.dir, &l.text);
    let mut dir = OutputDir::create(out, force, &guard)?;
    for (name, bytes) in files {
        dir.write(name, bytes)?;
    }
    let fmt = plots.filter(|_| l.outputs.plots);
    if let Some(fmt) = fmt {
        draw_plots(dir.tmp_path(), fmt).map_err(WriteRunError::Plots)?;
    }
    crate::output::report::write_report(dir.tmp_path(), fmt.is_some())?;
    Ok(dir.commit()?)
}
