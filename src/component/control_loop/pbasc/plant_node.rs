//! The plant node: sampler (policy and VPS) and actuator (VPH and the A5/A6 receiver).

use super::*;

/// A sampler job between its release and its end.
pub(super) struct SamplerJob {
    /// The local-clock instant it was released for.
    pub(super) release_local: i128,
    /// Set by the read, taken by the send.
    pub(super) sample: Option<SamplePacket>,
    pub(super) read: bool,
}

/// A plant node: sensor (sampler + VPS) and actuator (VPH) of one remote system.
///
/// Without a CPU every action is instantaneous: the sample is read and sent at the sampling
/// instant, a reply is applied on delivery. With a CPU (`docs/node-kernels.md`, "PBASC on node
/// kernels") the sampling instant releases a job of the `sampler` task ([`LOOP_TASK`]); the
/// plant is sampled, `T_i` chosen and `u_p[i]` formed when its [`ACTION_READ`] segment ends, and
/// the packet leaves when its [`ACTION_SEND`] segment ends. The next sampling instant is the
/// local-clock instant of this release plus `T_i` (a timer by the plant's clock; if it is already
/// past at the read, the next job is released at once). A reply is applied when the receive
/// handler [`NET_RX`] ends (on delivery if the CPU has none).
pub struct PlantNode {
    /// Its loop's addresses.
    pub addr: LoopAddress,
    /// The sampling policy (Γ_d or FSP).
    pub policy: Box<dyn SamplingPolicy>,
    /// Index of the next sample.
    pub i: u64,
    /// `T_{i-1}`.
    pub t_prev: SimDuration,
    /// End of the run: sampling instants are in `[0, end)`.
    pub end: SimTime,
    /// Local instant of the pending sampling timer.
    pub(super) next_local: Option<i128>,
    /// Local instant of the release being made.
    pub(super) releasing: Option<i128>,
    /// The next sampling timer, scheduled when the handler ends (after the sends).
    pub(super) next_sample: Option<(SimTime, i128)>,
    pub(super) jobs: BTreeMap<JobId, SamplerJob>,
    /// Replies waiting for the receive handler.
    pub(super) rx: VecDeque<PacketId>,
}

impl PlantNode {
    /// The plant node of the loop at `addr`; it has a CPU when the world has one for node
    /// `addr.plant`. The first sampling instant (`Msg::Timer(TIMER_SAMPLE)`)
    /// is scheduled by the caller.
    pub fn new(addr: LoopAddress, policy: Box<dyn SamplingPolicy>, end: SimTime) -> Self {
        PlantNode {
            addr,
            policy,
            i: 0,
            t_prev: SimDuration::ZERO,
            end,
            next_local: None,
            releasing: None,
            next_sample: None,
            jobs: BTreeMap::new(),
            rx: VecDeque::new(),
        }
    }

    /// Samples the plant at `now`: A6/VPH (26), Γ_d or FSP, VPS (25), energy bookkeeping.
    pub(super) fn read_sample(
        &mut self,
        ctx: &mut Context<'_, Msg, ControlWorld>,
    ) -> Result<SamplePacket, Box<dyn std::error::Error + Send + Sync>> {
        let now = ctx.now();
        let i = self.i;
        let lp = self.addr.index;
        let w = &mut ctx.world().pbasc.loops[lp];
        let n = w.plant.system().dof();
        let x = w.plant.state().clone();
        let q = DVector::from_column_slice(&x.as_slice()[..n]);
        let qd = DVector::from_column_slice(&x.as_slice()[n..2 * n]);
        let traj = w.reference.traj.sample(now.as_secs_f64());
        let (e, s) = tracking(&q, &qd, &traj, &w.reference.lambda);
        // A6 / VPH (26): close the period [t_{i-1}, t_i) and decide what is held from t_i.
        if i >= 1 {
            let held = w.receiver.at_sample(now).clone();
            // Through `system_mut` only on a change: an untouched system lets the next ODE
            // segment start from the right-hand side the last one ended with.
            if !crate::ode::same_bits(w.plant.system().v_cd.as_slice(), held.as_slice()) {
                w.plant.system_mut().v_cd.copy_from(&held);
            }
            w.energy.hold_changed(now, &held);
        }
        // Γ_d (15)-(16) or FSP: T_i from e(t_i), s(t_i).
        let t_i = self.policy.next_interval(&e, &s);
        if t_i.is_zero() {
            return Err("the sampling policy returned a zero interval".into());
        }
        // VPS (25).
        let sys = w.plant.system();
        let (iu, iq, iv) = (sys.i_up(), sys.i_up_sq(), sys.i_vcd_sq());
        let u_p = if i == 0 {
            vps::first_sample(n)
        } else {
            let integral = DVector::from_column_slice(&x.as_slice()[iu..iu + n]);
            vps::sample(&integral, self.t_prev, t_i)?
        };
        let quad = (i >= 1).then(|| IntervalQuadrature {
            up_sq: x[iq],
            vcd_sq: x[iv],
        });
        w.energy.on_sample(now, quad, &u_p, t_i);
        // Restart the quadratures for [t_i, t_{i+1}].
        {
            let xs = w.plant.state_mut();
            for k in iu..iu + n {
                xs[k] = 0.0;
            }
            xs[iq] = 0.0;
            xs[iv] = 0.0;
        }
        w.samples.push(SampleRow {
            seq: i,
            t: now,
            interval: t_i,
            e_norm: e.norm(),
            s_norm: s.norm(),
            up_norm: u_p.norm(),
            vcd_norm: w.plant.system().v_cd.norm(),
        });
        w.current_interval = t_i;
        w.last_sample = now;
        self.t_prev = t_i;
        self.i += 1;
        Ok(SamplePacket {
            lp,
            seq: i,
            u_p,
            weight: t_i,
        })
    }

