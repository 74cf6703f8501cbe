//! FMU plants (`[loops.plant] kind = "fmu"`, `docs/control-loops.md`): a Functional Mock-up
//! Unit of FMI 2.0 or 3.0, in Model Exchange or Co-Simulation, as the plant of a
//! `kind = "control"` loop.
//!
//! - [`archive`]: the zip, capped and confined; [`md`]: `modelDescription.xml`;
//!   [`ffi`]: the FMI C functions, loaded by name with `libloading` and checked before any
//!   call.
//! - [`check`] validates a `[loops.plant]` table against its FMU (the `kairos check` errors,
//!   each at its key); [`FmuPlant`] runs one instance.
//! - Model Exchange (`me`): kairos integrates the FMU's continuous states together with the
//!   loop's cost integrals by Dormand-Prince 5(4), locates state events in the dense output
//!   by bisection, handles time events at their exact instant, and runs the event iteration.
//! - Co-Simulation ([`FmuPlant::advance`]): `doStep` within each interval between two loop
//!   events, cut into steps of at most `step`; the integrals by Simpson's rule on the halves.
//!
//! An instance is not `Send`: it is made inside the run that uses it, on that run's thread
//! (a sweep's replications each make their own).

pub mod archive;
pub mod ffi;
pub mod md;
mod me;

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::rc::Rc;

use nalgebra::DMatrix;

pub use ffi::{FmiVersion, Mode};

use crate::scenario::{Loaded, ScenarioError};
use crate::time::SimDuration;

/// The largest FMU file read (bytes).
pub const MAX_FMU_BYTES: u64 = 256 << 20;
/// The most entries in an FMU archive.
pub const MAX_ZIP_ENTRIES: usize = 10_000;
/// The largest `modelDescription.xml` (bytes, inflated).
pub const MAX_MODEL_DESCRIPTION_BYTES: u64 = 16 << 20;
/// The most bytes extracted from one FMU (the binary and `resources/`, inflated).
pub const MAX_EXTRACTED_BYTES: u64 = 512 << 20;
/// The most rounds of one event iteration.
pub const MAX_EVENT_ITERATIONS: usize = 1000;
/// Model Exchange: the default relative tolerance of the integrator (`tolerance`).
pub const DEFAULT_TOLERANCE: f64 = 1e-8;
/// Model Exchange: the absolute tolerance of the integrator, in the units of each state.
pub const ATOL: f64 = 1e-10;
/// Model Exchange: a state event is located to a bracket of at most this many seconds (the
/// event is handled at the bracket's end, where the indicator has changed sign).
pub const EVENT_TIME_TOL_S: f64 = 1e-12;
/// Co-Simulation: the default largest communication step.
pub const DEFAULT_CS_STEP: SimDuration = SimDuration::from_nanos(1_000_000);
/// Model Exchange: the most step attempts within one advance.
pub const MAX_STEPS: u64 = 10_000_000;

