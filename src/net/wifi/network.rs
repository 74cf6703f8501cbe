//! `WifiNetwork`: the medium, every station and the traffic sources as one sans-IO object.
//!
//! It keeps a private agenda (a binary heap keyed by (time, sequence number): equal times run
//! in scheduling order). Per frame it schedules the end of the transmission and, per node that
//! hears it, the arrival and the end of arrival of the signal; per station one access deadline
//! (re-armed, stale entries skipped by generation), one response and one timeout. Backoff is
//! counted arithmetically ([`ChannelAccess`]), never slot by slot.

use super::access::{ChannelAccess, Ifs};
use super::config::WifiConfigError;
use super::config::{CollisionRx, DstName, Fidelity, QueuePolicy, TrafficKind, WifiConfig};
use super::exchange::{Exchange, Response};
use super::log::{Outcome, PacketRecord};
use super::medium::{ArrivalOrder, Geometry, Lock};
use super::phy::{self, Phy, Rate, sizes};
use super::traffic::Source;
use super::txop::{RetryCounter, Txop};
use crate::net::{
    Destination, DropReason, FlowId, FrameKind, FrameRecord, NetEvent, Network, NodeId, PacketId,
    SendRequest,
};
use crate::rng::{Stream, StreamFactory};
use crate::time::{SimDuration, SimTime};
use rand::Rng;
use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap, VecDeque};

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Ev {
    Traffic(u32),
    TxEnd { tx: u32 },
    Arrivals { slot: u32 },
    Respond { node: u32 },
    Timeout { node: u32, generation: u64 },
    ExchangeEnd { tx: u32 },
}

/// One cancellable deadline per station (access grants; NAV ends), keyed by
/// (time << 64) | sequence number. Kept out of the agenda so that re-arming leaves no stale
/// entry behind. The minimum is cached: arming is O(1), and only cancelling the current
/// minimum costs a scan of the stations at the next query.
#[derive(Clone, Debug)]
struct Deadlines {
    key: Vec<u128>,
    /// Cached (key, station) of the minimum; `None` when it must be recomputed.
    min: std::cell::Cell<Option<(u128, usize)>>,
}

fn pack(t: SimTime, q: u64) -> u128 {
    ((t.as_nanos() as u128) << 64) | q as u128
}

impl Deadlines {
    fn new(n: usize) -> Deadlines {
        Deadlines {
            key: vec![u128::MAX; n],
            min: std::cell::Cell::new(Some((u128::MAX, 0))),
        }
    }
    fn set(&mut self, i: usize, t: SimTime, q: u64) {
        let k = pack(t, q);
        let old = self.key[i];
        self.key[i] = k;
        match self.min.get() {
            Some((m, _)) if k < m => self.min.set(Some((k, i))),
            Some((_, mi)) if mi == i && k > old => self.min.set(None),
            _ => {}
        }
    }
    fn clear(&mut self, i: usize) {
        self.key[i] = u128::MAX;
        if let Some((m, mi)) = self.min.get()
            && mi == i
            && m != u128::MAX
        {
            self.min.set(None);
        }
    }
    /// (packed key, station) of the earliest deadline, if any.
    fn min(&self) -> Option<(u128, usize)> {
        let m = match self.min.get() {
            Some(m) => m,
            None => {
                let mut best = (u128::MAX, 0);
                for (i, &k) in self.key.iter().enumerate() {
                    if k < best.0 {
                        best = (k, i);
                    }
                }
                self.min.set(Some(best));
                best
            }
        };
        (m.0 != u128::MAX).then_some(m)
    }
}

/// The arrivals of one frame at the nodes that hear it: first every signal start (sensed
/// `cca` after arrival), then every signal end, each in order of propagation delay. One agenda
/// entry walks through them; consecutive arrivals with no other event in between are
/// processed without touching the agenda. Element k has the sequence number it would have had
/// as a separate entry, so the order of events is the same as with one entry per arrival.
#[derive(Clone, Debug)]
struct Arrivals {
    tx: u32,
    order: ArrivalOrder,
    start: SimTime,
    end: SimTime,
    cca: SimDuration,
    base_seq: u64,
    pos: u32,
}

/// Per-frame data the frame log does not carry.
#[derive(Clone, Copy, Debug, Default)]
pub struct TxMeta {
    /// A SIFS response (ACK, CTS, DATA after CTS): sent without deferral.
    pub response: bool,
    /// Receivers that decoded it.
    pub ok_receivers: u32,
    /// Receivers in range.
    pub in_range: u32,
}

/// One backoff draw (for the invariant checker and statistics).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BackoffDraw {
    /// Station.
    pub node: NodeId,
    /// Instant of the draw.
    pub at: SimTime,
    /// Slots drawn.
    pub slots: u32,
    /// Contention window it was drawn from ([0, cw]).
    pub cw: u32,
}

/// Counters of one station.
#[derive(Clone, Copy, Debug, Default)]
pub struct StationStats {
    /// Channel accesses won (DATA or RTS attempts).
    pub attempts: u64,
    /// Attempts that failed (no ACK/CTS, or TrueTime failure).
    pub failed_attempts: u64,
    /// Unicast attempts (the denominator of the collision probability).
    pub unicast_attempts: u64,
    /// Receptions that ended in a PHY error or bad FCS (then EIFS).
    pub rx_errors: u64,
    /// Frames this station's per-attempt loss destroyed.
    pub per_attempt_losses: u64,
    /// Packets from this station delivered to an application.
    pub delivered: u64,
    /// Payload bytes of those.
    pub delivered_bytes: u64,
    /// Time this station's transmissions were on air.
    pub airtime: SimDuration,
}

#[derive(Clone, Copy, Debug)]
struct Acct {
    pkt: PacketId,
    since: SimTime,
    attempt: SimDuration,
    done: bool,
}

/// The random streams of one station (kept apart from `Station` for cache locality).
struct StationRngs {
    backoff: Stream,
    loss: Stream,
    post_mac: Stream,
}

struct Station {
    name: String,
    ca: ChannelAccess,
    txop: Txop,
    ex: Exchange,
    timeout_gen: u64,
    timeout_expired: bool,
    response: Option<Response>,
    lock: Option<Lock>,
    /// Sequence number of the last data frame decoded from each transmitter (duplicate
    /// detection); only transmitters heard so far have an entry.
    last_seq_from: HashMap<u32, u16>,
    nav_armed: Option<SimTime>,
    hol_seq: Option<u16>,
    hol_sent: bool,
    hol_rts: bool,
    acct: Option<Acct>,
    forced: VecDeque<u32>,
    saturated: Vec<(FlowId, usize)>,
    stats: StationStats,
}

