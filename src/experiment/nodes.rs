//! `[nodes.plant]`, `[nodes.controller]`: the CPUs of a PBASC loop's two nodes (node kernels,
//! `docs/node-kernels.md`, section "PBASC on node kernels").
//!
//! Each table gives a node a CPU with a scheduler, a context-switch overhead, a local clock,
//! its loop task (`sampler` on the plant, `controller` on the controller) with the execution
//! times of its two code segments, an optional network receive interrupt handler `net_rx` and
//! optional background tasks (periodic load that interferes). A node without a table is the
//! paper's instantaneous node. Tables with zero execution times, an ideal clock and no
//! background task leave every result of the run unchanged (`tests/node_kernels.rs`).
//!
//! With `[loops]` (`docs/multi-loop.md`) every plant node `plant.k` gets a CPU from
//! `[nodes.plant]` and every controller node one from `[nodes.controller]`, each with the
//! random streams of its own node name.

use crate::component::control_loop::{ACTION_COMPUTE, ACTION_READ, ACTION_SEND};
use crate::component::cpu::NodeCpu;
use crate::node::{
    ClockConfig, ExecTime, InterruptConfig, NodeConfigError, NodeKernel, NodeKernelConfig,
    OverrunPolicy, SchedulerConfig, SegmentConfig, TaskConfig,
};
use crate::rng::StreamFactory;
use crate::scenario::limits::{MAX_CLOCK_OFFSET_NS, MAX_DRIFT_PPB, TimerBudget, ticks};
use crate::scenario::{Loaded, ScenarioError, require};
use crate::time::SimDuration;

/// `[nodes]`: optional CPUs of the loop's nodes.
#[derive(
    Debug, Clone, Default, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema,
)]
#[serde(deny_unknown_fields)]
pub struct NodesSection {
    /// `[nodes.plant]`: the remote system's CPU (sampler + VPS, receive handler for replies).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant: Option<PlantCpuSection>,
    /// `[nodes.controller]`: the networked controller's CPU (receive handler, (20) + (27)).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller: Option<ControllerCpuSection>,
}

impl NodesSection {
    /// No node has a CPU (the section is then left out of the resolved scenario).
    pub fn is_empty(&self) -> bool {
        self.plant.is_none() && self.controller.is_none()
    }
}

fn zero() -> ExecTime {
    ExecTime::Constant(SimDuration::ZERO)
}

/// `[nodes.plant]`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlantCpuSection {
    /// Scheduling policy (default `fixed_priority`, preemptive).
    #[serde(default)]
    pub scheduler: SchedulerConfig,
    /// Context-switch overhead per dispatch (default 0).
    #[serde(default)]
    pub context_switch: SimDuration,
    /// The plant's local clock; its sampling timers fire by it (default ideal).
    #[serde(default)]
    pub clock: ClockConfig,
    /// The `sampler` task, released at each sampling instant chosen by Γ_d or FSP.
    #[serde(default)]
    pub sampler: SamplerTask,
    /// The receive interrupt handler `net_rx` (absent: replies reach the software on delivery).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(with = "ExecTime")]
    pub net_rx: Option<ExecTime>,
    /// Background tasks (their segments' `action` is ignored).
    #[serde(default)]
    pub background: Vec<TaskConfig>,
}

/// `[nodes.controller]`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ControllerCpuSection {
    /// Scheduling policy (default `fixed_priority`, preemptive).
    #[serde(default)]
    pub scheduler: SchedulerConfig,
    /// Context-switch overhead per dispatch (default 0).
    #[serde(default)]
    pub context_switch: SimDuration,
    /// The controller's local clock (default ideal).
    #[serde(default)]
    pub clock: ClockConfig,
    /// The `controller` task, released when a fresh sample reaches the software.
    #[serde(default)]
    pub controller: ControllerTask,
    /// The receive interrupt handler `net_rx` (absent: samples reach the software on delivery).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(with = "ExecTime")]
    pub net_rx: Option<ExecTime>,
    /// Background tasks (their segments' `action` is ignored).
    #[serde(default)]
    pub background: Vec<TaskConfig>,
}

