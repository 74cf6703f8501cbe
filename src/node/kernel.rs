//! The node-kernel state machine: releases, dispatch, execution, deadlines.

use std::collections::VecDeque;

use rand::Rng;

use super::clock::LocalClock;
use super::config::{ExecTime, NodeKernelConfig, OverrunPolicy, SchedulingPolicy, TaskConfig};
use super::{HandlerId, JobId, NodeConfigError, NodeError, NodeEvent, TaskId, TaskStats};
use crate::rng::{Stream, StreamFactory};
use crate::time::{SimDuration, SimTime};

/// An execution-time source with its table cursor.
#[derive(Clone, Debug)]
struct ExecSource {
    exec: ExecTime,
    table_pos: usize,
}

impl ExecSource {
    fn new(exec: &ExecTime) -> Self {
        ExecSource {
            exec: exec.clone(),
            table_pos: 0,
        }
    }
    fn draw(&mut self, rng: &mut Stream) -> u64 {
        match &self.exec {
            ExecTime::Constant(d) => d.as_nanos(),
            ExecTime::Uniform(a, b) => rng.random_range(a.as_nanos()..=b.as_nanos()),
            ExecTime::Table(v) => {
                let d = v[self.table_pos % v.len()].as_nanos();
                self.table_pos = (self.table_pos + 1) % v.len();
                d
            }
        }
    }
}

#[derive(Clone, Debug)]
struct Job {
    id: JobId,
    release: SimTime,
    deadline: Option<SimTime>,
    segment: usize,
    seg_remaining: u64,
    switch_remaining: u64,
    started: Option<SimTime>,
    miss_reported: bool,
}

#[derive(Debug)]
struct Task {
    name: String,
    period: Option<u64>,
    offset: u64,
    rel_deadline: Option<u64>,
    prio: u32,
    segments: Vec<(ExecSource, u32)>,
    overrun: OverrunPolicy,
    rng: Stream,
    next_k: u64,
    next_release: Option<SimTime>,
    jobs: VecDeque<Job>,
    /// How many jobs at the front of `jobs` have had their deadline miss reported. A task's
    /// jobs are queued in release order with deadlines `release + rel_deadline`, so its
    /// deadlines never decrease along the queue and the reported jobs are always a prefix:
    /// the next deadline of the task is that of `jobs[reported]`. Keeping the count makes an
    /// event O(1) per task instead of O(queued jobs): a task released every 1 us with a 2 ms
    /// execution queues a million jobs in a second, and scanning them at every event took
    /// time quadratic in the run.
    reported: usize,
    next_job: JobId,
    stats: TaskStats,
}

#[derive(Debug)]
struct Handler {
    name: String,
    exec: ExecSource,
    action: u32,
    rng: Stream,
}

#[derive(Clone, Copy, Debug)]
struct PendingIrq {
    handler: HandlerId,
    remaining: u64,
    started: bool,
}

/// One CPU of one node, driven by its caller (sans-IO; see the module doc of [`super`]).
#[derive(Debug)]
pub struct NodeKernel {
    name: String,
    policy: SchedulingPolicy,
    preemptive: bool,
    context_switch: u64,
    clock: LocalClock,
    tasks: Vec<Task>,
    handlers: Vec<Handler>,
    irqs: VecDeque<PendingIrq>,
    /// The task whose front job holds the CPU (not while a handler runs).
    running: Option<TaskId>,
    /// The last task job dispatched (for the context-switch rule).
    last_dispatched: Option<(TaskId, JobId)>,
    now: SimTime,
    buf: Vec<NodeEvent>,
}