/// The 802.11b channel: see the module docs of [`crate::net::wifi`].
pub struct WifiNetwork {
    /// The summary counts only packets enqueued at or after it (`[analysis] warmup`).
    pub(crate) warmup: SimTime,
    cfg: WifiConfig,
    phy: Phy,
    ifs: Ifs,
    geo: Geometry,
    /// Per-link frame error probabilities that differ from `loss.per_attempt`, by
    /// (transmitter, receiver): only the configured links are stored.
    link_loss: HashMap<(u32, u32), f64>,
    stations: Vec<Station>,
    rngs: Vec<StationRngs>,
    sources: Vec<Source>,
    agenda: BinaryHeap<Reverse<(SimTime, u64, Ev)>>,
    grants: Deadlines,
    arrivals: Vec<Arrivals>,
    free_arrivals: Vec<u32>,
    agenda_pops: u64,
    limit: (SimTime, bool),
    navs: Deadlines,
    seq: u64,
    now: SimTime,
    frames: Vec<FrameRecord>,
    meta: Vec<TxMeta>,
    packets: Vec<PacketRecord>,
    draws: Vec<BackoffDraw>,
    out: Vec<NetEvent>,
    events: u64,
    keep_newest: Vec<FlowId>,
}

impl WifiNetwork {
    /// Builds the channel. Random streams: `net.wifi.<node>.backoff`, `net.wifi.<node>.loss`,
    /// `net.wifi.<node>.post_mac`, `net.wifi.traffic.<source>`.
    pub fn new(cfg: &WifiConfig, streams: &StreamFactory) -> Result<WifiNetwork, WifiConfigError> {
        cfg.validate()?;
        let n = cfg.nodes.len();
        let mut phy = Phy::standard(cfg.phy.preamble);
        phy.slot = cfg.phy.slot;
        phy.sifs = cfg.phy.sifs;
        let ifs = match cfg.fidelity {
            Fidelity::Standard => Ifs {
                difs: phy.difs(),
                eifs: phy.eifs(),
                slot: phy.slot,
            },
            Fidelity::Truetime => Ifs {
                difs: SimDuration::ZERO,
                eifs: SimDuration::ZERO,
                slot: phy.slot,
            },
        };
        let geo = Geometry::new(cfg);
        // Later entries override earlier ones, as the configuration lists them.
        let mut link_loss = HashMap::new();
        for l in &cfg.loss.links {
            let a = cfg.node_index(&l.from).unwrap_or(0);
            let b = cfg.node_index(&l.to).unwrap_or(0);
            link_loss.insert((a, b), l.per_attempt);
            if l.symmetric {
                link_loss.insert((b, a), l.per_attempt);
            }
        }
        let stations = cfg
            .nodes
            .iter()
            .map(|nd| Station {
                name: nd.name.clone(),
                ca: ChannelAccess::default(),
                txop: Txop::new(
                    cfg.mac.queue_length as usize,
                    cfg.mac.cw_min,
                    cfg.mac.cw_max,
                ),
                ex: Exchange::Idle,
                timeout_gen: 0,
                timeout_expired: false,
                response: None,
                lock: None,
                last_seq_from: HashMap::new(),
                nav_armed: None,
                hol_seq: None,
                hol_sent: false,
                hol_rts: false,
                acct: None,
                forced: VecDeque::new(),
                saturated: Vec::new(),
                stats: StationStats::default(),
            })
            .collect();
        let rngs = cfg
            .nodes
            .iter()
            .map(|nd| StationRngs {
                backoff: streams.stream(&format!("net.wifi.{}.backoff", nd.name)),
                loss: streams.stream(&format!("net.wifi.{}.loss", nd.name)),
                post_mac: streams.stream(&format!("net.wifi.{}.post_mac", nd.name)),
            })
            .collect();
        let mut net = WifiNetwork {
            cfg: cfg.clone(),
            phy,
            ifs,
            geo,
            link_loss,
            stations,
            rngs,
            sources: Vec::new(),
            agenda: BinaryHeap::new(),
            grants: Deadlines::new(n),
            arrivals: Vec::new(),
            free_arrivals: Vec::new(),
            agenda_pops: 0,
            limit: (SimTime::ZERO, false),
            navs: Deadlines::new(n),
            seq: 0,
            now: SimTime::ZERO,
            frames: Vec::new(),
            meta: Vec::new(),
            packets: Vec::new(),
            draws: Vec::new(),
            out: Vec::new(),
            events: 0,
            keep_newest: cfg.mac.keep_newest_flows.clone(),
            warmup: SimTime::ZERO,
        };
        for (k, t) in cfg.traffic.iter().enumerate() {
            let src = cfg.node_index(&t.src).unwrap_or(0);
            let dst = match &t.dst {
                DstName::Broadcast => Destination::Broadcast,
                DstName::Node(d) => Destination::Node(cfg.node_index(d).unwrap_or(0)),
            };
            let flow = t.flow.unwrap_or(1000 + k as u32);
            let rng = streams.stream(&format!("net.wifi.traffic.{}", t.name));
            let mut s = Source::new(t, src, dst, flow, rng);
            if t.kind == TrafficKind::Saturated {
                net.stations[src as usize].saturated.push((flow, k));
            }
            let first = s.first();
            net.sources.push(s);
            if let Some(first) = first {
                net.push(first, Ev::Traffic(k as u32));
            }
        }
        Ok(net)
    }

    // ----- accessors -------------------------------------------------------------------------

