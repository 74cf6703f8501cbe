//! Parameter sweeps and seeded Monte Carlo: many runs of one scenario, in parallel, resumable,
//! shardable across machines, with byte-identical results (`docs/sweeps.md`, `docs/cluster.md`).
//!
//! A sweep is a scenario, a grid (the Cartesian product of value lists, one list per dotted
//! scenario key) and a number `N` of replications per grid point. [`sweep`] runs it into a
//! directory; [`merge`] combines the directories of the shards of one sweep.
//!
//! # Guarantees
//! - **Canonical order.** Grid keys are sorted (byte order of the dotted key); grid point `g`
//!   enumerates the product with the *last* key varying fastest, each key's values in the order
//!   listed. `runs.jsonl` rows are in (point, replication) order, and `aggregate.csv` /
//!   `aggregate.json` rows in (point, metric name) order. No file holds wall-clock time, a host
//!   name or a thread count, so the files are byte-identical for any `--jobs`, any sharding
//!   (after [`merge`]) and any interruption/resume history.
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

pub mod stats;

use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use serde_json::{Map, Value, json};

use super::{RunOptions, check, run};
use crate::output::safety::{self, Guard};
use crate::output::{OutputDir, OutputError, fmt_f64, json_bytes, sha256_hex};
use crate::scenario::{self, Loaded, ScenarioError};
use stats::Stats;

/// Format tag of `sweep.json`; also the domain separator of the run-index derivation.
pub const FORMAT: &str = "kairos.sweep.v1";

/// One grid key and its values.
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    /// Dotted scenario key (`network.loss`).
    pub key: String,
    /// Values, in the order listed.
    pub values: Vec<toml::Value>,
}

/// How run indices are derived (`[sweep] seeds = ...`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SeedMode {
    /// Independent streams per grid point (hash of the point's values and `k`); the default.
    Independent,
    /// Common random numbers: run index `k` at every grid point.
    Common,
}

/// Shard `index` of `count` (0-based).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Shard {
    /// 0-based shard number, `< count`.
    pub index: u64,
    /// Number of shards, `>= 1`.
    pub count: u64,
}

impl Shard {
    /// Parses `I/N` with `0 <= I < N`.
    pub fn parse(s: &str) -> Result<Shard, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("--shard {s}: expected I/N, e.g. 0/4"))?;
        let index: u64 = i
            .trim()
            .parse()
            .map_err(|_| format!("--shard {s}: I is not a number"))?;
        let count: u64 = n
            .trim()
            .parse()
            .map_err(|_| format!("--shard {s}: N is not a number"))?;
        if count == 0 || index >= count {
            return Err(format!("--shard {s}: need 0 <= I < N"));
        }
        Ok(Shard { index, count })
    }

    /// The shard given by a cluster scheduler's environment, if any: a Slurm job array
    /// (`SLURM_ARRAY_TASK_ID`, `SLURM_ARRAY_TASK_COUNT`, and `SLURM_ARRAY_TASK_MIN` /
    /// `SLURM_ARRAY_TASK_STEP` when the array does not start at 0 or has a step), else a
    /// Kubernetes Indexed Job (`JOB_COMPLETION_INDEX`, with the count in `KAIROS_SHARD_COUNT`).
    /// Returns the shard and the variable it came from.
    pub fn from_env(
        get: impl Fn(&str) -> Option<String>,
    ) -> Result<Option<(Shard, &'static str)>, String> {
        let num = |name: &str| -> Result<Option<u64>, String> {
            match get(name) {
                None => Ok(None),
                Some(v) if v.trim().is_empty() => Ok(None),
                Some(v) => v
                    .trim()
                    .parse()
                    .map(Some)
                    .map_err(|_| format!("{name}={v} is not a non-negative integer")),
            }
        };
        if let Some(id) = num("SLURM_ARRAY_TASK_ID")? {
            let count = num("SLURM_ARRAY_TASK_COUNT")?
                .ok_or("SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_COUNT is not")?;
            let min = num("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            let step = num("SLURM_ARRAY_TASK_STEP")?.unwrap_or(1).max(1);
            let rel = id
                .checked_sub(min)
                .filter(|r| r % step == 0)
                .map(|r| r / step)
                .ok_or_else(|| {
                    format!("SLURM_ARRAY_TASK_ID={id} is not in the array {min}+{step}k")
                })?;
            if count == 0 || rel >= count {
                return Err(format!(
                    "SLURM_ARRAY_TASK_ID={id} gives shard {rel}, not below SLURM_ARRAY_TASK_COUNT={count}"
                ));
            }
            return Ok(Some((Shard { index: rel, count }, "SLURM_ARRAY_TASK_ID")));
        }
        if let Some(index) = num("JOB_COMPLETION_INDEX")? {
            let count = num("KAIROS_SHARD_COUNT")?.ok_or(
                "JOB_COMPLETION_INDEX is set (Kubernetes Indexed Job): set KAIROS_SHARD_COUNT to the Job's `completions`, or pass --shard I/N",
            )?;
            if count == 0 || index >= count {
                return Err(format!(
                    "JOB_COMPLETION_INDEX={index} is not below KAIROS_SHARD_COUNT={count}"
                ));
            }
            return Ok(Some((Shard { index, count }, "JOB_COMPLETION_INDEX")));
        }
        Ok(None)
    }

    /// Whether global run number `run` belongs to this shard.
    pub fn contains(&self, run: u64) -> bool {
        run % self.count == self.index
    }
}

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

/// Why a sweep or a merge stopped.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// Bad input: scenario, grid, flags, or a directory that holds something else (exit 2).
    #[error("{0}")]
    Input(String),
    /// I/O while writing (exit 1).
    #[error("{0}")]
    Io(String),
}

impl SweepError {
    /// The process exit code (2 input, 1 I/O).
    pub fn exit_code(&self) -> i32 {
        match self {
            SweepError::Input(_) => 2,
            SweepError::Io(_) => 1,
        }
    }
}

impl From<ScenarioError> for SweepError {
    fn from(e: ScenarioError) -> Self {
        SweepError::Input(e.to_string())
    }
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

    fn is_sharded(&self) -> bool {
        self.shard.is_some_and(|s| s.count > 1)
    }
}

