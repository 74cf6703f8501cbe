//! The plan of a sweep: the grid (the `[sweep]` table and `--grid` arguments), its grid points in
//! canonical order ([`Meta::point_grid`]), the size limits, and every point's scenario loaded
//! and prepared before anything runs ([`plan()`]; its replications run from it). [`Meta`] is what `sweep.json` holds, and
//! [`sweep_id`] the hash that tells one sweep from another.

use std::collections::BTreeMap;

use serde_json::{Map, Value, json};

use super::seeds::{FORMAT, SeedMode, Shard, point_key, run_index};
use super::{SweepError, SweepOptions};
use crate::experiment::{Resolved, prepare};
use crate::output::safety::Guard;
use crate::output::sha256_hex;
use crate::scenario::{self, Loaded, ScenarioError};

/// One grid key and its values.
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    /// Dotted scenario key (`network.loss`).
    pub key: String,
    /// Values, in the order listed.
    pub values: Vec<toml::Value>,
}

/// `sweep.json`: the identity and layout of a sweep.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Meta {
    /// [`FORMAT`].
    pub format: String,
    /// kairos version that ran it.
    pub kairos_version: String,
    /// File name of the scenario.
    pub scenario_file: Option<String>,
    /// SHA-256 of the resolved base scenario (after `--set`, before the grid).
    pub scenario_sha256: String,
    /// SHA-256 identifying the sweep (see [`sweep_id`]).
    pub sweep_id: String,
    /// Grid keys (sorted) and their values.
    pub grid: Vec<AxisMeta>,
    /// Number of grid points.
    pub points: u64,
    /// Replications per point.
    pub runs_per_point: u64,
    /// `points * runs_per_point`.
    pub total_runs: u64,
    /// `--seed`, if given.
    pub seed_override: Option<u64>,
    /// Run index derivation.
    pub seeds: SeedMode,
    /// The shard this directory holds (`null`: the whole sweep).
    pub shard: Option<Shard>,
    /// The run-index derivation in words.
    pub run_index_derivation: String,
    /// `[sweep] plots`: the metrics to plot instead of the kind's headline metrics (absent
    /// when the scenario does not choose). Not part of [`sweep_id`]: plots do not change runs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plots: Option<Vec<String>>,
}

/// One grid key of `sweep.json`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AxisMeta {
    /// Dotted key.
    pub key: String,
    /// Values as JSON.
    pub values: Vec<Value>,
}

impl Meta {
    /// Indices of point `g` into each axis (last axis fastest).
    fn indices(&self, g: u64) -> Vec<usize> {
        let mut idx = vec![0; self.grid.len()];
        let mut rest = g;
        for (i, a) in self.grid.iter().enumerate().rev() {
            let n = a.values.len() as u64;
            idx[i] = (rest % n) as usize;
            rest /= n;
        }
        idx
    }

    /// The grid values of point `g` as a JSON object.
    pub fn point_grid(&self, g: u64) -> Map<String, Value> {
        let idx = self.indices(g);
        self.grid
            .iter()
            .zip(idx)
            .map(|(a, i)| (a.key.clone(), a.values[i].clone()))
            .collect()
    }

    /// The run index of replication `k` at point `g`.
    pub fn run_index(&self, g: u64, k: u64) -> u64 {
        run_index(self.seeds, &point_key(&self.point_grid(g)), k)
    }

    pub(super) fn is_sharded(&self) -> bool {
        self.shard.is_some_and(|s| s.count > 1)
    }
}

/// The SHA-256 that identifies a sweep: format, kairos version, resolved base scenario, grid,
/// `--seed` and seed mode (not the number of runs, which may grow on resume, nor the shard).
pub fn sweep_id(
    scenario_sha256: &str,
    grid: &[AxisMeta],
    seed_override: Option<u64>,
    seeds: SeedMode,
) -> String {
    let v = json!({
        "format": FORMAT,
        "kairos_version": env!("CARGO_PKG_VERSION"),
        "scenario_sha256": scenario_sha256,
        "grid": grid,
        "seed_override": seed_override,
        "seeds": seeds,
    });
    sha256_hex(v.to_string().as_bytes())
}

