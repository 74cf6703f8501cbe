//! The glue between the kernel and the domain modules: the only place where kernel handlers meet
//! plants, control components and networks.
//!
//! Every kind of run uses the same message type [`Msg`] and the same network driver:
//! a sans-IO [`Network`] lives in the world inside a [`NetHost`]; whoever sends a packet calls
//! [`NetHost::send`] and then [`arm`] so that exactly one `NetPoll` event is pending at the
//! network's next deadline. The [`NetDriver`] component polls the network at that instant and
//! forwards each outcome to the component of the receiving node (for a delivery) or of the
//! sending node (for a drop, which names it). A model with traffic sources of its own
//! ([`Network::has_own_sources`]) also drops packets no component sent; for such a model the
//! host remembers which packets went through [`NetHost::send`] and forwards only their drops.

pub mod control_loop;
pub mod cpu;
pub mod oscillator;

use crate::kernel::{Component, ComponentId, Context, Handle, HandlerResult};
use crate::net::{NetEvent, Network, PacketId, SendRequest};
use crate::time::SimTime;
use std::collections::VecDeque;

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
    /// The packets handed to [`NetHost::send`] and not yet delivered or dropped, kept only
    /// for a model with traffic sources of its own: a drop goes to the node that sent the
    /// packet through the host, never to an endpoint for a packet its node's traffic source
    /// made. Without such sources every packet came through the host and a drop goes to the
    /// node it names.
    sent: Option<IdMap<()>>,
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
        let sent = net.has_own_sources().then(IdMap::default);
        NetHost {
            sent,
            net,
            poll: None,
            driver,
            endpoints,
            scratch: Vec::new(),
            targets: Vec::new(),
        }
    }

    /// Hands a packet to the network; call [`arm`] afterwards.
    pub fn send(&mut self, now: SimTime, req: SendRequest) -> PacketId {
        let id = self.net.send(now, req);
        if let Some(sent) = &mut self.sent {
            sent.insert(id, ());
        }
        id
    }
}

/// A map keyed by packet id, looked up and removed by key only (never iterated, so its order
/// cannot reach an output). Packet ids grow by one per send and packets mostly leave in the
/// order they came, so the entries live in a ring indexed by `id − base` (an insert is a
/// push, a remove a take and a trim of the front); an id more than [`IdMap::RING`] past the
/// oldest entry (a packet stuck in a queue while thousands pass) goes to a hash map instead,
/// so memory stays bounded by the entries held plus the ring.
pub struct IdMap<V> {
    /// Id of `ring[0]`.
    base: PacketId,
    ring: VecDeque<Option<V>>,
    /// Entries outside the ring's window.
    overflow: crate::hash::IntMap<PacketId, V>,
}

impl<V> Default for IdMap<V> {
    fn default() -> Self {
        IdMap {
            base: 0,
            ring: VecDeque::new(),
            overflow: Default::default(),
        }
    }
}

impl<V> IdMap<V> {
    /// The widest window of ids the ring covers.
    pub const RING: u64 = 1 << 16;

    /// Adds (or replaces) the entry of `id`.
    pub fn insert(&mut self, id: PacketId, v: V) {
        if !self.overflow.is_empty() {
            self.overflow.remove(&id);
        }
        if self.ring.is_empty() {
            self.base = id;
        }
        match id.checked_sub(self.base) {
            Some(off) if off < Self::RING => {
                let off = off as usize;
                while self.ring.len() <= off {
                    self.ring.push_back(None);
                }
                self.ring[off] = Some(v);
            }
            _ => {
                self.overflow.insert(id, v);
            }
        }
    }

    /// Removes and returns the entry of `id`.
    pub fn remove(&mut self, id: &PacketId) -> Option<V> {
        let in_ring = id
            .checked_sub(self.base)
            .filter(|off| *off < self.ring.len() as u64);
        let Some(off) = in_ring else {
            return self.overflow.remove(id);
        };
        let v = self.ring[off as usize].take();
        while matches!(self.ring.front(), Some(None)) {
            self.ring.pop_front();
            self.base += 1;
        }
        v
    }

    /// Whether `id` has an entry.
    pub fn contains_key(&self, id: &PacketId) -> bool {
        match id.checked_sub(self.base) {
            Some(off) if off < self.ring.len() as u64 => self.ring[off as usize].is_some(),
            _ => self.overflow.contains_key(id),
        }
    }
}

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
                    if let Some(sent) = &mut host.sent {
                        sent.remove(&id);
                    }
                    Some(dst)
                }
                NetEvent::Dropped { id, src, .. } => match &mut host.sent {
                    Some(sent) => sent.remove(&id).map(|()| src),
                    None => Some(src),
                },
            };
            if let Some(target) =
                node.and_then(|n| host.endpoints.get(n as usize).copied().flatten())
            {
                targets.push((target, *ev));
            }
        }
        host.scratch = out;
        for &(target, ev) in &targets {
            ctx.post(target, Msg::Net(ev))?;
        }
        let quiet = targets.is_empty();
        ctx.world().net_host().targets = targets;
        if quiet {
            // No node hears of this poll: until the next event of anyone else, the network
            // only talks to itself, so it runs ahead without a kernel event per step.
            let before = ctx.quiet_until();
            ctx.world().net_host().net.advance_quiet(before);
        }
        arm(ctx)
    }
}

#[cfg(test)]
mod tests {
    use super::IdMap;
    use std::collections::BTreeMap;

    /// The ring-backed map against a `BTreeMap` under a pseudo-random mix of in-order sends,
    /// out-of-order removals, a packet held back while more than `RING` others pass, and
    /// removals of absent ids.
    #[test]
    fn id_map_agrees_with_a_btree_map() {
        let mut m: IdMap<u64> = IdMap::default();
        let mut model: BTreeMap<u64, u64> = BTreeMap::new();
        let mut x: u64 = 0x2545_F491_4F6C_DD1D;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let mut id = 5u64;
        let held = 5u64;
        m.insert(held, 1);
        model.insert(held, 1);
        for step in 0..400_000u64 {
            let r = next();
            if r % 3 != 0 {
                id += 1 + (r >> 60) % 3;
                m.insert(id, step);
                model.insert(id, step);
            } else if let Some(&k) = model
                .keys()
                .nth(((r >> 8) % 4) as usize)
                .filter(|k| **k != held)
            {
                assert_eq!(m.remove(&k), model.remove(&k), "remove {k}");
            }
            if r % 97 == 0 {
                let absent = id + 10;
                assert_eq!(m.remove(&absent), None);
                assert!(!m.contains_key(&absent));
            }
        }
        assert!(
            id - held > IdMap::<u64>::RING,
            "the held packet spans the ring"
        );
        for (k, v) in &model {
            assert!(m.contains_key(k));
            assert_eq!(m.remove(k), Some(*v), "drain {k}");
        }
        assert!(m.ring.is_empty() && m.overflow.is_empty());
    }
}
