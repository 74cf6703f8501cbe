//! A node kernel ([`crate::node::NodeKernel`]) inside an event-kernel component.
//!
//! [`NodeCpu`] keeps exactly one pending event-kernel timer at the node kernel's
//! [`poll_at`](crate::node::NodeKernel::poll_at) (rescheduled by handle, as [`super::arm`] does
//! for networks), records every [`NodeEvent`] in a schedule trace (`schedule_<node>.csv`) and
//! measures the input-output latency of each task: from the job's input instant (marked by the
//! owner with [`NodeCpu::mark_input`]: a sensor read, or the receipt of the message that released
//! the job) to its output instant ([`NodeCpu::mark_output`]: the end of its "send" segment).
//!
//! The owner drives it as follows, inside its handler at `now`:
//! ```text
//! cpu.kernel.release(now, task)? / cpu.kernel.interrupt(now, h)?   // inputs
//! loop { let evs = cpu.take_events(now); if evs.is_empty() { break } ...act on evs... }
//! cpu.rearm(ctx, TIMER_TAG)?                                        // one timer at poll_at
//! ```
//! Every event a batch holds is at `now` as long as the timer is kept armed (the node kernel
//! then has nothing due before `now`).

use std::collections::BTreeMap;
use std::fmt::Write as _;

use super::Msg;
use crate::kernel::{Context, Handle, HandlerResult};
use crate::node::{JobId, NodeEvent, NodeKernel, TaskId};
use crate::output::fmt_time_s;
use crate::time::{SimDuration, SimTime};

/// Running min/mean/max of a latency, in ns.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LatencyStats {
    /// Samples.
    pub count: u64,
    /// Sum, ns.
    pub sum_ns: u128,
    /// Largest, ns.
    pub max_ns: u64,
}

impl LatencyStats {
    fn push(&mut self, d: SimDuration) {
        self.count += 1;
        self.sum_ns += d.as_nanos() as u128;
        self.max_ns = self.max_ns.max(d.as_nanos());
    }
    /// Mean in seconds (`None` without samples).
    pub fn mean_s(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum_ns as f64 / self.count as f64 / 1e9)
    }
    /// Largest in seconds (`None` without samples).
    pub fn max_s(&self) -> Option<f64> {
        (self.count > 0).then(|| self.max_ns as f64 / 1e9)
    }
}

/// One row of a schedule trace.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Row {
    at: SimTime,
    /// Task index, or handler index for handler rows.
    who: u32,
    /// `None` for handler rows.
    job: Option<JobId>,
    event: &'static str,
}

/// A node kernel with its event-kernel timer, schedule trace and latency statistics.
#[derive(Debug)]
pub struct NodeCpu {
    /// The node kernel (sans-IO).
    pub kernel: NodeKernel,
    timer: Option<(Handle, SimTime)>,
    rows: Vec<Row>,
    io: Vec<LatencyStats>,
    inputs: BTreeMap<(TaskId, JobId), SimTime>,
    buf: Vec<NodeEvent>,
}

impl NodeCpu {
    /// Wraps a kernel (no timer pending yet).
    pub fn new(kernel: NodeKernel) -> Self {
        let n = kernel.task_count();
        NodeCpu {
            kernel,
            timer: None,
            rows: Vec::new(),
            io: vec![LatencyStats::default(); n],
            inputs: BTreeMap::new(),
            buf: Vec::new(),
        }
    }

    /// Node name.
    pub fn name(&self) -> &str {
        self.kernel.name()
    }

    /// Call when the timer event fires (it is then no longer pending).
    pub fn timer_fired(&mut self) {
        self.timer = None;
    }

    /// Polls the node kernel at `now` and returns what happened since the last call, in order
    /// (empty when nothing did); every event is also recorded in the schedule trace.
    pub fn take_events(&mut self, now: SimTime) -> Vec<NodeEvent> {
        let mut out = std::mem::take(&mut self.buf);
        out.clear();
        self.kernel.poll(now, &mut out);
        for ev in &out {
            self.record(ev);
        }
        out
    }

