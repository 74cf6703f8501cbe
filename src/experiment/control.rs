//! `kind = "control"`: loops composed of parts in TOML (`docs/control-loops.md`), run by
//! [`crate::component::control_loop`].
//!
//! Each `[[loops]]` entry names its parts by `kind`; the parts are read in two stages so that
//! every error is located at its key: the tables are first taken as TOML, then each is read as
//! the part its `kind` names, and an error in a part is placed at `loops.<i>.<part>.<field>`.

use crate::scenario::analysis::AnalysisSection;
use crate::scenario::outputs::OutputsSection;
use std::collections::BTreeMap;
use std::path::PathBuf;

use nalgebra::{DMatrix, DVector};

use super::loops::Layout;
use super::network_section::NetworkSection;
use super::nodes::{ControllerTask, SamplerTask};
use super::pbasc::{ArmSetup, Simulated};
use super::sampling::SamplingSection;
use super::{Outcome, RunError, RunFiles, RunOptions};
use crate::component::control_loop::{
    CPU_TAG, ControlWorld, CpuNode, Disturbance, Law, Logger, LoopAddr, LoopRt, MeasurementNoise,
    Node, OnMissing, TaskRole, WARMUP_TAG, check_tag, node_component,
};
use crate::component::cpu::NodeCpu;
use crate::component::pbasc::{ACTION_COMPUTE, ACTION_READ, ACTION_SEND};
use crate::component::pbasc::{LoopAddress, LoopState};
use crate::component::{Msg, NetDriver, NetHost};
use crate::control::controller::BiasSchedule;
use crate::control::energy::EnergyTolerance;
use crate::control::law::{ControlLaw, DiscreteLti, StateFeedback};
use crate::control::packet::{HoldConfig, MissingReply, ReplyTiming};
use crate::control::pid::{Pid, PidParams};
use crate::control::sampling_rule::{SamplingRule, Trigger};
use crate::control::trajectory::Trajectory;
use crate::control::trigger::{Comparison, RhoSpec};
use crate::dynamics::Chain;
use crate::kernel::{ComponentId, Kernel, TieOrder};
use crate::lti::{Lti, LtiError, LtiPlant, QuadraticCost};
use crate::node::{
    ClockConfig, NodeKernel, NodeKernelConfig, SchedulerConfig, SegmentConfig, TaskConfig,
};
use crate::output::{Trace, fmt_f64, fmt_time_s};
use crate::rng::StreamFactory;
use crate::scenario::limits;
use crate::scenario::{Loaded, MatrixSpec, ScenarioError, Simulation, check_simulation, require};
use crate::time::{SimDuration, SimTime};

/// The largest number of loops (flows 0 .. 2K stay below the traffic sources' default flows,
/// 1000 + i).
pub const MAX_LOOPS: usize = 500;

/// A matrix written row by row: `[[1.0, 0.0], [0.0, 1.0]]`.
pub type Rows = Vec<Vec<f64>>;

/// The whole file of a `kind = "control"` scenario, as read.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ControlScenario {
    /// `[simulation]`.
    pub simulation: Simulation,
    /// `[network]` (default: ideal).
    #[serde(default)]
    pub network: NetworkSection,
    /// `[[loops]]`: one entry per loop.
    pub loops: Vec<LoopEntry>,
    /// `[nodes.<node>]`: CPUs of loop endpoint nodes (default: none, execution takes no time).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub nodes: BTreeMap<String, ControlNodeSection>,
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

/// `[nodes.<node>]` of a control scenario: the CPU of a loop endpoint node. Every loop whose
/// plant is on the node gets a task `<loop>.sampler` (segments `read`, `send`); every loop
/// whose controller is on it a task `<loop>.controller` (segments `compute`, `send`); then the
/// background tasks (`docs/control-loops.md`, "Node CPUs").
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ControlNodeSection {
    /// Scheduling policy (default `fixed_priority`, preemptive).
    #[serde(default)]
    pub scheduler: SchedulerConfig,
    /// Context-switch overhead per dispatch (default 0).
    #[serde(default)]
    pub context_switch: SimDuration,
    /// The sampler task of each loop whose plant is on this node.
    #[serde(default)]
    pub sampler: SamplerTask,
    /// The controller task of each loop whose controller is on this node.
    #[serde(default)]
    pub controller: ControllerTask,
    /// Background tasks (their segments' `action` is ignored).
    #[serde(default)]
    pub background: Vec<TaskConfig>,
}

impl ControlNodeSection {
    /// The node-kernel configuration of node `node` for `loops` (each loop's name, plant node
    /// and controller node): the loop tasks in loop order (the sampler before the controller
    /// of a loop), then the background tasks; with the role of each loop task.
    pub fn kernel_config(
        &self,
        node: &str,
        loops: &[(&str, &str, &str)],
    ) -> (NodeKernelConfig, Vec<TaskRole>) {
        let mut tasks = Vec::new();
        let mut roles = Vec::new();
        let seg = |exec: &crate::node::ExecTime, action| SegmentConfig {
            exec: exec.clone(),
            action,
        };
        for (i, &(name, plant_node, controller_node)) in loops.iter().enumerate() {
            if plant_node == node {
                let t = &self.sampler;
                tasks.push(TaskConfig {
                    name: format!("{name}.sampler"),
                    period: None,
                    offset: SimDuration::ZERO,
                    deadline: t.deadline,
                    priority: Some(t.priority),
                    segments: vec![seg(&t.read, ACTION_READ), seg(&t.send, ACTION_SEND)],
                    overrun: t.overrun,
                });
                roles.push(TaskRole::Sampler(i));
            }
            if controller_node == node {
                let t = &self.controller;
                tasks.push(TaskConfig {
                    name: format!("{name}.controller"),
                    period: None,
                    offset: SimDuration::ZERO,
                    deadline: t.deadline,
                    priority: Some(t.priority),
                    segments: vec![seg(&t.compute, ACTION_COMPUTE), seg(&t.send, ACTION_SEND)],
                    overrun: t.overrun,
                });
                roles.push(TaskRole::Controller(i));
            }
        }
        tasks.extend(self.background.iter().cloned().map(|mut t| {
            for s in &mut t.segments {
                s.action = 0;
            }
            t
        }));
        (
            NodeKernelConfig {
                name: node.to_string(),
                scheduler: self.scheduler,
                context_switch: self.context_switch,
                clock: ClockConfig::default(),
                tasks,
                interrupts: Vec::new(),
            },
            roles,
        )
    }
}

/// Each loop's (name, plant node, controller node), as [`ControlNodeSection::kernel_config`]
/// takes them.
fn loop_nodes(loops: &[ResolvedLoop]) -> Vec<(&str, &str, &str)> {
    loops
        .iter()
        .map(|lp| (&*lp.name, &*lp.plant_node, &*lp.controller_node))
        .collect()
}

/// The kernel configuration of every node CPU (`[nodes.<node>]`) of a resolved control
/// scenario (the text of a run's `scenario.resolved.toml`), as the run builds them; empty if
/// the text does not parse. The schedule charts take their rows and deadlines from these.
pub fn node_configs(resolved: &str) -> Vec<NodeKernelConfig> {
    let Ok(s) = toml::from_str::<ControlScenario>(resolved) else {
        return Vec::new();
    };
    let names: Vec<(String, (String, String))> = s
        .loops
        .iter()
        .map(|e| (e.name.clone(), e.node_names()))
        .collect();
    let loops: Vec<(&str, &str, &str)> = names
        .iter()
        .map(|(n, (p, c))| (n.as_str(), p.as_str(), c.as_str()))
        .collect();
    s.nodes
        .iter()
        .map(|(node, sec)| sec.kernel_config(node, &loops).0)
        .collect()
}

/// One `[[loops]]` entry as read: its parts are TOML tables until their `kind` is known.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(rename = "ControlLoop")]
pub struct LoopEntry {
    /// Unique name (letters, digits, `_`, `-`); its nodes are `<name>.plant` and
    /// `<name>.controller` unless `plant_node` / `controller_node` name others.
    pub name: String,
    /// The network node of the plant, sampler and hold (default `<name>.plant`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant_node: Option<String>,
    /// The network node of the controller (default `<name>.controller`; several loops may
    /// name the same one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller_node: Option<String>,
    /// `[loops.plant]`.
    #[schemars(with = "PlantSpec")]
    pub plant: toml::Table,
    /// `[loops.sampler]`.
    #[schemars(with = "SamplerSpec")]
    pub sampler: toml::Table,
    /// `[loops.controller]`.
    #[schemars(with = "ControllerSpec")]
    pub controller: toml::Table,
    /// `[[loops.reference]]`: one per output (default: 0 for every output).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    #[schemars(with = "Vec<Trajectory>")]
    pub reference: Vec<toml::Table>,
    /// `[loops.cost]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(with = "Option<CostSpec>")]
    pub cost: Option<toml::Table>,
    /// `[loops.hold]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(with = "Option<HoldSpec>")]
    pub hold: Option<toml::Table>,
}

