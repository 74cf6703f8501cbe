//! ROS34PW2: an L-stable, stiffly accurate, linearly implicit Rosenbrock-W method of order 3
//! with 4 stages and an embedded order-2 error estimate.
//!
//! Sources: J. Rang and L. Angermann, "New Rosenbrock W-methods of order 3 for partial
//! differential algebraic equations of index 1", BIT Numer. Math. 45 (2005) 761-787, Table
//! "ROS34PW2" (the coefficients); Hairer & Wanner, *Solving ODEs II*, 2nd ed. 1996, section IV.7
//! (Rosenbrock and W-methods: the order conditions of Table 7.1, the transformed formulation
//! (7.25)-(7.26) that avoids matrix-vector products with J, the non-autonomous term γ_i h² f_t,
//! and the step-size controller of `rodas.f`). See `docs/ode.md`.
//!
//! Being a W-method, the order does not depend on the exactness of the Jacobian J, so a
//! finite-difference Jacobian is reused across steps and across segments (inputs held by the
//! system change at events, but J only has to be close enough for stability): it is
//! re-evaluated after a rejection, after 10 accepted steps, when the controller halves the step,
//! and at the first segment (or after [`Workspace::reset_hint`](super::Workspace::reset_hint)).
//! Only the [`OdeSystem::coupled_dim`] leading columns are differenced; the quadrature columns
//! are zero, so I/(hγ) − J is block lower triangular and only its leading k × k block is
//! factorised. Dense output is cubic Hermite interpolation (order 3) through both step ends and their
//! derivatives. The unit tests check the order conditions (Rosenbrock order 3, W order 3,
//! embedded order 2), L-stability and the transformed coefficients.

// The coefficients are written with the digits published in [RA05], verbatim.
#![allow(clippy::excessive_precision)]

use super::lu::DenseLu;
use super::{
    OdeError, OdeSystem, SegmentStats, StepParams, Workspace, all_finite, eval, same_bits,
};
use nalgebra::{DMatrix, DVector};

/// Number of stages.
pub(crate) const S: usize = 4;
/// The diagonal coefficient γ (Rang & Angermann 2005).
pub(crate) const GAMMA: f64 = 0.435_866_521_508_459_0;
/// α_ij (strictly lower triangular): stage arguments Y_i = x + Σ_j α_ij k_j.
pub(crate) const ALPHA: [[f64; S]; S] = [
    [0.0, 0.0, 0.0, 0.0],
    [0.871_733_043_016_918_01, 0.0, 0.0, 0.0],
    [
        0.844_570_600_153_694_23,
        -0.112_990_642_364_841_85,
        0.0,
        0.0,
    ],
    [0.0, 0.0, 1.0, 0.0],
];
/// γ_ij below the diagonal (the diagonal is [`GAMMA`]).
pub(crate) const GAMMA_LOW: [[f64; S]; S] = [
    [0.0, 0.0, 0.0, 0.0],
    [-0.871_733_043_016_918_01, 0.0, 0.0, 0.0],
    [
        -0.903_380_570_130_440_82,
        0.054_180_672_388_095_326,
        0.0,
        0.0,
    ],
    [
        0.242_123_807_060_953_46,
        -1.223_250_583_904_514_7,
        0.545_260_255_335_102_14,
        0.0,
    ],
];
/// Weights of the order-3 solution (= row 4 of α + γ: stiffly accurate).
pub(crate) const B: [f64; S] = [
    0.242_123_807_060_953_46,
    -1.223_250_583_904_514_7,
    1.545_260_255_335_102_0,
    0.435_866_521_508_459_0,
];
/// Weights of the embedded order-2 solution.
pub(crate) const B_HAT: [f64; S] = [
    0.378_109_031_458_193_69,
    -0.096_042_292_212_423_178,
    0.5,
    0.217_933_260_754_229_5,
];

