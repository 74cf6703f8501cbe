//! The loop engine of `kind = "control"` and `kind = "pbasc"`: K loops, each composed of parts
//! (a plant: LTI, FMU or URDF robot; a sampling rule, a control law, a hold), on one network
//! (`docs/control-loops.md`). PBASC loops (the arm under H_lc with the wave channel, Γ_d or
//! FSP, H_c with A5, the VPH with A5/A6) are parts of the same engine ([`pbasc`]): their states
//! are [`ControlWorld::pbasc`], and the same [`Node`]s drive them, calling their parts where a
//! grid loop's are called ([`pbasc`] says where their timing differs).
//!
//! Timing without node CPUs: a sample taken at t_k is sent at t_k; the controller computes
//! when it arrives and sends the control at once; the plant applies the control when it
//! arrives and holds it (zero-order hold) until the next one. A node with a CPU
//! ([`CpuNode`]) runs these as jobs of its loop tasks instead: a sampler check releases the
//! sampler task (read at the end of its first segment, send at the end of its second), an
//! arriving sample releases the controller task (compute, then send), and the node kernel's
//! scheduler decides when each segment ends. Every network node that is a loop
//! endpoint is one [`Node`] component, so one controller node may serve several loops.
//!
//! The plants live in the world and are advanced lazily to `now` by whoever reads or changes
//! them ([`LoopRt::advance_to`]); an advance splits at every switch of a piecewise-constant
//! reference, so the cost integrals are exact for those references. A [`Logger`] component
//! fires on the `log_period` grid, advances every loop and writes one `trace.csv` row: the
//! trace and the integrals are split at the same instants whether or not the files are written,
//! so a sweep's summary equals a single run's.
//!
//! Flows: loop i (0-based) sends its samples on flow 2i and its controls on flow 2i + 1.
//!
//! A loop's law is built in ([`Law::Builtin`]) or supplied by the caller of the run
//! ([`Law::External`], e.g. a Python function). An external law may fail, and so may the
//! check that its control is finite: the handler then returns [`ControllerFailed`], which
//! stops the kernel like any handler error (the run's `RunError::Controller`).

mod logger;
mod loop_rt;
mod node;
pub mod pbasc;
mod robot;
mod steps;

pub use logger::*;
pub use loop_rt::*;
pub use node::*;
pub use robot::{RobotPlant, RobotWeights};

use std::collections::{BTreeMap, VecDeque};

use nalgebra::{DMatrix, DVector};
use rand_distr::{Distribution, StandardNormal};

use super::cpu::NodeCpu;
use super::{HasNet, Msg, NetHost, arm};
use crate::control::law::{ControlLaw, ExternalLaw, ExternalLawError};
use crate::control::sampling_rule::Trigger;
use crate::control::trajectory::Trajectory;
use crate::kernel::{Component, ComponentId, Context, HandlerResult};
use crate::lti::LtiPlant;
use crate::net::{Destination, FlowId, NetEvent, NodeId, SendRequest};
use crate::node::{HandlerId, JobId, NodeEvent, TaskId};
use crate::output::Trace;
use crate::rng::Stream;
use crate::time::{SimDuration, SimTime};

/// Segment action of a sampler task: read the sensor (and, on a PBASC plant, form `u_p[i]` by
/// the VPS (25)).
pub const ACTION_READ: u32 = 1;
/// Segment action of a controller task: compute the control (on a PBASC controller, (20) +
/// (27)).
pub const ACTION_COMPUTE: u32 = 2;
/// Segment action: hand the packet to the network (both loop tasks).
pub const ACTION_SEND: u32 = 3;
/// Handler index of the network receive interrupt on a node CPU, when it has one.
pub const NET_RX: HandlerId = 0;

/// What the plant does at a check while the control of its last sample has not arrived.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OnMissing {
    /// Keep applying the last control (a plain zero-order hold).
    Hold,
    /// Apply u = 0 from that check on, until a control arrives.
    Zero,
}

/// Per-loop counters (the `loops` entries of `summary.json`, `zeroed` as `controls_zeroed`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct LoopCounters {
    /// Sampler checks (every `period`).
    pub checks: u64,
    /// Samples the sampler sent.
    pub samples_sent: u64,
    /// Samples that reached the controller.
    pub samples_received: u64,
    /// Samples the network dropped.
    pub samples_lost: u64,
    /// Controls the controller sent.
    pub controls_sent: u64,
    /// Controls that reached the plant.
    pub controls_received: u64,
    /// Controls applied by the hold (received and newer than the one applied).
    pub controls_applied: u64,
    /// Controls that arrived after a newer one had been applied (ignored).
    pub controls_stale: u64,
    /// Controls the network dropped.
    pub controls_lost: u64,
    /// Checks at which `on_missing = "zero"` set u to zero.
    #[serde(rename = "controls_zeroed")]
    pub zeroed: u64,
}

/// One sample's timeline (a `samples.csv` row).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampleRecord {
    /// Sequence number (1, 2, ... per loop).
    pub seq: u64,
    /// Sampling instant.
    pub sampled: SimTime,
    /// Arrival at the controller.
    pub received: Option<SimTime>,
    /// Application of its control at the plant.
    pub applied: Option<SimTime>,
}

/// The network addresses of a loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LoopAddr {
    /// Plant node id.
    pub plant: NodeId,
    /// Controller node id.
    pub controller: NodeId,
    /// Flow of the samples.
    pub samples: FlowId,
    /// Flow of the controls.
    pub controls: FlowId,
    /// Payload bytes of a sample and of a control.
    pub sample_bytes: u32,
    /// Payload bytes of a control.
    pub control_bytes: u32,
}