/// The plant's loop task: segment 1 ends with "read sensor + VPS (25)", segment 2 with "send".
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SamplerTask {
    /// Priority under `fixed_priority` (lower number = higher; default 0, the highest).
    #[serde(default)]
    pub priority: u32,
    /// Relative deadline (default none).
    #[serde(default)]
    pub deadline: Option<SimDuration>,
    /// Overrun policy (default `let_run`).
    #[serde(default)]
    pub overrun: OverrunPolicy,
    /// Execution time of the read segment (default 0).
    #[serde(default = "zero")]
    pub read: ExecTime,
    /// Execution time of the send segment (default 0).
    #[serde(default = "zero")]
    pub send: ExecTime,
}

impl Default for SamplerTask {
    fn default() -> Self {
        SamplerTask {
            priority: 0,
            deadline: None,
            overrun: OverrunPolicy::LetRun,
            read: zero(),
            send: zero(),
        }
    }
}

/// The controller's loop task: segment 1 ends with "compute (20) + (27)", segment 2 with "send".
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ControllerTask {
    /// Priority under `fixed_priority` (lower number = higher; default 0, the highest).
    #[serde(default)]
    pub priority: u32,
    /// Relative deadline (default none).
    #[serde(default)]
    pub deadline: Option<SimDuration>,
    /// Overrun policy (default `let_run`).
    #[serde(default)]
    pub overrun: OverrunPolicy,
    /// Execution time of the compute segment (default 0).
    #[serde(default = "zero")]
    pub compute: ExecTime,
    /// Execution time of the send segment (default 0).
    #[serde(default = "zero")]
    pub send: ExecTime,
}