/// Safety factor (`safe` in rodas.f).
const SAFE: f64 = 0.9;
/// Smallest step ratio h_new/h (1/`fac1` in rodas.f).
const FAC_MIN: f64 = 0.2;
/// Largest step ratio h_new/h (1/`fac2` in rodas.f).
const FAC_MAX: f64 = 6.0;
/// The error estimate is O(h^3) (embedded order 2): exponent 1/3.
const EXPO: f64 = 1.0 / 3.0;
use super::dopri5::next_step;
/// J is re-evaluated after this many accepted steps with the same J (our **assumption**: keeps
/// a W-method's matrix close enough to the true Jacobian for stability on long segments while
/// costing dim + 1 rhs calls per 10 steps at most).
const JAC_MAX_AGE: u32 = 10;
/// J is re-evaluated after an accepted step whose successor is proposed below this fraction of
/// it (our **assumption**, like the rejection rule of `rodas.f`-style codes).
const JAC_SHRINK: f64 = 0.5;

/// The coefficients in the transformed variables u_i = Σ_{j≤i} γ_ij k_j (HW II (7.25)):
/// (I/(hγ) − J) u_i = f(t + α_i h, x + Σ_{j<i} a_ij u_j) + γ_i h f_t + Σ_{j<i} (c_ij/h) u_j,
/// x_new = x + Σ m_i u_i, error = Σ (m_i − m̂_i) u_i; with Γ = (γ_ij) (diagonal γ),
/// a = α Γ⁻¹, c = diag(1/γ) − Γ⁻¹, m = b Γ⁻¹, m̂ = b̂ Γ⁻¹, α_i = Σ_j α_ij, γ_i = Σ_{j≤i} γ_ij.
pub(crate) struct Coeffs {
    pub a: [[f64; S]; S],
    pub c: [[f64; S]; S],
    pub m: [f64; S],
    pub m_err: [f64; S],
    pub alpha_i: [f64; S],
    pub gamma_i: [f64; S],
}

/// Γ⁻¹ by forward substitution (Γ is lower triangular with diagonal γ).
fn gamma_inverse() -> [[f64; S]; S] {
    let g = |i: usize, j: usize| if i == j { GAMMA } else { GAMMA_LOW[i][j] };
    let mut inv = [[0.0; S]; S];
    for col in 0..S {
        for i in col..S {
            let mut s = if i == col { 1.0 } else { 0.0 };
            for (k, row) in inv.iter().enumerate().take(i).skip(col) {
                s -= g(i, k) * row[col];
            }
            inv[i][col] = s / g(i, i);
        }
    }
    inv
}

#[allow(clippy::needless_range_loop)] // index notation, as in the formulas
pub(crate) fn coeffs() -> Coeffs {
    let gi = gamma_inverse();
    let mut co = Coeffs {
        a: [[0.0; S]; S],
        c: [[0.0; S]; S],
        m: [0.0; S],
        m_err: [0.0; S],
        alpha_i: [0.0; S],
        gamma_i: [0.0; S],
    };
    for i in 0..S {
        for j in 0..i {
            co.a[i][j] = (0..S).map(|k| ALPHA[i][k] * gi[k][j]).sum();
            co.c[i][j] = -gi[i][j];
        }
        co.m[i] = (0..S).map(|k| B[k] * gi[k][i]).sum();
        co.m_err[i] = co.m[i] - (0..S).map(|k| B_HAT[k] * gi[k][i]).sum::<f64>();
        co.alpha_i[i] = ALPHA[i].iter().sum();
        co.gamma_i[i] = GAMMA + GAMMA_LOW[i].iter().sum::<f64>();
    }
    co
}

/// Rosenbrock-specific scratch: the Jacobian, f_t, and the factorised iteration matrix.
/// Kept across segments (see the module docs).
#[derive(Clone, Debug)]
pub(crate) struct RosWork {
    /// Columns `0..k` of ∂f/∂x by forward differences (n × k; the other columns are zero).
    jac: DMatrix<f64>,
    /// Where a system's own matrix ([`OdeSystem::jacobian`]) is written before it replaces
    /// `jac`, so that a refusal leaves `jac` as it was.
    jac_supplied: DMatrix<f64>,
    /// ∂f/∂t by a forward difference, at the same point as `jac`.
    f_t: DVector<f64>,
    /// The coupled dimension k the matrices were built for.
    k: usize,
    /// `true` once `jac` and `f_t` hold a usable (finite) evaluation for this dimension.
    valid: bool,
    /// Accepted steps since `jac` was evaluated.
    age: u32,
    /// Row-major copies of `jac`'s blocks, made once per evaluation: J₁₁ (k × k, rows
    /// `0..k`) for the factorisation and J₂₁ ((n − k) × k, the quadrature rows).
    j11: Vec<f64>,
    j21: Vec<f64>,
    /// LU of the leading block I/(hγ) − J₁₁ (k × k), valid for the step `lu_h` and `jac`
    /// when `lu_ok`.
    lu: DenseLu,
    lu_ok: bool,
    lu_h: f64,
    /// hγ for `lu_h`, and hγ·J₂₁ (row-major) for the quadrature rows of the solves.
    lu_hg: f64,
    hg_j21: Vec<f64>,
}

