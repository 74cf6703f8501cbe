//! `kairos._kairos`: the native half of the `kairos` Python module (`docs/python.md`).
//!
//! Every function takes the scenario as a path, or as TOML text with the path it is read as
//! (relative files such as a URDF are found next to that path), plus `--set` overrides as
//! `key=value` strings. Results cross as Python values: the summary and the resolved scenario
//! as JSON text, the files as `(name, bytes)` pairs. Errors come back as a tuple
//! `("scenario", {path, line, column, key, message})` or `("simulation", message)` that the
//! Python half raises as `ScenarioError` / `SimulationError`: the located diagnostic of the
//! CLI, field by field. The GIL is released while Rust parses and simulates.
//!
//! Python controllers (`controllers={"<loop>": fn}` of `kairos.run`): each function becomes a
//! [`PyLaw`], the `ExternalLaw` of its loop, which takes the GIL for each call
//! (`Python::with_gil`) on the simulation's thread. When `fn` raises, the run stops and the
//! Python exception comes back inside `RunError::Controller`; the Python half raises
//! `SimulationError` from it (`__cause__`), or re-raises it as it is when it is not an
//! `Exception` (KeyboardInterrupt, SystemExit).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use kairos::control::law::{ExternalLaw, ExternalLawError};
use kairos::experiment::{self, ExternalLaws, RunError, RunOptions};
use kairos::scenario::{self, Loaded, ScenarioError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyFloat, PyList, PyString, PyTuple};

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

/// A Python function `fn(t, y, r, state) -> u` as the law of one loop: `t` the simulated time
/// in seconds, `y` and `r` fresh float64 numpy arrays (plant outputs), `state` one dict per loop
/// and run, the same object at every call; `u` one number per plant input.
struct PyLaw {
    f: Arc<Py<PyAny>>,
    /// Created at the first call (it needs the GIL).
    state: Option<Py<PyDict>>,
    /// `numpy.array` and `numpy.asarray`, looked up at the first call.
    numpy: Option<(Py<PyAny>, Py<PyAny>)>,
}

/// Why a Python law failed.
#[derive(Debug)]
enum PyLawError {
    /// `fn` raised: the text of the exception, and the exception.
    Raised { text: String, err: PyErr },
    /// `fn` returned something that is not one number per plant input (or numpy could not be
    /// used): what, and the Python error behind it, if any.
    Returned { text: String, cause: Option<PyErr> },
}

impl std::fmt::Display for PyLawError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PyLawError::Raised { text, .. } => write!(f, "the Python function raised {text}"),
            PyLawError::Returned { text, .. } => f.write_str(text),
        }
    }
}

impl std::error::Error for PyLawError {}

fn returned(text: String, cause: Option<PyErr>) -> PyLawError {
    PyLawError::Returned { text, cause }
}

/// `u` from what `fn` returned: a 1-D numpy array, a list or a tuple of m numbers, or (m = 1)
/// a number. Strings and non-numeric arrays are refused rather than parsed.
fn read_control(
    ret: &Bound<'_, PyAny>,
    asarray: &Bound<'_, PyAny>,
    u: &mut [f64],
) -> Result<(), PyLawError> {
    let m = u.len();
    let want = if m == 1 {
        "one number (a float, or an array, list or tuple of length 1)".to_string()
    } else {
        format!("{m} numbers (a 1-D array, a list or a tuple of length {m})")
    };
    let inputs = if m == 1 { "input" } else { "inputs" };
    let length = |n: usize| {
        returned(
            format!(
                "the Python function returned {n} values; the plant has {m} {inputs}, so it must return {want}"
            ),
            None,
        )
    };
    let not_number = |what: String, cause: Option<PyErr>| {
        returned(
            format!(
                "the Python function returned {what}, which is not numeric; it must return {want}"
            ),
            cause,
        )
    };
    if ret.is_none() {
        return Err(returned(
            format!(
                "the Python function returned None (a missing `return u`?); it must return {want}"
            ),
            None,
        ));
    }
    if let Ok(x) = ret.downcast::<PyFloat>() {
        if m != 1 {
            return Err(length(1));
        }
        u[0] = x.value();
        return Ok(());
    }
    let items = |seq: Vec<Bound<'_, PyAny>>, u: &mut [f64]| -> Result<(), PyLawError> {
        if seq.len() != m {
            return Err(length(seq.len()));
        }
        for (j, (x, uj)) in seq.iter().zip(u.iter_mut()).enumerate() {
            *uj = x
                .extract::<f64>()
                .map_err(|e| not_number(format!("{} at index {j}", type_name(x)), Some(e)))?;
        }
        Ok(())
    };
    if let Ok(l) = ret.downcast::<PyList>() {
        return items(l.iter().collect(), u);
    }
    if let Ok(t) = ret.downcast::<PyTuple>() {
        return items(t.iter().collect(), u);
    }
    if ret.is_instance_of::<PyString>() || ret.is_instance_of::<pyo3::types::PyBytes>() {
        return Err(not_number(format!("a {}", type_name(ret)), None));
    }
    // numpy arrays and scalars, Python ints: through numpy.asarray, numeric dtypes only.
    if let Ok(kind) = ret
        .getattr("dtype")
        .and_then(|d| d.getattr("kind"))
        .and_then(|k| k.extract::<String>())
        && !"biuf".contains(kind.as_str())
    {
        return Err(not_number(format!("an array of dtype kind '{kind}'"), None));
    }
    let a = asarray
        .call1((ret, "float64"))
        .map_err(|e| not_number(format!("a {}", type_name(ret)), Some(e)))?;
    let shape: Vec<usize> = a
        .getattr("shape")
        .and_then(|s| s.extract())
        .map_err(|e| returned(format!("numpy: {e}"), Some(e)))?;
    match shape.as_slice() {
        [] if m == 1 => {
            u[0] = a
                .call_method0("item")
                .and_then(|x| x.extract::<f64>())
                .map_err(|e| not_number(format!("a {}", type_name(ret)), Some(e)))?;
            Ok(())
        }
        [] => Err(length(1)),
        [n] if *n != m => Err(length(*n)),
        [_] => {
            let v: Vec<f64> = a
                .call_method0("tolist")
                .and_then(|l| l.extract())
                .map_err(|e| not_number(format!("a {}", type_name(ret)), Some(e)))?;
            u.copy_from_slice(&v);
            Ok(())
        }
        _ => Err(returned(
            format!(
                "the Python function returned an array of shape {shape:?}; it must return {want}"
            ),
            None,
        )),
    }
}