/// Why a running FMU plant failed.
#[derive(Debug, Clone, thiserror::Error)]
pub enum FmuError {
    /// A call into the instance failed.
    #[error("{0}")]
    Call(#[from] ffi::CallError),
    /// The FMU set its terminate flag at initialization.
    #[error("the FMU asked to terminate at initialization")]
    TerminatedAtInit,
    /// The FMU set its terminate flag while running.
    #[error("the FMU asked to terminate")]
    Terminated,
    /// Model Exchange: a right-hand side with a NaN or infinite entry.
    #[error("the derivatives or outputs are not finite at t = {t} s")]
    NotFinite {
        /// The time (s).
        t: f64,
    },
    /// Model Exchange: [`MAX_STEPS`] step attempts within one advance.
    #[error("too many integration steps before t = {t} s")]
    TooManySteps {
        /// The end of the advance (s).
        t: f64,
    },
    /// Model Exchange: the adaptive step became negligible.
    #[error("the step size fell to {h:e} s at t = {t} s")]
    StepTooSmall {
        /// The step (s).
        h: f64,
        /// The time (s).
        t: f64,
    },
    /// Model Exchange: the local error estimate is NaN or infinite.
    #[error("the error estimate is not finite at t = {t} s")]
    ErrorEstimate {
        /// The time (s).
        t: f64,
    },
}

/// The first failure of a running FMU plant ([`FmuPlant::failure`]): the plant's time then
/// and why.
#[derive(Debug, Clone, thiserror::Error)]
#[error("at t = {time} s: {source}")]
pub struct FmuFailure {
    /// The plant's time when it failed (s).
    pub time: f64,
    /// Why.
    pub source: FmuError,
}

/// `[loops.plant] kind = "fmu"`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FmuSpec {
    /// The FMU file, relative to the scenario file.
    pub path: PathBuf,
    /// `model_exchange` or `co_simulation` (default: Model Exchange if the FMU offers it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mode: Option<Mode>,
    /// The FMU's input variables, in the order of u (causality `input`, type Real/Float64).
    pub inputs: Vec<String>,
    /// The FMU's output variables, in the order of y (causality `output`, Real/Float64).
    pub outputs: Vec<String>,
    /// Start values set before initialization (parameters, initial states), by name.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub start: BTreeMap<String, f64>,
    /// Model Exchange: the integrator's relative tolerance (default 1e-8), also passed to the
    /// FMU as its tolerance.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<f64>,
    /// Co-Simulation: the largest communication step (default 1 ms).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step: Option<SimDuration>,
}

/// A `[loops.plant]` table checked against its FMU.
#[derive(Debug, Clone)]
pub struct Checked {
    /// The model description.
    pub md: md::ModelDescription,
    /// The mode used.
    pub mode: Mode,
    /// The archive entry of the binary.
    pub binary: String,
    /// Value references of u, y, the states, and the start values.
    pub inputs: Vec<u32>,
    /// y.
    pub outputs: Vec<u32>,
    /// (value reference, value) per start entry, in name order.
    pub start: Vec<(u32, f64)>,
    /// The FMU file.
    pub path: PathBuf,
}

impl Checked {
    /// The number of continuous states.
    pub fn states(&self) -> usize {
        self.md.states.len()
    }

    /// An LTI plant of the same shape (n states, m inputs, q outputs, all matrices zero): what
    /// the rest of a loop (controller, cost, references, trace) is checked and sized against.
    pub fn shape(&self) -> crate::experiment::control::PlantSpec {
        let (n, m, q) = (self.states(), self.inputs.len(), self.outputs.len());
        let z = |r: usize, c: usize| vec![vec![0.0; c]; r];
        crate::experiment::control::PlantSpec::Lti {
            a: z(n, n),
            b: z(n, m),
            c: z(q, n),
            d: None,
            g: None,
            x0: None,
            disturbance: None,
        }
    }
}

/// The summary's `fmu` entry of a loop: the mode, the FMI version and the mode's counters
/// (`docs/control-loops.md`), as a typed record.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FmuFigures {
    /// `"model_exchange"` or `"co_simulation"`.
    pub mode: &'static str,
    /// `"2.0"` or `"3.0"`.
    pub fmi_version: &'static str,
    /// Model Exchange: the counters of [`FmuStats`] (absent under Co-Simulation).
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub model_exchange: Option<MeFigures>,
    /// Co-Simulation: `doStep` calls (absent under Model Exchange).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub do_steps: Option<u64>,
}

/// The Model Exchange counters of [`FmuFigures`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MeFigures {
    /// Right-hand-side evaluations.
    pub rhs_calls: u64,
    /// Accepted steps.
    pub steps: u64,
    /// Rejected steps.
    pub rejected_steps: u64,
    /// State events.
    pub state_events: u64,
    /// Time events.
    pub time_events: u64,
    /// Step events.
    pub step_events: u64,
}