/// The control law of a loop.
pub enum Law {
    /// One of kairos' laws (state feedback, PID, discrete state space).
    Builtin(Box<dyn ControlLaw>),
    /// A law the caller of the run supplied (`controller = { kind = "python" }`).
    External(Box<dyn ExternalLaw>),
}

impl std::fmt::Debug for Law {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Law::Builtin(l) => l.fmt(f),
            Law::External(_) => f.write_str("External"),
        }
    }
}

/// The external law of a loop failed at `time`, or left a non-finite entry in u: the handler
/// error that stops the run.
#[derive(Debug, thiserror::Error)]
#[error("loop '{loop_name}': its controller failed at t = {time}: {source}")]
pub struct ControllerFailed {
    /// The loop's name.
    pub loop_name: String,
    /// The simulated time of the computation.
    pub time: SimTime,
    /// What the law returned (or the engine's finiteness check).
    pub source: ExternalLawError,
}

/// The engine's check of an external law's control: every entry finite.
#[derive(Debug, thiserror::Error)]
#[error("the control it returned is not finite: u{index} = {value} (1-based)")]
pub struct NotFiniteControl {
    /// 1-based entry of u.
    pub index: usize,
    /// Its value.
    pub value: f64,
}

/// A packet's content.
#[derive(Clone, Debug, PartialEq)]
pub enum Payload {
    /// A measurement of loop `lp`.
    Sample {
        /// Loop index.
        lp: usize,
        /// Its sequence number.
        seq: u64,
        /// Sampling instant.
        at: SimTime,
        /// y (a PBASC loop's: the wave sample `u_p[i]`).
        y: Vec<f64>,
    },
    /// A control of loop `lp`, computed from sample `seq`.
    Control {
        /// Loop index.
        lp: usize,
        /// The sample it answers.
        seq: u64,
        /// u.
        u: Vec<f64>,
    },
}

/// The shared state of a `kind = "control"` run.
pub struct ControlWorld {
    /// The network.
    pub host: NetHost,
    /// The loops, in scenario order.
    pub loops: Vec<LoopRt>,
    /// Packets in flight.
    pub payloads: super::IdMap<Payload>,
    /// `trace.csv`.
    pub trace: Trace,
    /// The PBASC loops (they log into their own traces from their ODE). Loop index
    /// `loops.len() + j` of the world is PBASC loop `j`.
    pub pbasc: pbasc::PbascLoops,
    /// The CPU of each node that has one, by node id.
    pub cpus: Vec<Option<CpuNode>>,
    /// Scratch row.
    row: Vec<f64>,
    /// Vectors of payloads that arrived, reused for the next ones (no allocation per packet).
    spare: Vec<Vec<f64>>,
    /// Per loop, the integrals and the IAE at the warm-up instant (`[analysis] warmup`);
    /// `None` before it or without one.
    pub at_warmup: Option<Vec<(Vec<f64>, Vec<f64>)>>,
    /// The first loop (index) whose LTI state, cost integrals or IAE were seen not finite, and
    /// the log instant it was seen at (checked on the `log_period` grid and at the end).
    pub not_finite: Option<(usize, SimTime)>,
}

impl ControlWorld {
    /// A world around `host` with `loops`.
    pub fn new(
        host: NetHost,
        loops: Vec<LoopRt>,
        trace: Trace,
        cpus: Vec<Option<CpuNode>>,
    ) -> ControlWorld {
        ControlWorld {
            host,
            loops,
            payloads: Default::default(),
            trace,
            pbasc: Default::default(),
            cpus,
            row: Vec::new(),
            spare: Vec::new(),
            at_warmup: None,
            not_finite: None,
        }
    }

    /// The PBASC loop index of the world's loop `i`, if it is a PBASC loop (they come after
    /// the grid loops).
    pub fn pbasc_index(&self, i: usize) -> Option<usize> {
        i.checked_sub(self.loops.len())
    }

    /// An empty vector, reused if one is spare.
    fn vec(&mut self) -> Vec<f64> {
        let mut v = self.spare.pop().unwrap_or_default();
        v.clear();
        v
    }

    /// Gives `v` back for reuse. Up to four vectors per loop are kept (a sample, its control,
    /// the reference and a noise draw may be out at once in every loop), so a run of many
    /// loops that all sample at the same instants allocates nothing after its first period.
    fn give(&mut self, v: Vec<f64>) {
        if self.spare.len() < 64 + 4 * self.loops.len() {
            self.spare.push(v);
        }
    }

    /// Advances every loop to `t`, and notes the first loop of exact LTI steps whose state,
    /// cost integrals or IAE are then not finite (an unstable loop past f64's range, or
    /// e^{A h} overflowing), if none was noted before. Each loop is checked right after its
    /// advance, while its numbers are in cache.
    pub fn advance_all(&mut self, t: SimTime) {
        for (i, lp) in self.loops.iter_mut().enumerate() {
            lp.advance_to(t);
            if self.not_finite.is_none()
                && lp.integrated.is_none()
                && !(lp.plant.state().iter().all(|v| v.is_finite())
                    && lp.integrals.iter().all(|v| v.is_finite())
                    && lp.iae.iter().all(|v| v.is_finite()))
            {
                self.not_finite = Some((i, t));
            }
        }
    }
}

impl HasNet for ControlWorld {
    fn net_host(&mut self) -> &mut NetHost {
        &mut self.host
    }
}
