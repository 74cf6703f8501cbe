//! The arithmetic of one step over an interval of cached length: the matrices of a length
//! ([`Step`]), the scratch ([`Buf`]), and the kernels that apply them ([`Shape`]), written
//! once for any shape ([`Dyn`]) and once for shapes fixed at compile time ([`Fixed`]), chosen
//! per plant as function pointers ([`Kernels`]).

use nalgebra::{DMatrix, DVector};

use super::arith::{affine_into, dot, mat_vec, mv};
use super::system::Lti;
#[cfg(doc)]
use super::{LtiPlant, StepMemo};

pub(super) type Transition = std::sync::Arc<(DMatrix<f64>, DMatrix<f64>)>;
/// W(h) of every quadratic form, for one interval length.
pub(super) type Weights = std::sync::Arc<Vec<DMatrix<f64>>>;

/// The matrices of one interval length.
///
/// The matrices are behind `Arc`s: plants that share a [`StepMemo`] hold the memo's own
/// matrices, not copies, so many loops stepping over the same interval lengths read one set
/// of matrices (they stay in cache) instead of one set each.
#[derive(Clone, Debug)]
pub(super) struct Step {
    /// (e^{A h}, ∫_0^h e^{A s} ds [B G]).
    pub(super) transition: Transition,
    /// W(h) over z = [x; u; w; r], one per quadratic form; computed on first use (a state
    /// [`LtiPlant::peek`]ed at an interval never advanced over needs none).
    pub(super) w: Option<Weights>,
}

impl Step {
    /// e^{A h}.
    #[inline(always)]
    pub(super) fn phi(&self) -> &DMatrix<f64> {
        &self.transition.0
    }
    /// ∫_0^h e^{A s} ds [B G].
    #[inline(always)]
    pub(super) fn gamma(&self) -> &DMatrix<f64> {
        &self.transition.1
    }
}

/// No step: an empty slot of [`LtiPlant`]'s `pow2` or `last`.
pub(super) const NONE: u32 = u32::MAX;

/// Scratch of the kernels (no allocation per step).
#[derive(Clone, Debug)]
pub(super) struct Buf {
    /// v = [u; w] (m + p).
    pub(super) v: DVector<f64>,
    /// z = [x; v; r] and W z (n + m + p + q).
    pub(super) z: DVector<f64>,
    pub(super) wz: DVector<f64>,
    /// Γ v, the next x and the midpoint state (n).
    pub(super) gv: DVector<f64>,
    pub(super) xn: DVector<f64>,
    pub(super) xm: DVector<f64>,
    /// C x and D u (q).
    pub(super) y: DVector<f64>,
    pub(super) du: DVector<f64>,
}

/// The arithmetic of a step, written once for any shape ([`Dyn`]) and once for shapes fixed at
/// compile time ([`Fixed`]); both do the same floating-point operations in the same order.
pub(super) trait Shape {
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
        held(&mut buf.v, u, w);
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

/// n states, m inputs, p disturbance inputs, k = m + p held values, q outputs and
/// z = n + k + q entries of z, all known at compile time (for the small shapes of control
/// loops: the loops unroll, the values stay in registers, the bounds checks fold).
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
pub(super) struct Kernels {
    pub(super) apply: fn(&Step, &mut DVector<f64>, &mut Buf, &[f64], &mut [f64]),
    pub(super) moved: fn(&Step, &[f64], &[f64], &mut [f64], &mut [f64]),
    pub(super) errors: fn(&Lti, &[f64], &[f64], &[f64], &mut [f64], &mut [f64], &mut [f64]),
    pub(super) output: fn(&Lti, &[f64], &[f64], &mut [f64], &mut [f64]),
    pub(super) segment: fn(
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
    pub(super) fn for_shape(n: usize, m: usize, p: usize, q: usize) -> Kernels {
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

/// v = [u; w] into `v` (m + p entries).
pub(super) fn held(v: &mut DVector<f64>, u: &[f64], w: &[f64]) {
    for (vi, x) in v.as_mut_slice().iter_mut().zip(u.iter().chain(w)) {
        *vi = *x;
    }
}