impl FmuFigures {
    /// The figures of plant `p` at the end of its run.
    pub fn of(p: &FmuPlant) -> FmuFigures {
        let s = p.stats();
        let me = p.mode() == Mode::ModelExchange;
        FmuFigures {
            mode: p.mode().name(),
            fmi_version: match p.version() {
                FmiVersion::V2 => "2.0",
                FmiVersion::V3 => "3.0",
            },
            model_exchange: me.then_some(MeFigures {
                rhs_calls: s.rhs_calls,
                steps: s.steps,
                rejected_steps: s.rejected,
                state_events: s.state_events,
                time_events: s.time_events,
                step_events: s.step_events,
            }),
            do_steps: (!me).then_some(s.do_steps),
        }
    }
}

/// Validates `spec` (at `key`, e.g. `loops.0.plant`) against its FMU: the file is a zip
/// with a `modelDescription.xml` of FMI 2 or 3 offering the mode, with the binary of this
/// platform exporting every function the mode needs; each variable named in `inputs`,
/// `outputs` and `start` exists, is real and has a fitting causality. Each error is at its
/// key, naming the variable or file.
pub fn check(l: &Loaded, key: &str, spec: &FmuSpec) -> Result<Checked, ScenarioError> {
    let (c, _) = open(l, key, spec, false)?;
    Ok(c)
}

/// A checked FMU, with its extracted files and loaded binary when they were kept.
type Opened = (Checked, Option<(archive::Extracted, Rc<ffi::Binary>)>);

