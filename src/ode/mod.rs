//! ODE integration: the [`OdeSystem`] trait, a fixed-step classical Runge-Kutta method (RK4),
//! the adaptive Dormand-Prince 5(4) method with dense output, and the L-stable Rosenbrock-W
//! method ROS34PW2 for stiff systems, integrated segment by segment.
//!
//! ## The segment contract (zero-order hold)
//! The simulator advances the continuous state lazily, in *segments* between discrete events.
//! Inputs held by the system (torques, set-points) are piecewise constant: they change only at
//! events, between two calls of [`integrate_segment`]. Each segment therefore starts exactly at
//! an event and no step straddles a discontinuity, so the integrators see a smooth right-hand
//! side and keep their full order. [`Segmented`] wraps a system, its state and integer-nanosecond
//! time, and emits log samples at fixed multiples of a period using dense output (a 1 ms log
//! needs no 1 ms steps).
//!
//! ## Guarantees
//! - Deterministic: the same system, state, method and segment boundaries give bit-identical
//!   results. The step sequence never depends on the requested sample times (samples are read
//!   from the interpolant, they do not cut steps), so turning logging on or off does not change
//!   the trajectory.
//! - No allocation per step: all vectors live in a [`Workspace`] that is resized only when the
//!   state dimension changes.
//! - Never panics on bad numbers: a NaN/Inf state or derivative, a step size below the smallest
//!   usable step, too many steps in one segment, or invalid arguments return an [`OdeError`]
//!   carrying the simulated time. On error the state holds the last finite accepted state.
//!
//! Methods, tableau sources, the error norm, controller constants and the dense-output formula
//! are documented in `docs/ode.md` (Dormand & Prince 1980; Hairer, Nørsett & Wanner, *Solving
//! Ordinary Differential Equations I*, 2nd ed., Springer 1993, sections II.1, II.4-II.6).
//!
//! ```
//! use kairos::ode::{integrate_segment, DVector, Method, OdeSystem, Workspace};
//! /// Exponential decay dx/dt = -k x.
//! struct Decay { k_per_s: f64 }
//! impl OdeSystem for Decay {
//!     fn dim(&self) -> usize { 1 }
//!     fn rhs(&self, _t: f64, x: &DVector<f64>, dx: &mut DVector<f64>) { dx[0] = -self.k_per_s * x[0]; }
//! }
//! let sys = Decay { k_per_s: 2.0 };
//! let mut x = DVector::from_element(1, 1.0);
//! let mut ws = Workspace::new();
//! let mut at_half = 0.0;
//! let stats = integrate_segment(&sys, &Method::default(), &mut ws, 0.0, 1.0, &mut x, &[0.5],
//!     &mut |_t, xs| at_half = xs[0]).unwrap();
//! assert!((x[0] - (-2.0f64).exp()).abs() < 1e-8);
//! assert!((at_half - (-1.0f64).exp()).abs() < 1e-8);
//! assert!(stats.steps > 0);
//! ```

pub(crate) mod dopri5;
mod lu;
mod rk4;
mod rosenbrock;
pub mod segmented;

pub use nalgebra::{DMatrix, DVector};
pub use segmented::Segmented;

use crate::time::SimDuration;

/// A system of ordinary differential equations dx/dt = f(t, x; u), where the inputs `u` are
/// whatever the system holds now (they change only between segments).
pub trait OdeSystem {
    /// The state dimension.
    fn dim(&self) -> usize;
    /// dx/dt at time `t` (seconds) for state `x`; inputs are whatever the system holds now.
    /// `dx` has length [`dim`](OdeSystem::dim) and arrives filled with zeros.
    fn rhs(&self, t: f64, x: &DVector<f64>, dx: &mut DVector<f64>);
    /// The number `k` of leading states the right-hand side reads: the states `k..dim()` are
    /// quadratures (running integrals that [`rhs`](OdeSystem::rhs) never reads), so the
    /// columns `k..` of ∂f/∂x are zero. Implicit methods ([`Method::Rosenbrock`]) then
    /// difference only `k` columns and factorise a `k × k` matrix. The default, `dim()`, is
    /// always correct; a smaller value is a promise the implementation must keep.
    fn coupled_dim(&self) -> usize {
        self.dim()
    }
    /// An approximation of the leading [`coupled_dim`](OdeSystem::coupled_dim) columns of
    /// ∂f/∂x at (t, x), written into `jac` (`dim() × coupled_dim()`, arriving filled with
    /// zeros); `false` (the default) means "none: difference the right-hand side".
    ///
    /// Only W-methods use it ([`Method::Rosenbrock`]): their order does not depend on the
    /// matrix (Hairer & Wanner II, section IV.7), so any matrix gives a correct solution; a
    /// matrix closer to the true Jacobian gives better stability and fewer rejected steps. A
    /// cheap matrix that keeps the stiff part exact is the point of providing one.
    fn jacobian(&self, _t: f64, _x: &DVector<f64>, _jac: &mut DMatrix<f64>) -> bool {
        false
    }
}