    /// The node named `name`.
    pub fn node_id(&self, name: &str) -> Option<NodeId> {
        self.cfg.node_index(name)
    }
    /// The name of node `id`.
    pub fn node_name(&self, id: NodeId) -> Option<&str> {
        self.stations.get(id as usize).map(|s| s.name.as_str())
    }
    /// Number of nodes.
    pub fn node_count(&self) -> usize {
        self.stations.len()
    }
    /// The configuration.
    pub fn config(&self) -> &WifiConfig {
        &self.cfg
    }
    /// PHY timing in use.
    pub fn phy(&self) -> &Phy {
        &self.phy
    }
    /// DIFS, EIFS and slot in use (zero IFS in TrueTime mode).
    pub fn ifs(&self) -> Ifs {
        self.ifs
    }
    /// Geometry (delays, connectivity).
    pub fn geometry(&self) -> &Geometry {
        &self.geo
    }
    /// Every frame put on air, in order of start.
    pub fn frame_log(&self) -> &[FrameRecord] {
        &self.frames
    }
    /// Per-frame extra data (parallel to [`Self::frame_log`]).
    pub fn frame_meta(&self) -> &[TxMeta] {
        &self.meta
    }
    /// Every packet handed to the MAC, by id.
    pub fn packets(&self) -> &[PacketRecord] {
        &self.packets
    }
    /// Every backoff draw.
    pub fn backoff_draws(&self) -> &[BackoffDraw] {
        &self.draws
    }
    /// Counters of node `id`.
    pub fn station_stats(&self, id: NodeId) -> Option<StationStats> {
        self.stations.get(id as usize).map(|s| s.stats)
    }
    /// Packets currently queued (including the one in service) at node `id`.
    pub fn queued(&self, id: NodeId) -> usize {
        self.stations
            .get(id as usize)
            .map(|s| s.txop.queue.len())
            .unwrap_or(0)
    }
    /// Entries popped from the agenda so far (arrivals processed back to back share one).
    pub fn agenda_pops(&self) -> u64 {
        self.agenda_pops
    }
    /// Internal events processed so far (every arrival, grant, timeout... counts one).
    pub fn events_processed(&self) -> u64 {
        self.events
    }
    /// The traffic sources (disturbance draw counters).
    pub fn sources(&self) -> &[Source] {
        &self.sources
    }
    /// The instant of the last processed event.
    pub fn now(&self) -> SimTime {
        self.now
    }
    /// The DATA MPDU size of an MSDU of `bytes` (header + FCS + optional LLC/SNAP).
    pub fn mpdu_bytes(&self, bytes: u32) -> u32 {
        bytes
            + sizes::DATA_HEADER
            + sizes::FCS
            + if self.cfg.mac.llc_snap {
                sizes::LLC_SNAP
            } else {
                0
            }
    }
    /// Airtime of the DATA frame carrying `bytes` in the current fidelity mode.
    pub fn data_airtime(&self, bytes: u32) -> SimDuration {
        match self.cfg.fidelity {
            Fidelity::Standard => self
                .phy
                .txtime(self.mpdu_bytes(bytes), self.cfg.phy.data_rate),
            Fidelity::Truetime => phy::truetime_airtime(
                8 * bytes as u64,
                self.cfg.truetime.min_frame_bits as u64,
                self.cfg.phy.data_rate,
            ),
        }
    }
    /// Airtime of the ACK to a DATA frame.
    pub fn ack_airtime(&self) -> SimDuration {
        self.phy
            .txtime(sizes::ACK, self.ack_rate(self.cfg.phy.data_rate))
    }
    fn ack_rate(&self, eliciting: Rate) -> Rate {
        phy::response_rate(&self.cfg.phy.basic_rates, eliciting)
    }

    /// Forces the next backoff draws of `node` (tests: timelines with known draws). Values
    /// above the current CW are clamped to it.
    pub fn force_backoff(&mut self, node: NodeId, draws: impl IntoIterator<Item = u32>) {
        if let Some(s) = self.stations.get_mut(node as usize) {
            s.forced.extend(draws);
        }
    }

    // ----- agenda ----------------------------------------------------------------------------

    fn push(&mut self, at: SimTime, ev: Ev) {
        self.seq += 1;
        self.agenda.push(Reverse((at, self.seq, ev)));
    }

    fn next_key(&self) -> Option<(SimTime, u64)> {
        let h = self.agenda.peek().map(|Reverse((t, q, _))| pack(*t, *q));
        let g = self.grants.min().map(|(k, _)| k);
        let v = self.navs.min().map(|(k, _)| k);
        let k = [h, g, v].into_iter().flatten().min()?;
        Some((SimTime::from_nanos((k >> 64) as u64), k as u64))
    }

    fn run(&mut self, limit: SimTime, inclusive: bool) {
        self.limit = (limit, inclusive);
        while let Some((t, q)) = self.next_key() {
            if t > limit || (!inclusive && t == limit) {
                break;
            }
            self.now = t;
            self.events += 1;
            if let Some((k, gi)) = self.grants.min()
                && k == pack(t, q)
            {
                self.grants.clear(gi);
                self.on_access(gi, t);
            } else if let Some((k, vi)) = self.navs.min()
                && k == pack(t, q)
            {
                self.navs.clear(vi);
                self.stations[vi].nav_armed = None;
                self.settle(vi, t);
                self.update_access(vi, t);
            } else if let Some(Reverse((t, _, ev))) = self.agenda.pop() {
                self.agenda_pops += 1;
                self.dispatch(t, ev);
            }
        }
    }

    fn dispatch(&mut self, now: SimTime, ev: Ev) {
        match ev {
            Ev::Traffic(k) => self.on_traffic(k as usize, now),
            Ev::TxEnd { tx } => self.on_tx_end(tx, now),
            Ev::Arrivals { slot } => self.on_arrivals(slot, now),
            Ev::Respond { node } => self.on_respond(node as usize, now),
            Ev::Timeout { node, generation } => self.on_timeout(node as usize, generation, now),
            Ev::ExchangeEnd { tx } => self.on_exchange_end(tx, now),
        }
    }

    // ----- delay accounting ------------------------------------------------------------------

    /// Attributes the time since the last settle to the head-of-line packet's buckets, by the
    /// station state during that interval (unchanged since, by construction: every handler
    /// settles before it mutates).
    fn settle(&mut self, i: usize, now: SimTime) {
        let ifs = self.ifs;
        let st = &mut self.stations[i];
        let Some(a) = st.acct.as_mut() else { return };
        if a.done || now <= a.since {
            a.since = a.since.max(now);
            return;
        }
        let since = a.since;
        let d = now - since;
        let b = &mut self.packets[a.pkt as usize].breakdown;
        if st.ex != Exchange::Idle {
            a.attempt += d;
        } else if st.response.is_some()
            || st.ca.phys_busy > 0
            || st.ca.tx_busy
            || st.ca.nav_until > since
        {
            b.frozen += d;
        } else {
            let e = st.ca.defer_end(&ifs);
            if now <= e {
                b.ifs += d;
            } else if since >= e {
                b.backoff += d;
            } else {
                b.ifs += e - since;
                b.backoff += now - e;
            }
        }
        a.since = now;
    }

    // ----- channel access --------------------------------------------------------------------