/// [`check`], and with `keep` the extracted FMU with its binary loaded.
fn open(l: &Loaded, key: &str, spec: &FmuSpec, keep: bool) -> Result<Opened, ScenarioError> {
    let src = l.source();
    let pk = format!("{key}.path");
    let path = l.dir.join(&spec.path);
    let mut ar = archive::Archive::open(&path).map_err(|m| src.error_key(&pk, m.to_string()))?;
    let md = md::parse(&ar.model_description)
        .map_err(|m| src.error_key(&pk, format!("FMU {}: {m}", path.display())))?;
    let mode = match spec.mode {
        Some(m) => m,
        None if md.model_exchange.is_some() => Mode::ModelExchange,
        None => Mode::CoSimulation,
    };
    let id = match mode {
        Mode::ModelExchange => md.model_exchange.clone(),
        Mode::CoSimulation => md.co_simulation.clone(),
    };
    let Some(id) = id else {
        return Err(src.error_key(
            &format!("{key}.mode"),
            format!(
                "FMU {} does not offer {} (modelDescription.xml has no <{}>)",
                path.display(),
                mode.name(),
                match mode {
                    Mode::ModelExchange => "ModelExchange",
                    Mode::CoSimulation => "CoSimulation",
                }
            ),
        ));
    };
    let Some(folder) = archive::platform_folder(md.version) else {
        return Err(src.error_key(&pk, "FMU plants are not available on this platform"));
    };
    let binary = format!("binaries/{folder}/{}", archive::library_name(&id));
    if !ar.has(&binary) {
        return Err(src.error_key(
            &pk,
            format!(
                "FMU {} has no binary for this platform: `{binary}` is missing",
                path.display()
            ),
        ));
    }
    let find = |name: &str| md.variables.iter().find(|v| v.name == *name);
    let unknown = |k: &str, name: &str| {
        src.error_key(
            k,
            format!(
                "unknown variable `{name}`: modelDescription.xml of {} has no variable of that name",
                path.display()
            ),
        )
    };
    let not_real = |k: &str, v: &md::Variable| {
        src.error_key(
            k,
            format!(
                "variable `{}` is of type {}; kairos exchanges only Real (FMI 2) / Float64 (FMI 3) variables",
                v.name, v.kind
            ),
        )
    };
    require(
        l,
        !spec.inputs.is_empty(),
        &format!("{key}.inputs"),
        "the plant needs at least one input",
    )?;
    require(
        l,
        !spec.outputs.is_empty(),
        &format!("{key}.outputs"),
        "the plant needs at least one output",
    )?;
    let mut inputs = Vec::new();
    for (j, name) in spec.inputs.iter().enumerate() {
        let k = format!("{key}.inputs.{j}");
        let v = find(name).ok_or_else(|| unknown(&k, name))?;
        if !v.is_real() {
            return Err(not_real(&k, v));
        }
        require(
            l,
            v.causality == "input",
            &k,
            format!(
                "variable `{name}` has causality `{}`, not `input`",
                v.causality
            ),
        )?;
        if spec.inputs[..j].contains(name) {
            return Err(src.error_key(&k, format!("input `{name}` is listed twice")));
        }
        inputs.push(v.vr);
    }
    let mut outputs = Vec::new();
    for (j, name) in spec.outputs.iter().enumerate() {
        let k = format!("{key}.outputs.{j}");
        let v = find(name).ok_or_else(|| unknown(&k, name))?;
        if !v.is_real() {
            return Err(not_real(&k, v));
        }
        require(
            l,
            v.causality == "output",
            &k,
            format!(
                "variable `{name}` has causality `{}`, not `output`{}",
                v.causality,
                if v.causality == "input" {
                    ": it is an input of the FMU"
                } else {
                    ""
                }
            ),
        )?;
        outputs.push(v.vr);
    }
    let mut start = Vec::new();
    for (name, value) in &spec.start {
        let k = format!("{key}.start.{name}");
        let v = find(name).ok_or_else(|| unknown(&k, name))?;
        if !v.is_real() {
            return Err(not_real(&k, v));
        }
        require(
            l,
            !matches!(v.causality.as_str(), "independent" | "calculatedParameter")
                && v.variability != "constant",
            &k,
            format!(
                "variable `{name}` (causality `{}`, variability `{}`) cannot be given a start value",
                v.causality, v.variability
            ),
        )?;
        require(l, value.is_finite(), &k, "must be finite")?;
        start.push((v.vr, *value));
    }
    require(
        l,
        !md.states.is_empty(),
        &pk,
        format!(
            "FMU {} declares no continuous states (ModelStructure); an FMU plant needs at least one",
            path.display()
        ),
    )?;
    if let Some(t) = spec.tolerance {
        require(
            l,
            t.is_finite() && t > 0.0 && t < 1.0,
            &format!("{key}.tolerance"),
            "must be in (0, 1)",
        )?;
    }
    if let Some(s) = spec.step {
        require(
            l,
            !s.is_zero(),
            &format!("{key}.step"),
            "must be a positive duration",
        )?;
    }
    let ext = ar
        .extract(&binary)
        .map_err(|m| src.error_key(&pk, format!("FMU {}: {m}", path.display())))?;
    let bin = ffi::Binary::load(&ext.binary, md.version, mode)
        .map_err(|m| src.error_key(&pk, format!("FMU {}: {m}", path.display())))?;
    let checked = Checked {
        md,
        mode,
        binary,
        inputs,
        outputs,
        start,
        path,
    };
    Ok((checked, keep.then(|| (ext, Rc::new(bin)))))
}

fn require(l: &Loaded, ok: bool, key: &str, msg: impl Into<String>) -> Result<(), ScenarioError> {
    crate::scenario::require(&l.source(), ok, key, msg)
}

/// Counters of one FMU plant (the summary's `fmu` entry of a loop).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FmuStats {
    /// Model Exchange: right-hand-side evaluations (derivatives and outputs at one point).
    pub rhs_calls: u64,
    /// Model Exchange: accepted steps.
    pub steps: u64,
    /// Model Exchange: rejected steps.
    pub rejected: u64,
    /// Model Exchange: state events located from the event indicators.
    pub state_events: u64,
    /// Model Exchange: time events (`nextEventTime`).
    pub time_events: u64,
    /// Model Exchange: step events (`completedIntegratorStep` asked for event mode).
    pub step_events: u64,
    /// Co-Simulation: `doStep` calls.
    pub do_steps: u64,
}