impl RosWork {
    pub(crate) fn new() -> Self {
        RosWork {
            jac: DMatrix::zeros(0, 0),
            jac_supplied: DMatrix::zeros(0, 0),
            f_t: DVector::zeros(0),
            k: 0,
            valid: false,
            age: 0,
            j11: Vec::new(),
            j21: Vec::new(),
            lu: DenseLu::default(),
            lu_ok: false,
            lu_h: f64::NAN,
            lu_hg: f64::NAN,
            hg_j21: Vec::new(),
        }
    }

    /// Forces a fresh Jacobian at the next segment.
    pub(crate) fn invalidate(&mut self) {
        self.valid = false;
        self.lu_ok = false;
    }

    /// Solves (I/(hγ) − J) u = r in place, `r` in `u`, with the factorisation of the current
    /// step (see [`factorise`]): u₁ = (I/(hγ) − J₁₁)⁻¹ r₁, then u₂ = hγ (r₂ + J₂₁ u₁) (the
    /// quadrature block is diagonal). u₂ is accumulated term by term, in the order of
    /// nalgebra's `gemv(hγ, J₂₁, u₁, hγ)`: hγ r₂,i + Σ_j (hγ J₂₁,ij) u₁,j.
    fn solve(&self, u: &mut [f64]) -> bool {
        if !self.lu_ok {
            return false;
        }
        self.lu.solve_bordered(u, self.lu_hg, &self.hg_j21);
        true
    }

    /// Copies `jac`'s blocks into `j11` and `j21` (row-major).
    fn split_jacobian(&mut self) {
        let (n, k) = self.jac.shape();
        self.j11.resize(k * k, 0.0);
        self.j21.resize((n - k) * k, 0.0);
        // `jac` is column-major: column j is the slice j·n..(j + 1)·n.
        for (j, col) in self.jac.as_slice().chunks_exact(n.max(1)).enumerate() {
            let (c1, c2) = col.split_at(k);
            for (i, &v) in c1.iter().enumerate() {
                self.j11[i * k + j] = v;
            }
            for (i, &v) in c2.iter().enumerate() {
                self.j21[i * k + j] = v;
            }
        }
    }
}

/// Forward-difference Jacobian (its `coupled_dim` leading columns) and time derivative at
/// (t, x), with f0 = f(t, x) in `ws.k[0]` (k + 1 rhs calls). Increments
/// δ_j = sqrt(ε) max(|x_j|, 1) and δ_t = sqrt(ε) max(|t|, 1) (the scaling of HW II's
/// `rodas.f`). A column (or f_t) whose difference quotient is not finite keeps its previous
/// value: a W-method keeps its order with any matrix. Returns `false` if that happened.
fn jacobian<S: OdeSystem>(
    sys: &S,
    ws: &mut Workspace,
    t: f64,
    x: &DVector<f64>,
    stats: &mut SegmentStats,
) -> bool {
    let n = x.len();
    let k = sys.coupled_dim().min(n);
    let sq = f64::EPSILON.sqrt();
    let rw = &mut ws.ros;
    if rw.jac.nrows() != n || rw.k != k {
        rw.jac = DMatrix::zeros(n, k);
        rw.jac_supplied = DMatrix::zeros(n, k);
        rw.f_t = DVector::zeros(n);
        rw.k = k;
        rw.valid = false;
    }
    let [f0, .., scratch] = &mut ws.k;
    let ys = &mut ws.y_stage;
    ys.copy_from(x);
    let mut ok = true;
    stats.jacobians += 1;
    rw.jac_supplied.fill(0.0);
    if sys.jacobian(t, x, &mut rw.jac_supplied) {
        std::mem::swap(&mut rw.jac, &mut rw.jac_supplied);
    } else {
        for j in 0..k {
            let xj = x[j];
            ys[j] = xj + sq * xj.abs().max(1.0);
            // The increment actually represented in floating point.
            let d = ys[j] - xj;
            eval(sys, t, ys, scratch, stats);
            ys[j] = xj;
            if all_finite(scratch) {
                for i in 0..n {
                    rw.jac[(i, j)] = (scratch[i] - f0[i]) / d;
                }
            } else {
                ok = false;
            }
        }
    }
    let t2 = t + sq * t.abs().max(1.0);
    eval(sys, t2, x, scratch, stats);
    if all_finite(scratch) {
        for i in 0..n {
            rw.f_t[i] = (scratch[i] - f0[i]) / (t2 - t);
        }
    } else {
        ok = false;
    }
    rw.lu_ok = false;
    rw.age = 0;
    rw.split_jacobian();
    let ok = ok && rw.jac.as_slice().iter().all(|v| v.is_finite()) && all_finite(&rw.f_t);
    rw.valid = ok;
    ok
}