/// Splits `a,b,{x = 1, y = 2},[3,4],"c,d"` at top-level commas.
fn split_top_level(s: &str) -> Vec<String> {
    let mut out = Vec::new();
    let (mut depth, mut quote, mut cur) = (0i32, None::<char>, String::new());
    let mut escaped = false;
    for c in s.chars() {
        if let Some(q) = quote {
            cur.push(c);
            if escaped {
                escaped = false;
            } else if c == '\\' && q == '"' {
                escaped = true;
            } else if c == q {
                quote = None;
            }
            continue;
        }
        match c {
            '"' | '\'' => {
                quote = Some(c);
                cur.push(c);
            }
            '{' | '[' => {
                depth += 1;
                cur.push(c);
            }
            '}' | ']' => {
                depth -= 1;
                cur.push(c);
            }
            ',' if depth == 0 => out.push(std::mem::take(&mut cur)),
            _ => cur.push(c),
        }
    }
    out.push(cur);
    out
}

/// Parses one TOML value (as `--set` does: a bare word that is not TOML is a string).
fn parse_value(s: &str) -> toml::Value {
    let s = s.trim();
    toml::from_str::<toml::Table>(&format!("v = {s}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(s.to_string()))
}

/// Why a grid key is not one ([`parse_grid_arg`], `[sweep.grid]`).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum GridKeyError {
    /// Empty, or with an empty part.
    #[error("`{0}` is not a dotted scenario key")]
    NotDotted(String),
    /// A key of the `[sweep]` table itself.
    #[error("a grid key cannot be inside [sweep]")]
    InSweep,
}

/// Why a `--grid` argument is not one ([`parse_grid_arg`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum GridArgError {
    /// No `=`.
    #[error("--grid {arg}: expected key=v1,v2,...")]
    NoEquals {
        /// The argument.
        arg: String,
    },
    /// The key is not a grid key.
    #[error("--grid {arg}: {source}")]
    Key {
        /// The argument.
        arg: String,
        /// Why.
        source: GridKeyError,
    },
    /// No value after the `=`.
    #[error("--grid {arg}: no values")]
    NoValues {
        /// The argument.
        arg: String,
    },
}

/// Parses `--grid key=v1,v2,...` (values as TOML; commas inside `{}`, `[]` or quotes do not
/// split).
pub fn parse_grid_arg(s: &str) -> Result<Axis, GridArgError> {
    let (key, values) = s
        .split_once('=')
        .ok_or_else(|| GridArgError::NoEquals { arg: s.to_string() })?;
    let key = key.trim();
    check_key(key).map_err(|source| GridArgError::Key {
        arg: s.to_string(),
        source,
    })?;
    let values: Vec<toml::Value> = split_top_level(values)
        .iter()
        .map(|v| v.trim())
        .filter(|v| !v.is_empty())
        .map(parse_value)
        .collect();
    if values.is_empty() {
        return Err(GridArgError::NoValues { arg: s.to_string() });
    }
    Ok(Axis {
        key: key.to_string(),
        values,
    })
}

fn check_key(key: &str) -> Result<(), GridKeyError> {
    if key.is_empty() || key.split('.').any(str::is_empty) {
        return Err(GridKeyError::NotDotted(key.to_string()));
    }
    if key == "sweep" || key.starts_with("sweep.") {
        return Err(GridKeyError::InSweep);
    }
    Ok(())
}

/// The `[sweep]` table, parsed.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SweepTable {
    /// `runs = N`.
    pub runs: Option<u64>,
    /// `jobs = J`.
    pub jobs: Option<usize>,
    /// `seeds = "independent" | "common"` (default independent).
    pub seeds: Option<SeedMode>,
    /// `[sweep.grid]`: dotted keys (quoted or as nested tables) -> arrays of values.
    pub grid: Vec<Axis>,
    /// `plots = ["dotted.metric", ...]`: the metrics to plot (`docs/sweeps.md`, "Plots").
    pub plots: Option<Vec<String>>,
}