/// The weights of the loop cost J = ∫ (xᵀ Q_x x + eᵀ Q_y e + uᵀ R u) dt, e = r − y.
#[derive(Debug, Clone)]
pub struct Weights {
    /// n x n.
    pub q_x: DMatrix<f64>,
    /// q x q.
    pub q_y: DMatrix<f64>,
    /// m x m.
    pub r: DMatrix<f64>,
}

/// One FMU instance as a loop's plant.
pub struct FmuPlant {
    // Dropped first: the instance is freed before its binary and its files go.
    inst: ffi::Instance,
    _files: archive::Extracted,
    mode: Mode,
    version: FmiVersion,
    n: usize,
    q: usize,
    inputs: Vec<u32>,
    outputs: Vec<u32>,
    state_vrs: Vec<u32>,
    /// The states now (Model Exchange: the continuous states; Co-Simulation: read by value
    /// reference after each step).
    x: Vec<f64>,
    /// The FMU's time (seconds).
    t: f64,
    /// The inputs last set.
    u_set: RefCell<Vec<f64>>,
    w: Weights,
    rtol: f64,
    cs_step_s: f64,
    /// Model Exchange: the step size carried to the next advance.
    h: Option<f64>,
    /// Model Exchange: the next time event.
    next_event: Option<f64>,
    me: me::Work,
    stats: FmuStats,
    failed: RefCell<Option<FmuFailure>>,
}

impl std::fmt::Debug for FmuPlant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FmuPlant")
            .field("mode", &self.mode)
            .field("t", &self.t)
            .field("x", &self.x)
            .field("stats", &self.stats)
            .finish()
    }
}

impl FmuPlant {
    /// Opens, extracts, loads and instantiates the FMU of `spec` (at `key`), sets the start
    /// values and initializes it at t = 0 with u = 0.
    pub fn new(
        l: &Loaded,
        key: &str,
        spec: &FmuSpec,
        name: &str,
        w: Weights,
    ) -> Result<FmuPlant, crate::experiment::RunError> {
        let (c, files) = open(l, key, spec, true)?;
        let (files, bin) = files.expect("open keeps the files when asked");
        let sim = |m: FmuError| {
            crate::experiment::RunError::Simulation(crate::experiment::SimulationError::Fmu {
                loop_name: name.to_string(),
                path: c.path.clone(),
                source: m,
            })
        };
        let rtol = spec.tolerance.unwrap_or(DEFAULT_TOLERANCE);
        let mut inst = ffi::Instance::new(bin, name, &c.md.token, &files.resources())
            .map_err(|e| sim(e.into()))?;
        let m = c.inputs.len();
        let zeros = vec![0.0; m];
        let mut start = c.start.clone();
        // u = 0 at t = 0, unless a start value names an input.
        for (vr, v) in c.inputs.iter().zip(&zeros) {
            if !start.iter().any(|(s, _)| s == vr) {
                start.push((*vr, *v));
            }
        }
        let tol = (c.mode == Mode::ModelExchange).then_some(rtol);
        let ev = inst
            .initialize(0.0, tol, &start)
            .map_err(|e| sim(e.into()))?;
        if ev.terminate {
            return Err(sim(FmuError::TerminatedAtInit));
        }
        let n = c.states();
        let u_set: Vec<f64> = c
            .inputs
            .iter()
            .map(|vr| start.iter().find(|(s, _)| s == vr).map_or(0.0, |(_, v)| *v))
            .collect();
        let mut p = FmuPlant {
            inst,
            _files: files,
            mode: c.mode,
            version: c.md.version,
            n,
            q: c.outputs.len(),
            inputs: c.inputs.clone(),
            outputs: c.outputs.clone(),
            state_vrs: c.md.states.clone(),
            x: vec![0.0; n],
            t: 0.0,
            u_set: RefCell::new(u_set),
            w,
            rtol,
            cs_step_s: spec.step.unwrap_or(DEFAULT_CS_STEP).as_secs_f64(),
            h: None,
            next_event: ev.next_time.filter(|t| *t > 0.0),
            me: me::Work::new(n, c.md.event_indicators, c.outputs.len()),
            stats: FmuStats::default(),
            failed: RefCell::new(None),
        };
        p.read_states().map_err(|e| sim(e.into()))?;
        Ok(p)
    }

