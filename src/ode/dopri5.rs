//! Dormand-Prince 5(4) (DOPRI5) with FSAL, the Hairer-Wanner PI step-size controller and the
//! 4th-order continuous extension.
//!
//! Sources: J. R. Dormand and P. J. Prince, "A family of embedded Runge-Kutta formulae",
//! J. Comput. Appl. Math. 6 (1980) 19-26 (the tableau); Hairer, Nørsett & Wanner, *Solving
//! ODEs I*, 2nd ed. 1993: section II.5 (the tableau, "DOPRI5"), II.4 (error norm, step-size
//! formula, starting step), II.6 (dense output); the PI controller of Gustafsson, Lundh &
//! Söderlind, BIT 28 (1988), as used in Hairer's `dopri5.f` (HNW II, section IV.2). Constant
//! names and default values follow `dopri5.f`. See `docs/ode.md`.

use super::{OdeError, OdeSystem, SegmentStats, StepParams, Workspace, all_finite, eval};
use nalgebra::DVector;

pub(crate) const C2: f64 = 1.0 / 5.0;
pub(crate) const C3: f64 = 3.0 / 10.0;
pub(crate) const C4: f64 = 4.0 / 5.0;
pub(crate) const C5: f64 = 8.0 / 9.0;

pub(crate) const A21: f64 = 1.0 / 5.0;
pub(crate) const A31: f64 = 3.0 / 40.0;
pub(crate) const A32: f64 = 9.0 / 40.0;
pub(crate) const A41: f64 = 44.0 / 45.0;
pub(crate) const A42: f64 = -56.0 / 15.0;
pub(crate) const A43: f64 = 32.0 / 9.0;
pub(crate) const A51: f64 = 19372.0 / 6561.0;
pub(crate) const A52: f64 = -25360.0 / 2187.0;
pub(crate) const A53: f64 = 64448.0 / 6561.0;
pub(crate) const A54: f64 = -212.0 / 729.0;
pub(crate) const A61: f64 = 9017.0 / 3168.0;
pub(crate) const A62: f64 = -355.0 / 33.0;
pub(crate) const A63: f64 = 46732.0 / 5247.0;
pub(crate) const A64: f64 = 49.0 / 176.0;
pub(crate) const A65: f64 = -5103.0 / 18656.0;
/// The 5th-order weights b_i (= a7i: FSAL).
pub(crate) const A71: f64 = 35.0 / 384.0;
pub(crate) const A73: f64 = 500.0 / 1113.0;
pub(crate) const A74: f64 = 125.0 / 192.0;
pub(crate) const A75: f64 = -2187.0 / 6784.0;
pub(crate) const A76: f64 = 11.0 / 84.0;

/// Error weights e_i = b_i - b̂_i (5th minus 4th order).
pub(crate) const E1: f64 = 71.0 / 57600.0;
pub(crate) const E3: f64 = -71.0 / 16695.0;
pub(crate) const E4: f64 = 71.0 / 1920.0;
pub(crate) const E5: f64 = -17253.0 / 339200.0;
pub(crate) const E6: f64 = 22.0 / 525.0;
pub(crate) const E7: f64 = -1.0 / 40.0;

/// Dense-output coefficients (Hairer's `dopri5.f`, after Dormand & Prince 1986 / Shampine 1986).
pub(crate) const D1: f64 = -12715105075.0 / 11282082432.0;
pub(crate) const D3: f64 = 87487479700.0 / 32700410799.0;
pub(crate) const D4: f64 = -10690763975.0 / 1880347072.0;
pub(crate) const D5: f64 = 701980252875.0 / 199316789632.0;
pub(crate) const D6: f64 = -1453857185.0 / 822651844.0;
pub(crate) const D7: f64 = 69997945.0 / 29380423.0;

/// Safety factor (`safe`).
pub(crate) const SAFE: f64 = 0.9;
/// Smallest step ratio h_new/h (`fac1`).
pub(crate) const FAC_MIN: f64 = 0.2;
/// Largest step ratio h_new/h (`fac2`).
pub(crate) const FAC_MAX: f64 = 10.0;
/// PI stabilisation exponent (`beta`).
pub(crate) const BETA: f64 = 0.04;
/// Exponent on the current error: 1/5 - 0.75 β (`expo1`).
pub(crate) const EXPO1: f64 = 0.2 - BETA * 0.75;
/// Initial and smallest remembered error (`facold`).
pub(crate) const ERR_OLD_INIT: f64 = 1e-4;
/// A step within this factor of the segment end is stretched to land on it (`1.01` in dopri5.f).
pub(crate) const STRETCH: f64 = 1.01;
/// Relative step floor: h_min = 10 ε max(|t|, 1 s) (dopri5.f: 0.1 |h| <= |t| uround).
pub(crate) const H_MIN_REL: f64 = 10.0 * f64::EPSILON;