impl LoopEntry {
    /// The loop's plant and controller nodes: `plant_node` / `controller_node`, by default
    /// `<name>.plant` and `<name>.controller`.
    pub fn node_names(&self) -> (String, String) {
        (
            self.plant_node
                .clone()
                .unwrap_or_else(|| format!("{}.plant", self.name)),
            self.controller_node
                .clone()
                .unwrap_or_else(|| format!("{}.controller", self.name)),
        )
    }
}

/// `[loops.plant]`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum PlantSpec {
    /// x' = A x + B u (+ G w), y = C x (+ D u), advanced by the matrix exponential.
    Lti {
        /// A, n x n.
        a: Rows,
        /// B, n x m.
        b: Rows,
        /// C, q x n.
        c: Rows,
        /// D, q x m (default 0).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        d: Option<Rows>,
        /// G, n x p (default: no disturbance input).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        g: Option<Rows>,
        /// x(0) (default 0).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        x0: Option<Vec<f64>>,
        /// The process disturbance w entering through G (default none: w = 0).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        disturbance: Option<DisturbanceSpec>,
    },
    /// A URDF robot: torque input, y = q (joint positions), advanced by the scenario's
    /// integrator (`simulation.integrator`). Runs with the `pbasc` controller.
    Urdf {
        /// URDF file, relative to the scenario file.
        urdf: PathBuf,
        /// q(0) (default: the references at t = 0).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        q0: Option<Vec<f64>>,
        /// q̇(0) (default 0).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        qd0: Option<Vec<f64>>,
        /// Gravity in the base frame, m/s² (default (0, 0, −9.81)).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        gravity_m_per_s2: Option<[f64; 3]>,
    },
    /// An FMU (FMI 2.0 or 3.0, Model Exchange or Co-Simulation): u into its `inputs`, y from
    /// its `outputs` (`docs/control-loops.md`, "FMU plants").
    Fmu(crate::fmu::FmuSpec),
}

/// `[loops.plant.disturbance]`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DisturbanceSpec {
    /// w constant over [k T, (k + 1) T), w_k ~ N(0, covariance) independent, drawn from the
    /// stream `loop.<name>.disturbance`.
    PiecewiseConstantGaussian {
        /// T.
        period: SimDuration,
        /// p x p, symmetric positive semidefinite.
        covariance: Rows,
    },
}

/// `[loops.sampler.noise]`: measurement noise added to y at every read.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct NoiseSpec {
    /// Standard deviation per output (q entries, ≥ 0): y_j + std_j ξ, ξ ~ N(0, 1) from the
    /// stream `loop.<name>.measurement`.
    pub std: Vec<f64>,
}

/// `[loops.sampler]` (runs on the plant node).
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SamplerSpec {
    /// A sample every `period`, the first at t = 0.
    Periodic {
        /// The period.
        period: SimDuration,
        /// Measurement noise (default none).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        noise: Option<NoiseSpec>,
    },
    /// Periodic event-triggered control (Heemels et al. 2013): checked every `period`, sends
    /// iff ‖y − ŷ‖₂ > σ ‖y‖₂ (ŷ: the last sample sent); the first check always sends.
    EventTriggered {
        /// The check period.
        period: SimDuration,
        /// σ ≥ 0.
        sigma: f64,
        /// Measurement noise (default none).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        noise: Option<NoiseSpec>,
    },
    /// Send-on-delta checked every `period`: sends iff ‖y − ŷ‖∞ > δ; the first check always
    /// sends.
    SendOnDelta {
        /// The check period.
        period: SimDuration,
        /// δ ≥ 0.
        delta: f64,
        /// Measurement noise (default none).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        noise: Option<NoiseSpec>,
    },
    /// PBASC's self-triggered Γ_d (11)-(16) (`docs/pbasc.md`): at each sample the next
    /// interval is chosen in [T_min, T_max] on the Δ grid. Runs with the `pbasc` controller.
    GammaD {
        /// T_min (15).
        t_min: SimDuration,
        /// T_max (16).
        t_max: SimDuration,
        /// Δ (14).
        delta: SimDuration,
        /// P of V(e) = eᵀPe (11), positive definite (scalar, diagonal or full).
        p: MatrixSpec,
        /// ρ of (12)-(13) (default `{ fraction_of_rho0 = 0.5 }`).
        #[serde(default)]
        rho: RhoSpec,
        /// How h_d <= 0 is decided (default a dead band, `docs/pbasc.md`).
        #[serde(default)]
        comparison: Comparison,
    },
}

impl SamplerSpec {
    /// The check period; for Γ_d the shortest interval, T_min (what bounds the samples).
    fn period(&self) -> SimDuration {
        match self {
            SamplerSpec::Periodic { period, .. }
            | SamplerSpec::EventTriggered { period, .. }
            | SamplerSpec::SendOnDelta { period, .. } => *period,
            SamplerSpec::GammaD { t_min, .. } => *t_min,
        }
    }
    fn noise(&self) -> Option<&NoiseSpec> {
        match self {
            SamplerSpec::Periodic { noise, .. }
            | SamplerSpec::EventTriggered { noise, .. }
            | SamplerSpec::SendOnDelta { noise, .. } => noise.as_ref(),
            SamplerSpec::GammaD { .. } => None,
        }
    }
    /// The rule of a sampler on the period grid (Γ_d is not one: it runs on the PBASC loop).
    fn rule(&self) -> SamplingRule {
        match *self {
            SamplerSpec::Periodic { .. } | SamplerSpec::GammaD { .. } => SamplingRule::Periodic,
            SamplerSpec::EventTriggered { sigma, .. } => SamplingRule::EventTriggered { sigma },
            SamplerSpec::SendOnDelta { delta, .. } => SamplingRule::SendOnDelta { delta },
        }
    }
    /// The PBASC sampling section of a sampler on a PBASC loop: Γ_d, or a periodic sampler
    /// as the paper's FSP.
    fn pbasc_section(&self) -> Option<SamplingSection> {
        match self {
            SamplerSpec::GammaD {
                t_min,
                t_max,
                delta,
                p,
                rho,
                comparison,
            } => Some(SamplingSection::GammaD {
                t_min: *t_min,
                t_max: *t_max,
                delta: *delta,
                p: p.clone(),
                rho: *rho,
                comparison: *comparison,
            }),
            SamplerSpec::Periodic { period, .. } => Some(SamplingSection::Fsp { period: *period }),
            _ => None,
        }
    }
}

/// `[loops.controller]` (runs on the controller node when a sample arrives).
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ControllerSpec {
    /// u = −K y (+ L r).
    StateFeedback {
        /// K, m x q.
        k: Rows,
        /// L, m x q (default 0).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        l: Option<Rows>,
    },
    /// Åström & Wittenmark's PID, listing 8.1 (one input, one output).
    Pid {
        /// Gain K.
        k: f64,
        /// Integral time T_i (default: no integral action).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        ti: Option<SimDuration>,
        /// Derivative time T_d (default 0: no derivative action).
        #[serde(default)]
        td: SimDuration,
        /// Derivative filter N (default 10).
        #[serde(default = "default_n")]
        n: f64,
        /// Set-point weight b (default 1).
        #[serde(default = "default_b")]
        b: f64,
        /// Lower limit of u (default none).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        u_min: Option<f64>,
        /// Upper limit of u (default none).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        u_max: Option<f64>,
        /// Anti-windup tracking time T_t (default: no tracking).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        tt: Option<SimDuration>,
    },
    /// x_c⁺ = A_c x_c + B_c e, u = C_c x_c + D_c e, e = r − y.
    DiscreteLti {
        /// A_c.
        a: Rows,
        /// B_c.
        b: Rows,
        /// C_c.
        c: Rows,
        /// D_c.
        d: Rows,
    },
    /// PBASC (`docs/pbasc.md`): the local controller H_lc (31)-(32) at the plant, the wave
    /// channel (18), (20) with the passive sampler and hold, and the networked controller
    /// H_c (27). Needs a `urdf` plant and a `gamma_d` or `periodic` sampler.
    Pbasc {
        /// K_c of (27): positive diagonal (scalar or list).
        k_c: MatrixSpec,
        /// Λ of (5), (32), in 1/s: positive diagonal (scalar or list).
        lambda_per_s: MatrixSpec,
        /// Wave impedance b > 0 of (18), (20) (default 1).
        #[serde(default = "default_b")]
        b: f64,
        /// The bias r_c(t) of (27): `[{ joint = 1, value = 0.9, from = "3 s", until = "10 s" }]`
        /// (0-based joint index; default none).
        #[serde(default)]
        bias: BiasSchedule,
        /// When a reply is applied: `"on_arrival"` (default) or `"next_sample"`.
        #[serde(default)]
        reply_timing: ReplyTiming,
        /// Tolerance of the energy checks (22)-(24) (default rel 1e-6, abs 1e-12).
        #[serde(default)]
        energy: EnergyTolerance,
    },
    /// A law supplied by the caller of the run: a Python function given as
    /// `kairos.run(..., controllers={"<loop>": fn})` (`docs/python.md`), called where a
    /// built-in law would compute. Its dimensions are the plant's. `kairos check` accepts it;
    /// `kairos run` and `kairos sweep` refuse it at `loops.<i>.controller.kind` (no Python
    /// function there).
    Python {},
}

