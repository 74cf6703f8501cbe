//! Scenario files: TOML, validated with located errors, then assembled into a run.
//!
//! The format is documented key by key in `docs/scenario-format.md`. Loading goes:
//! text -> `--set` overrides -> kind-specific typed structure (serde, unknown keys rejected with
//! a "did you mean") -> semantic checks (each naming its key and location). Every failure is a
//! [`ScenarioError`] (exit code 2); nothing is run or written before all checks pass.

pub mod analysis;
pub mod diag;
pub mod limits;
pub mod matrix;
pub mod outputs;

use std::path::{Path, PathBuf};

pub use diag::{ScenarioError, Source};
pub use matrix::{MatrixError, MatrixSpec};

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
    /// `[outputs]`: which files a run writes (default all). Read here for the run options;
    /// each kind's schema also has the field, so that a bad key is reported where it is.
    pub outputs: outputs::OutputsSection,
    /// `[analysis]`: the measurement window (default from t = 0), read like `outputs`.
    pub analysis: analysis::AnalysisSection,
    /// `--allow-large`: lift the soft resource limits (event rates, output rows, sweep size;
    /// `docs/limits.md`). Never lifts a limit that protects correctness.
    pub allow_large: bool,
    /// With `--set` overrides: the file's own text and the overrides, so that an error is
    /// reported at the user's line, or as coming from `--set` ([`Loaded::relocate`]).
    pub overridden: Option<Overridden>,
}

/// The file's text before `--set`, and each override as (dotted key, `key=value` as given).
#[derive(Debug, Clone, PartialEq)]
pub struct Overridden {
    /// The file as read.
    pub raw: String,
    /// The overrides in order.
    pub sets: Vec<(String, String)>,
}

impl Overridden {
    /// An error located in the text after the overrides, told in the user's terms: an error
    /// about an overridden key (or one inside or around it) says it comes from `--set` and has
    /// no file location; any other key is located in the file as read; an error without a key
    /// keeps its message and loses the location (the rewritten text is not the user's).
    pub fn relocate(&self, path: &Path, mut e: ScenarioError) -> ScenarioError {
        match e.key.clone() {
            Some(k) => {
                let hit = self.sets.iter().find(|(sk, _)| {
                    k == *sk || k.starts_with(&format!("{sk}.")) || sk.starts_with(&format!("{k}."))
                });
                match hit {
                    Some((_, spec)) => {
                        e.location = None;
                        e.source_line = None;
                        e.message = format!("{} (the value comes from --set {spec})", e.message);
                    }
                    None => {
                        let src = Source {
                            file: path,
                            text: &self.raw,
                        };
                        let at = src.error_key(&k, String::new());
                        e.location = at.location;
                        e.source_line = at.source_line;
                    }
                }
            }
            None => {
                e.location = None;
                e.source_line = None;
                e.message = format!("{} (in the scenario as rewritten by --set)", e.message);
            }
        }
        e
    }
}