/// Factorises the leading block I/(hγ) − J₁₁ for step `h` unless the current factorisation is
/// for that step, and scales J₂₁ by hγ for [`RosWork::solve`].
fn factorise(rw: &mut RosWork, h: f64) {
    if rw.lu_ok && rw.lu_h == h {
        return;
    }
    let k = rw.k;
    let hg = h * GAMMA;
    let d = 1.0 / hg;
    let j11 = &rw.j11;
    rw.lu_ok = rw.lu.factor(k, |a| {
        for (i, (row, jrow)) in a.chunks_exact_mut(k).zip(j11.chunks_exact(k)).enumerate() {
            for (v, &jv) in row.iter_mut().zip(jrow) {
                *v = 0.0 - jv;
            }
            row[i] = d - jrow[i];
        }
    });
    rw.lu_h = h;
    rw.lu_hg = hg;
    rw.hg_j21.resize(rw.j21.len(), 0.0);
    for (s, &v) in rw.hg_j21.iter_mut().zip(&rw.j21) {
        *s = hg * v;
    }
}

/// Scaled RMS norm as in Dopri5 (HNW I, section II.4), of the error estimate `e`.
fn error_norm(p: &StepParams, x: &[f64], y_new: &[f64], e: &[f64]) -> f64 {
    let mut sum = 0.0;
    for ((&e, &xi), &yi) in e.iter().zip(x).zip(y_new) {
        let sk = p.atol + p.rtol * xi.abs().max(yi.abs());
        let q = e / sk;
        sum += q * q;
    }
    (sum / x.len() as f64).sqrt()
}

/// `y = Σ_j w_j v_j` over the first `w.len()` vectors of `v`, summed left to right (the order
/// of `(0..w.len()).map(|j| w[j] * v[j][r]).sum()`), one axpy pass per term. `w` not empty.
fn combine(y: &mut [f64], w: &[f64], v: &[DVector<f64>]) {
    for (yr, &v0) in y.iter_mut().zip(v[0].as_slice()) {
        *yr = w[0] * v0;
    }
    for (&wj, vj) in w.iter().zip(v).skip(1) {
        for (yr, &vr) in y.iter_mut().zip(vj.as_slice()) {
            *yr += wj * vr;
        }
    }
}

/// Outcome of one attempted step.
enum Trial {
    /// x_new in `ws.y_new`, f(t_new, x_new) in `ws.k[5]`, error norm.
    Done(f64),
    /// Singular matrix or non-finite values: retry smaller.
    Failed,
}