    fn contending(&self, i: usize) -> bool {
        let s = &self.stations[i];
        s.ex == Exchange::Idle
            && s.response.is_none()
            && (!s.txop.queue.is_empty() || s.ca.backoff.is_some())
    }

    fn frame_waiting(&self, i: usize) -> bool {
        let s = &self.stations[i];
        s.ex == Exchange::Idle && !s.txop.queue.is_empty()
    }

    fn draw_backoff(&mut self, i: usize, now: SimTime) {
        let st = &mut self.stations[i];
        let cw = st.txop.cw;
        let k = match st.forced.pop_front() {
            Some(k) => k.min(cw),
            None => self.rngs[i].backoff.random_range(0..=cw),
        };
        st.ca.backoff = Some(k);
        st.ca.backoff_from = now;
        if let Some(&p) = st.txop.queue.front() {
            self.packets[p as usize].backoff_slots_drawn += k as u64;
        }
        self.draws.push(BackoffDraw {
            node: i as u32,
            at: now,
            slots: k,
            cw,
        });
    }

    /// Reacts to a possible change of the station's medium state: freezes the backoff when
    /// the medium turns busy, records the idle instant when it turns idle, arms the grant.
    fn update_access(&mut self, i: usize, now: SimTime) {
        let ifs = self.ifs;
        let busy = self.stations[i].ca.busy(now);
        let was = self.stations[i].ca.was_busy;
        if busy && !was {
            self.stations[i].ca.was_busy = true;
            if self.stations[i].ca.armed.is_some() {
                let had_backoff = self.stations[i].ca.backoff.is_some();
                self.stations[i].ca.freeze(now, &ifs);
                self.grants.clear(i);
                if !had_backoff && self.frame_waiting(i) {
                    // The frame found the medium busy during its DIFS: back off (10.3.4.3).
                    self.draw_backoff(i, now);
                }
            } else {
                let ca = &mut self.stations[i].ca;
                if ca.rx_error && now >= ca.ifs_end(&ifs) {
                    ca.rx_error = false;
                }
            }
        } else if !busy && was {
            let ca = &mut self.stations[i].ca;
            ca.was_busy = false;
            ca.idle_since = now;
        }
        // NAV end: an agenda entry only while the medium is physically idle (otherwise the
        // end of the physical busy period re-evaluates).
        let ca = &self.stations[i].ca;
        let want_nav = ca.phys_busy == 0 && !ca.tx_busy && ca.nav_until > now;
        if want_nav {
            let until = ca.nav_until;
            if self.stations[i].nav_armed != Some(until) {
                self.seq += 1;
                self.navs.set(i, until, self.seq);
                self.stations[i].nav_armed = Some(until);
            }
        } else if self.stations[i].nav_armed.is_some() {
            self.navs.clear(i);
            self.stations[i].nav_armed = None;
        }
        if !busy && self.stations[i].ca.armed.is_none() && self.contending(i) {
            let at = self.stations[i].ca.grant_time(now, &ifs);
            self.stations[i].ca.arm(at);
            self.seq += 1;
            self.grants.set(i, at, self.seq);
        }
    }

    fn on_access(&mut self, i: usize, now: SimTime) {
        self.settle(i, now);
        let st = &mut self.stations[i];
        st.ca.armed = None;
        st.ca.backoff = None;
        if st.ex == Exchange::Idle && st.response.is_none() && !st.txop.queue.is_empty() {
            self.start_attempt(i, now);
        }
    }

    // ----- queue -----------------------------------------------------------------------------

    fn emit_drop(&mut self, p: PacketId, now: SimTime, outcome: Outcome) {
        let r = &mut self.packets[p as usize];
        r.outcome = Some(outcome);
        r.t_done = Some(now);
        let reason = match outcome {
            Outcome::DroppedQueue => DropReason::DroppedQueue,
            Outcome::LostPostMac => DropReason::LostPostMac,
            _ => DropReason::DroppedRetryLimit,
        };
        self.out.push(NetEvent::Dropped {
            id: p,
            flow: r.flow,
            at: now,
            reason,
        });
    }

    fn enqueue(&mut self, now: SimTime, req: SendRequest, keep_newest: bool) -> PacketId {
        let id = self.packets.len() as PacketId;
        self.packets.push(PacketRecord {
            id,
            flow: req.flow,
            src: req.src,
            dst: req.dst,
            bytes: req.bytes,
            t_enqueue: now,
            t_hol: None,
            t_first_attempt: None,
            t_done: None,
            attempts: 0,
            backoff_slots_drawn: 0,
            outcome: None,
            breakdown: Default::default(),
        });
        let i = req.src as usize;
        if i >= self.stations.len() {
            self.emit_drop(id, now, Outcome::DroppedQueue);
            return id;
        }
        if keep_newest {
            let q = &self.stations[i].txop.queue;
            let stale: Vec<PacketId> = q
                .iter()
                .skip(1)
                .copied()
                .filter(|&p| self.packets[p as usize].flow == req.flow)
                .collect();
            for p in stale {
                self.stations[i].txop.queue.retain(|&x| x != p);
                let r = &mut self.packets[p as usize];
                r.breakdown.queue = now - r.t_enqueue;
                self.emit_drop(p, now, Outcome::DroppedQueue);
            }
        }
        let st = &mut self.stations[i];
        if st.txop.queue.len() >= st.txop.capacity {
            self.emit_drop(id, now, Outcome::DroppedQueue);
            return id;
        }
        st.txop.queue.push_back(id);
        if st.txop.queue.len() == 1 {
            self.start_hol(i, now);
            if self.stations[i].ca.backoff.is_none() && self.stations[i].ca.busy(now) {
                self.draw_backoff(i, now);
            } else if !self.cfg.mac.immediate_access && self.stations[i].ca.backoff.is_none() {
                // ns-3's reading: DIFS (EIFS) of idle medium from the arrival on.
                let ca = &mut self.stations[i].ca;
                let gap = if ca.rx_error {
                    self.ifs.eifs
                } else {
                    self.ifs.difs
                };
                ca.access_from = now + gap;
            }
            self.update_access(i, now);
        }
        id
    }

    fn start_hol(&mut self, i: usize, now: SimTime) {
        let st = &mut self.stations[i];
        if let Some(&p) = st.txop.queue.front() {
            let r = &mut self.packets[p as usize];
            r.t_hol = Some(now);
            r.breakdown.queue = now - r.t_enqueue;
            st.acct = Some(Acct {
                pkt: p,
                since: now,
                attempt: SimDuration::ZERO,
                done: false,
            });
            st.hol_seq = None;
            st.hol_sent = false;
            st.hol_rts = false;
        } else {
            st.acct = None;
        }
    }