/// The guard every adaptive step attempt passes through (shared by Dormand-Prince and
/// Rosenbrock): rejects a step size below the floor (a step shortened only to land on `t1` is
/// fine however small; the controller's own wish below the floor is not), enforces the attempt
/// budget, and stretches the step by up to `STRETCH` to land exactly on `t1`. Returns the step
/// `hs`, the new time and whether this is the segment's last step.
pub(crate) fn next_step(
    ws: &Workspace,
    t: f64,
    t1: f64,
    h: f64,
    attempts: &mut u64,
    nonfinite_last: bool,
) -> Result<(f64, f64, bool), OdeError> {
    let rem = t1 - t;
    let h_min = ws.h_min_s.max(H_MIN_REL * t.abs().max(1.0));
    if h < h_min && h < rem {
        return Err(if nonfinite_last {
            OdeError::NonFinite { t_s: t }
        } else {
            OdeError::StepSizeUnderflow { t_s: t, h_s: h }
        });
    }
    *attempts += 1;
    if *attempts > ws.max_steps {
        return Err(OdeError::TooManySteps { t_s: t });
    }
    let last = h * STRETCH >= rem;
    Ok(if last {
        (rem, t1, true)
    } else {
        (h, t + h, false)
    })
}

/// Scaled RMS norm of the error estimate (HNW I, section II.4):
/// sqrt(1/n Σ (err_i / (atol + rtol max(|x_i|, |x_new_i|)))^2).
fn error_norm(p: &StepParams, h: f64, x: &[f64], y_new: &[f64], k: &[DVector<f64>; 7]) -> f64 {
    let [k1, _, k3, k4, k5, k6, k7] = k;
    let mut sum = 0.0;
    for i in 0..x.len() {
        let e = h * (E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i] + E7 * k7[i]);
        let sk = p.atol + p.rtol * x[i].abs().max(y_new[i].abs());
        sum += (e / sk) * (e / sk);
    }
    (sum / x.len() as f64).sqrt()
}

