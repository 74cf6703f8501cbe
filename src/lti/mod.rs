//! Linear time-invariant plants, advanced exactly between events, with their quadratic cost.
//!
//! The plant is
//!
//! ```text
//! x' = A x + B u + G w,     y = C x + D u,
//! ```
//!
//! with n states, m inputs u, p disturbance inputs w and q outputs y. Between two events the
//! inputs are held (the hold at the plant changes u only when a control arrives; a
//! piecewise-constant disturbance changes w only at its own instants), so over an interval of
//! length h the state moves by the zero-order-hold discretisation (Åström & Wittenmark,
//! *Computer-Controlled Systems*, 3rd ed., eq. (2.4)-(2.5)):
//!
//! ```text
//! x(t + h) = Φ(h) x(t) + Γ(h) v,   v = [u; w],   Φ(h) = e^{A h},   Γ(h) = ∫_0^h e^{A s} ds [B G],
//! ```
//!
//! both read off one block exponential, `exp([[A, [B G]], [0, 0]] h) = [[Φ, Γ], [0, I]]`
//! (Van Loan 1978, *Computing integrals involving the matrix exponential*, Theorem 1). No
//! step-size integrator is involved: the only errors are those of the matrix exponential
//! (nalgebra's scaling-and-squaring Padé approximant, Higham 2005) and of rounding.
//!
//! The running cost of a loop is
//!
//! ```text
//! J = ∫ (xᵀ Q_x x + eᵀ Q_y e + uᵀ R u) dt,   e = r − y = r − C x − D u,
//! ```
//!
//! with the reference r held over the interval as well. With z = [x; v; r] the integrand is
//! zᵀ Q̄ z and z' = F z, F = [[A, [B G], 0], [0, 0, 0], [0, 0, 0]], so the cost of an interval is
//! z(t)ᵀ W(h) z(t) with `W(h) = ∫_0^h e^{Fᵀ s} Q̄ e^{F s} ds`. Van Loan's Theorem 1 gives it from
//! one more block exponential: `exp([[−Fᵀ, Q̄], [0, F]] h) = [[·, M12], [0, M22]]` and
//! `W(h) = M22ᵀ M12`.
//!
//! Interval lengths repeat (a periodic sampler, a constant network delay, the trace grid), so
//! the matrices of each length are computed once and kept, keyed by the length in integer
//! nanoseconds, in a bounded cache ([`CACHE_ENTRIES`]).
//!
//! Everything here is sans-IO: [`LtiPlant::advance`] takes the interval and the held values and
//! adds the integrals of its quadratic forms (the loop cost, each output's squared error) over
//! the interval to the caller's accumulators.

use crate::hash::{IntMap, IntSet};

use nalgebra::{DMatrix, DVector};

use crate::time::SimDuration;

/// How many interval lengths an [`LtiPlant`] keeps the matrices of. Past it the cache is
/// emptied and refilled (bounded memory whatever the timing; each entry is O((n+m+p+q)²)).
pub const CACHE_ENTRIES: usize = 4096;

/// How many interval lengths met once an [`LtiPlant`] remembers (so that a length met again
/// gets its own cached step); past it the set is emptied.
pub const SEEN_ENTRIES: usize = 65_536;

/// Why a plant description was rejected (the scenario layer locates it at the key).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LtiError {
    /// A matrix has the wrong shape.
    #[error("`{name}` is {rows}x{cols}; expected {want}")]
    Shape {
        /// The matrix (`a`, `b`, `c`, `d`, `g`, `x0`, `q_x`, `q_y`, `r`).
        name: &'static str,
        /// Its rows.
        rows: usize,
        /// Its columns.
        cols: usize,
        /// What was expected, in words.
        want: String,
    },
    /// A weight is not symmetric positive semidefinite.
    #[error("`{name}` must be symmetric positive semidefinite: {why}")]
    NotPsd {
        /// The weight.
        name: &'static str,
        /// What fails.
        why: String,
    },
    /// A number is NaN or infinite.
    #[error("`{0}` has a NaN or infinite entry")]
    NotFinite(&'static str),
}

/// The matrices of a linear time-invariant system (see the module doc).
#[derive(Clone, Debug, PartialEq)]
pub struct Lti {
    /// n x n.
    pub a: DMatrix<f64>,
    /// n x m.
    pub b: DMatrix<f64>,
    /// n x p (p = 0 without a disturbance input).
    pub g: DMatrix<f64>,
    /// q x n.
    pub c: DMatrix<f64>,
    /// q x m.
    pub d: DMatrix<f64>,
}

fn shape(
    name: &'static str,
    m: &DMatrix<f64>,
    rows: usize,
    cols: usize,
    want: impl FnOnce() -> String,
) -> Result<(), LtiError> {
    if m.iter().any(|v| !v.is_finite()) {
        return Err(LtiError::NotFinite(name));
    }
    if m.nrows() != rows || m.ncols() != cols {
        return Err(LtiError::Shape {
            name,
            rows: m.nrows(),
            cols: m.ncols(),
            want: want(),
        });
    }
    Ok(())
}

impl Lti {
    /// Checks the shapes: `a` square (n x n), `b` n x m, `c` q x n; `d` (default 0) q x m and
    /// `g` (default none) n x p.
    pub fn new(
        a: DMatrix<f64>,
        b: DMatrix<f64>,
        c: DMatrix<f64>,
        d: Option<DMatrix<f64>>,
        g: Option<DMatrix<f64>>,
    ) -> Result<Lti, LtiError> {
        let n = a.nrows();
        shape("a", &a, n, n, || "a square matrix".into())?;
        if n == 0 {
            return Err(LtiError::Shape {
                name: "a",
                rows: 0,
                cols: 0,
                want: "at least one state".into(),
            });
        }
        let m = b.ncols();
        shape("b", &b, n, m, || format!("{n} rows, as `a` has"))?;
        let q = c.nrows();
        shape("c", &c, q, n, || {
            format!("{n} columns, as `a` has {n} states")
        })?;
        let d = d.unwrap_or_else(|| DMatrix::zeros(q, m));
        shape("d", &d, q, m, || {
            format!("{q}x{m} (outputs of `c` x inputs of `b`)")
        })?;
        let g = g.unwrap_or_else(|| DMatrix::zeros(n, 0));
        shape("g", &g, n, g.ncols(), || format!("{n} rows, as `a` has"))?;
        Ok(Lti { a, b, g, c, d })
    }
    /// States n.
    pub fn states(&self) -> usize {
        self.a.nrows()
    }
    /// Control inputs m.
    pub fn inputs(&self) -> usize {
        self.b.ncols()
    }
    /// Disturbance inputs p.
    pub fn disturbances(&self) -> usize {
        self.g.ncols()
    }
    /// Outputs q.
    pub fn outputs(&self) -> usize {
        self.c.nrows()
    }
    /// y = C x + D u.
    pub fn output(&self, x: &DVector<f64>, u: &DVector<f64>) -> DVector<f64> {
        &self.c * x + &self.d * u
    }
    /// y = C x + D u into `y` (q entries), with `du` (q entries) as scratch: no allocation,
    /// the same floating-point operations as [`Lti::output`].
    pub fn output_into(
        &self,
        x: &DVector<f64>,
        u: &DVector<f64>,
        y: &mut DVector<f64>,
        du: &mut DVector<f64>,
    ) {
        affine_into(
            y.as_mut_slice(),
            self.c.as_slice(),
            x.as_slice(),
            self.d.as_slice(),
            u.as_slice(),
            du.as_mut_slice(),
        );
    }
}

