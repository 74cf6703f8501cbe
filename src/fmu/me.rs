//! Model Exchange: kairos integrates z = [x; J, e₁², …; |e₁|, …], the FMU's continuous states
//! with the running integrals of the loop cost and of each output's squared and absolute
//! error, by Dormand-Prince 5(4) (the tableau of [`crate::ode`], `docs/ode.md`) with its
//! fourth-order dense output. The error norm covers x and the cost and squared-error
//! integrals (rtol = `tolerance`, atol = [`super::ATOL`]); the absolute errors ride along.
//!
//! After each accepted step the event indicators are evaluated at its end: if one changed
//! sign ((z > 0) differs), the crossing is bracketed by bisection on the dense output to
//! [`super::EVENT_TIME_TOL_S`] and the step is cut at the bracket's end, where the event is
//! handled (event mode, the event iteration, continuous states read back); otherwise
//! `completedIntegratorStep` is called, and a step event handled if it asks. Time events
//! (`nextEventTime`) end the integration exactly at their instant. The step size is carried
//! from one advance to the next; every event and every advance restarts the first stage.

use crate::ode::dopri5::*;

use super::{FmuError, FmuPlant};

/// Buffers of the integrator (no allocation per step).
pub(super) struct Work {
    k: [Vec<f64>; 7],
    z: Vec<f64>,
    z_new: Vec<f64>,
    z_stage: Vec<f64>,
    ind: Vec<f64>,
    ind_new: Vec<f64>,
    y: Vec<f64>,
    f: Vec<f64>,
}

impl Work {
    pub(super) fn new(n: usize, indicators: usize, q: usize) -> Work {
        let d = n + 1 + 2 * q;
        let v = |k| vec![0.0; k];
        Work {
            k: [v(d), v(d), v(d), v(d), v(d), v(d), v(d)],
            z: v(d),
            z_new: v(d),
            z_stage: v(d),
            ind: v(indicators),
            ind_new: v(indicators),
            y: v(q),
            f: v(1 + 2 * q),
        }
    }
}

/// dz/dt at (t, z) into `dz`.
pub(super) fn rhs(
    p: &mut FmuPlant,
    t: f64,
    z: &[f64],
    dz: &mut [f64],
    u: &[f64],
    r: &[f64],
) -> Result<(), FmuError> {
    let n = p.n;
    p.stats.rhs_calls += 1;
    p.inst.set_time(t)?;
    p.inst.set_states(&z[..n])?;
    p.inst.get_derivatives(&mut dz[..n])?;
    p.inst.get_real(&p.outputs, &mut p.me.y)?;
    FmuPlant::integrand(&p.w, &z[..n], &p.me.y, u, r, &mut p.me.f);
    dz[n..].copy_from_slice(&p.me.f);
    if !dz.iter().all(|v| v.is_finite()) {
        return Err(FmuError::NotFinite { t });
    }
    Ok(())
}

/// The dense output at θ ∈ [0, 1] of the step of length h from z (k and z_new the step's).
fn dense(w: &mut Work, h: f64, th: f64) {
    let [k1, _, k3, k4, k5, k6, k7] = &w.k;
    let th1 = 1.0 - th;
    for i in 0..w.z.len() {
        let dy = w.z_new[i] - w.z[i];
        let b = h * k1[i] - dy;
        let c = dy - h * k7[i] - b;
        let d = h * (D1 * k1[i] + D3 * k3[i] + D4 * k4[i] + D5 * k5[i] + D6 * k6[i] + D7 * k7[i]);
        w.z_stage[i] = w.z[i] + th * (dy + th1 * (b + th * (c + th1 * d)));
    }
}

fn crossed(a: &[f64], b: &[f64]) -> bool {
    a.iter().zip(b).any(|(x, y)| (*x > 0.0) != (*y > 0.0))
}

