//! The file format of `kind = "control"`: the scenario as read (`ControlScenario`), its
//! `[nodes.<node>]` CPUs and the node-kernel configuration they give, and the parts of a
//! `[[loops]]` entry (`PlantSpec`, `SamplerSpec`, `ControllerSpec`, cost, hold).

use crate::scenario::analysis::AnalysisSection;
use crate::scenario::outputs::OutputsSection;
use std::collections::BTreeMap;
use std::path::PathBuf;

use crate::component::control_loop::TaskRole;
use crate::component::control_loop::{ACTION_COMPUTE, ACTION_READ, ACTION_SEND};
use crate::control::controller::BiasSchedule;
use crate::control::energy::EnergyTolerance;
use crate::control::packet::ReplyTiming;
use crate::control::sampling_rule::SamplingRule;
use crate::control::trajectory::Trajectory;
use crate::control::trigger::{Comparison, RhoSpec};
use crate::experiment::network_section::NetworkSection;
use crate::experiment::nodes::{ControllerTask, SamplerTask};
use crate::experiment::sampling::SamplingSection;
use crate::node::{
    ClockConfig, ExecTime, NodeKernelConfig, SchedulerConfig, SegmentConfig, TaskConfig,
};
use crate::scenario::{MatrixSpec, Simulation};
use crate::time::SimDuration;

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
    /// The node's local clock (default ideal): its sampler checks and periodic background
    /// releases fire by it.
    #[serde(default, skip_serializing_if = "is_ideal_clock")]
    pub clock: ClockConfig,
    /// The receive interrupt handler `net_rx` (absent: packets reach the software on
    /// delivery): a delivered sample releases its controller job, a delivered control is
    /// applied, when the handler ends.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(with = "ExecTime")]
    pub net_rx: Option<ExecTime>,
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

fn is_ideal_clock(c: &ClockConfig) -> bool {
    *c == ClockConfig::default()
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
                clock: self.clock,
                tasks,
                interrupts: crate::experiment::nodes::net_rx_interrupts(&self.net_rx),
            },
            roles,
        )
    }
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
    /// A URDF robot: torque input, y = q (joint positions), state [q; q̇], advanced by the
    /// scenario's integrator (`simulation.integrator`); with the `pbasc` controller a PBASC
    /// loop, with any other law an ordinary loop (`docs/control-loops.md`).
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
    pub(super) fn period(&self) -> SimDuration {
        match self {
            SamplerSpec::Periodic { period, .. }
            | SamplerSpec::EventTriggered { period, .. }
            | SamplerSpec::SendOnDelta { period, .. } => *period,
            SamplerSpec::GammaD { t_min, .. } => *t_min,
        }
    }
    pub(super) fn noise(&self) -> Option<&NoiseSpec> {
        match self {
            SamplerSpec::Periodic { noise, .. }
            | SamplerSpec::EventTriggered { noise, .. }
            | SamplerSpec::SendOnDelta { noise, .. } => noise.as_ref(),
            SamplerSpec::GammaD { .. } => None,
        }
    }
    /// The rule of a sampler on the period grid (Γ_d is not one: it runs on the PBASC loop).
    pub(super) fn rule(&self) -> SamplingRule {
        match *self {
            SamplerSpec::Periodic { .. } | SamplerSpec::GammaD { .. } => SamplingRule::Periodic,
            SamplerSpec::EventTriggered { sigma, .. } => SamplingRule::EventTriggered { sigma },
            SamplerSpec::SendOnDelta { delta, .. } => SamplingRule::SendOnDelta { delta },
        }
    }
    /// The PBASC sampling section of a sampler on a PBASC loop: Γ_d, or a periodic sampler
    /// as the paper's FSP.
    pub(super) fn pbasc_section(&self) -> Option<SamplingSection> {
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
