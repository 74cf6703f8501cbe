//! Scenario files: TOML, validated with located errors, then assembled into a run.
//!
//! The format is documented key by key in `docs/scenario-format.md`. Loading goes:
//! text -> `--set` overrides -> kind-specific typed structure (serde, unknown keys rejected with
//! a "did you mean") -> semantic checks (each naming its key and location). Every failure is a
//! [`ScenarioError`] (exit code 2); nothing is run or written before all checks pass.

pub mod diag;
pub mod matrix;

use std::path::{Path, PathBuf};

pub use diag::{ScenarioError, Source};
pub use matrix::MatrixSpec;

use crate::ode::Method;
use crate::time::SimDuration;

/// The `[simulation]` table, common to every kind.
#[derive(Debug, Clone, serde::Deserialize, serde::Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Simulation {
    /// Which experiment this file describes: `oscillator`, `plant`, `network`, `pbasc` or
    /// `control`.
    pub kind: Kind,
    /// Free text, copied to the summary.
    #[serde(default)]
    pub description: String,
    /// Simulated duration (e.g. `"20 s"`).
    pub duration: SimDuration,
    /// Master seed of every random stream (overridden by `--seed`).
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Period of `trace.csv` rows (dense output; no effect on accuracy).
    #[serde(default = "default_log_period")]
    pub log_period: SimDuration,
    /// ODE integrator and tolerances.
    #[serde(default)]
    pub integrator: Method,
}

fn default_seed() -> u64 {
    1
}
fn default_log_period() -> SimDuration {
    SimDuration::from_millis(1)
}

/// Scenario kinds.
#[derive(
    Debug, Clone, Copy, serde::Deserialize, serde::Serialize, PartialEq, Eq, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// Damped mass-spring plant, periodic sampler, proportional controller (the first example).
    Oscillator,
    /// A URDF robot alone: free swing or constant torque.
    Plant,
    /// A network alone, for MAC timing studies.
    Network,
    /// The paper's PBASC (or FSP) architecture around a URDF robot.
    Pbasc,
    /// Loops composed of parts: plants, samplers, controllers, holds (`docs/control-loops.md`).
    Control,
}

/// A scenario read from disk, overrides applied, not yet typed.
#[derive(Debug, Clone)]
pub struct Loaded {
    /// The file it came from.
    pub path: PathBuf,
    /// The directory relative paths (URDF) are resolved against.
    pub dir: PathBuf,
    /// The text after overrides (what errors point into).
    pub text: String,
    /// The kind named in `[simulation]`.
    pub kind: Kind,
    /// The `[sweep]` table, if any (read by `kairos sweep`; every kind's schema has a `sweep`
    /// field that accepts and ignores it, so that error locations stay those of the file).
    pub sweep: Option<toml::Table>,
    /// `--allow-large`: lift the soft resource limits (event rates, output rows, sweep size;
    /// `docs/limits.md`). Never lifts a limit that protects correctness.
    pub allow_large: bool,
}

impl Loaded {
    /// Error builder located in this scenario's text.
    pub fn source(&self) -> Source<'_> {
        Source {
            file: &self.path,
            text: &self.text,
        }
    }

    /// Deserialises the whole file as `T` (a kind-specific schema).
    pub fn typed<T: serde::de::DeserializeOwned>(&self) -> Result<T, ScenarioError> {
        toml::from_str(&self.text).map_err(|e| self.source().from_toml(&e))
    }
}

/// Reads a scenario and applies `--set dotted.key=value` overrides (each value parsed as a TOML
/// value, or taken as a string if it is not one).
pub fn load(path: &Path, overrides: &[String]) -> Result<Loaded, ScenarioError> {
    let raw = std::fs::read_to_string(path).map_err(|e| ScenarioError {
        file: path.to_path_buf(),
        location: None,
        key: None,
        message: format!("cannot read the scenario file: {e}"),
        source_line: None,
    })?;
    load_str(path, raw, overrides)
}