fn type_name(x: &Bound<'_, PyAny>) -> String {
    x.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "value".into())
}

impl PyLaw {
    fn call(
        &mut self,
        py: Python<'_>,
        t_s: f64,
        y: &[f64],
        r: &[f64],
        u: &mut [f64],
    ) -> Result<(), PyLawError> {
        if self.numpy.is_none() {
            let np = py
                .import("numpy")
                .map_err(|e| returned(format!("cannot import numpy: {e}"), Some(e)))?;
            let get = |name: &str| {
                np.getattr(name)
                    .map(Bound::unbind)
                    .map_err(|e| returned(format!("numpy.{name}: {e}"), Some(e)))
            };
            self.numpy = Some((get("array")?, get("asarray")?));
        }
        let (array, asarray) = self.numpy.as_ref().expect("set above");
        let (array, asarray) = (array.bind(py), asarray.bind(py));
        let vector = |v: &[f64]| {
            PyList::new(py, v)
                .and_then(|l| array.call1((l, "float64")))
                .map_err(|e| returned(format!("numpy.array: {e}"), Some(e)))
        };
        let (ya, ra) = (vector(y)?, vector(r)?);
        let state = self
            .state
            .get_or_insert_with(|| PyDict::new(py).unbind())
            .bind(py)
            .clone();
        let ret =
            self.f
                .bind(py)
                .call1((t_s, ya, ra, state))
                .map_err(|err| PyLawError::Raised {
                    text: err.to_string(),
                    err,
                })?;
        read_control(&ret, asarray, u)
    }
}

impl ExternalLaw for PyLaw {
    fn compute(
        &mut self,
        t_s: f64,
        y: &[f64],
        r: &[f64],
        _h_s: f64,
        u: &mut [f64],
    ) -> Result<(), ExternalLawError> {
        Python::with_gil(|py| self.call(py, t_s, y, r, u)).map_err(|e| Box::new(e) as _)
    }
}

/// The laws of `controllers` (loop name, function), a fresh state dict per run.
fn external_laws(controllers: Vec<(String, PyObject)>) -> ExternalLaws {
    let mut laws = ExternalLaws::default();
    for (name, f) in controllers {
        let f = Arc::new(f);
        laws.insert(
            name,
            Arc::new(move || {
                Box::new(PyLaw {
                    f: f.clone(),
                    state: None,
                    numpy: None,
                }) as Box<dyn ExternalLaw>
            }),
        );
    }
    laws
}

/// Sends on its channel when dropped: at the end of the worker thread, returned or panicked.
struct DoneOnDrop(std::sync::mpsc::Sender<()>);

