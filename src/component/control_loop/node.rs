//! The loop endpoints: one component per network node that carries plants or controllers,
//! with or without a node CPU, for every kind of loop: a grid loop ([`LoopRt`]) or a PBASC loop
//! ([`pbasc::LoopState`]). The node takes a loop's steps (`steps.rs`) at its events and at its
//! CPU's segment ends; each step calls the loop's parts.

use super::steps::*;
use super::*;

/// A network node that is a loop endpoint: the sampler and hold of the loops whose plant it
/// carries, the control law of the loops whose controller it carries.
pub struct Node {
    /// Its name.
    pub name: String,
    /// Its node id.
    pub id: NodeId,
    /// The end of the run: sampler checks happen at instants before it.
    pub end: SimTime,
}

/// Timer tags: the sampler check of loop `i` is `Timer(i)`.
pub fn check_tag(lp: usize) -> u32 {
    lp as u32
}

/// Timer tag of a node CPU's next instant.
pub const CPU_TAG: u32 = u32::MAX;

/// The role of a node CPU's loop task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TaskRole {
    /// The sampler of loop `i`: segment 1 ends with the read (and the sampling rule's
    /// decision), segment 2 with the send.
    Sampler(usize),
    /// The controller of loop `i`: segment 1 ends with the computation, segment 2 with the
    /// send.
    Controller(usize),
    /// The controller of every loop on the node that has no task of its own (a PBASC
    /// controller node: one task serves every loop, each job one sample).
    Controllers,
}

/// What a job of a loop task carries between its segments.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Work {
    /// A sampler check released for the node's local instant `local`, not read yet.
    Check { local: i128 },
    /// A sampler check read at `at`: `Some` if the rule sends it.
    Read(SimTime, Option<Reading>),
    /// A sample of loop `lp` for the controller, not computed yet.
    Sample {
        lp: usize,
        seq: u64,
        at: SimTime,
        y: Vec<f64>,
    },
    /// A control of loop `lp` computed, not sent yet.
    Control { lp: usize, seq: u64, u: Vec<f64> },
}

/// What a read gives when the rule sends.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Reading {
    /// The measurement y (PBASC: the wave sample `u_p[i]`).
    pub(super) y: Vec<f64>,
    /// The sequence number the read gave it (PBASC: `i`); grid loops number samples as they
    /// are sent.
    pub(super) seq: Option<u64>,
    /// When the rule plans its next instant at the read (PBASC's Γ_d and FSP): the interval
    /// to it, `T_i`, which the sample carries as its weight.
    pub(super) interval: Option<SimDuration>,
}

/// A node CPU of a control run: the node kernel and what its loop tasks' jobs carry.
pub struct CpuNode {
    /// The node kernel with its schedule trace.
    pub cpu: NodeCpu,
    /// Role of each task (loop tasks first; background tasks have none).
    pub(super) roles: Vec<TaskRole>,
    /// Per loop task: work released and not yet matched to a job, in release order.
    pub(super) queued: Vec<VecDeque<Work>>,
    /// Work of each live job.
    pub(super) jobs: BTreeMap<(TaskId, JobId), Work>,
    /// Packets delivered to the node and waiting for its `net_rx` handler, in arrival order.
    pub(super) rx: VecDeque<Payload>,
}

impl CpuNode {
    /// A CPU whose first `roles.len()` tasks are the loop tasks of `roles`.
    pub fn new(cpu: NodeCpu, roles: Vec<TaskRole>) -> CpuNode {
        CpuNode {
            cpu,
            queued: vec![VecDeque::new(); roles.len()],
            roles,
            jobs: BTreeMap::new(),
            rx: VecDeque::new(),
        }
    }

    /// Whether the node has the receive interrupt handler `net_rx`.
    pub(super) fn has_net_rx(&self) -> bool {
        self.cpu.kernel.handler_count() > NET_RX as usize
    }

    pub(super) fn task_of(&self, role: TaskRole) -> Option<TaskId> {
        let find = |role| self.roles.iter().position(|r| *r == role);
        match role {
            TaskRole::Controller(_) => find(role).or_else(|| find(TaskRole::Controllers)),
            _ => find(role),
        }
        .map(|t| t as TaskId)
    }
}