impl ControllerSpec {
    /// The `kind` as written in the file.
    pub fn kind(&self) -> &'static str {
        match self {
            ControllerSpec::StateFeedback { .. } => "state_feedback",
            ControllerSpec::Pid { .. } => "pid",
            ControllerSpec::DiscreteLti { .. } => "discrete_lti",
            ControllerSpec::Pbasc { .. } => "pbasc",
            ControllerSpec::Python {} => "python",
        }
    }
}

fn default_n() -> f64 {
    10.0
}
fn default_b() -> f64 {
    1.0
}

/// `[loops.cost]`: J = ∫ (xᵀ Q_x x + eᵀ Q_y e + uᵀ R u) dt, e = r − y; each weight optional
/// (default 0), symmetric positive semidefinite.
#[derive(
    Debug, Clone, Default, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema,
)]
#[serde(deny_unknown_fields)]
pub struct CostSpec {
    /// Q_x, n x n.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q_x: Option<Rows>,
    /// Q_y, q x q.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q_y: Option<Rows>,
    /// R, m x m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub r: Option<Rows>,
}

/// `[loops.hold]` at the plant.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct HoldSpec {
    /// `"zoh"` (the only hold so far): the last control that arrived is applied from its
    /// arrival until the next; u = 0 before the first.
    #[serde(default = "default_hold")]
    pub kind: String,
    /// `"hold"` (default): keep the last control; `"zero"`: at a check where the control of
    /// the last sample sent has not arrived, apply u = 0 until one arrives.
    #[serde(default)]
    pub on_missing: OnMissingSpec,
}

fn default_hold() -> String {
    "zoh".into()
}

impl Default for HoldSpec {
    fn default() -> Self {
        HoldSpec {
            kind: default_hold(),
            on_missing: OnMissingSpec::Hold,
        }
    }
}

/// `on_missing`.
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    Eq,
    serde::Deserialize,
    serde::Serialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum OnMissingSpec {
    /// Keep the last control.
    #[default]
    Hold,
    /// Apply zero.
    Zero,
}

/// One loop, every part read and every default filled in (what `kairos explain` prints).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ResolvedLoop {
    /// Name.
    pub name: String,
    /// Plant node.
    pub plant_node: String,
    /// Controller node.
    pub controller_node: String,
    /// Plant.
    pub plant: PlantSpec,
    /// Sampler.
    pub sampler: SamplerSpec,
    /// Controller.
    pub controller: ControllerSpec,
    /// One reference per output.
    pub reference: Vec<Trajectory>,
    /// Cost weights.
    pub cost: CostSpec,
    /// Hold.
    pub hold: HoldSpec,
}

/// The resolved scenario.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ResolvedScenario {
    /// `[simulation]`.
    pub simulation: Simulation,
    /// `[network]`.
    pub network: NetworkSection,
    /// `[[loops]]`.
    pub loops: Vec<ResolvedLoop>,
    /// `[nodes.<node>]`.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub nodes: BTreeMap<String, ControlNodeSection>,
    /// `[outputs]`.
    #[serde(skip_serializing_if = "OutputsSection::is_all")]
    pub outputs: OutputsSection,
    /// `[analysis]`.
    #[serde(skip_serializing_if = "AnalysisSection::is_default")]
    pub analysis: AnalysisSection,
}

/// A checked scenario with its built parts' matrices.
pub struct Prepared {
    /// The resolved scenario.
    pub s: ResolvedScenario,
    /// Per loop: the plant system, x0 and the cost weights.
    pub plants: Vec<(Lti, DVector<f64>, QuadraticCost)>,
    /// Network node names in node-id order (the loop endpoints).
    pub nodes: Vec<String>,
    /// The PBASC loop of a scenario whose loop is one (then `plants` is empty).
    pub pbasc: Option<PbascLoop>,
}

/// A PBASC loop's checked parts: what [`super::pbasc::simulate`] runs.
pub struct PbascLoop {
    /// The robot.
    pub chain: Chain,
    /// Λ diagonal.
    pub lambda: DVector<f64>,
    /// K_c diagonal.
    pub k_c: DVector<f64>,
    /// Γ_d or FSP.
    pub section: SamplingSection,
    /// A5/A6 at the plant.
    pub packets: HoldConfig,
    /// Q_y (n x n) of the cost on the log grid.
    pub q_y: DMatrix<f64>,
}

/// A loop's references, cost weights and hold, as resolved.
type LoopRest = (Vec<Trajectory>, CostSpec, HoldSpec);

/// Checks a loop of urdf plant, `gamma_d` or `periodic` sampler and `pbasc` controller (any
/// other combination with one of these parts is an error at the part that does not fit);
/// returns its parts and the loop's references, cost and hold.
fn prepare_pbasc(
    l: &Loaded,
    base: &str,
    e: &LoopEntry,
    plant: &PlantSpec,
    sampler: &SamplerSpec,
    controller: &ControllerSpec,
) -> Result<(PbascLoop, LoopRest), ScenarioError> {
    let src = l.source();
    let (pk, sk, ck) = (
        format!("{base}.plant"),
        format!("{base}.sampler"),
        format!("{base}.controller"),
    );
    let ControllerSpec::Pbasc {
        k_c,
        lambda_per_s,
        b,
        bias,
        reply_timing,
        energy,
    } = controller
    else {
        let what = match (plant, sampler) {
            (PlantSpec::Urdf { .. }, _) => "a urdf plant",
            _ => "the gamma_d sampler",
        };
        return Err(src.error_key(
            &format!("{ck}.kind"),
            format!(
                "{what} runs with the pbasc controller for now (Γ_d and the wave channel act on a \
                 robot's joints; other controllers on a URDF robot are not available yet, \
                 docs/control-loops.md)"
            ),
        ));
    };
    let PlantSpec::Urdf {
        urdf,
        q0,
        qd0,
        gravity_m_per_s2,
    } = plant
    else {
        return Err(src.error_key(
            &ck,
            "the pbasc controller needs a plant that Γ_d and the wave channel can act on: a \
             `urdf` plant (torque input, y = q); this plant is `lti`",
        ));
    };
    let Some(section) = sampler.pbasc_section() else {
        return Err(src.error_key(
            &format!("{sk}.kind"),
            "the pbasc controller samples with `gamma_d` (Γ_d, (11)-(16)) or `periodic` (the \
             paper's FSP)",
        ));
    };
    if sampler.noise().is_some() {
        return Err(src.error_key(
            &format!("{sk}.noise"),
            "measurement noise is not available on a pbasc loop yet",
        ));
    }
    let chain = super::load_robot_at(l, &format!("{pk}.urdf"), urdf, *gravity_m_per_s2)?;
    let n = chain.dof();
    require(
        &src,
        n > 0,
        &format!("{pk}.urdf"),
        "the robot has no movable joint",
    )?;
    require(
        &src,
        e.reference.is_empty() || e.reference.len() == n,
        &format!("{base}.reference"),
        format!(
            "{} references given; the robot has {n} joints (one [[loops.reference]] per joint, in \
             order, or none for 0)",
            e.reference.len()
        ),
    )?;
    let mut reference = Vec::with_capacity(n);
    for (j, t) in e.reference.iter().enumerate() {
        let key = format!("{base}.reference.{j}");
        let tr = part::<Trajectory>(l, &key, t)?;
        tr.validate().map_err(|m| src.error_key(&key, m))?;
        reference.push(tr);
    }
    if reference.is_empty() {
        reference = vec![Trajectory::Constant { value: 0.0 }; n];
    }
    let keys = [
        format!("{pk}.q0"),
        format!("{pk}.qd0"),
        format!("{ck}.lambda_per_s"),
        format!("{ck}.b"),
        format!("{ck}.k_c"),
        format!("{ck}.bias"),
        format!("{ck}.energy"),
    ];
    let (lambda, k_c) = super::pbasc::check_arm(
        &src,
        n,
        &super::pbasc::ArmKeys {
            q0: &keys[0],
            qd0: &keys[1],
            lambda: &keys[2],
            b: &keys[3],
            k_c: &keys[4],
            bias: &keys[5],
            energy: &keys[6],
        },
        super::pbasc::ArmParams {
            q0,
            qd0,
            lambda: lambda_per_s,
            b: *b,
            k_c,
            bias,
            energy,
        },
    )?;
    super::sampling::check(&src, &sk, &section, n, &lambda)?;
    super::sampling::check_limits(&src, &sk, &section, l.allow_large)?;
    // The cost: only Q_y (e = r − y) on a robot for now.
    let ok = format!("{base}.cost");
    let cost: CostSpec = match &e.cost {
        Some(t) => part(l, &ok, t)?,
        None => CostSpec::default(),
    };
    for (key, given) in [("q_x", cost.q_x.is_some()), ("r", cost.r.is_some())] {
        require(
            &src,
            !given,
            &format!("{ok}.{key}"),
            "not available on a urdf plant yet: its cost weighs the tracking error only (q_y)",
        )?;
    }
    let q_y = match &cost.q_y {
        Some(rows) => {
            let m = matrix(rows).map_err(|msg| src.error_key(&format!("{ok}.q_y"), msg))?;
            require(
                &src,
                m.nrows() == n && m.ncols() == n,
                &format!("{ok}.q_y"),
                format!(
                    "is {}x{}; expected {n}x{n} (one row per joint)",
                    m.nrows(),
                    m.ncols()
                ),
            )?;
            crate::lti::check_psd("q_y", &m)
                .map_err(|e| src.error_key(&format!("{ok}.q_y"), e.to_string()))?;
            m
        }
        None => DMatrix::zeros(n, n),
    };
    // The hold: PBASC's VPH (24); `on_missing` is A6 (default "zero": a null packet).
    let hk = format!("{base}.hold");
    let given = e.hold.as_ref();
    let hold_kind = match given.and_then(|t| t.get("kind")) {
        Some(v) => v.as_str().unwrap_or_default().to_string(),
        None => "vph".to_string(),
    };
    require(
        &src,
        hold_kind == "vph",
        &format!("{hk}.kind"),
        format!(
            "`{hold_kind}`: a pbasc loop holds with `vph`, the passive hold of (24) (its default)"
        ),
    )?;
    let on_missing = match given {
        Some(t) if t.contains_key("on_missing") => {
            let mut t = t.clone();
            t.remove("kind");
            part::<HoldSpec>(l, &hk, &t)?.on_missing
        }
        _ => OnMissingSpec::Zero,
    };
    let packets = HoldConfig {
        reply_timing: *reply_timing,
        missing_reply: match on_missing {
            OnMissingSpec::Zero => MissingReply::Zero,
            OnMissingSpec::Hold => MissingReply::HoldLast,
        },
    };
    let hold = HoldSpec {
        kind: hold_kind,
        on_missing,
    };
    Ok((
        PbascLoop {
            chain,
            lambda,
            k_c,
            section,
            packets,
            q_y,
        },
        (reference, cost, hold),
    ))
}