/// Default relative tolerance of [`Method::Dopri5`]. **Assumption**: tight enough that the
/// integration error stays far below the modelling error of the plants we simulate.
pub const DEFAULT_RTOL: f64 = 1e-8;
/// Default absolute tolerance of [`Method::Dopri5`]. **Assumption**: states are O(1) in SI units
/// (radians, metres, rad/s), so 1e-10 is negligible against every state.
pub const DEFAULT_ATOL: f64 = 1e-10;
/// Default bound on the number of step attempts (accepted + rejected) in one segment.
/// **Assumption**: bounds the wall time of a diverging run to seconds for small systems while
/// never binding on a sane one (a 20 s segment at 2 µs steps).
pub const DEFAULT_MAX_STEPS: u64 = 10_000_000;

/// The integration method, as written in a scenario file.
///
/// ```toml
/// method = "dopri5"      # rtol = 1e-8, atol = 1e-10 unless given
/// rtol = 1e-9
/// h_max = "5 ms"
/// ```
/// or `method = "rk4"` with `step = "1 ms"`.
#[derive(Clone, Debug, serde::Deserialize, serde::Serialize, PartialEq, schemars::JsonSchema)]
#[serde(deny_unknown_fields, tag = "method", rename_all = "snake_case")]
pub enum Method {
    /// Classical fourth-order Runge-Kutta (Hairer, Nørsett & Wanner I, Table II.1.2, "the"
    /// Runge-Kutta method), with steps of at most `step`: each segment of length L is cut into
    /// `ceil(L / step)` equal steps. Samples between steps use cubic Hermite interpolation.
    Rk4 {
        /// The largest step.
        step: SimDuration,
    },
    /// Dormand-Prince 5(4) with FSAL, the Hairer-Wanner PI step-size controller and the
    /// 4th-order continuous extension (dense output).
    Dopri5 {
        /// Relative tolerance (dimensionless).
        #[serde(default = "default_rtol")]
        rtol: f64,
        /// Absolute tolerance (in the units of each state component); must be positive.
        #[serde(default = "default_atol")]
        atol: f64,
        /// The largest step (unbounded if absent).
        #[serde(default)]
        h_max: Option<SimDuration>,
        /// The first step of the first segment (chosen by Hairer's starting-step algorithm,
        /// section II.4, if absent). Later segments start from the carried step-size hint.
        #[serde(default)]
        h_init: Option<SimDuration>,
    },
    /// ROS34PW2 (Rang & Angermann 2005): an L-stable, stiffly accurate Rosenbrock-W method of
    /// order 3 with an embedded order-2 error estimate, for stiff systems. One finite-difference
    /// Jacobian per segment (re-evaluated after a rejected step), an LU factorisation per step
    /// size, cubic Hermite dense output (order 3). Same parameters and defaults as `Dopri5`.
    ///
    /// ```toml
    /// method = "rosenbrock"
    /// rtol = 1e-6
    /// atol = 1e-8
    /// ```
    Rosenbrock {
        /// Relative tolerance (dimensionless).
        #[serde(default = "default_rtol")]
        rtol: f64,
        /// Absolute tolerance (in the units of each state component); must be positive.
        #[serde(default = "default_atol")]
        atol: f64,
        /// The largest step (unbounded if absent).
        #[serde(default)]
        h_max: Option<SimDuration>,
        /// The first step of the first segment (0.01 ‖x‖/‖f‖ in the scaled norm if absent).
        /// Later segments start from the carried step-size hint.
        #[serde(default)]
        h_init: Option<SimDuration>,
    },
}

