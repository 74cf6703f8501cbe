//! When a `kind = "control"` sampler sends: the decision taken at each check instant.
//!
//! Every rule here checks on a periodic grid t_k = k h (k = 0, 1, ...; exact integer
//! nanoseconds, so the grid never drifts) and decides from the measurement y_k and the last
//! measurement it sent, ŷ:
//!
//! - [`SamplingRule::Periodic`]: sends at every check.
//! - [`SamplingRule::EventTriggered`]: periodic event-triggered control (Heemels, Donkers and
//!   Teel, *Periodic event-triggered control for linear systems*, IEEE TAC 58(4), 2013, the
//!   relative rule of their eq. (6) applied to the output): sends iff
//!   ‖y_k − ŷ‖₂ > σ ‖y_k‖₂.
//! - [`SamplingRule::SendOnDelta`]: send-on-delta (Miskowicz, *Send-on-delta concept: an
//!   event-based data reporting strategy*, Sensors 6, 2006) checked on the grid: sends iff
//!   ‖y_k − ŷ‖∞ > δ.
//!
//! The first check (t = 0) always sends: there is no ŷ yet. The rule is a pure state machine;
//! the caller passes the measurement and gets the decision.

use super::ControlError;

/// The decision rule of a sampler (see the module doc).
#[derive(Clone, Debug, PartialEq)]
pub enum SamplingRule {
    /// Send at every check.
    Periodic,
    /// Send iff ‖y − ŷ‖₂ > σ ‖y‖₂.
    EventTriggered {
        /// σ ≥ 0.
        sigma: f64,
    },
    /// Send iff ‖y − ŷ‖∞ > δ.
    SendOnDelta {
        /// δ ≥ 0.
        delta: f64,
    },
}

/// A sampling rule with the last measurement it sent.
#[derive(Clone, Debug, PartialEq)]
pub struct Trigger {
    rule: SamplingRule,
    last_sent: Option<Vec<f64>>,
}

impl Trigger {
    /// Checks the threshold (finite, ≥ 0).
    pub fn new(rule: SamplingRule) -> Result<Trigger, ControlError> {
        let t = match rule {
            SamplingRule::Periodic => None,
            SamplingRule::EventTriggered { sigma } => Some(("sigma", sigma)),
            SamplingRule::SendOnDelta { delta } => Some(("delta", delta)),
        };
        if let Some((what, v)) = t
            && !(v >= 0.0 && v.is_finite())
        {
            return Err(ControlError::Invalid(format!(
                "{what} must be zero or positive and finite, got {v}"
            )));
        }
        Ok(Trigger {
            rule,
            last_sent: None,
        })
    }

    /// Decides at a check with measurement `y`; when it sends, `y` becomes ŷ.
    pub fn check(&mut self, y: &[f64]) -> bool {
        let send = match (&self.rule, &self.last_sent) {
            (_, None) | (SamplingRule::Periodic, _) => true,
            (SamplingRule::EventTriggered { sigma }, Some(last)) => {
                let dev: f64 = y.iter().zip(last).map(|(a, b)| (a - b) * (a - b)).sum();
                let norm: f64 = y.iter().map(|a| a * a).sum();
                dev.sqrt() > sigma * norm.sqrt()
            }
            (SamplingRule::SendOnDelta { delta }, Some(last)) => {
                y.iter().zip(last).any(|(a, b)| (a - b).abs() > *delta)
            }
        };
        if send {
            match &mut self.last_sent {
                Some(l) => l.copy_from_slice(y),
                None => self.last_sent = Some(y.to_vec()),
            }
        }
        send
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_check_always_sends_and_periodic_always_does() {
        for rule in [
            SamplingRule::Periodic,
            SamplingRule::EventTriggered { sigma: 1e9 },
            SamplingRule::SendOnDelta { delta: 1e9 },
        ] {
            let mut t = Trigger::new(rule.clone()).unwrap();
            assert!(t.check(&[0.0, 0.0]), "{rule:?}");
        }
        let mut t = Trigger::new(SamplingRule::Periodic).unwrap();
        assert!((0..10).all(|_| t.check(&[1.0])));
    }

    #[test]
    fn event_triggered_compares_the_deviation_with_sigma_times_the_norm() {
        let mut t = Trigger::new(SamplingRule::EventTriggered { sigma: 0.1 }).unwrap();
        assert!(t.check(&[3.0, 4.0])); // ŷ = (3, 4)
        // |(3.3, 4) − ŷ| = 0.3 < 0.1 |(3.3, 4)| = 0.5186
        assert!(!t.check(&[3.3, 4.0]));
        // |(3.6, 4) − ŷ| = 0.6 > 0.1 |(3.6, 4)| = 0.5381: sends, ŷ = (3.6, 4)
        assert!(t.check(&[3.6, 4.0]));
        assert!(!t.check(&[3.6, 4.5])); // 0.5 < 0.5724
    }

    #[test]
    fn send_on_delta_uses_the_largest_component() {
        let mut t = Trigger::new(SamplingRule::SendOnDelta { delta: 0.5 }).unwrap();
        assert!(t.check(&[0.0, 0.0]));
        assert!(!t.check(&[0.5, -0.5])); // not strictly above δ
        assert!(t.check(&[0.0, 0.51]));
        assert!(!t.check(&[0.4, 0.9]));
    }

    #[test]
    fn negative_or_nan_thresholds_are_refused() {
        assert!(Trigger::new(SamplingRule::EventTriggered { sigma: -0.1 }).is_err());
        assert!(Trigger::new(SamplingRule::SendOnDelta { delta: f64::NAN }).is_err());
    }
}