impl Loaded {
    /// An error found in [`Loaded::text`], in the user's terms when `--set` rewrote the text
    /// ([`Overridden::relocate`]); unchanged otherwise.
    pub fn relocate(&self, e: ScenarioError) -> ScenarioError {
        match &self.overridden {
            Some(o) => o.relocate(&self.path, e),
            None => e,
        }
    }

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
///
/// The file must be a regular file of at most [`limits::MAX_SCENARIO_BYTES`]
/// ([`read_input_file`]).
pub fn load(path: &Path, overrides: &[String]) -> Result<Loaded, ScenarioError> {
    let raw = read_input_file(path, limits::MAX_SCENARIO_BYTES, "scenario").map_err(|m| {
        ScenarioError {
            file: path.to_path_buf(),
            location: None,
            key: None,
            message: format!("cannot read the scenario file: {m}"),
            source_line: None,
        }
    })?;
    load_str(path, raw, overrides)
}

/// Reads a text input file (a scenario, a URDF) of at most `limit` bytes, as UTF-8.
///
/// Anything that is not a regular file is refused before it is opened: a FIFO would block the
/// read, a device such as `/dev/zero` never ends, a directory has no text. The size is checked
/// twice: from the metadata before reading, and by reading at most `limit + 1` bytes (a file
/// that grows meanwhile, or a file system that reports no size). `what` names the kind of file
/// in the message ("scenario", "URDF"). No flag lifts the limit (`docs/limits.md`).
pub fn read_input_file(
    path: &Path,
    limit: u64,
    what: &'static str,
) -> Result<String, InputFileError> {
    use std::io::Read;
    let not_regular = || InputFileError::NotRegular {
        path: path.to_path_buf(),
        what,
    };
    let too_large = |size: FileSize| InputFileError::TooLarge {
        path: path.to_path_buf(),
        size,
        limit,
        what,
    };
    let io = |source| InputFileError::Io {
        path: path.to_path_buf(),
        source,
    };
    let (file, len) = open_regular_file(path).map_err(|e| match e {
        OpenError::NotRegular => not_regular(),
        OpenError::Io(e) => io(e),
    })?;
    if len > limit {
        return Err(too_large(FileSize::Bytes(len)));
    }
    let mut bytes = Vec::with_capacity(usize::try_from(len).unwrap_or(0));
    file.take(limit.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > limit {
        return Err(too_large(FileSize::MoreThan(limit)));
    }
    String::from_utf8(bytes).map_err(|e| InputFileError::NotUtf8 {
        path: path.to_path_buf(),
        offset: e.utf8_error().valid_up_to(),
    })
}

/// Why [`open_regular_file`] opened nothing.
#[derive(Debug)]
pub enum OpenError {
    /// A directory, device, FIFO or socket.
    NotRegular,
    /// The metadata or the open failed (`NotFound` among them).
    Io(std::io::Error),
}

/// Opens `path` for reading if it is a regular file (a symbolic link is followed); returns
/// the file and its length. Anything else is refused before it is opened: opening a FIFO
/// blocks until something writes to it, a device such as `/dev/zero` never ends, a directory
/// has no bytes. What was opened is checked again (the path may have been replaced between
/// the two calls). Every input file kairos reads goes through it: scenarios and URDFs
/// ([`read_input_file`]), FMUs, and the files of a run directory read back.
pub fn open_regular_file(path: &Path) -> Result<(std::fs::File, u64), OpenError> {
    let meta = std::fs::metadata(path).map_err(OpenError::Io)?;
    if !meta.is_file() {
        return Err(OpenError::NotRegular);
    }
    let file = std::fs::File::open(path).map_err(OpenError::Io)?;
    match file.metadata() {
        Ok(m) if m.is_file() => Ok((file, m.len())),
        _ => Err(OpenError::NotRegular),
    }
}

/// The size of a file above its limit ([`InputFileError::TooLarge`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileSize {
    /// As its metadata gives it.
    Bytes(u64),
    /// Found while reading: more than this many bytes.
    MoreThan(u64),
}

impl std::fmt::Display for FileSize {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FileSize::Bytes(n) => write!(f, "{n} bytes"),
            FileSize::MoreThan(n) => write!(f, "more than {n} bytes"),
        }
    }
}

/// Why a text input file cannot be read ([`read_input_file`]); `what` names the kind of file.
#[derive(Debug, thiserror::Error)]
pub enum InputFileError {
    /// A directory, device, FIFO or socket.
    #[error(
        "`{}` is not a regular file (a directory, device, FIFO or socket); a {what} file must be a regular file",
        .path.display()
    )]
    NotRegular {
        /// The path.
        path: PathBuf,
        /// The kind of file ("scenario", "URDF").
        what: &'static str,
    },
    /// Above the size limit.
    #[error(
        "`{}` is {size}, above the limit of {limit} bytes ({} MiB) for a {what} file (a hard limit, docs/limits.md)",
        .path.display(),
        .limit / (1024 * 1024)
    )]
    TooLarge {
        /// The path.
        path: PathBuf,
        /// Its size.
        size: FileSize,
        /// The limit (bytes).
        limit: u64,
        /// The kind of file.
        what: &'static str,
    },
    /// The metadata, the open or the read failed.
    #[error("`{}`: {source}", .path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Not UTF-8.
    #[error("`{}` is not UTF-8 text (invalid byte at offset {offset})", .path.display())]
    NotUtf8 {
        /// The path.
        path: PathBuf,
        /// The offset of the first invalid byte.
        offset: usize,
    },
}