/// Event mode at (t, z): the event iteration, the states read back if they changed, the
/// next time event; back to continuous time.
fn event(p: &mut FmuPlant, t: f64) -> Result<(), FmuError> {
    let n = p.n;
    p.inst.set_time(t)?;
    p.inst.set_states(&p.me.z[..n])?;
    p.inst.enter_event_mode()?;
    let ev = p.inst.event_iteration()?;
    if ev.terminate {
        return Err(FmuError::Terminated);
    }
    p.inst.enter_continuous()?;
    if ev.values_changed {
        let mut x = vec![0.0; n];
        p.inst.get_states(&mut x)?;
        p.me.z[..n].copy_from_slice(&x);
    }
    // A next event not after now would stop time: it is ignored.
    p.next_event = ev.next_time.filter(|te| *te > t);
    Ok(())
}

/// The first stage and the indicators at (t, z).
fn restart(p: &mut FmuPlant, t: f64, u: &[f64], r: &[f64]) -> Result<(), FmuError> {
    let z = std::mem::take(&mut p.me.z);
    let mut k1 = std::mem::take(&mut p.me.k[0]);
    let res = rhs(p, t, &z, &mut k1, u, r);
    p.me.z = z;
    p.me.k[0] = k1;
    res?;
    Ok(p.inst.get_indicators(&mut p.me.ind)?)
}

/// Advances to `t1` (see the module doc).
pub(super) fn advance(
    p: &mut FmuPlant,
    t1: f64,
    u: &[f64],
    r: &[f64],
    acc: &mut [f64],
    iae: &mut [f64],
) -> Result<(), FmuError> {
    let (n, q) = (p.n, p.q);
    p.me.z[..n].copy_from_slice(&p.x);
    p.me.z[n..n + 1 + q].copy_from_slice(acc);
    p.me.z[n + 1 + q..].copy_from_slice(iae);
    let mut t = p.t;
    let res = (|| {
        while t < t1 {
            let tb = match p.next_event {
                Some(te) if te <= t1 => te,
                _ => t1,
            };
            if tb > t {
                integrate(p, &mut t, tb, u, r)?;
            }
            if p.next_event == Some(tb) && t == tb {
                p.stats.time_events += 1;
                event(p, t)?;
            }
        }
        Ok(())
    })();
    p.t = t;
    p.x.copy_from_slice(&p.me.z[..n]);
    acc.copy_from_slice(&p.me.z[n..n + 1 + q]);
    iae.copy_from_slice(&p.me.z[n + 1 + q..]);
    res
}

