//! The paper's PBASC architecture (Fig. 2) as event handlers around a continuous plant.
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
//! A world holds one or more loops ([`LoopState`], addressed by [`LoopAddress`]) on one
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

use super::cpu::NodeCpu;
use super::{HasNet, Msg, NetHost, arm};
use crate::control::controller::{BiasSchedule, NetworkedController};
use crate::control::energy::{EnergyMonitor, IntervalQuadrature};
use crate::control::local::tracking;
use crate::control::packet::{PlantReceiver, SeqFilter};
use crate::control::scattering::Scattering;
use crate::control::trajectory::{JointTrajectories, TrajectorySample};
use crate::control::trigger::SamplingPolicy;
use crate::control::vps;
use crate::dynamics::{Chain, Workspace};
use crate::kernel::{Component, Context, HandlerResult};
use crate::net::{Destination, FlowId, NetEvent, NodeId, PacketId, SendRequest};
use crate::node::{HandlerId, JobId, NodeEvent, TaskId};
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

/// Where a node's CPU lives in the world.
#[derive(Clone, Copy, Debug)]
enum CpuSlot {
    /// The plant node of loop `k`.
    Plant(usize),
    /// Controller node `c`.
    Controller(usize),
}

impl CpuSlot {
    fn of(self, w: &mut PbascWorld) -> &mut Option<NodeCpu> {
        match self {
            CpuSlot::Plant(k) => &mut w.loops[k].plant_cpu,
            CpuSlot::Controller(c) => &mut w.controller_cpus[c],
        }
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
/// Segment action: read the sensor and form `u_p[i]` by the VPS (25) (plant, `sampler`).
pub const ACTION_READ: u32 = 1;
/// Segment action: compute (20) + (27) for the sample (controller, `controller`).
pub const ACTION_COMPUTE: u32 = 2;
/// Segment action: hand the packet to the network (both loop tasks).
pub const ACTION_SEND: u32 = 3;
/// Task index of the loop task on a node CPU (`sampler` on the plant, `controller` on the
/// controller); other tasks are background load.
pub const LOOP_TASK: TaskId = 0;
/// Handler index of the network receive interrupt on a node CPU, when it has one.
pub const NET_RX: HandlerId = 0;

/// Hands the calling node every event its CPU reports at now, until there are none (handling
/// one may make more due at the same instant). `Ok(false)` if the node has no CPU.
fn drain_cpu<N>(
    node: &mut N,
    ctx: &mut Context<'_, Msg, PbascWorld>,
    cpu: CpuSlot,
    on_event: fn(&mut N, NodeEvent, &mut Context<'_, Msg, PbascWorld>) -> HandlerResult,
) -> Result<bool, Box<dyn std::error::Error + Send + Sync>> {
    let now = ctx.now();
    loop {
        let Some(c) = cpu.of(ctx.world()).as_mut() else {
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
        if let Some(c) = cpu.of(ctx.world()).as_mut() {
            c.recycle(evs);
        }
    }
}

/// Re-arms the CPU timer of the calling node (the CPU is taken out of the world for the call).
fn rearm_cpu(ctx: &mut Context<'_, Msg, PbascWorld>, cpu: CpuSlot) -> HandlerResult {
    let Some(mut c) = cpu.of(ctx.world()).take() else {
        return Ok(());
    };
    let r = c.rearm(ctx, TIMER_CPU);
    *cpu.of(ctx.world()) = Some(c);
    r
}
