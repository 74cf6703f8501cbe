//! Sampling policies: the self-triggered policy `Gamma_d` (11)-(16) and the fixed sampling
//! period (FSP) baseline of Section V-B.
//!
//! ## `Gamma_d` (Section III-A)
//! At a sampling instant `t_i` the policy knows `e(t_i)` and `s(t_i)` and predicts the error with
//! the model (9)-(10), `e' = -Lambda e + s(t_i)` (s held), in closed form per joint
//! (`Lambda` diagonal):
//!
//! ```text
//! e_j(t_i + tau) = e_j(t_i) exp(-lambda_j tau) + s_j(t_i) (1 - exp(-lambda_j tau)) / lambda_j
//! ```
//!
//! on the grid `tau = c Delta`, `c = 0..N_max`, and evaluates the triggering function (13)/(14)
//!
//! ```text
//! h_d(c) = V(e(t_i + c Delta)) - V(e(t_i)) exp(-rho c Delta),   V(e) = e^T P e   (11)-(14)
//! ```
//!
//! Then `n_i` is the largest `n <= N_max` with `h_d(c) <= 0` for every `c = 0..n` (16) and
//! `T_i = max(T_min, n_i Delta)` (15). Since `h_d(0) = 0`, `n_i >= 0` always exists.
//! `N_max = T_max / Delta`; `T_min` and `T_max` must be whole multiples of `Delta`, so every
//! interval is exactly `n Delta` on the integer-nanosecond grid and lies in `[T_min, T_max]`.
//!
//! **Reading:** the paper writes `Gamma_d(e(t_i))`, but the prediction (9)-(10) needs `s(t_i)`
//! too; both are inputs here.
//!
//! ## The comparison `h <= 0` and its dead-band
//! Read literally, `h_d(c) <= 0` compares two nearly equal numbers once `e` and `s` have decayed
//! to the integrator's error floor: the decision is then made by rounding noise (typically
//! `T_min` forever, and an update count that depends on the integrator). [`Comparison::DeadBand`]
//! (the default) accepts `h_d(c) <= abs + rel * V(e(t_i))`; [`Comparison::Literal`] keeps the
//! paper's rule. Two exact cases, worth knowing:
//! - `e(t_i) = 0` and `s(t_i) = 0`: `h_d(c) = 0` for every `c`, so `T_i = T_max` (any rule).
//! - `e(t_i) = 0` exactly and `s(t_i) != 0` (the paper's start: at rest, on the trajectory's
//!   initial position, with `y_d'(0) != 0`): `V(e(t_i)) = 0`, `h_d(1) = V(e(Delta)) > 0`, so the
//!   literal rule gives `n_i = 0`, `T_i = T_min`; the dead-band gives the same unless
//!   `V(e(Delta)) <= abs`, i.e. unless `|s| Delta` is below the noise floor.
//!
//! ## The decay rate `rho`
//! `rho_0` is the decay rate of `V` along `e' = -Lambda e`:
//! `V' = -e^T (Lambda^T P + P Lambda) e <= -rho_0 V` with
//! `rho_0 = lambda_min(P^{-1/2} (Lambda^T P + P Lambda) P^{-1/2})` (the generalised eigenvalue
//! of the pair; Slotine & Li, ref. 21 of the paper). For `P = p I` it is `2 min(lambda_j)`. The paper requires
//! `0 < rho < rho_0` (13) but gives no value; the default is `rho = rho_0 / 2` (see
//! `docs/pbasc.md` for how the update count depends on it).
//!
//! ```
//! use kairos::control::trigger::{GammaD, GammaDParams, SamplingPolicy};
//! use kairos::time::SimDuration;
//! use nalgebra::{DMatrix, DVector};
//! let params: GammaDParams = toml::from_str(
//!     "t_min = \"10 ms\"\nt_max = \"100 ms\"\ndelta = \"1 ms\"\n").unwrap();
//! let g = GammaD::new(DMatrix::identity(1, 1) * 0.5, DVector::from_element(1, 10.0), params).unwrap();
//! assert!((g.rho_0() - 20.0).abs() < 1e-12);
//! // At rest on a moving trajectory: T_min. Everything zero: T_max.
//! let z = DVector::zeros(1);
//! assert_eq!(g.next_interval(&z, &DVector::from_element(1, -0.6)), SimDuration::from_millis(10));
//! assert_eq!(g.next_interval(&z, &z), SimDuration::from_millis(100));
//! ```