/// Parses a scenario's `[sweep]` table.
pub fn parse_sweep_table(l: &Loaded) -> Result<SweepTable, ScenarioError> {
    let Some(t) = &l.sweep else {
        return Ok(SweepTable::default());
    };
    let src = l.source();
    let mut out = SweepTable::default();
    let pos_int = |key: &str, v: &toml::Value| -> Result<u64, ScenarioError> {
        v.as_integer()
            .filter(|&n| n >= 1)
            .map(|n| n as u64)
            .ok_or_else(|| src.error_key(key, "must be an integer >= 1"))
    };
    for (k, v) in t {
        match k.as_str() {
            "runs" => out.runs = Some(pos_int("sweep.runs", v)?),
            "jobs" => out.jobs = Some(pos_int("sweep.jobs", v)? as usize),
            "seeds" => {
                out.seeds = Some(match v.as_str() {
                    Some("independent") => SeedMode::Independent,
                    Some("common") => SeedMode::Common,
                    _ => {
                        return Err(
                            src.error_key("sweep.seeds", "expected \"independent\" or \"common\"")
                        );
                    }
                });
            }
            "plots" => {
                let Some(a) = v.as_array() else {
                    return Err(src.error_key(
                        "sweep.plots",
                        "expected an array of metric names, e.g. plots = [\"samples_sent\"]",
                    ));
                };
                let mut names = Vec::new();
                for (i, x) in a.iter().enumerate() {
                    match x.as_str().filter(|s| !s.trim().is_empty()) {
                        Some(s) => names.push(s.to_string()),
                        None => {
                            return Err(src.error_key(
                                &format!("sweep.plots.{i}"),
                                "expected a metric name (a dotted string such as \"samples_sent\")",
                            ));
                        }
                    }
                }
                out.plots = Some(names);
            }
            "grid" => {
                let toml::Value::Table(g) = v else {
                    return Err(src.error_key("sweep.grid", "expected a table [sweep.grid]"));
                };
                collect_grid(&src, "", g, &mut out.grid)?;
            }
            other => {
                let hint =
                    scenario::diag::closest(other, &["runs", "jobs", "seeds", "grid", "plots"])
                        .map(|s| format!("; did you mean `{s}`?"))
                        .unwrap_or_default();
                return Err(src.error_key(
                    &format!("sweep.{other}"),
                    format!(
                        "unknown key `{other}` in [sweep]: expected runs, jobs, seeds, grid or plots{hint}"
                    ),
                ));
            }
        }
    }
    Ok(out)
}

fn collect_grid(
    src: &scenario::Source<'_>,
    prefix: &str,
    t: &toml::Table,
    out: &mut Vec<Axis>,
) -> Result<(), ScenarioError> {
    for (k, v) in t {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Array(a) => {
                check_key(&key).map_err(|m| src.error_key("sweep.grid", m.to_string()))?;
                if a.is_empty() {
                    return Err(src.error_key("sweep.grid", format!("`{key}` has no values")));
                }
                out.push(Axis {
                    key,
                    values: a.clone(),
                });
            }
            toml::Value::Table(sub) => collect_grid(src, &key, sub, out)?,
            _ => {
                return Err(src.error_key(
                    "sweep.grid",
                    format!("`{key}` must be an array of values, e.g. [0.0, 0.1]"),
                ));
            }
        }
    }
    Ok(())
}

/// A validated sweep: every grid point loaded and prepared (validated once, for all its
/// replications).
pub struct Plan {
    /// What goes to `sweep.json`.
    pub meta: Meta,
    /// The resolved base scenario.
    pub resolved_toml: String,
    /// One prepared scenario per grid point, and its master seed.
    pub points: Vec<(Resolved, u64)>,
    /// Worker threads.
    pub jobs: usize,
    /// Directories `--force` never replaces (from the base scenario).
    pub guard: Guard,
    /// The base scenario (for errors located in its `[sweep]` table).
    pub base: Loaded,
    /// Simulated duration of each grid point's runs, in ns (the progress bar's ETA).
    pub durations_ns: Vec<u64>,
}

