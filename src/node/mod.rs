//! Real-time node kernels: one CPU per node with tasks, execution times, a scheduler, interrupt
//! handlers and a local clock (the kernel half of TrueTime; see `docs/node-kernels.md`).
//!
//! A [`NodeKernel`] is a sans-IO state machine like the networks in [`crate::net`]: it never
//! reads a clock and never schedules callbacks. The caller
//! - releases jobs of event-released tasks with [`NodeKernel::release`] and raises interrupts
//!   with [`NodeKernel::interrupt`];
//! - asks when the kernel next needs attention with [`NodeKernel::poll_at`] (a segment end, a
//!   periodic release by the local clock, a deadline, or events waiting to be collected);
//! - calls [`NodeKernel::poll`] at that instant and receives [`NodeEvent`]s in the order they
//!   happened, with exact integer-ns instants. On [`NodeEvent::SegmentDone`] the caller performs
//!   the segment's action (read a sensor, compute, send a message), identified by its tag.
//!
//! # Guarantees
//! - Deterministic: no wall clock, no hash-map order; execution times drawn from the stream
//!   `node.<node>.task.<task>.exec` (handlers: `node.<node>.irq.<handler>.exec`) in the order
//!   segments become current.
//! - At one instant the kernel processes, in this order: the end of the running segment or
//!   handler (repeatedly, for zero-length work), deadlines (misses, aborts), periodic releases
//!   (by task index), then dispatch. A job finishing exactly at its deadline meets it.
//! - Invalid configurations are rejected by [`NodeKernel::new`] ([`NodeConfigError`]); bad
//!   indices to `release`/`interrupt` return [`NodeError`]. Nothing panics on user input.
//!
//! ```
//! use kairos::node::{NodeEvent, NodeKernel, NodeKernelConfig, SchedulerConfig, SchedulingPolicy, TaskConfig};
//! use kairos::rng::StreamFactory;
//! use kairos::time::{SimDuration, SimTime};
//! let ms = SimDuration::from_millis;
//! let cfg = NodeKernelConfig {
//!     name: "n".into(),
//!     scheduler: SchedulerConfig { policy: SchedulingPolicy::RateMonotonic, preemptive: true },
//!     context_switch: SimDuration::ZERO,
//!     clock: Default::default(),
//!     tasks: vec![TaskConfig::periodic("fast", ms(4), ms(1)), TaskConfig::periodic("slow", ms(6), ms(2))],
//!     interrupts: vec![],
//! };
//! let mut k = NodeKernel::new(&cfg, &StreamFactory::new(1, 0)).unwrap();
//! let mut ev = Vec::new();
//! while let Some(t) = k.poll_at() {
//!     if t > SimTime::ZERO + ms(12) { break; }
//!     k.poll(t, &mut ev);
//! }
//! assert!(ev.contains(&NodeEvent::JobFinished { task: 1, job: 0, at: SimTime::ZERO + ms(3) }));
//! ```

mod clock;
mod config;
mod kernel;

pub use clock::{LocalClock, MAX_CLOCK_OFFSET_NS, MAX_DRIFT_PPB, PPB};
pub use config::{
    ClockConfig, ExecTime, InterruptConfig, NodeKernelConfig, OverrunPolicy, SchedulerConfig,
    SchedulingPolicy, SegmentConfig, TaskConfig,
};
pub use kernel::NodeKernel;

use crate::time::{SimDuration, SimTime};

/// A task of a node, numbered in configuration order.
pub type TaskId = u32;
/// A job of a task, numbered 0, 1, ... in release order (skipped releases get no number).
pub type JobId = u64;
/// An interrupt handler of a node, numbered in configuration order.
pub type HandlerId = u32;

/// What a kernel reports from [`NodeKernel::poll`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NodeEvent {
    /// A job was released (absolute deadline `deadline`, if the task has one).
    JobReleased {
        /// Task.
        task: TaskId,
        /// Job.
        job: JobId,
        /// Release instant.
        at: SimTime,
        /// Absolute deadline.
        deadline: Option<SimTime>,
    },
    /// A release found an unfinished job of the task and was dropped (`skip_next`).
    ReleaseSkipped {
        /// Task.
        task: TaskId,
        /// Instant of the skipped release.
        at: SimTime,
    },
    /// A job got the CPU for the first time (any context switch follows this instant).
    JobStarted {
        /// Task.
        task: TaskId,
        /// Job.
        job: JobId,
        /// Dispatch instant.
        at: SimTime,
    },
    /// A running job lost the CPU to a higher-priority job or an interrupt handler.
    Preempted {
        /// Task.
        task: TaskId,
        /// Job.
        job: JobId,
        /// Instant.
        at: SimTime,
    },
    /// A preempted job got the CPU back.
    Resumed {
        /// Task.
        task: TaskId,
        /// Job.
        job: JobId,
        /// Instant.
        at: SimTime,
    },
    /// A code segment ended: the caller performs action `action_tag` now.
    SegmentDone {
        /// Task.
        task: TaskId,
        /// Job.
        job: JobId,
        /// Segment index within the job.
        segment: u32,
        /// The segment's action tag.
        action_tag: u32,
        /// Instant.
        at: SimTime,
    },
    /// A job ended (after its last `SegmentDone`).
    JobFinished {
        /// Task.
        task: TaskId,
        /// Job.
        job: JobId,
        /// Instant.
        at: SimTime,
    },
    /// A job reached its absolute deadline unfinished (reported once, at the deadline).
    DeadlineMiss {
        /// Task.
        task: TaskId,
        /// Job.
        job: JobId,
        /// The deadline.
        at: SimTime,
    },
    /// A late job was killed at its deadline (`abort`), right after its `DeadlineMiss`.
    JobAborted {
        /// Task.
        task: TaskId,
        /// Job.
        job: JobId,
        /// Instant.
        at: SimTime,
    },
    /// An interrupt handler got the CPU.
    HandlerStarted {
        /// Handler.
        handler: HandlerId,
        /// Instant.
        at: SimTime,
    },
    /// An interrupt handler ended: the caller performs action `action_tag` now.
    HandlerDone {
        /// Handler.
        handler: HandlerId,
        /// The handler's action tag.
        action_tag: u32,
        /// Instant.
        at: SimTime,
    },
}

