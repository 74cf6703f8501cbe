//! The paper's PBASC architecture (Fig. 2) as parts of a control loop: the arm under H_lc with
//! the wave channel as the plant, Γ_d or FSP as the sampling rule, the VPS sample, H_c with A5
//! as the law and the VPH with its A5/A6 receiver as the hold. The loops live in the
//! [`ControlWorld`](super::ControlWorld) (`ControlWorld::pbasc`), their node CPUs among the
//! world's CPUs, and the same endpoint [`Node`](super::Node)s as every loop's drive them
//! ([`parts`]: what each part does when the node calls it).
//!
//! Continuous part ([`ArmLoop`], one ODE): the robot (30) under the local sliding-mode
//! controller H_lc (31)-(32) with the plant-side scattering (18) in the loop, the VPH value
//! `v_cd` held (26), and quadrature states for the VPS integral (25) and the energy monitors
//! (23)-(24), (17).
//!
//! State layout, for `n` joints: `[q (n), q' (n), ∫u_p dt (n), ∫|u_p|² dt, ∫|v_cd|² dt,
//! ∫ sᵀz dt]`. The three quadratures restart from zero at every sampling instant.
//!
//! Discrete part: the plant node samples at the instants chosen by the rule (Γ_d (15)-(16)
//! or FSP), forms `u_p[i]` by the VPS (25) and sends it with its sequence number `i` and its
//! weight `T_i`; the controller node drops stale samples (A5), solves (20)+(27) and replies
//! `v_c[i]`; the plant node takes replies through the A5/A6 receiver and sets the held `v_cd`.
//!
//! Timing, where it differs from the grid loops of [`super`]:
//! - the rule plans its next instant at the read: the next check is at the local-clock
//!   release of this one plus `T_i` (after a release skipped or a job aborted before its read,
//!   that release plus `T_{i-1}`), not on a `k·period` grid;
//! - the arm's ODE is cut where the node acts on it (a check, a read, a reply reaching the
//!   hold), as the other plants are, but not at the `log_period` instants: the loop writes its
//!   trace rows and error statistics on that grid from the integration's dense output, so a
//!   PBASC run schedules neither the logger nor a first CPU poll at t = 0;
//! - the sampler's input-output latency starts at the read, as `docs/outputs.md` says, and
//!   a shared controller node runs one `controller` task for every loop it serves.
//!
//! A run holds one or more PBASC loops ([`LoopState`], addressed by [`LoopAddress`]) on one
//! network (`[loops]`, `docs/multi-loop.md`): each plant node belongs to one loop; a controller
//! node serves one loop or, shared, several. Loops interact only through the network and a
//! shared controller's CPU.
//!
//! Packet encodings (their sizes are what the network carries): sample = sequence number
//! (u32) + timestamp (u64 ns) + weight `T_i` (u64 ns) + `n` f64 = `20 + 8n` bytes; reply =
//! sequence number (u32) + timestamp (u64 ns) + `n` f64 = `12 + 8n` bytes.

mod arm_loop;
pub mod parts;
mod world;

pub use arm_loop::ArmLoop;
pub use world::*;

use std::cell::RefCell;

use nalgebra::{DMatrix, DVector};

use super::LoopAddr;
use crate::control::controller::{BiasSchedule, NetworkedController};
use crate::control::energy::{EnergyMonitor, IntervalQuadrature};
use crate::control::local::tracking;
use crate::control::packet::{PlantReceiver, SeqFilter};
use crate::control::scattering::Scattering;
use crate::control::trajectory::{JointTrajectories, TrajectorySample};
use crate::control::trigger::SamplingPolicy;
use crate::control::vps;
use crate::dynamics::{Chain, Workspace};
use crate::net::{FlowId, NodeId};
use crate::ode::{OdeSystem, Segmented};
use crate::output::Trace;
use crate::time::{SimDuration, SimTime};

/// Node id of the plant in a single-loop run (see [`LoopAddress::SINGLE`]).
pub const PLANT_NODE: u32 = 0;
/// Node id of the networked controller.
pub const CONTROLLER_NODE: u32 = 1;
/// Flow of samples (plant -> controller).
pub const FLOW_SAMPLES: u32 = 0;
/// Flow of replies (controller -> plant).
pub const FLOW_REPLIES: u32 = 1;

/// Size in bytes of a sample packet for `n` joints (see the module doc).
pub fn sample_bytes(n: usize) -> u32 {
    (20 + 8 * n) as u32
}
/// Size in bytes of a reply packet for `n` joints.
pub fn reply_bytes(n: usize) -> u32 {
    (12 + 8 * n) as u32
}

/// The network addresses of one loop: its two nodes and its two flows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LoopAddress {
    /// Loop index (0-based).
    pub index: usize,
    /// Node id of the plant (remote system).
    pub plant: NodeId,
    /// Node id of the controller that serves it.
    pub controller: NodeId,
    /// Flow of samples (plant -> controller).
    pub samples_flow: FlowId,
    /// Flow of replies (controller -> plant).
    pub replies_flow: FlowId,
}

impl LoopAddress {
    /// The single loop of a classic scenario: nodes 0 and 1, flows 0 and 1.
    pub const SINGLE: LoopAddress = LoopAddress {
        index: 0,
        plant: PLANT_NODE,
        controller: CONTROLLER_NODE,
        samples_flow: FLOW_SAMPLES,
        replies_flow: FLOW_REPLIES,
    };
}