/// The weights of J = ∫ (xᵀ Q_x x + eᵀ Q_y e + uᵀ R u) dt; each symmetric positive semidefinite.
#[derive(Clone, Debug, PartialEq)]
pub struct QuadraticCost {
    /// n x n.
    pub q_x: DMatrix<f64>,
    /// q x q (on e = r − y).
    pub q_y: DMatrix<f64>,
    /// m x m.
    pub r: DMatrix<f64>,
}

/// Symmetric (to 1e-12 relative) with no eigenvalue below −1e-12 of the largest magnitude.
pub fn check_psd(name: &'static str, m: &DMatrix<f64>) -> Result<(), LtiError> {
    let scale = m.iter().fold(0.0f64, |s, v| s.max(v.abs()));
    for i in 0..m.nrows() {
        for j in 0..i {
            if (m[(i, j)] - m[(j, i)]).abs() > 1e-12 * scale {
                return Err(LtiError::NotPsd {
                    name,
                    why: format!(
                        "entry ({}, {}) differs from ({}, {})",
                        i + 1,
                        j + 1,
                        j + 1,
                        i + 1
                    ),
                });
            }
        }
    }
    if m.nrows() > 0 && scale > 0.0 {
        let ev = m.clone().symmetric_eigen().eigenvalues;
        let min = ev.iter().cloned().fold(f64::INFINITY, f64::min);
        if min < -1e-12 * scale {
            return Err(LtiError::NotPsd {
                name,
                why: format!("it has the eigenvalue {min:e}"),
            });
        }
    }
    Ok(())
}

impl QuadraticCost {
    /// Checks shapes against `sys` (a missing weight is zero) and that each is symmetric
    /// positive semidefinite.
    pub fn new(
        sys: &Lti,
        q_x: Option<DMatrix<f64>>,
        q_y: Option<DMatrix<f64>>,
        r: Option<DMatrix<f64>>,
    ) -> Result<QuadraticCost, LtiError> {
        let (n, m, q) = (sys.states(), sys.inputs(), sys.outputs());
        let q_x = q_x.unwrap_or_else(|| DMatrix::zeros(n, n));
        let q_y = q_y.unwrap_or_else(|| DMatrix::zeros(q, q));
        let r = r.unwrap_or_else(|| DMatrix::zeros(m, m));
        shape("q_x", &q_x, n, n, || {
            format!("{n}x{n} (the plant's states)")
        })?;
        shape("q_y", &q_y, q, q, || {
            format!("{q}x{q} (the plant's outputs)")
        })?;
        shape("r", &r, m, m, || format!("{m}x{m} (the plant's inputs)"))?;
        check_psd("q_x", &q_x)?;
        check_psd("q_y", &q_y)?;
        check_psd("r", &r)?;
        Ok(QuadraticCost { q_x, q_y, r })
    }

    /// The squared error of output `j` alone (0-based): Q_y = e_j e_jᵀ, Q_x = 0, R = 0, so
    /// that its integral is the integral of (r_j − y_j)² (the ISE of that output).
    pub fn output_error(sys: &Lti, j: usize) -> QuadraticCost {
        let (n, m, q) = (sys.states(), sys.inputs(), sys.outputs());
        let mut q_y = DMatrix::zeros(q, q);
        q_y[(j, j)] = 1.0;
        QuadraticCost {
            q_x: DMatrix::zeros(n, n),
            q_y,
            r: DMatrix::zeros(m, m),
        }
    }

    /// Q̄ over z = [x; u; w; r] (see the module doc): the integrand is zᵀ Q̄ z.
    fn augmented(&self, sys: &Lti) -> DMatrix<f64> {
        let (n, m, p, q) = (
            sys.states(),
            sys.inputs(),
            sys.disturbances(),
            sys.outputs(),
        );
        // e = r − C x − D u = E z with E = [−C, −D, 0, I].
        let mut e = DMatrix::zeros(q, n + m + p + q);
        e.view_mut((0, 0), (q, n)).copy_from(&(-&sys.c));
        e.view_mut((0, n), (q, m)).copy_from(&(-&sys.d));
        e.view_mut((0, n + m + p), (q, q))
            .copy_from(&DMatrix::identity(q, q));
        let mut qbar = e.transpose() * &self.q_y * &e;
        let mut xx = qbar.view_mut((0, 0), (n, n));
        xx += &self.q_x;
        let mut uu = qbar.view_mut((n, n), (m, m));
        uu += &self.r;
        qbar
    }
}

/// y = A x for a column-major A with `y.len()` rows, in the order of nalgebra's
/// `y.gemv(1.0, &a, &x, 0.0)`: y = a₀ x₀, then y += aⱼ xⱼ column by column, without the
/// dynamic-shape bookkeeping that dominates for the small matrices of a control loop.
#[inline]
fn mat_vec(y: &mut [f64], a: &[f64], x: &[f64]) {
    // Control loops have a handful of states: fixed row counts unroll the inner loop.
    match y.len() {
        0 => {}
        1 => mat_vec_rows::<1>(y, a, x),
        2 => mat_vec_rows::<2>(y, a, x),
        3 => mat_vec_rows::<3>(y, a, x),
        4 => mat_vec_rows::<4>(y, a, x),
        5 => mat_vec_rows::<5>(y, a, x),
        6 => mat_vec_rows::<6>(y, a, x),
        _ => mat_vec_any(y, a, x),
    }
}

