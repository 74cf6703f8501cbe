//! The controller node: drops stale samples (A5), solves (20) + (27) and replies, for one loop
//! or, shared, several.

use super::*;

/// A controller job between its release and its end.
pub(super) struct ControllerJob {
    pub(super) sample: SamplePacket,
    pub(super) reply: Option<ReplyPacket>,
}

/// A controller node: the networked controller H_c (27) with its scattering (20) and A5, for
/// one plant (node 1 of a classic scenario) or several (`[loops] controller = "shared"`), each
/// with its own H_c instance and its own A5 filter.
///
/// Without a CPU a sample is filtered (A5), answered and the reply sent on delivery. With a CPU,
/// a delivered sample first runs the receive handler [`NET_RX`] (if the CPU has one); when it
/// ends, A5 filters the sample and a job of the `controller` task ([`LOOP_TASK`]) is released
/// for it; (20) + (27) are computed, with `r_c` at that instant, when its [`ACTION_COMPUTE`]
/// segment ends, and the reply leaves when its [`ACTION_SEND`] segment ends. A shared controller
/// runs one job per sample, whatever its loop, on its one CPU (first released, first served at
/// equal priority).
pub struct ControllerNode {
    /// Its node id (where its CPU is among the world's, when it has one).
    pub(super) node: NodeId,
    /// The loops it serves: `(address, H_c, A5 filter)`, indexed through `slot`.
    pub(super) served: Vec<Served>,
    /// `slot[loop index]`: position in `served`.
    pub(super) slot: Vec<Option<usize>>,
    /// The bias schedule r_c(t) (the same for every loop).
    pub bias: BiasSchedule,
    /// Delivered samples waiting for the receive handler.
    pub(super) rx: VecDeque<SamplePacket>,
    /// Accepted samples waiting for their job number.
    pub(super) releasing: VecDeque<SamplePacket>,
    pub(super) jobs: BTreeMap<JobId, ControllerJob>,
}

/// One loop served by a controller node.
pub(super) struct Served {
    pub(super) addr: LoopAddress,
    pub(super) ctrl: NetworkedController,
    pub(super) filter: SeqFilter,
}

impl ControllerNode {
    /// Controller node `node` (its CPU, when it has one, is the world's CPU of that node),
    /// serving the loops `(address, H_c)` with `bias`; each loop gets a fresh A5
    /// filter.
    pub fn new(
        node: NodeId,
        loops: Vec<(LoopAddress, NetworkedController)>,
        bias: BiasSchedule,
    ) -> Self {
        let mut slot = Vec::new();
        let served: Vec<Served> = loops
            .into_iter()
            .enumerate()
            .map(|(i, (addr, ctrl))| {
                if slot.len() <= addr.index {
                    slot.resize(addr.index + 1, None);
                }
                slot[addr.index] = Some(i);
                Served {
                    addr,
                    ctrl,
                    filter: SeqFilter::new(),
                }
            })
            .collect();
        ControllerNode {
            node,
            served,
            slot,
            bias,
            rx: VecDeque::new(),
            releasing: VecDeque::new(),
            jobs: BTreeMap::new(),
        }
    }

    pub(super) fn served(&mut self, lp: usize) -> Option<&mut Served> {
        let i = self.slot.get(lp).copied().flatten()?;
        self.served.get_mut(i)
    }

    /// A5; `true` if the sample is fresh (a sample of a loop this node does not serve is not).
    pub(super) fn accept(
        &mut self,
        ctx: &mut Context<'_, Msg, ControlWorld>,
        p: &SamplePacket,
    ) -> bool {
        let Some(sv) = self.served(p.lp) else {
            return false;
        };
        if sv.filter.accept(p.seq) {
            return true;
        }
        ctx.world().pbasc.loops[p.lp].counters.samples_dropped_stale += 1;
        false
    }

    /// (20) + (27) at now.
    pub(super) fn compute(
        &mut self,
        ctx: &mut Context<'_, Msg, ControlWorld>,
        p: &SamplePacket,
    ) -> Option<ReplyPacket> {
        let now = ctx.now();
        let i = self.slot.get(p.lp).copied().flatten()?;
        let ctrl = &self.served[i].ctrl;
        let r_c = self.bias.at(now, ctrl.len());
        let reply = ctrl.reply(&p.u_p, &r_c);
        ctx.world().pbasc.loops[p.lp]
            .energy
            .controller_exchange(&p.u_p, &reply, p.weight);
        Some(ReplyPacket {
            lp: p.lp,
            seq: p.seq,
            v_c: reply.v_c,
        })
    }

    pub(super) fn send_reply(
        &mut self,
        ctx: &mut Context<'_, Msg, ControlWorld>,
        r: ReplyPacket,
    ) -> HandlerResult {
        let now = ctx.now();
        let Some(sv) = self.served(r.lp) else {
            return Ok(());
        };
        let (a, n) = (sv.addr, sv.ctrl.len());
        let w = ctx.world();
        let id = w.host.send(
            now,
            SendRequest {
                src: a.controller,
                dst: Destination::Node(a.plant),
                flow: a.replies_flow,
                bytes: reply_bytes(n),
            },
        );
        w.pbasc.loops[a.index].counters.replies_sent += 1;
        w.pbasc.reply_payloads.insert(id, r);
        arm(ctx)
    }