    fn on_traffic(&mut self, k: usize, now: SimTime) {
        let (n, next) = self.sources[k].fire(now);
        let s = &self.sources[k];
        let req = SendRequest {
            src: s.src,
            dst: s.dst,
            flow: s.flow,
            bytes: s.bytes,
        };
        let keep = s.policy == QueuePolicy::KeepNewest;
        for _ in 0..n {
            self.enqueue(now, req, keep);
        }
        if let Some(t) = next {
            self.push(t, Ev::Traffic(k as u32));
        }
    }

    // ----- transmissions ---------------------------------------------------------------------

    fn transmit(
        &mut self,
        i: usize,
        now: SimTime,
        mut f: FrameRecord,
        air: SimDuration,
        response: bool,
    ) -> u32 {
        let tx = self.frames.len() as u32;
        f.start = now;
        f.end = now + air;
        let end = f.end;
        let unicast_rx = f.rx;
        self.frames.push(f);
        let order = self.geo.arrival_order(i as u32);
        let in_range = order.len();
        self.meta.push(TxMeta {
            response,
            ok_receivers: 0,
            in_range,
        });
        let st = &mut self.stations[i];
        st.ca.tx_busy = true;
        st.lock = None;
        st.stats.airtime += air;
        self.push(end, Ev::TxEnd { tx });
        let max_d = order.max_delay();
        let rx_d = unicast_rx
            .filter(|&j| self.geo.hears(i as u32, j))
            .map(|j| self.geo.delay(i as u32, j));
        let cca = self
            .cfg
            .phy
            .cca_busy_delay
            .min(SimDuration::from_nanos(air.as_nanos().saturating_sub(1)));
        let m = order.len();
        if m > 0 {
            let base_seq = self.seq + 1;
            self.seq += 2 * m as u64;
            let a = Arrivals {
                tx,
                order,
                start: now,
                end,
                cca,
                base_seq,
                pos: 0,
            };
            let slot = match self.free_arrivals.pop() {
                Some(s) => {
                    self.arrivals[s as usize] = a;
                    s
                }
                None => {
                    self.arrivals.push(a);
                    self.arrivals.len() as u32 - 1
                }
            };
            let (t, q) = self.arrival_key(slot);
            self.agenda.push(Reverse((t, q, Ev::Arrivals { slot })));
        }
        match self.stations[i].ex {
            Exchange::Broadcast { .. } => self.push(end + max_d, Ev::ExchangeEnd { tx }),
            Exchange::TrueTime { .. } => self.push(
                end + rx_d.unwrap_or(SimDuration::ZERO),
                Ev::ExchangeEnd { tx },
            ),
            _ => {}
        }
        self.update_access(i, now);
        tx
    }

    fn data_frame(&mut self, i: usize) -> (FrameRecord, SimDuration) {
        let p = self.stations[i].txop.queue[0];
        let r = &self.packets[p as usize];
        let st = &mut self.stations[i];
        let seq = match st.hol_seq {
            Some(s) => s,
            None => {
                let s = st.txop.take_seq();
                st.hol_seq = Some(s);
                s
            }
        };
        let retry = st.hol_sent;
        st.hol_sent = true;
        let rx = match r.dst {
            Destination::Node(n) => Some(n),
            Destination::Broadcast => None,
        };
        let bytes = r.bytes;
        let (mpdu, short, duration_us) = match self.cfg.fidelity {
            Fidelity::Standard => {
                let dur = if rx.is_some() {
                    phy::duration_field_us(self.phy.sifs + self.ack_airtime())
                } else {
                    0
                };
                (
                    self.mpdu_bytes(bytes),
                    self.cfg.phy.preamble == phy::Preamble::Short,
                    dur,
                )
            }
            Fidelity::Truetime => (bytes, false, 0),
        };
        (
            FrameRecord {
                start: SimTime::ZERO,
                end: SimTime::ZERO,
                kind: FrameKind::Data,
                tx: i as u32,
                rx,
                rate_kbps: self.cfg.phy.data_rate.kbps(),
                short_preamble: short,
                mpdu_bytes: mpdu,
                duration_us,
                seq,
                retry,
                packet: Some(p),
                received: false,
            },
            self.data_airtime(bytes),
        )
    }

    fn start_attempt(&mut self, i: usize, now: SimTime) {
        let p = self.stations[i].txop.queue[0];
        let unicast;
        {
            let r = &mut self.packets[p as usize];
            r.attempts += 1;
            r.t_first_attempt.get_or_insert(now);
            unicast = matches!(r.dst, Destination::Node(_));
        }
        let st = &mut self.stations[i];
        st.stats.attempts += 1;
        if unicast {
            st.stats.unicast_attempts += 1;
        }
        let bytes = self.packets[p as usize].bytes;
        let mpdu = self.mpdu_bytes(bytes);
        let use_rts = self.cfg.fidelity == Fidelity::Standard
            && unicast
            && self.cfg.mac.rts_threshold_bytes.is_some_and(|t| mpdu > t);
        if use_rts {
            let Destination::Node(dst) = self.packets[p as usize].dst else {
                return;
            };
            let rts_rate = self.ack_rate(self.cfg.phy.data_rate);
            let cts_air = self.phy.txtime(sizes::CTS, self.ack_rate(rts_rate));
            let nav = self.phy.sifs * 3 + cts_air + self.data_airtime(bytes) + self.ack_airtime();
            let f = FrameRecord {
                start: now,
                end: now,
                kind: FrameKind::Rts,
                tx: i as u32,
                rx: Some(dst),
                rate_kbps: rts_rate.kbps(),
                short_preamble: self.cfg.phy.preamble == phy::Preamble::Short,
                mpdu_bytes: sizes::RTS,
                duration_us: phy::duration_field_us(nav),
                seq: 0,
                retry: false,
                packet: Some(p),
                received: false,
            };
            let air = self.phy.txtime(sizes::RTS, rts_rate);
            self.stations[i].hol_rts = true;
            let tx = self.frames.len() as u32;
            self.stations[i].ex = Exchange::AwaitCts { tx };
            self.transmit(i, now, f, air, false);
        } else {
            let (f, air) = self.data_frame(i);
            let tx = self.frames.len() as u32;
            self.stations[i].ex = match (self.cfg.fidelity, unicast) {
                (_, false) => Exchange::Broadcast { tx },
                (Fidelity::Standard, true) => Exchange::AwaitAck { tx },
                (Fidelity::Truetime, true) => Exchange::TrueTime { tx },
            };
            self.transmit(i, now, f, air, false);
        }
    }