fn default_rtol() -> f64 {
    DEFAULT_RTOL
}
fn default_atol() -> f64 {
    DEFAULT_ATOL
}

impl Default for Method {
    /// `Dopri5 { rtol: 1e-8, atol: 1e-10, h_max: None, h_init: None }` (our **assumption**; see
    /// [`DEFAULT_RTOL`], [`DEFAULT_ATOL`]).
    fn default() -> Self {
        Method::Dopri5 {
            rtol: DEFAULT_RTOL,
            atol: DEFAULT_ATOL,
            h_max: None,
            h_init: None,
        }
    }
}

impl Method {
    /// Checks the parameters: a positive RK4 step; a finite non-negative `rtol` and a finite
    /// positive `atol`; positive `h_max` and `h_init` when given. [`integrate_segment`] calls this too.
    pub fn validate(&self) -> Result<(), OdeError> {
        let bad = |reason| Err(OdeError::InvalidMethod { reason });
        match self {
            Method::Rk4 { step } => {
                if step.is_zero() {
                    return bad("the RK4 step is zero");
                }
            }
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
                if !(rtol.is_finite() && *rtol >= 0.0) {
                    return bad("rtol must be finite and non-negative");
                }
                // A zero atol would make the error norm 0/0 at a zero state component.
                if !(atol.is_finite() && *atol > 0.0) {
                    return bad("atol must be finite and positive");
                }
                if h_max.is_some_and(SimDuration::is_zero) {
                    return bad("h_max is zero");
                }
                if h_init.is_some_and(SimDuration::is_zero) {
                    return bad("h_init is zero");
                }
            }
        }
        Ok(())
    }
}

/// Why an integration stopped. Every variant is fatal for the segment: the state is left at the
/// last finite accepted state (at `t_s` for the numerical variants) and the run cannot continue
/// from the requested end time.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OdeError {
    /// The state or its derivative became NaN or infinite.
    #[error(
        "the ODE state or its derivative became NaN or infinite at t = {t_s} s: the plant \
         diverged or its model returned NaN; integration stopped at the last finite state and \
         this run cannot continue \
         (try a smaller `simulation.integrator.h_max`, or `method = \"rosenbrock\"` for a stiff system)"
    )]
    NonFinite {
        /// The last time (seconds) at which the state was finite.
        t_s: f64,
    },
    /// The error controller asked for a step below the smallest usable step.
    #[error(
        "the step size fell to {h_s:e} s at t = {t_s} s, below the smallest usable step: the \
         solution is probably escaping to infinity or the system is too stiff for an explicit \
         method; integration stopped and this run cannot continue \
         (try a smaller `simulation.integrator.h_max`, or `method = \"rosenbrock\"` for a stiff system)"
    )]
    StepSizeUnderflow {
        /// Time (seconds) of the last accepted state.
        t_s: f64,
        /// The step (seconds) the controller asked for.
        h_s: f64,
    },
    /// More step attempts in one segment than [`Workspace::max_steps`].
    #[error(
        "too many integration steps in one segment (stopped at t = {t_s} s): the system is too \
         stiff or the tolerances too tight, or the plant diverges; this run cannot continue \
         (loosen `simulation.integrator.rtol` / `atol`; `method = \"rosenbrock\"` takes far \
         fewer steps on a stiff system)"
    )]
    TooManySteps {
        /// Time (seconds) of the last accepted state.
        t_s: f64,
    },
    /// The segment arguments were inconsistent (end before start, non-finite times, samples out
    /// of order or outside (t0, t1], state of the wrong dimension). Nothing was integrated.
    #[error("invalid ODE segment at t = {t_s} s: {reason}; nothing was integrated")]
    InvalidSegment {
        /// The segment start (seconds).
        t_s: f64,
        /// What was wrong.
        reason: &'static str,
    },
    /// The method parameters were invalid (see [`Method::validate`]). Nothing was integrated.
    #[error("invalid ODE method: {reason}; nothing was integrated")]
    InvalidMethod {
        /// What was wrong.
        reason: &'static str,
    },
}