/// Reads `table` as `T`, locating an error at `key.<field>` when the message names a field
/// of the table, else at `key`.
fn part<T: serde::de::DeserializeOwned>(
    l: &Loaded,
    key: &str,
    table: &toml::Table,
) -> Result<T, ScenarioError> {
    T::deserialize(toml::Value::Table(table.clone())).map_err(|e| {
        let msg = e.message().to_string();
        let field = table.keys().filter(|k| k.as_str() != "kind").find(|k| {
            msg.split(|c: char| !c.is_alphanumeric() && c != '_')
                .any(|w| w == k.as_str())
        });
        let at = match field {
            Some(f) => format!("{key}.{f}"),
            None if msg.starts_with("unknown variant") && table.contains_key("kind") => {
                format!("{key}.kind")
            }
            None => key.to_string(),
        };
        l.source().error_key(&at, msg)
    })
}

/// A row-major matrix from rows of equal length; the message says what is wrong.
fn matrix(rows: &Rows) -> Result<DMatrix<f64>, String> {
    let cols = rows.first().map_or(0, Vec::len);
    if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != cols) {
        return Err(format!(
            "row {} has {} entries but row 1 has {cols}: every row of a matrix has the same length",
            i + 1,
            r.len()
        ));
    }
    Ok(DMatrix::from_fn(rows.len(), cols, |i, j| rows[i][j]))
}

fn lti_error(l: &Loaded, base: &str, e: LtiError) -> ScenarioError {
    let name = match &e {
        LtiError::Shape { name, .. } | LtiError::NotPsd { name, .. } => *name,
        LtiError::NotFinite(name) => name,
    };
    l.source()
        .error_key(&format!("{base}.{name}"), e.to_string())
}

/// A loop name: 1 to 64 letters, digits, `_` or `-`.
fn valid_name(n: &str) -> bool {
    name_of(n, &['_', '-'])
}

/// A node name: a loop name's characters and `.` (`servo.plant`), at most 64; it becomes part
/// of file names (`schedule_<node>.csv`), so no `/` and no other character can reach a path.
fn valid_node_name(n: &str) -> bool {
    name_of(n, &['_', '-', '.'])
}

/// 1 to 64 characters, each an ASCII letter or digit or one of `extra`.
fn name_of(n: &str, extra: &[char]) -> bool {
    !n.is_empty()
        && n.len() <= 64
        && n.chars()
            .all(|c| c.is_ascii_alphanumeric() || extra.contains(&c))
}