    fn on_tx_end(&mut self, tx: u32, now: SimTime) {
        let i = self.frames[tx as usize].tx as usize;
        self.settle(i, now);
        self.stations[i].ca.tx_busy = false;
        self.update_access(i, now);
        let st = &mut self.stations[i];
        match st.ex {
            Exchange::AwaitAck { tx: t } | Exchange::AwaitCts { tx: t } if t == tx => {
                st.timeout_gen += 1;
                st.timeout_expired = false;
                let generation = st.timeout_gen;
                let at = now + self.cfg.mac.ack_timeout.unwrap_or(self.phy.ack_timeout());
                self.push(
                    at,
                    Ev::Timeout {
                        node: i as u32,
                        generation,
                    },
                );
            }
            _ => {}
        }
    }

    fn lost_on_link(&mut self, from: u32, to: usize) -> bool {
        let p = if self.link_loss.is_empty() {
            self.cfg.loss.per_attempt
        } else {
            self.link_loss
                .get(&(from, to as u32))
                .copied()
                .unwrap_or(self.cfg.loss.per_attempt)
        };
        if p <= 0.0 {
            return false;
        }
        let x: f64 = self.rngs[to].loss.random();
        x < p
    }

    /// Instant and sequence number of the next arrival of `slot`.
    fn arrival_key(&self, slot: u32) -> (SimTime, u64) {
        let a = &self.arrivals[slot as usize];
        let m = a.order.len();
        if a.pos < m {
            let (_, d, k) = a.order.get(a.pos);
            (a.start + d + a.cca, a.base_seq + 2 * k as u64)
        } else {
            let (_, d, k) = a.order.get(a.pos - m);
            (a.end + d, a.base_seq + 2 * k as u64 + 1)
        }
    }

    fn on_arrivals(&mut self, slot: u32, mut now: SimTime) {
        // The next other event, recomputed only when something was scheduled (every push and
        // every armed deadline takes a sequence number). Cancellations only make the cached
        // bound conservative: the walk then yields to the agenda one arrival early.
        let mut bound = (self.seq, self.next_key());
        loop {
            let a = &mut self.arrivals[slot as usize];
            let (tx, pos, m) = (a.tx, a.pos, a.order.len());
            a.pos += 1;
            if pos < m {
                let j = a.order.get(pos).0;
                self.on_rx_start(j as usize, tx, now);
            } else {
                let j = a.order.get(pos - m).0;
                self.on_rx_end(j as usize, tx, now);
            }
            if pos + 1 >= 2 * m {
                // Drop the order now: a computed one is not kept alive by a free slot.
                self.arrivals[slot as usize].order = ArrivalOrder::AllAtOnce { n: 0, from: 0 };
                self.free_arrivals.push(slot);
                return;
            }
            let (t, q) = self.arrival_key(slot);
            let beyond = t > self.limit.0 || (!self.limit.1 && t == self.limit.0);
            if bound.0 != self.seq {
                bound = (self.seq, self.next_key());
            }
            match bound.1 {
                _ if beyond => {
                    self.agenda.push(Reverse((t, q, Ev::Arrivals { slot })));
                    return;
                }
                Some(k) if k < (t, q) => {
                    self.agenda.push(Reverse((t, q, Ev::Arrivals { slot })));
                    return;
                }
                _ => {
                    // Nothing else comes first: this arrival is the next event.
                    now = t;
                    self.now = t;
                    self.events += 1;
                }
            }
        }
    }

    fn on_rx_start(&mut self, j: usize, tx: u32, now: SimTime) {
        self.settle(j, now);
        let pd = self.cfg.phy.preamble_detection;
        let energy_only = self.cfg.phy.collision_rx == CollisionRx::EnergyOnly;
        let st = &mut self.stations[j];
        st.ca.phys_busy += 1;
        if st.ca.tx_busy {
            // Half duplex: a transmitting station does not receive.
        } else if st.ca.phys_busy == 1 {
            st.lock = Some(Lock {
                tx,
                start: now,
                corrupted: false,
            });
        } else if let Some(l) = st.lock.as_mut() {
            if energy_only && now < l.start + pd {
                st.lock = None;
            } else {
                l.corrupted = true;
            }
        }
        self.update_access(j, now);
    }

    fn on_rx_end(&mut self, j: usize, tx: u32, now: SimTime) {
        self.settle(j, now);
        let from = self.frames[tx as usize].tx;
        self.stations[j].ca.phys_busy -= 1;
        let mut ok = false;
        if let Some(l) = self.stations[j].lock
            && l.tx == tx
        {
            self.stations[j].lock = None;
            if l.corrupted {
                self.stations[j].ca.rx_error = true;
                self.stations[j].stats.rx_errors += 1;
            } else if self.lost_on_link(from, j) {
                let st = &mut self.stations[j];
                st.ca.rx_error = true;
                st.stats.rx_errors += 1;
                st.stats.per_attempt_losses += 1;
            } else {
                ok = true;
                self.stations[j].ca.rx_error = false;
            }
        }
        if ok {
            self.receive(j, tx, now);
        }
        self.update_access(j, now);
        let st = &self.stations[j];
        if st.timeout_expired && st.ex.awaiting_response() && st.lock.is_none() {
            self.failure(j, now);
        }
    }

    fn set_response(&mut self, j: usize, now: SimTime, r: Response) {
        self.stations[j].response = Some(r);
        let at = now + self.phy.sifs;
        self.push(at, Ev::Respond { node: j as u32 });
    }