    /// Gives a batch of [`Self::take_events`] back for reuse (optional).
    pub fn recycle(&mut self, v: Vec<NodeEvent>) {
        self.buf = v;
    }

    fn record(&mut self, ev: &NodeEvent) {
        let (who, job, event) = match *ev {
            NodeEvent::JobReleased { task, job, .. } => (task, Some(job), "release"),
            NodeEvent::ReleaseSkipped { task, .. } => (task, None, "release_skipped"),
            NodeEvent::JobStarted { task, job, .. } => (task, Some(job), "start"),
            NodeEvent::Preempted { task, job, .. } => (task, Some(job), "preempt"),
            NodeEvent::Resumed { task, job, .. } => (task, Some(job), "resume"),
            NodeEvent::SegmentDone { task, job, .. } => (task, Some(job), "segment_end"),
            NodeEvent::JobFinished { task, job, .. } => (task, Some(job), "finish"),
            NodeEvent::DeadlineMiss { task, job, .. } => (task, Some(job), "deadline_miss"),
            NodeEvent::JobAborted { task, job, .. } => (task, Some(job), "abort"),
            NodeEvent::HandlerStarted { handler, .. } => (handler, None, "handler_start"),
            NodeEvent::HandlerDone { handler, .. } => (handler, None, "handler_end"),
        };
        self.rows.push(Row {
            at: ev.at(),
            who,
            job,
            event,
        });
    }

    /// Marks the input instant of a job (a sensor read, or the receipt that released it).
    pub fn mark_input(&mut self, task: TaskId, job: JobId, at: SimTime) {
        self.inputs.entry((task, job)).or_insert(at);
    }

    /// Marks the output instant of a job (end of its send segment): one input-output latency
    /// sample if its input was marked.
    pub fn mark_output(&mut self, task: TaskId, job: JobId, at: SimTime) {
        if let Some(t0) = self.inputs.remove(&(task, job))
            && let Some(s) = self.io.get_mut(task as usize)
        {
            s.push(at.saturating_since(t0));
        }
    }

    /// Forgets the input mark of a job that ended without output (call on its end).
    pub fn forget(&mut self, task: TaskId, job: JobId) {
        self.inputs.remove(&(task, job));
    }

    /// Input-output latency statistics of `task`.
    pub fn io_latency(&self, task: TaskId) -> Option<&LatencyStats> {
        self.io.get(task as usize)
    }

    /// Keeps exactly one `Msg::Timer(tag)` for the calling component pending at the node
    /// kernel's next instant (and none if it has nothing to do).
    pub fn rearm<W>(&mut self, ctx: &mut Context<'_, Msg, W>, tag: u32) -> HandlerResult {
        let want = self.kernel.poll_at().map(|t| t.max(ctx.now()));
        let have = self.timer.map(|(_, t)| t);
        if want == have {
            return Ok(());
        }
        match (self.timer, want) {
            (Some((h, _)), Some(t)) => {
                if ctx.reschedule(h, t)? {
                    self.timer = Some((h, t));
                } else {
                    let h = ctx.schedule_at(t, ctx.me(), Msg::Timer(tag))?;
                    self.timer = Some((h, t));
                }
            }
            (Some((h, _)), None) => {
                ctx.cancel(h);
                self.timer = None;
            }
            (None, Some(t)) => {
                let h = ctx.schedule_at(t, ctx.me(), Msg::Timer(tag))?;
                self.timer = Some((h, t));
            }
            (None, None) => {}
        }
        Ok(())
    }