/// [`mat_vec`] for `N` rows.
#[inline]
fn mat_vec_rows<const N: usize>(y: &mut [f64], a: &[f64], x: &[f64]) {
    debug_assert_eq!(a.len(), N * x.len());
    let Some((&x0, rest)) = x.split_first() else {
        y.fill(0.0);
        return;
    };
    let mut acc = [0.0; N];
    for (acc_i, a_i) in acc.iter_mut().zip(&a[..N]) {
        *acc_i = a_i * x0;
    }
    for (col, &xj) in a[N..].chunks_exact(N).zip(rest) {
        for (acc_i, a_i) in acc.iter_mut().zip(col) {
            *acc_i += a_i * xj;
        }
    }
    y.copy_from_slice(&acc);
}

/// [`mat_vec`] for any number of rows.
fn mat_vec_any(y: &mut [f64], a: &[f64], x: &[f64]) {
    let n = y.len();
    debug_assert_eq!(a.len(), n * x.len());
    let Some(&x0) = x.first() else {
        y.fill(0.0);
        return;
    };
    for (yi, ai) in y.iter_mut().zip(&a[..n]) {
        *yi = ai * x0;
    }
    for (col, &xj) in a.chunks_exact(n).zip(x).skip(1) {
        for (yi, ai) in y.iter_mut().zip(col) {
            *yi += ai * xj;
        }
    }
}

/// a += b element by element (as nalgebra's `a += &b`), over the slices.
/// out = A x + B u for column-major A and B (`tmp`: B u), as `&a * &x + &b * &u` computes it
/// in nalgebra: each product by [`mat_vec`], then the sum entry by entry.
fn affine_into(out: &mut [f64], a: &[f64], x: &[f64], b: &[f64], u: &[f64], tmp: &mut [f64]) {
    mat_vec(out, a, x);
    mat_vec(tmp, b, u);
    for (o, t) in out.iter_mut().zip(tmp.iter()) {
        *o += *t;
    }
}

/// a · b in the order of nalgebra's `dot` on dynamic vectors: blocks of eight summed through
/// eight accumulators, then the rest one by one.
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    let mut res = 0.0;
    let mut acc = [0.0f64; 8];
    let blocks = a.len() / 8;
    for k in 0..blocks {
        for (l, accl) in acc.iter_mut().enumerate() {
            *accl += a[8 * k + l] * b[8 * k + l];
        }
    }
    res += acc[0] + acc[4];
    res += acc[1] + acc[5];
    res += acc[2] + acc[6];
    res += acc[3] + acc[7];
    for k in 8 * blocks..a.len() {
        res += a[k] * b[k];
    }
    res
}

/// y = A x for a column-major A of `R` rows and `C` columns, in the order of [`mat_vec`] (and
/// so of nalgebra's `gemv`): y = a₀ x₀, then y += aⱼ xⱼ column by column. The sizes are known
/// at compile time: the loops unroll and the bounds checks fold into one.
#[inline(always)]
fn mv<const R: usize, const C: usize>(a: &[f64], x: &[f64; C]) -> [f64; R] {
    let a = &a[..R * C];
    let mut y = [0.0; R];
    if C == 0 {
        return y;
    }
    for i in 0..R {
        y[i] = a[i] * x[0];
    }
    for j in 1..C {
        for i in 0..R {
            y[i] += a[j * R + i] * x[j];
        }
    }
    y
}

/// The matrices of one interval length.
#[derive(Clone, Debug)]
///
/// The matrices are behind `Arc`s: plants that share a [`StepMemo`] hold the memo's own
/// matrices, not copies, so many loops stepping over the same interval lengths read one set
/// of matrices (they stay in cache) instead of one set each.
struct Step {
    /// (e^{A h}, ∫_0^h e^{A s} ds [B G]).
    transition: Transition,
    /// W(h) over z = [x; u; w; r], one per quadratic form; computed on first use (a state
    /// [`LtiPlant::peek`]ed at an interval never advanced over needs none).
    w: Option<Weights>,
}

impl Step {
    /// e^{A h}.
    #[inline(always)]
    fn phi(&self) -> &DMatrix<f64> {
        &self.transition.0
    }
    /// ∫_0^h e^{A s} ds [B G].
    #[inline(always)]
    fn gamma(&self) -> &DMatrix<f64> {
        &self.transition.1
    }
}

/// No step: an empty slot of [`LtiPlant`]'s `pow2` or `last`.
const NONE: u32 = u32::MAX;

/// Scratch of the kernels (no allocation per step).
#[derive(Clone, Debug)]
struct Buf {
    /// v = [u; w] (m + p).
    v: DVector<f64>,
    /// z = [x; v; r] and W z (n + m + p + q).
    z: DVector<f64>,
    wz: DVector<f64>,
    /// Γ v, the next x and the midpoint state (n).
    gv: DVector<f64>,
    xn: DVector<f64>,
    xm: DVector<f64>,
    /// C x and D u (q).
    y: DVector<f64>,
    du: DVector<f64>,
}

/// The arithmetic of a step, written once for any shape ([`Dyn`]) and once for shapes fixed at
/// compile time ([`Fixed`]); both do the same floating-point operations in the same order.
trait Shape {
    /// Adds the step's form integrals from (x, v = `buf.v`, r) to `acc` and moves x to
    /// Φ x + Γ v.
    fn apply(step: &Step, x: &mut DVector<f64>, buf: &mut Buf, r: &[f64], acc: &mut [f64]);
    /// out = Φ x + Γ v (`gv`: n entries of scratch).
    fn moved(step: &Step, x: &[f64], v: &[f64], out: &mut [f64], gv: &mut [f64]);
    /// e = |r − (C x + D u)| (`y`, `du`: q entries of scratch each).
    #[allow(clippy::too_many_arguments)]
    fn errors(
        sys: &Lti,
        x: &[f64],
        u: &[f64],
        r: &[f64],
        e: &mut [f64],
        y: &mut [f64],
        du: &mut [f64],
    );
    /// y = C x + D u (`du`: q entries of scratch).
    fn output(sys: &Lti, x: &[f64], u: &[f64], y: &mut [f64], du: &mut [f64]);
    /// The interval of [`LtiPlant::advance_with_errors`] once its steps are known: `full` of h
    /// (with its weights if there are forms), `half` of h / 2 (`None`: h is odd).
    #[allow(clippy::too_many_arguments)]
    fn segment(
        sys: &Lti,
        full: &Step,
        half: Option<&Step>,
        x: &mut DVector<f64>,
        buf: &mut Buf,
        held: (&[f64], &[f64], &[f64]),
        acc: &mut [f64],
        e: [&mut [f64]; 3],
    );
}

