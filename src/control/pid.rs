//! The PID controller of Åström & Wittenmark, *Computer-Controlled Systems* (3rd ed.),
//! listing 8.1, as TrueTime's servo example (`pidcode.m`) computes it.
//!
//! With sampling interval h, gain K, integral time T_i, derivative time T_d, derivative filter
//! N, set-point weight b, limits u_min, u_max and tracking time T_t:
//!
//! ```text
//! P = K (b r − y)
//! D = a_d D + b_d (y_old − y),   a_d = T_d / (T_d + N h),  b_d = K T_d N / (T_d + N h)
//! v = P + I + D
//! u = sat(v, u_min, u_max)
//! I = I + b_i (r − y) + a_o (u − v),   b_i = K h / T_i,  a_o = h / T_t
//! y_old = y
//! ```
//!
//! Choices (documented in `docs/control-loops.md`):
//! - `y_old` starts at the first measurement, so the first derivative term is zero (TrueTime
//!   starts it at 0, which kicks D at the first sample whenever y(0) ≠ 0).
//! - Without T_i there is no integral action (b_i = 0); without T_t no tracking (a_o = 0), so a
//!   saturated PID without T_t winds up exactly as listing 8.1 with a_o = 0 would.
//! - h is the actual time since the previous sample (the nominal period at the first), so the
//!   coefficients follow an aperiodic sampler; with a periodic sampler it is the period.

use super::ControlError;
use super::law::ControlLaw;

/// PID parameters (seconds for the times).
#[derive(Clone, Debug, PartialEq)]
pub struct PidParams {
    /// Gain K.
    pub k: f64,
    /// Integral time T_i (None: no integral action).
    pub ti_s: Option<f64>,
    /// Derivative time T_d (0: no derivative action).
    pub td_s: f64,
    /// Derivative filter N (the derivative gain is limited to K N at high frequency).
    pub n: f64,
    /// Set-point weight b of the proportional term.
    pub b: f64,
    /// Lower control limit.
    pub u_min: f64,
    /// Upper control limit.
    pub u_max: f64,
    /// Anti-windup tracking time T_t (None: no tracking).
    pub tt_s: Option<f64>,
}

/// A PID controller (see the module doc).
#[derive(Clone, Debug, PartialEq)]
pub struct Pid {
    p: PidParams,
    i: f64,
    d: f64,
    y_old: Option<f64>,
}

impl Pid {
    /// Checks the parameters: K finite, T_i and T_t positive where given, T_d ≥ 0, N > 0,
    /// b finite, u_min < u_max.
    pub fn new(p: PidParams) -> Result<Pid, ControlError> {
        let finite = |what, value: f64| {
            if value.is_finite() {
                Ok(())
            } else {
                Err(ControlError::NotFinite { what, value })
            }
        };
        let positive = |what, value: f64| {
            if value > 0.0 && value.is_finite() {
                Ok(())
            } else {
                Err(ControlError::NotPositive { what, value })
            }
        };
        finite("k", p.k)?;
        finite("b", p.b)?;
        if let Some(ti) = p.ti_s {
            positive("ti", ti)?;
        }
        if let Some(tt) = p.tt_s {
            positive("tt", tt)?;
        }
        positive("n", p.n)?;
        if !(p.td_s >= 0.0 && p.td_s.is_finite()) {
            return Err(ControlError::Invalid(format!(
                "td must be zero or positive, got {}",
                p.td_s
            )));
        }
        if p.u_min.is_nan() || p.u_max.is_nan() || p.u_min >= p.u_max {
            return Err(ControlError::Invalid(format!(
                "u_min ({}) must be below u_max ({})",
                p.u_min, p.u_max
            )));
        }
        Ok(Pid {
            p,
            i: 0.0,
            d: 0.0,
            y_old: None,
        })
    }
    /// The integral state I.
    pub fn integral(&self) -> f64 {
        self.i
    }
    /// The derivative state D.
    pub fn derivative(&self) -> f64 {
        self.d
    }
}