/// Work counters of one segment (or, in [`Segmented::stats`], of all segments so far).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SegmentStats {
    /// Accepted steps.
    pub steps: u64,
    /// Rejected steps (error estimate above tolerance, or non-finite trial values).
    pub rejected: u64,
    /// Evaluations of [`OdeSystem::rhs`].
    pub rhs_evals: u64,
    /// Jacobian evaluations of the implicit method (supplied by [`OdeSystem::jacobian`] or by
    /// differences; zero for explicit methods).
    pub jacobians: u64,
}

impl std::ops::AddAssign for SegmentStats {
    fn add_assign(&mut self, o: SegmentStats) {
        self.steps += o.steps;
        self.rejected += o.rejected;
        self.rhs_evals += o.rhs_evals;
        self.jacobians += o.jacobians;
    }
}

/// Scratch vectors and the carried step-size state of one integrated system.
///
/// Reuse one workspace per system: its vectors are allocated when the dimension first changes
/// and never again. It also carries, from one segment to the next, the Dormand-Prince step-size
/// hint (see [`Workspace::step_hint_s`]) and the PI controller's previous error.
#[derive(Clone, Debug)]
pub struct Workspace {
    /// Upper bound on step attempts per segment (default [`DEFAULT_MAX_STEPS`]); exceeding it
    /// returns [`OdeError::TooManySteps`]. For RK4 the bound is checked before the segment starts.
    pub max_steps: u64,
    /// Absolute floor (seconds) of the smallest usable Dormand-Prince step (default 0). The
    /// effective floor is `max(h_min_s, 10 ε max(|t|, 1 s))`, ε = f64::EPSILON: below it,
    /// `t + h` no longer moves `t` reliably (Hairer's `dopri5.f` uses `10 ε |t|`).
    pub h_min_s: f64,
    /// Stage derivatives k1..k7 (k7 = f at the step end, reused as the next k1: FSAL).
    pub(crate) k: [DVector<f64>; 7],
    /// The candidate state at the step end.
    pub(crate) y_new: DVector<f64>,
    /// Stage arguments; also the dense-output buffer handed to the observer.
    pub(crate) y_stage: DVector<f64>,
    /// Step size (seconds) to start the next Dormand-Prince segment with.
    pub(crate) h_hint_s: Option<f64>,
    /// The PI controller's previous accepted error (`facold` in `dopri5.f`).
    pub(crate) err_old: f64,
    /// Jacobian and factorised iteration matrix of [`Method::Rosenbrock`].
    pub(crate) ros: rosenbrock::RosWork,
    /// Set by [`Segmented`] only, for the next segment: the system's inputs are those of the
    /// last successful segment. Cleared by every [`integrate_segment`] call, so a direct
    /// caller (who may change the system between calls) never relies on it.
    pub(crate) inputs_unchanged: bool,
    /// After a successful Rosenbrock segment: its end time and the coupled part of the end
    /// state, at which `k[0]` holds the right-hand side (see `rosenbrock::integrate`).
    pub(crate) f_end: Option<(f64, Vec<f64>)>,
}

impl Default for Workspace {
    fn default() -> Self {
        Workspace::new()
    }
}

impl Workspace {
    /// An empty workspace (vectors are sized at the first segment).
    pub fn new() -> Self {
        let z = || DVector::zeros(0);
        Workspace {
            max_steps: DEFAULT_MAX_STEPS,
            h_min_s: 0.0,
            k: [z(), z(), z(), z(), z(), z(), z()],
            y_new: z(),
            y_stage: z(),
            h_hint_s: None,
            err_old: dopri5::ERR_OLD_INIT,
            ros: rosenbrock::RosWork::new(),
            inputs_unchanged: false,
            f_end: None,
        }
    }

    /// The step size (seconds) the next Dormand-Prince segment will start with (before the caps
    /// by `h_max` and the segment length), or `None` before the first segment.
    ///
    /// After each segment this is the larger of the controller's proposal after the last
    /// accepted step and the step it had planned before that step was shortened to land on the
    /// segment end. Starting the next segment from it (instead of from the starting-step
    /// algorithm) costs nothing and, since inputs are held constant, is usually accepted.
    pub fn step_hint_s(&self) -> Option<f64> {
        self.h_hint_s
    }