/// Any shape: slices of the lengths the plant has.
struct Dyn;

impl Shape for Dyn {
    /// Moves x by Φ x + Γ v as `&phi * &x + &gamma * &v` computes it, without allocating (the
    /// slice kernels repeat nalgebra's order of operations, so the results are bit for bit the
    /// same).
    fn apply(step: &Step, x: &mut DVector<f64>, buf: &mut Buf, r: &[f64], acc: &mut [f64]) {
        let Buf {
            v, z, wz, gv, xn, ..
        } = buf;
        if let Some(ws) = &step.w {
            assert_eq!(
                r.len() + x.len() + v.len(),
                z.len(),
                "r has one entry per output"
            );
            let (n, k) = (x.len(), v.len());
            let zs = z.as_mut_slice();
            zs[..n].copy_from_slice(x.as_slice());
            zs[n..n + k].copy_from_slice(v.as_slice());
            zs[n + k..].copy_from_slice(r);
            for (a, wk) in acc.iter_mut().zip(ws.iter()) {
                mat_vec(wz.as_mut_slice(), wk.as_slice(), z.as_slice());
                *a += dot(z.as_slice(), wz.as_slice());
            }
        }
        Self::moved(
            step,
            x.as_slice(),
            v.as_slice(),
            xn.as_mut_slice(),
            gv.as_mut_slice(),
        );
        std::mem::swap(x, xn);
    }

    fn moved(step: &Step, x: &[f64], v: &[f64], out: &mut [f64], gv: &mut [f64]) {
        affine_into(
            out,
            step.phi().as_slice(),
            x,
            step.gamma().as_slice(),
            v,
            gv,
        );
    }

    fn errors(
        sys: &Lti,
        x: &[f64],
        u: &[f64],
        r: &[f64],
        e: &mut [f64],
        y: &mut [f64],
        du: &mut [f64],
    ) {
        Self::output(sys, x, u, y, du);
        for ((e, r), y) in e.iter_mut().zip(r).zip(y.iter()) {
            *e = (r - y).abs();
        }
    }

    fn output(sys: &Lti, x: &[f64], u: &[f64], y: &mut [f64], du: &mut [f64]) {
        // As Lti::output_into.
        affine_into(y, sys.c.as_slice(), x, sys.d.as_slice(), u, du);
    }

    fn segment(
        sys: &Lti,
        full: &Step,
        half: Option<&Step>,
        x: &mut DVector<f64>,
        buf: &mut Buf,
        (u, w, r): (&[f64], &[f64], &[f64]),
        acc: &mut [f64],
        [e0, em, e1]: [&mut [f64]; 3],
    ) {
        LtiPlant::held(&mut buf.v, u, w);
        let Buf {
            v, gv, xm, y, du, ..
        } = buf;
        Self::errors(
            sys,
            x.as_slice(),
            u,
            r,
            e0,
            y.as_mut_slice(),
            du.as_mut_slice(),
        );
        if let Some(hs) = half {
            Self::moved(
                hs,
                x.as_slice(),
                v.as_slice(),
                xm.as_mut_slice(),
                gv.as_mut_slice(),
            );
            Self::errors(
                sys,
                xm.as_slice(),
                u,
                r,
                em,
                y.as_mut_slice(),
                du.as_mut_slice(),
            );
        }
        Self::apply(full, x, buf, r, acc);
        let Buf { y, du, .. } = buf;
        Self::errors(
            sys,
            x.as_slice(),
            u,
            r,
            e1,
            y.as_mut_slice(),
            du.as_mut_slice(),
        );
    }
}

/// n states, m inputs, p disturbance inputs, k = m + p held values, q outputs and
/// z = n + k + q entries of z, all known at compile time (for the small shapes of control
/// loops: the loops unroll, the values stay in registers, the bounds checks fold).
/// A x + B u for column-major A (R × C) and B (R × D), as `mv` computes each product and
/// then adds them entry by entry (the order of `&a * &x + &b * &u` in nalgebra).
#[inline(always)]
fn affine<const R: usize, const C: usize, const D: usize>(
    a: &[f64],
    x: &[f64; C],
    b: &[f64],
    u: &[f64; D],
) -> [f64; R] {
    let mut y = mv::<R, C>(a, x);
    let bu = mv::<R, D>(b, u);
    for i in 0..R {
        y[i] += bu[i];
    }
    y
}

struct Fixed<
    const N: usize,
    const M: usize,
    const P: usize,
    const K: usize,
    const Q: usize,
    const Z: usize,
>;

impl<const N: usize, const M: usize, const P: usize, const K: usize, const Q: usize, const Z: usize>
    Fixed<N, M, P, K, Q, Z>
{
    const SIZES: () = assert!(K == M + P && Z == N + K + Q);

    /// [`Shape::apply`] on arrays.
    #[inline(always)]
    fn apply_on(step: &Step, x: &mut [f64; N], v: &[f64; K], r: &[f64], acc: &mut [f64]) {
        if let Some(ws) = &step.w {
            assert_eq!(r.len(), Q, "r has one entry per output");
            let mut z = [0.0; Z];
            z[..N].copy_from_slice(x);
            z[N..N + K].copy_from_slice(v);
            z[N + K..].copy_from_slice(r);
            for (a, wk) in acc.iter_mut().zip(ws.iter()) {
                let wz = mv::<Z, Z>(wk.as_slice(), &z);
                *a += dot(&z, &wz);
            }
        }
        *x = Self::moved_on(step, x, v);
    }

    /// Φ x + Γ v on arrays.
    #[inline(always)]
    fn moved_on(step: &Step, x: &[f64; N], v: &[f64; K]) -> [f64; N] {
        affine::<N, N, K>(step.phi().as_slice(), x, step.gamma().as_slice(), v)
    }

    /// C x + D u on arrays.
    #[inline(always)]
    fn output_on(sys: &Lti, x: &[f64; N], u: &[f64; M]) -> [f64; Q] {
        affine::<Q, N, M>(sys.c.as_slice(), x, sys.d.as_slice(), u)
    }

    /// |r − (C x + D u)| on arrays.
    #[inline(always)]
    fn errors_on(sys: &Lti, x: &[f64; N], u: &[f64; M], r: &[f64; Q], e: &mut [f64]) {
        let y = Self::output_on(sys, x, u);
        let e = &mut e[..Q];
        for j in 0..Q {
            e[j] = (r[j] - y[j]).abs();
        }
    }

    /// v = [u; w].
    #[inline(always)]
    fn held_on(u: &[f64], w: &[f64]) -> [f64; K] {
        let mut v = [0.0; K];
        v[..M].copy_from_slice(u);
        v[M..].copy_from_slice(w);
        v
    }
}