use super::{ControlError, check_positive};
use crate::time::SimDuration;
use nalgebra::{DMatrix, DVector};
use serde::Deserialize;

/// A policy that chooses the next sampling interval `T_i` at a sampling instant `t_i`.
pub trait SamplingPolicy {
    /// `T_i = t_{i+1} - t_i` from the tracking error `e(t_i)` and sliding variable `s(t_i)`.
    fn next_interval(&self, e: &DVector<f64>, s: &DVector<f64>) -> SimDuration;
}

/// The fixed sampling period baseline (FSP, Section V-B: the paper uses `T_min`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fsp {
    period: SimDuration,
}

impl Fsp {
    /// A fixed, non-zero period.
    pub fn new(period: SimDuration) -> Result<Self, ControlError> {
        if period.is_zero() {
            return Err(ControlError::Invalid("FSP period must be non-zero".into()));
        }
        Ok(Fsp { period })
    }
    /// The period.
    pub fn period(&self) -> SimDuration {
        self.period
    }
}

impl SamplingPolicy for Fsp {
    fn next_interval(&self, _e: &DVector<f64>, _s: &DVector<f64>) -> SimDuration {
        self.period
    }
}

/// The decay rate `rho` of the performance specification (12).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum RhoSpec {
    /// `rho` in 1/s; must satisfy `0 < rho < rho_0`.
    AbsolutePerS(f64),
    /// `rho = fraction * rho_0`, `0 < fraction < 1`.
    FractionOfRho0(f64),
}

impl Default for RhoSpec {
    /// `rho = rho_0 / 2`: the middle of the admissible range `(0, rho_0)` of (13).
    fn default() -> Self {
        RhoSpec::FractionOfRho0(0.5)
    }
}

/// How `h_d(c) <= 0` of (16) is decided.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Comparison {
    /// The paper's rule, `h_d(c) <= 0`.
    Literal,
    /// `h_d(c) <= abs + rel * V(e(t_i))`. `abs` is in the units of `V` (`P` times rad^2).
    DeadBand {
        /// Absolute tolerance.
        abs: f64,
        /// Tolerance relative to `V(e(t_i))`.
        rel: f64,
    },
}

impl Default for Comparison {
    /// `abs = 1e-12`, `rel = 1e-9`: with `P = 0.5 I`, `abs` is `V` of an error of about
    /// `1.4e-6 rad`, below any tracking error of interest and above the error floor of an ODE
    /// integration at tolerances around `1e-9`; `rel` covers the rounding of (13) itself.
    fn default() -> Self {
        Comparison::DeadBand {
            abs: 1e-12,
            rel: 1e-9,
        }
    }
}

/// The tunable parameters of `Gamma_d` (Section V-B gives `T_min = 0.01 s`, `T_max = 0.1 s`,
/// `Delta = 0.001 s`; `P` and `Lambda` are passed to [`GammaD::new`] as matrices).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct GammaDParams {
    /// Minimum interval `T_min` (15); a non-zero multiple of `delta`.
    pub t_min: SimDuration,
    /// Maximum interval `T_max`, `N_max = T_max / Delta` (16); a multiple of `delta`.
    pub t_max: SimDuration,
    /// Prediction step `Delta` (14).
    pub delta: SimDuration,
    /// Decay rate of (12); default `rho_0 / 2`.
    #[serde(default)]
    pub rho: RhoSpec,
    /// Decision rule for `h_d <= 0`; default dead-band `abs = 1e-12`, `rel = 1e-9`.
    #[serde(default)]
    pub comparison: Comparison,
}

/// What `Gamma_d` decided at one sampling instant, with the evidence.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// `n_i` of (16).
    pub n_i: u64,
    /// `T_i = max(T_min, n_i Delta)` (15).
    pub interval: SimDuration,
    /// `h_d(c)` for `c = 0, 1, ...` up to the first violation (`c = n_i + 1`) or `N_max`.
    pub h_values: Vec<f64>,
    /// `V(e(t_i))`.
    pub v0: f64,
    /// The threshold `h_d(c)` was compared against (0 for the literal rule).
    pub threshold: f64,
}