    /// Forgets the step-size hint, the controller memory and the Rosenbrock Jacobian (e.g.
    /// after a large state jump); the next segment picks its first step as if it were the
    /// first, and a Rosenbrock segment re-evaluates its Jacobian.
    pub fn reset_hint(&mut self) {
        self.h_hint_s = None;
        self.err_old = dopri5::ERR_OLD_INIT;
        self.ros.invalidate();
        self.f_end = None;
    }

    fn ensure_dim(&mut self, n: usize) {
        if self.y_new.len() != n {
            for k in &mut self.k {
                *k = DVector::zeros(n);
            }
            self.y_new = DVector::zeros(n);
            self.y_stage = DVector::zeros(n);
            self.f_end = None;
        }
    }
}

/// Whether `a` and `b` hold the same f64 bit patterns (stricter than `==`: -0 differs from 0,
/// a NaN equals itself).
pub(crate) fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(u, v)| u.to_bits() == v.to_bits())
}

/// Integrates one segment [t0, t1] (seconds) in place, with inputs held constant.
///
/// `samples` are strictly increasing times in (t0, t1] at which `observer(t, &x_t)` is called:
/// through the 4th-order continuous extension for Dopri5, through cubic Hermite interpolation
/// between RK4 steps (4th order too, and one extra `rhs` evaluation per step that contains a
/// sample strictly inside it), through cubic Hermite interpolation between Rosenbrock steps
/// (3rd order, no extra `rhs` call). A sample at a step end, in particular at t1, receives the step's
/// state itself. Samples never cut steps, so the trajectory does not depend on them.
///
/// Returns the work done. Keeps a step-size hint in `ws` for the next segment. `t0 == t1` is a
/// no-op (`samples` must then be empty). On error, `x` holds the last finite accepted state.
#[allow(clippy::too_many_arguments)] // one call per segment, no builder
pub fn integrate_segment<S: OdeSystem>(
    sys: &S,
    method: &Method,
    ws: &mut Workspace,
    t0: f64,
    t1: f64,
    x: &mut DVector<f64>,
    samples: &[f64],
    observer: &mut dyn FnMut(f64, &DVector<f64>),
) -> Result<SegmentStats, OdeError> {
    // Only the call that `Segmented` prepared may rely on unchanged inputs (and only Rosenbrock
    // segments set `f_end`; a `Segmented` keeps its method).
    let inputs_unchanged = std::mem::take(&mut ws.inputs_unchanged);
    if !inputs_unchanged {
        ws.f_end = None;
    }
    method.validate()?;
    let invalid = |reason| Err(OdeError::InvalidSegment { t_s: t0, reason });
    if !(t0.is_finite() && t1.is_finite()) {
        return invalid("t0 or t1 is not finite");
    }
    if t1 < t0 {
        return invalid("the segment ends before it starts");
    }
    if x.len() != sys.dim() {
        return invalid("the state length differs from OdeSystem::dim()");
    }
    let mut prev = t0;
    for &s in samples {
        if !(s > prev && s <= t1) {
            return invalid("sample times must be strictly increasing and in (t0, t1]");
        }
        prev = s;
    }
    if t1 == t0 {
        return Ok(SegmentStats::default());
    }
    if !all_finite(x) {
        return Err(OdeError::NonFinite { t_s: t0 });
    }
    if x.is_empty() {
        for &s in samples {
            observer(s, x);
        }
        return Ok(SegmentStats::default());
    }
    ws.ensure_dim(x.len());
    match method {
        Method::Rk4 { step } => {
            rk4::integrate(sys, step.as_secs_f64(), ws, t0, t1, x, samples, observer)
        }
        Method::Dopri5 {
            rtol,
            atol,
            h_max,
            h_init,
        } => {
            let p = StepParams::new(*rtol, *atol, *h_max, *h_init);
            dopri5::integrate(sys, &p, ws, t0, t1, x, samples, observer)
        }
        Method::Rosenbrock {
            rtol,
            atol,
            h_max,
            h_init,
        } => {
            let p = StepParams::new(*rtol, *atol, *h_max, *h_init);
            rosenbrock::integrate(sys, &p, ws, t0, t1, x, samples, observer)
        }
    }
}

