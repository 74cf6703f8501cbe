//! `kairos._kairos`: the native half of the `kairos` Python module (`docs/python.md`).
//!
//! Every function takes the scenario as a path, or as TOML text with the path it is read as
//! (relative files such as a URDF are found next to that path), plus `--set` overrides as
//! `key=value` strings. Results cross as Python values: the summary and the resolved scenario
//! as JSON text, the files as `(name, bytes)` pairs. Errors come back as a tuple
//! `("scenario", {path, line, column, key, message})` or `("simulation", message)` that the
//! Python half raises as `ScenarioError` / `SimulationError`: the located diagnostic of the
//! CLI, field by field. The GIL is released while Rust parses and simulates.

use std::path::{Path, PathBuf};

use kairos::experiment::{self, RunError, RunOptions};
use kairos::scenario::{self, Loaded, ScenarioError};
use pyo3::prelude::*;

/// What a call returns to the Python half: `("ok", value)` or an error tuple.
type Outcome = (String, PyObject);

fn scenario_error(py: Python<'_>, e: &ScenarioError) -> PyResult<Outcome> {
    let d = pyo3::types::PyDict::new(py);
    d.set_item("path", e.file.display().to_string())?;
    d.set_item("line", e.location.map(|(l, _)| l))?;
    d.set_item("column", e.location.map(|(_, c)| c))?;
    d.set_item("key", e.key.clone())?;
    d.set_item("message", e.message.clone())?;
    d.set_item("text", e.to_string())?;
    Ok(("scenario".into(), d.into_any().unbind()))
}

fn simulation_error(py: Python<'_>, m: String) -> PyResult<Outcome> {
    Ok((
        "simulation".into(),
        m.into_pyobject(py)?.into_any().unbind(),
    ))
}

/// Reads the scenario: from `path`, or `text` as if read from `path`.
fn load(path: &str, text: Option<String>, sets: &[String]) -> Result<Loaded, ScenarioError> {
    match text {
        Some(t) => scenario::load_str(Path::new(path), t, sets),
        None => scenario::load(Path::new(path), sets),
    }
}

/// `check(path, text, sets)`: the resolved scenario as JSON text.
#[pyfunction]
#[pyo3(signature = (path, text, sets))]
fn check(
    py: Python<'_>,
    path: String,
    text: Option<String>,
    sets: Vec<String>,
) -> PyResult<Outcome> {
    let r = py.allow_threads(|| -> Result<String, ScenarioError> {
        let l = load(&path, text, &sets)?;
        let c = experiment::check(&l)?;
        let v: toml::Value = toml::from_str(&c.resolved_toml).map_err(|e| ScenarioError {
            file: PathBuf::from(&path),
            location: None,
            key: None,
            message: format!("the resolved scenario does not read back: {e}"),
            source_line: None,
        })?;
        Ok(serde_json::to_string(&v).unwrap_or_default())
    });
    match r {
        Ok(json) => Ok(("ok".into(), json.into_pyobject(py)?.into_any().unbind())),
        Err(e) => scenario_error(py, &e),
    }
}

/// `run(path, text, sets, seed)`: `(summary JSON, [(file, bytes)], headline)`.
#[pyfunction]
#[pyo3(signature = (path, text, sets, seed))]
fn run(
    py: Python<'_>,
    path: String,
    text: Option<String>,
    sets: Vec<String>,
    seed: Option<u64>,
) -> PyResult<Outcome> {
    // The run goes on a thread of its own; this thread waits without the GIL and every 50 ms
    // takes it to let Python handle signals: Ctrl-C (KeyboardInterrupt) sets the run's cancel
    // flag, the run stops at its next slice, nothing is returned and nothing was written.
    let cancel = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = cancel.clone();
    let worker = std::thread::spawn(move || -> Result<_, RunError> {
        let l = load(&path, text, &sets)?;
        experiment::check(&l)?;
        let opts = RunOptions {
            seed,
            outputs: true,
            cancel: Some(flag),
            ..Default::default()
        };
        experiment::run(&l, &opts)
    });
    let mut interrupted = None;
    while !worker.is_finished() {
        py.allow_threads(|| std::thread::sleep(std::time::Duration::from_millis(50)));
        if interrupted.is_none()
            && let Err(e) = py.check_signals()
        {
            cancel.store(true, std::sync::atomic::Ordering::Relaxed);
            interrupted = Some(e);
        }
    }
    let r = py
        .allow_threads(|| worker.join())
        .map_err(|_| pyo3::exceptions::PyRuntimeError::new_err("the simulation thread panicked"))?;
    if let Some(e) = interrupted {
        return Err(e);
    }
    match r {
        Ok(res) => {
            let files: Vec<(String, pyo3::Py<pyo3::types::PyBytes>)> = res
                .files
                .iter()
                .map(|(n, b)| (n.clone(), pyo3::types::PyBytes::new(py, b).unbind()))
                .collect();
            let summary = serde_json::to_string(&res.summary).unwrap_or_default();
            let v = (summary, files, res.headline).into_pyobject(py)?;
            Ok(("ok".into(), v.into_any().unbind()))
        }
        Err(RunError::Scenario(e)) => scenario_error(py, &e),
        Err(e) => simulation_error(py, e.to_string()),
    }
}