    /// The schedule trace as CSV: `t_ns,t_s,node,task,job,event` (see `docs/outputs.md`).
    pub fn schedule_csv(&self) -> String {
        let mut s = String::from("t_ns,t_s,node,task,job,event\n");
        let node = self.kernel.name();
        for r in &self.rows {
            let name = if r.event.starts_with("handler_") {
                self.kernel.handler_name(r.who)
            } else {
                self.kernel.task_name(r.who)
            }
            .unwrap_or("?");
            let _ = write!(
                s,
                "{},{},{},{},",
                r.at.as_nanos(),
                fmt_time_s(r.at),
                csv_field(node),
                csv_field(name)
            );
            if let Some(j) = r.job {
                let _ = write!(s, "{j}");
            }
            let _ = writeln!(s, ",{}", r.event);
        }
        s
    }

    /// The node's figures for `summary.json` (`docs/outputs.md`: durations in seconds, `None`
    /// when there is no sample), as typed records that the run serialises.
    pub fn statistics(&self) -> CpuStats {
        let s = |ns: u64| ns as f64 / 1e9;
        let mut tasks = std::collections::BTreeMap::new();
        for t in 0..self.kernel.task_count() as TaskId {
            let (Some(name), Some(st)) = (self.kernel.task_name(t), self.kernel.stats(t)) else {
                continue;
            };
            let io = self.io[t as usize];
            tasks.insert(
                name.to_string(),
                TaskFigures {
                    jobs: st.released,
                    jobs_finished: st.finished,
                    deadline_misses: st.misses,
                    jobs_aborted: st.aborted,
                    releases_skipped: st.skipped,
                    overruns: st.overruns,
                    response_time_mean_s: st.response_mean_ns().map(|x| x / 1e9),
                    response_time_max_s: (st.finished > 0).then(|| s(st.response_max_ns)),
                    start_latency_mean_s: st.start_latency_mean_ns().map(|x| x / 1e9),
                    start_latency_max_s: (st.started > 0).then(|| s(st.start_latency_max_ns)),
                    io_latency_mean_s: io.mean_s(),
                    io_latency_max_s: io.max_s(),
                    io_latency_samples: io.count,
                },
            );
        }
        let c = self.kernel.clock();
        CpuStats {
            clock: ClockFigures {
                offset_ns: c.offset_ns(),
                drift_ppb: c.drift_ppb(),
            },
            tasks,
        }
    }
}

/// A node CPU's figures in `summary.json` (`nodes.<node>`): its clock and each task's.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CpuStats {
    /// The local clock.
    pub clock: ClockFigures,
    /// By task name.
    pub tasks: std::collections::BTreeMap<String, TaskFigures>,
}

/// A node's local clock (`docs/node-kernels.md`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ClockFigures {
    /// Offset in ns.
    pub offset_ns: i64,
    /// Drift in parts per billion.
    pub drift_ppb: i64,
}

/// One task's job counts and latencies; durations in seconds, `None` without a sample.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct TaskFigures {
    /// Jobs released.
    pub jobs: u64,
    /// Jobs finished.
    pub jobs_finished: u64,
    /// Deadline misses (each late job counts once).
    pub deadline_misses: u64,
    /// Jobs killed at their deadline (`abort`).
    pub jobs_aborted: u64,
    /// Releases dropped (`skip_next`).
    pub releases_skipped: u64,
    /// Releases that found an unfinished job of the same task (whatever the policy).
    pub overruns: u64,
    /// Mean response time (finish − release) of the finished jobs.
    pub response_time_mean_s: Option<f64>,
    /// Largest response time.
    pub response_time_max_s: Option<f64>,
    /// Mean start latency (first dispatch − release).
    pub start_latency_mean_s: Option<f64>,
    /// Largest start latency.
    pub start_latency_max_s: Option<f64>,
    /// Mean input-to-output latency.
    pub io_latency_mean_s: Option<f64>,
    /// Largest input-to-output latency.
    pub io_latency_max_s: Option<f64>,
    /// Jobs with an input-output latency.
    pub io_latency_samples: u64,
}

/// A name as a CSV field (RFC 4180 quoting when it holds a comma, quote or line break).
fn csv_field(s: &str) -> std::borrow::Cow<'_, str> {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\"")).into()
    } else {
        s.into()
    }
}
