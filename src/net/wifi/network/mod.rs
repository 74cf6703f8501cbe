//! `WifiNetwork`: the medium, every station and the traffic sources as one sans-IO object.
//!
//! It keeps a private agenda (a binary heap keyed by (time, sequence number): equal times run
//! in scheduling order). Per frame it schedules the end of the transmission; the arrival and
//! the end of arrival of the signal at every node that hears it are walked beside the agenda
//! (one record per frame on air, keyed by its next arrival); per station one access deadline
//! and one NAV end (tables beside the agenda), one response and one timeout. Backoff is
//! counted arithmetically ([`ChannelAccess`]), never slot by slot.
//!
//! The sublayers, as ns-3's wifi module splits them, each in its own file of methods on the
//! one `WifiNetwork`: `channel_access.rs` (deferral, backoff, grants), `queue.rs` (the
//! transmit queue and the traffic sources' firings), `transmit.rs` (frames on air and their
//! arrivals at every station), `exchange.rs` (receive, respond, timeouts, success and
//! failure), `loss.rs` (the per-attempt and post-MAC loss models). This file holds the state, its construction, the agenda and the `Network` trait.

mod channel_access;
mod exchange;
mod loss;
mod queue;
mod transmit;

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
    Destination, DropReason, FlowId, FrameKind, FrameRecord, NetEvent, NetLogs, NetStats, Network,
    NodeId, PacketId, SendRequest,
};
use crate::rng::{Stream, StreamFactory};
use crate::time::{SimDuration, SimTime};
use rand::Rng;
use std::collections::{BinaryHeap, HashMap, VecDeque};

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Ev {
    Traffic(u32),
    TxEnd { tx: u32 },
    Respond { node: u32 },
    Timeout { node: u32, generation: u64 },
    ExchangeEnd { tx: u32 },
}

/// An agenda entry, ordered by its packed key alone (reversed, so the heap pops the earliest):
/// keys are unique (each holds its own sequence number), so the event never breaks a tie.
#[derive(Clone, Copy, Debug)]
struct Entry {
    key: u128,
    ev: Ev,
}

impl PartialEq for Entry {
    fn eq(&self, other: &Self) -> bool {
        self.key == other.key
    }
}
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Entry {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        other.key.cmp(&self.key)
    }
}

/// One cancellable deadline per station (access grants; NAV ends), keyed by
/// (time << 64) | sequence number. Kept out of the agenda so that re-arming leaves no stale
/// entry behind. The minimum is cached: arming is O(1), and only cancelling the current
/// minimum costs a scan of the stations at the next query.
#[derive(Clone, Debug)]
struct Deadlines {
    key: Vec<u128>,
    /// Cached key and station of the minimum (`u128::MAX`: none), valid while `valid`.
    min_key: std::cell::Cell<u128>,
    min_at: std::cell::Cell<usize>,
    /// `false` when the cached minimum must be recomputed.
    valid: std::cell::Cell<bool>,
    /// Stations with a deadline set: when the last is cleared (every station's grant
    /// cancelled by one frame's arrivals) the minimum is known to be none, and while a
    /// single one is set it is the minimum, so the scan is skipped.
    armed: u32,
}

fn pack(t: SimTime, q: u64) -> u128 {
    ((t.as_nanos() as u128) << 64) | q as u128
}

impl Deadlines {
    fn new(n: usize) -> Deadlines {
        Deadlines {
            key: vec![u128::MAX; n],
            min_key: std::cell::Cell::new(u128::MAX),
            min_at: std::cell::Cell::new(0),
            valid: std::cell::Cell::new(true),
            armed: 0,
        }
    }
    /// Sets station `i`'s deadline; returns its packed key.
    #[inline]
    fn set(&mut self, i: usize, t: SimTime, q: u64) -> u128 {
        let k = pack(t, q);
        let old = std::mem::replace(&mut self.key[i], k);
        self.armed += (old == u128::MAX) as u32;
        if self.valid.get() {
            if k < self.min_key.get() {
                self.min_key.set(k);
                self.min_at.set(i);
            } else if self.min_at.get() == i && k > old {
                self.valid.set(false);
            }
        } else if self.armed == 1 {
            self.min_key.set(k);
            self.min_at.set(i);
            self.valid.set(true);
        }
        k
    }
    #[inline]
    fn clear(&mut self, i: usize) {
        let old = std::mem::replace(&mut self.key[i], u128::MAX);
        if old != u128::MAX {
            self.armed -= 1;
            if self.armed == 0 {
                self.min_key.set(u128::MAX);
                self.valid.set(true);
            } else if self.valid.get() && self.min_at.get() == i {
                self.valid.set(false);
            }
        }
    }
    /// (packed key, station) of the earliest deadline, if any.
    #[inline]
    fn min(&self) -> Option<(u128, usize)> {
        if !self.valid.get() {
            let mut best = (u128::MAX, 0);
            for (i, &k) in self.key.iter().enumerate() {
                if k < best.0 {
                    best = (k, i);
                }
            }
            self.min_key.set(best.0);
            self.min_at.set(best.1);
            self.valid.set(true);
        }
        let m = self.min_key.get();
        (m != u128::MAX).then(|| (m, self.min_at.get()))
    }
}