/// Parses and validates; builds nothing that runs.
pub fn prepare(l: &Loaded) -> Result<Prepared, ScenarioError> {
    let s: ControlScenario = l
        .typed()
        .map_err(|e| super::network_section::locate_network_error(l, e))?;
    let src = l.source();
    check_simulation(&src, &s.simulation)?;
    super::check_analysis(l, &s.simulation)?;
    require(
        &src,
        !s.loops.is_empty(),
        "loops",
        "a control scenario needs at least one [[loops]] entry",
    )?;
    require(
        &src,
        s.loops.len() <= MAX_LOOPS,
        "loops",
        format!(
            "{} loops; at most {MAX_LOOPS} (their flows must stay below the traffic sources')",
            s.loops.len()
        ),
    )?;
    let mut loops = Vec::with_capacity(s.loops.len());
    let mut plants = Vec::with_capacity(s.loops.len());
    let mut pbasc: Option<PbascLoop> = None;
    let mut nodes: Vec<String> = Vec::new();
    // Where each node was named: `Some(key)` when a loop gave it explicitly.
    let mut origin: Vec<Option<String>> = Vec::new();
    // Sampler checks (timer events) and the rows of samples.csv (at most one per check).
    let mut checks = limits::TimerBudget::default();
    let mut samples_rows: u128 = 0;
    for (i, e) in s.loops.iter().enumerate() {
        let base = format!("loops.{i}");
        require(
            &src,
            valid_name(&e.name),
            &format!("{base}.name"),
            format!(
                "`{}`: a loop name is 1 to 64 letters, digits, `_` or `-`",
                e.name
            ),
        )?;
        if let Some(j) = s.loops[..i].iter().position(|o| o.name == e.name) {
            return Err(src.error_key(
                &format!("{base}.name"),
                format!("loop name `{}` is already used by loop {}", e.name, j + 1),
            ));
        }
        let plant: PlantSpec = part(l, &format!("{base}.plant"), &e.plant)?;
        let sampler: SamplerSpec = part(l, &format!("{base}.sampler"), &e.sampler)?;
        let controller: ControllerSpec = part(l, &format!("{base}.controller"), &e.controller)?;
        let on_pbasc = matches!(controller, ControllerSpec::Pbasc { .. })
            || matches!(plant, PlantSpec::Urdf { .. })
            || matches!(sampler, SamplerSpec::GammaD { .. });
        let (reference, cost, hold) = if on_pbasc {
            require(
                &src,
                s.loops.len() == 1,
                "loops",
                format!(
                    "a pbasc loop (urdf plant, pbasc controller) runs on the PBASC engine and must be \
                     the scenario's only loop for now; this scenario has {} loops (several PBASC \
                     loops on one network: kind = \"pbasc\" with [loops], docs/multi-loop.md)",
                    s.loops.len()
                ),
            )?;
            let (pb, parts) = prepare_pbasc(l, &base, e, &plant, &sampler, &controller)?;
            let (_, n_max) = super::sampling::min_interval(&format!("{base}.sampler"), &pb.section);
            let n_samples = limits::ticks(s.simulation.duration, n_max, 0);
            checks.add(format!("{base}.sampler"), n_samples, "sampling instants");
            samples_rows += n_samples;
            pbasc = Some(pb);
            parts
        } else {
            let cost: CostSpec = match &e.cost {
                Some(t) => part(l, &format!("{base}.cost"), t)?,
                None => CostSpec::default(),
            };
            let hold: HoldSpec = match &e.hold {
                Some(t) => part(l, &format!("{base}.hold"), t)?,
                None => HoldSpec::default(),
            };
            require(
                &src,
                hold.kind == "zoh",
                &format!("{base}.hold.kind"),
                format!("unknown hold `{}`: expected `zoh`", hold.kind),
            )?;
            // The plant.
            let pk = format!("{base}.plant");
            // An FMU plant is checked against its FMU; the rest of the loop is checked
            // against an LTI plant of its shape (zero matrices, never run).
            let shape = match &plant {
                PlantSpec::Fmu(f) => Some(crate::fmu::check(l, &pk, f)?.shape()),
                _ => None,
            };
            let PlantSpec::Lti {
                a,
                b,
                c,
                d,
                g,
                x0,
                disturbance,
            } = shape.as_ref().unwrap_or(&plant)
            else {
                return Err(src.error_key(&pk, "expected an lti plant"));
            };
            let m = |key: &str, rows: &Rows| {
                matrix(rows).map_err(|msg| src.error_key(&format!("{pk}.{key}"), msg))
            };
            let am = m("a", a)?;
            let bm = m("b", b)?;
            let cm = m("c", c)?;
            let dm = d.as_ref().map(|d| m("d", d)).transpose()?;
            let gm = g.as_ref().map(|g| m("g", g)).transpose()?;
            let sys = Lti::new(am, bm, cm, dm, gm).map_err(|e| lti_error(l, &pk, e))?;
            let (n, mi, q) = (sys.states(), sys.inputs(), sys.outputs());
            require(
                &src,
                mi > 0,
                &format!("{pk}.b"),
                "the plant needs at least one input (a column of b)",
            )?;
            require(
                &src,
                q > 0,
                &format!("{pk}.c"),
                "the plant needs at least one output (a row of c)",
            )?;
            let x0 = match x0 {
                Some(v) => {
                    require(
                        &src,
                        v.len() == n,
                        &format!("{pk}.x0"),
                        format!("{} entries; the plant has {n} states", v.len()),
                    )?;
                    DVector::from_column_slice(v)
                }
                None => DVector::zeros(n),
            };
            LtiPlant::new(sys.clone(), x0.clone(), &[]).map_err(|e| lti_error(l, &pk, e))?;
            if let Some(DisturbanceSpec::PiecewiseConstantGaussian { period, covariance }) =
                disturbance
            {
                let dk = format!("{pk}.disturbance");
                let p = sys.disturbances();
                require(
                    &src,
                    p > 0,
                    &dk,
                    "a disturbance enters through `g`, which this plant does not have",
                )?;
                require(
                    &src,
                    !period.is_zero(),
                    &format!("{dk}.period"),
                    "must be a positive duration",
                )?;
                limits::check_timer_duration(&src, &format!("{dk}.period"), *period)?;
                checks.add(
                    format!("{dk}.period"),
                    limits::ticks(s.simulation.duration, *period, 0),
                    "disturbance changes",
                );
                let cov = matrix(covariance)
                    .map_err(|msg| src.error_key(&format!("{dk}.covariance"), msg))?;
                require(
                    &src,
                    cov.nrows() == p && cov.ncols() == p,
                    &format!("{dk}.covariance"),
                    format!(
                        "`covariance` is {}x{}; expected {p}x{p}, as `g` has {p} columns",
                        cov.nrows(),
                        cov.ncols()
                    ),
                )?;
                crate::lti::check_psd("covariance", &cov)
                    .map_err(|e| src.error_key(&format!("{dk}.covariance"), e.to_string()))?;
            }
            // The sampler.
            let sk = format!("{base}.sampler");
            let period = sampler.period();
            if let Some(nz) = sampler.noise() {
                require(
                    &src,
                    nz.std.len() == q,
                    &format!("{sk}.noise.std"),
                    format!("{} entries; the plant has {q} outputs", nz.std.len()),
                )?;
                require(
                    &src,
                    nz.std.iter().all(|v| *v >= 0.0),
                    &format!("{sk}.noise.std"),
                    "every standard deviation must be ≥ 0",
                )?;
            }
            require(
                &src,
                !period.is_zero(),
                &format!("{sk}.period"),
                "must be a positive duration",
            )?;
            Trigger::new(sampler.rule()).map_err(|e| {
                let key = match sampler {
                    SamplerSpec::EventTriggered { .. } => "sigma",
                    _ => "delta",
                };
                src.error_key(&format!("{sk}.{key}"), e.to_string())
            })?;
            limits::check_timer_duration(&src, &format!("{sk}.period"), period)?;
            let n_checks = limits::ticks(s.simulation.duration, period, 0);
            checks.add(format!("{sk}.period"), n_checks, "sampler checks");
            samples_rows += n_checks;
            // The controller.
            let ck = format!("{base}.controller");
            build_law(l, &ck, &controller, n, mi, q)?;
            // References.
            require(
                &src,
                e.reference.is_empty() || e.reference.len() == q,
                &format!("{base}.reference"),
                format!(
                    "{} references given; the plant has {q} outputs (one [[loops.reference]] per output, or none for 0)",
                    e.reference.len()
                ),
            )?;
            let mut reference = Vec::with_capacity(q);
            for (j, t) in e.reference.iter().enumerate() {
                reference.push(part::<Trajectory>(l, &format!("{base}.reference.{j}"), t)?);
            }
            if reference.is_empty() {
                reference = vec![Trajectory::Constant { value: 0.0 }; q];
            }
            // The cost.
            let ok = format!("{base}.cost");
            let w = |key: &str, rows: &Option<Rows>| {
                rows.as_ref()
                    .map(|r| matrix(r).map_err(|msg| src.error_key(&format!("{ok}.{key}"), msg)))
                    .transpose()
            };
            let qc = QuadraticCost::new(
                &sys,
                w("q_x", &cost.q_x)?,
                w("q_y", &cost.q_y)?,
                w("r", &cost.r)?,
            )
            .map_err(|e| lti_error(l, &ok, e))?;
            plants.push((sys, x0, qc));
            (reference, cost, hold)
        };
        // Nodes.
        let (plant_node, controller_node) = e.node_names();
        require(
            &src,
            plant_node != controller_node,
            &format!("{base}.controller_node"),
            format!(
                "`{controller_node}` is also the loop's plant node: a loop's two ends are two nodes"
            ),
        )?;
        for (nm, field) in [
            (&e.plant_node, "plant_node"),
            (&e.controller_node, "controller_node"),
        ] {
            if let Some(nm) = nm {
                require(
                    &src,
                    valid_node_name(nm),
                    &format!("{base}.{field}"),
                    format!("`{nm}`: a node name is 1 to 64 letters, digits, `_`, `-` or `.`"),
                )?;
            }
        }
        for (nm, field, given) in [
            (&plant_node, "plant_node", e.plant_node.is_some()),
            (
                &controller_node,
                "controller_node",
                e.controller_node.is_some(),
            ),
        ] {
            if !nodes.contains(nm) {
                nodes.push(nm.clone());
                origin.push(given.then(|| format!("{base}.{field}")));
            }
        }
        loops.push(ResolvedLoop {
            name: e.name.clone(),
            plant_node,
            controller_node,
            plant,
            sampler,
            controller,
            reference,
            cost,
            hold,
        });
    }
    checks.check(&src, l.allow_large)?;
    limits::check_rows(
        &src,
        l.allow_large,
        "loops",
        "samples.csv",
        samples_rows,
        "one row per sampler check, summed over the loops",
    )?;
    super::limits_log_grid(l, &s.simulation, s.loops.len() as u64)?;
    let network = order_network(&s.network, &nodes);
    if let NetworkSection::Wifi80211b(c) = &network {
        for (i, nm) in nodes.iter().enumerate() {
            if c.nodes.get(i).is_none_or(|n| &n.name != nm) {
                // A name the user wrote in a loop is reported there; a default name
                // (`<loop>.plant`) at the node list that lacks it.
                let key = origin[i].as_deref().unwrap_or("network.nodes");
                return Err(src.error_key(
                    key,
                    format!(
                        "no [[network.nodes]] entry named `{nm}`: on the 802.11b model every loop endpoint ({}) needs one, with its position",
                        nodes.join(", ")
                    ),
                ));
            }
        }
    }
    network.check(l, &nodes, s.simulation.duration)?;
    if pbasc.is_some()
        && let Some(name) = s.nodes.keys().next()
    {
        return Err(src.error_key(
            &format!("nodes.{name}"),
            "node CPUs on a pbasc loop's nodes are not available in kind = \"control\" yet; \
             kind = \"pbasc\" has them ([nodes.plant], [nodes.controller]: docs/node-kernels.md)",
        ));
    }
    check_nodes(l, &s, &loops, &nodes)?;
    Ok(Prepared {
        s: ResolvedScenario {
            simulation: s.simulation,
            network,
            loops,
            nodes: s.nodes.clone(),
            outputs: s.outputs,
            analysis: s.analysis,
        },
        plants,
        nodes,
        pbasc,
    })
}

