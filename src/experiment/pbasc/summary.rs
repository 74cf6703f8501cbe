//! What a `kind = "pbasc"` run reports in `summary.json`, as typed records (`docs/outputs.md`,
//! `docs/pbasc.md`); the run fills them and serialises them once (keys sorted on output, as
//! every summary's). A loop's figures ([`PbascLoopFigures`]) are also the `pbasc` part of a
//! PBASC loop of `kind = "control"` ([`SampledLoopFigures`]).

use std::collections::BTreeMap;

use serde::Serialize;

use crate::component::control_loop::pbasc::ErrStats;
use crate::component::cpu::CpuStats;
use crate::experiment::common::KernelFigures;
pub use crate::experiment::common::OdeFigures;

/// The whole `summary.json` of a PBASC run.
#[derive(Debug, Serialize)]
pub struct PbascSummary {
    /// Always `"pbasc"`.
    pub kind: &'static str,
    /// The run's seed.
    pub seed: u64,
    /// The simulated duration.
    pub duration_s: f64,
    /// The sampling policy's description (`experiment::sampling::policy`).
    pub sampling: crate::experiment::sampling::PolicyFigures,
    /// The event kernel's counts.
    pub kernel: KernelFigures,
    /// The network's statistics (`output::network::summary_json`).
    pub network: serde_json::Value,
    /// The loop's figures at the top level, or the `[loops]` aggregates and each loop's.
    #[serde(flatten)]
    pub loops: LoopsPart,
    /// The node CPUs by node name; absent without `[nodes]`.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub nodes: BTreeMap<String, CpuStats>,
}

/// The loop part of [`PbascSummary`], merged into its top level.
#[derive(Debug, Serialize)]
#[serde(untagged)]
pub enum LoopsPart {
    /// Without `[loops]`: the one loop's figures.
    One(Box<PbascLoopFigures>),
    /// With `[loops]`: the aggregates (`loops`), each loop (`per_loop`), and whether every
    /// loop's energy checks hold (`energy`).
    Many {
        /// The aggregates over the loops.
        loops: LoopsFigures,
        /// Each loop, in loop order.
        per_loop: Vec<PerLoopFigures>,
        /// `{ all_hold }`.
        energy: AllHold,
    },
}

/// One loop's figures.
#[derive(Debug, Serialize)]
pub struct PbascLoopFigures {
    /// Per joint, its tracking errors.
    pub joints: Vec<JointFigures>,
    /// Samples sent by the plant.
    pub samples_sent: u64,
    /// Samples received by the controller.
    pub samples_received: u64,
    /// Samples lost by the network.
    pub samples_lost: u64,
    /// Samples dropped by the controller as stale.
    pub samples_dropped_stale: u64,
    /// Replies sent by the controller.
    pub replies_sent: u64,
    /// Replies received by the plant.
    pub replies_received: u64,
    /// Replies lost by the network.
    pub replies_lost: u64,
    /// Replies that became the held value.
    pub replies_applied: u64,
    /// Replies dropped by A5 (duplicate or older).
    pub replies_dropped_stale: u64,
    /// Replies replaced by a newer one before they could be held.
    pub replies_superseded: u64,
    /// Sampling periods that ended with a null packet held (A6).
    pub null_packets: u64,
    /// Sampling periods that ended with the old value kept.
    pub held_over: u64,
    /// Mean spacing of the sampling instants.
    pub mean_sampling_interval_s: f64,
    /// The passivity checks (22)-(24) and the port energies.
    pub energy: EnergyFigures,
    /// The plant integrator's work.
    pub ode: OdeFigures,
}

/// One joint's tracking errors (radians for revolute joints).
#[derive(Debug, Serialize)]
pub struct JointFigures {
    /// The joint's number, from 1.
    pub joint: usize,
    /// The joint's name in the URDF (empty if it has none).
    pub name: String,
    /// |y - y_da| over the log grid.
    pub tracking_error_vs_yda_rad: ErrFigures,
    /// |y - y_d| over the log grid.
    pub tracking_error_vs_yd_rad: ErrFigures,
}

/// Mean, RMS and maximum of |err| ([`ErrStats`]).
#[derive(Debug, Serialize)]
pub struct ErrFigures {
    /// Mean |err|.
    pub mean: f64,
    /// RMS of err.
    pub rms: f64,
    /// Max |err|.
    pub max: f64,
}

impl ErrFigures {
    /// The figures of `s`.
    pub fn of(s: &ErrStats) -> ErrFigures {
        ErrFigures {
            mean: s.mean(),
            rms: s.rms(),
            max: s.max_abs,
        }
    }
}