/// A slice of the length `L` a plant of this shape gives it.
fn arr<const L: usize>(s: &[f64]) -> &[f64; L] {
    s.try_into().expect("a slice of the plant's shape")
}

impl<const N: usize, const M: usize, const P: usize, const K: usize, const Q: usize, const Z: usize>
    Shape for Fixed<N, M, P, K, Q, Z>
{
    fn apply(step: &Step, x: &mut DVector<f64>, buf: &mut Buf, r: &[f64], acc: &mut [f64]) {
        let () = Self::SIZES;
        let x: &mut [f64; N] = x.as_mut_slice().try_into().expect("n states");
        Self::apply_on(step, x, arr(buf.v.as_slice()), r, acc);
    }

    fn moved(step: &Step, x: &[f64], v: &[f64], out: &mut [f64], _gv: &mut [f64]) {
        let () = Self::SIZES;
        out.copy_from_slice(&Self::moved_on(step, arr(x), arr(v)));
    }

    fn errors(
        sys: &Lti,
        x: &[f64],
        u: &[f64],
        r: &[f64],
        e: &mut [f64],
        _y: &mut [f64],
        _du: &mut [f64],
    ) {
        let () = Self::SIZES;
        Self::errors_on(sys, arr(x), arr(u), arr(r), e);
    }

    fn output(sys: &Lti, x: &[f64], u: &[f64], y: &mut [f64], _du: &mut [f64]) {
        let () = Self::SIZES;
        y.copy_from_slice(&Self::output_on(sys, arr(x), arr(u)));
    }

    fn segment(
        sys: &Lti,
        full: &Step,
        half: Option<&Step>,
        x: &mut DVector<f64>,
        _buf: &mut Buf,
        (u, w, r): (&[f64], &[f64], &[f64]),
        acc: &mut [f64],
        [e0, em, e1]: [&mut [f64]; 3],
    ) {
        let () = Self::SIZES;
        let x: &mut [f64; N] = x.as_mut_slice().try_into().expect("n states");
        let u: &[f64; M] = arr(u);
        let rq: &[f64; Q] = arr(r);
        let v = Self::held_on(u, w);
        Self::errors_on(sys, x, u, rq, e0);
        if let Some(hs) = half {
            let xm = Self::moved_on(hs, x, &v);
            Self::errors_on(sys, &xm, u, rq, em);
        }
        Self::apply_on(full, x, &v, r, acc);
        Self::errors_on(sys, x, u, rq, e1);
    }
}

/// The [`Shape`] of a plant, as function pointers chosen once when it is built.
#[derive(Clone, Copy, Debug)]
#[allow(clippy::type_complexity)]
struct Kernels {
    apply: fn(&Step, &mut DVector<f64>, &mut Buf, &[f64], &mut [f64]),
    moved: fn(&Step, &[f64], &[f64], &mut [f64], &mut [f64]),
    errors: fn(&Lti, &[f64], &[f64], &[f64], &mut [f64], &mut [f64], &mut [f64]),
    output: fn(&Lti, &[f64], &[f64], &mut [f64], &mut [f64]),
    segment: fn(
        &Lti,
        &Step,
        Option<&Step>,
        &mut DVector<f64>,
        &mut Buf,
        (&[f64], &[f64], &[f64]),
        &mut [f64],
        [&mut [f64]; 3],
    ),
}

impl Kernels {
    fn of<S: Shape>() -> Kernels {
        Kernels {
            apply: S::apply,
            moved: S::moved,
            errors: S::errors,
            output: S::output,
            segment: S::segment,
        }
    }

    /// [`Fixed`] for the common shapes of control loops (up to four states, one input, at
    /// most one disturbance input, one output; and four states measured whole), [`Dyn`] for
    /// the others.
    fn for_shape(n: usize, m: usize, p: usize, q: usize) -> Kernels {
        macro_rules! pick {
            ($(($n:literal, $m:literal, $p:literal, $q:literal)),* $(,)?) => {
                match (n, m, p, q) {
                    $(
                        ($n, $m, $p, $q) => Kernels::of::<
                            Fixed<$n, $m, $p, { $m + $p }, $q, { $n + $m + $p + $q }>,
                        >(),
                    )*
                    _ => Kernels::of::<Dyn>(),
                }
            };
        }
        pick!(
            (1, 1, 0, 1),
            (1, 1, 1, 1),
            (2, 1, 0, 1),
            (2, 1, 1, 1),
            (3, 1, 0, 1),
            (3, 1, 1, 1),
            (4, 1, 0, 1),
            (4, 1, 1, 1),
            (4, 1, 0, 4),
        )
    }
}

/// The interval matrices one plant computed, reused by every plant of the same system and
/// quadratic forms ([`LtiPlant::share`]): 100 identical loops compute each exponential once,
/// not 100 times. The matrices are a deterministic function of (A, B, G, forms, h), so which
/// plant computed them does not change a bit. Bounded like a plant's own cache.
#[derive(Debug, Default)]
pub struct StepMemo {
    transitions: std::sync::Mutex<IntMap<u64, Transition>>,
    weights: std::sync::Mutex<IntMap<u64, Weights>>,
}

/// Φ(h) and Γ(h) of one interval length.
type Transition = std::sync::Arc<(DMatrix<f64>, DMatrix<f64>)>;
/// W(h) of every quadratic form, for one interval length.
type Weights = std::sync::Arc<Vec<DMatrix<f64>>>;

