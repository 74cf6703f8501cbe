//! Desired joint trajectories `y_d(t)` with their analytic first and second derivatives, as
//! needed by the local controller (31)-(32) (A4: `y_d` bounded and twice differentiable).
//!
//! Time enters as `t_s: f64` seconds (the ODE boundary); every time *parameter* (a period, a
//! step instant, a knot) is a [`SimDuration`] written like `"5 s"` in scenario files.
//!
//! ## Non-smooth trajectories
//! [`Trajectory::Step`] and [`Trajectory::PiecewiseLinear`] are not twice differentiable and so
//! violate A4. Their derivatives are returned *between* the breakpoints only: a step has zero
//! velocity and acceleration everywhere, a piecewise-linear trajectory has the slope of the
//! current segment as velocity and zero acceleration. The Dirac impulses at the breakpoints are
//! ignored (not integrable by an ODE solver anyway); the tracking error `e` and `s` therefore jump
//! at a breakpoint instead of being driven by an impulse. At a breakpoint itself the right-hand
//! segment applies (intervals are `[t_k, t_{k+1})`).
//!
//! ```
//! use kairos::control::trajectory::Trajectory;
//! let t: Trajectory = toml::from_str(
//!     "kind = \"sine\"\namplitude = 0.5\nperiod = \"5 s\"\noffset = 0.17\n").unwrap();
//! let (p, v, a) = t.eval(0.0);
//! assert!((p - 0.17).abs() < 1e-15);
//! assert!((v - 0.5 * 2.0 * std::f64::consts::PI / 5.0).abs() < 1e-12);
//! assert!(a.abs() < 1e-12);
//! ```

use crate::time::SimDuration;
use nalgebra::DVector;
use serde::Deserialize;
use std::f64::consts::PI;

/// One knot of a piecewise-linear trajectory.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Knot {
    /// Instant of the knot, from the start of the run.
    pub at: SimDuration,
    /// Position at the knot (rad for a revolute joint).
    pub value: f64,
}

/// A desired trajectory of one joint. Positions in the joint's unit (rad), time in seconds.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(
    tag = "kind",
    rename_all = "snake_case",
    deny_unknown_fields,
    try_from = "TrajectoryRaw"
)]
pub enum Trajectory {
    /// `y_d(t) = value`.
    Constant {
        /// The constant position.
        value: f64,
    },
    /// `y_d(t) = offset + amplitude * sin(2 pi t / period + phase_rad)` (the paper's
    /// `y_d2 = 0.17 + 0.5 sin(2 pi t / 5)` has offset 0.17, amplitude 0.5, period 5 s).
    Sine {
        /// Amplitude.
        amplitude: f64,
        /// Period (must be non-zero).
        period: SimDuration,
        /// Offset added to the sine (default 0).
        offset: f64,
        /// Phase at `t = 0`, in radians (default 0).
        phase_rad: f64,
    },
    /// `y_d(t) = before` for `t < at`, `after` for `t >= at`; derivatives zero (impulses ignored).
    Step {
        /// Position before the step.
        before: f64,
        /// Position from the step on.
        after: f64,
        /// Instant of the step.
        at: SimDuration,
    },
    /// Linear interpolation between knots (strictly increasing instants, at least one knot);
    /// constant before the first and after the last knot; acceleration zero (impulses ignored).
    PiecewiseLinear {
        /// The knots.
        knots: Vec<Knot>,
    },
    /// `offset + amplitude` over the first half of each period, `offset − amplitude` over the
    /// second (`[k T, k T + T/2)` and `[k T + T/2, (k + 1) T)`); derivatives zero (impulses
    /// ignored). TrueTime's servo example uses such a reference.
    Square {
        /// Half the peak-to-peak swing.
        amplitude: f64,
        /// Period T (a positive, even number of nanoseconds, so that T/2 is exact).
        period: SimDuration,
        /// Mean value (default 0).
        offset: f64,
    },
}