    pub(super) fn reply_dropped(ctx: &mut Context<'_, Msg, ControlWorld>, id: PacketId) {
        let w = ctx.world();
        if let Some(r) = w.pbasc.reply_payloads.remove(&id) {
            w.pbasc.loops[r.lp].counters.replies_lost += 1;
        }
    }

    /// A sample reached the controller's software: A5, then a job for it.
    pub(super) fn receive(
        &mut self,
        ctx: &mut Context<'_, Msg, ControlWorld>,
        p: SamplePacket,
    ) -> HandlerResult {
        if !self.accept(ctx, &p) {
            return Ok(());
        }
        let now = ctx.now();
        if let Some(cpu) = CpuSlot(self.node).of(ctx.world()) {
            self.releasing.push_back(p);
            cpu.kernel.release(now, LOOP_TASK)?;
        }
        Ok(())
    }

    pub(super) fn on_cpu_event(
        &mut self,
        ev: NodeEvent,
        ctx: &mut Context<'_, Msg, ControlWorld>,
    ) -> HandlerResult {
        let now = ctx.now();
        match ev {
            NodeEvent::HandlerDone {
                handler: NET_RX, ..
            } => {
                if let Some(p) = self.rx.pop_front() {
                    self.receive(ctx, p)?;
                }
            }
            NodeEvent::JobReleased {
                task: LOOP_TASK,
                job,
                ..
            } => {
                if let Some(sample) = self.releasing.pop_front() {
                    self.jobs.insert(
                        job,
                        ControllerJob {
                            sample,
                            reply: None,
                        },
                    );
                    if let Some(cpu) = CpuSlot(self.node).of(ctx.world()) {
                        cpu.mark_input(LOOP_TASK, job, now);
                    }
                }
            }
            NodeEvent::ReleaseSkipped {
                task: LOOP_TASK, ..
            } => {
                self.releasing.pop_front();
            }
            NodeEvent::SegmentDone {
                task: LOOP_TASK,
                job,
                action_tag,
                ..
            } => match action_tag {
                ACTION_COMPUTE => {
                    if let Some(mut j) = self.jobs.remove(&job) {
                        j.reply = self.compute(ctx, &j.sample);
                        self.jobs.insert(job, j);
                    }
                }
                ACTION_SEND => {
                    if let Some(r) = self.jobs.get_mut(&job).and_then(|j| j.reply.take()) {
                        self.send_reply(ctx, r)?;
                        if let Some(cpu) = CpuSlot(self.node).of(ctx.world()) {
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
            }
            | NodeEvent::JobAborted {
                task: LOOP_TASK,
                job,
                ..
            } => {
                self.jobs.remove(&job);
                if let Some(cpu) = CpuSlot(self.node).of(ctx.world()) {
                    cpu.forget(LOOP_TASK, job);
                }
            }
            _ => {}
        }
        Ok(())
    }

    pub(super) fn run_cpu(&mut self, ctx: &mut Context<'_, Msg, ControlWorld>) -> HandlerResult {
        if !drain_cpu(self, ctx, CpuSlot(self.node), Self::on_cpu_event)? {
            return Ok(());
        }
        rearm_cpu(ctx, CpuSlot(self.node))
    }
}

impl ControllerNode {
    /// Handles one event of the node.
    pub(super) fn handle(
        &mut self,
        msg: Msg,
        ctx: &mut Context<'_, Msg, ControlWorld>,
    ) -> HandlerResult {
        let now = ctx.now();
        match msg {
            Msg::Net(NetEvent::Delivered { id, .. }) => {
                let w = ctx.world();
                let Some(p) = w.pbasc.sample_payloads.remove(&id) else {
                    return Ok(());
                };
                w.pbasc.loops[p.lp].counters.samples_received += 1;
                match CpuSlot(self.node).of(w) {
                    None => {
                        if self.accept(ctx, &p)
                            && let Some(r) = self.compute(ctx, &p)
                        {
                            self.send_reply(ctx, r)?;
                        }
                        return Ok(());
                    }
                    Some(cpu) if cpu.kernel.handler_count() > NET_RX as usize => {
                        self.rx.push_back(p);
                        cpu.kernel.interrupt(now, NET_RX)?;
                    }
                    Some(_) => self.receive(ctx, p)?,
                }
            }
            Msg::Net(NetEvent::Dropped { id, .. }) => Self::reply_dropped(ctx, id),
            Msg::Timer(_) => match CpuSlot(self.node).of(ctx.world()) {
                Some(cpu) => cpu.timer_fired(),
                None => return Ok(()),
            },
            Msg::NetPoll => return Ok(()),
        }
        self.run_cpu(ctx)
    }
}