impl StepMemo {
    /// The bits of what the memo's matrices depend on: plants with equal keys may share one.
    pub fn key(sys: &Lti, forms: &[QuadraticCost]) -> Vec<u64> {
        let mut k = vec![
            sys.states() as u64,
            sys.inputs() as u64,
            sys.disturbances() as u64,
            sys.outputs() as u64,
        ];
        for m in [&sys.a, &sys.b, &sys.g] {
            k.extend(m.iter().map(|v| v.to_bits()));
        }
        for f in forms {
            k.extend(f.augmented(sys).iter().map(|v| v.to_bits()));
        }
        k
    }

    fn get_or<T: Clone>(
        map: &std::sync::Mutex<IntMap<u64, T>>,
        ns: u64,
        compute: impl FnOnce() -> T,
    ) -> T {
        if let Some(v) = map.lock().ok().and_then(|m| m.get(&ns).cloned()) {
            return v;
        }
        let v = compute();
        if let Ok(mut m) = map.lock() {
            if m.len() >= CACHE_ENTRIES {
                m.clear();
            }
            m.insert(ns, v.clone());
        }
        v
    }
}

/// An LTI plant's state, the quadratic forms whose integrals it accrues, and the cache of
/// interval matrices.
#[derive(Clone, Debug)]
pub struct LtiPlant {
    sys: Lti,
    /// Q̄ of each form.
    forms: Vec<DMatrix<f64>>,
    x: DVector<f64>,
    /// The cached steps (at most [`CACHE_ENTRIES`]); a length's step is found by `pow2` (a
    /// power of two of nanoseconds, as the pieces of a length met once are) or `index` (any
    /// other length).
    steps: Vec<Step>,
    index: IntMap<u64, u32>,
    /// `pow2[i]`: the step of 2^i ns in `steps`, or [`NONE`].
    pow2: [u32; 64],
    /// The length last advanced by [`LtiPlant::advance_with_errors`] with its steps found in
    /// the cache: (ns, its step, the step of ns / 2 or [`NONE`] when ns is odd); a periodic
    /// loop meets the same length every interval and looks nothing up. Reset with the cache.
    last: (u64, u32, u32),
    /// The arithmetic of this plant's shape.
    kernels: Kernels,
    /// Matrix exponentials this plant's cache missed, for the summary and the tests (with a
    /// shared [`StepMemo`], another plant may have computed them).
    exponentials: u64,
    /// Interval lengths met once (bounded by [`SEEN_ENTRIES`]; see [`LtiPlant::whole`]).
    seen: IntSet<u64>,
    buf: Buf,
    /// Matrices shared with the plants of the same system and forms, if any.
    memo: Option<std::sync::Arc<StepMemo>>,
}

impl LtiPlant {
    /// A plant at `x0` (n entries) that integrates each of `forms` along its trajectory
    /// ([`LtiPlant::advance`] adds the integrals, in this order).
    pub fn new(sys: Lti, x0: DVector<f64>, forms: &[QuadraticCost]) -> Result<LtiPlant, LtiError> {
        let n = sys.states();
        if x0.iter().any(|v| !v.is_finite()) {
            return Err(LtiError::NotFinite("x0"));
        }
        if x0.len() != n {
            return Err(LtiError::Shape {
                name: "x0",
                rows: x0.len(),
                cols: 1,
                want: format!("{n} entries, one per state"),
            });
        }
        let forms = forms.iter().map(|c| c.augmented(&sys)).collect();
        let (m, p, q) = (sys.inputs(), sys.disturbances(), sys.outputs());
        let k = m + p;
        let kz = n + k + q;
        Ok(LtiPlant {
            kernels: Kernels::for_shape(n, m, p, q),
            sys,
            forms,
            x: x0,
            steps: Vec::new(),
            index: IntMap::default(),
            pow2: [NONE; 64],
            last: (0, NONE, NONE),
            exponentials: 0,
            seen: Default::default(),
            memo: None,
            buf: Buf {
                v: DVector::zeros(k),
                z: DVector::zeros(kz),
                wz: DVector::zeros(kz),
                gv: DVector::zeros(n),
                xn: DVector::zeros(n),
                xm: DVector::zeros(n),
                y: DVector::zeros(q),
                du: DVector::zeros(q),
            },
        })
    }

    /// Takes its interval matrices from `memo` (and adds those it computes), which every plant
    /// given it must share: same A, B, G and forms ([`StepMemo::key`]). Changes no result.
    pub fn share(&mut self, memo: std::sync::Arc<StepMemo>) {
        self.memo = Some(memo);
    }

    /// The system.
    pub fn system(&self) -> &Lti {
        &self.sys
    }
    /// The state now.
    pub fn state(&self) -> &DVector<f64> {
        &self.x
    }
    /// Matrix exponentials computed so far (one or two per distinct interval length).
    pub fn exponentials(&self) -> u64 {
        self.exponentials
    }

    /// y = C x + D u now (u: m entries), appended to `out`: the floating-point operations of
    /// [`Lti::output`], without allocating.
    pub fn output_extend(&mut self, u: &[f64], out: &mut Vec<f64>) {
        assert_eq!(u.len(), self.sys.inputs(), "u has one entry per input");
        let Buf { y, du, .. } = &mut self.buf;
        (self.kernels.output)(
            &self.sys,
            self.x.as_slice(),
            u,
            y.as_mut_slice(),
            du.as_mut_slice(),
        );
        out.extend_from_slice(y.as_slice());
    }

    /// Φ and Γ of the cached step of `ns` nanoseconds, if cached (tests compare the
    /// allocations that sharing plants hold).
    #[cfg(test)]
    fn step_matrices(&self, ns: u64) -> Option<Transition> {
        self.lookup(ns).map(|i| self.steps[i].transition.clone())
    }

    /// The index in `steps` of the cached step of `ns` nanoseconds.
    #[inline]
    fn lookup(&self, ns: u64) -> Option<usize> {
        if ns.is_power_of_two() {
            let i = self.pow2[ns.trailing_zeros() as usize];
            (i != NONE).then_some(i as usize)
        } else {
            self.index.get(&ns).map(|&i| i as usize)
        }
    }