/// The point key hashed by [`run_index`]: `key=<compact JSON value>` lines, keys sorted.
pub fn point_key(grid: &Map<String, Value>) -> String {
    grid.iter()
        .map(|(k, v)| format!("{k}={}", serde_json::to_string(v).unwrap_or_default()))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The run index of replication `k` at the point with key `point_key` (module doc).
pub fn run_index(mode: SeedMode, point_key: &str, k: u64) -> u64 {
    match mode {
        SeedMode::Common => k,
        SeedMode::Independent => {
            use sha2::{Digest, Sha256};
            let mut h = Sha256::new();
            h.update(FORMAT.as_bytes());
            h.update([0u8]);
            h.update(point_key.as_bytes());
            h.update([0u8]);
            h.update(k.to_le_bytes());
            let d = h.finalize();
            let mut b = [0u8; 8];
            b.copy_from_slice(&d[..8]);
            u64::from_le_bytes(b)
        }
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

/// Parses `--grid key=v1,v2,...` (values as TOML; commas inside `{}`, `[]` or quotes do not
/// split).
pub fn parse_grid_arg(s: &str) -> Result<Axis, String> {
    let (key, values) = s
        .split_once('=')
        .ok_or_else(|| format!("--grid {s}: expected key=v1,v2,..."))?;
    let key = key.trim();
    check_key(key).map_err(|m| format!("--grid {s}: {m}"))?;
    let values: Vec<toml::Value> = split_top_level(values)
        .iter()
        .map(|v| v.trim())
        .filter(|v| !v.is_empty())
        .map(parse_value)
        .collect();
    if values.is_empty() {
        return Err(format!("--grid {s}: no values"));
    }
    Ok(Axis {
        key: key.to_string(),
        values,
    })
}

fn check_key(key: &str) -> Result<(), String> {
    if key.is_empty() || key.split('.').any(str::is_empty) {
        return Err(format!("`{key}` is not a dotted scenario key"));
    }
    if key == "sweep" || key.starts_with("sweep.") {
        return Err("a grid key cannot be inside [sweep]".into());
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
                check_key(&key).map_err(|m| src.error_key("sweep.grid", m))?;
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

/// A validated sweep: every grid point loaded and checked.
pub struct Plan {
    /// What goes to `sweep.json`.
    pub meta: Meta,
    /// The resolved base scenario.
    pub resolved_toml: String,
    /// One loaded scenario per grid point, and its master seed.
    pub points: Vec<(Loaded, u64)>,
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

/// Loads the scenario and every grid point and checks them all (nothing runs).
pub fn plan(opts: &SweepOptions) -> Result<Plan, SweepError> {
    let mut base = scenario::load(&opts.scenario, &opts.set)?;
    base.allow_large = opts.allow_large;
    let resolved_toml = check(&base)?.resolved_toml;
    let table = parse_sweep_table(&base)?;
    let mut axes: BTreeMap<String, Vec<toml::Value>> =
        table.grid.into_iter().map(|a| (a.key, a.values)).collect();
    let mut seen = std::collections::BTreeSet::new();
    for g in &opts.grid {
        let a = parse_grid_arg(g).map_err(SweepError::Input)?;
        if !seen.insert(a.key.clone()) {
            return Err(SweepError::Input(format!(
                "--grid {}: the key is given twice",
                a.key
            )));
        }
        axes.insert(a.key, a.values);
    }
    let runs = opts.runs.or(table.runs).ok_or_else(|| {
        SweepError::Input(
            "how many runs per grid point? pass --runs N or set `runs = N` in [sweep]".into(),
        )
    })?;
    if runs == 0 {
        return Err(SweepError::Input("--runs must be at least 1".into()));
    }
    let jobs = opts
        .jobs
        .or(table.jobs)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if jobs == 0 {
        return Err(SweepError::Input("--jobs must be at least 1".into()));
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
    points.try_reserve_exact(n_points as usize).map_err(|_| {
        SweepError::Input(format!(
            "sweep size: cannot allocate the plan of {n_points} grid points (--grid / [sweep.grid]); nothing was written"
        ))
    })?;
    let mut durations_ns = Vec::new();
    for g in 0..n_points {
        let idx = meta.indices(g);
        let mut set = opts.set.clone();
        let mut desc = Vec::new();
        for ((key, values), i) in axes_vec.iter().zip(&idx) {
            let v = &values[*i];
            set.push(format!("{key}={v}"));
            desc.push(format!("{key} = {v}"));
        }
        let wrap =
            |e: String| SweepError::Input(format!("grid point {g} ({}): {e}", desc.join(", ")));
        let mut l = scenario::load(&opts.scenario, &set).map_err(|e| wrap(e.to_string()))?;
        l.allow_large = opts.allow_large;
        let resolved = check(&l).map_err(|e| wrap(e.to_string()))?.resolved_toml;
        let table = toml::from_str::<toml::Table>(&resolved).ok();
        if let Some(i) = table.as_ref().and_then(python_loop) {
            // Its law would be a Python function, which a sweep has no way to be given.
            let e = l.source().error_key(
                &format!("loops.{i}.controller.kind"),
                "a sweep cannot run a loop with controller kind = \"python\" (its law is a Python \
                 function, given to kairos.run only; docs/python.md): sweep it from Python with \
                 kairos.run in a loop",
            );
            return Err(SweepError::Input(l.relocate(e).to_string()));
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
        points.push((l, seed));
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

/// The number of grid points, after checking the sweep's size against the limits (before
/// anything is allocated or written).
fn check_size(
    axes: &BTreeMap<String, Vec<toml::Value>>,
    runs: u64,
    allow_large: bool,
) -> Result<u64, SweepError> {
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
        let shape = if axes.is_empty() {
            "1 grid point".to_string()
        } else {
            format!(
                "{} = {points} grid points (--grid / [sweep.grid])",
                axes.values()
                    .map(|v| v.len().to_string())
                    .collect::<Vec<_>>()
                    .join(" x ")
            )
        };
        let lift = if allow_large {
            "even with --allow-large (the plan and the rows are held in memory); split the sweep"
                .to_string()
        } else {
            format!(
                "pass --allow-large to raise the limits to {HARD_MAX_POINTS} points and {HARD_MAX_RUNS} runs"
            )
        };
        return Err(SweepError::Input(format!(
            "sweep size: {shape} x --runs {runs} = {total} runs; the limit is {max_points} grid points and {max_runs} runs (docs/limits.md), {lift}; nothing was written"
        )));
    }
    Ok(points as u64)
}

/// Flattens the numeric leaves of a summary into dotted names (array elements by index:
/// `network.directions.0.delay_mean_s`). The top-level `seed` is not a metric; strings,
/// booleans and nulls are skipped. A multi-loop run (its summary has `per_loop`) contributes
/// its aggregates only: `per_loop`, `network.nodes` and `nodes` (one entry per loop or node,
/// thousands of metrics at K = 50, most absent at smaller K) are left out; the per-loop
/// figures are in each run's `loops.csv`.
pub fn flatten_metrics(summary: &Value) -> Map<String, Value> {
    let multi = summary.get("per_loop").is_some();
    let left_out = |path: &str| multi && matches!(path, "per_loop" | "network.nodes" | "nodes");
    fn walk(
        prefix: &str,
        v: &Value,
        out: &mut Map<String, Value>,
        left_out: &dyn Fn(&str) -> bool,
    ) {
        if left_out(prefix) {
            return;
        }
        let join = |k: &str| {
            if prefix.is_empty() {
                k.to_string()
            } else {
                format!("{prefix}.{k}")
            }
        };
        match v {
            Value::Number(_) => {
                out.insert(prefix.to_string(), v.clone());
            }
            Value::Object(m) => {
                for (k, x) in m {
                    if prefix.is_empty() && k == "seed" {
                        continue;
                    }
                    walk(&join(k), x, out, left_out);
                }
            }
            Value::Array(a) => {
                for (i, x) in a.iter().enumerate() {
                    walk(&join(&i.to_string()), x, out, left_out);
                }
            }
            _ => {}
        }
    }
    let mut out = Map::new();
    walk("", summary, &mut out, &left_out);
    out
}

/// Runs one replication and returns its `runs.jsonl` line (without the newline).
/// `sim_progress` receives the simulated time done as the run advances (the sweep's ETA).
fn run_one(
    plan: &Plan,
    g: u64,
    k: u64,
    sim_progress: Option<std::sync::Arc<std::sync::atomic::AtomicU64>>,
) -> String {
    let (l, seed) = &plan.points[g as usize];
    let r = plan.meta.run_index(g, k);
    let opts = RunOptions {
        seed: Some(*seed),
        shuffle_ties: None,
        run_index: r,
        progress: false,
        outputs: false,
        stream_dir: None,
        sim_progress,
        cancel: None,
        controllers: Default::default(),
    };
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(l, &opts)));
    let mut m = Map::new();
    m.insert("point".into(), g.into());
    m.insert("replication".into(), k.into());
    m.insert("run_index".into(), r.into());
    m.insert("seed".into(), (*seed).into());
    m.insert("grid".into(), Value::Object(plan.meta.point_grid(g)));
    match outcome {
        Ok(Ok(res)) => {
            m.insert("status".into(), "ok".into());
            m.insert(
                "metrics".into(),
                Value::Object(flatten_metrics(&res.summary)),
            );
        }
        Ok(Err(e)) => {
            m.insert("status".into(), "failed".into());
            m.insert("error".into(), e.to_string().into());
            m.insert("metrics".into(), Value::Object(Map::new()));
        }
        Err(p) => {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown panic".into());
            m.insert("status".into(), "failed".into());
            m.insert("error".into(), format!("panicked: {msg}").into());
            m.insert("metrics".into(), Value::Object(Map::new()));
        }
    }
    with_checksum(&Value::Object(m).to_string())
}

/// The member a `runs.jsonl` line ends with: `,"sha256":"<64 hex digits>"}`.
const CHECKSUM_PREFIX: &str = ",\"sha256\":\"";

/// Appends the checksum member to the compact JSON object `body` (`{...}`): the line becomes
/// `body` without its closing `}`, then `,"sha256":"<hex>"}`, where `<hex>` is the lower-case
/// SHA-256 of the bytes of `body`. The hash covers the exact bytes written (no float is
/// parsed back and printed again), so the check is exact.
pub fn with_checksum(body: &str) -> String {
    let sum = sha256_hex(body.as_bytes());
    let open = body.strip_suffix('}').unwrap_or(body);
    format!("{open}{CHECKSUM_PREFIX}{sum}\"}}")
}

/// Checks the checksum of a `runs.jsonl` line ([`with_checksum`]).
fn verify_checksum(line: &str) -> Result<(), String> {
    let Some(i) = line.rfind(CHECKSUM_PREFIX) else {
        return Err("it has no `sha256` checksum at its end (docs/sweeps.md)".into());
    };
    let got = &line[i + CHECKSUM_PREFIX.len()..];
    let got = got.strip_suffix("\"}").unwrap_or(got);
    let body = format!("{}}}", &line[..i]);
    let want = sha256_hex(body.as_bytes());
    if got != want {
        return Err(format!(
            "its sha256 {got} does not match the SHA-256 of the rest of the line ({want}): the line was altered"
        ));
    }
    Ok(())
}

/// `runs.jsonl` lines by (point, replication).
pub type Rows = BTreeMap<(u64, u64), String>;

fn io_err(path: &Path, e: impl std::fmt::Display) -> SweepError {
    SweepError::Io(format!("{}: {e}", path.display()))
}

/// Writes `dir/name` through a temporary sibling and a rename.
fn write_atomic(dir: &Path, name: &str, bytes: &[u8]) -> Result<(), SweepError> {
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let path = dir.join(name);
    let mut f = std::fs::File::create(&tmp).map_err(|e| io_err(&tmp, e))?;
    f.write_all(bytes).map_err(|e| io_err(&tmp, e))?;
    f.sync_all().map_err(|e| io_err(&tmp, e))?;
    drop(f);
    std::fs::rename(&tmp, &path).map_err(|e| io_err(&path, e))
}

/// Why a `runs.jsonl` row is not accepted.
enum RowError {
    /// Not a row (a torn write, when it is the last line).
    Bad(String),
    /// A whole row whose checksum does not match: refused wherever it is.
    Checksum(String),
}

impl From<String> for RowError {
    fn from(s: String) -> Self {
        RowError::Bad(s)
    }
}

impl From<&str> for RowError {
    fn from(s: &str) -> Self {
        RowError::Bad(s.to_string())
    }
}

/// Checks one `runs.jsonl` row against the sweep and returns its (point, replication).
fn validate_row(meta: &Meta, line: &str) -> Result<(u64, u64), RowError> {
    let v: Value = serde_json::from_str(line).map_err(|e| format!("not JSON: {e}"))?;
    verify_checksum(line).map_err(RowError::Checksum)?;
    let g = v["point"].as_u64().ok_or("no `point`")?;
    let k = v["replication"].as_u64().ok_or("no `replication`")?;
    if g >= meta.points || k >= meta.runs_per_point {
        return Err(format!(
            "point {g} replication {k} is outside this sweep ({} points x {} runs)",
            meta.points, meta.runs_per_point
        )
        .into());
    }
    if v["run_index"].as_u64() != Some(meta.run_index(g, k)) {
        return Err(
            format!("point {g} replication {k}: run_index differs from the derivation").into(),
        );
    }
    if v["grid"] != Value::Object(meta.point_grid(g)) {
        return Err(
            format!("point {g} replication {k}: grid values differ from sweep.json").into(),
        );
    }
    match v["status"].as_str() {
        Some("ok") | Some("failed") => {}
        _ => return Err(format!("point {g} replication {k}: bad `status`").into()),
    }
    Ok((g, k))
}

/// Reads `runs.jsonl`. A torn or unparsable *last* line is reported by the returned length of
/// the good prefix; an invalid line elsewhere is an error.
/// The longest `runs.jsonl` row a sweep is assumed to write: 1 MiB (a row is one run's key and
/// flattened metrics; the largest bundled sweep writes a few kB per row).
pub const MAX_ROW_BYTES: u64 = 1024 * 1024;

/// The size a sweep's `runs.jsonl` may have: [`MAX_ROW_BYTES`] per planned run, at least
/// 64 MiB.
fn runs_jsonl_limit(meta: &Meta) -> u64 {
    meta.total_runs
        .saturating_mul(MAX_ROW_BYTES)
        .max(64 * 1024 * 1024)
}

fn read_rows(meta: &Meta, path: &Path) -> Result<(Rows, u64, bool), SweepError> {
    let mut text = Vec::new();
    match std::fs::metadata(path) {
        Ok(md) => {
            // Checked before reading: a device or FIFO (`runs.jsonl -> /dev/zero`) or a file
            // far larger than the sweep's own rows could be is refused, not read into memory.
            let limit = runs_jsonl_limit(meta);
            if !md.is_file() {
                return Err(SweepError::Input(format!(
                    "{} is not a regular file; a sweep's runs.jsonl is one (nothing was read)",
                    path.display()
                )));
            }
            if md.len() > limit {
                return Err(SweepError::Input(format!(
                    "{} is {} bytes, more than this sweep's {} runs can have written ({limit}                      bytes at {MAX_ROW_BYTES} bytes per row, docs/limits.md); nothing was read",
                    path.display(),
                    md.len(),
                    meta.total_runs
                )));
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((Rows::new(), 0, false)),
        Err(e) => return Err(io_err(path, e)),
    }
    match std::fs::File::open(path) {
        Ok(f) => {
            f.take(runs_jsonl_limit(meta))
                .read_to_end(&mut text)
                .map_err(|e| io_err(path, e))?;
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((Rows::new(), 0, false)),
        Err(e) => return Err(io_err(path, e)),
    }
    let mut rows = Rows::new();
    let mut good = 0usize;
    let mut torn = false;
    let mut start = 0usize;
    let mut line_no = 0;
    while start < text.len() {
        line_no += 1;
        let end = text[start..].iter().position(|&b| b == b'\n');
        let (line, next) = match end {
            Some(e) => (&text[start..start + e], start + e + 1),
            None => (&text[start..], text.len()),
        };
        let is_last = next >= text.len();
        let parsed = std::str::from_utf8(line)
            .map_err(|e| RowError::Bad(e.to_string()))
            .and_then(|s| validate_row(meta, s).map(|gk| (gk, s.to_string())));
        match parsed {
            Ok((gk, s)) if end.is_some() => {
                rows.entry(gk).or_insert(s);
                good = next;
            }
            // No newline: the process died while writing this line.
            Ok(_) => torn = true,
            Err(RowError::Checksum(e)) => {
                return Err(SweepError::Input(format!(
                    "{} line {line_no}: {e}; remove the line to have that run redone",
                    path.display()
                )));
            }
            Err(RowError::Bad(_)) if is_last => torn = true,
            Err(RowError::Bad(e)) => {
                return Err(SweepError::Input(format!(
                    "{} line {line_no} is corrupt or belongs to another sweep: {e}",
                    path.display()
                )));
            }
        }
        start = next;
    }
    Ok((rows, good as u64, torn))
}

/// Runs (or resumes) a sweep into `opts.out`; with `--force`, into a partial that then replaces
/// the old directory ([`crate::output::safety::replace`]).
pub fn sweep(opts: &SweepOptions) -> Result<SweepReport, SweepError> {
    let (mut report, staged) = sweep_staged(opts)?;
    if let Some(dir) = staged {
        report.dir = dir.commit().map_err(output_err)?;
    }
    Ok(report)
}

fn output_err(e: OutputError) -> SweepError {
    match e.exit_code() {
        2 => SweepError::Input(e.to_string()),
        _ => SweepError::Io(e.to_string()),
    }
}

/// [`sweep`] but the last step: with `--force` and an existing directory, the new sweep is
/// complete in the partial of the returned [`OutputDir`] (`report.dir`), which the caller
/// commits after drawing the plots into it. Without `--force` the sweep is written (resumed) in
/// place and `None` is returned.
pub fn sweep_staged(opts: &SweepOptions) -> Result<(SweepReport, Option<OutputDir>), SweepError> {
    let mut plan = plan(opts)?;
    let target = crate::output::resolve(&opts.out).map_err(output_err)?;
    safety::clean_stale_and_say(&target);
    let exists = std::fs::symlink_metadata(&target).is_ok();
    if exists {
        // Written into in place (resume) or replaced (--force): never one of these.
        plan.guard
            .check(&target)
            .map_err(|r| SweepError::Input(r.0))?;
    }
    let mut staged = None;
    let out = if opts.force && exists {
        let d = OutputDir::create(&target, true, &plan.guard).map_err(output_err)?;
        let p = d.tmp_path().to_path_buf();
        staged = Some(d);
        p
    } else {
        target
    };
    // The directory: new, resumed, or refused.
    let meta_path = out.join("sweep.json");
    if out.exists() {
        if !out.is_dir() {
            return Err(SweepError::Input(format!(
                "{} exists and is not a directory",
                out.display()
            )));
        }
        match std::fs::read(&meta_path) {
            Ok(bytes) => {
                let old: Meta = serde_json::from_slice(&bytes).map_err(|e| {
                    SweepError::Input(format!(
                        "{}: not a kairos sweep description ({e}); pass --force to replace the directory",
                        meta_path.display()
                    ))
                })?;
                if old.sweep_id != plan.meta.sweep_id {
                    return Err(SweepError::Input(format!(
                        "{} holds a different sweep (the scenario, --set, the grid, --seed, the seed mode or the kairos version changed); nothing was run. Use another --out, or --force to discard it",
                        out.display()
                    )));
                }
                if old.shard != plan.meta.shard {
                    let show = |s: Option<Shard>| {
                        s.map_or("the whole sweep".to_string(), |s| {
                            format!("shard {}/{}", s.index, s.count)
                        })
                    };
                    return Err(SweepError::Input(format!(
                        "{} holds {} but this command runs {}; use another --out",
                        out.display(),
                        show(old.shard),
                        show(plan.meta.shard)
                    )));
                }
                if old.runs_per_point > plan.meta.runs_per_point {
                    return Err(SweepError::Input(format!(
                        "{} holds a sweep with {} runs per point; --runs {} would drop runs (raise --runs, or use another --out)",
                        out.display(),
                        old.runs_per_point,
                        plan.meta.runs_per_point
                    )));
                }
            }
            Err(_) => {
                // No sweep.json: an empty directory, or a sweep that died before its first
                // sweep.json was in place (its temporary files only).
                let mut names: Vec<(String, bool)> = Vec::new();
                for e in std::fs::read_dir(&out).map_err(|e| io_err(&out, e))? {
                    let e = e.map_err(|e| io_err(&out, e))?;
                    let is_file = e.file_type().is_ok_and(|t| t.is_file());
                    names.push((e.file_name().to_string_lossy().into_owned(), is_file));
                }
                names.sort();
                if let Some((n, _)) = names
                    .iter()
                    .find(|(n, f)| !*f || safety::sweep_temp_pid(n).is_none())
                {
                    return Err(SweepError::Input(format!(
                        "output directory {} exists and is not a sweep directory (it holds {n}); nothing was run. Use another --out{}",
                        out.display(),
                        if opts.force {
                            ""
                        } else {
                            ", or --force to replace it if kairos wrote it"
                        }
                    )));
                }
            }
        }
        clean_sweep_temps(&out);
    }
    std::fs::create_dir_all(&out).map_err(|e| {
        SweepError::Input(format!(
            "cannot create the output directory {}: {e} (nothing was written)",
            out.display()
        ))
    })?;
    let runs_path = out.join("runs.jsonl");
    let (mut rows, good_len, torn) = read_rows(&plan.meta, &runs_path)?;
    if torn {
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(&runs_path)
            .map_err(|e| io_err(&runs_path, e))?;
        f.set_len(good_len).map_err(|e| io_err(&runs_path, e))?;
    }
    let shard = plan.meta.shard;
    let mine = |g: u64, k: u64| shard.is_none_or(|s| s.contains(g * plan.meta.runs_per_point + k));
    let total_mine = (0..plan.meta.points)
        .flat_map(|g| (0..plan.meta.runs_per_point).map(move |k| (g, k)))
        .filter(|&(g, k)| mine(g, k))
        .count() as u64;
    if let Some(&(g, k)) = rows.keys().find(|&&(g, k)| !mine(g, k)) {
        return Err(SweepError::Input(format!(
            "{}: point {g} replication {k} is not in this shard",
            runs_path.display()
        )));
    }
    let todo: Vec<(u64, u64)> = (0..plan.meta.points)
        .flat_map(|g| (0..plan.meta.runs_per_point).map(move |k| (g, k)))
        .filter(|&(g, k)| mine(g, k) && !rows.contains_key(&(g, k)))
        .collect();
    let skipped = rows.len() as u64;
    write_atomic(&out, "sweep.json", &json_bytes(&meta_value(&plan.meta)))?;
    write_atomic(
        &out,
        "scenario.resolved.toml",
        plan.resolved_toml.as_bytes(),
    )?;
    if !todo.is_empty() {
        // Mark the directory incomplete until the end.
        for f in ["manifest.json", "aggregate.csv", "aggregate.json"] {
            let _ = std::fs::remove_file(out.join(f));
        }
    }
    let ran = todo.len() as u64;
    if !todo.is_empty() {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&runs_path)
            .map_err(|e| io_err(&runs_path, e))?;
        let pb = progress_bar(opts.progress, todo.len() as u64, skipped);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(plan.jobs)
            .build()
            .map_err(|e| SweepError::Io(format!("cannot start {} threads: {e}", plan.jobs)))?;
        let state = Mutex::new((file, Vec::<((u64, u64), String)>::new(), None::<String>));
        let stop = AtomicBool::new(false);
        let plan_ref = &plan;
        let progress = SimProgress::new(
            todo.iter()
                .map(|&(g, _)| plan.durations_ns.get(g as usize).copied().unwrap_or(1))
                .sum(),
        );
        let finished_all = AtomicBool::new(false);
        std::thread::scope(|scope| {
            if opts.progress {
                scope.spawn(|| {
                    while !finished_all.load(Ordering::Relaxed) {
                        pb.set_message(progress.message(pb.position(), skipped));
                        std::thread::sleep(std::time::Duration::from_millis(250));
                    }
                });
            }
            pool.install(|| {
                use rayon::prelude::*;
                todo.par_iter().for_each(|&(g, k)| {
                    if stop.load(Ordering::Relaxed) {
                        return;
                    }
                    let counter = progress.start((g, k));
                    let mut line = run_one(plan_ref, g, k, Some(counter));
                    progress.finish(
                        (g, k),
                        plan_ref.durations_ns.get(g as usize).copied().unwrap_or(1),
                    );
                    line.push('\n');
                    let mut st = state.lock().unwrap_or_else(|e| e.into_inner());
                    if st.2.is_none() {
                        let res = st.0.write_all(line.as_bytes()).and_then(|_| st.0.flush());
                        if let Err(e) = res {
                            st.2 = Some(e.to_string());
                            stop.store(true, Ordering::Relaxed);
                        }
                    }
                    line.pop();
                    st.1.push(((g, k), line));
                    pb.inc(1);
                    pb.set_message(progress.message(pb.position(), skipped));
                });
            });
            finished_all.store(true, Ordering::Relaxed);
        });
        pb.finish_and_clear();
        let (file, new_rows, err) = state.into_inner().unwrap_or_else(|e| e.into_inner());
        drop(file);
        if let Some(e) = err {
            return Err(io_err(&runs_path, e));
        }
        rows.extend(new_rows);
    }
    // Every run of this shard is present: rewrite in canonical order.
    plan.points.clear();
    let failed = count_failed(&rows);
    let aggregated = write_results(&out, &plan.meta, &plan.resolved_toml, &rows)?;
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
            return Err(SweepError::Input(
                base.source()
                    .error_key(
                        &format!("sweep.plots.{i}"),
                        format!(
                            "unknown metric `{p}`{hint}; the runs' metrics are: {}. The sweep's files are written; fix the name and run the same command again to draw the plots",
                            list.join(", ")
                        ),
                    )
                    .to_string(),
            ));
        }
    }
    Ok(())
}

/// Removes the sweep's temporary files (`.runs.jsonl.tmp-PID`, ...) in `dir` left by processes
/// that no longer exist (one line on stderr each).
fn clean_sweep_temps(dir: &Path) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    let mut dead: Vec<PathBuf> = rd
        .flatten()
        .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
        .filter(|e| {
            safety::sweep_temp_pid(&e.file_name().to_string_lossy())
                .is_some_and(|pid| !safety::pid_alive(pid))
        })
        .map(|e| e.path())
        .collect();
    dead.sort();
    for p in dead {
        if std::fs::remove_file(&p).is_ok() {
            eprintln!(
                "removed {}, left by a process that no longer exists",
                p.display()
            );
        }
    }
}

fn meta_value(meta: &Meta) -> Value {
    serde_json::to_value(meta).unwrap_or(Value::Null)
}

fn count_failed(rows: &Rows) -> u64 {
    rows.values()
        .filter(|l| l.contains("\"status\":\"failed\""))
        .count() as u64
}

/// The simulated time done by a sweep's runs: that of finished runs plus that of the running
/// ones so far (each run adds to its own counter as it advances, [`RunOptions::sim_progress`]).
/// The ETA is the wall time so far scaled by the simulated time left over the simulated time
/// done, so it moves while long runs are in flight, not only when one finishes.
struct SimProgress {
    total_ns: u64,
    finished_ns: std::sync::atomic::AtomicU64,
    running: Mutex<BTreeMap<(u64, u64), std::sync::Arc<std::sync::atomic::AtomicU64>>>,
    start: std::time::Instant,
}

impl SimProgress {
    fn new(total_ns: u64) -> SimProgress {
        SimProgress {
            total_ns: total_ns.max(1),
            finished_ns: Default::default(),
            running: Mutex::new(BTreeMap::new()),
            start: std::time::Instant::now(),
        }
    }

    fn start(&self, run: (u64, u64)) -> std::sync::Arc<std::sync::atomic::AtomicU64> {
        let c = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        self.running
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(run, c.clone());
        c
    }

    /// A run is done: its whole duration counts (also when it stopped early or did not report).
    fn finish(&self, run: (u64, u64), duration_ns: u64) {
        self.running
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .remove(&run);
        self.finished_ns.fetch_add(duration_ns, Ordering::Relaxed);
    }

    fn done_ns(&self) -> u64 {
        let running: u64 = self
            .running
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .values()
            .map(|c| c.load(Ordering::Relaxed))
            .sum();
        (self.finished_ns.load(Ordering::Relaxed) + running).min(self.total_ns)
    }

    /// `4.4 runs/s  ETA 12s`, from `runs_done` runs finished by this process.
    fn message(&self, runs_done: u64, done_before: u64) -> String {
        let secs = self.start.elapsed().as_secs_f64();
        let done = self.done_ns();
        let eta = if done == 0 {
            "ETA -".to_string()
        } else {
            let left = secs * (self.total_ns - done) as f64 / done as f64;
            format!("ETA {}", fmt_eta(left))
        };
        let before = if done_before > 0 {
            format!("  ({done_before} already done)")
        } else {
            String::new()
        };
        format!("{}  {eta}{before}", fmt_rate(runs_done as f64, secs))
    }
}

/// A run rate with two significant digits: `4.4 runs/s`, `12 runs/s`, `0.21 runs/s`.
pub fn fmt_rate(runs: f64, secs: f64) -> String {
    if secs <= 0.0 || runs <= 0.0 {
        return "- runs/s".into();
    }
    let r = runs / secs;
    if r >= 10.0 {
        format!("{r:.0} runs/s")
    } else if r >= 1.0 {
        format!("{r:.1} runs/s")
    } else {
        let digits = (-(r.log10().floor()) as usize + 1).min(6);
        format!("{r:.digits$} runs/s")
    }
}

/// Seconds as `42s`, `3m 05s`, `2h 07m`.
pub fn fmt_eta(secs: f64) -> String {
    let s = secs.max(0.0).round() as u64;
    if s < 60 {
        format!("{s}s")
    } else if s < 3600 {
        format!("{}m {:02}s", s / 60, s % 60)
    } else {
        format!("{}h {:02}m", s / 3600, (s % 3600) / 60)
    }
}

fn progress_bar(show: bool, len: u64, done_before: u64) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::with_draw_target(
        Some(len),
        indicatif::ProgressDrawTarget::stderr(),
    );
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{wide_bar}] {pos}/{len} runs  {msg}",
    ) {
        pb.set_style(style.progress_chars("=> "));
    }
    if done_before > 0 {
        pb.set_message(format!("({done_before} already done)"));
    }
    pb
}

/// Writes canonical `runs.jsonl`, the aggregates (whole sweep only) and `manifest.json`.
/// Returns whether aggregates were written.
fn write_results(
    out: &Path,
    meta: &Meta,
    resolved_toml: &str,
    rows: &Rows,
) -> Result<bool, SweepError> {
    let mut runs = String::new();
    for line in rows.values() {
        runs.push_str(line);
        runs.push('\n');
    }
    let meta_bytes = json_bytes(&meta_value(meta));
    let mut files: Vec<(&str, Vec<u8>)> = vec![
        ("runs.jsonl", runs.into_bytes()),
        ("scenario.resolved.toml", resolved_toml.as_bytes().to_vec()),
        ("sweep.json", meta_bytes),
    ];
    let aggregated = !meta.is_sharded();
    if aggregated {
        let (csv, json) = aggregate(meta, rows)?;
        files.push(("aggregate.csv", csv));
        files.push(("aggregate.json", json));
    }
    files.sort_by(|a, b| a.0.cmp(b.0));
    let mut hashes = Map::new();
    for (name, bytes) in &files {
        write_atomic(out, name, bytes)?;
        hashes.insert(name.to_string(), sha256_hex(bytes).into());
    }
    let failed = count_failed(rows);
    let manifest = json!({
        "kairos_version": env!("CARGO_PKG_VERSION"),
        "sweep_id": meta.sweep_id,
        "shard": meta.shard,
        "generator": safety::GENERATOR,
        "runs": { "total": rows.len(), "ok": rows.len() as u64 - failed, "failed": failed },
        "files_sha256": hashes,
        "note": "written last: a sweep directory is complete when this file exists; no wall-clock time, host or thread count is recorded",
    });
    write_atomic(out, "manifest.json", &json_bytes(&manifest))?;
    Ok(aggregated)
}

/// Per grid point and metric statistics, as `aggregate.csv` and `aggregate.json` bytes, from
/// the canonical rows.
pub fn aggregate(meta: &Meta, rows: &Rows) -> Result<(Vec<u8>, Vec<u8>), SweepError> {
    // point -> (runs, failed, metric -> values in replication order)
    type PointRuns = (u64, u64, BTreeMap<String, Vec<f64>>);
    let mut per: BTreeMap<u64, PointRuns> = BTreeMap::new();
    for ((g, _), line) in rows {
        let v: Value = serde_json::from_str(line)
            .map_err(|e| SweepError::Input(format!("runs.jsonl row: {e}")))?;
        let e = per.entry(*g).or_default();
        e.0 += 1;
        if v["status"] == "ok" {
            if let Some(m) = v["metrics"].as_object() {
                for (name, x) in m {
                    if let Some(x) = x.as_f64() {
                        e.2.entry(name.clone()).or_default().push(x);
                    }
                }
            }
        } else {
            e.1 += 1;
        }
    }
    let keys: Vec<&str> = meta.grid.iter().map(|a| a.key.as_str()).collect();
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header: Vec<&str> = vec!["point"];
    header.extend(&keys);
    header.extend([
        "runs",
        "failed",
        "metric",
        "count",
        "mean",
        "std",
        "ci95_low",
        "ci95_high",
        "min",
        "p50",
        "p90",
        "max",
    ]);
    let csv_err = |e: csv::Error| SweepError::Io(format!("aggregate.csv: {e}"));
    w.write_record(&header).map_err(csv_err)?;
    let opt = |x: Option<f64>| x.map(fmt_f64).unwrap_or_default();
    let num = |x: Option<f64>| x.map_or(Value::Null, |x| json!(x));
    let mut points = Vec::new();
    for (g, (n_runs, n_failed, metrics)) in &per {
        let grid = meta.point_grid(*g);
        let mut prefix = vec![g.to_string()];
        for k in &keys {
            prefix.push(match &grid[*k] {
                Value::String(s) => s.clone(),
                v => v.to_string(),
            });
        }
        prefix.push(n_runs.to_string());
        prefix.push(n_failed.to_string());
        let mut mj = Map::new();
        if metrics.is_empty() {
            let mut rec = prefix.clone();
            rec.extend(["".into(), "0".into()]);
            rec.extend(std::iter::repeat_n(String::new(), 8));
            w.write_record(&rec).map_err(csv_err)?;
        }
        for (name, xs) in metrics {
            let Some(s) = Stats::of(xs) else { continue };
            let mut rec = prefix.clone();
            rec.push(name.clone());
            rec.push(s.count.to_string());
            rec.push(fmt_f64(s.mean));
            rec.push(opt(s.std));
            rec.push(opt(s.ci95_low()));
            rec.push(opt(s.ci95_high()));
            rec.push(fmt_f64(s.min));
            rec.push(fmt_f64(s.p50));
            rec.push(fmt_f64(s.p90));
            rec.push(fmt_f64(s.max));
            w.write_record(&rec).map_err(csv_err)?;
            mj.insert(
                name.clone(),
                json!({
                    "count": s.count,
                    "mean": s.mean,
                    "std": num(s.std),
                    "ci95_low": num(s.ci95_low()),
                    "ci95_high": num(s.ci95_high()),
                    "ci95_half_width": num(s.ci95_half_width),
                    "min": s.min,
                    "p50": s.p50,
                    "p90": s.p90,
                    "max": s.max,
                }),
            );
        }
        points.push(json!({
            "point": g,
            "grid": grid,
            "runs": n_runs,
            "failed": n_failed,
            "metrics": mj,
        }));
    }
    let csv = w
        .into_inner()
        .map_err(|e| SweepError::Io(format!("aggregate.csv: {e}")))?;
    let doc = json!({
        "sweep_id": meta.sweep_id,
        "grid_keys": keys,
        "confidence_level": 0.95,
        "interval": "Student t: mean ± t(0.975; n-1) std / sqrt(n), std with n-1",
        "percentiles": "Hyndman & Fan (1996) definition 7 (linear interpolation, as R and NumPy)",
        "points": points,
    });
    Ok((csv, json_bytes(&doc)))
}

/// Merges the directories of the shards of one sweep into `out`: exactly the files a
/// single-machine sweep writes (plots aside, which the caller draws).
pub fn merge(dirs: &[PathBuf], out: &Path, force: bool) -> Result<SweepReport, SweepError> {
    let (mut report, dir) = merge_staged(dirs, out, force)?;
    report.dir = dir.commit().map_err(output_err)?;
    Ok(report)
}

/// [`merge`] but the last step: the merged files are complete in the partial of the returned
/// [`OutputDir`] (`report.dir`), which the caller commits after drawing the plots into it.
pub fn merge_staged(
    dirs: &[PathBuf],
    out: &Path,
    force: bool,
) -> Result<(SweepReport, OutputDir), SweepError> {
    if dirs.is_empty() {
        return Err(SweepError::Input("merge: no directories given".into()));
    }
    let mut meta: Option<Meta> = None;
    let mut resolved: Option<Vec<u8>> = None;
    let mut rows = Rows::new();
    for d in dirs {
        let mp = d.join("sweep.json");
        let bytes = std::fs::read(&mp).map_err(|e| {
            SweepError::Input(format!("{}: not a sweep directory ({e})", d.display()))
        })?;
        let m: Meta = serde_json::from_slice(&bytes)
            .map_err(|e| SweepError::Input(format!("{}: {e}", mp.display())))?;
        let r = std::fs::read(d.join("scenario.resolved.toml"))
            .map_err(|e| io_err(&d.join("scenario.resolved.toml"), e))?;
        if let Some(first) = &meta {
            if m.sweep_id != first.sweep_id || m.runs_per_point != first.runs_per_point {
                return Err(SweepError::Input(format!(
                    "{} belongs to a different sweep than {} (sweep_id or runs per point differ)",
                    d.display(),
                    dirs[0].display()
                )));
            }
            if resolved.as_deref() != Some(r.as_slice()) {
                return Err(SweepError::Input(format!(
                    "{}: scenario.resolved.toml differs from {}",
                    d.display(),
                    dirs[0].display()
                )));
            }
        } else {
            meta = Some(m.clone());
            resolved = Some(r);
        }
        let rp = d.join("runs.jsonl");
        let (got, _, torn) = read_rows(&m, &rp)?;
        if torn {
            return Err(SweepError::Input(format!(
                "{} ends with a torn line: that shard was interrupted; rerun its command to resume it, then merge",
                rp.display()
            )));
        }
        for (gk, line) in got {
            match rows.get(&gk) {
                Some(prev) if *prev != line => {
                    return Err(SweepError::Input(format!(
                        "point {} replication {} differs between directories (nondeterminism or mixed versions)",
                        gk.0, gk.1
                    )));
                }
                _ => {
                    rows.insert(gk, line);
                }
            }
        }
    }
    let mut meta = meta.expect("at least one directory");
    meta.shard = None;
    let missing: Vec<(u64, u64)> = (0..meta.points)
        .flat_map(|g| (0..meta.runs_per_point).map(move |k| (g, k)))
        .filter(|gk| !rows.contains_key(gk))
        .collect();
    if let Some(&(g, k)) = missing.first() {
        return Err(SweepError::Input(format!(
            "merge: {} of {} runs are missing (first: point {g} replication {k}); a shard is missing or unfinished (rerun its command to resume it)",
            missing.len(),
            meta.total_runs
        )));
    }
    // Written to a partial that then replaces `out`: a merge is all or nothing, and `--force`
    // replaces only what kairos wrote, never an input directory.
    let mut guard = Guard::base();
    for d in dirs {
        guard.add(d, "an input directory of this merge");
    }
    let dir = OutputDir::create(out, force, &guard).map_err(output_err)?;
    let resolved = String::from_utf8_lossy(resolved.as_deref().unwrap_or_default()).into_owned();
    write_results(dir.tmp_path(), &meta, &resolved, &rows)?;
    let failed = count_failed(&rows);
    let report = SweepReport {
        dir: dir.tmp_path().to_path_buf(),
        total_runs: meta.total_runs,
        shard_runs: meta.total_runs,
        ran: 0,
        skipped: rows.len() as u64,
        failed,
        aggregated: true,
    };
    Ok((report, dir))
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
    fn shards_partition_the_runs_and_read_scheduler_variables() {
        let shards: Vec<Shard> = (0..3).map(|i| Shard { index: i, count: 3 }).collect();
        for run in 0..100 {
            assert_eq!(shards.iter().filter(|s| s.contains(run)).count(), 1);
        }
        assert_eq!(Shard::parse("2/3"), Ok(Shard { index: 2, count: 3 }));
        assert!(Shard::parse("3/3").is_err());
        assert!(Shard::parse("0/0").is_err());
        assert!(Shard::parse("x").is_err());
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |k: &str| {
                pairs
                    .iter()
                    .find(|(a, _)| *a == k)
                    .map(|(_, v)| v.to_string())
            }
        };
        assert_eq!(Shard::from_env(env(&[])), Ok(None));
        let slurm = Shard::from_env(env(&[
            ("SLURM_ARRAY_TASK_ID", "7"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_STEP", "2"),
        ]));
        assert_eq!(
            slurm,
            Ok(Some((Shard { index: 3, count: 4 }, "SLURM_ARRAY_TASK_ID")))
        );
        assert!(Shard::from_env(env(&[("SLURM_ARRAY_TASK_ID", "1")])).is_err());
        assert!(Shard::from_env(env(&[("JOB_COMPLETION_INDEX", "1")])).is_err());
        assert_eq!(
            Shard::from_env(env(&[
                ("JOB_COMPLETION_INDEX", "1"),
                ("KAIROS_SHARD_COUNT", "5")
            ])),
            Ok(Some((Shard { index: 1, count: 5 }, "JOB_COMPLETION_INDEX")))
        );
    }

    #[test]
    fn run_indices_depend_on_point_values_and_replication_only() {
        let mut p = Map::new();
        p.insert("network.loss".into(), json!(0.1));
        let key = point_key(&p);
        assert_eq!(key, "network.loss=0.1");
        let a = run_index(SeedMode::Independent, &key, 3);
        assert_eq!(a, run_index(SeedMode::Independent, &key, 3));
        assert_ne!(a, run_index(SeedMode::Independent, &key, 4));
        assert_ne!(a, run_index(SeedMode::Independent, "network.loss=0.3", 3));
        assert_eq!(run_index(SeedMode::Common, &key, 3), 3);
        // The derivation itself (module doc), recomputed here from its definition.
        use sha2::{Digest, Sha256};
        let d = Sha256::digest(b"kairos.sweep.v1\0network.loss=0.1\0\x03\0\0\0\0\0\0\0");
        assert_eq!(a, u64::from_le_bytes(d[..8].try_into().unwrap()));
    }

    #[test]
    fn metrics_are_the_numeric_leaves_with_dotted_names() {
        let s = json!({
            "seed": 4, "kind": "oscillator", "x": 1.5,
            "network": { "total": { "delay_mean_s": 0.01, "delay_max_s": null },
                         "directions": [ { "from": "a", "sent": 3 } ] },
            "flag": true,
        });
        let m = flatten_metrics(&s);
        let names: Vec<&str> = m.keys().map(String::as_str).collect();
        assert_eq!(
            names,
            [
                "network.directions.0.sent",
                "network.total.delay_mean_s",
                "x"
            ]
        );
    }

    #[test]
    fn a_multi_loop_run_contributes_its_aggregates_only() {
        let s = json!({
            "loops": { "count": 2, "samples_sent": 10 },
            "per_loop": [ { "samples_sent": 4 }, { "samples_sent": 6 } ],
            "network": { "nodes": [ { "attempts": 3 } ], "total": { "attempts": 3 } },
            "nodes": { "plant.1": { "tasks": { "sampler": { "jobs": 4 } } } },
        });
        let m = flatten_metrics(&s);
        let names: Vec<&str> = m.keys().map(String::as_str).collect();
        assert_eq!(
            names,
            [
                "loops.count",
                "loops.samples_sent",
                "network.total.attempts"
            ]
        );
        // Without `per_loop`, per-node entries are metrics as before.
        let single = json!({ "network": { "nodes": [ { "attempts": 3 } ] } });
        assert_eq!(
            flatten_metrics(&single).keys().collect::<Vec<_>>(),
            ["network.nodes.0.attempts"]
        );
    }

    #[test]
    fn progress_prints_rates_with_two_digits_and_the_eta_from_simulated_time() {
        assert_eq!(fmt_rate(100.0, 22.77), "4.4 runs/s");
        assert_eq!(fmt_rate(12.0, 1.0), "12 runs/s");
        assert_eq!(fmt_rate(1.0, 4.7), "0.21 runs/s");
        assert_eq!(fmt_eta(185.0), "3m 05s");
        // Two runs of 10 s each, one half done and still running: 25% of the simulated time.
        let p = SimProgress::new(40);
        let a = p.start((0, 0));
        a.store(5, Ordering::Relaxed);
        p.start((0, 1));
        assert_eq!(p.done_ns(), 5);
        p.finish((0, 1), 10);
        assert_eq!(p.done_ns(), 15);
        p.finish((0, 0), 10);
        assert_eq!(p.done_ns(), 20);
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