    /// Hands a sample to the network.
    pub(super) fn send_sample(
        &mut self,
        ctx: &mut Context<'_, Msg, ControlWorld>,
        p: SamplePacket,
    ) -> HandlerResult {
        let now = ctx.now();
        let a = self.addr;
        let w = ctx.world();
        let n = w.pbasc.loops[a.index].plant.system().dof();
        let id = w.host.send(
            now,
            SendRequest {
                src: a.plant,
                dst: Destination::Node(a.controller),
                flow: a.samples_flow,
                bytes: sample_bytes(n),
            },
        );
        w.pbasc.sample_payloads.insert(id, p);
        w.pbasc.loops[a.index].counters.samples_sent += 1;
        arm(ctx)
    }

    /// A6 on a reply that reached the plant's software.
    pub(super) fn apply_reply(&mut self, ctx: &mut Context<'_, Msg, ControlWorld>, id: PacketId) {
        let now = ctx.now();
        let w = ctx.world();
        let Some(p) = w.pbasc.reply_payloads.remove(&id) else {
            return;
        };
        let w = &mut w.pbasc.loops[p.lp];
        w.counters.replies_received += 1;
        let outcome = w.receiver.on_reply(p.seq, &p.v_c, now);
        if outcome.applies_now() {
            let held = w.receiver.held().clone();
            w.plant.system_mut().v_cd.copy_from(&held);
            w.energy.hold_changed(now, &held);
        }
    }

    pub(super) fn sample_dropped(ctx: &mut Context<'_, Msg, ControlWorld>, id: PacketId) {
        let w = ctx.world();
        if let Some(p) = w.pbasc.sample_payloads.remove(&id) {
            w.pbasc.loops[p.lp].counters.samples_lost += 1;
        }
    }

    /// Plans the sampling instant at local instant `local` (not before now, only inside the run).
    pub(super) fn plan_sample(&mut self, ctx: &mut Context<'_, Msg, ControlWorld>, local: i128) {
        let now = ctx.now();
        let Some(cpu) = CpuSlot(self.addr.plant).of(ctx.world()) else {
            return;
        };
        let Some(t) = cpu.kernel.clock().sim_at(local) else {
            return;
        };
        let t = t.max(now);
        if t < self.end {
            self.next_sample = Some((t, local));
        }
    }

    /// A release dropped, or a job killed, before its read: the next sampling instant is one
    /// interval in force `T_{i-1}` after it.
    pub(super) fn resample_after(
        &mut self,
        ctx: &mut Context<'_, Msg, ControlWorld>,
        local: i128,
    ) -> HandlerResult {
        if self.i == 0 {
            return Err(
                "the first sampler job ended before its sensor read (its deadline is \
                        shorter than its read segment?): no sampling interval is known, \
                        sampling cannot continue"
                    .into(),
            );
        }
        self.plan_sample(ctx, local + self.t_prev.as_nanos() as i128);
        Ok(())
    }