/// One ROS34PW2 step of size h from (t, x), f0 = f(t, x) in `ws.k[0]`. Workspace layout:
/// k[0] = f0, k[1..=4] = u_1..u_4, k[5] = f(t_new, x_new), k[6] = scratch.
#[allow(clippy::too_many_arguments)]
fn try_step<S: OdeSystem>(
    sys: &S,
    p: &StepParams,
    co: &Coeffs,
    ws: &mut Workspace,
    t: f64,
    h: f64,
    t_new: f64,
    x: &DVector<f64>,
    stats: &mut SegmentStats,
) -> Trial {
    factorise(&mut ws.ros, h);
    let Workspace {
        k,
        y_stage,
        y_new: yn,
        ros,
        ..
    } = ws;
    let (f0, rest) = k.split_first_mut().expect("7 vectors");
    let (u, rest) = rest.split_at_mut(S);
    let f_new = &mut rest[0];
    let xs = x.as_slice();
    let f_t = ros.f_t.as_slice();
    // The sums of (7.25) are formed as in `(0..i).map(|j| w_j * u_j[r]).sum()`, left to right,
    // with the coefficients c_ij/h and γ_i h hoisted out of the loops over r.
    let mut ch = [0.0; S];
    for i in 0..S {
        let (done, cur) = u.split_at_mut(i);
        let ui = &mut cur[0];
        if i == 0 {
            ui.as_mut_slice().copy_from_slice(f0.as_slice());
        } else {
            // Y_i = x + Σ_{j<i} a_ij u_j.
            let ys = y_stage.as_mut_slice();
            combine(ys, &co.a[i][..i], done);
            for (y, &xr) in ys.iter_mut().zip(xs) {
                *y += xr;
            }
            let ti = if i == S - 1 {
                t_new
            } else {
                t + co.alpha_i[i] * h
            };
            eval(sys, ti, y_stage, ui, stats);
        }
        // r_i = f(Y_i) + γ_i h f_t + Σ_{j<i} (c_ij/h) u_j; the sum goes through `y_stage`,
        // free once f(Y_i) is evaluated.
        let gh = co.gamma_i[i] * h;
        if i == 0 {
            for (v, &ft) in ui.as_mut_slice().iter_mut().zip(f_t) {
                *v += gh * ft;
            }
        } else {
            for (c, &cij) in ch.iter_mut().zip(&co.c[i][..i]) {
                *c = cij / h;
            }
            let sum = y_stage.as_mut_slice();
            combine(sum, &ch[..i], done);
            for ((v, &ft), &sr) in ui.as_mut_slice().iter_mut().zip(f_t).zip(sum.iter()) {
                *v += gh * ft + sr;
            }
        }
        if !ros.solve(ui.as_mut_slice()) || !all_finite(ui) {
            return Trial::Failed;
        }
    }
    // x_new = x + Σ m_i u_i.
    let yns = yn.as_mut_slice();
    combine(yns, &co.m, u);
    for (y, &xr) in yns.iter_mut().zip(xs) {
        *y += xr;
    }
    if !all_finite(yn) {
        return Trial::Failed;
    }
    eval(sys, t_new, yn, f_new, stats);
    if !all_finite(f_new) {
        return Trial::Failed;
    }
    // Error estimate Σ (m_i − m̂_i) u_i, in `y_stage`.
    let e = y_stage.as_mut_slice();
    combine(e, &co.m_err, u);
    Trial::Done(error_norm(p, xs, yn.as_slice(), e))
}