impl ControlLaw for Pid {
    fn compute(&mut self, y: &[f64], r: &[f64], h: f64, u: &mut [f64]) {
        let p = &self.p;
        let (y, r) = (y[0], r[0]);
        let y_old = self.y_old.unwrap_or(y);
        let denom = p.td_s + p.n * h;
        let (ad, bd) = if p.td_s > 0.0 {
            (p.td_s / denom, p.k * p.td_s * p.n / denom)
        } else {
            (0.0, 0.0)
        };
        let bi = p.ti_s.map_or(0.0, |ti| p.k * h / ti);
        let ao = p.tt_s.map_or(0.0, |tt| h / tt);
        let prop = p.k * (p.b * r - y);
        self.d = ad * self.d + bd * (y_old - y);
        let v = prop + self.i + self.d;
        let out = v.clamp(p.u_min, p.u_max);
        u[0] = out;
        self.i += bi * (r - y) + ao * (out - v);
        self.y_old = Some(y);
    }
    fn measurements(&self) -> usize {
        1
    }
    fn controls(&self) -> usize {
        1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn servo() -> PidParams {
        // TrueTime's servo example.
        PidParams {
            k: 0.96,
            ti_s: Some(0.12),
            td_s: 0.049,
            n: 10.0,
            b: 0.5,
            u_min: f64::NEG_INFINITY,
            u_max: f64::INFINITY,
            tt_s: None,
        }
    }

    #[test]
    fn three_samples_follow_listing_8_1_by_hand() {
        let h = 0.006;
        let mut pid = Pid::new(servo()).unwrap();
        let (k, ti, td, n, b) = (0.96, 0.12, 0.049, 10.0, 0.5);
        let ad = td / (td + n * h);
        let bd = k * td * n / (td + n * h);
        let bi = k * h / ti;
        let (mut i, mut d, mut y_old) = (0.0, 0.0, 0.2);
        for (y, r) in [(0.2, 1.0), (0.25, 1.0), (0.4, -1.0)] {
            let mut u = [0.0];
            pid.compute(&[y], &[r], h, &mut u);
            d = ad * d + bd * (y_old - y);
            let want = k * (b * r - y) + i + d;
            i += bi * (r - y);
            y_old = y;
            assert!((u[0] - want).abs() < 1e-15, "{} {want}", u[0]);
        }
        assert!((pid.integral() - i).abs() < 1e-15);
    }

    #[test]
    fn the_first_sample_has_no_derivative_kick() {
        let mut pid = Pid::new(servo()).unwrap();
        let mut u = [0.0];
        pid.compute(&[3.0], &[3.0], 0.006, &mut u);
        assert_eq!(pid.derivative(), 0.0);
        assert!((u[0] - 0.96 * (0.5 * 3.0 - 3.0)).abs() < 1e-15);
    }

    #[test]
    fn tracking_holds_the_integrator_at_its_fixed_point_under_saturation() {
        // P only through I: K = 1, b = 1, y = 0, r = 1, u_max = 0.5, no derivative. With
        // tracking the recursion I⁺ = I + b_i + a_o (u_max − (1 + I)) has the fixed point
        // I* = u_max − 1 + b_i / a_o; without it I grows by b_i every sample.
        let h = 0.01;
        let mk = |tt| {
            Pid::new(PidParams {
                k: 1.0,
                ti_s: Some(0.1),
                td_s: 0.0,
                n: 10.0,
                b: 1.0,
                u_min: -0.5,
                u_max: 0.5,
                tt_s: tt,
            })
            .unwrap()
        };
        let (bi, ao) = (h / 0.1, h / 0.05);
        let mut with = mk(Some(0.05));
        let mut without = mk(None);
        let mut u = [0.0];
        for _ in 0..2000 {
            with.compute(&[0.0], &[1.0], h, &mut u);
            assert_eq!(u[0], 0.5);
            without.compute(&[0.0], &[1.0], h, &mut u);
        }
        let fixed = 0.5 - 1.0 + bi / ao;
        assert!(
            (with.integral() - fixed).abs() < 1e-12,
            "{}",
            with.integral()
        );
        assert!((without.integral() - 2000.0 * bi).abs() < 1e-9);
    }

    #[test]
    fn bad_parameters_are_refused() {
        let mut p = servo();
        p.ti_s = Some(0.0);
        assert!(matches!(
            Pid::new(p),
            Err(ControlError::NotPositive { what: "ti", .. })
        ));
        let mut p = servo();
        p.u_min = 1.0;
        p.u_max = 1.0;
        assert!(Pid::new(p).is_err());
        let mut p = servo();
        p.td_s = -0.1;
        assert!(Pid::new(p).is_err());
    }
}
