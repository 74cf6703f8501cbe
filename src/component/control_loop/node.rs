//! The loop endpoints: one component per network node that carries plants or controllers,
//! with or without a node CPU.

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
    /// The node's part in PBASC loops, if it is a PBASC plant or controller: it then handles
    /// every event of the node.
    pub pbasc: Option<pbasc::Endpoint>,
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
}

/// What a job of a loop task carries between its segments.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Work {
    /// A sampler check, not read yet.
    Check,
    /// A sampler check read at `at`: `Some(y)` if the rule sends it.
    Read(SimTime, Option<Vec<f64>>),
    /// A sample for the controller, not computed yet.
    Sample { seq: u64, at: SimTime, y: Vec<f64> },
    /// A control computed, not sent yet.
    Control { seq: u64, u: Vec<f64> },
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
        self.roles
            .iter()
            .position(|r| *r == role)
            .map(|t| t as TaskId)
    }
}

/// At a sampler check of loop `i`: the plant is advanced to `now`, the check counted, and
/// `on_missing = "zero"` applied.
pub(super) fn begin_check(w: &mut ControlWorld, i: usize, now: SimTime) {
    let lp = &mut w.loops[i];
    lp.advance_to(now);
    lp.counters.checks += 1;
    if lp.on_missing == OnMissing::Zero && lp.seq_applied < lp.seq_sent {
        lp.u.iter_mut().for_each(|u| *u = 0.0);
        lp.counters.zeroed += 1;
    }
}

/// Reads y of loop `i` at `now`; `Some(y)` if its sampling rule sends it.
pub(super) fn read(w: &mut ControlWorld, i: usize, now: SimTime) -> Option<Vec<f64>> {
    let mut y = w.vec();
    let lp = &mut w.loops[i];
    lp.advance_to(now);
    lp.y_into(&mut y);
    if let Some(n) = lp.noise.as_mut() {
        for (yj, s) in y.iter_mut().zip(&n.std) {
            let xi: f64 = StandardNormal.sample(&mut n.stream);
            *yj += s * xi;
        }
    }
    if lp.trigger.check(&y) {
        Some(y)
    } else {
        w.give(y);
        None
    }
}

/// Sends the sample `y` of loop `i`, read at `at`, now.
pub(super) fn send_sample(w: &mut ControlWorld, i: usize, at: SimTime, y: Vec<f64>, now: SimTime) {
    let lp = &mut w.loops[i];
    lp.seq_sent += 1;
    lp.counters.samples_sent += 1;
    let seq = lp.seq_sent;
    lp.samples.push(SampleRecord {
        seq,
        sampled: at,
        received: None,
        applied: None,
    });
    let a = lp.addr;
    let id = w.host.send(
        now,
        SendRequest {
            src: a.plant,
            dst: Destination::Node(a.controller),
            flow: a.samples,
            bytes: a.sample_bytes,
        },
    );
    w.payloads.insert(id, Payload::Sample { lp: i, seq, at, y });
}

/// The control law of loop `i` on the sample `seq` taken at `at`, with the reference at `now`.
/// Fails only with an external law (its error, or a non-finite control).
pub(super) fn compute(
    w: &mut ControlWorld,
    i: usize,
    at: SimTime,
    y: &[f64],
    now: SimTime,
) -> Result<Vec<f64>, ControllerFailed> {
    let mut u = w.vec();
    let mut r = w.vec();
    let lp = &mut w.loops[i];
    r.extend(lp.refs.iter().map(|t| t.value_at_ns(now.as_nanos())));
    let h = match (lp.actual_interval, lp.last_computed) {
        (true, Some(prev)) if at > prev => (at - prev).as_secs_f64(),
        _ => lp.period.as_secs_f64(),
    };
    lp.last_computed = Some(lp.last_computed.map_or(at, |p| p.max(at)));
    // One entry per plant input (a built-in law's `controls()`, checked equal when it was
    // built).
    u.resize(lp.u.len(), 0.0);
    let outcome = match &mut lp.law {
        Law::Builtin(law) => {
            law.compute(y, &r, h, &mut u);
            Ok(())
        }
        Law::External(law) => {
            law.compute(now.as_secs_f64(), y, &r, h, &mut u)
                .and_then(|()| match u.iter().position(|v| !v.is_finite()) {
                    Some(j) => Err(Box::new(NotFiniteControl {
                        index: j + 1,
                        value: u[j],
                    }) as ExternalLawError),
                    None => Ok(()),
                })
        }
    };
    let failed = outcome.err().map(|source| ControllerFailed {
        loop_name: lp.name.clone(),
        time: now,
        source,
    });
    w.give(r);
    match failed {
        Some(e) => Err(e),
        None => Ok(u),
    }
}

/// Sends the control `u` of loop `i`, answering sample `seq`, now.
pub(super) fn send_control(w: &mut ControlWorld, i: usize, seq: u64, u: Vec<f64>, now: SimTime) {
    let lp = &mut w.loops[i];
    lp.counters.controls_sent += 1;
    let a = lp.addr;
    let id = w.host.send(
        now,
        SendRequest {
            src: a.controller,
            dst: Destination::Node(a.plant),
            flow: a.controls,
            bytes: a.control_bytes,
        },
    );
    w.payloads.insert(id, Payload::Control { lp: i, seq, u });
}

/// The hold of loop `i` takes the control `u` answering sample `seq` at `now` (the plant is
/// advanced to `now` first): applied if newer than the one applied, else counted stale.
pub(super) fn apply_control(w: &mut ControlWorld, i: usize, seq: u64, u: Vec<f64>, now: SimTime) {
    let lp = &mut w.loops[i];
    lp.advance_to(now);
    if seq > lp.seq_applied {
        lp.u.copy_from_slice(&u);
        lp.seq_applied = seq;
        lp.counters.controls_applied += 1;
        if let Some(rec) = lp.samples.get_mut(seq as usize - 1) {
            rec.applied = Some(now);
        }
    } else {
        lp.counters.controls_stale += 1;
    }
    w.give(u);
}

