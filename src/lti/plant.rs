//! An LTI plant advanced exactly between events ([`LtiPlant`]): its state, its quadratic
//! forms' integrals, and the cache of interval matrices, shared between plants of the same
//! system ([`StepMemo`]).

use nalgebra::{DMatrix, DVector};

use super::kernels::{Buf, Kernels, NONE, Step, Transition, Weights, held};
use super::system::{Lti, LtiError, QuadraticCost};
use super::{CACHE_ENTRIES, MAX_EXP_NORM, SEEN_ENTRIES};
use crate::hash::{IntMap, IntSet};
use crate::time::SimDuration;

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
    pub(super) fn step_matrices(&self, ns: u64) -> Option<Transition> {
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
        let e = guarded_exp(self.generator() * h);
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
            let eb = guarded_exp(big * h);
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
    /// in decreasing order (the rule of `whole`); both are exact in exact arithmetic
    /// (Φ(a + b) = Φ(b) Φ(a), and the cost of [0, a + b] is the cost of [0, a] plus that of
    /// [a, a + b] from the state at a).
    pub fn advance(&mut self, h: SimDuration, u: &[f64], w: &[f64], r: &[f64], acc: &mut [f64]) {
        assert_eq!(u.len(), self.sys.inputs(), "u has one entry per input");
        assert_eq!(w.len(), self.sys.disturbances(), "w per disturbance input");
        assert_eq!(acc.len(), self.forms.len(), "one accumulator per form");
        if h.is_zero() {
            return;
        }
        held(&mut self.buf.v, u, w);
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
        held(&mut self.buf.v, u, w);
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
}

/// `e^M`, or a matrix of NaN when the 1-norm of `M` is not finite or exceeds [`MAX_EXP_NORM`]
/// (where nalgebra's exponential would panic or not return; the NaN reaches the run's
/// finiteness check).
fn guarded_exp(m: DMatrix<f64>) -> DMatrix<f64> {
    let norm = m
        .column_iter()
        .map(|c| c.iter().map(|x| x.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    // f64::max skips NaN, so the entries are tested for finiteness as well as the norm.
    if norm > MAX_EXP_NORM || m.iter().any(|x| !x.is_finite()) {
        return DMatrix::from_element(m.nrows(), m.ncols(), f64::NAN);
    }
    m.exp()
}