/// The serde form of [`Trajectory`] (checked by `TryFrom`); its schema is the trajectory's.
#[derive(Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
enum TrajectoryRaw {
    /// `y_d(t) = value`.
    Constant {
        /// The constant position (rad for a revolute joint).
        value: f64,
    },
    /// `y_d(t) = offset + amplitude * sin(2 pi t / period + phase_rad)` (the paper's
    /// `y_d2 = 0.17 + 0.5 sin(2 pi t / 5)`: offset 0.17, amplitude 0.5, period "5 s").
    Sine {
        /// Amplitude (rad).
        amplitude: f64,
        /// Period (must be non-zero).
        period: SimDuration,
        /// Offset added to the sine (rad, default 0).
        #[serde(default)]
        offset: f64,
        /// Phase at `t = 0`, in radians (default 0).
        #[serde(default)]
        phase_rad: f64,
    },
    /// `y_d(t) = before` for `t < at`, `after` for `t >= at`; derivatives zero.
    Step {
        /// Position before the step (rad).
        before: f64,
        /// Position from the step on (rad).
        after: f64,
        /// Instant of the step.
        at: SimDuration,
    },
    /// Linear interpolation between knots (strictly increasing instants, at least one knot);
    /// constant before the first and after the last knot.
    PiecewiseLinear {
        /// The knots: `knots = [{ at = "0 s", value = 0.0 }, ...]`.
        knots: Vec<Knot>,
    },
    /// `offset + amplitude` over the first half of each period, `offset − amplitude` over the
    /// second; derivatives zero.
    Square {
        /// Half the peak-to-peak swing.
        amplitude: f64,
        /// Period (a positive, even number of nanoseconds).
        period: SimDuration,
        /// Mean value (default 0).
        #[serde(default)]
        offset: f64,
    },
}

/// Why a trajectory is invalid ([`Trajectory::validate`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// A NaN or infinite parameter.
    #[error("trajectory {what} must be finite, got {value}")]
    NotFinite {
        /// The parameter.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// A sine of period zero.
    #[error("sine trajectory period must be non-zero")]
    SinePeriod,
    /// A piecewise-linear trajectory without knots.
    #[error("piecewise-linear trajectory needs at least one knot")]
    NoKnots,
    /// Two knots out of order, or at one instant.
    #[error(
        "piecewise-linear knots must have strictly increasing instants ({before} then {after})"
    )]
    KnotOrder {
        /// The earlier knot's instant.
        before: SimDuration,
        /// The next knot's instant.
        after: SimDuration,
    },
    /// A square wave whose half period is not a whole number of nanoseconds.
    #[error(
        "square trajectory period must be a positive, even number of nanoseconds (so that the half period is exact), got {period}"
    )]
    SquarePeriod {
        /// The period.
        period: SimDuration,
    },
}

/// An invalid trajectory of one joint ([`JointTrajectories::validate`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("joint {joint}: {source}")]
pub struct JointTrajectoryError {
    /// The joint (from 0).
    pub joint: usize,
    /// Why.
    pub source: TrajectoryError,
}

impl TryFrom<TrajectoryRaw> for Trajectory {
    type Error = TrajectoryError;
    fn try_from(raw: TrajectoryRaw) -> Result<Self, TrajectoryError> {
        let t = match raw {
            TrajectoryRaw::Constant { value } => Trajectory::Constant { value },
            TrajectoryRaw::Sine {
                amplitude,
                period,
                offset,
                phase_rad,
            } => Trajectory::Sine {
                amplitude,
                period,
                offset,
                phase_rad,
            },
            TrajectoryRaw::Step { before, after, at } => Trajectory::Step { before, after, at },
            TrajectoryRaw::PiecewiseLinear { knots } => Trajectory::PiecewiseLinear { knots },
            TrajectoryRaw::Square {
                amplitude,
                period,
                offset,
            } => Trajectory::Square {
                amplitude,
                period,
                offset,
            },
        };
        t.validate()?;
        Ok(t)
    }
}

