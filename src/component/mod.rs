//! The glue between the kernel and the domain modules: the only place where kernel handlers meet
//! plants, control components and networks.
//!
//! Every kind of run uses the same message type [`Msg`] and the same network driver:
//! a sans-IO [`Network`] lives in the world inside a [`NetHost`]; whoever sends a packet calls
//! [`NetHost::send`] and then [`arm`] so that exactly one `NetPoll` event is pending at the
//! network's next deadline. The [`NetDriver`] component polls the network at that instant and
//! forwards each outcome to the component of the receiving (or sending, for drops) node.

pub mod control_loop;
pub mod cpu;
pub mod oscillator;
pub mod pbasc;

use crate::kernel::{Component, ComponentId, Context, Handle, HandlerResult};
use crate::net::{NetEvent, Network, NodeId, PacketId, SendRequest};
use crate::time::SimTime;

/// The messages of every kairos run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Msg {
    /// A component's own timer; the tag says which.
    Timer(u32),
    /// The network asked to be polled now.
    NetPoll,
    /// An outcome of the network, for the node concerned.
    Net(NetEvent),
}

/// A network and its single pending poll event.
pub struct NetHost {
    /// The model.
    pub net: Box<dyn Network>,
    /// The pending `NetPoll` event, if any.
    poll: Option<(Handle, SimTime)>,
    /// The driver component.
    pub driver: ComponentId,
    /// For each node id, the component that receives its outcomes (`None`: the network's own
    /// traffic sources, whose outcomes are only counted by the model).
    pub endpoints: Vec<Option<ComponentId>>,
    /// Outcomes by packet: for drops, who sent it.
    senders: IdMap<NodeId>,
    scratch: Vec<NetEvent>,
    /// Reused by the driver: the outcomes of one poll with their receivers.
    targets: Vec<(ComponentId, NetEvent)>,
}

impl NetHost {
    /// Wraps a network; `endpoints[node]` receives that node's deliveries.
    pub fn new(
        net: Box<dyn Network>,
        driver: ComponentId,
        endpoints: Vec<Option<ComponentId>>,
    ) -> Self {
        NetHost {
            net,
            poll: None,
            driver,
            endpoints,
            senders: Default::default(),
            scratch: Vec::new(),
            targets: Vec::new(),
        }
    }

    /// Hands a packet to the network; call [`arm`] afterwards.
    pub fn send(&mut self, now: SimTime, req: SendRequest) -> PacketId {
        let id = self.net.send(now, req);
        self.senders.insert(id, req.src);
        id
    }
}

/// A map keyed by packet id, looked up and removed by key only (never iterated, so its order
/// cannot reach an output); a per-packet `BTreeMap` insert and remove was a measurable part of
/// a run.
pub type IdMap<V> = crate::hash::IntMap<PacketId, V>;

/// Worlds that contain a network.
pub trait HasNet {
    /// The network host.
    fn net_host(&mut self) -> &mut NetHost;
}

/// Makes sure one `NetPoll` is pending at the network's next deadline (and none otherwise).
pub fn arm<W: HasNet>(ctx: &mut Context<'_, Msg, W>) -> HandlerResult {
    let now = ctx.now();
    let host = ctx.world().net_host();
    let want = host.net.poll_at().map(|t| t.max(now));
    let have = host.poll.map(|(_, t)| t);
    if want == have {
        return Ok(());
    }
    let driver = host.driver;
    let old = host.poll.take();
    if let Some((h, _)) = old {
        ctx.cancel(h);
    }
    if let Some(t) = want {
        let h = ctx.schedule_at(t, driver, Msg::NetPoll)?;
        ctx.world().net_host().poll = Some((h, t));
    }
    Ok(())
}

/// Polls the network when it asks and forwards outcomes to the nodes' components.
pub struct NetDriver;

impl<W: HasNet> Component<Msg, W> for NetDriver {
    fn name(&self) -> &str {
        "network"
    }
    fn handle(&mut self, msg: Msg, ctx: &mut Context<'_, Msg, W>) -> HandlerResult {
        if msg != Msg::NetPoll {
            return Ok(());
        }
        let now = ctx.now();
        let host = ctx.world().net_host();
        host.poll = None;
        let mut out = std::mem::take(&mut host.scratch);
        out.clear();
        host.net.poll(now, &mut out);
        let mut targets = std::mem::take(&mut host.targets);
        targets.clear();
        for ev in &out {
            let node = match *ev {
                NetEvent::Delivered { id, dst, .. } => {
                    host.senders.remove(&id);
                    Some(dst)
                }
                NetEvent::Dropped { id, .. } => host.senders.remove(&id),
            };
            if let Some(target) =
                node.and_then(|n| host.endpoints.get(n as usize).copied().flatten())
            {
                targets.push((target, *ev));
            }
        }
        host.scratch = out;
        for &(target, ev) in &targets {
            ctx.send(target, Msg::Net(ev))?;
        }
        ctx.world().net_host().targets = targets;
        arm(ctx)
    }
}
