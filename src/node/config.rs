//! Serde configuration of a node kernel (for scenario files; `deny_unknown_fields` everywhere).
//!
//! ```toml
//! name = "controller"
//! context_switch = "5 us"
//! [scheduler]
//! policy = "rate_monotonic"   # fixed_priority | rate_monotonic | deadline_monotonic | edf
//! preemptive = true
//! [clock]
//! offset_ns = 0
//! drift_ppb = 100000          # +100 ppm: the local clock runs fast
//! [[tasks]]
//! name = "control"
//! period = "10 ms"            # absent: released by events (`NodeKernel::release`)
//! segments = [ { exec = { constant = "1 ms" }, action = 1 },
//!              { exec = { uniform = ["100 us", "200 us"] }, action = 2 } ]
//! [[interrupts]]
//! name = "net_rx"
//! exec = { constant = "20 us" }
//! ```

use serde::{Deserialize, Serialize};

use crate::time::SimDuration;

/// One CPU of one node: its scheduler, clock, tasks and interrupt handlers.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct NodeKernelConfig {
    /// Node name (random stream keys are `node.<name>.task.<task>.exec`).
    pub name: String,
    /// Scheduling policy.
    #[serde(default)]
    pub scheduler: SchedulerConfig,
    /// Context-switch overhead charged at every dispatch of a job other than the last task job
    /// that ran (zero: none).
    #[serde(default)]
    pub context_switch: SimDuration,
    /// The node's local clock (ideal by default).
    #[serde(default)]
    pub clock: ClockConfig,
    /// Tasks, indexed 0, 1, ... in this order ([`super::TaskId`]); the index breaks ties.
    pub tasks: Vec<TaskConfig>,
    /// Interrupt handlers, indexed 0, 1, ... in this order ([`super::HandlerId`]).
    #[serde(default)]
    pub interrupts: Vec<InterruptConfig>,
}

/// Which job gets the CPU.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SchedulerConfig {
    /// The priority rule.
    pub policy: SchedulingPolicy,
    /// `false`: a started job keeps the CPU until it finishes (interrupt handlers still run).
    #[serde(default = "yes")]
    pub preemptive: bool,
}

fn yes() -> bool {
    true
}

impl Default for SchedulerConfig {
    fn default() -> Self {
        SchedulerConfig {
            policy: SchedulingPolicy::FixedPriority,
            preemptive: true,
        }
    }
}

/// Priority rules (Liu & Layland 1973; Buttazzo, "Hard Real-Time Computing Systems", ch. 4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum SchedulingPolicy {
    /// Fixed priorities given per task (`priority`, lower number = higher priority).
    FixedPriority,
    /// Fixed priorities by period, shorter first (every task must be periodic).
    RateMonotonic,
    /// Fixed priorities by relative deadline, shorter first (every task needs a deadline).
    DeadlineMonotonic,
    /// Earliest absolute deadline first (jobs without a deadline come last).
    Edf,
}

/// A local clock: `L(t) = offset + t (1 + drift_ppb * 1e-9)`, in nanoseconds.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(deny_unknown_fields)]
pub struct ClockConfig {
    /// Local reading at simulated instant 0, in ns (may be negative).
    #[serde(default)]
    pub offset_ns: i64,
    /// Rate error in parts per billion (ppm x 1000; positive: the clock runs fast).
    #[serde(default)]
    pub drift_ppb: i64,
}

/// What a job does when it misses its deadline or its next release arrives while it runs.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum OverrunPolicy {
    /// Late jobs keep running; releases meanwhile queue behind them (FIFO per task).
    #[default]
    LetRun,
    /// A release that finds an unfinished job of the same task is skipped (not queued).
    SkipNext,
    /// A job still unfinished at its absolute deadline is killed there.
    Abort,
}

/// One task.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    /// Task name (unique on the node).
    pub name: String,
    /// Release period by the local clock; `None`: released by [`super::NodeKernel::release`].
    #[serde(default)]
    pub period: Option<SimDuration>,
    /// First release at local instant `offset` (periodic tasks only).
    #[serde(default)]
    pub offset: SimDuration,
    /// Relative deadline in simulated time (default: the period; event tasks: none).
    #[serde(default)]
    pub deadline: Option<SimDuration>,
    /// Priority for [`SchedulingPolicy::FixedPriority`] (lower number = higher priority).
    #[serde(default)]
    pub priority: Option<u32>,
    /// The code segments of each job, run in order.
    pub segments: Vec<SegmentConfig>,
    /// Overrun / deadline-miss policy.
    #[serde(default)]
    pub overrun: OverrunPolicy,
}

impl TaskConfig {
    /// The relative deadline the kernel enforces: `deadline`, else the period (periodic
    /// tasks); `None` for an event-released task without a `deadline`.
    pub fn relative_deadline(&self) -> Option<SimDuration> {
        self.deadline.or(self.period)
    }
    /// A periodic task with one segment of constant execution time and action tag 0.
    pub fn periodic(name: &str, period: SimDuration, exec: SimDuration) -> Self {
        TaskConfig {
            name: name.to_string(),
            period: Some(period),
            offset: SimDuration::ZERO,
            deadline: None,
            priority: None,
            segments: vec![SegmentConfig {
                exec: ExecTime::Constant(exec),
                action: 0,
            }],
            overrun: OverrunPolicy::LetRun,
        }
    }
    /// An event-released task with one segment of constant execution time and action tag 0.
    pub fn event(name: &str, exec: SimDuration) -> Self {
        TaskConfig {
            period: None,
            ..TaskConfig::periodic(name, SimDuration::ZERO, exec)
        }
    }
    /// With a given fixed priority.
    pub fn with_priority(mut self, p: u32) -> Self {
        self.priority = Some(p);
        self
    }
    /// With a relative deadline.
    pub fn with_deadline(mut self, d: SimDuration) -> Self {
        self.deadline = Some(d);
        self
    }
    /// With a first-release offset.
    pub fn with_offset(mut self, o: SimDuration) -> Self {
        self.offset = o;
        self
    }
    /// With an overrun policy.
    pub fn with_overrun(mut self, p: OverrunPolicy) -> Self {
        self.overrun = p;
        self
    }
    /// With these segments instead.
    pub fn with_segments(mut self, s: Vec<SegmentConfig>) -> Self {
        self.segments = s;
        self
    }
}

/// One code segment: it runs for its execution time, then its action is reported.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SegmentConfig {
    /// Execution time.
    pub exec: ExecTime,
    /// Tag reported in [`super::NodeEvent::SegmentDone`] (the caller's action: sample, send...).
    #[serde(default)]
    pub action: u32,
}

/// Execution time of a segment or handler.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum ExecTime {
    /// Always the same.
    Constant(SimDuration),
    /// Uniform over the integer nanoseconds of `[min, max]` (both included).
    Uniform(SimDuration, SimDuration),
    /// These values cycled in order, one per execution (must not be empty).
    Table(Vec<SimDuration>),
}

/// An interrupt handler: runs above every task, FIFO among handlers.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct InterruptConfig {
    /// Handler name (stream key `node.<name>.irq.<handler>.exec`).
    pub name: String,
    /// Execution time.
    pub exec: ExecTime,
    /// Tag reported in [`super::NodeEvent::HandlerDone`].
    #[serde(default)]
    pub action: u32,
}
