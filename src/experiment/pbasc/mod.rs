//! `kind = "pbasc"`: the paper's architecture (Fig. 2) around a URDF robot, with Γ_d or FSP
//! sampling, over any network model (see [`crate::component::control_loop::pbasc`] and `docs/pbasc.md`).

mod check;
mod report;
mod run;
mod summary;

use crate::experiment::control::{ArmSetup, Cpus, Simulated, simulate};
pub use check::prepare;
pub(crate) use check::{ArmKeys, ArmParams, check_arm};
pub(crate) use report::{loop_figures, node_cpus, samples_csv, trace_file_name};
pub use run::run;
pub(crate) use summary::SampledLoopFigures;
// The report helpers (`mean_err`, `energy_holds`, the file names) serve the checks and the run.
use report::*;

use crate::scenario::analysis::AnalysisSection;
use crate::scenario::outputs::OutputsSection;
use std::path::PathBuf;

use nalgebra::DVector;

use super::common::{Outcome, RunError, RunFiles, RunOptions};
use super::loops::{Layout, LoopsSection, TraceSelection, expand_network};
use super::network_section::NetworkSection;
use super::nodes::NodesSection;
use crate::component::control_loop::ControlWorld;
use crate::component::control_loop::pbasc::{LoopState, PbascLoops};
use crate::control::controller::BiasSchedule;
use crate::control::energy::EnergyTolerance;
use crate::control::packet::HoldConfig;
use crate::control::trajectory::Trajectory;
use crate::dynamics::Chain;
use crate::output::{fmt_f64, fmt_time_s};
use crate::rng::StreamFactory;
use crate::scenario::{Loaded, MatrixSpec, ScenarioError, Simulation, check_simulation, require};
use crate::time::{SimDuration, SimTime};

/// The whole file of a PBASC scenario.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PbascScenario {
    /// `[simulation]`.
    pub simulation: Simulation,
    /// `[plant]`: the robot H_p (30).
    pub plant: RobotSection,
    /// `[local_controller]`: H_lc (31)-(32).
    pub local_controller: LocalSection,
    /// `[wave]`: the scattering transform (18), (20).
    #[serde(default)]
    pub wave: WaveSection,
    /// `[sampling]`: Γ_d (11)-(16) or FSP.
    pub sampling: SamplingSection,
    /// `[controller]`: H_c (27).
    pub controller: ControllerSection,
    /// `[[trajectory]]`: y_d per joint, in joint order (A4).
    pub trajectory: Vec<Trajectory>,
    /// `[packets]`: A5/A6 handling options.
    #[serde(default)]
    pub packets: HoldConfig,
    /// `[energy]`: tolerance of the passivity checks (22)-(24).
    #[serde(default)]
    pub energy: EnergyTolerance,
    /// `[network]` (default: ideal).
    #[serde(default)]
    pub network: NetworkSection,
    /// `[nodes.plant]`, `[nodes.controller]`: node kernels (CPUs); absent: instantaneous nodes.
    #[serde(default, skip_serializing_if = "NodesSection::is_empty")]
    pub nodes: NodesSection,
    /// `[loops]`: K copies of the loop on one network (`docs/multi-loop.md`); absent: one loop
    /// with nodes `plant` and `controller`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub loops: Option<LoopsSection>,
    /// `[analysis]`: the measurement window (`docs/outputs.md`).
    #[serde(default, skip_serializing_if = "AnalysisSection::is_default")]
    pub analysis: AnalysisSection,
    /// `[outputs]`: which files the run writes (default all; `docs/outputs.md`).
    #[serde(default, skip_serializing_if = "OutputsSection::is_all")]
    pub outputs: OutputsSection,
    /// `[sweep]`: read by `kairos sweep`, ignored by a single run.
    #[serde(default, skip_serializing)]
    #[schemars(with = "Option<serde_json::Map<String, serde_json::Value>>")]
    pub sweep: Option<toml::Table>,
}

/// `[plant]`: a URDF robot and its initial state.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RobotSection {
    /// URDF file, relative to the scenario file.
    pub urdf: PathBuf,
    /// Initial joint positions (rad or m); default: the trajectory at t = 0.
    #[serde(default)]
    pub q0: Option<Vec<f64>>,
    /// Initial joint velocities; default zero (the paper's "start at rest on the trajectory":
    /// `q0 = y_d(0)`, `qd0 = 0`, hence `s(0) = -y_d'(0)`).
    #[serde(default)]
    pub qd0: Option<Vec<f64>>,
    /// Gravity vector in the base frame (m/s²); default (0, 0, -9.81).
    #[serde(default)]
    pub gravity_m_per_s2: Option<[f64; 3]>,
}

/// `[local_controller]`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LocalSection {
    /// Λ of (5), (32), in 1/s: a positive diagonal matrix (scalar or list).
    pub lambda_per_s: MatrixSpec,
}

/// `[wave]`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct WaveSection {
    /// Wave impedance b > 0 of (18), (20).
    pub b: f64,
}

impl Default for WaveSection {
    fn default() -> Self {
        WaveSection { b: 1.0 }
    }
}

pub use super::sampling::SamplingSection;

/// `[controller]`: H_c (27).
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(rename = "PbascControllerSection")]
pub struct ControllerSection {
    /// K_c: positive diagonal (scalar or list).
    pub k_c: MatrixSpec,
    /// The bias r_c(t): `[[controller.bias]] joint = 1, value = 0.9, from = "3 s", until =
    /// "10 s"` (0-based joint index).
    #[serde(default)]
    pub bias: BiasSchedule,
}

/// Node names of this kind on link models, in node-id order (without `[loops]`).
pub fn node_names() -> Vec<String> {
    Layout::single().names
}

/// A validated PBASC scenario with its robot loaded.
pub struct Prepared {
    /// The file, resolved.
    pub s: PbascScenario,
    /// The robot.
    pub chain: Chain,
    /// Λ diagonal.
    pub lambda: DVector<f64>,
    /// K_c diagonal.
    pub k_c: DVector<f64>,
}