/// Integrates from `t` to `tb` with no time event between, handling state and step events.
fn integrate(p: &mut FmuPlant, t: &mut f64, tb: f64, u: &[f64], r: &[f64]) -> Result<(), FmuError> {
    let (n, q) = (p.n, p.q);
    let d = n + 1 + 2 * q;
    let controlled = n + 1 + q;
    let rtol = p.rtol;
    restart(p, *t, u, r)?;
    let mut h = p.h.unwrap_or(1e-3).min(tb - *t);
    let mut attempts = 0u64;
    let mut rejected_last = false;
    let mut ks = std::mem::take(&mut p.me.k);
    let res = (|| {
        loop {
            attempts += 1;
            if attempts > super::MAX_STEPS {
                return Err(FmuError::TooManySteps { t: tb });
            }
            let rem = tb - *t;
            let last = h * STRETCH >= rem;
            let (hs, t_new) = if last { (rem, tb) } else { (h, *t + h) };
            if hs < H_MIN_REL * t.abs().max(1.0) && !last {
                return Err(FmuError::StepTooSmall { h: hs, t: *t });
            }
            for (s, (c, a)) in [
                (C2, &[A21][..]),
                (C3, &[A31, A32][..]),
                (C4, &[A41, A42, A43][..]),
                (C5, &[A51, A52, A53, A54][..]),
                (1.0, &[A61, A62, A63, A64, A65][..]),
                (1.0, &[A71, 0.0, A73, A74, A75, A76][..]),
            ]
            .into_iter()
            .enumerate()
            {
                let mut stage = std::mem::take(&mut p.me.z_stage);
                for i in 0..d {
                    let mut acc = 0.0;
                    for (j, aj) in a.iter().enumerate() {
                        acc += aj * ks[j][i];
                    }
                    stage[i] = p.me.z[i] + hs * acc;
                }
                let tc = if s >= 4 { t_new } else { *t + c * hs };
                let mut out = std::mem::take(&mut ks[s + 1]);
                let res = rhs(p, tc, &stage, &mut out, u, r);
                ks[s + 1] = out;
                if s == 5 {
                    p.me.z_new.copy_from_slice(&stage);
                }
                p.me.z_stage = stage;
                res?;
            }
            // The error estimate over x and the cost and squared-error integrals.
            let mut sum = 0.0;
            #[allow(clippy::needless_range_loop)] // i indexes z, z_new and seven stages
            for i in 0..controlled {
                let e = hs
                    * (E1 * ks[0][i]
                        + E3 * ks[2][i]
                        + E4 * ks[3][i]
                        + E5 * ks[4][i]
                        + E6 * ks[5][i]
                        + E7 * ks[6][i]);
                let sk = super::ATOL + rtol * p.me.z[i].abs().max(p.me.z_new[i].abs());
                sum += (e / sk) * (e / sk);
            }
            let err = (sum / controlled as f64).sqrt();
            if !err.is_finite() {
                return Err(FmuError::ErrorEstimate { t: *t });
            }
            let fac = if err == 0.0 {
                FAC_MAX
            } else {
                (SAFE * err.powf(-0.2)).clamp(FAC_MIN, FAC_MAX)
            };
            if err > 1.0 {
                p.stats.rejected += 1;
                rejected_last = true;
                h = hs * fac.min(1.0);
                continue;
            }
            p.stats.steps += 1;
            let h_next = if rejected_last { hs } else { hs * fac };
            rejected_last = false;
            // The FMU is at (t_new, z_new): the last stage was evaluated there.
            let mut ind_new = std::mem::take(&mut p.me.ind_new);
            let got = p.inst.get_indicators(&mut ind_new);
            p.me.ind_new = ind_new;
            got?;
            if crossed(&p.me.ind, &p.me.ind_new) {
                p.me.k = std::mem::take(&mut ks);
                let (mut lo, mut hi) = (0.0f64, 1.0f64);
                for _ in 0..64 {
                    if (hi - lo) * hs <= super::EVENT_TIME_TOL_S {
                        break;
                    }
                    let mid = 0.5 * (lo + hi);
                    dense(&mut p.me, hs, mid);
                    p.inst.set_time(*t + mid * hs)?;
                    p.inst.set_states(&p.me.z_stage[..n])?;
                    let mut zm = std::mem::take(&mut p.me.ind_new);
                    let got = p.inst.get_indicators(&mut zm);
                    let c = crossed(&p.me.ind, &zm);
                    p.me.ind_new = zm;
                    got?;
                    if c {
                        hi = mid;
                    } else {
                        lo = mid;
                    }
                }
                if hi < 1.0 {
                    dense(&mut p.me, hs, hi);
                    let (z, zs) = (&mut p.me.z, &p.me.z_stage);
                    z.copy_from_slice(zs);
                    *t += hi * hs;
                } else {
                    let (z, zn) = (&mut p.me.z, &p.me.z_new);
                    z.copy_from_slice(zn);
                    *t = t_new;
                }
                ks = std::mem::take(&mut p.me.k);
                p.stats.state_events += 1;
                event(p, *t)?;
                p.me.k = std::mem::take(&mut ks);
                restart(p, *t, u, r)?;
                ks = std::mem::take(&mut p.me.k);
                h = h_next.min((tb - *t).max(0.0)).max(f64::MIN_POSITIVE);
                if *t >= tb {
                    return Ok(());
                }
                continue;
            }
            std::mem::swap(&mut p.me.z, &mut p.me.z_new);
            std::mem::swap(&mut p.me.ind, &mut p.me.ind_new);
            ks.swap(0, 6);
            *t = t_new;
            let (enter, term) = p.inst.completed_step()?;
            if term {
                return Err(FmuError::Terminated);
            }
            if enter {
                p.stats.step_events += 1;
                event(p, *t)?;
                p.me.k = std::mem::take(&mut ks);
                restart(p, *t, u, r)?;
                ks = std::mem::take(&mut p.me.k);
            }
            h = h_next;
            if last {
                return Ok(());
            }
        }
    })();
    p.me.k = ks;
    // The carried step: the last proposal, not a final step shortened to hit tb.
    p.h = Some(h.max(1e-9));
    res
}