    fn receive(&mut self, j: usize, tx: u32, now: SimTime) {
        let f = self.frames[tx as usize];
        let standard = self.cfg.fidelity == Fidelity::Standard;
        if f.rx == Some(j as u32) {
            self.frames[tx as usize].received = true;
            self.meta[tx as usize].ok_receivers += 1;
            match f.kind {
                FrameKind::Data => {
                    let st = &mut self.stations[j];
                    let dup = f.retry && st.last_seq_from.get(&f.tx) == Some(&f.seq);
                    st.last_seq_from.insert(f.tx, f.seq);
                    if !dup && let Some(p) = f.packet {
                        self.deliver(p, j, now);
                    }
                    if standard {
                        let rate = self.ack_rate(Rate::from_kbps(f.rate_kbps).unwrap_or(Rate::R1));
                        self.set_response(j, now, Response::Ack { to: f.tx, rate });
                    }
                }
                FrameKind::Ack => {
                    if let Exchange::AwaitAck { tx: t } = self.stations[j].ex
                        && self.frames[t as usize].rx == Some(f.tx)
                    {
                        self.success(j, now);
                    }
                }
                FrameKind::Rts => {
                    if self.stations[j].ca.nav_until <= now {
                        let rate = self.ack_rate(Rate::from_kbps(f.rate_kbps).unwrap_or(Rate::R1));
                        let cts_air = self.phy.txtime(sizes::CTS, rate);
                        let rem = SimDuration::from_micros(f.duration_us as u64)
                            .as_nanos()
                            .saturating_sub((self.phy.sifs + cts_air).as_nanos());
                        let duration_us = phy::duration_field_us(SimDuration::from_nanos(rem));
                        self.set_response(
                            j,
                            now,
                            Response::Cts {
                                to: f.tx,
                                rate,
                                duration_us,
                            },
                        );
                    }
                }
                FrameKind::Cts => {
                    if let Exchange::AwaitCts { tx: t } = self.stations[j].ex
                        && self.frames[t as usize].rx == Some(f.tx)
                    {
                        let st = &mut self.stations[j];
                        st.timeout_gen += 1;
                        st.timeout_expired = false;
                        st.ex = Exchange::DataAfterCts;
                        self.set_response(j, now, Response::DataAfterCts);
                    }
                }
            }
        } else if f.rx.is_none() {
            self.meta[tx as usize].ok_receivers += 1;
            if let Some(p) = f.packet {
                self.deliver_broadcast(p, j, now);
            }
        } else if standard && f.duration_us > 0 {
            let st = &mut self.stations[j];
            let until = now + SimDuration::from_micros(f.duration_us as u64);
            if until > st.ca.nav_until {
                // The NAV end is armed by `update_access` while the medium is physically idle.
                st.ca.nav_until = until;
            }
        }
    }

    fn post_mac_lost(&mut self, j: usize) -> bool {
        let p = self.cfg.loss.post_mac;
        if p <= 0.0 {
            return false;
        }
        let x: f64 = self.rngs[j].post_mac.random();
        x < p
    }

    fn deliver(&mut self, p: PacketId, j: usize, now: SimTime) {
        if self.packets[p as usize].outcome.is_some() {
            return;
        }
        let src = self.packets[p as usize].src as usize;
        self.settle(src, now);
        if let Some(a) = self.stations[src].acct.as_mut()
            && a.pkt == p
        {
            self.packets[p as usize].breakdown.final_exchange = a.attempt;
            a.done = true;
        }
        let lost = self.post_mac_lost(j);
        let r = &mut self.packets[p as usize];
        r.t_done = Some(now);
        let flow = r.flow;
        if lost {
            r.outcome = Some(Outcome::LostPostMac);
            self.out.push(NetEvent::Dropped {
                id: p,
                flow,
                at: now,
                reason: DropReason::LostPostMac,
            });
        } else {
            r.outcome = Some(Outcome::Delivered);
            let bytes = r.bytes as u64;
            let s = &mut self.stations[src].stats;
            s.delivered += 1;
            s.delivered_bytes += bytes;
            self.out.push(NetEvent::Delivered {
                id: p,
                flow,
                dst: j as u32,
                at: now,
            });
        }
    }

    fn deliver_broadcast(&mut self, p: PacketId, j: usize, now: SimTime) {
        if self.post_mac_lost(j) {
            return;
        }
        let flow = self.packets[p as usize].flow;
        self.out.push(NetEvent::Delivered {
            id: p,
            flow,
            dst: j as u32,
            at: now,
        });
    }

    fn on_respond(&mut self, j: usize, now: SimTime) {
        self.settle(j, now);
        let Some(r) = self.stations[j].response.take() else {
            return;
        };
        let short = self.cfg.phy.preamble == phy::Preamble::Short;
        match r {
            Response::Ack { to, rate } => {
                let f = FrameRecord {
                    start: now,
                    end: now,
                    kind: FrameKind::Ack,
                    tx: j as u32,
                    rx: Some(to),
                    rate_kbps: rate.kbps(),
                    short_preamble: short,
                    mpdu_bytes: sizes::ACK,
                    duration_us: 0,
                    seq: 0,
                    retry: false,
                    packet: None,
                    received: false,
                };
                let air = self.phy.txtime(sizes::ACK, rate);
                self.transmit(j, now, f, air, true);
            }
            Response::Cts {
                to,
                rate,
                duration_us,
            } => {
                let f = FrameRecord {
                    start: now,
                    end: now,
                    kind: FrameKind::Cts,
                    tx: j as u32,
                    rx: Some(to),
                    rate_kbps: rate.kbps(),
                    short_preamble: short,
                    mpdu_bytes: sizes::CTS,
                    duration_us,
                    seq: 0,
                    retry: false,
                    packet: None,
                    received: false,
                };
                let air = self.phy.txtime(sizes::CTS, rate);
                self.transmit(j, now, f, air, true);
            }
            Response::DataAfterCts => {
                if self.stations[j].ex != Exchange::DataAfterCts
                    || self.stations[j].txop.queue.is_empty()
                {
                    return;
                }
                let (f, air) = self.data_frame(j);
                let tx = self.frames.len() as u32;
                self.stations[j].ex = Exchange::AwaitAck { tx };
                self.transmit(j, now, f, air, true);
            }
        }
    }

    fn on_timeout(&mut self, i: usize, generation: u64, now: SimTime) {
        let st = &self.stations[i];
        if st.timeout_gen != generation {
            return;
        }
        match st.ex {
            Exchange::AwaitAck { .. } | Exchange::AwaitCts { .. } => {
                if st.lock.is_some() {
                    // A reception started within the timeout: decide at its end.
                    self.stations[i].timeout_expired = true;
                } else {
                    self.failure(i, now);
                }
            }
            Exchange::TrueTimeFailed => self.failure(i, now),
            _ => {}
        }
    }