#[allow(clippy::too_many_arguments)]
pub(super) fn integrate<S: OdeSystem>(
    sys: &S,
    p: &StepParams,
    ws: &mut Workspace,
    t0: f64,
    t1: f64,
    x: &mut DVector<f64>,
    samples: &[f64],
    observer: &mut dyn FnMut(f64, &DVector<f64>),
) -> Result<SegmentStats, OdeError> {
    let co = coeffs();
    let mut stats = SegmentStats::default();
    let k = sys.coupled_dim().min(x.len());
    // Inputs may have changed at the event that starts this segment: f0 is recomputed, unless
    // `Segmented` vouches for unchanged inputs and the segment starts where the last one
    // ended, at the same coupled state (`rhs` reads nothing else, see
    // `OdeSystem::coupled_dim`): then `k[0]` still holds f there, bit for bit. J is kept from
    // the previous segment unless it is missing, too old, or for another dimension.
    let mut end_state = match ws.f_end.take() {
        Some((t_end, xc)) if t_end == t0 && same_bits(&xc, &x.as_slice()[..k]) => Some(xc),
        other => {
            eval(sys, t0, x, &mut ws.k[0], &mut stats);
            if !all_finite(&ws.k[0]) {
                return Err(OdeError::NonFinite { t_s: t0 });
            }
            other.map(|(_, xc)| xc)
        }
    }
    .unwrap_or_default();
    let reuse =
        ws.ros.valid && ws.ros.k == k && ws.ros.jac.nrows() == x.len() && ws.ros.age < JAC_MAX_AGE;
    // `true` while J was evaluated at the current (t, x).
    let mut jac_fresh = false;
    // A non-finite difference quotient here means the model breaks down within sqrt(ε) of the
    // start state: reported as NonFinite at t0 rather than run on an older matrix.
    if !reuse {
        if !jacobian(sys, ws, t0, x, &mut stats) {
            return Err(OdeError::NonFinite { t_s: t0 });
        }
        jac_fresh = true;
    }
    let mut h = match (ws.h_hint_s, p.h_init_s) {
        (Some(hint), _) => hint,
        (None, Some(h0)) => h0,
        (None, None) => initial_step(p, &ws.k[0], x),
    }
    .min(p.h_max_s);

    let mut t = t0;
    let mut attempts: u64 = 0;
    let mut rejected_last = false;
    let mut nonfinite_last = false;
    let mut next_sample = 0usize;
    loop {
        let (hs, t_new, last) = next_step(ws, t, t1, h, &mut attempts, nonfinite_last)?;
        let trial = try_step(sys, p, &co, ws, t, hs, t_new, x, &mut stats);
        let err = match trial {
            Trial::Done(e) if e.is_finite() => e,
            _ => {
                stats.rejected += 1;
                rejected_last = true;
                nonfinite_last = true;
                h = hs * FAC_MIN;
                refresh_jacobian(sys, ws, t, x, &mut jac_fresh, &mut stats);
                continue;
            }
        };
        nonfinite_last = false;
        // Elementary controller (HW II, IV.7 / rodas.f without the predictive variant).
        let fac = (err.powf(EXPO) / SAFE).clamp(1.0 / FAC_MAX, 1.0 / FAC_MIN);
        if err <= 1.0 {
            let mut h_new = hs / fac;
            if rejected_last {
                h_new = h_new.min(hs);
            }
            h_new = h_new.min(p.h_max_s);
            stats.steps += 1;
            rejected_last = false;
            emit_samples(ws, t, hs, t_new, x, samples, &mut next_sample, observer);
            std::mem::swap(x, &mut ws.y_new);
            ws.k.swap(0, 5);
            t = t_new;
            jac_fresh = false;
            ws.ros.age += 1;
            if last {
                ws.h_hint_s = Some(if hs < h { h_new.max(h) } else { h_new });
                // k[0] = f(t, x) (the last step's f_new).
                end_state.clear();
                end_state.extend_from_slice(&x.as_slice()[..k]);
                ws.f_end = Some((t, end_state));
                return Ok(stats);
            }
            // An old J, or a controller that shrinks the step although the step passed, is the
            // sign of a Jacobian that no longer stabilises the step: re-evaluate it.
            if ws.ros.age >= JAC_MAX_AGE || h_new < JAC_SHRINK * hs {
                refresh_jacobian(sys, ws, t, x, &mut jac_fresh, &mut stats);
            }
            h = h_new;
        } else {
            stats.rejected += 1;
            rejected_last = true;
            h = hs / fac;
            // A rejection may come from a stale Jacobian: re-evaluate it at the current point.
            refresh_jacobian(sys, ws, t, x, &mut jac_fresh, &mut stats);
        }
    }
}

/// Re-evaluates J at (t, x) unless it already was evaluated there. Non-finite difference
/// quotients keep the previous (finite) entries, see [`jacobian`].
fn refresh_jacobian<S: OdeSystem>(
    sys: &S,
    ws: &mut Workspace,
    t: f64,
    x: &DVector<f64>,
    fresh: &mut bool,
    stats: &mut SegmentStats,
) {
    if !*fresh {
        jacobian(sys, ws, t, x, stats);
        *fresh = true;
    }
}

/// First step without a hint: 0.01 ‖x‖/‖f‖ in the scaled norm (the first guess of HNW I,
/// section II.4), or 1 µs if either norm is negligible. The controller corrects it.
fn initial_step(p: &StepParams, f0: &DVector<f64>, x: &DVector<f64>) -> f64 {
    let (mut dnf, mut dny) = (0.0, 0.0);
    for i in 0..x.len() {
        let sk = p.atol + p.rtol * x[i].abs();
        dnf += (f0[i] / sk).powi(2);
        dny += (x[i] / sk).powi(2);
    }
    if dnf <= 1e-10 || dny <= 1e-10 {
        1e-6
    } else {
        (dny / dnf).sqrt() * 0.01
    }
}