/// `[nodes.<node>]`: each names a loop endpoint and builds a valid node kernel; its schedule
/// trace and its background releases are within the limits. Errors at `nodes.<node>.<key>`.
fn check_nodes(
    l: &Loaded,
    s: &ControlScenario,
    loops: &[ResolvedLoop],
    endpoints: &[String],
) -> Result<(), ScenarioError> {
    let src = l.source();
    let duration = s.simulation.duration;
    let mut budget = limits::TimerBudget::default();
    let loop_nodes = loop_nodes(loops);
    for (name, sec) in &s.nodes {
        let key = format!("nodes.{name}");
        require(
            &src,
            endpoints.contains(name),
            &key,
            format!(
                "`{name}` is not a loop endpoint node; the nodes of this scenario are {}",
                endpoints.join(", ")
            ),
        )?;
        let (cfg, roles) = sec.kernel_config(name, &loop_nodes);
        if let Err(e) = NodeKernel::new(&cfg, &StreamFactory::new(0, 0)) {
            let at = match &e {
                crate::node::NodeConfigError::DuplicateName(n)
                | crate::node::NodeConfigError::Task { task: n, .. } => {
                    match cfg.tasks.iter().position(|t| &t.name == n) {
                        Some(i) if i < roles.len() => match roles[i] {
                            TaskRole::Sampler(_) => format!("{key}.sampler"),
                            TaskRole::Controller(_) => format!("{key}.controller"),
                        },
                        Some(i) => format!("{key}.background.{}", i - roles.len()),
                        None => key.clone(),
                    }
                }
                _ => key.clone(),
            };
            return Err(src.error_key(&at, e.to_string()));
        }
        // Jobs: one per sampler check (sampler tasks) or per sample (controller tasks, at
        // most one per check of the loop), and the periodic releases of the background tasks.
        let mut jobs: u128 = 0;
        for r in &roles {
            let (TaskRole::Sampler(i) | TaskRole::Controller(i)) = *r;
            jobs += limits::ticks(duration, loops[i].sampler.period(), 0);
        }
        for (b, t) in sec.background.iter().enumerate() {
            if let Some(p) = t.period.filter(|p| !p.is_zero()) {
                limits::check_timer_duration(&src, &format!("{key}.background.{b}.period"), p)?;
                let n = limits::ticks(duration, p, 0);
                budget.add(format!("{key}.background.{b}.period"), n, "releases");
                jobs += n;
            }
        }
        limits::check_rows(
            &src,
            l.allow_large,
            &key,
            &format!("schedule_{name}.csv"),
            3 * jobs,
            "3 rows (release, start, finish) per job of its tasks",
        )?;
    }
    budget.check(&src, l.allow_large)
}

/// The 802.11b node list with the loop endpoints first, in node-id order, then the other
/// nodes (a disturbance station) in their order; other models unchanged.
fn order_network(net: &NetworkSection, endpoints: &[String]) -> NetworkSection {
    let NetworkSection::Wifi80211b(c) = net else {
        return net.clone();
    };
    let mut c = c.as_ref().clone();
    let mut nodes = Vec::with_capacity(c.nodes.len());
    for nm in endpoints {
        if let Some(n) = c.nodes.iter().find(|n| &n.name == nm) {
            nodes.push(n.clone());
        }
    }
    nodes.extend(
        c.nodes
            .iter()
            .filter(|n| !endpoints.contains(&n.name))
            .cloned(),
    );
    c.nodes = nodes;
    NetworkSection::Wifi80211b(Box::new(c))
}

/// Builds the control law of `spec` for a plant with n states, m inputs, q outputs; `None` for
/// a `python` controller, whose law the caller of the run supplies.
fn build_law(
    l: &Loaded,
    key: &str,
    spec: &ControllerSpec,
    _n: usize,
    m: usize,
    q: usize,
) -> Result<Option<Box<dyn ControlLaw>>, ScenarioError> {
    let src = l.source();
    let mat = |k: &str, rows: &Rows| {
        matrix(rows).map_err(|msg| src.error_key(&format!("{key}.{k}"), msg))
    };
    let shape = |k: &str, mm: &DMatrix<f64>, r: usize, c: usize, what: &str| {
        require(
            &src,
            mm.nrows() == r && mm.ncols() == c,
            &format!("{key}.{k}"),
            format!(
                "is {}x{}; expected {r}x{c} ({what})",
                mm.nrows(),
                mm.ncols()
            ),
        )
    };
    let ctl = |e: crate::control::ControlError, k: &str| {
        src.error_key(&format!("{key}.{k}"), e.to_string())
    };
    Ok(Some(match spec {
        ControllerSpec::StateFeedback { k, l: lm } => {
            let km = mat("k", k)?;
            shape("k", &km, m, q, "plant inputs x plant outputs")?;
            let lm = lm.as_ref().map(|r| mat("l", r)).transpose()?;
            if let Some(lm) = &lm {
                shape("l", lm, m, q, "plant inputs x plant outputs")?;
            }
            Box::new(StateFeedback::new(km, lm).map_err(|e| ctl(e, "k"))?)
        }
        ControllerSpec::Pid {
            k,
            ti,
            td,
            n,
            b,
            u_min,
            u_max,
            tt,
        } => {
            require(
                &src,
                m == 1 && q == 1,
                key,
                format!(
                    "a PID has one input and one output; the plant has {m} inputs and {q} outputs (use state_feedback or discrete_lti)"
                ),
            )?;
            let p = PidParams {
                k: *k,
                ti_s: ti.map(|t| t.as_secs_f64()),
                td_s: td.as_secs_f64(),
                n: *n,
                b: *b,
                u_min: u_min.unwrap_or(f64::NEG_INFINITY),
                u_max: u_max.unwrap_or(f64::INFINITY),
                tt_s: tt.map(|t| t.as_secs_f64()),
            };
            require(
                &src,
                ti.is_none_or(|t| !t.is_zero()),
                &format!("{key}.ti"),
                "must be a positive duration (omit it for no integral action)",
            )?;
            require(
                &src,
                tt.is_none_or(|t| !t.is_zero()),
                &format!("{key}.tt"),
                "must be a positive duration (omit it for no tracking)",
            )?;
            let which = |e: &crate::control::ControlError| match e {
                crate::control::ControlError::NotPositive { what, .. }
                | crate::control::ControlError::NotFinite { what, .. } => what.to_string(),
                crate::control::ControlError::Invalid(m) if m.starts_with("td") => "td".into(),
                crate::control::ControlError::Invalid(_) => "u_max".into(),
                _ => "k".into(),
            };
            Box::new(Pid::new(p).map_err(|e| {
                let w = which(&e);
                ctl(e, &w)
            })?)
        }
        ControllerSpec::DiscreteLti { a, b, c, d } => {
            let (am, bm, cm, dm) = (mat("a", a)?, mat("b", b)?, mat("c", c)?, mat("d", d)?);
            let nc = am.nrows();
            shape("a", &am, nc, nc, "square")?;
            shape("b", &bm, nc, q, "controller states x plant outputs")?;
            shape("c", &cm, m, nc, "plant inputs x controller states")?;
            shape("d", &dm, m, q, "plant inputs x plant outputs")?;
            Box::new(DiscreteLti::new(am, bm, cm, dm).map_err(|e| ctl(e, "a"))?)
        }
        ControllerSpec::Pbasc { .. } => {
            return Err(src.error_key(
                key,
                "the pbasc controller needs a urdf plant and runs on the PBASC loop",
            ));
        }
        ControllerSpec::Python {} => return Ok(None),
    }))
}

/// Every name in [`RunOptions::controllers`] is a loop of the scenario whose controller is
/// `kind = "python"`.
fn check_controllers(s: &ResolvedScenario, opts: &RunOptions) -> Result<(), RunError> {
    for name in opts.controllers.names() {
        match s.loops.iter().find(|lp| lp.name == name) {
            None => {
                let names: Vec<&str> = s.loops.iter().map(|lp| lp.name.as_str()).collect();
                return Err(RunError::Controllers(format!(
                    "controllers: `{name}` names no loop of this scenario (its loops: {})",
                    names.join(", ")
                )));
            }
            Some(lp) if !matches!(lp.controller, ControllerSpec::Python {}) => {
                return Err(RunError::Controllers(format!(
                    "controllers: loop `{name}` has controller kind = \"{}\", not \"python\": a \
                     function replaces only a controller = {{ kind = \"python\" }}",
                    lp.controller.kind()
                )));
            }
            Some(_) => {}
        }
    }
    Ok(())
}

/// The law of loop `i` (named `name`) whose controller is `kind = "python"`: a fresh one from
/// [`RunOptions::controllers`], or the located error that says it needs one.
fn external_law(l: &Loaded, i: usize, name: &str, opts: &RunOptions) -> Result<Law, ScenarioError> {
    match opts.controllers.get(name) {
        Some(make) => Ok(Law::External(make())),
        None => Err(l.source().error_key(
            &format!("loops.{i}.controller.kind"),
            format!(
                "loop `{name}` has controller kind = \"python\": it needs a Python function, \
                 given as kairos.run(..., controllers={{\"{name}\": fn}}) from the kairos Python \
                 module (docs/python.md); `kairos check` accepts the scenario, `kairos run` \
                 cannot run it"
            ),
        )),
    }
}