/// The arrivals of one frame at the nodes that hear it: first every signal start (sensed
/// `cca` after arrival), then every signal end, each in order of propagation delay. The frames
/// with arrivals to come are kept beside the agenda (`WifiNetwork::walks`), each with the key
/// of its next arrival, and walked without it: consecutive arrivals with no other event in
/// between are processed back to back, moving from one frame to another where their arrivals
/// interleave (colliding frames reach the stations in different orders). Element k has the
/// sequence number it would have had as a separate agenda entry, so the order of events is
/// the same as with one entry per arrival.
#[derive(Clone, Debug)]
struct Arrivals {
    tx: u32,
    /// The transmitting station.
    from: u32,
    /// What the frame does at the stations it is not for.
    others: transmit::Others,
    order: ArrivalOrder,
    start: SimTime,
    end: SimTime,
    cca: SimDuration,
    base_seq: u64,
    pos: u32,
    /// Packed key of the next arrival.
    key: u128,
}

/// With every station hearing every other, a signal overlaps a locked frame only where both
/// start within one CCA delay plus propagation of each other (the same slot), never within
/// the last CCA delay of a frame of at least 96 us (the shortest 802.11b frame), unless that
/// delay is this large.
const EDGE_CCA_US: u64 = 40;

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
    /// The last instant a signal's energy left this station (a frame's end here, its own
    /// transmissions' included).
    energy_end: SimTime,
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

impl Station {
    /// The station contends for the medium: idle exchange, no response due, and a frame
    /// queued or a backoff pending.
    fn contending(&self) -> bool {
        self.ex == Exchange::Idle
            && self.response.is_none()
            && (!self.txop.queue.is_empty() || self.ca.backoff.is_some())
    }

    /// A frame waits for the medium (no exchange in progress).
    fn frame_waiting(&self) -> bool {
        self.ex == Exchange::Idle && !self.txop.queue.is_empty()
    }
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
    /// No link can lose a frame (`loss.per_attempt` zero, no per-link entry): the per-attempt
    /// loss model never draws.
    lossless: bool,
    /// A signal can overlap only the first or last `cca_busy_delay` of a frame locked at a
    /// receiver (hidden stations with path loss, or a CCA delay comparable to a frame), which
    /// the lock's rx-start and rx-end events alone do not see ([`Self::unseen_overlap`]).
    edge_overlaps: bool,
    /// An arrival that changes its station alone may be walked ahead of the other frame's
    /// pending arrivals at other stations (`transmit::goes_ahead`): standard fidelity, every
    /// node hearing every other, no edge overlaps.
    ahead: bool,
    /// Below this (ns) after an event, nothing it schedules puts a frame on air: SIFS and DIFS
    /// (the earliest response and the earliest grant of a station that just turned idle).
    ahead_gap: u64,
    stations: Vec<Station>,
    rngs: Vec<StationRngs>,
    sources: Vec<Source>,
    agenda: BinaryHeap<Entry>,
    grants: Deadlines,
    arrivals: Vec<Arrivals>,
    free_arrivals: Vec<u32>,
    /// Slots of `arrivals` with arrivals to come (the frames on air: a few).
    walks: Vec<u32>,
    agenda_pops: u64,
    limit: (SimTime, bool),
    navs: Deadlines,
    seq: u64,
    /// The smallest key scheduled since [`Self::on_arrivals`] last looked: lets its walk
    /// keep its bound on the next other event without recomputing the minimum.
    fresh: u128,
    now: SimTime,
    frames: Vec<FrameRecord>,
    meta: Vec<TxMeta>,
    packets: Vec<PacketRecord>,
    draws: Vec<BackoffDraw>,
    out: Vec<NetEvent>,
    /// Inside [`Network::advance_quiet`]: stop at the first outcome.
    quiet: bool,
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
        let link_loss = loss::link_table(cfg);
        let lossless = link_loss.is_empty() && cfg.loss.per_attempt <= 0.0;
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
                energy_end: SimTime::ZERO,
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
        let edge_overlaps = cfg.path_loss.is_some()
            || cfg.phy.cca_busy_delay >= SimDuration::from_micros(EDGE_CCA_US);
        let ahead_gap = phy.sifs.min(ifs.difs).as_nanos();
        let mut net = WifiNetwork {
            cfg: cfg.clone(),
            phy,
            ifs,
            geo,
            link_loss,
            lossless,
            edge_overlaps,
            ahead: cfg.fidelity == Fidelity::Standard && cfg.path_loss.is_none() && !edge_overlaps,
            ahead_gap,
            stations,
            rngs,
            sources: Vec::new(),
            agenda: BinaryHeap::new(),
            grants: Deadlines::new(n),
            arrivals: Vec::new(),
            free_arrivals: Vec::new(),
            walks: Vec::new(),
            agenda_pops: 0,
            limit: (SimTime::ZERO, false),
            navs: Deadlines::new(n),
            seq: 0,
            fresh: u128::MAX,
            now: SimTime::ZERO,
            frames: Vec::new(),
            meta: Vec::new(),
            packets: Vec::new(),
            draws: Vec::new(),
            out: Vec::new(),
            quiet: false,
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
        self.agenda_push(at, self.seq, ev);
    }