impl Trajectory {
    /// Checks the invariants (finite values, non-zero period, strictly increasing knots).
    /// Deserialisation calls this; call it yourself for trajectories built in code.
    pub fn validate(&self) -> Result<(), TrajectoryError> {
        let finite = |x: f64, what: &'static str| {
            if x.is_finite() {
                Ok(())
            } else {
                Err(TrajectoryError::NotFinite { what, value: x })
            }
        };
        match self {
            Trajectory::Constant { value } => finite(*value, "value"),
            Trajectory::Sine {
                amplitude,
                period,
                offset,
                phase_rad,
            } => {
                finite(*amplitude, "amplitude")?;
                finite(*offset, "offset")?;
                finite(*phase_rad, "phase_rad")?;
                if period.is_zero() {
                    return Err(TrajectoryError::SinePeriod);
                }
                Ok(())
            }
            Trajectory::Step { before, after, .. } => {
                finite(*before, "before")?;
                finite(*after, "after")
            }
            Trajectory::PiecewiseLinear { knots } => {
                if knots.is_empty() {
                    return Err(TrajectoryError::NoKnots);
                }
                for k in knots {
                    finite(k.value, "knot value")?;
                }
                for w in knots.windows(2) {
                    if w[1].at <= w[0].at {
                        return Err(TrajectoryError::KnotOrder {
                            before: w[0].at,
                            after: w[1].at,
                        });
                    }
                }
                Ok(())
            }
            Trajectory::Square {
                amplitude,
                period,
                offset,
            } => {
                finite(*amplitude, "amplitude")?;
                finite(*offset, "offset")?;
                if period.is_zero() || period.as_nanos() % 2 != 0 {
                    return Err(TrajectoryError::SquarePeriod { period: *period });
                }
                Ok(())
            }
        }
    }

    /// The value at the instant `t_ns` (nanoseconds): for the piecewise-constant kinds (`step`,
    /// `square`) decided in integer arithmetic, so the switch happens exactly at its instant;
    /// the others as [`Trajectory::eval`].
    pub fn value_at_ns(&self, t_ns: u64) -> f64 {
        match self {
            Trajectory::Step { before, after, at } => {
                if t_ns < at.as_nanos() {
                    *before
                } else {
                    *after
                }
            }
            Trajectory::Square {
                amplitude,
                period,
                offset,
            } => {
                if t_ns % period.as_nanos() < period.as_nanos() / 2 {
                    offset + amplitude
                } else {
                    offset - amplitude
                }
            }
            _ => self.eval(t_ns as f64 / 1e9).0,
        }
    }

    /// For the piecewise-constant kinds (`constant`, `step`, `square`): the first instant after
    /// `t_ns` at which the value may change (`None`: never). The continuous kinds (`sine`,
    /// `piecewise_linear`) return `None` as well; [`Trajectory::is_piecewise_constant`] tells
    /// them apart.
    pub fn next_switch_after_ns(&self, t_ns: u64) -> Option<u64> {
        match self {
            Trajectory::Step { at, .. } => (t_ns < at.as_nanos()).then_some(at.as_nanos()),
            Trajectory::Square { period, .. } => {
                let half = period.as_nanos() / 2;
                (t_ns / half).checked_add(1)?.checked_mul(half)
            }
            _ => None,
        }
    }

    /// `true` for `constant`, `step` and `square`.
    pub fn is_piecewise_constant(&self) -> bool {
        matches!(
            self,
            Trajectory::Constant { .. } | Trajectory::Step { .. } | Trajectory::Square { .. }
        )
    }

    /// `(y_d, y_d', y_d'')` at `t_s` seconds.
    #[inline]
    pub fn eval(&self, t_s: f64) -> (f64, f64, f64) {
        match self {
            Trajectory::Constant { value } => (*value, 0.0, 0.0),
            Trajectory::Sine {
                amplitude,
                period,
                offset,
                phase_rad,
            } => {
                let w = 2.0 * PI / period.as_secs_f64();
                let (sn, cs) = (w * t_s + phase_rad).sin_cos();
                (
                    offset + amplitude * sn,
                    amplitude * w * cs,
                    -amplitude * w * w * sn,
                )
            }
            Trajectory::Step { before, after, at } => (
                if t_s < at.as_secs_f64() {
                    *before
                } else {
                    *after
                },
                0.0,
                0.0,
            ),
            Trajectory::PiecewiseLinear { knots } => {
                let Some(first) = knots.first() else {
                    return (0.0, 0.0, 0.0);
                };
                if t_s < first.at.as_secs_f64() {
                    return (first.value, 0.0, 0.0);
                }
                // Index of the last knot at or before t_s (knots are few; a linear scan is fine).
                let k = knots
                    .iter()
                    .rposition(|k| k.at.as_secs_f64() <= t_s)
                    .unwrap_or(0);
                if k + 1 == knots.len() {
                    return (knots[k].value, 0.0, 0.0);
                }
                let (a, b) = (&knots[k], &knots[k + 1]);
                let (ta, tb) = (a.at.as_secs_f64(), b.at.as_secs_f64());
                let slope = (b.value - a.value) / (tb - ta);
                (a.value + slope * (t_s - ta), slope, 0.0)
            }
            Trajectory::Square {
                amplitude,
                period,
                offset,
            } => {
                let p = period.as_secs_f64();
                let phase = t_s.rem_euclid(p);
                (
                    if phase < 0.5 * p {
                        offset + amplitude
                    } else {
                        offset - amplitude
                    },
                    0.0,
                    0.0,
                )
            }
        }
    }
}