impl Default for ControllerTask {
    fn default() -> Self {
        ControllerTask {
            priority: 0,
            deadline: None,
            overrun: OverrunPolicy::LetRun,
            compute: zero(),
            send: zero(),
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn kernel_config(
    node: &str,
    scheduler: SchedulerConfig,
    context_switch: SimDuration,
    clock: ClockConfig,
    loop_task: &str,
    (priority, deadline, overrun): (u32, Option<SimDuration>, OverrunPolicy),
    segments: [(ExecTime, u32); 2],
    net_rx: &Option<ExecTime>,
    background: &[TaskConfig],
) -> NodeKernelConfig {
    let mut tasks = vec![TaskConfig {
        name: loop_task.to_string(),
        period: None,
        offset: SimDuration::ZERO,
        deadline,
        priority: Some(priority),
        segments: segments
            .into_iter()
            .map(|(exec, action)| SegmentConfig { exec, action })
            .collect(),
        overrun,
    }];
    tasks.extend(background.iter().cloned().map(|mut t| {
        for s in &mut t.segments {
            s.action = 0;
        }
        t
    }));
    NodeKernelConfig {
        name: node.to_string(),
        scheduler,
        context_switch,
        clock,
        tasks,
        interrupts: net_rx_interrupts(net_rx),
    }
}

/// The interrupt handlers of a node with the receive handler `net_rx` if given: handler 0.
pub(crate) fn net_rx_interrupts(net_rx: &Option<ExecTime>) -> Vec<InterruptConfig> {
    net_rx
        .iter()
        .map(|e| InterruptConfig {
            name: "net_rx".into(),
            exec: e.clone(),
            action: 0,
        })
        .collect()
}

impl PlantCpuSection {
    /// The node-kernel configuration: task 0 `sampler` (segments [`ACTION_READ`],
    /// [`ACTION_SEND`]), then the background tasks; handler 0 `net_rx` if given.
    pub fn kernel_config(&self, node: &str) -> NodeKernelConfig {
        let t = &self.sampler;
        kernel_config(
            node,
            self.scheduler,
            self.context_switch,
            self.clock,
            "sampler",
            (t.priority, t.deadline, t.overrun),
            [(t.read.clone(), ACTION_READ), (t.send.clone(), ACTION_SEND)],
            &self.net_rx,
            &self.background,
        )
    }
}

impl ControllerCpuSection {
    /// The node-kernel configuration: task 0 `controller` (segments [`ACTION_COMPUTE`],
    /// [`ACTION_SEND`]), then the background tasks; handler 0 `net_rx` if given.
    pub fn kernel_config(&self, node: &str) -> NodeKernelConfig {
        let t = &self.controller;
        kernel_config(
            node,
            self.scheduler,
            self.context_switch,
            self.clock,
            "controller",
            (t.priority, t.deadline, t.overrun),
            [
                (t.compute.clone(), ACTION_COMPUTE),
                (t.send.clone(), ACTION_SEND),
            ],
            &self.net_rx,
            &self.background,
        )
    }
}

/// The kernel configurations of the nodes that have a table: `(plant, controller)`.
pub fn configs(s: &NodesSection) -> (Option<NodeKernelConfig>, Option<NodeKernelConfig>) {
    (
        s.plant.as_ref().map(|p| p.kernel_config("plant")),
        s.controller.as_ref().map(|c| c.kernel_config("controller")),
    )
}

/// Validates every table by building its kernel; errors are located at the key they are about
/// (`nodes.<node>.<loop task>`, `nodes.<node>.background.<i>`, `.net_rx`, `.clock.drift_ppb`,
/// `.clock.offset_ns`).
pub fn check(l: &Loaded, s: &NodesSection) -> Result<(), ScenarioError> {
    let (p, c) = configs(s);
    let streams = StreamFactory::new(0, 0);
    for (node, loop_task, cfg) in [("plant", "sampler", p), ("controller", "controller", c)] {
        let Some(cfg) = cfg else { continue };
        check_clock(l, &format!("nodes.{node}.clock"), &cfg.clock)?;
        if let Err(e) = NodeKernel::new(&cfg, &streams) {
            let task_key = |name: &str| match cfg.tasks.iter().rposition(|t| t.name == name) {
                Some(0) | None => format!("nodes.{node}.{loop_task}"),
                Some(i) => format!("nodes.{node}.background.{}", i - 1),
            };
            let key = match &e {
                NodeConfigError::Clock => format!("nodes.{node}.clock"),
                NodeConfigError::DuplicateName(n) | NodeConfigError::Task { task: n, .. } => {
                    task_key(n)
                }
                NodeConfigError::Handler { .. } => format!("nodes.{node}.net_rx"),
            };
            return Err(l.source().error_key(&key, e.to_string()));
        }
    }
    Ok(())
}

/// The clock's range (hard limits, [`MAX_DRIFT_PPB`], [`MAX_CLOCK_OFFSET_NS`]), at `key.drift_ppb`
/// and `key.offset_ns`.
fn check_clock(l: &Loaded, key: &str, c: &ClockConfig) -> Result<(), ScenarioError> {
    let src = l.source();
    require(
        &src,
        c.drift_ppb.unsigned_abs() <= MAX_DRIFT_PPB as u64,
        &format!("{key}.drift_ppb"),
        format!(
            "drift {} ppb is outside ±{MAX_DRIFT_PPB} ppb (a hard limit: a clock much faster or \
             slower than simulated time would fire its timers ever closer together or almost \
             never; docs/limits.md)",
            c.drift_ppb
        ),
    )?;
    require(
        &src,
        c.offset_ns.unsigned_abs() <= MAX_CLOCK_OFFSET_NS as u64,
        &format!("{key}.offset_ns"),
        format!(
            "offset {} ns is outside ±{MAX_CLOCK_OFFSET_NS} ns (100 days, a hard limit that \
             keeps local instants and their conversions in range; docs/limits.md)",
            c.offset_ns
        ),
    )
}

/// The periodic releases of the background tasks of `[nodes.<node>]` ("plant" or
/// "controller") on one node in `duration`, by its clock, each with its key
/// (`nodes.<node>.background.<i>.period`).
pub fn background_releases(
    s: &NodesSection,
    node: &str,
    duration: SimDuration,
) -> Vec<(String, u128)> {
    let table = match node {
        "plant" => s.plant.as_ref().map(|p| (&p.background, p.clock)),
        _ => s.controller.as_ref().map(|c| (&c.background, c.clock)),
    };
    let Some((tasks, clock)) = table else {
        return Vec::new();
    };
    tasks
        .iter()
        .enumerate()
        .filter_map(|(i, t)| {
            let p = t.period?;
            Some((
                format!("nodes.{node}.background.{i}.period"),
                ticks(duration, p, clock.drift_ppb),
            ))
        })
        .collect()
}

/// Adds the periodic releases of the background tasks to `budget`: each task of
/// `[nodes.plant]` runs on `plants` nodes, each of `[nodes.controller]` on `controllers`, by
/// its node's clock.
pub fn add_timers(
    s: &NodesSection,
    duration: SimDuration,
    plants: usize,
    controllers: usize,
    budget: &mut TimerBudget,
) {
    for (node, copies) in [("plant", plants), ("controller", controllers)] {
        for (key, n) in background_releases(s, node, duration) {
            budget.add(key, n * copies as u128, "releases");
        }
    }
}

/// The CPU of a kernel configuration (none without one).
pub fn build_from(
    cfg: Option<NodeKernelConfig>,
    streams: &StreamFactory,
) -> Result<Option<NodeCpu>, super::SimulationError> {
    make(cfg, streams)
}

fn make(
    cfg: Option<NodeKernelConfig>,
    streams: &StreamFactory,
) -> Result<Option<NodeCpu>, super::SimulationError> {
    cfg.map(|cfg| {
        NodeKernel::new(&cfg, streams)
            .map(NodeCpu::new)
            .map_err(|source| super::SimulationError::Node {
                node: cfg.name.clone(),
                source,
            })
    })
    .transpose()
}

/// The CPU of a plant node named `node` (`plant.3` in a multi-loop scenario): the
/// `[nodes.plant]` table, with the random streams of that node's name.
pub fn build_plant(
    s: &NodesSection,
    node: &str,
    streams: &StreamFactory,
) -> Result<Option<NodeCpu>, super::SimulationError> {
    make(s.plant.as_ref().map(|p| p.kernel_config(node)), streams)
}

/// The CPU of a controller node named `node`: the `[nodes.controller]` table.
pub fn build_controller(
    s: &NodesSection,
    node: &str,
    streams: &StreamFactory,
) -> Result<Option<NodeCpu>, super::SimulationError> {
    make(
        s.controller.as_ref().map(|c| c.kernel_config(node)),
        streams,
    )
}

/// The kernel configurations of the nodes `names` (e.g. `plant`, `controller.1`: with `[loops]`
/// every `plant.k` takes `[nodes.plant]` and every controller `[nodes.controller]`) from the
/// `[nodes]` table of a resolved PBASC scenario (the text of a run's
/// `scenario.resolved.toml`), as the run builds them; a name without a table, or a text that
/// does not parse, gives nothing. The schedule charts take their rows and deadlines from these.
pub fn node_configs(resolved: &str, names: &[String]) -> Vec<NodeKernelConfig> {
    #[derive(serde::Deserialize)]
    struct Only {
        #[serde(default)]
        nodes: NodesSection,
    }
    let Ok(Only { nodes }) = toml::from_str::<Only>(resolved) else {
        return Vec::new();
    };
    names
        .iter()
        .filter_map(|n| match n.split('.').next() {
            Some("plant") => nodes.plant.as_ref().map(|p| p.kernel_config(n)),
            Some("controller") => nodes.controller.as_ref().map(|c| c.kernel_config(n)),
            _ => None,
        })
        .collect()
}