/// Runs once.
pub fn run(l: &Loaded, p: &Prepared, opts: &RunOptions) -> Result<Outcome, RunError> {
    check_controllers(&p.s, opts)?;
    if let Some(pb) = &p.pbasc {
        return run_pbasc(l, p, pb, opts);
    }
    let s = &p.s;
    let seed = opts.seed.unwrap_or(s.simulation.seed);
    let streams = StreamFactory::new(seed, opts.run_index);
    let net = s.network.build(l, &p.nodes, &streams)?;
    let node_id = |nm: &str| p.nodes.iter().position(|n| n == nm).unwrap_or(0) as u32;
    let mut loops = Vec::with_capacity(s.loops.len());
    let mut columns = Vec::new();
    for (i, (lp, (sys, x0, cost))) in s.loops.iter().zip(&p.plants).enumerate() {
        let q = sys.outputs();
        let mut forms = vec![cost.clone()];
        forms.extend((0..q).map(|j| QuadraticCost::output_error(sys, j)));
        let plant = LtiPlant::new(sys.clone(), x0.clone(), &forms)
            .map_err(|e| RunError::Simulation(e.to_string()))?;
        let law = match build_law(
            l,
            &format!("loops.{i}.controller"),
            &lp.controller,
            sys.states(),
            sys.inputs(),
            q,
        )? {
            Some(law) => Law::Builtin(law),
            None => external_law(l, i, &lp.name, opts)?,
        };
        let trigger =
            Trigger::new(lp.sampler.rule()).map_err(|e| RunError::Simulation(e.to_string()))?;
        columns.extend(LoopRt::trace_columns(
            &lp.name,
            sys.states(),
            q,
            sys.inputs(),
        ));
        let addr = LoopAddr {
            plant: node_id(&lp.plant_node),
            controller: node_id(&lp.controller_node),
            samples: (2 * i) as u32,
            controls: (2 * i + 1) as u32,
            sample_bytes: 8 * q as u32 + 8,
            control_bytes: 8 * sys.inputs() as u32 + 8,
        };
        let on_missing = match lp.hold.on_missing {
            OnMissingSpec::Hold => OnMissing::Hold,
            OnMissingSpec::Zero => OnMissing::Zero,
        };
        let mut rt = LoopRt::new(
            lp.name.clone(),
            addr,
            plant,
            lp.reference.clone(),
            trigger,
            lp.sampler.period(),
            law,
            !matches!(lp.sampler, SamplerSpec::Periodic { .. }),
            on_missing,
            forms.len(),
        );
        if let PlantSpec::Fmu(f) = &lp.plant {
            let weights = crate::fmu::Weights {
                q_x: cost.q_x.clone(),
                q_y: cost.q_y.clone(),
                r: cost.r.clone(),
            };
            let key = format!("loops.{i}.plant");
            rt = rt.with_fmu(crate::fmu::FmuPlant::new(l, &key, f, &lp.name, weights)?);
        }
        if let PlantSpec::Lti {
            disturbance: Some(DisturbanceSpec::PiecewiseConstantGaussian { period, covariance }),
            ..
        } = &lp.plant
        {
            let cov = matrix(covariance).map_err(RunError::Simulation)?;
            rt = rt.with_disturbance(Disturbance::new(
                *period,
                psd_sqrt(&cov),
                streams.stream(&format!("loop.{}.disturbance", lp.name)),
            ));
        }
        if let Some(nz) = lp.sampler.noise() {
            rt = rt.with_noise(MeasurementNoise {
                std: nz.std.clone(),
                stream: streams.stream(&format!("loop.{}.measurement", lp.name)),
            });
        }
        loops.push(rt);
    }
    let mut trace = Trace::new(columns);
    trace.set_recording(super::trace_on(l, opts));
    super::stream_trace(l, &mut trace, opts, "trace.csv")?;
    let n_endpoints = p.nodes.len();
    // Nodes after the endpoints (a disturbance station) have no component: the driver finds
    // no entry for them and their outcomes are only counted by the model.
    let endpoints: Vec<Option<ComponentId>> = (0..n_endpoints as u32)
        .map(|i| Some(node_component(i)))
        .collect();
    let host = NetHost::new(net, ComponentId(0), endpoints);
    let mut cpus: Vec<Option<CpuNode>> = Vec::with_capacity(p.nodes.len());
    let loop_nodes = loop_nodes(&s.loops);
    for nm in &p.nodes {
        cpus.push(match s.nodes.get(nm) {
            Some(sec) => {
                let (cfg, roles) = sec.kernel_config(nm, &loop_nodes);
                let kernel = NodeKernel::new(&cfg, &streams)
                    .map_err(|e| RunError::Simulation(format!("nodes.{nm}: {e}")))?;
                Some(CpuNode::new(NodeCpu::new(kernel), roles))
            }
            None => None,
        });
    }
    let world = ControlWorld::new(host, loops, trace, cpus);
    let order = opts.shuffle_ties.map_or(TieOrder::Fifo, TieOrder::Shuffled);
    let mut k: Kernel<Msg, ControlWorld> = Kernel::new(world, order);
    let end = SimTime::ZERO + s.simulation.duration;
    k.add(Box::new(NetDriver));
    let logger = k.add(Box::new(Logger {
        period: s.simulation.log_period,
        end,
        k: 0,
    }));
    for (i, nm) in p.nodes.iter().enumerate() {
        let id = k.add(Box::new(Node {
            name: nm.clone(),
            id: i as u32,
            end,
        }));
        debug_assert_eq!(id, node_component(i as u32));
    }
    let sim = |e: crate::kernel::ScheduleError| RunError::Simulation(e.to_string());
    k.schedule_at(SimTime::ZERO, logger, Msg::Timer(0))
        .map_err(sim)?;
    if !s.analysis.warmup.is_zero() {
        k.schedule_at(
            SimTime::ZERO + s.analysis.warmup,
            logger,
            Msg::Timer(WARMUP_TAG),
        )
        .map_err(sim)?;
    }
    for (i, lp) in s.loops.iter().enumerate() {
        k.schedule_at(
            SimTime::ZERO,
            node_component(node_id(&lp.plant_node)),
            Msg::Timer(check_tag(i)),
        )
        .map_err(sim)?;
    }
    // Each CPU polls once at t = 0 (its periodic background releases arm its timer).
    for (i, nm) in p.nodes.iter().enumerate() {
        if s.nodes.contains_key(nm) {
            k.schedule_at(SimTime::ZERO, node_component(i as u32), Msg::Timer(CPU_TAG))
                .map_err(sim)?;
        }
    }
    super::drive_with(&mut k, end, opts)?;
    let stats = k.stats();
    let mut w = k.into_world();
    w.advance_all(end);
    if let Some(e) = w.loops.iter().find_map(|lp| lp.fmu_failure()) {
        return Err(RunError::Simulation(e));
    }
    let t_s = s.simulation.duration.as_secs_f64();
    // The window of the costs: [warmup, T].
    let window_s = (s.simulation.duration - s.analysis.warmup).as_secs_f64();
    let loops_json: Vec<serde_json::Value> = w
        .loops
        .iter()
        .enumerate()
        .map(|(i, lp)| {
            let c = lp.counters;
            let (j0, iae0) = match &w.at_warmup {
                Some(v) => (v[i].0.clone(), v[i].1.clone()),
                None => (vec![0.0; lp.integrals.len()], vec![0.0; lp.iae.len()]),
            };
            let integral = lp.integrals[0] - j0[0];
            let outputs: Vec<serde_json::Value> = (0..lp.iae.len())
                .map(|j| {
                    serde_json::json!({
                        "output": j + 1,
                        "iae": lp.iae[j] - iae0[j],
                        "ise": lp.integrals[1 + j] - j0[1 + j],
                    })
                })
                .collect();
            let mut entry = serde_json::json!({
                "name": lp.name,
                "checks": c.checks,
                "samples_sent": c.samples_sent,
                "samples_received": c.samples_received,
                "samples_lost": c.samples_lost,
                "controls_sent": c.controls_sent,
                "controls_received": c.controls_received,
                "controls_applied": c.controls_applied,
                "controls_stale": c.controls_stale,
                "controls_lost": c.controls_lost,
                "controls_zeroed": c.zeroed,
                "cost": { "integral": integral, "mean": integral / window_s },
                "outputs": outputs,
                "matrix_exponentials": lp.plant.exponentials(),
            });
            if let Some(f) = lp.fmu() {
                entry["fmu"] = crate::fmu::summary_json(f);
            }
            entry
        })
        .collect();
    let mut summary = serde_json::json!({
        "kind": "control",
        "seed": seed,
        "duration_s": t_s,
        "loops": loops_json,
        "kernel": { "events": stats.events, "same_time_ties": stats.same_time_ties },
        "network": crate::output::network::summary_json(w.host.net.statistics(end).as_ref()),
    });
    if !s.analysis.warmup.is_zero() {
        summary["warmup_s"] = s.analysis.warmup.as_secs_f64().into();
    }
    let cpu_nodes: serde_json::Map<String, serde_json::Value> = w
        .cpus
        .iter()
        .flatten()
        .map(|c| (c.cpu.name().to_string(), c.cpu.summary_json()))
        .collect();
    if !cpu_nodes.is_empty() {
        summary["nodes"] = serde_json::Value::Object(cpu_nodes);
    }
    let headline = {
        let parts: Vec<String> = w
            .loops
            .iter()
            .enumerate()
            .map(|(i, lp)| {
                format!(
                    "{}: J = {} ({} samples, {} controls applied)",
                    lp.name,
                    fmt_f64(lp.integrals[0] - w.at_warmup.as_ref().map_or(0.0, |v| v[i].0[0])),
                    lp.counters.samples_sent,
                    lp.counters.controls_applied
                )
            })
            .collect();
        let shown = parts.iter().take(3).cloned().collect::<Vec<_>>().join("; ");
        let more = parts.len().saturating_sub(3);
        if more > 0 {
            format!("control: {shown}; and {more} more loops (summary.json)")
        } else {
            format!("control: {shown}")
        }
    };
    let mut out = RunFiles::default();
    if opts.outputs {
        out.push_trace("trace.csv".to_string(), &mut w.trace)?;
        if l.outputs.samples {
            out.push("samples.csv", samples_csv(&w));
        }
        for c in w.cpus.iter().flatten() {
            out.push(
                format!("schedule_{}.csv", c.cpu.name()),
                c.cpu.schedule_csv().into_bytes(),
            );
        }
        super::network_files(l, w.host.net.logs(), opts.stream_dir.as_deref(), &mut out)?;
    }
    Ok(Outcome {
        summary,
        headline,
        seed,
        files: out,
    })
}