/// Step-size control parameters of the adaptive methods, in seconds.
pub(crate) struct StepParams {
    pub rtol: f64,
    pub atol: f64,
    pub h_max_s: f64,
    pub h_init_s: Option<f64>,
}

impl StepParams {
    fn new(rtol: f64, atol: f64, h_max: Option<SimDuration>, h_init: Option<SimDuration>) -> Self {
        StepParams {
            rtol,
            atol,
            h_max_s: h_max.map_or(f64::INFINITY, |d| d.as_secs_f64()),
            h_init_s: h_init.map(|d| d.as_secs_f64()),
        }
    }
}

/// `true` if no component is NaN or infinite.
pub(crate) fn all_finite(v: &DVector<f64>) -> bool {
    // On the contiguous slice: nalgebra's generic (strided) iterator costs several times more.
    v.as_slice().iter().all(|c| c.is_finite())
}

/// Evaluates `sys.rhs` into a zeroed `dx` and counts it.
#[inline]
pub(crate) fn eval<S: OdeSystem>(
    sys: &S,
    t: f64,
    x: &DVector<f64>,
    dx: &mut DVector<f64>,
    stats: &mut SegmentStats,
) {
    dx.as_mut_slice().fill(0.0);
    sys.rhs(t, x, dx);
    stats.rhs_evals += 1;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Deserialize)]
    struct Wrap {
        ode: Method,
    }

    #[test]
    fn method_parses_from_toml_with_defaults() {
        let w: Wrap = toml::from_str("[ode]\nmethod = \"dopri5\"\n").unwrap();
        assert_eq!(w.ode, Method::default());
        let w: Wrap =
            toml::from_str("[ode]\nmethod = \"dopri5\"\nrtol = 1e-6\nh_max = \"5 ms\"\n").unwrap();
        assert_eq!(
            w.ode,
            Method::Dopri5 {
                rtol: 1e-6,
                atol: DEFAULT_ATOL,
                h_max: Some(SimDuration::from_millis(5)),
                h_init: None
            }
        );
        let w: Wrap = toml::from_str("[ode]\nmethod = \"rosenbrock\"\natol = 1e-8\n").unwrap();
        assert_eq!(
            w.ode,
            Method::Rosenbrock {
                rtol: DEFAULT_RTOL,
                atol: 1e-8,
                h_max: None,
                h_init: None
            }
        );
        let w: Wrap = toml::from_str("[ode]\nmethod = \"rk4\"\nstep = \"1 ms\"\n").unwrap();
        assert_eq!(
            w.ode,
            Method::Rk4 {
                step: SimDuration::from_millis(1)
            }
        );
    }

    #[test]
    fn method_rejects_unknown_fields_and_methods() {
        assert!(
            toml::from_str::<Wrap>("[ode]\nmethod = \"rk4\"\nstep = \"1 ms\"\nrtol = 1\n").is_err()
        );
        assert!(toml::from_str::<Wrap>("[ode]\nmethod = \"euler\"\n").is_err());
        assert!(toml::from_str::<Wrap>("[ode]\nmethod = \"rk4\"\n").is_err());
    }

    #[test]
    fn validate_rejects_degenerate_parameters() {
        let rk = Method::Rk4 {
            step: SimDuration::ZERO,
        };
        assert!(matches!(rk.validate(), Err(OdeError::InvalidMethod { .. })));
        for (rtol, atol) in [
            (0.0, 0.0),
            (-1.0, 1e-9),
            (f64::NAN, 1e-9),
            (1e-6, f64::INFINITY),
        ] {
            let m = Method::Dopri5 {
                rtol,
                atol,
                h_max: None,
                h_init: None,
            };
            assert!(m.validate().is_err(), "{rtol} {atol}");
            let m = Method::Rosenbrock {
                rtol,
                atol,
                h_max: None,
                h_init: None,
            };
            assert!(m.validate().is_err(), "{rtol} {atol}");
        }
        assert!(Method::default().validate().is_ok());
    }
}