fn toml_to_json(v: &toml::Value) -> Value {
    serde_json::to_value(v).unwrap_or(Value::Null)
}

/// Loads the scenario and every grid point and prepares them all (nothing runs).
pub fn plan(opts: &SweepOptions) -> Result<Plan, SweepError> {
    let mut base = scenario::load(&opts.scenario, &opts.set)?;
    base.allow_large = opts.allow_large;
    let resolved_toml = prepare(&base)?.resolved_toml().to_string();
    let table = parse_sweep_table(&base)?;
    let mut axes: BTreeMap<String, Vec<toml::Value>> =
        table.grid.into_iter().map(|a| (a.key, a.values)).collect();
    let mut seen = std::collections::BTreeSet::new();
    for g in &opts.grid {
        let a = parse_grid_arg(g)?;
        if !seen.insert(a.key.clone()) {
            return Err(PlanError::GridKeyTwice { key: a.key }.into());
        }
        axes.insert(a.key, a.values);
    }
    let runs = opts.runs.or(table.runs).ok_or(PlanError::NoRuns)?;
    if runs == 0 {
        return Err(PlanError::ZeroRuns.into());
    }
    let jobs = opts
        .jobs
        .or(table.jobs)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if jobs == 0 {
        return Err(PlanError::ZeroJobs.into());
    }
    let seeds = table.seeds.unwrap_or(SeedMode::Independent);
    let grid: Vec<AxisMeta> = axes
        .iter()
        .map(|(k, vs)| AxisMeta {
            key: k.clone(),
            values: vs.iter().map(toml_to_json).collect(),
        })
        .collect();
    let n_points = check_size(&axes, runs, opts.allow_large)?;
    let scenario_sha256 = sha256_hex(resolved_toml.as_bytes());
    let meta = Meta {
        format: FORMAT.into(),
        kairos_version: env!("CARGO_PKG_VERSION").into(),
        scenario_file: opts
            .scenario
            .file_name()
            .map(|f| f.to_string_lossy().into_owned()),
        sweep_id: sweep_id(&scenario_sha256, &grid, opts.seed, seeds),
        scenario_sha256,
        grid,
        points: n_points,
        runs_per_point: runs,
        total_runs: n_points * runs,
        seed_override: opts.seed,
        seeds,
        shard: opts.shard.filter(|s| s.count > 1),
        run_index_derivation: match seeds {
            SeedMode::Independent => "run_index = u64 little-endian from the first 8 bytes of SHA-256(\"kairos.sweep.v1\" 0x00 point_key 0x00 replication(u64 LE)); point_key = \"key=<compact JSON value>\" lines joined by \\n, keys sorted".into(),
            SeedMode::Common => "run_index = replication (common random numbers across grid points)".into(),
        },
        plots: table.plots.clone(),
    };
    let axes_vec: Vec<(&String, &Vec<toml::Value>)> = axes.iter().collect();
    let mut points = Vec::new();
    points
        .try_reserve_exact(n_points as usize)
        .map_err(|_| PlanError::CannotAllocate { points: n_points })?;
    let mut durations_ns = Vec::new();
    for g in 0..n_points {
        let idx = meta.indices(g);
        let mut set = opts.set.clone();
        let mut grid = Vec::new();
        for ((key, values), i) in axes_vec.iter().zip(&idx) {
            let v = &values[*i];
            set.push(format!("{key}={v}"));
            grid.push(((*key).clone(), v.clone()));
        }
        let wrap = |source: ScenarioError| SweepError::GridPoint {
            point: g,
            grid: grid.clone(),
            source: Box::new(source),
        };
        let mut l = scenario::load(&opts.scenario, &set).map_err(wrap)?;
        l.allow_large = opts.allow_large;
        let resolved = prepare(&l).map_err(wrap)?;
        let table = toml::from_str::<toml::Table>(resolved.resolved_toml()).ok();
        if let Some(i) = table.as_ref().and_then(python_loop) {
            // Its law would be a Python function, which a sweep has no way to be given.
            let e = l.source().error_key(
                &format!("loops.{i}.controller.kind"),
                "a sweep cannot run a loop with controller kind = \"python\" (its law is a Python \
                 function, given to kairos.run only; docs/python.md): sweep it from Python with \
                 kairos.run in a loop",
            );
            return Err(l.relocate(e).into());
        }
        let sim = table.as_ref().and_then(|t| t.get("simulation"));
        let seed = opts.seed.unwrap_or_else(|| {
            sim.and_then(|s| s.get("seed")?.as_integer())
                .map_or(1, |s| s as u64)
        });
        durations_ns.push(
            sim.and_then(|s| s.get("duration")?.as_str())
                .and_then(|d| crate::time::SimDuration::parse(d).ok())
                .map_or(1, |d| d.as_nanos().max(1)),
        );
        points.push((resolved, seed));
    }
    let guard = Guard::for_scenario(&base.path, &base.dir, &base.text);
    Ok(Plan {
        meta,
        resolved_toml,
        points,
        jobs,
        guard,
        base,
        durations_ns,
    })
}