impl Node {
    /// Whether this node's CPU runs a task of `role` (then its work goes through
    /// [`Node::release`]; otherwise it is done at once, and no [`Work`] is built).
    #[inline]
    fn runs(&self, w: &ControlWorld, role: TaskRole) -> bool {
        w.cpus
            .get(self.id as usize)
            .and_then(Option::as_ref)
            .is_some_and(|cn| cn.task_of(role).is_some())
    }

    /// Releases a job of `role`'s task carrying `work` on this node's CPU (which runs that
    /// task: [`Node::runs`]).
    pub(super) fn release(
        &self,
        ctx: &mut Context<'_, Msg, ControlWorld>,
        role: TaskRole,
        work: Work,
    ) -> HandlerResult {
        let now = ctx.now();
        let id = self.id as usize;
        let Some(cn) = ctx.world().cpus.get_mut(id).and_then(Option::as_mut) else {
            return Ok(());
        };
        let Some(task) = cn.task_of(role) else {
            return Ok(());
        };
        cn.queued[task as usize].push_back(work);
        cn.cpu.kernel.release(now, task)?;
        self.drive_cpu(ctx)
    }

    /// Collects what the CPU did up to now and performs the loop tasks' segment actions;
    /// keeps its timer armed.
    pub(super) fn drive_cpu(&self, ctx: &mut Context<'_, Msg, ControlWorld>) -> HandlerResult {
        let now = ctx.now();
        let id = self.id as usize;
        let Some(mut cn) = ctx.world().cpus.get_mut(id).and_then(Option::take) else {
            return Ok(());
        };
        let mut sent = false;
        // Checks planned at a read (or after a lost one), scheduled after the drain.
        let mut planned: Vec<(SimTime, u32)> = Vec::new();
        let mut failed: Option<Box<dyn std::error::Error + Send + Sync>> = None;
        while failed.is_none() {
            let evs = cn.cpu.take_events(now);
            if evs.is_empty() {
                break;
            }
            let w = ctx.world();
            for ev in &evs {
                match *ev {
                    NodeEvent::JobReleased { task, job, .. } => {
                        if let Some(work) = cn
                            .queued
                            .get_mut(task as usize)
                            .and_then(VecDeque::pop_front)
                        {
                            // A sampler's input is its sensor read, marked at the end of
                            // the read segment; a controller's is the receipt of the sample
                            // that released it, now (`docs/outputs.md`, `io_latency`).
                            if !matches!(cn.roles.get(task as usize), Some(TaskRole::Sampler(_))) {
                                cn.cpu.mark_input(task, job, now);
                            }
                            cn.jobs.insert((task, job), work);
                        }
                    }
                    NodeEvent::ReleaseSkipped { task, .. } | NodeEvent::JobAborted { task, .. } => {
                        // The work of a skipped release or an aborted job is dropped (a sample
                        // not computed); a rule that plans at the read plans past it.
                        let work = match *ev {
                            NodeEvent::JobAborted { job, .. } => {
                                cn.cpu.forget(task, job);
                                cn.jobs.remove(&(task, job))
                            }
                            _ => cn
                                .queued
                                .get_mut(task as usize)
                                .and_then(VecDeque::pop_front),
                        };
                        let (clock, role) = (cn.cpu.kernel.clock(), cn.roles.get(task as usize));
                        match plan_after_lost_read(w, clock, role, work, now, self.end) {
                            Ok(p) => planned.extend(p),
                            Err(e) => {
                                failed = Some(e);
                                break;
                            }
                        }
                    }
                    NodeEvent::SegmentDone {
                        task,
                        job,
                        action_tag,
                        ..
                    } => {
                        let Some(&role) = cn.roles.get(task as usize) else {
                            continue;
                        };
                        let work = cn.jobs.remove(&(task, job));
                        let next = match (role, action_tag, work) {
                            (TaskRole::Sampler(i), ACTION_READ, Some(Work::Check { local })) => {
                                let r = match take_reading(w, i, now) {
                                    Ok(r) => r,
                                    Err(e) => {
                                        failed = Some(e);
                                        break;
                                    }
                                };
                                cn.cpu.mark_input(task, job, now);
                                if let Some(d) = r.as_ref().and_then(|r| r.interval) {
                                    let c = Some(cn.cpu.kernel.clock());
                                    let p = plan_at_read(w, c, i, local, d, now, self.end);
                                    planned.extend(p.map(|t| (t, check_tag(i))));
                                }
                                Some(Work::Read(now, r))
                            }
                            (TaskRole::Sampler(i), ACTION_SEND, Some(Work::Read(at, r))) => {
                                if let Some(r) = r {
                                    post_sample(w, i, at, r, now);
                                    sent = true;
                                }
                                cn.cpu.mark_output(task, job, now);
                                None
                            }
                            (
                                TaskRole::Controller(_) | TaskRole::Controllers,
                                ACTION_COMPUTE,
                                Some(Work::Sample { lp, seq, at, y }),
                            ) => match answer(w, lp, seq, at, &y, now) {
                                Ok(u) => {
                                    w.give(y);
                                    Some(Work::Control { lp, seq, u })
                                }
                                Err(e) => {
                                    failed = Some(e.into());
                                    break;
                                }
                            },
                            (
                                TaskRole::Controller(_) | TaskRole::Controllers,
                                ACTION_SEND,
                                Some(Work::Control { lp, seq, u }),
                            ) => {
                                post_control(w, lp, seq, u, now);
                                sent = true;
                                cn.cpu.mark_output(task, job, now);
                                None
                            }
                            (_, _, other) => other,
                        };
                        if let Some(work) = next {
                            cn.jobs.insert((task, job), work);
                        }
                    }
                    NodeEvent::JobFinished { task, job, .. } => {
                        cn.jobs.remove(&(task, job));
                    }
                    NodeEvent::HandlerDone {
                        handler: NET_RX, ..
                    } => match cn.rx.pop_front() {
                        // The sample reaches the software: A5, then its controller job is
                        // released.
                        Some(Payload::Sample { lp: i, seq, at, y }) => {
                            let task = cn.task_of(TaskRole::Controller(i));
                            let Some(task) = task.filter(|_| accept(w, i, seq)) else {
                                w.give(y);
                                continue;
                            };
                            cn.queued[task as usize].push_back(Work::Sample { lp: i, seq, at, y });
                            if let Err(e) = cn.cpu.kernel.release(now, task) {
                                failed = Some(e.into());
                                break;
                            }
                        }
                        Some(Payload::Control { lp: i, seq, u }) => {
                            if let Err(e) = hold(w, i, seq, u, now) {
                                failed = Some(e);
                                break;
                            }
                        }
                        None => {}
                    },
                    _ => {}
                }
            }
            cn.cpu.recycle(evs);
        }
        if let Some(e) = failed {
            // The run stops here: the CPU goes back into the world as it is.
            ctx.world().cpus[id] = Some(cn);
            return Err(e);
        }
        for (t, tag) in planned {
            if let Err(e) = ctx.schedule_at(t, ctx.me(), Msg::Timer(tag)) {
                ctx.world().cpus[id] = Some(cn);
                return Err(e.into());
            }
        }
        let r = cn.cpu.rearm(ctx, CPU_TAG);
        ctx.world().cpus[id] = Some(cn);
        r?;
        if sent {
            arm(ctx)?;
        }
        Ok(())
    }
}