impl NodeKernel {
    /// Builds a kernel from its configuration; random streams come from `rng`
    /// (`node.<name>.task.<task>.exec`, `node.<name>.irq.<handler>.exec`).
    pub fn new(cfg: &NodeKernelConfig, rng: &StreamFactory) -> Result<NodeKernel, NodeConfigError> {
        let clock = LocalClock::new(cfg.clock.offset_ns, cfg.clock.drift_ppb)
            .ok_or(NodeConfigError::Clock)?;
        let policy = cfg.scheduler.policy;
        for (i, t) in cfg.tasks.iter().enumerate() {
            validate_task(t)?;
            if cfg.tasks[..i].iter().any(|o| o.name == t.name) {
                return Err(NodeConfigError::DuplicateName(t.name.clone()));
            }
            let bad = |why: &'static str| NodeConfigError::Task {
                task: t.name.clone(),
                why,
            };
            match policy {
                SchedulingPolicy::FixedPriority if t.priority.is_none() => {
                    return Err(bad("fixed_priority needs a priority for every task"));
                }
                SchedulingPolicy::RateMonotonic if t.period.is_none() => {
                    return Err(bad("rate_monotonic needs every task periodic"));
                }
                SchedulingPolicy::DeadlineMonotonic
                    if t.deadline.is_none() && t.period.is_none() =>
                {
                    return Err(bad("deadline_monotonic needs a deadline for every task"));
                }
                _ => {}
            }
        }
        for h in &cfg.interrupts {
            validate_exec(&h.exec).map_err(|why| NodeConfigError::Handler {
                handler: h.name.clone(),
                why,
            })?;
        }
        let prios = assign_priorities(&cfg.tasks, policy);
        let mut tasks = Vec::with_capacity(cfg.tasks.len());
        for (i, t) in cfg.tasks.iter().enumerate() {
            let period = t.period.map(|p| p.as_nanos());
            let rel_deadline = t.relative_deadline().map(|d| d.as_nanos());
            let mut task = Task {
                name: t.name.clone(),
                period,
                offset: t.offset.as_nanos(),
                rel_deadline,
                prio: prios[i],
                segments: t
                    .segments
                    .iter()
                    .map(|s| (ExecSource::new(&s.exec), s.action))
                    .collect(),
                overrun: t.overrun,
                rng: rng.stream(&format!("node.{}.task.{}.exec", cfg.name, t.name)),
                next_k: 0,
                next_release: None,
                jobs: VecDeque::new(),
                reported: 0,
                next_job: 0,
                stats: TaskStats::default(),
            };
            if let Some(p) = period {
                // First k whose local instant offset + kT is not before L(0) = clock offset.
                let gap = clock.offset_ns() as i128 - task.offset as i128;
                let p = p as i128;
                task.next_k = if gap <= 0 {
                    0
                } else {
                    ((gap + p - 1) / p) as u64
                };
                task.next_release = periodic_instant(&clock, &task);
            }
            tasks.push(task);
        }
        let handlers = cfg
            .interrupts
            .iter()
            .map(|h| Handler {
                name: h.name.clone(),
                exec: ExecSource::new(&h.exec),
                action: h.action,
                rng: rng.stream(&format!("node.{}.irq.{}.exec", cfg.name, h.name)),
            })
            .collect();
        Ok(NodeKernel {
            name: cfg.name.clone(),
            policy,
            preemptive: cfg.scheduler.preemptive,
            context_switch: cfg.context_switch.as_nanos(),
            clock,
            tasks,
            handlers,
            irqs: VecDeque::new(),
            running: None,
            last_dispatched: None,
            now: SimTime::ZERO,
            buf: Vec::new(),
        })
    }

    /// Node name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// The instant the kernel has advanced to.
    pub fn now(&self) -> SimTime {
        self.now
    }
    /// The node's clock.
    pub fn clock(&self) -> LocalClock {
        self.clock
    }
    /// Number of tasks.
    pub fn task_count(&self) -> usize {
        self.tasks.len()
    }
    /// The index of the task called `name`.
    pub fn task_id(&self, name: &str) -> Option<TaskId> {
        self.tasks
            .iter()
            .position(|t| t.name == name)
            .map(|i| i as TaskId)
    }
    /// The name of task `task`.
    pub fn task_name(&self, task: TaskId) -> Option<&str> {
        self.tasks.get(task as usize).map(|t| t.name.as_str())
    }
    /// Number of interrupt handlers.
    pub fn handler_count(&self) -> usize {
        self.handlers.len()
    }
    /// The name of interrupt handler `handler`.
    pub fn handler_name(&self, handler: HandlerId) -> Option<&str> {
        self.handlers.get(handler as usize).map(|h| h.name.as_str())
    }
    /// The effective fixed priority of `task` (lower = higher; under EDF, the rank it would
    /// have by deadline-monotonic order, unused).
    pub fn priority(&self, task: TaskId) -> Option<u32> {
        self.tasks.get(task as usize).map(|t| t.prio)
    }
    /// Statistics of `task` so far.
    pub fn stats(&self, task: TaskId) -> Option<&TaskStats> {
        self.tasks.get(task as usize).map(|t| &t.stats)
    }
    /// The task whose job holds the CPU, if any (not while a handler runs).
    pub fn running(&self) -> Option<TaskId> {
        self.running
    }

    /// Releases a job of event-released task `task` at `now` (after advancing to `now`).
    pub fn release(&mut self, now: SimTime, task: TaskId) -> Result<(), NodeError> {
        let t = self
            .tasks
            .get(task as usize)
            .ok_or(NodeError::NoSuchTask(task))?;
        if t.period.is_some() {
            return Err(NodeError::PeriodicTask(task));
        }
        self.advance(now);
        self.release_job(task);
        self.settle();
        Ok(())
    }

    /// Raises interrupt `handler` at `now` (after advancing to `now`); it runs after the handlers
    /// already pending.
    pub fn interrupt(&mut self, now: SimTime, handler: HandlerId) -> Result<(), NodeError> {
        if handler as usize >= self.handlers.len() {
            return Err(NodeError::NoSuchHandler(handler));
        }
        self.advance(now);
        let h = &mut self.handlers[handler as usize];
        let remaining = h.exec.draw(&mut h.rng);
        self.irqs.push_back(PendingIrq {
            handler,
            remaining,
            started: false,
        });
        self.settle();
        Ok(())
    }

    /// The next instant at which the kernel has something to do or to report, or `None`.
    pub fn poll_at(&self) -> Option<SimTime> {
        if self.buf.is_empty() {
            self.next_internal()
        } else {
            Some(self.now)
        }
    }

    /// Advances the CPU to `now` (earlier instants are ignored) and appends what happened, in
    /// order, to `out`.
    pub fn poll(&mut self, now: SimTime, out: &mut Vec<NodeEvent>) {
        self.advance(now);
        out.append(&mut self.buf);
    }

    // ---- internals -------------------------------------------------------------------------

    fn advance(&mut self, now: SimTime) {
        if now < self.now {
            return;
        }
        loop {
            match self.next_internal() {
                Some(t) if t <= now => {
                    self.run_for(t.as_nanos() - self.now.as_nanos());
                    self.now = t;
                    self.settle();
                }
                _ => {
                    self.run_for(now.as_nanos() - self.now.as_nanos());
                    self.now = now;
                    return;
                }
            }
        }
    }

    /// Remaining work of whatever holds the CPU.
    fn runner_remaining(&self) -> Option<u64> {
        if let Some(i) = self.irqs.front() {
            return Some(i.remaining);
        }
        let t = self.running?;
        let j = self.tasks[t as usize].jobs.front()?;
        Some(j.switch_remaining + j.seg_remaining)
    }

    fn next_internal(&self) -> Option<SimTime> {
        let mut next: Option<SimTime> = self
            .runner_remaining()
            .and_then(|r| self.now.checked_add(SimDuration::from_nanos(r)));
        let mut consider = |t: Option<SimTime>| {
            if let Some(t) = t {
                next = Some(next.map_or(t, |n| n.min(t)));
            }
        };
        for task in &self.tasks {
            consider(task.next_release);
            // Deadlines do not decrease along the queue: the first unreported job's is next.
            if let Some(j) = task.jobs.get(task.reported) {
                debug_assert!(!j.miss_reported);
                consider(j.deadline);
            }
        }
        next
    }

    fn run_for(&mut self, mut d: u64) {
        if d == 0 {
            return;
        }
        if let Some(i) = self.irqs.front_mut() {
            i.remaining -= d.min(i.remaining);
            return;
        }
        let Some(t) = self.running else { return };
        let Some(j) = self.tasks[t as usize].jobs.front_mut() else {
            return;
        };
        let s = d.min(j.switch_remaining);
        j.switch_remaining -= s;
        d -= s;
        j.seg_remaining -= d.min(j.seg_remaining);
    }

    /// Processes everything due at `self.now`: completions, deadlines, releases, dispatch.
    fn settle(&mut self) {
        loop {
            if self.complete_due() {
                continue;
            }
            self.deadlines_due();
            self.releases_due();
            self.dispatch();
            if self.runner_remaining() != Some(0) {
                return;
            }
        }
    }

    fn complete_due(&mut self) -> bool {
        let now = self.now;
        if let Some(i) = self.irqs.front() {
            if i.started && i.remaining == 0 {
                let h = i.handler;
                self.irqs.pop_front();
                self.buf.push(NodeEvent::HandlerDone {
                    handler: h,
                    action_tag: self.handlers[h as usize].action,
                    at: now,
                });
                return true;
            }
            return false;
        }
        let Some(ti) = self.running else {
            return false;
        };
        let task = &mut self.tasks[ti as usize];
        let Some(j) = task.jobs.front_mut() else {
            return false;
        };
        if j.switch_remaining > 0 || j.seg_remaining > 0 {
            return false;
        }
        let (seg, job) = (j.segment, j.id);
        self.buf.push(NodeEvent::SegmentDone {
            task: ti,
            job,
            segment: seg as u32,
            action_tag: task.segments[seg].1,
            at: now,
        });
        if seg + 1 < task.segments.len() {
            let (src, _) = &mut task.segments[seg + 1];
            let r = src.draw(&mut task.rng);
            let j = task.jobs.front_mut().expect("front job");
            j.segment = seg + 1;
            j.seg_remaining = r;
        } else {
            let j = task.jobs.pop_front().expect("front job");
            task.reported = task.reported.saturating_sub(1);
            task.stats.record_finish(now.saturating_since(j.release));
            self.running = None;
            self.buf.push(NodeEvent::JobFinished {
                task: ti,
                job,
                at: now,
            });
        }
        true
    }

    fn deadlines_due(&mut self) {
        let now = self.now;
        for ti in 0..self.tasks.len() {
            let task = &mut self.tasks[ti];
            // The jobs before `reported` were reported; deadlines do not decrease along the
            // queue, so the first one not yet due ends the search.
            let mut k = task.reported;
            while k < task.jobs.len() {
                let j = &mut task.jobs[k];
                if j.deadline.is_none_or(|d| d > now) {
                    break;
                }
                debug_assert!(!j.miss_reported);
                j.miss_reported = true;
                let id = j.id;
                task.stats.misses += 1;
                self.buf.push(NodeEvent::DeadlineMiss {
                    task: ti as TaskId,
                    job: id,
                    at: now,
                });
                if task.overrun == OverrunPolicy::Abort {
                    task.jobs.remove(k);
                    task.stats.aborted += 1;
                    if k == 0 && self.running == Some(ti as TaskId) {
                        self.running = None;
                    }
                    self.buf.push(NodeEvent::JobAborted {
                        task: ti as TaskId,
                        job: id,
                        at: now,
                    });
                } else {
                    k += 1;
                    task.reported = k;
                }
            }
        }
    }

    fn releases_due(&mut self) {
        for ti in 0..self.tasks.len() {
            while self.tasks[ti].next_release.is_some_and(|t| t <= self.now) {
                self.release_job(ti as TaskId);
                let task = &mut self.tasks[ti];
                task.next_k += 1;
                task.next_release = periodic_instant(&self.clock, task);
            }
        }
    }

    /// Releases one job of `ti` at `self.now`, applying the overrun policy.
    fn release_job(&mut self, ti: TaskId) {
        let now = self.now;
        let task = &mut self.tasks[ti as usize];
        if !task.jobs.is_empty() {
            task.stats.overruns += 1;
            if task.overrun == OverrunPolicy::SkipNext {
                task.stats.skipped += 1;
                self.buf
                    .push(NodeEvent::ReleaseSkipped { task: ti, at: now });
                return;
            }
        }
        let id = task.next_job;
        task.next_job += 1;
        task.stats.released += 1;
        let deadline = task
            .rel_deadline
            .and_then(|d| now.checked_add(SimDuration::from_nanos(d)));
        let (src, _) = &mut task.segments[0];
        let seg_remaining = src.draw(&mut task.rng);
        task.jobs.push_back(Job {
            id,
            release: now,
            deadline,
            segment: 0,
            seg_remaining,
            switch_remaining: 0,
            started: None,
            miss_reported: false,
        });
        self.buf.push(NodeEvent::JobReleased {
            task: ti,
            job: id,
            at: now,
            deadline,
        });
    }

    /// The task whose front job should hold the CPU.
    fn choose(&self) -> Option<TaskId> {
        if !self.preemptive {
            // A started job keeps the CPU (there is at most one).
            if let Some(i) = self
                .tasks
                .iter()
                .position(|t| t.jobs.front().is_some_and(|j| j.started.is_some()))
            {
                return Some(i as TaskId);
            }
        }
        let mut best: Option<(u64, u64, u64, usize)> = None;
        for (i, t) in self.tasks.iter().enumerate() {
            let Some(j) = t.jobs.front() else { continue };
            let key = match self.policy {
                SchedulingPolicy::Edf => (
                    j.deadline.map_or(u64::MAX, |d| d.as_nanos()),
                    j.release.as_nanos(),
                    0,
                    i,
                ),
                _ => (t.prio as u64, 0, 0, i),
            };
            if best.is_none_or(|b| key < b) {
                best = Some(key);
            }
        }
        best.map(|b| b.3 as TaskId)
    }

    fn dispatch(&mut self) {
        let now = self.now;
        if let Some(i) = self.irqs.front_mut() {
            if !i.started {
                i.started = true;
                let handler = i.handler;
                if let Some(old) = self.running.take() {
                    let job = self.tasks[old as usize].jobs[0].id;
                    self.buf.push(NodeEvent::Preempted {
                        task: old,
                        job,
                        at: now,
                    });
                }
                self.buf
                    .push(NodeEvent::HandlerStarted { handler, at: now });
            }
            return;
        }
        let best = self.choose();
        if best == self.running {
            return;
        }
        if let Some(old) = self.running.take() {
            let job = self.tasks[old as usize].jobs[0].id;
            self.buf.push(NodeEvent::Preempted {
                task: old,
                job,
                at: now,
            });
        }
        let Some(b) = best else { return };
        let cs = self.context_switch;
        let task = &mut self.tasks[b as usize];
        let j = task.jobs.front_mut().expect("front job");
        let key = (b, j.id);
        if self.last_dispatched != Some(key) {
            j.switch_remaining = cs;
        }
        self.last_dispatched = Some(key);
        self.running = Some(b);
        if j.started.is_none() {
            j.started = Some(now);
            let lat = now.saturating_since(j.release);
            let job = j.id;
            task.stats.record_start(lat);
            self.buf.push(NodeEvent::JobStarted {
                task: b,
                job,
                at: now,
            });
        } else {
            let job = j.id;
            self.buf.push(NodeEvent::Resumed {
                task: b,
                job,
                at: now,
            });
        }
    }
}