/// Hairer's starting-step algorithm (HNW I, section II.4, "Starting step size"; `HINIT` in
/// dopri5.f, order 5). `k1` holds f(t0, x0); uses `y_stage` and `k2` as scratch; 1 rhs call.
fn initial_step<S: OdeSystem>(
    sys: &S,
    p: &StepParams,
    ws: &mut Workspace,
    t0: f64,
    x: &DVector<f64>,
    stats: &mut SegmentStats,
) -> f64 {
    let [k1, k2, ..] = &mut ws.k;
    let ys = &mut ws.y_stage;
    let (mut dnf, mut dny) = (0.0, 0.0);
    for i in 0..x.len() {
        let sk = p.atol + p.rtol * x[i].abs();
        dnf += (k1[i] / sk).powi(2);
        dny += (x[i] / sk).powi(2);
    }
    let mut h = if dnf <= 1e-10 || dny <= 1e-10 {
        1e-6
    } else {
        (dny / dnf).sqrt() * 0.01
    };
    h = h.min(p.h_max_s);
    for i in 0..x.len() {
        ys[i] = x[i] + h * k1[i];
    }
    eval(sys, t0 + h, ys, k2, stats);
    let mut der2 = 0.0;
    for i in 0..x.len() {
        let sk = p.atol + p.rtol * x[i].abs();
        der2 += ((k2[i] - k1[i]) / sk).powi(2);
    }
    let der2 = der2.sqrt() / h;
    if !der2.is_finite() {
        return h;
    }
    let der12 = der2.max(dnf.sqrt());
    let h1 = if der12 <= 1e-15 {
        1e-6f64.max(h * 1e-3)
    } else {
        (0.01 / der12).powf(1.0 / 5.0)
    };
    (100.0 * h).min(h1).min(p.h_max_s)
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
    let mut stats = SegmentStats::default();
    let n = x.len();
    // Inputs may have changed at the event that starts this segment: FSAL cannot carry k1 over.
    eval(sys, t0, x, &mut ws.k[0], &mut stats);
    if !all_finite(&ws.k[0]) {
        return Err(OdeError::NonFinite { t_s: t0 });
    }
    let mut h = match (ws.h_hint_s, p.h_init_s) {
        (Some(hint), _) => hint,
        (None, Some(h0)) => h0,
        (None, None) => initial_step(sys, p, ws, t0, x, &mut stats),
    }
    .min(p.h_max_s);

    let mut t = t0;
    let mut attempts: u64 = 0;
    let mut rejected_last = false;
    let mut nonfinite_last = false;
    let mut next_sample = 0usize;
    loop {
        let (hs, t_new, last) = next_step(ws, t, t1, h, &mut attempts, nonfinite_last)?;

        {
            let [k1, k2, k3, k4, k5, k6, k7] = &mut ws.k;
            let ys = &mut ws.y_stage;
            let yn = &mut ws.y_new;
            for i in 0..n {
                ys[i] = x[i] + hs * A21 * k1[i];
            }
            eval(sys, t + C2 * hs, ys, k2, &mut stats);
            for i in 0..n {
                ys[i] = x[i] + hs * (A31 * k1[i] + A32 * k2[i]);
            }
            eval(sys, t + C3 * hs, ys, k3, &mut stats);
            for i in 0..n {
                ys[i] = x[i] + hs * (A41 * k1[i] + A42 * k2[i] + A43 * k3[i]);
            }
            eval(sys, t + C4 * hs, ys, k4, &mut stats);
            for i in 0..n {
                ys[i] = x[i] + hs * (A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i]);
            }
            eval(sys, t + C5 * hs, ys, k5, &mut stats);
            for i in 0..n {
                ys[i] = x[i]
                    + hs * (A61 * k1[i] + A62 * k2[i] + A63 * k3[i] + A64 * k4[i] + A65 * k5[i]);
            }
            eval(sys, t_new, ys, k6, &mut stats);
            for i in 0..n {
                yn[i] = x[i]
                    + hs * (A71 * k1[i] + A73 * k3[i] + A74 * k4[i] + A75 * k5[i] + A76 * k6[i]);
            }
            eval(sys, t_new, yn, k7, &mut stats);
        }
        let err = if all_finite(&ws.y_new) && all_finite(&ws.k[6]) {
            error_norm(p, hs, x.as_slice(), ws.y_new.as_slice(), &ws.k)
        } else {
            f64::NAN
        };
        if !err.is_finite() {
            // Non-finite trial values: the step may have jumped into a region where the model
            // breaks down; retry with the largest allowed decrease.
            stats.rejected += 1;
            rejected_last = true;
            nonfinite_last = true;
            h = hs * FAC_MIN;
            continue;
        }
        nonfinite_last = false;
        let fac11 = err.powf(EXPO1);
        if err <= 1.0 {
            // PI controller (dopri5.f): fac = err^expo1 / err_old^beta, bounded, safety 0.9.
            let fac = (fac11 / ws.err_old.powf(BETA) / SAFE).clamp(1.0 / FAC_MAX, 1.0 / FAC_MIN);
            let mut h_new = hs / fac;
            if rejected_last {
                h_new = h_new.min(hs);
            }
            h_new = h_new.min(p.h_max_s);
            ws.err_old = err.max(ERR_OLD_INIT);
            stats.steps += 1;
            rejected_last = false;

            emit_samples(ws, t, hs, t_new, x, samples, &mut next_sample, observer);
            std::mem::swap(x, &mut ws.y_new);
            ws.k.swap(0, 6);
            t = t_new;
            if last {
                // The hint: the larger of the proposal after this step and the step planned
                // before it was shortened to land on t1.
                ws.h_hint_s = Some(if hs < h { h_new.max(h) } else { h_new });
                return Ok(stats);
            }
            h = h_new;
        } else {
            stats.rejected += 1;
            rejected_last = true;
            h = hs / (1.0 / FAC_MIN).min(fac11 / SAFE);
        }
    }
}