impl Node {
    /// Releases a job of `role`'s task carrying `work` on this node's CPU, if it has that task;
    /// gives `work` back otherwise.
    pub(super) fn release(
        &self,
        ctx: &mut Context<'_, Msg, ControlWorld>,
        role: TaskRole,
        work: Work,
    ) -> Result<Option<Work>, Box<dyn std::error::Error + Send + Sync>> {
        let now = ctx.now();
        let id = self.id as usize;
        let Some(cn) = ctx.world().cpus.get_mut(id).and_then(Option::as_mut) else {
            return Ok(Some(work));
        };
        let Some(task) = cn.task_of(role) else {
            return Ok(Some(work));
        };
        cn.queued[task as usize].push_back(work);
        cn.cpu.kernel.release(now, task)?;
        self.drive_cpu(ctx)?;
        Ok(None)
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
                            cn.cpu.mark_input(task, job, now);
                            cn.jobs.insert((task, job), work);
                        }
                    }
                    NodeEvent::ReleaseSkipped { task, .. } => {
                        // The work of a skipped release is dropped (a sample not computed).
                        if let Some(q) = cn.queued.get_mut(task as usize) {
                            q.pop_front();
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
                            (TaskRole::Sampler(i), ACTION_READ, Some(Work::Check)) => {
                                Some(Work::Read(now, read(w, i, now)))
                            }
                            (TaskRole::Sampler(i), ACTION_SEND, Some(Work::Read(at, y))) => {
                                if let Some(y) = y {
                                    send_sample(w, i, at, y, now);
                                    sent = true;
                                }
                                cn.cpu.mark_output(task, job, now);
                                None
                            }
                            (
                                TaskRole::Controller(i),
                                ACTION_COMPUTE,
                                Some(Work::Sample { seq, at, y }),
                            ) => match compute(w, i, at, &y, now) {
                                Ok(u) => Some(Work::Control { seq, u }),
                                Err(e) => {
                                    failed = Some(e.into());
                                    break;
                                }
                            },
                            (
                                TaskRole::Controller(i),
                                ACTION_SEND,
                                Some(Work::Control { seq, u }),
                            ) => {
                                send_control(w, i, seq, u, now);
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
                    NodeEvent::JobAborted { task, job, .. } => {
                        cn.jobs.remove(&(task, job));
                        cn.cpu.forget(task, job);
                    }
                    NodeEvent::JobFinished { task, job, .. } => {
                        cn.jobs.remove(&(task, job));
                    }
                    NodeEvent::HandlerDone {
                        handler: NET_RX, ..
                    } => match cn.rx.pop_front() {
                        // The sample reaches the software: its controller job is released.
                        Some(Payload::Sample { lp: i, seq, at, y }) => {
                            let Some(task) = cn.task_of(TaskRole::Controller(i)) else {
                                w.give(y);
                                continue;
                            };
                            cn.queued[task as usize].push_back(Work::Sample { seq, at, y });
                            if let Err(e) = cn.cpu.kernel.release(now, task) {
                                failed = Some(e.into());
                                break;
                            }
                        }
                        Some(Payload::Control { lp: i, seq, u }) => {
                            apply_control(w, i, seq, u, now);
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
        if let Some(ep) = self.pbasc.as_mut() {
            return ep.handle(msg, ctx);
        }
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
                begin_check(ctx.world(), i, now);
                if let Some(Work::Check) = self.release(ctx, TaskRole::Sampler(i), Work::Check)? {
                    // No CPU: read, decide and send at the check instant.
                    let w = ctx.world();
                    if let Some(y) = read(w, i, now) {
                        send_sample(w, i, now, y, now);
                        arm(ctx)?;
                    }
                }
                let w = ctx.world();
                let clock = w
                    .cpus
                    .get(self.id as usize)
                    .and_then(Option::as_ref)
                    .map(|cn| cn.cpu.kernel.clock());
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
                match &payload {
                    Some(Payload::Sample { lp: i, seq, .. }) => {
                        let lp = &mut w.loops[*i];
                        lp.counters.samples_received += 1;
                        if let Some(rec) = lp.samples.get_mut(*seq as usize - 1) {
                            rec.received = Some(now);
                        }
                    }
                    Some(Payload::Control { lp: i, .. }) => {
                        w.loops[*i].counters.controls_received += 1;
                    }
                    None => {}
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
                        let work = Work::Sample { seq, at, y };
                        if let Some(Work::Sample { seq, at, y }) =
                            self.release(ctx, TaskRole::Controller(i), work)?
                        {
                            // No CPU: compute and send at once.
                            let w = ctx.world();
                            let u = compute(w, i, at, &y, now)?;
                            w.give(y);
                            send_control(w, i, seq, u, now);
                            arm(ctx)?;
                        }
                    }
                    Some(Payload::Control { lp: i, seq, u }) => {
                        apply_control(ctx.world(), i, seq, u, now);
                    }
                    None => {}
                }
            }
            Msg::Net(NetEvent::Dropped { id, .. }) => {
                let w = ctx.world();
                match w.payloads.remove(&id) {
                    Some(Payload::Sample { lp, y, .. }) => {
                        w.loops[lp].counters.samples_lost += 1;
                        w.give(y);
                    }
                    Some(Payload::Control { lp, u, .. }) => {
                        w.loops[lp].counters.controls_lost += 1;
                        w.give(u);
                    }
                    None => {}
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