/// The index of the first loop of a resolved control scenario whose controller is
/// `kind = "python"`.
fn python_loop(resolved: &toml::Table) -> Option<usize> {
    resolved.get("loops")?.as_array()?.iter().position(|lp| {
        lp.get("controller")
            .and_then(|c| c.get("kind"))
            .and_then(|k| k.as_str())
            == Some("python")
    })
}

/// Soft limit on the runs of one sweep (grid points x `--runs`); `--allow-large` lifts it.
pub const MAX_RUNS: u64 = 1_000_000;
/// Soft limit on the grid points of one sweep; `--allow-large` lifts it.
pub const MAX_POINTS: u64 = 10_000;
/// Limit on the runs of one sweep even with `--allow-large` (the run list and the rows are
/// held in memory).
pub const HARD_MAX_RUNS: u64 = 10_000_000;
/// Limit on the grid points even with `--allow-large` (every point's scenario is loaded and
/// checked before anything runs).
pub const HARD_MAX_POINTS: u64 = 100_000;

/// Why a sweep's plan is refused (bad input: nothing was written).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PlanError {
    /// Two `--grid` arguments give the same key.
    #[error("--grid {key}: the key is given twice")]
    GridKeyTwice {
        /// The dotted key.
        key: String,
    },
    /// Neither `--runs` nor `[sweep] runs`.
    #[error("how many runs per grid point? pass --runs N or set `runs = N` in [sweep]")]
    NoRuns,
    /// `--runs 0` (or `runs = 0`).
    #[error("--runs must be at least 1")]
    ZeroRuns,
    /// `--jobs 0` (or `jobs = 0`).
    #[error("--jobs must be at least 1")]
    ZeroJobs,
    /// The sweep is larger than the limits.
    #[error("{0}")]
    TooLarge(SizeLimit),
    /// The plan of every grid point cannot be allocated.
    #[error(
        "sweep size: cannot allocate the plan of {points} grid points (--grid / [sweep.grid]); nothing was written"
    )]
    CannotAllocate {
        /// The grid points.
        points: u64,
    },
}

/// A sweep over the size limits ([`MAX_POINTS`] and [`MAX_RUNS`], or the hard limits with
/// `--allow-large`): its shape and the limits it exceeds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SizeLimit {
    /// The number of values of each grid key, in key order (empty: no grid).
    pub axis_lens: Vec<usize>,
    /// Grid points (the product of `axis_lens`, saturating).
    pub points: u128,
    /// Runs per grid point.
    pub runs: u64,
    /// Runs of the sweep (`points * runs`, saturating).
    pub total: u128,
    /// The limit on grid points that applies.
    pub max_points: u64,
    /// The limit on runs that applies.
    pub max_runs: u64,
    /// Whether `--allow-large` was given (the hard limits apply).
    pub allow_large: bool,
}