/// Why a `--set dotted.key=value` override cannot be applied ([`apply_override`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OverrideError {
    /// No `=`.
    #[error("expected dotted.key=value")]
    NoEquals,
    /// Nothing before the `=`.
    #[error("empty key")]
    EmptyKey,
    /// A part of the key that indexes an array is not a number.
    #[error("`{0}`: an index into an array is a number")]
    NotAnIndex(String),
    /// An index past the array's end.
    #[error("index {index} is out of range (the array has {len} elements)")]
    OutOfRange {
        /// The index.
        index: usize,
        /// The array's length.
        len: usize,
    },
    /// A part of the key under a value that is neither a table nor an array.
    #[error("`{0}`: the key before it is not a table or an array")]
    NotContainer(String),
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
    let (text, overridden) = if overrides.is_empty() {
        (raw, None)
    } else {
        for o in overrides {
            apply_override(&mut doc, o).map_err(|m| err(format!("--set {o}: {m}")))?;
        }
        let text = toml::to_string(&doc)
            .map_err(|e| err(format!("cannot re-serialise after --set: {e}")))?;
        let sets = overrides
            .iter()
            .map(|o| {
                let key = o.split_once('=').map_or(o.as_str(), |(k, _)| k).trim();
                (key.to_string(), o.clone())
            })
            .collect();
        (text, Some(Overridden { raw, sets }))
    };
    let relocate = |e: ScenarioError| match &overridden {
        Some(o) => o.relocate(path, e),
        None => e,
    };
    (|| -> Result<(), ScenarioError> {
        let src = Source {
            file: path,
            text: &text,
        };
        check_finite(&src, &doc, "")?;
        if let Some(t) = &sweep {
            check_finite(&src, t, "sweep.")?;
        }
        Ok(())
    })()
    .map_err(relocate)?;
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
                return Err(relocate(src.error_key(
                    "simulation.kind",
                    format!("unknown kind `{other}`: expected one of `oscillator`, `plant`, `network`, `pbasc`, `control`{hint}"),
                )));
            }
        },
        Some(_) => {
            let src = Source {
                file: path,
                text: &text,
            };
            return Err(relocate(
                src.error_key("simulation.kind", "expected a string"),
            ));
        }
        None => {
            let src = Source {
                file: path,
                text: &text,
            };
            let msg = "missing `[simulation]` table with `kind = \"...\"` (oscillator, plant, network, pbasc or control)";
            return Err(relocate(if doc.contains_key("simulation") {
                src.error_key("simulation.kind", msg)
            } else {
                src.error_at(Some(0), Some("simulation".into()), msg.into())
            }));
        }
    };
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    // A malformed [outputs] is reported by the kind's own reading, at its key.
    let outputs = doc
        .get("outputs")
        .and_then(|v| <outputs::OutputsSection as serde::Deserialize>::deserialize(v.clone()).ok())
        .unwrap_or_default();
    let analysis = doc
        .get("analysis")
        .and_then(|v| {
            <analysis::AnalysisSection as serde::Deserialize>::deserialize(v.clone()).ok()
        })
        .unwrap_or_default();
    Ok(Loaded {
        path: path.to_path_buf(),
        dir,
        text,
        kind,
        sweep,
        outputs,
        analysis,
        allow_large: false,
        overridden,
    })
}

/// Rejects NaN and infinities anywhere in a parsed document (after `--set` overrides), at their
/// dotted key (array elements by index: `plant.q0.1`). TOML accepts `nan` and `inf` as floats;
/// no key of any kind means them, and downstream checks written as `x >= 0.0` or `a <= b` let
/// NaN through, so this is done once for every number. `prefix` is prepended to every key.
pub fn check_finite(
    src: &Source<'_>,
    table: &toml::Table,
    prefix: &str,
) -> Result<(), ScenarioError> {
    fn walk(src: &Source<'_>, v: &toml::Value, key: &mut String) -> Result<(), ScenarioError> {
        match v {
            toml::Value::Float(x) if !x.is_finite() => Err(src.error_key(
                key,
                format!(
                    "must be a finite number, got {x} (NaN and infinities are not accepted \
                     anywhere in a scenario)"
                ),
            )),
            toml::Value::Table(t) => {
                for (k, v) in t {
                    let len = key.len();
                    if !key.is_empty() && !key.ends_with('.') {
                        key.push('.');
                    }
                    key.push_str(k);
                    walk(src, v, key)?;
                    key.truncate(len);
                }
                Ok(())
            }
            toml::Value::Array(a) => {
                for (i, v) in a.iter().enumerate() {
                    let len = key.len();
                    key.push_str(&format!(".{i}"));
                    walk(src, v, key)?;
                    key.truncate(len);
                }
                Ok(())
            }
            _ => Ok(()),
        }
    }
    for (k, v) in table {
        let mut key = format!("{prefix}{k}");
        walk(src, v, &mut key)?;
    }
    Ok(())
}

/// Applies one `dotted.key=value` override to a TOML table, creating tables on the way.
pub fn apply_override(doc: &mut toml::Table, spec: &str) -> Result<(), OverrideError> {
    let (key, value) = spec.split_once('=').ok_or(OverrideError::NoEquals)?;
    let key = key.trim();
    if key.is_empty() {
        return Err(OverrideError::EmptyKey);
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
                    .map_err(|_| OverrideError::NotAnIndex(p.to_string()))?;
                let len = a.len();
                let slot = a
                    .get_mut(i)
                    .ok_or(OverrideError::OutOfRange { index: i, len })?;
                if last {
                    *slot = parsed;
                    return Ok(());
                }
                slot
            }
            _ => {
                return Err(OverrideError::NotContainer(p.to_string()));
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
        s.duration <= limits::MAX_DURATION,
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
        Method::Dopri5 {
            rtol,
            atol,
            h_max,
            h_init,
        }
        | Method::Rosenbrock {
            rtol,
            atol,
            h_max,
            h_init,
        } => {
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
            )?;
            require(
                src,
                !h_max.is_some_and(SimDuration::is_zero),
                "simulation.integrator.h_max",
                "must be a positive duration (the largest step)",
            )?;
            require(
                src,
                !h_init.is_some_and(SimDuration::is_zero),
                "simulation.integrator.h_init",
                "must be a positive duration (the first step)",
            )?;
            if let (Some(h0), Some(hm)) = (h_init, h_max) {
                require(
                    src,
                    h0 <= hm,
                    "simulation.integrator.h_init",
                    format!("the first step h_init = {h0} must not exceed h_max = {hm}"),
                )?;
            }
            Ok(())
        }
    }
}