    /// Makes sure Φ and Γ of `ns` nanoseconds are cached, and the forms' W as well if
    /// `with_w`; the index of its step.
    #[inline]
    fn ensure(&mut self, ns: u64, with_w: bool) -> usize {
        // Inlined for the common case (every piece but the first of its length): cached.
        match self.lookup(ns) {
            Some(i) if !with_w || self.steps[i].w.is_some() => i,
            _ => self.compute(ns, with_w),
        }
    }

    /// [`LtiPlant::ensure`] when something is missing: computes it (and empties a full cache
    /// first).
    #[inline(never)]
    fn compute(&mut self, ns: u64, with_w: bool) -> usize {
        let h = SimDuration::from_nanos(ns);
        let i = match self.lookup(ns) {
            Some(i) => i,
            None => {
                if self.steps.len() >= CACHE_ENTRIES {
                    self.steps.clear();
                    self.index.clear();
                    self.pow2 = [NONE; 64];
                    self.last = (0, NONE, NONE);
                }
                let transition = match self.memo.clone() {
                    Some(m) => {
                        self.exponentials += 1;
                        StepMemo::get_or(&m.transitions, ns, || self.transition(h.as_secs_f64()))
                    }
                    None => {
                        self.exponentials += 1;
                        self.transition(h.as_secs_f64())
                    }
                };
                let i = self.steps.len();
                self.steps.push(Step {
                    transition,
                    w: None,
                });
                if ns.is_power_of_two() {
                    self.pow2[ns.trailing_zeros() as usize] = i as u32;
                } else {
                    self.index.insert(ns, i as u32);
                }
                i
            }
        };
        if with_w && self.steps[i].w.is_none() {
            self.exponentials += self.forms.len() as u64;
            let w = match self.memo.clone() {
                Some(m) => StepMemo::get_or(&m.weights, ns, || self.weights(h.as_secs_f64())),
                None => self.weights(h.as_secs_f64()),
            };
            self.steps[i].w = Some(w);
        }
        i
    }

    /// [[A, [B G]], [0, 0]]: the generator of (x, v) with v held.
    fn generator(&self) -> DMatrix<f64> {
        let sys = &self.sys;
        let (n, m, p) = (sys.states(), sys.inputs(), sys.disturbances());
        let k = n + m + p;
        let mut f = DMatrix::zeros(k, k);
        f.view_mut((0, 0), (n, n)).copy_from(&sys.a);
        f.view_mut((0, n), (n, m)).copy_from(&sys.b);
        f.view_mut((0, n + m), (n, p)).copy_from(&sys.g);
        f
    }

    /// Φ(h), Γ(h) from one block exponential.
    fn transition(&self, h: f64) -> Transition {
        let n = self.sys.states();
        let k = n + self.sys.inputs() + self.sys.disturbances();
        let e = (self.generator() * h).exp();
        std::sync::Arc::new((
            e.view((0, 0), (n, n)).into_owned(),
            e.view((0, n), (n, k - n)).into_owned(),
        ))
    }

    /// W(h) of every form, one Van Loan block exponential each.
    fn weights(&self, h: f64) -> Weights {
        let f = self.generator();
        let k = f.nrows();
        // F over z = [x; v; r]: the reference rows and columns are zero.
        let kz = k + self.sys.outputs();
        let mut fz = DMatrix::zeros(kz, kz);
        fz.view_mut((0, 0), (k, k)).copy_from(&f);
        let mut w = Vec::with_capacity(self.forms.len());
        for qbar in &self.forms {
            let mut big = DMatrix::zeros(2 * kz, 2 * kz);
            big.view_mut((0, 0), (kz, kz)).copy_from(&(-fz.transpose()));
            big.view_mut((0, kz), (kz, kz)).copy_from(qbar);
            big.view_mut((kz, kz), (kz, kz)).copy_from(&fz);
            let eb = (big * h).exp();
            let m12 = eb.view((0, kz), (kz, kz));
            let m22 = eb.view((kz, kz), (kz, kz));
            let wk = m22.transpose() * m12;
            // W is symmetric in exact arithmetic; keep it so to the last bit.
            w.push((&wk + wk.transpose()) * 0.5);
        }
        std::sync::Arc::new(w)
    }

    /// Whether an interval of `ns` nanoseconds is advanced in one step (its length is cached,
    /// or was met before: its exponential is computed now and kept) or, met for the first
    /// time, as the powers of two of its binary expansion, whose steps are cached. Lengths that
    /// repeat (a period, a constant delay) cost one exponential; lengths that never repeat (a
    /// random access delay) cost none beyond the at most 64 power-of-two steps.
    fn whole(&mut self, ns: u64) -> bool {
        if ns.is_power_of_two() || self.lookup(ns).is_some() {
            return true;
        }
        if self.seen.contains(&ns) {
            return true;
        }
        if self.seen.len() >= SEEN_ENTRIES {
            self.seen.clear();
        }
        self.seen.insert(ns);
        false
    }

    /// Advances the state by `h` with u, w and r held (`w` empty without a disturbance input)
    /// and adds the integral of each quadratic form over the interval to `acc` (one entry per
    /// form; `r` has one entry per output).
    ///
    /// The interval is one step or, the first time its length is met, its power-of-two pieces
    /// in decreasing order ([`LtiPlant::whole`]); both are exact in exact arithmetic
    /// (Φ(a + b) = Φ(b) Φ(a), and the cost of [0, a + b] is the cost of [0, a] plus that of
    /// [a, a + b] from the state at a).
    pub fn advance(&mut self, h: SimDuration, u: &[f64], w: &[f64], r: &[f64], acc: &mut [f64]) {
        assert_eq!(u.len(), self.sys.inputs(), "u has one entry per input");
        assert_eq!(w.len(), self.sys.disturbances(), "w per disturbance input");
        assert_eq!(acc.len(), self.forms.len(), "one accumulator per form");
        if h.is_zero() {
            return;
        }
        Self::held(&mut self.buf.v, u, w);
        let ns = h.as_nanos();
        let need_w = !self.forms.is_empty();
        match self.lookup(ns) {
            // The common case (a repeating length): one lookup.
            Some(i) if !need_w || self.steps[i].w.is_some() => {
                (self.kernels.apply)(&self.steps[i], &mut self.x, &mut self.buf, r, acc);
            }
            _ if self.whole(ns) => self.step(ns, r, acc),
            _ => {
                let mut rest = ns;
                while rest != 0 {
                    let bit = 1u64 << (63 - rest.leading_zeros());
                    self.step(bit, r, acc);
                    rest &= !bit;
                }
            }
        }
    }