impl Component<Msg, ControlWorld> for Node {
    fn name(&self) -> &str {
        &self.name
    }
    fn handle(&mut self, msg: Msg, ctx: &mut Context<'_, Msg, ControlWorld>) -> HandlerResult {
        let now = ctx.now();
        match msg {
            Msg::Timer(CPU_TAG) => {
                let id = self.id as usize;
                if let Some(cn) = ctx.world().cpus.get_mut(id).and_then(Option::as_mut) {
                    cn.cpu.timer_fired();
                }
                self.drive_cpu(ctx)?;
            }
            Msg::Timer(tag) => {
                let i = tag as usize;
                check(ctx.world(), i, now)?;
                let w = ctx.world();
                let clock = w
                    .cpus
                    .get(self.id as usize)
                    .and_then(Option::as_ref)
                    .map(|cn| cn.cpu.kernel.clock());
                // A rule that plans at the read (PBASC) releases the check for the local
                // instant it planned (the clock's reading now for the first).
                let at_read = plans_at_read(w, i);
                let local = match clock.filter(|_| at_read) {
                    Some(c) => take_planned_local(w, i).unwrap_or_else(|| c.local_at(now)),
                    None => 0,
                };
                let role = TaskRole::Sampler(i);
                let on_cpu = self.runs(w, role);
                if on_cpu {
                    self.release(ctx, role, Work::Check { local })?;
                } else {
                    // No CPU: read, decide and send at the check instant.
                    let w = ctx.world();
                    if let Some(r) = take_reading(w, i, now)? {
                        let interval = r.interval;
                        post_sample(w, i, now, r, now);
                        arm(ctx)?;
                        let w = ctx.world();
                        let next = interval
                            .and_then(|d| plan_at_read(w, None, i, local, d, now, self.end));
                        if let Some(next) = next {
                            ctx.schedule_at(next, ctx.me(), Msg::Timer(tag))?;
                        }
                    }
                }
                if at_read {
                    // The next check was planned at the read.
                    return Ok(());
                }
                let w = ctx.world();
                let lp = &mut w.loops[i];
                if lp.k == 0 {
                    lp.local0 = clock.map_or(0, |c| c.local_at(now));
                }
                lp.k += 1;
                // k * period from integers: the grid never drifts. With a CPU the grid is the
                // node's local clock's: check k at the local instant L(first check) + k period,
                // at the first simulated nanosecond the clock shows it (never before now).
                // Checks happen at t < T: a sample at the end instant could change nothing.
                let end = self.end;
                let next = lp.period.checked_mul(lp.k).and_then(|d| match clock {
                    None => Some(SimTime::ZERO + d),
                    Some(c) => c
                        .sim_at(lp.local0 + d.as_nanos() as i128)
                        .map(|t| t.max(now)),
                });
                if let Some(next) = next.filter(|t| *t < end) {
                    ctx.schedule_at(next, ctx.me(), Msg::Timer(tag))?;
                }
            }
            Msg::Net(NetEvent::Delivered { id, .. }) => {
                let w = ctx.world();
                let payload = w.payloads.remove(&id);
                // Receipt by the network interface is counted at delivery.
                if let Some(p) = &payload {
                    received(w, p, now);
                }
                // A node with `net_rx`: the software gets the packet when the handler ends.
                if payload.is_some()
                    && let Some(cn) = w.cpus.get_mut(self.id as usize).and_then(Option::as_mut)
                    && cn.has_net_rx()
                {
                    cn.rx.extend(payload);
                    cn.cpu.kernel.interrupt(now, NET_RX)?;
                    self.drive_cpu(ctx)?;
                    return Ok(());
                }
                match payload {
                    Some(Payload::Sample { lp: i, seq, at, y }) => {
                        if !accept(ctx.world(), i, seq) {
                            ctx.world().give(y);
                            return Ok(());
                        }
                        let role = TaskRole::Controller(i);
                        if self.runs(ctx.world(), role) {
                            let work = Work::Sample { lp: i, seq, at, y };
                            self.release(ctx, role, work)?;
                        } else {
                            // No CPU: compute and send at once.
                            let w = ctx.world();
                            let u = answer(w, i, seq, at, &y, now)?;
                            w.give(y);
                            post_control(w, i, seq, u, now);
                            arm(ctx)?;
                        }
                    }
                    Some(Payload::Control { lp: i, seq, u }) => {
                        hold(ctx.world(), i, seq, u, now)?;
                    }
                    None => {}
                }
            }
            Msg::Net(NetEvent::Dropped { id, .. }) => {
                let w = ctx.world();
                if let Some(p) = w.payloads.remove(&id) {
                    lost(w, p);
                }
            }
            Msg::NetPoll => {}
        }
        Ok(())
    }
}

/// The component id of network node `node` in a control run (0 is the network driver, 1 the
/// logger, then one component per endpoint node in node-id order).
pub fn node_component(node: NodeId) -> ComponentId {
    ComponentId(2 + node)
}