/// Trace columns of a PBASC loop named `name` with `n` joints: PBASC's trace
/// (`docs/pbasc.md`) with y_d as the reference r: per joint `y`, `r`, `y_da`, `e` (y − r),
/// `s`, then `t_i`, `T_i`.
fn pbasc_columns(name: &str, n: usize) -> Vec<String> {
    let mut c = Vec::with_capacity(5 * n + 2);
    for j in 1..=n {
        for v in ["y", "r", "y_da", "e", "s"] {
            c.push(format!("{name}.{v}{j}"));
        }
    }
    c.push(format!("{name}.t_i"));
    c.push(format!("{name}.T_i"));
    c
}

/// Runs the scenario's PBASC loop on the PBASC engine ([`super::pbasc::simulate`]): the same
/// loop as `kind = "pbasc"` with the same nodes and network gives the same run.
fn run_pbasc(
    l: &Loaded,
    p: &Prepared,
    pb: &PbascLoop,
    opts: &RunOptions,
) -> Result<Outcome, RunError> {
    let s = &p.s;
    let lp = &s.loops[0];
    let (
        PlantSpec::Urdf { q0, qd0, .. },
        ControllerSpec::Pbasc {
            b, bias, energy, ..
        },
    ) = (&lp.plant, &lp.controller)
    else {
        return Err(RunError::Simulation(
            "a pbasc loop needs a urdf plant and the pbasc controller".into(),
        ));
    };
    let seed = opts.seed.unwrap_or(s.simulation.seed);
    let streams = StreamFactory::new(seed, opts.run_index);
    let net = s.network.build(l, &p.nodes, &streams)?;
    let node_id = |nm: &str| p.nodes.iter().position(|n| n == nm).unwrap_or(0) as u32;
    let layout = Layout {
        names: p.nodes.clone(),
        loops: vec![LoopAddress {
            index: 0,
            plant: node_id(&lp.plant_node),
            controller: node_id(&lp.controller_node),
            samples_flow: 0,
            replies_flow: 1,
        }],
        controllers: vec![(lp.controller_node.clone(), vec![0])],
        plant_names: vec![lp.plant_node.clone()],
    };
    let n = pb.chain.dof();
    let no_cpus = super::nodes::NodesSection::default();
    let setup = ArmSetup {
        chain: &pb.chain,
        lambda: &pb.lambda,
        k_c: &pb.k_c,
        b: *b,
        trajectory: &lp.reference,
        q0: q0.as_deref(),
        qd0: qd0.as_deref(),
        bias,
        packets: pb.packets,
        energy: *energy,
        simulation: &s.simulation,
        sampling: vec![&pb.section],
        stagger: SimDuration::ZERO,
        layout: &layout,
        nodes: &no_cpus,
    };
    let Simulated {
        world: mut w,
        stats,
        policies,
    } = super::pbasc::simulate(
        l,
        &setup,
        net,
        &streams,
        opts,
        &|_| true,
        Some(pbasc_columns(&lp.name, n)),
    )?;
    let end = SimTime::ZERO + s.simulation.duration;
    let t_s = s.simulation.duration.as_secs_f64();
    let st: &LoopState = &w.loops[0];
    let rx = st.receiver.counters();
    let c = st.counters;
    // J = ∫ eᵀ Q_y e dt = Σ_jk Q_y[j, k] ∫ e_j e_k dt, on the log grid.
    let cost: f64 = (0..n)
        .flat_map(|j| (0..n).map(move |k| (j, k)))
        .map(|(j, k)| pb.q_y[(j, k)] * st.grid_eet[j * n + k])
        .sum();
    let outputs: Vec<serde_json::Value> = (0..n)
        .map(|j| {
            serde_json::json!({
                "output": j + 1,
                "iae": st.grid_iae[j],
                "ise": st.grid_eet[j * n + j],
            })
        })
        .collect();
    let mut detail = super::pbasc::loop_json(st, pb.chain.joint_names());
    detail.insert("sampling".into(), policies[0].clone());
    let loop_json = serde_json::json!({
        "name": lp.name,
        "checks": c.samples_sent,
        "samples_sent": c.samples_sent,
        "samples_received": c.samples_received,
        "samples_lost": c.samples_lost,
        "controls_sent": c.replies_sent,
        "controls_received": c.replies_received,
        "controls_applied": rx.applied,
        "controls_stale": rx.dropped_stale,
        "controls_lost": c.replies_lost,
        "controls_zeroed": rx.null_packets,
        "cost": { "integral": cost, "mean": cost / (s.simulation.duration - s.analysis.warmup).as_secs_f64() },
        "outputs": outputs,
        "pbasc": serde_json::Value::Object(detail),
    });
    let summary = serde_json::json!({
        "kind": "control",
        "seed": seed,
        "duration_s": t_s,
        "loops": [loop_json],
        "kernel": { "events": stats.events, "same_time_ties": stats.same_time_ties },
        "network": crate::output::network::summary_json(w.host.net.statistics(end).as_ref()),
    });
    let (worst, worst_err) = (0..n)
        .map(|j| (j, st.err_yda[j].mean()))
        .fold((0, f64::NEG_INFINITY), |b, x| if x.1 > b.1 { x } else { b });
    let e = st.energy.report();
    let headline = format!(
        "control: {} (pbasc, {}): joint {} mean |y - y_da| = {:.4} rad, {} samples sent, energy checks {}",
        lp.name,
        policies[0]["policy"].as_str().unwrap_or("?"),
        worst + 1,
        worst_err,
        c.samples_sent,
        if e.holds_22 && e.holds_23 && e.holds_24 {
            "hold"
        } else {
            "FAILED"
        }
    );
    let mut out = RunFiles::default();
    if opts.outputs {
        let name = lp.name.clone();
        let st = &mut w.loops[0];
        out.push_trace("trace.csv".to_string(), &mut st.trace)?;
        if l.outputs.samples {
            out.push("samples.csv", super::pbasc::samples_csv(st, Some(&name)));
        }
        super::network_files(l, w.host.net.logs(), opts.stream_dir.as_deref(), &mut out)?;
    }
    Ok(Outcome {
        summary,
        headline,
        seed,
        files: out,
    })
}

/// S with S Sᵀ = C for a symmetric positive semidefinite C: the Cholesky factor (lower
/// triangular, positive diagonal: unique) when C is positive definite, else V diag(√max(λ, 0))
/// from the symmetric eigendecomposition C = V diag(λ) Vᵀ (a singular C has no Cholesky
/// factor).
fn psd_sqrt(c: &DMatrix<f64>) -> DMatrix<f64> {
    if let Some(ch) = c.clone().cholesky() {
        return ch.l();
    }
    let e = c.clone().symmetric_eigen();
    let mut v = e.eigenvectors;
    for (j, l) in e.eigenvalues.iter().enumerate() {
        let s = l.max(0.0).sqrt();
        v.column_mut(j).scale_mut(s);
    }
    v
}

/// `samples.csv`: one row per sample sent, every loop.
fn samples_csv(w: &ControlWorld) -> Vec<u8> {
    let mut s = String::from("loop,seq,t_sampled_s,t_received_s,t_applied_s\n");
    let opt = |t: Option<SimTime>| t.map(fmt_time_s).unwrap_or_default();
    for lp in &w.loops {
        for r in &lp.samples {
            s.push_str(&format!(
                "{},{},{},{},{}\n",
                lp.name,
                r.seq,
                fmt_time_s(r.sampled),
                opt(r.received),
                opt(r.applied)
            ));
        }
    }
    s.into_bytes()
}
