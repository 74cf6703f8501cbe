//! A continuous state advanced lazily, segment by segment, in integer-nanosecond time.
//!
//! [`Segmented`] owns an [`OdeSystem`], its state and the time up to which that state is known.
//! The kernel calls [`Segmented::advance_to`]`(now)` whenever it needs the state (before it
//! applies an event), then changes the held inputs through [`Segmented::system_mut`] or jumps the
//! state through [`Segmented::state_mut`]. Between two calls the inputs are constant
//! (zero-order hold), so every segment starts exactly at an event.
//!
//! ## Logging guarantees
//! With a log period `P` (integer ns), the log callback receives every instant `k P`, k = 0, 1,
//! 2, ..., exactly once, in increasing order, as soon as the state is advanced to or past it. The
//! instant is computed as the integer `k * P` ns and only then converted to seconds, so it
//! round-trips exactly through [`SimTime::from_secs_f64`]. A sample at exactly a segment end
//! receives the state at that instant *before* the event there changes anything. The sample at
//! t = 0 is emitted by the first call of `advance_to`.
//!
//! ## Errors
//! A failed segment ([`OdeError`]) poisons the wrapper: [`Segmented::state`] then holds the last
//! finite accepted state (at the error's `t_s`), [`Segmented::time`] stays at the start of the
//! failed segment, and every later `advance_to` returns the same error.
//!
//! ```
//! use kairos::ode::{DVector, Method, OdeSystem, Segmented};
//! use kairos::time::{SimDuration, SimTime};
//! /// dx/dt = u, with u held constant between events.
//! struct Integrator { u: f64 }
//! impl OdeSystem for Integrator {
//!     fn dim(&self) -> usize { 1 }
//!     fn rhs(&self, _t: f64, _x: &DVector<f64>, dx: &mut DVector<f64>) { dx[0] = self.u; }
//! }
//! let mut plant = Segmented::new(Integrator { u: 0.0 }, DVector::zeros(1), Method::default(),
//!     Some(SimDuration::from_millis(1)));
//! let mut log = Vec::new();
//! plant.advance_to(SimTime::from_nanos(1_000_000), &mut |t, x| log.push((t, x[0]))).unwrap();
//! plant.system_mut().u = 1.0; // an event at 1 ms changes the input
//! plant.advance_to(SimTime::from_nanos(2_000_000), &mut |t, x| log.push((t, x[0]))).unwrap();
//! assert_eq!(log.len(), 3); // 0, 1 ms (before the event), 2 ms
//! assert_eq!(log[1], (0.001, 0.0));
//! assert!((log[2].1 - 0.001).abs() < 1e-15);
//! ```

use super::{DVector, Method, OdeError, OdeSystem, SegmentStats, Workspace, integrate_segment};
use crate::time::{SimDuration, SimTime};

/// An [`OdeSystem`] with its state, advanced lazily between events (see the module docs).
#[derive(Debug)]
pub struct Segmented<S: OdeSystem> {
    sys: S,
    x: DVector<f64>,
    t: SimTime,
    method: Method,
    ws: Workspace,
    log_period: Option<SimDuration>,
    /// Index k of the next log instant k * period.
    next_log_k: u64,
    /// Sample times of the current segment (reused buffer).
    samples_s: Vec<f64>,
    stats: SegmentStats,
    failed: Option<OdeError>,
    /// `system_mut` was called since the last successful segment (the inputs may differ).
    inputs_touched: bool,
}

impl<S: OdeSystem> Segmented<S> {
    /// Starts at t = 0 with state `x0`. `log_period = None` disables logging; a zero period is
    /// reported by the first `advance_to` as [`OdeError::InvalidSegment`].
    pub fn new(sys: S, x0: DVector<f64>, method: Method, log_period: Option<SimDuration>) -> Self {
        Segmented {
            sys,
            x: x0,
            t: SimTime::ZERO,
            method,
            ws: Workspace::new(),
            log_period,
            next_log_k: 0,
            samples_s: Vec::new(),
            stats: SegmentStats::default(),
            failed: None,
            inputs_touched: true,
        }
    }