    fn agenda_push(&mut self, at: SimTime, q: u64, ev: Ev) {
        let key = pack(at, q);
        self.fresh = self.fresh.min(key);
        self.agenda.push(Entry { key, ev });
    }

    /// The packed key of the next event other than an arrival (`u128::MAX` if none).
    fn next_other(&self) -> u128 {
        let h = self.agenda.peek().map_or(u128::MAX, |e| e.key);
        let g = self.grants.min().map_or(u128::MAX, |(k, _)| k);
        let v = self.navs.min().map_or(u128::MAX, |(k, _)| k);
        h.min(g).min(v)
    }

    /// The packed key of the next arrival and the index of its frame in `walks`
    /// (`(u128::MAX, 0)` if none).
    #[inline(always)]
    fn next_arrival(&self) -> (u128, usize) {
        match self.walks.len() {
            // No frame on air, or one: no scan.
            0 => return (u128::MAX, 0),
            1 => return (self.arrivals[self.walks[0] as usize].key, 0),
            _ => {}
        }
        let mut best = (u128::MAX, 0);
        for (w, &slot) in self.walks.iter().enumerate() {
            let k = self.arrivals[slot as usize].key;
            if k < best.0 {
                best = (k, w);
            }
        }
        best
    }

    /// The packed key of the next event (`u128::MAX` if none).
    fn next_packed(&self) -> u128 {
        self.next_other().min(self.next_arrival().0)
    }

    fn next_key(&self) -> Option<(SimTime, u64)> {
        let k = self.next_packed();
        (k != u128::MAX).then(|| (SimTime::from_nanos((k >> 64) as u64), k as u64))
    }

    fn run(&mut self, limit: SimTime, inclusive: bool) {
        self.limit = (limit, inclusive);
        let limit_key = self.limit_key();
        loop {
            // The next event of each kind, once per step (keys are unique: at most one
            // matches the minimum).
            let h = self.agenda.peek().map_or(u128::MAX, |e| e.key);
            let (g, gi) = self.grants.min().unwrap_or((u128::MAX, 0));
            let (v, vi) = self.navs.min().unwrap_or((u128::MAX, 0));
            let (a, w) = self.next_arrival();
            let other = h.min(g).min(v);
            let k = other.min(a);
            if k >= limit_key || self.yields() {
                break;
            }
            let t = SimTime::from_nanos((k >> 64) as u64);
            self.now = t;
            self.events += 1;
            if k == g {
                self.grants.clear(gi);
                self.on_access(gi, t);
            } else if k == v {
                self.navs.clear(vi);
                self.stations[vi].nav_armed = None;
                self.settle(vi, t);
                self.update_access(vi, t);
            } else if k == a {
                self.on_arrivals(t, w, other);
            } else if let Some(Entry { ev, .. }) = self.agenda.pop() {
                self.agenda_pops += 1;
                self.dispatch(t, ev);
            }
        }
    }

    /// The first key beyond the run's limit (`run` stops at `t > limit`, or at `t == limit`
    /// when the limit is exclusive; keys never have sequence number 0); saturates at
    /// `u128::MAX`, which no event has.
    fn limit_key(&self) -> u128 {
        let (limit, inclusive) = self.limit;
        ((limit.as_nanos() as u128) << 64).saturating_add((inclusive as u128) << 64)
    }

    /// In [`Network::advance_quiet`], whether to stop: an outcome is waiting for the driver.
    fn yields(&self) -> bool {
        self.quiet && !self.out.is_empty()
    }

    fn dispatch(&mut self, now: SimTime, ev: Ev) {
        match ev {
            Ev::Traffic(k) => self.on_traffic(k as usize, now),
            Ev::TxEnd { tx } => self.on_tx_end(tx, now),
            Ev::Respond { node } => self.on_respond(node as usize, now),
            Ev::Timeout { node, generation } => self.on_timeout(node as usize, generation, now),
            Ev::ExchangeEnd { tx } => self.on_exchange_end(tx, now),
        }
    }
}

impl Network for WifiNetwork {
    fn send(&mut self, now: SimTime, req: SendRequest) -> PacketId {
        self.run(now, false);
        self.now = self.now.max(now);
        let keep = self.keep_newest.contains(&req.flow);
        self.enqueue(now, req, keep)
    }

    fn has_own_sources(&self) -> bool {
        !self.sources.is_empty()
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

    fn advance_quiet(&mut self, before: SimTime) {
        self.quiet = true;
        self.run(before, false);
        self.quiet = false;
    }

    fn set_warmup(&mut self, from: SimTime) {
        self.warmup = from;
    }

    fn statistics(&self, end: SimTime) -> Option<NetStats> {
        Some(NetStats::Wifi(Box::new(super::stats::stats(self, end))))
    }

    fn logs(&self) -> NetLogs<'_> {
        NetLogs {
            packets: Some(&self.packets),
            frames: Some(&self.frames),
        }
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