    fn on_exchange_end(&mut self, tx: u32, now: SimTime) {
        let i = self.frames[tx as usize].tx as usize;
        match self.stations[i].ex {
            Exchange::Broadcast { tx: t } if t == tx => {
                self.settle(i, now);
                let m = self.meta[tx as usize];
                self.frames[tx as usize].received = m.in_range > 0 && m.ok_receivers == m.in_range;
                let p = self.stations[i].txop.queue[0];
                let attempt = self.stations[i].acct.map(|a| a.attempt).unwrap_or_default();
                let r = &mut self.packets[p as usize];
                if m.ok_receivers > 0 {
                    r.breakdown.final_exchange = attempt;
                    r.outcome = Some(Outcome::Delivered);
                    r.t_done = Some(now);
                    let bytes = r.bytes as u64;
                    let s = &mut self.stations[i].stats;
                    s.delivered += 1;
                    s.delivered_bytes += bytes;
                } else {
                    r.breakdown.failed_attempts = attempt;
                    self.emit_drop(p, now, Outcome::DroppedRetryLimit);
                }
                self.stations[i].ex = Exchange::Idle;
                self.finish_hol(i, now);
            }
            Exchange::TrueTime { tx: t } if t == tx => {
                if self.frames[tx as usize].received {
                    self.success(i, now);
                } else {
                    self.settle(i, now);
                    let st = &mut self.stations[i];
                    st.ex = Exchange::TrueTimeFailed;
                    st.timeout_gen += 1;
                    let generation = st.timeout_gen;
                    let at = now + self.cfg.truetime.ack_timeout;
                    self.push(
                        at,
                        Ev::Timeout {
                            node: i as u32,
                            generation,
                        },
                    );
                }
            }
            _ => {}
        }
    }

    fn success(&mut self, i: usize, now: SimTime) {
        self.settle(i, now);
        let st = &mut self.stations[i];
        st.ex = Exchange::Idle;
        st.timeout_gen += 1;
        st.timeout_expired = false;
        self.finish_hol(i, now);
    }

    fn failure(&mut self, i: usize, now: SimTime) {
        self.settle(i, now);
        let truetime = self.cfg.fidelity == Fidelity::Truetime;
        let st = &mut self.stations[i];
        st.stats.failed_attempts += 1;
        let (which, limit) = if truetime {
            (
                RetryCounter::Short,
                self.cfg.truetime.retry_limit.saturating_add(1),
            )
        } else if matches!(st.ex, Exchange::AwaitCts { .. }) || !st.hol_rts {
            (RetryCounter::Short, self.cfg.mac.short_retry_limit)
        } else {
            (RetryCounter::Long, self.cfg.mac.long_retry_limit)
        };
        st.ex = Exchange::Idle;
        st.timeout_gen += 1;
        st.timeout_expired = false;
        let mut attempt = SimDuration::ZERO;
        let mut pkt = None;
        if let Some(a) = st.acct.as_mut() {
            attempt = a.attempt;
            a.attempt = SimDuration::ZERO;
            pkt = (!a.done).then_some(a.pkt);
        }
        if let Some(p) = pkt {
            self.packets[p as usize].breakdown.failed_attempts += attempt;
        }
        let discard = self.stations[i].txop.on_failure(which, limit);
        if discard {
            let p = self.stations[i].txop.queue[0];
            if self.packets[p as usize].outcome.is_none() {
                self.emit_drop(p, now, Outcome::DroppedRetryLimit);
            }
            self.finish_hol(i, now);
        } else {
            self.draw_backoff(i, now);
            self.update_access(i, now);
        }
    }

    /// The head-of-line packet leaves the MAC (success, discard or broadcast sent).
    fn finish_hol(&mut self, i: usize, now: SimTime) {
        let st = &mut self.stations[i];
        let Some(p) = st.txop.queue.pop_front() else {
            return;
        };
        st.txop.reset();
        st.acct = None;
        let flow = self.packets[p as usize].flow;
        if let Some(&(_, k)) = self.stations[i].saturated.iter().find(|(f, _)| *f == flow) {
            let s = &self.sources[k];
            let req = SendRequest {
                src: s.src,
                dst: s.dst,
                flow: s.flow,
                bytes: s.bytes,
            };
            // Pushed directly: the head-of-line logic below takes it.
            let id = self.packets.len() as PacketId;
            self.packets.push(PacketRecord {
                id,
                flow: req.flow,
                src: req.src,
                dst: req.dst,
                bytes: req.bytes,
                t_enqueue: now,
                t_hol: None,
                t_first_attempt: None,
                t_done: None,
                attempts: 0,
                backoff_slots_drawn: 0,
                outcome: None,
                breakdown: Default::default(),
            });
            self.stations[i].txop.queue.push_back(id);
        }
        self.start_hol(i, now);
        match self.cfg.fidelity {
            // Post-backoff after every transmission (10.3.4.3).
            Fidelity::Standard => self.draw_backoff(i, now),
            Fidelity::Truetime => {
                if !self.stations[i].txop.queue.is_empty() && self.stations[i].ca.busy(now) {
                    self.draw_backoff(i, now);
                }
            }
        }
        self.update_access(i, now);
    }
}

impl Network for WifiNetwork {
    fn send(&mut self, now: SimTime, req: SendRequest) -> PacketId {
        self.run(now, false);
        self.now = self.now.max(now);
        let keep = self.keep_newest.contains(&req.flow);
        self.enqueue(now, req, keep)
    }

    fn poll_at(&self) -> Option<SimTime> {
        if !self.out.is_empty() {
            return Some(self.now);
        }
        self.next_key().map(|(t, _)| t)
    }

    fn poll(&mut self, now: SimTime, out: &mut Vec<NetEvent>) {
        self.run(now, true);
        out.append(&mut self.out);
    }

    fn set_warmup(&mut self, from: SimTime) {
        self.warmup = from;
    }

    fn summary(&self, end: SimTime) -> serde_json::Value {
        super::stats::summary(self, end)
    }

    fn write_packets_csv(&self, w: &mut dyn std::io::Write) -> std::io::Result<bool> {
        super::log::write_csv(&self.packets, w)?;
        Ok(true)
    }

    fn frames(&self) -> Option<&[FrameRecord]> {
        Some(&self.frames)
    }
}

/// Runs the channel alone for `duration` (a network-only timing study): a plain loop over
/// `poll_at` / `poll`. Outcomes are discarded (they are in the packet log).
pub fn run_network_only(
    cfg: &WifiConfig,
    streams: &StreamFactory,
    duration: SimDuration,
) -> Result<WifiNetwork, WifiConfigError> {
    let mut net = WifiNetwork::new(cfg, streams)?;
    let end = SimTime::ZERO + duration;
    let mut out = Vec::new();
    // One poll processes every event up to `end` (the contract allows any `now` >= the
    // deadline); polling at each `poll_at` gives the same result, only slower.
    net.poll(end, &mut out);
    Ok(net)
}