/// The self-triggered sampling policy `Gamma_d` (11)-(16).
#[derive(Debug, Clone)]
pub struct GammaD {
    p: DMatrix<f64>,
    p_diagonal: bool,
    lambda: DVector<f64>,
    rho_0: f64,
    rho: f64,
    delta: SimDuration,
    n_min: u64,
    n_max: u64,
    comparison: Comparison,
}

/// `rho_0 = lambda_min(P^{-1/2} (Lambda P + P Lambda) P^{-1/2})` for `Lambda = diag(lambda)`:
/// the largest `r` with `V' <= -r V` along `e' = -Lambda e`, `V = e^T P e`. `P` must be
/// symmetric positive definite.
pub fn decay_rate(p: &DMatrix<f64>, lambda: &DVector<f64>) -> Result<f64, ControlError> {
    let n = lambda.len();
    if p.nrows() != n || p.ncols() != n {
        return Err(ControlError::Dimension {
            what: "P",
            got: p.nrows(),
            expected: n,
        });
    }
    let scale = p.amax().max(f64::MIN_POSITIVE);
    if (p - p.transpose()).amax() > 1e-12 * scale {
        return Err(ControlError::Invalid("P must be symmetric".into()));
    }
    let eig = p.clone().symmetric_eigen();
    if eig.eigenvalues.iter().any(|&l| !(l > 0.0 && l.is_finite())) {
        return Err(ControlError::Invalid("P must be positive definite".into()));
    }
    let inv_sqrt = DMatrix::from_diagonal(&eig.eigenvalues.map(|l| 1.0 / l.sqrt()));
    let p_inv_half = &eig.eigenvectors * inv_sqrt * eig.eigenvectors.transpose();
    let lam = DMatrix::from_diagonal(lambda);
    let a = &lam * p + p * &lam;
    let mut s = &p_inv_half * a * &p_inv_half;
    s = (&s + s.transpose()) * 0.5;
    Ok(s.symmetric_eigenvalues().min())
}

impl GammaD {
    /// Builds the policy for `V(e) = e^T P e` (11) and `Lambda = diag(lambda)` (9).
    pub fn new(
        p: DMatrix<f64>,
        lambda: DVector<f64>,
        params: GammaDParams,
    ) -> Result<Self, ControlError> {
        check_positive("Lambda", &lambda)?;
        let rho_0 = decay_rate(&p, &lambda)?;
        let rho = match params.rho {
            RhoSpec::AbsolutePerS(r) => r,
            RhoSpec::FractionOfRho0(f) => {
                if !(f > 0.0 && f < 1.0) {
                    return Err(ControlError::Invalid(format!(
                        "rho fraction must be in (0, 1), got {f}"
                    )));
                }
                f * rho_0
            }
        };
        if !(rho > 0.0 && rho < rho_0) {
            return Err(ControlError::Invalid(format!(
                "rho must satisfy 0 < rho < rho_0 = {} (13), got {rho}",
                // Six significant digits: the eigenvalue of an exact 20 is 19.999999999999996.
                format!("{rho_0:.5e}").parse::<f64>().unwrap_or(rho_0)
            )));
        }
        let d = params.delta.as_nanos();
        if d == 0 {
            return Err(ControlError::Invalid("Delta must be non-zero".into()));
        }
        let (tmin, tmax) = (params.t_min.as_nanos(), params.t_max.as_nanos());
        if tmin == 0 || tmin % d != 0 || tmax % d != 0 || tmin > tmax {
            return Err(ControlError::Invalid(format!(
                "need 0 < T_min <= T_max, both multiples of Delta (got T_min = {}, T_max = {}, Delta = {})",
                params.t_min, params.t_max, params.delta
            )));
        }
        if let Comparison::DeadBand { abs, rel } = params.comparison
            && !(abs >= 0.0 && rel >= 0.0 && abs.is_finite() && rel.is_finite())
        {
            return Err(ControlError::Invalid(
                "dead-band tolerances must be finite and >= 0".into(),
            ));
        }
        let n = lambda.len();
        let p_diagonal = (0..n).all(|i| (0..n).all(|j| i == j || p[(i, j)] == 0.0));
        Ok(GammaD {
            p,
            p_diagonal,
            lambda,
            rho_0,
            rho,
            delta: params.delta,
            n_min: tmin / d,
            n_max: tmax / d,
            comparison: params.comparison,
        })
    }

