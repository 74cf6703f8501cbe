//! Traffic sources for nodes that are not control-loop endpoints.
//!
//! Each source owns the random stream `net.wifi.traffic.<source name>`; a source is a timer
//! (its next firing instant) and a rule saying how many frames each firing enqueues.
//! - `saturated`: one frame at `start`, then a new one whenever the previous leaves the MAC
//!   (the station always has a frame);
//! - `periodic`: `count` frames at `start + k * period`;
//! - `poisson`: one frame per arrival of a Poisson process of rate `rate_per_s` (exponential
//!   gaps rounded to the nanosecond);
//! - `on_off`: periodic during `on`, nothing during `off`, from `start`;
//! - `disturbance` (the paper, Sec. V-2): at `start + k * period` draw X ~ U[0, 1); if X > d
//!   enqueue `count` frames.

use super::config::{QueuePolicy, TrafficConfig, TrafficKind};
use crate::net::{Destination, FlowId, NodeId};
use crate::rng::Stream;
use crate::time::{SimDuration, SimTime};
use rand::Rng;
use rand_distr::{Distribution, Exp};

/// A running traffic source.
#[derive(Clone, Debug)]
pub struct Source {
    /// Its name.
    pub name: String,
    /// Kind.
    pub kind: TrafficKind,
    /// Sending node.
    pub src: NodeId,
    /// Destination.
    pub dst: Destination,
    /// MSDU bytes.
    pub bytes: u32,
    /// Flow id.
    pub flow: FlowId,
    /// Queue policy.
    pub policy: QueuePolicy,
    start: SimTime,
    period: SimDuration,
    count: u32,
    exp: Option<Exp<f64>>,
    on: SimDuration,
    off: SimDuration,
    d: f64,
    rng: Stream,
    /// Number of disturbance draws made and how many enqueued frames.
    pub draws: u64,
    /// Draws with X > d.
    pub hits: u64,
}

impl Source {
    /// Builds a source from a validated config entry.
    pub fn new(
        cfg: &TrafficConfig,
        src: NodeId,
        dst: Destination,
        flow: FlowId,
        rng: Stream,
    ) -> Source {
        let period = cfg.period.unwrap_or(match cfg.kind {
            TrafficKind::Disturbance => SimDuration::from_millis(50),
            _ => SimDuration::from_secs(1),
        });
        Source {
            name: cfg.name.clone(),
            kind: cfg.kind,
            src,
            dst,
            bytes: cfg.bytes,
            flow,
            policy: cfg.queue,
            start: SimTime::ZERO + cfg.start,
            period,
            count: cfg.count.unwrap_or(1),
            exp: cfg.rate_per_s.and_then(|r| Exp::new(r).ok()),
            on: cfg.on.unwrap_or(SimDuration::ZERO),
            off: cfg.off.unwrap_or(SimDuration::ZERO),
            d: cfg.d.unwrap_or(0.5),
            rng,
            draws: 0,
            hits: 0,
        }
    }

    /// The first firing instant; `None` if it lies beyond the range of 64-bit nanoseconds
    /// (the source never fires).
    pub fn first(&mut self) -> Option<SimTime> {
        match self.kind {
            TrafficKind::Poisson => {
                let g = self.gap();
                self.start.checked_add(g)
            }
            _ => Some(self.start),
        }
    }

    fn gap(&mut self) -> SimDuration {
        let s = self.exp.map(|e| e.sample(&mut self.rng)).unwrap_or(1.0);
        SimDuration::from_secs_f64(s).max(SimDuration::from_nanos(1))
    }

    /// Fires at `now`: the number of frames to enqueue and the next firing instant.
    pub fn fire(&mut self, now: SimTime) -> (u32, Option<SimTime>) {
        match self.kind {
            TrafficKind::Saturated => (1, None),
            TrafficKind::Periodic => (self.count, now.checked_add(self.period)),
            TrafficKind::Poisson => {
                let g = self.gap();
                (1, now.checked_add(g))
            }
            TrafficKind::OnOff => {
                // Checked: a next firing beyond the range of 64-bit nanoseconds is none (on +
                // off itself is checked by the configuration).
                let cycle = self.on.checked_add(self.off).unwrap_or(SimDuration::ZERO);
                let next = now.checked_add(self.period).and_then(|next| {
                    let phase =
                        next.saturating_since(self.start).as_nanos() % cycle.as_nanos().max(1);
                    if phase < self.on.as_nanos() {
                        Some(next)
                    } else {
                        next.checked_add(SimDuration::from_nanos(cycle.as_nanos() - phase))
                    }
                });
                (self.count, next)
            }
            TrafficKind::Disturbance => {
                let x: f64 = self.rng.random();
                self.draws += 1;
                let n = if x > self.d {
                    self.hits += 1;
                    self.count
                } else {
                    0
                };
                (n, now.checked_add(self.period))
            }
        }
    }
}