/// Calls the observer for every sample in (t, t_new], from the continuous extension
/// (HNW I, section II.6; `CONTD5` in dopri5.f), before `x` is overwritten:
/// u(θ) = x + θ (Δ + (1-θ) (B + θ (C + (1-θ) D))), with Δ = x_new - x, B = h k1 - Δ,
/// C = Δ - h k7 - B, D = h (d1 k1 + d3 k3 + d4 k4 + d5 k5 + d6 k6 + d7 k7).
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
    let [k1, _, k3, k4, k5, k6, k7] = &ws.k;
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
        let th1 = 1.0 - th;
        for i in 0..x.len() {
            let dy = yn[i] - x[i];
            let b = h * k1[i] - dy;
            let c = dy - h * k7[i] - b;
            let d =
                h * (D1 * k1[i] + D3 * k3[i] + D4 * k4[i] + D5 * k5[i] + D6 * k6[i] + D7 * k7[i]);
            out[i] = x[i] + th * (dy + th1 * (b + th * (c + th1 * d)));
        }
        observer(s, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const C: [f64; 7] = [0.0, C2, C3, C4, C5, 1.0, 1.0];
    const B: [f64; 7] = [A71, 0.0, A73, A74, A75, A76, 0.0];

    fn a() -> [[f64; 7]; 7] {
        let mut a = [[0.0; 7]; 7];
        a[1][0] = A21;
        a[2][..2].copy_from_slice(&[A31, A32]);
        a[3][..3].copy_from_slice(&[A41, A42, A43]);
        a[4][..4].copy_from_slice(&[A51, A52, A53, A54]);
        a[5][..5].copy_from_slice(&[A61, A62, A63, A64, A65]);
        a[6][..6].copy_from_slice(&B[..6]);
        a
    }

    #[test]
    fn rows_sum_to_nodes() {
        let a = a();
        for (i, row) in a.iter().enumerate() {
            let s: f64 = row.iter().sum();
            assert!((s - C[i]).abs() < 1e-14, "row {i}: {s} vs {}", C[i]);
        }
    }

    /// The order conditions up to order 5 for the weights b (HNW I, Table II.2.2), and up to
    /// order 4 for the embedded weights b - e.
    #[test]
    fn order_conditions_hold() {
        let a = a();
        let e = [E1, 0.0, E3, E4, E5, E6, E7];
        let bhat: Vec<f64> = (0..7).map(|i| B[i] - e[i]).collect();
        let ac = |i: usize| (0..7).map(|j| a[i][j] * C[j]).sum::<f64>();
        let ac2 = |i: usize| (0..7).map(|j| a[i][j] * C[j] * C[j]).sum::<f64>();
        let aac = |i: usize| (0..7).map(|j| a[i][j] * ac(j)).sum::<f64>();
        type Cond<'a> = (&'a str, Box<dyn Fn(&[f64]) -> f64 + 'a>, f64, bool);
        let conds: Vec<Cond> = vec![
            ("b", Box::new(|b| b.iter().sum()), 1.0, true),
            (
                "bc",
                Box::new(|b| (0..7).map(|i| b[i] * C[i]).sum()),
                0.5,
                true,
            ),
            (
                "bc2",
                Box::new(|b| (0..7).map(|i| b[i] * C[i].powi(2)).sum()),
                1.0 / 3.0,
                true,
            ),
            (
                "bac",
                Box::new(|b| (0..7).map(|i| b[i] * ac(i)).sum()),
                1.0 / 6.0,
                true,
            ),
            (
                "bc3",
                Box::new(|b| (0..7).map(|i| b[i] * C[i].powi(3)).sum()),
                0.25,
                true,
            ),
            (
                "bcac",
                Box::new(|b| (0..7).map(|i| b[i] * C[i] * ac(i)).sum()),
                1.0 / 8.0,
                true,
            ),
            (
                "bac2",
                Box::new(|b| (0..7).map(|i| b[i] * ac2(i)).sum()),
                1.0 / 12.0,
                true,
            ),
            (
                "baac",
                Box::new(|b| (0..7).map(|i| b[i] * aac(i)).sum()),
                1.0 / 24.0,
                true,
            ),
            (
                "bc4",
                Box::new(|b| (0..7).map(|i| b[i] * C[i].powi(4)).sum()),
                0.2,
                false,
            ),
            (
                "bc2ac",
                Box::new(|b| (0..7).map(|i| b[i] * C[i].powi(2) * ac(i)).sum()),
                0.1,
                false,
            ),
            (
                "bac^2",
                Box::new(|b| (0..7).map(|i| b[i] * ac(i).powi(2)).sum()),
                0.05,
                false,
            ),
            (
                "bcaac",
                Box::new(|b| (0..7).map(|i| b[i] * C[i] * aac(i)).sum()),
                1.0 / 30.0,
                false,
            ),
        ];
        for (name, f, want, embedded_too) in &conds {
            let got = f(&B);
            assert!(
                (got - want).abs() < 1e-14,
                "b fails {name}: {got} vs {want}"
            );
            if *embedded_too {
                let got = f(&bhat);
                assert!(
                    (got - want).abs() < 1e-14,
                    "b-hat fails {name}: {got} vs {want}"
                );
            }
        }
        // The embedded method is genuinely 4th order (not 5th): otherwise e would estimate nothing.
        let bc4_hat: f64 = (0..7).map(|i| bhat[i] * C[i].powi(4)).sum();
        assert!((bc4_hat - 0.2).abs() > 1e-6);
    }

    /// For a constant derivative every k_i equals f, so Δ = h f, B = C = 0 and the interpolant
    /// is x + θ h f + θ²(1-θ)² h f Σd: it is exact (as every consistent continuous extension
    /// must be) only if Σ d_i = 0. A mistyped d coefficient breaks this.
    #[test]
    fn dense_weights_are_consistent() {
        let s = D1 + D3 + D4 + D5 + D6 + D7;
        assert!(s.abs() < 1e-12, "{s}");
    }
}
