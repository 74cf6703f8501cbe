//! The paper's PBASC architecture (Fig. 2) as parts of a control loop: the arm under H_lc with
//! the wave channel as the plant, Γ_d or FSP as the sampler, the VPS sample, H_c as the law and
//! the VPH with its A5/A6 receiver as the hold. They run in the loop engine of
//! [`super`]: the loops live in the [`ControlWorld`] ([`ControlWorld::pbasc`]), their node CPUs
//! among the world's CPUs, and the endpoint [`Node`](super::Node) of a PBASC plant or
//! controller hands its events to the [`PlantNode`] or [`ControllerNode`] it carries
//! ([`Endpoint`]).
//!
//! Continuous part ([`ArmLoop`], one ODE): the robot (30) under the local sliding-mode
//! controller H_lc (31)-(32) with the plant-side scattering (18) in the loop, the VPH value
//! `v_cd` held (26), and quadrature states for the VPS integral (25) and the energy monitors
//! (23)-(24), (17).
//!
//! State layout, for `n` joints: `[q (n), q' (n), ∫u_p dt (n), ∫|u_p|² dt, ∫|v_cd|² dt,
//! ∫ sᵀz dt]`. The three quadratures restart from zero at every sampling instant.
//!
//! Discrete part: the plant node (node 0, `plant`) samples at the instants chosen by the
//! policy (Γ_d (15)-(16) or FSP), forms `u_p[i]` by the VPS (25) and sends it with its sequence
//! number `i` and its weight `T_i`; the controller node (node 1, `controller`) drops stale
//! packets (A5), solves (20)+(27) and replies `v_c[i]`; the plant node takes replies through
//! the A5/A6 receiver and sets the held `v_cd`.
//!
//! Timing. A PBASC loop keeps its own event order, which differs from the grid loops of
//! [`super`] (the bundled scenarios' outputs pin it, and ties between events at one instant go
//! by the order they were scheduled in): Γ_d is aperiodic, the next sampling instant being the
//! local-clock release of this sample plus `T_i` (after a release skipped or a job aborted
//! before its read, that release plus `T_{i-1}`); with a CPU the plant node schedules its next
//! sample after draining the CPU's events and before re-arming the CPU timer, and it arms the
//! network at each send (a grid node re-arms first and arms once per drain); the ODE is advanced
//! at every event of the plant node except its CPU timer, and it writes the loop's trace rows
//! and error statistics on the `log_period` grid from the integration, so a PBASC run schedules
//! neither the logger nor a first CPU poll at t = 0.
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
mod controller_node;
mod plant_node;
mod world;

pub use arm_loop::ArmLoop;
pub use controller_node::ControllerNode;
pub use plant_node::PlantNode;
pub use world::*;

use std::cell::RefCell;
use std::collections::{BTreeMap, VecDeque};

use nalgebra::{DMatrix, DVector};

use super::{ACTION_COMPUTE, ACTION_READ, ACTION_SEND, ControlWorld, NET_RX};
use crate::component::cpu::NodeCpu;
use crate::component::{Msg, arm};
use crate::control::controller::{BiasSchedule, NetworkedController};
use crate::control::energy::{EnergyMonitor, IntervalQuadrature};
use crate::control::local::tracking;
use crate::control::packet::{PlantReceiver, SeqFilter};
use crate::control::scattering::Scattering;
use crate::control::trajectory::{JointTrajectories, TrajectorySample};
use crate::control::trigger::SamplingPolicy;
use crate::control::vps;
use crate::dynamics::{Chain, Workspace};
use crate::kernel::{Context, HandlerResult};
use crate::net::{Destination, FlowId, NetEvent, NodeId, PacketId, SendRequest};
use crate::node::{JobId, NodeEvent, TaskId};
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

/// Where a node's CPU lives in the world: among the world's CPUs, by node id.
#[derive(Clone, Copy, Debug)]
struct CpuSlot(NodeId);

impl CpuSlot {
    fn of(self, w: &mut ControlWorld) -> Option<&mut NodeCpu> {
        w.cpus
            .get_mut(self.0 as usize)
            .and_then(Option::as_mut)
            .map(|c| &mut c.cpu)
    }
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

/// Timer tag of the plant's sampling instants.
pub const TIMER_SAMPLE: u32 = 0;
/// Timer tag of a node's CPU ([`NodeCpu`]), on either node.
pub const TIMER_CPU: u32 = 1;
/// Task index of the loop task on a node CPU (`sampler` on the plant, `controller` on the
/// controller); other tasks are background load.
pub const LOOP_TASK: TaskId = 0;

/// Hands the calling node every event its CPU reports at now, until there are none (handling
/// one may make more due at the same instant). `Ok(false)` if the node has no CPU.
fn drain_cpu<N>(
    node: &mut N,
    ctx: &mut Context<'_, Msg, ControlWorld>,
    cpu: CpuSlot,
    on_event: fn(&mut N, NodeEvent, &mut Context<'_, Msg, ControlWorld>) -> HandlerResult,
) -> Result<bool, Box<dyn std::error::Error + Send + Sync>> {
    let now = ctx.now();
    loop {
        let Some(c) = cpu.of(ctx.world()) else {
            return Ok(false);
        };
        let evs = c.take_events(now);
        if evs.is_empty() {
            c.recycle(evs);
            return Ok(true);
        }
        for ev in &evs {
            on_event(node, *ev, ctx)?;
        }
        if let Some(c) = cpu.of(ctx.world()) {
            c.recycle(evs);
        }
    }
}

/// Re-arms the CPU timer of the calling node (the CPU is taken out of the world for the call).
fn rearm_cpu(ctx: &mut Context<'_, Msg, ControlWorld>, cpu: CpuSlot) -> HandlerResult {
    let i = cpu.0 as usize;
    let Some(mut c) = ctx.world().cpus.get_mut(i).and_then(Option::take) else {
        return Ok(());
    };
    let r = c.cpu.rearm(ctx, TIMER_CPU);
    ctx.world().cpus[i] = Some(c);
    r
}

/// The PBASC role of an endpoint [`Node`](super::Node): the plant node of one loop, or a controller node.
pub enum Endpoint {
    /// Sampler (Γ_d or FSP, VPS) and hold (VPH, A5/A6) of one loop.
    Plant(Box<PlantNode>),
    /// H_c with its scattering and A5, for the loops it serves.
    Controller(Box<ControllerNode>),
}

impl Endpoint {
    /// Handles `msg` for the node.
    pub fn handle(&mut self, msg: Msg, ctx: &mut Context<'_, Msg, ControlWorld>) -> HandlerResult {
        match self {
            Endpoint::Plant(p) => p.handle(msg, ctx),
            Endpoint::Controller(c) => c.handle(msg, ctx),
        }
    }
}