/// Samples in (t, t_new] from the cubic Hermite interpolant through (t, x, f0) and
/// (t_new, x_new, f_new) (HNW I, section II.6), order 3 like the method.
#[allow(clippy::too_many_arguments)]
fn emit_samples(
    ws: &mut Workspace,
    t: f64,
    h: f64,
    t_new: f64,
    x: &DVector<f64>,
    samples: &[f64],
    next: &mut usize,
    observer: &mut dyn FnMut(f64, &DVector<f64>),
) {
    let f0 = &ws.k[0];
    let f1 = &ws.k[5];
    let yn = &ws.y_new;
    let out = &mut ws.y_stage;
    while *next < samples.len() && samples[*next] <= t_new {
        let s = samples[*next];
        *next += 1;
        if s >= t_new {
            observer(s, yn);
            continue;
        }
        let th = (s - t) / h;
        let th2 = th * th;
        let th3 = th2 * th;
        let h00 = 2.0 * th3 - 3.0 * th2 + 1.0;
        let h10 = th3 - 2.0 * th2 + th;
        let h01 = -2.0 * th3 + 3.0 * th2;
        let h11 = th3 - th2;
        let (h10h, h11h) = (h10 * h, h11 * h);
        for ((((o, &xi), &f0i), &yi), &f1i) in out
            .as_mut_slice()
            .iter_mut()
            .zip(x.as_slice())
            .zip(f0.as_slice())
            .zip(yn.as_slice())
            .zip(f1.as_slice())
        {
            *o = h00 * xi + h10h * f0i + h01 * yi + h11h * f1i;
        }
        observer(s, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    type Mat = [[f64; S]; S];

    fn full_gamma() -> Mat {
        let mut g = GAMMA_LOW;
        for (i, row) in g.iter_mut().enumerate() {
            row[i] = GAMMA;
        }
        g
    }
    fn mv(m: &Mat, v: &[f64; S]) -> [f64; S] {
        let mut r = [0.0; S];
        for i in 0..S {
            r[i] = (0..S).map(|j| m[i][j] * v[j]).sum();
        }
        r
    }
    fn dot(a: &[f64; S], b: &[f64; S]) -> f64 {
        (0..S).map(|i| a[i] * b[i]).sum()
    }
    fn add(a: &Mat, b: &Mat) -> Mat {
        let mut r = *a;
        for i in 0..S {
            for j in 0..S {
                r[i][j] += b[i][j];
            }
        }
        r
    }

    /// Rosenbrock order conditions (HW II, Table IV.7.1) written with the full matrix
    /// β = α + Γ (diagonal γ): order 3 for b, order 2 for b̂, and order 4 fails for b.
    /// W-method conditions (J arbitrary; HW II, IV.7, "W-methods"): trees with a T-vertex must
    /// give 0, trees without reduce to the Runge-Kutta conditions on α.
    #[test]
    fn order_conditions_hold() {
        let one = [1.0; S];
        let g = full_gamma();
        let beta = add(&ALPHA, &g);
        let a = mv(&ALPHA, &one);
        let a2 = a.map(|v| v * v);
        let tol = 1e-14;
        let check = |name: &str, got: f64, want: f64| {
            assert!((got - want).abs() < tol, "{name}: {got} vs {want}");
        };
        for (w, p) in [(&B, 3), (&B_HAT, 2)] {
            check("b 1", dot(w, &one), 1.0);
            check("b β 1", dot(w, &mv(&beta, &one)), 0.5);
            // W conditions of order 2: the α and the γ part separately.
            check("b α 1", dot(w, &a), 0.5);
            check("b Γ 1", dot(w, &mv(&g, &one)), 0.0);
            if p >= 3 {
                check("b α_i^2", dot(w, &a2), 1.0 / 3.0);
                check("b β β 1", dot(w, &mv(&beta, &mv(&beta, &one))), 1.0 / 6.0);
            }
        }
        // The embedded method is genuinely of order 2 only.
        assert!((dot(&B_HAT, &a2) - 1.0 / 3.0).abs() > 1e-3);
        // Order 4 fails for b (the method is of order 3, not more).
        let b4 = dot(&B, &mv(&beta, &mv(&beta, &mv(&beta, &one))));
        let b4b = dot(&B, &a.map(|v| v * v * v));
        assert!((b4 - 1.0 / 24.0).abs() > 1e-6 || (b4b - 0.25).abs() > 1e-6);
    }

    /// W-method conditions of order 3 (HW II, IV.7): with an arbitrary T, the elementary
    /// differentials f'f'f, f'Tf, Tf'f, TTf are distinct, so b α α 1 = 1/6 and b α Γ 1 =
    /// b Γ α 1 = b Γ Γ 1 = 0 separately. ROS34PW2 is constructed to satisfy them (Rang &
    /// Angermann 2005): the order stays 3 with a stale Jacobian.
    #[test]
    fn w_order_three_conditions_hold() {
        let one = [1.0; S];
        let g = full_gamma();
        let a1 = mv(&ALPHA, &one);
        let g1 = mv(&g, &one);
        let tol = 1e-14;
        for (name, got, want) in [
            ("b α α 1", dot(&B, &mv(&ALPHA, &a1)), 1.0 / 6.0),
            ("b α Γ 1", dot(&B, &mv(&ALPHA, &g1)), 0.0),
            ("b Γ α 1", dot(&B, &mv(&g, &a1)), 0.0),
            ("b Γ Γ 1", dot(&B, &mv(&g, &g1)), 0.0),
        ] {
            assert!((got - want).abs() < tol, "{name}: {got} vs {want}");
        }
    }

    /// Stability function R(z) = 1 + z b (I − zβ)⁻¹ 1 (HW II, IV.7 (7.14)): R(∞) = 1 − b β⁻¹ 1
    /// = 0 (L-stable), and |R(iy)| ≤ 1 on the imaginary axis (A-stable, with R analytic in the
    /// left half plane since its only pole is 1/γ > 0).
    #[test]
    fn stability_function_is_l_stable() {
        let beta = add(&ALPHA, &full_gamma());
        // Solve (I − zβ) w = 1 for complex z by forward substitution (lower triangular).
        let r = |zr: f64, zi: f64| -> (f64, f64) {
            let mut w = [(0.0f64, 0.0f64); S];
            for i in 0..S {
                let (mut sr, mut si) = (1.0, 0.0);
                for (j, wj) in w.iter().enumerate().take(i) {
                    // + z β_ij w_j
                    let (pr, pi) = (zr * wj.0 - zi * wj.1, zr * wj.1 + zi * wj.0);
                    sr += beta[i][j] * pr;
                    si += beta[i][j] * pi;
                }
                // divide by (1 − z γ)
                let (dr, di) = (1.0 - zr * GAMMA, -zi * GAMMA);
                let den = dr * dr + di * di;
                w[i] = ((sr * dr + si * di) / den, (si * dr - sr * di) / den);
            }
            let (mut sr, mut si) = (0.0, 0.0);
            for i in 0..S {
                sr += B[i] * w[i].0;
                si += B[i] * w[i].1;
            }
            (1.0 + zr * sr - zi * si, zr * si + zi * sr)
        };
        let (r_inf, _) = r(-1e12, 0.0);
        assert!(r_inf.abs() < 1e-8, "R(-inf) = {r_inf}");
        for k in 0..2000 {
            let y = 10f64.powf(-3.0 + 9.0 * k as f64 / 2000.0);
            let (re, im) = r(0.0, y);
            assert!(re * re + im * im <= 1.0 + 1e-12, "|R({y} i)| > 1");
        }
    }

    #[test]
    fn transformed_coefficients_reproduce_the_weights() {
        // m = b Γ⁻¹ means b = m Γ.
        let co = coeffs();
        let g = full_gamma();
        for j in 0..S {
            let b: f64 = (0..S).map(|i| co.m[i] * g[i][j]).sum();
            assert!((b - B[j]).abs() < 1e-14, "{j}: {b} vs {}", B[j]);
        }
        // Stiffly accurate: b_i = α_4i + γ_4i.
        for j in 0..S {
            let row = ALPHA[S - 1][j] + g[S - 1][j];
            assert!((row - B[j]).abs() < 1e-15);
        }
    }
}