    /// `rho_0` (see [`decay_rate`]).
    pub fn rho_0(&self) -> f64 {
        self.rho_0
    }
    /// The `rho` in use (1/s).
    pub fn rho(&self) -> f64 {
        self.rho
    }
    /// `N_max = T_max / Delta`.
    pub fn n_max(&self) -> u64 {
        self.n_max
    }
    /// `N_min = T_min / Delta`.
    pub fn n_min(&self) -> u64 {
        self.n_min
    }
    /// `Delta`.
    pub fn delta(&self) -> SimDuration {
        self.delta
    }

    /// `V(e) = e^T P e` (11).
    pub fn storage(&self, e: &[f64]) -> f64 {
        let n = e.len();
        if self.p_diagonal {
            (0..n).map(|j| self.p[(j, j)] * e[j] * e[j]).sum()
        } else {
            let mut v = 0.0;
            for i in 0..n {
                for j in 0..n {
                    v += e[i] * self.p[(i, j)] * e[j];
                }
            }
            v
        }
    }

    /// The full decision with the `h_d(c)` values (for tests and traces).
    pub fn evaluate(&self, e: &DVector<f64>, s: &DVector<f64>) -> Decision {
        let mut h = Vec::with_capacity(self.n_max as usize + 2);
        let (n_i, v0, threshold) = self.decide(e, s, Some(&mut h));
        Decision {
            n_i,
            interval: self.interval_for(n_i),
            h_values: h,
            v0,
            threshold,
        }
    }

    fn interval_for(&self, n_i: u64) -> SimDuration {
        self.delta * n_i.max(self.n_min)
    }

    fn decide(
        &self,
        e: &DVector<f64>,
        s: &DVector<f64>,
        mut record: Option<&mut Vec<f64>>,
    ) -> (u64, f64, f64) {
        debug_assert!(e.len() == self.lambda.len() && s.len() == self.lambda.len());
        let n = e.len();
        let v0 = self.storage(e.as_slice());
        let threshold = match self.comparison {
            Comparison::Literal => 0.0,
            Comparison::DeadBand { abs, rel } => abs + rel * v0,
        };
        let mut pred = vec![0.0; n];
        let delta_ns = self.delta.as_nanos();
        for c in 0..=self.n_max {
            // tau from the integer grid: no accumulated float time.
            let tau = SimDuration::from_nanos(c * delta_ns).as_secs_f64();
            // Joints usually share one Λ_j: the two exponentials are evaluated once per
            // distinct value in a run of equal ones (the same numbers, fewer libm calls).
            let (mut l_prev, mut x, mut g) = (f64::NAN, 0.0, 0.0);
            for j in 0..n {
                let l = self.lambda[j];
                if l.to_bits() != l_prev.to_bits() {
                    x = (-l * tau).exp();
                    // (1 - exp(-l tau)) / l, accurate for small l tau.
                    g = -(-l * tau).exp_m1() / l;
                    l_prev = l;
                }
                pred[j] = e[j] * x + s[j] * g;
            }
            let h = self.storage(&pred) - v0 * (-self.rho * tau).exp();
            if let Some(r) = record.as_deref_mut() {
                r.push(h);
            }
            if h > threshold || h.is_nan() {
                // c >= 1 here: h_d(0) = 0 <= threshold (NaN input gives T_min).
                return (c.saturating_sub(1), v0, threshold);
            }
        }
        (self.n_max, v0, threshold)
    }
}

impl SamplingPolicy for GammaD {
    fn next_interval(&self, e: &DVector<f64>, s: &DVector<f64>) -> SimDuration {
        let (n_i, _, _) = self.decide(e, s, None);
        self.interval_for(n_i)
    }
}