impl Drop for DoneOnDrop {
    fn drop(&mut self) {
        let _ = self.0.send(());
    }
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
        let c = experiment::prepare(&l)?;
        let v: toml::Value = toml::from_str(c.resolved_toml()).map_err(|e| ScenarioError {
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

/// `run(path, text, sets, seed, controllers)`: `(summary JSON, [(file, bytes)], headline)`;
/// `controllers` is a list of (loop name, function).
#[pyfunction]
#[pyo3(signature = (path, text, sets, seed, controllers))]
fn run(
    py: Python<'_>,
    path: String,
    text: Option<String>,
    sets: Vec<String>,
    seed: Option<u64>,
    controllers: Vec<(String, PyObject)>,
) -> PyResult<Outcome> {
    // The run goes on a thread of its own; this thread waits without the GIL and every 50 ms
    // takes it to let Python handle signals: Ctrl-C (KeyboardInterrupt) sets the run's cancel
    // flag, the run stops at its next slice, nothing is returned and nothing was written.
    let cancel = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = cancel.clone();
    let python_laws = !controllers.is_empty();
    let laws = external_laws(controllers);
    // The worker says when it is done, so that the wait below ends at once (not at the next
    // 50 ms tick); if it panics, the sender is dropped and the wait ends too.
    let (done, finished) = std::sync::mpsc::channel::<()>();
    let worker = std::thread::spawn(move || -> Result<_, RunError> {
        let _done = DoneOnDrop(done);
        let go = move || {
            let l = load(&path, text, &sets)?;
            let prepared = experiment::prepare(&l)?;
            let opts = RunOptions {
                seed,
                outputs: true,
                cancel: Some(flag),
                controllers: laws,
                ..Default::default()
            };
            experiment::run(&prepared, &opts)
        };
        if python_laws {
            // A Python thread state for this thread for the whole run, so that each call of a
            // Python law only takes the GIL (without one, every call would create and destroy
            // a thread state).
            Python::with_gil(|py| py.allow_threads(go))
        } else {
            go()
        }
    });
    let mut interrupted = None;
    let mut finished = finished;
    loop {
        // The receiver is moved into the GIL-free wait and back (it is Send, not Sync).
        let (r, rx) = py.allow_threads(move || {
            let r = finished.recv_timeout(std::time::Duration::from_millis(50));
            (r, finished)
        });
        finished = rx;
        if !matches!(r, Err(std::sync::mpsc::RecvTimeoutError::Timeout)) {
            break;
        }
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
        Err(RunError::Controllers(c)) => Ok((
            "value".into(),
            c.to_string().into_pyobject(py)?.into_any().unbind(),
        )),
        Err(e @ RunError::Controller { .. }) => {
            let text = e.to_string();
            let RunError::Controller { source, .. } = e else {
                unreachable!("matched above")
            };
            let cause = match source.downcast::<PyLawError>().map(|b| *b) {
                Ok(PyLawError::Raised { err, .. }) => {
                    if !err.is_instance_of::<pyo3::exceptions::PyException>(py) {
                        // KeyboardInterrupt, SystemExit: not a failure of the simulation.
                        return Err(err);
                    }
                    Some(err)
                }
                Ok(PyLawError::Returned { cause, .. }) => cause,
                Err(_) => None,
            };
            let cause: PyObject = match cause {
                Some(c) => c.value(py).clone().into_any().unbind(),
                None => py.None(),
            };
            let v = (text, cause).into_pyobject(py)?;
            Ok(("controller".into(), v.into_any().unbind()))
        }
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
        let l = load(&path, text, &sets).map_err(|e| e.to_string())?;
        let fmt = plots.then(|| kairos::output::plot::Format::parse(&plot_format));
        experiment::write_run_dir(&l, Path::new(&out), force, &files, fmt).map_err(|e| e.to_string())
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
        Err(m) => simulation_error(py, m),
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
    use kairos::experiment::sweep::SweepOptions;
    let r = py.allow_threads(|| -> Result<SweepFiles, SweepFailure> {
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
        let read = |name: &'static str| {
            std::fs::read_to_string(report.dir.join(name))
                .map_err(|source| SweepFailure::Read { name, source })
        };
        let (csv, json) = (read("aggregate.csv")?, read("aggregate.json")?);
        if temp.is_some() {
            let _ = std::fs::remove_dir_all(&report.dir);
        }
        Ok((csv, json, out.map(|_| report.dir.display().to_string())))
    });
    match r {
        Ok(v) => Ok(("ok".into(), v.into_pyobject(py)?.into_any().unbind())),
        Err(f) if f.is_input() => Ok(("scenario".into(), {
            let m = f.to_string();
            let d = pyo3::types::PyDict::new(py);
            d.set_item("message", m.clone())?;
            d.set_item("text", m)?;
            d.into_any().unbind()
        })),
        Err(f) => simulation_error(py, f.to_string()),
    }
}

/// What [`sweep`] returns: `aggregate.csv`, `aggregate.json` and the directory (when kept).
type SweepFiles = (String, String, Option<String>);

/// Why [`sweep`] failed: the sweep itself, or reading back one of the aggregate files it wrote.
enum SweepFailure {
    /// The sweep stopped.
    Sweep(kairos::experiment::sweep::SweepError),
    /// `aggregate.csv` or `aggregate.json` could not be read back.
    Read {
        /// The file's name.
        name: &'static str,
        /// The error.
        source: std::io::Error,
    },
}

impl SweepFailure {
    /// Raised as a scenario error (bad input, and a file that cannot be read back) rather
    /// than a simulation error (the sweep's failures while running or writing).
    fn is_input(&self) -> bool {
        match self {
            SweepFailure::Sweep(e) => e.is_input(),
            SweepFailure::Read { .. } => true,
        }
    }
}

impl From<kairos::experiment::sweep::SweepError> for SweepFailure {
    fn from(e: kairos::experiment::sweep::SweepError) -> Self {
        SweepFailure::Sweep(e)
    }
}

impl std::fmt::Display for SweepFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SweepFailure::Sweep(e) => e.fmt(f),
            SweepFailure::Read { name, source } => write!(f, "{name}: {source}"),
        }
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