    pub(super) fn on_cpu_event(
        &mut self,
        ev: NodeEvent,
        ctx: &mut Context<'_, Msg, ControlWorld>,
    ) -> HandlerResult {
        let now = ctx.now();
        match ev {
            NodeEvent::JobReleased {
                task: LOOP_TASK,
                job,
                ..
            } => {
                let release_local = self.releasing.take().unwrap_or_default();
                self.jobs.insert(
                    job,
                    SamplerJob {
                        release_local,
                        sample: None,
                        read: false,
                    },
                );
            }
            NodeEvent::ReleaseSkipped {
                task: LOOP_TASK, ..
            } => {
                let local = self.releasing.take().unwrap_or_default();
                self.resample_after(ctx, local)?;
            }
            NodeEvent::SegmentDone {
                task: LOOP_TASK,
                job,
                action_tag,
                ..
            } => match action_tag {
                ACTION_READ => {
                    ctx.world().pbasc.loops[self.addr.index].advance(now)?;
                    let p = self.read_sample(ctx)?;
                    let local = self.jobs.get(&job).map_or(0, |j| j.release_local);
                    self.plan_sample(ctx, local + p.weight.as_nanos() as i128);
                    if let Some(j) = self.jobs.get_mut(&job) {
                        j.sample = Some(p);
                        j.read = true;
                    }
                    if let Some(cpu) = CpuSlot(self.addr.plant).of(ctx.world()) {
                        cpu.mark_input(LOOP_TASK, job, now);
                    }
                }
                ACTION_SEND => {
                    if let Some(p) = self.jobs.get_mut(&job).and_then(|j| j.sample.take()) {
                        self.send_sample(ctx, p)?;
                        if let Some(cpu) = CpuSlot(self.addr.plant).of(ctx.world()) {
                            cpu.mark_output(LOOP_TASK, job, now);
                        }
                    }
                }
                _ => {}
            },
            NodeEvent::JobFinished {
                task: LOOP_TASK,
                job,
                ..
            } => {
                self.jobs.remove(&job);
                if let Some(cpu) = CpuSlot(self.addr.plant).of(ctx.world()) {
                    cpu.forget(LOOP_TASK, job);
                }
            }
            NodeEvent::JobAborted {
                task: LOOP_TASK,
                job,
                ..
            } => {
                if let Some(cpu) = CpuSlot(self.addr.plant).of(ctx.world()) {
                    cpu.forget(LOOP_TASK, job);
                }
                if let Some(j) = self.jobs.remove(&job)
                    && !j.read
                {
                    self.resample_after(ctx, j.release_local)?;
                }
            }
            NodeEvent::HandlerDone {
                handler: NET_RX, ..
            } => {
                if let Some(id) = self.rx.pop_front() {
                    ctx.world().pbasc.loops[self.addr.index].advance(now)?;
                    self.apply_reply(ctx, id);
                }
            }
            _ => {}
        }
        Ok(())
    }

    /// Processes everything the CPU reports at now, then schedules the next sampling instant
    /// and re-arms the CPU timer.
    pub(super) fn run_cpu(&mut self, ctx: &mut Context<'_, Msg, ControlWorld>) -> HandlerResult {
        if !drain_cpu(self, ctx, CpuSlot(self.addr.plant), Self::on_cpu_event)? {
            return Ok(());
        }
        if let Some((t, local)) = self.next_sample.take() {
            ctx.schedule_at(t, ctx.me(), Msg::Timer(TIMER_SAMPLE))?;
            self.next_local = Some(local);
        }
        rearm_cpu(ctx, CpuSlot(self.addr.plant))
    }

    /// The paper's instantaneous node.
    pub(super) fn handle_direct(
        &mut self,
        msg: Msg,
        ctx: &mut Context<'_, Msg, ControlWorld>,
    ) -> HandlerResult {
        match msg {
            Msg::Timer(_) => {
                let now = ctx.now();
                let p = self.read_sample(ctx)?;
                let t_i = p.weight;
                self.send_sample(ctx, p)?;
                if now + t_i < self.end {
                    ctx.schedule_in(t_i, ctx.me(), Msg::Timer(TIMER_SAMPLE))?;
                }
            }
            Msg::Net(NetEvent::Delivered { id, .. }) => self.apply_reply(ctx, id),
            Msg::Net(NetEvent::Dropped { id, .. }) => Self::sample_dropped(ctx, id),
            Msg::NetPoll => {}
        }
        Ok(())
    }
}

impl PlantNode {
    /// Handles one event of the node.
    pub(super) fn handle(
        &mut self,
        msg: Msg,
        ctx: &mut Context<'_, Msg, ControlWorld>,
    ) -> HandlerResult {
        let now = ctx.now();
        let lp = self.addr.index;
        let w = ctx.world();
        // A CPU timer changes the plant only through an action, which advances it first
        // (`on_cpu_event`); not cutting the ODE at every scheduling event keeps it cheap.
        let has_cpu = CpuSlot(self.addr.plant).of(w).is_some();
        if msg != Msg::Timer(TIMER_CPU) || !has_cpu {
            w.pbasc.loops[lp].advance(now)?;
        }
        let known = match msg {
            Msg::Net(NetEvent::Delivered { id, .. }) => w.pbasc.reply_payloads.contains_key(&id),
            _ => false,
        };
        let Some(cpu) = CpuSlot(self.addr.plant).of(w) else {
            return self.handle_direct(msg, ctx);
        };
        match msg {
            Msg::Timer(TIMER_SAMPLE) => {
                let local = cpu.kernel.clock().local_at(now);
                self.releasing = Some(self.next_local.take().unwrap_or(local));
                cpu.kernel.release(now, LOOP_TASK)?;
            }
            Msg::Timer(_) => cpu.timer_fired(),
            Msg::Net(NetEvent::Delivered { id, .. }) => {
                if cpu.kernel.handler_count() > NET_RX as usize {
                    if known {
                        self.rx.push_back(id);
                        cpu.kernel.interrupt(now, NET_RX)?;
                    }
                } else {
                    self.apply_reply(ctx, id);
                }
            }
            Msg::Net(NetEvent::Dropped { id, .. }) => Self::sample_dropped(ctx, id),
            Msg::NetPoll => {}
        }
        self.run_cpu(ctx)
    }
}