/// `write(path, text, sets, out, force, files, plots, plot_format)`: writes a run's files as
/// `kairos run` does; returns the directory written.
#[pyfunction]
#[pyo3(signature = (path, text, sets, out, force, files, plots, plot_format))]
#[allow(clippy::too_many_arguments)]
fn write(
    py: Python<'_>,
    path: String,
    text: Option<String>,
    sets: Vec<String>,
    out: String,
    force: bool,
    files: Vec<(String, Vec<u8>)>,
    plots: bool,
    plot_format: String,
) -> PyResult<Outcome> {
    let r = py.allow_threads(|| {
        let l = load(&path, text, &sets).map_err(|e| (2, e.to_string()))?;
        let fmt = plots.then(|| kairos::output::plot::Format::parse(&plot_format));
        experiment::write_run_dir(&l, Path::new(&out), force, &files, fmt)
    });
    match r {
        Ok(p) => Ok((
            "ok".into(),
            p.display()
                .to_string()
                .into_pyobject(py)?
                .into_any()
                .unbind(),
        )),
        Err((_, m)) => simulation_error(py, m),
    }
}

/// `sweep(path, sets, grid, runs, seed, jobs, out, force)`: runs `kairos sweep` into `out`
/// (or into a fresh temporary directory, removed afterwards, when `out` is None); returns
/// `(aggregate.csv text, aggregate.json text, directory or None)`.
#[pyfunction]
#[pyo3(signature = (path, sets, grid, runs, seed, jobs, out, force))]
#[allow(clippy::too_many_arguments)]
fn sweep(
    py: Python<'_>,
    path: String,
    sets: Vec<String>,
    grid: Vec<String>,
    runs: Option<u64>,
    seed: Option<u64>,
    jobs: Option<usize>,
    out: Option<String>,
    force: bool,
) -> PyResult<Outcome> {
    use kairos::experiment::sweep::{SweepError, SweepOptions};
    let r = py.allow_threads(|| -> Result<(String, String, Option<String>), SweepError> {
        // A directory of our own under the system's temporary directory; nothing else is
        // ever removed.
        let temp = out.is_none().then(|| {
            static N: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
            let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            std::env::temp_dir().join(format!("kairos-py-sweep-{}-{n}", std::process::id()))
        });
        let dir = out
            .clone()
            .map(PathBuf::from)
            .or(temp.clone())
            .unwrap_or_default();
        let opts = SweepOptions {
            scenario: PathBuf::from(&path),
            set: sets,
            grid,
            runs,
            seed,
            jobs,
            shard: None,
            out: dir,
            force,
            progress: false,
            allow_large: false,
        };
        let report = kairos::experiment::sweep::sweep(&opts)?;
        let read = |name: &str| {
            std::fs::read_to_string(report.dir.join(name))
                .map_err(|e| SweepError::Input(format!("{name}: {e}")))
        };
        let (csv, json) = (read("aggregate.csv")?, read("aggregate.json")?);
        if temp.is_some() {
            let _ = std::fs::remove_dir_all(&report.dir);
        }
        Ok((csv, json, out.map(|_| report.dir.display().to_string())))
    });
    match r {
        Ok(v) => Ok(("ok".into(), v.into_pyobject(py)?.into_any().unbind())),
        Err(SweepError::Input(m)) => Ok(("scenario".into(), {
            let d = pyo3::types::PyDict::new(py);
            d.set_item("message", m.clone())?;
            d.set_item("text", m)?;
            d.into_any().unbind()
        })),
        Err(e) => simulation_error(py, e.to_string()),
    }
}

/// The kairos version this module was built from.
#[pyfunction]
fn version() -> &'static str {
    env!("CARGO_PKG_VERSION")
}

#[pymodule]
fn _kairos(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(check, m)?)?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(write, m)?)?;
    m.add_function(wrap_pyfunction!(sweep, m)?)?;
    m.add_function(wrap_pyfunction!(version, m)?)?;
    Ok(())
}