/// The simulated instant of the next periodic release of `task` (local instant offset + kT).
fn periodic_instant(clock: &LocalClock, task: &Task) -> Option<SimTime> {
    let p = task.period? as i128;
    clock.sim_at(task.offset as i128 + task.next_k as i128 * p)
}

fn validate_exec(e: &ExecTime) -> Result<(), &'static str> {
    match e {
        ExecTime::Uniform(a, b) if a > b => Err("uniform execution time with min > max"),
        ExecTime::Table(v) if v.is_empty() => Err("empty execution-time table"),
        _ => Ok(()),
    }
}

fn validate_task(t: &TaskConfig) -> Result<(), NodeConfigError> {
    let bad = |why: &'static str| NodeConfigError::Task {
        task: t.name.clone(),
        why,
    };
    if t.segments.is_empty() {
        return Err(bad("a task needs at least one segment"));
    }
    for s in &t.segments {
        validate_exec(&s.exec).map_err(bad)?;
    }
    if t.period.is_some_and(|p| p.is_zero()) {
        return Err(bad("period must be positive"));
    }
    if t.period.is_none() && !t.offset.is_zero() {
        return Err(bad("offset given for an event-released task"));
    }
    if t.deadline.is_some_and(|d| d.is_zero()) {
        return Err(bad("deadline must be positive"));
    }
    Ok(())
}

/// Ranks 0, 1, ... (lower = higher priority). Given priorities are kept as given; rate- and
/// deadline-monotonic rank by (period or deadline, task index). Under EDF the ranks are
/// deadline-monotonic and unused.
fn assign_priorities(tasks: &[TaskConfig], policy: SchedulingPolicy) -> Vec<u32> {
    let key = |t: &TaskConfig| -> u64 {
        match policy {
            SchedulingPolicy::RateMonotonic => t.period.map_or(u64::MAX, |p| p.as_nanos()),
            _ => t.deadline.or(t.period).map_or(u64::MAX, |d| d.as_nanos()),
        }
    };
    if policy == SchedulingPolicy::FixedPriority {
        return tasks
            .iter()
            .map(|t| t.priority.unwrap_or(u32::MAX))
            .collect();
    }
    let mut order: Vec<usize> = (0..tasks.len()).collect();
    order.sort_by_key(|&i| (key(&tasks[i]), i));
    let mut prio = vec![0u32; tasks.len()];
    for (rank, &i) in order.iter().enumerate() {
        prio[i] = rank as u32;
    }
    prio
}