    /// [`LtiPlant::advance`] over `h`, with |r − y| (y = C x + D u; q entries each, `r` one
    /// per output) at the interval's start into `e[0]`, at its midpoint into `e[1]` (when h is
    /// an even number of nanoseconds, which the return value tells; the midpoint state is
    /// the one [`LtiPlant::peek_into`] gives) and at its end into `e[2]`: what a caller
    /// integrating |r − y| by Simpson's rule needs.
    ///
    /// The results are those of the calls it stands for (the errors at the start, `peek_into`
    /// over h / 2, the errors there, `advance`, the errors at the end) to the last bit, and so
    /// are the cache and the exponentials computed; a length whose steps were cached at its
    /// previous interval (every interval of a periodic loop) is done without looking anything
    /// up.
    #[inline]
    pub fn advance_with_errors(
        &mut self,
        h: SimDuration,
        (u, w, r): (&[f64], &[f64], &[f64]),
        acc: &mut [f64],
        e: [&mut [f64]; 3],
    ) -> bool {
        assert_eq!(u.len(), self.sys.inputs(), "u has one entry per input");
        assert_eq!(w.len(), self.sys.disturbances(), "w per disturbance input");
        assert_eq!(acc.len(), self.forms.len(), "one accumulator per form");
        assert_eq!(r.len(), self.sys.outputs(), "r has one entry per output");
        let ns = h.as_nanos();
        if ns == self.last.0 && self.last.1 != NONE {
            let full = &self.steps[self.last.1 as usize];
            let half = (self.last.2 != NONE).then(|| &self.steps[self.last.2 as usize]);
            (self.kernels.segment)(
                &self.sys,
                full,
                half,
                &mut self.x,
                &mut self.buf,
                (u, w, r),
                acc,
                e,
            );
            return ns % 2 == 0;
        }
        self.advance_with_errors_looked_up(h, (u, w, r), acc, e)
    }

    /// [`LtiPlant::advance_with_errors`] through the calls it stands for, looking the steps
    /// up (and computing them if need be); remembers the length if both its steps are cached
    /// afterwards.
    #[inline(never)]
    fn advance_with_errors_looked_up(
        &mut self,
        h: SimDuration,
        (u, w, r): (&[f64], &[f64], &[f64]),
        acc: &mut [f64],
        [e0, em, e1]: [&mut [f64]; 3],
    ) -> bool {
        let ns = h.as_nanos();
        let mid = ns % 2 == 0;
        let Buf { y, du, .. } = &mut self.buf;
        (self.kernels.errors)(
            &self.sys,
            self.x.as_slice(),
            u,
            r,
            e0,
            y.as_mut_slice(),
            du.as_mut_slice(),
        );
        if mid {
            let mut xm = std::mem::replace(&mut self.buf.xm, DVector::zeros(0));
            self.peek_into(SimDuration::from_nanos(ns / 2), u, w, &mut xm);
            let Buf { y, du, .. } = &mut self.buf;
            (self.kernels.errors)(
                &self.sys,
                xm.as_slice(),
                u,
                r,
                em,
                y.as_mut_slice(),
                du.as_mut_slice(),
            );
            self.buf.xm = xm;
        }
        self.advance(h, u, w, r, acc);
        let Buf { y, du, .. } = &mut self.buf;
        (self.kernels.errors)(
            &self.sys,
            self.x.as_slice(),
            u,
            r,
            e1,
            y.as_mut_slice(),
            du.as_mut_slice(),
        );
        // Whether the next interval of this length can skip the lookups: both its steps are
        // cached now (the full one with its weights if there are forms).
        let need_w = !self.forms.is_empty();
        let full = self
            .lookup(ns)
            .filter(|&i| !need_w || self.steps[i].w.is_some());
        let half = if mid { self.lookup(ns / 2) } else { None };
        if let Some(f) = full {
            if ns != 0 && (!mid || half.is_some()) {
                self.last = (ns, f as u32, half.map_or(NONE, |i| i as u32));
            }
        }
        mid
    }

    /// One step of `ns` nanoseconds with the held v already in `self.buf.v`.
    fn step(&mut self, ns: u64, r: &[f64], acc: &mut [f64]) {
        let i = self.ensure(ns, !self.forms.is_empty());
        (self.kernels.apply)(&self.steps[i], &mut self.x, &mut self.buf, r, acc);
    }

    /// The state `h` from now with u and w held, without moving the plant.
    pub fn peek(&mut self, h: SimDuration, u: &[f64], w: &[f64]) -> DVector<f64> {
        let mut out = DVector::zeros(self.x.len());
        self.peek_into(h, u, w, &mut out);
        out
    }

    /// [`LtiPlant::peek`] into `out` (n entries), without allocating; pieces as in
    /// [`LtiPlant::advance`].
    pub fn peek_into(&mut self, h: SimDuration, u: &[f64], w: &[f64], out: &mut DVector<f64>) {
        if h.is_zero() {
            out.copy_from(&self.x);
            return;
        }
        Self::held(&mut self.buf.v, u, w);
        let ns = h.as_nanos();
        if self.whole(ns) {
            let i = self.ensure(ns, false);
            (self.kernels.moved)(
                &self.steps[i],
                self.x.as_slice(),
                self.buf.v.as_slice(),
                out.as_mut_slice(),
                self.buf.gv.as_mut_slice(),
            );
            return;
        }
        out.copy_from(&self.x);
        let mut rest = ns;
        while rest != 0 {
            let bit = 1u64 << (63 - rest.leading_zeros());
            let i = self.ensure(bit, false);
            let Buf { v, gv, xn, .. } = &mut self.buf;
            (self.kernels.moved)(
                &self.steps[i],
                out.as_slice(),
                v.as_slice(),
                xn.as_mut_slice(),
                gv.as_mut_slice(),
            );
            out.copy_from(xn);
            rest &= !bit;
        }
    }

    fn held(v: &mut DVector<f64>, u: &[f64], w: &[f64]) {
        for (vi, x) in v.as_mut_slice().iter_mut().zip(u.iter().chain(w)) {
            *vi = *x;
        }
    }
}

#[cfg(test)]
mod tests;