/// [`load`] of a text already in memory, as if read from `path` (which names the file in
/// errors and is the base of relative paths; it is not read).
pub fn load_str(path: &Path, raw: String, overrides: &[String]) -> Result<Loaded, ScenarioError> {
    let err = |m: String| ScenarioError {
        file: path.to_path_buf(),
        location: None,
        key: None,
        message: m,
        source_line: None,
    };
    let src = Source {
        file: path,
        text: &raw,
    };
    let mut doc: toml::Table = toml::from_str(&raw).map_err(|e| src.from_toml(&e))?;
    let sweep = match doc.remove("sweep") {
        None => None,
        Some(toml::Value::Table(t)) => Some(t),
        Some(_) => return Err(src.error_key("sweep", "expected a table `[sweep]`")),
    };
    let text = if overrides.is_empty() {
        raw
    } else {
        for o in overrides {
            apply_override(&mut doc, o).map_err(|m| err(format!("--set {o}: {m}")))?;
        }
        toml::to_string(&doc).map_err(|e| err(format!("cannot re-serialise after --set: {e}")))?
    };
    let kind = match doc.get("simulation").and_then(|s| s.get("kind")) {
        Some(toml::Value::String(k)) => match k.as_str() {
            "oscillator" => Kind::Oscillator,
            "plant" => Kind::Plant,
            "network" => Kind::Network,
            "pbasc" => Kind::Pbasc,
            "control" => Kind::Control,
            other => {
                let src = Source {
                    file: path,
                    text: &text,
                };
                let hint = diag::closest(
                    other,
                    &["oscillator", "plant", "network", "pbasc", "control"],
                )
                .map(|s| format!("; did you mean `{s}`?"))
                .unwrap_or_default();
                return Err(src.error_key(
                    "simulation.kind",
                    format!("unknown kind `{other}`: expected one of `oscillator`, `plant`, `network`, `pbasc`, `control`{hint}"),
                ));
            }
        },
        Some(_) => {
            let src = Source {
                file: path,
                text: &text,
            };
            return Err(src.error_key("simulation.kind", "expected a string"));
        }
        None => {
            let src = Source {
                file: path,
                text: &text,
            };
            let msg = "missing `[simulation]` table with `kind = \"...\"` (oscillator, plant, network, pbasc or control)";
            return Err(if doc.contains_key("simulation") {
                src.error_key("simulation.kind", msg)
            } else {
                src.error_at(Some(0), Some("simulation".into()), msg.into())
            });
        }
    };
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    Ok(Loaded {
        path: path.to_path_buf(),
        dir,
        text,
        kind,
        sweep,
        allow_large: false,
    })
}

/// Applies one `dotted.key=value` override to a TOML table, creating tables on the way.
pub fn apply_override(doc: &mut toml::Table, spec: &str) -> Result<(), String> {
    let (key, value) = spec.split_once('=').ok_or("expected dotted.key=value")?;
    let key = key.trim();
    if key.is_empty() {
        return Err("empty key".into());
    }
    let value = value.trim();
    let parsed: toml::Value = toml::from_str::<toml::Table>(&format!("v = {value}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(value.to_string()));
    let parts: Vec<&str> = key.split('.').collect();
    // Walk tables by name and arrays of tables by index (`network.traffic.0.count`).
    let (first, rest) = parts.split_first().expect("non-empty");
    let mut cur: &mut toml::Value = doc
        .entry(first.to_string())
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    if rest.is_empty() {
        *cur = parsed;
        return Ok(());
    }
    for (k, p) in rest.iter().enumerate() {
        let last = k + 1 == rest.len();
        cur = match cur {
            toml::Value::Table(t) => {
                if last {
                    t.insert(p.to_string(), parsed);
                    return Ok(());
                }
                t.entry(p.to_string())
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            }
            toml::Value::Array(a) => {
                let i: usize = p
                    .parse()
                    .map_err(|_| format!("`{p}`: an index into an array is a number"))?;
                let len = a.len();
                let slot = a.get_mut(i).ok_or(format!(
                    "index {i} is out of range (the array has {len} elements)"
                ))?;
                if last {
                    *slot = parsed;
                    return Ok(());
                }
                slot
            }
            _ => {
                return Err(format!(
                    "`{p}`: the key before it is not a table or an array"
                ));
            }
        };
    }
    Ok(())
}

/// Semantic-check helper: `Ok` if `cond`, else an error at `key`.
pub fn require(
    src: &Source<'_>,
    cond: bool,
    key: &str,
    msg: impl Into<String>,
) -> Result<(), ScenarioError> {
    if cond {
        Ok(())
    } else {
        Err(src.error_key(key, msg))
    }
}

/// Checks shared by every kind.
pub fn check_simulation(src: &Source<'_>, s: &Simulation) -> Result<(), ScenarioError> {
    // 2^53 ns (about 104 days) is where f64 seconds stop being exact at the ODE boundary
    // (`src/time.rs`); beyond it instants would also come close to u64 overflow.
    require(
        src,
        s.duration <= SimDuration::from_secs(100 * 86_400),
        "simulation.duration",
        "must not exceed 100 days (2^53 ns is the limit of exact float seconds)",
    )?;
    require(
        src,
        !s.duration.is_zero(),
        "simulation.duration",
        "must be a positive duration",
    )?;
    require(
        src,
        !s.log_period.is_zero(),
        "simulation.log_period",
        "must be a positive duration",
    )?;
    match &s.integrator {
        Method::Rk4 { step } => require(
            src,
            !step.is_zero(),
            "simulation.integrator.step",
            "must be a positive duration",
        ),
        Method::Dopri5 { rtol, atol, .. } | Method::Rosenbrock { rtol, atol, .. } => {
            require(
                src,
                *rtol > 0.0 && rtol.is_finite(),
                "simulation.integrator.rtol",
                "must be a positive number",
            )?;
            require(
                src,
                *atol > 0.0 && atol.is_finite(),
                "simulation.integrator.atol",
                "must be a positive number",
            )
        }
    }
}