    fn read_states(&mut self) -> Result<(), ffi::CallError> {
        match self.mode {
            Mode::ModelExchange => self.inst.get_states(&mut self.x),
            Mode::CoSimulation => self.inst.get_real(&self.state_vrs, &mut self.x),
        }
    }

    /// The states now.
    pub fn state(&self) -> &[f64] {
        &self.x
    }

    /// The counters.
    pub fn stats(&self) -> FmuStats {
        self.stats
    }

    /// The mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The FMI version.
    pub fn version(&self) -> FmiVersion {
        self.version
    }

    /// The first failure, if any: after it the plant stays where it was.
    pub fn failure(&self) -> Option<FmuFailure> {
        self.failed.borrow().clone()
    }

    fn fail(&self, source: FmuError) {
        let mut f = self.failed.borrow_mut();
        if f.is_none() {
            *f = Some(FmuFailure {
                time: self.t,
                source,
            });
        }
    }

    fn set_inputs(&self, u: &[f64]) -> Result<(), ffi::CallError> {
        let mut set = self.u_set.borrow_mut();
        if !crate::ode::same_bits(u, &set) {
            self.inst.set_real(&self.inputs, u)?;
            set.copy_from_slice(u);
        }
        Ok(())
    }

    /// y now with the inputs `u` (NaN after a failure).
    pub fn outputs(&self, u: &[f64]) -> Vec<f64> {
        let mut y = vec![f64::NAN; self.q];
        if self.failed.borrow().is_some() {
            return y;
        }
        let r = (|| {
            self.set_inputs(u)?;
            if self.mode == Mode::ModelExchange {
                self.inst.set_time(self.t)?;
                self.inst.set_states(&self.x)?;
            }
            self.inst.get_real(&self.outputs, &mut y)
        })();
        if let Err(m) = r {
            self.fail(m.into());
            y.fill(f64::NAN);
        }
        y
    }

    /// The integrand of the loop cost and of each output's squared and absolute error at
    /// (x, y) with u and r: [J, e₁², …, e_q², |e₁|, …, |e_q|].
    fn integrand(w: &Weights, x: &[f64], y: &[f64], u: &[f64], r: &[f64], out: &mut [f64]) {
        let q = y.len();
        let quad = |m: &DMatrix<f64>, v: &dyn Fn(usize) -> f64, k: usize| {
            let mut s = 0.0;
            for i in 0..k {
                let vi = v(i);
                if vi == 0.0 {
                    continue;
                }
                for j in 0..k {
                    s += vi * m[(i, j)] * v(j);
                }
            }
            s
        };
        let e = |j: usize| r[j] - y[j];
        out[0] =
            quad(&w.q_x, &|i| x[i], x.len()) + quad(&w.q_y, &e, q) + quad(&w.r, &|i| u[i], u.len());
        for j in 0..q {
            out[1 + j] = e(j) * e(j);
            out[1 + q + j] = e(j).abs();
        }
    }