impl std::fmt::Display for SizeLimit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let SizeLimit {
            points,
            runs,
            total,
            max_points,
            max_runs,
            ..
        } = self;
        let shape = if self.axis_lens.is_empty() {
            "1 grid point".to_string()
        } else {
            format!(
                "{} = {points} grid points (--grid / [sweep.grid])",
                self.axis_lens
                    .iter()
                    .map(|n| n.to_string())
                    .collect::<Vec<_>>()
                    .join(" x ")
            )
        };
        let lift = if self.allow_large {
            "even with --allow-large (the plan and the rows are held in memory); split the sweep"
                .to_string()
        } else {
            format!(
                "pass --allow-large to raise the limits to {HARD_MAX_POINTS} points and {HARD_MAX_RUNS} runs"
            )
        };
        write!(
            f,
            "sweep size: {shape} x --runs {runs} = {total} runs; the limit is {max_points} grid points and {max_runs} runs (docs/limits.md), {lift}; nothing was written"
        )
    }
}

/// The number of grid points, after checking the sweep's size against the limits (before
/// anything is allocated or written).
fn check_size(
    axes: &BTreeMap<String, Vec<toml::Value>>,
    runs: u64,
    allow_large: bool,
) -> Result<u64, PlanError> {
    // In u128 with saturation, so that the estimate itself cannot overflow.
    let points = axes
        .values()
        .fold(1u128, |acc, v| acc.saturating_mul(v.len() as u128));
    let total = points.saturating_mul(runs as u128);
    let (max_points, max_runs) = if allow_large {
        (HARD_MAX_POINTS, HARD_MAX_RUNS)
    } else {
        (MAX_POINTS, MAX_RUNS)
    };
    if points > max_points as u128 || total > max_runs as u128 {
        return Err(PlanError::TooLarge(SizeLimit {
            axis_lens: axes.values().map(Vec::len).collect(),
            points,
            runs,
            total,
            max_points,
            max_runs,
            allow_large,
        }));
    }
    Ok(points as u64)
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn grid_arguments_split_at_top_level_commas_only() {
        let a = parse_grid_arg(
            "network.delay={kind = \"uniform\", min = \"0 ms\", max = \"5 ms\"},{kind = \"constant\", value = \"1 ms\"}",
        )
        .unwrap();
        assert_eq!(a.key, "network.delay");
        assert_eq!(a.values.len(), 2);
        assert!(a.values[0].is_table());
        let b = parse_grid_arg("network.loss=0, 0.1,0.3").unwrap();
        assert_eq!(
            b.values,
            vec![
                toml::Value::Integer(0),
                toml::Value::Float(0.1),
                toml::Value::Float(0.3)
            ]
        );
        let c = parse_grid_arg("network.model=delay,\"a,b\"").unwrap();
        assert_eq!(
            c.values,
            vec![
                toml::Value::String("delay".into()),
                toml::Value::String("a,b".into())
            ]
        );
        assert!(parse_grid_arg("network.loss=").is_err());
        assert!(parse_grid_arg("noequals").is_err());
        assert!(parse_grid_arg("sweep.runs=1,2").is_err());
        assert!(parse_grid_arg("a..b=1").is_err());
    }

    #[test]
    fn points_enumerate_with_the_last_key_fastest() {
        let meta = Meta {
            format: FORMAT.into(),
            kairos_version: String::new(),
            scenario_file: None,
            scenario_sha256: String::new(),
            sweep_id: String::new(),
            grid: vec![
                AxisMeta {
                    key: "a".into(),
                    values: vec![json!(1), json!(2)],
                },
                AxisMeta {
                    key: "b".into(),
                    values: vec![json!("x"), json!("y"), json!("z")],
                },
            ],
            points: 6,
            runs_per_point: 1,
            total_runs: 6,
            plots: None,
            seed_override: None,
            seeds: SeedMode::Independent,
            shard: None,
            run_index_derivation: String::new(),
        };
        let g4 = meta.point_grid(4);
        assert_eq!(g4["a"], json!(2));
        assert_eq!(g4["b"], json!("y"));
        assert_eq!(meta.point_grid(2)["b"], json!("z"));
    }
}