impl NodeEvent {
    /// The instant of the event.
    pub fn at(&self) -> SimTime {
        match *self {
            NodeEvent::JobReleased { at, .. }
            | NodeEvent::ReleaseSkipped { at, .. }
            | NodeEvent::JobStarted { at, .. }
            | NodeEvent::Preempted { at, .. }
            | NodeEvent::Resumed { at, .. }
            | NodeEvent::SegmentDone { at, .. }
            | NodeEvent::JobFinished { at, .. }
            | NodeEvent::DeadlineMiss { at, .. }
            | NodeEvent::JobAborted { at, .. }
            | NodeEvent::HandlerStarted { at, .. }
            | NodeEvent::HandlerDone { at, .. } => at,
        }
    }
}

/// Per-task statistics (durations in ns).
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct TaskStats {
    /// Jobs released.
    pub released: u64,
    /// Jobs finished.
    pub finished: u64,
    /// Deadline misses (each late job counts once).
    pub misses: u64,
    /// Jobs killed at their deadline (`abort`).
    pub aborted: u64,
    /// Releases dropped (`skip_next`).
    pub skipped: u64,
    /// Releases that found an unfinished job of the same task (whatever the policy).
    pub overruns: u64,
    /// Largest response time (finish - release) of a finished job, ns.
    pub response_max_ns: u64,
    /// Sum of response times of finished jobs, ns.
    pub response_sum_ns: u128,
    /// Jobs started.
    pub started: u64,
    /// Largest start latency (first dispatch - release), ns.
    pub start_latency_max_ns: u64,
    /// Sum of start latencies, ns.
    pub start_latency_sum_ns: u128,
}

impl TaskStats {
    fn record_finish(&mut self, r: SimDuration) {
        self.finished += 1;
        self.response_max_ns = self.response_max_ns.max(r.as_nanos());
        self.response_sum_ns += r.as_nanos() as u128;
    }
    fn record_start(&mut self, l: SimDuration) {
        self.started += 1;
        self.start_latency_max_ns = self.start_latency_max_ns.max(l.as_nanos());
        self.start_latency_sum_ns += l.as_nanos() as u128;
    }
    /// Mean response time in ns, `None` before the first finish.
    pub fn response_mean_ns(&self) -> Option<f64> {
        (self.finished > 0).then(|| self.response_sum_ns as f64 / self.finished as f64)
    }
    /// Mean start latency in ns, `None` before the first start.
    pub fn start_latency_mean_ns(&self) -> Option<f64> {
        (self.started > 0).then(|| self.start_latency_sum_ns as f64 / self.started as f64)
    }
}

/// A configuration the kernel cannot run.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum NodeConfigError {
    /// The clock's drift or offset is out of range ([`MAX_DRIFT_PPB`], [`MAX_CLOCK_OFFSET_NS`]).
    #[error(
        "clock drift must be within ±1000000 ppb and the offset within ±8640000000000000 ns \
         (100 days)"
    )]
    Clock,
    /// Two tasks have the same name.
    #[error("duplicate task name {0:?}")]
    DuplicateName(String),
    /// A task is invalid.
    #[error("task {task:?}: {why}")]
    Task {
        /// The task.
        task: String,
        /// Why.
        why: &'static str,
    },
    /// An interrupt handler is invalid.
    #[error("interrupt handler {handler:?}: {why}")]
    Handler {
        /// The handler.
        handler: String,
        /// Why.
        why: &'static str,
    },
}

/// A bad call to a running kernel (nothing was changed).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum NodeError {
    /// No task with this index.
    #[error("no task {0}")]
    NoSuchTask(TaskId),
    /// The task is periodic: its releases come from the local clock.
    #[error("task {0} is periodic; only event-released tasks take release()")]
    PeriodicTask(TaskId),
    /// No handler with this index.
    #[error("no interrupt handler {0}")]
    NoSuchHandler(HandlerId),
}