    /// Advances from the plant's time to `t1` (seconds) with u and r held, adding the
    /// integrals of the loop cost and of each output's squared error to `acc` (1 + q entries)
    /// and of each output's absolute error to `iae` (q entries). A failure is recorded
    /// ([`FmuPlant::failure`]) and stops the plant.
    pub fn advance(&mut self, t1: f64, u: &[f64], r: &[f64], acc: &mut [f64], iae: &mut [f64]) {
        if self.failed.borrow().is_some() || t1 <= self.t {
            return;
        }
        let res = self
            .set_inputs(u)
            .map_err(FmuError::from)
            .and_then(|()| match self.mode {
                Mode::ModelExchange => me::advance(self, t1, u, r, acc, iae),
                Mode::CoSimulation => self.advance_cs(t1, u, r, acc, iae),
            });
        if let Err(m) = res {
            self.fail(m);
        }
    }

    /// Co-Simulation: [t, t1] in N = ⌈(t1 − t) / step⌉ equal steps, each done as two
    /// `doStep`s of half its length; the integrals by Simpson's rule on the values at the
    /// step's start, middle and end.
    fn advance_cs(
        &mut self,
        t1: f64,
        u: &[f64],
        r: &[f64],
        acc: &mut [f64],
        iae: &mut [f64],
    ) -> Result<(), FmuError> {
        let q = self.q;
        let t0 = self.t;
        let total = t1 - t0;
        let pieces = (total / self.cs_step_s).ceil().max(1.0) as u64;
        let mut y = vec![0.0; q];
        let mut f0 = vec![0.0; 1 + 2 * q];
        let mut fm = f0.clone();
        let mut f1 = f0.clone();
        self.inst.get_real(&self.outputs, &mut y)?;
        Self::integrand(&self.w, &self.x, &y, u, r, &mut f0);
        for k in 0..pieces {
            let ta = t0 + total * (k as f64) / (pieces as f64);
            let tb = if k + 1 == pieces {
                t1
            } else {
                t0 + total * ((k + 1) as f64) / (pieces as f64)
            };
            let tm = ta + (tb - ta) / 2.0;
            for (from, to, f) in [(ta, tm, &mut fm), (tm, tb, &mut f1)] {
                if self.inst.do_step(from, to - from)? {
                    return Err(FmuError::Terminated);
                }
                self.stats.do_steps += 1;
                self.t = to;
                self.inst.get_real(&self.state_vrs, &mut self.x)?;
                self.inst.get_real(&self.outputs, &mut y)?;
                Self::integrand(&self.w, &self.x, &y, u, r, f);
            }
            let h = tb - ta;
            for i in 0..1 + q {
                acc[i] += h / 6.0 * (f0[i] + 4.0 * fm[i] + f1[i]);
            }
            for j in 0..q {
                iae[j] += h / 6.0 * (f0[1 + q + j] + 4.0 * fm[1 + q + j] + f1[1 + q + j]);
            }
            std::mem::swap(&mut f0, &mut f1);
        }
        self.t = t1;
        Ok(())
    }

    /// Model Exchange, for benchmarks: one right-hand-side evaluation of the integrator at
    /// time `t`, z = [x; J; e²; |e|] (n + 1 + 2q entries) into `dz`, with u and r.
    pub fn me_rhs(
        &mut self,
        t: f64,
        z: &[f64],
        dz: &mut [f64],
        u: &[f64],
        r: &[f64],
    ) -> Result<(), FmuError> {
        self.set_inputs(u)?;
        me::rhs(self, t, z, dz, u, r)
    }

    /// Model Exchange, for tests and benchmarks: the derivatives at state `x` and time `t`
    /// with inputs `u`.
    pub fn derivatives(&mut self, t: f64, x: &[f64], u: &[f64]) -> Result<Vec<f64>, FmuError> {
        self.set_inputs(u)?;
        self.inst.set_time(t)?;
        self.inst.set_states(x)?;
        let mut dx = vec![0.0; self.n];
        self.inst.get_derivatives(&mut dx)?;
        Ok(dx)
    }
}