/// Desired position, velocity and acceleration of every joint at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectorySample {
    /// `y_d`.
    pub pos: DVector<f64>,
    /// `y_d'`.
    pub vel: DVector<f64>,
    /// `y_d''`.
    pub acc: DVector<f64>,
}

impl TrajectorySample {
    /// A zero sample for `n` joints (a buffer for [`JointTrajectories::sample_into`]).
    pub fn zeros(n: usize) -> Self {
        TrajectorySample {
            pos: DVector::zeros(n),
            vel: DVector::zeros(n),
            acc: DVector::zeros(n),
        }
    }
    /// Number of joints.
    pub fn len(&self) -> usize {
        self.pos.len()
    }
    /// `true` for zero joints.
    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }
}

/// One trajectory per joint, in joint order (index 0 is the first joint).
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(transparent)]
pub struct JointTrajectories(pub Vec<Trajectory>);

impl JointTrajectories {
    /// Number of joints.
    pub fn len(&self) -> usize {
        self.0.len()
    }
    /// `true` for zero joints.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
    /// Validates every trajectory.
    pub fn validate(&self) -> Result<(), JointTrajectoryError> {
        for (j, t) in self.0.iter().enumerate() {
            t.validate()
                .map_err(|source| JointTrajectoryError { joint: j, source })?;
        }
        Ok(())
    }
    /// The sample at `t_s` seconds (allocates; see [`Self::sample_into`]).
    pub fn sample(&self, t_s: f64) -> TrajectorySample {
        let mut out = TrajectorySample::zeros(self.len());
        self.sample_into(t_s, &mut out);
        out
    }
    /// Writes the sample at `t_s` seconds into `out` (which must have `self.len()` joints).
    pub fn sample_into(&self, t_s: f64, out: &mut TrajectorySample) {
        debug_assert_eq!(out.len(), self.len());
        let (pos, vel, acc) = (
            out.pos.as_mut_slice(),
            out.vel.as_mut_slice(),
            out.acc.as_mut_slice(),
        );
        for (((t, p), v), a) in self.0.iter().zip(pos).zip(vel).zip(acc) {
            (*p, *v, *a) = t.eval(t_s);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fd_check(t: &Trajectory, ts: &[f64]) {
        let h = 1e-5;
        for &x in ts {
            let (p0, v0, a0) = t.eval(x);
            let (pp, vp, _) = t.eval(x + h);
            let (pm, vm, _) = t.eval(x - h);
            assert!(((pp - pm) / (2.0 * h) - v0).abs() < 1e-6, "velocity at {x}");
            assert!(
                ((vp - vm) / (2.0 * h) - a0).abs() < 1e-5,
                "acceleration at {x}"
            );
            assert!(p0.is_finite());
        }
    }

    #[test]
    fn a_square_wave_switches_exactly_at_each_half_period() {
        let t: Trajectory =
            toml::from_str("kind = \"square\"\namplitude = 1.0\nperiod = \"2 s\"\noffset = 0.5\n")
                .unwrap();
        let s = 1_000_000_000u64;
        assert_eq!(t.value_at_ns(0), 1.5);
        assert_eq!(t.value_at_ns(s - 1), 1.5);
        assert_eq!(t.value_at_ns(s), -0.5);
        assert_eq!(t.value_at_ns(2 * s - 1), -0.5);
        assert_eq!(t.value_at_ns(2 * s), 1.5);
        assert_eq!(t.next_switch_after_ns(0), Some(s));
        assert_eq!(t.next_switch_after_ns(s), Some(2 * s));
        assert_eq!(t.next_switch_after_ns(s - 1), Some(s));
        assert_eq!(t.eval(0.25), (1.5, 0.0, 0.0));
        assert_eq!(t.eval(1.25), (-0.5, 0.0, 0.0));
        let odd =
            toml::from_str::<Trajectory>("kind = \"square\"\namplitude = 1.0\nperiod = \"3 ns\"\n");
        assert!(odd.is_err());
        let step = Trajectory::Step {
            before: 0.0,
            after: 2.0,
            at: SimDuration::from_millis(5),
        };
        assert_eq!(step.next_switch_after_ns(0), Some(5_000_000));
        assert_eq!(step.next_switch_after_ns(5_000_000), None);
        assert_eq!(step.value_at_ns(4_999_999), 0.0);
        assert_eq!(step.value_at_ns(5_000_000), 2.0);
    }

    #[test]
    fn sine_derivatives_match_finite_differences() {
        let t = Trajectory::Sine {
            amplitude: 0.5,
            period: SimDuration::from_secs(5),
            offset: 0.17,
            phase_rad: 0.3,
        };
        fd_check(&t, &[0.0, 0.7, 1.3, 2.5, 4.99, 12.0]);
        let (p, _, _) = t.eval(5.0 / 4.0 - 0.3 * 5.0 / (2.0 * PI));
        assert!((p - 0.67).abs() < 1e-12);
    }

    #[test]
    fn piecewise_linear_interpolates_and_holds_ends() {
        let t: Trajectory = toml::from_str(
            "kind = \"piecewise_linear\"\nknots = [{at = \"1 s\", value = 0.0}, {at = \"3 s\", value = 1.0}]\n",
        )
        .unwrap();
        assert_eq!(t.eval(0.5), (0.0, 0.0, 0.0));
        assert_eq!(t.eval(2.0), (0.5, 0.5, 0.0));
        assert_eq!(t.eval(3.5), (1.0, 0.0, 0.0));
        // Right-hand segment at a knot.
        assert_eq!(t.eval(1.0), (0.0, 0.5, 0.0));
        fd_check(&t, &[1.5, 2.2, 2.9]);
    }

    #[test]
    fn step_and_constant() {
        let t: Trajectory =
            toml::from_str("kind = \"step\"\nbefore = 0.0\nafter = 2.0\nat = \"2 s\"\n").unwrap();
        assert_eq!(t.eval(1.999), (0.0, 0.0, 0.0));
        assert_eq!(t.eval(2.0), (2.0, 0.0, 0.0));
        let c: Trajectory = toml::from_str("kind = \"constant\"\nvalue = 0.17\n").unwrap();
        assert_eq!(c.eval(3.0), (0.17, 0.0, 0.0));
    }

    #[test]
    fn rejects_bad_trajectories() {
        for bad in [
            "kind = \"sine\"\namplitude = 1.0\nperiod = \"0 s\"\n",
            "kind = \"sine\"\namplitude = 1.0\nperiod = \"5 s\"\nfrequency = 2.0\n",
            "kind = \"constant\"\nvalue = 1.0\nextra = 2\n",
            "kind = \"piecewise_linear\"\nknots = []\n",
            "kind = \"piecewise_linear\"\nknots = [{at = \"2 s\", value = 0.0}, {at = \"1 s\", value = 1.0}]\n",
            "kind = \"sine\"\namplitude = 1.0\nperiod = 5.0\n",
            "kind = \"ramp\"\n",
        ] {
            assert!(
                toml::from_str::<Trajectory>(bad).is_err(),
                "accepted {bad:?}"
            );
        }
    }

    #[test]
    fn joint_trajectories_sample() {
        let j: JointTrajectories = serde_json::from_str(
            r#"[{"kind":"constant","value":1.0},{"kind":"sine","amplitude":0.5,"period":"5 s","offset":0.17}]"#,
        )
        .unwrap();
        let s = j.sample(1.25);
        assert_eq!(s.pos[0], 1.0);
        assert!((s.pos[1] - 0.67).abs() < 1e-12);
        assert!(s.vel[1].abs() < 1e-12);
    }
}