    /// The instant up to which the state is known.
    pub fn time(&self) -> SimTime {
        self.t
    }
    /// The state at [`time`](Segmented::time).
    pub fn state(&self) -> &DVector<f64> {
        &self.x
    }
    /// The state, for jumps at events (keep its length equal to `system().dim()`).
    pub fn state_mut(&mut self) -> &mut DVector<f64> {
        &mut self.x
    }
    /// The system (and the inputs it holds).
    pub fn system(&self) -> &S {
        &self.sys
    }
    /// The system, to change the held inputs at an event. (The next segment then recomputes
    /// the right-hand side at its start; without this call it may reuse the one the last
    /// segment ended with, when it starts at the same state.)
    pub fn system_mut(&mut self) -> &mut S {
        self.inputs_touched = true;
        &mut self.sys
    }
    /// The integration method.
    pub fn method(&self) -> &Method {
        &self.method
    }
    /// The workspace (step limits, step-size hint).
    pub fn workspace_mut(&mut self) -> &mut Workspace {
        &mut self.ws
    }
    /// Work done by all segments so far.
    pub fn stats(&self) -> SegmentStats {
        self.stats
    }
    /// The error that stopped integration, if any.
    pub fn error(&self) -> Option<&OdeError> {
        self.failed.as_ref()
    }

    /// Advances to `t` (no-op if `t == time()`), emitting through `log(t_secs, &x)` every log
    /// instant `k * log_period` in (time(), t], plus t = 0 at the first call.
    ///
    /// Errors: `t < time()` returns [`OdeError::InvalidSegment`] and changes nothing; a
    /// numerical failure is returned and poisons the wrapper (see the module docs).
    pub fn advance_to(
        &mut self,
        t: SimTime,
        log: &mut dyn FnMut(f64, &DVector<f64>),
    ) -> Result<(), OdeError> {
        if let Some(e) = &self.failed {
            return Err(e.clone());
        }
        let t0_s = self.t.as_secs_f64();
        if t < self.t {
            return Err(OdeError::InvalidSegment {
                t_s: t0_s,
                reason: "advance_to a time before the current time",
            });
        }
        self.samples_s.clear();
        if let Some(period) = self.log_period {
            let p = period.as_nanos();
            if p == 0 {
                return Err(OdeError::InvalidSegment {
                    t_s: t0_s,
                    reason: "the log period is zero",
                });
            }
            // Every k with k * p <= t; one at exactly time() (only t = 0 at the first call) is
            // emitted directly, the others are segment samples in (time(), t].
            while let Some(ns) = self.next_log_k.checked_mul(p) {
                if ns > t.as_nanos() {
                    break;
                }
                if ns == self.t.as_nanos() {
                    log(self.t.as_secs_f64(), &self.x);
                } else {
                    self.samples_s.push(SimTime::from_nanos(ns).as_secs_f64());
                }
                self.next_log_k += 1;
            }
        }
        if t == self.t {
            return Ok(());
        }
        let k_before = self.next_log_k - self.samples_s.len() as u64;
        self.ws.inputs_unchanged = !self.inputs_touched;
        match integrate_segment(
            &self.sys,
            &self.method,
            &mut self.ws,
            t0_s,
            t.as_secs_f64(),
            &mut self.x,
            &self.samples_s,
            log,
        ) {
            Ok(s) => {
                self.stats += s;
                self.t = t;
                self.inputs_touched = false;
                Ok(())
            }
            Err(e @ (OdeError::InvalidSegment { .. } | OdeError::InvalidMethod { .. })) => {
                // Nothing was integrated: forget the samples so that a retry emits them.
                self.next_log_k = k_before;
                Err(e)
            }
            Err(e) => {
                self.failed = Some(e.clone());
                Err(e)
            }
        }
    }
}