/// The energy report of a loop (`control::energy::EnergyReport`).
#[derive(Debug, Serialize)]
pub struct EnergyFigures {
    /// The horizon checked.
    pub horizon_s: f64,
    /// Sampling intervals checked.
    pub intervals: u64,
    /// VPS (23); `pending_sample` is the part of the sample in flight at the horizon.
    pub vps_23: Vps23Figures,
    /// VPH (24).
    pub vph_24: Inequality,
    /// Sample and hold (22).
    pub sample_hold_22: Inequality,
    /// Energy into the plant's port.
    pub plant_port_energy: f64,
    /// Energy into the controller's port.
    pub controller_port_energy: f64,
    /// Σ of the controller's power samples.
    pub controller_power_sum: f64,
    /// Energy into the channel.
    pub channel_in: f64,
    /// Energy out of the channel.
    pub channel_out: f64,
    /// The channel gave out no more than it took in.
    pub channel_passive: bool,
    /// (22), (23) and (24) all hold.
    pub all_hold: bool,
    /// The tolerance of the checks.
    pub tolerance: ToleranceFigures,
}

/// One inequality `lhs <= rhs` (within the tolerance).
#[derive(Debug, Serialize)]
pub struct Inequality {
    /// Its left-hand side.
    pub lhs: f64,
    /// Its right-hand side.
    pub rhs: f64,
    /// Whether it holds.
    pub holds: bool,
}

/// The VPS inequality (23) and the sample pending at the horizon.
#[derive(Debug, Serialize)]
pub struct Vps23Figures {
    /// Its left-hand side.
    pub lhs: f64,
    /// Its right-hand side.
    pub rhs: f64,
    /// Whether it holds.
    pub holds: bool,
    /// The energy of the sample pending at the horizon.
    pub pending_sample: f64,
}

/// `control::energy::EnergyTolerance`.
#[derive(Debug, Serialize)]
pub struct ToleranceFigures {
    /// Relative part.
    pub rel: f64,
    /// Absolute part.
    pub abs: f64,
}

/// A loop's figures and its sampling policy's description.
#[derive(Debug, Serialize)]
pub struct SampledLoopFigures {
    /// The loop's figures.
    #[serde(flatten)]
    pub figures: PbascLoopFigures,
    /// The loop's sampling policy (`experiment::sampling::policy`).
    pub sampling: crate::experiment::sampling::PolicyFigures,
}

/// One element of `per_loop`: a loop's figures, sampling, nodes and node ids.
#[derive(Debug, Serialize)]
pub struct PerLoopFigures {
    /// The loop's number, from 1.
    #[serde(rename = "loop")]
    pub number: usize,
    /// The plant node's name.
    pub plant: String,
    /// The controller node's name.
    pub controller: String,
    /// The plant's node id.
    pub plant_node_id: u32,
    /// The controller's node id.
    pub controller_node_id: u32,
    /// The loop's figures and sampling.
    #[serde(flatten)]
    pub sampled: SampledLoopFigures,
}

/// The `[loops]` aggregates.
#[derive(Debug, Serialize)]
pub struct LoopsFigures {
    /// K.
    pub count: u32,
    /// `per_loop` or `shared`.
    pub controller: crate::experiment::loops::ControllerLayout,
    /// The stagger of the loops' starts.
    pub start_stagger_s: f64,
    /// The joint the tracking figures are of, from 1.
    pub focus_joint: usize,
    /// The focus joint's mean |y - y_da| over the loops.
    pub tracking_error_vs_yda_rad: OverLoops,
    /// Σ over the loops.
    pub samples_sent: u64,
    /// Σ over the loops.
    pub samples_received: u64,
    /// Σ over the loops.
    pub samples_lost: u64,
    /// Σ over the loops.
    pub replies_sent: u64,
    /// Σ over the loops.
    pub replies_received: u64,
    /// Σ over the loops.
    pub replies_lost: u64,
    /// Σ over the loops.
    pub null_packets: u64,
    /// The mean over the loops of their mean sampling intervals.
    pub mean_sampling_interval_s: f64,
    /// Loops whose energy checks all hold.
    pub energy_holding_loops: usize,
}

/// A loop figure's mean, best and worst over the loops.
#[derive(Debug, Serialize)]
pub struct OverLoops {
    /// The mean over the loops.
    pub mean_over_loops: f64,
    /// The smallest.
    pub best_loop_mean: f64,
    /// The largest.
    pub worst_loop_mean: f64,
    /// The loop with the largest, from 1.
    pub worst_loop: usize,
}

/// `{ all_hold }`.
#[derive(Debug, Serialize)]
pub struct AllHold {
    /// Every loop's energy checks hold.
    pub all_hold: bool,
}
