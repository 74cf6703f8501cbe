//! The channel's statistics as typed records: throughput, collision probability, channel use,
//! MAC access delay, drops by cause, fairness and the conservation line. Units in the field
//! names; `output::network` turns them into the `network` object of `summary.json` (every
//! field is documented in `docs/wifi.md`).

use super::config::Fidelity;
use super::log::Outcome;
use super::network::{StationStats, WifiNetwork};
use crate::net::{Destination, NodeId};
use crate::time::{SimDuration, SimTime};
use serde::Serialize;

/// Nearest-rank percentiles and mean of a set of durations, in microseconds (only `count`
/// when there are none).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DelayStatsUs {
    /// Number of values.
    pub count: usize,
    /// Mean (us).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean: Option<f64>,
    /// Median, nearest rank (us).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p50: Option<f64>,
    /// 90th percentile, nearest rank (us).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p90: Option<f64>,
    /// 99th percentile, nearest rank (us).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p99: Option<f64>,
    /// Largest value (us).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max: Option<f64>,
}

/// Nearest-rank percentiles and mean of a set of durations, in microseconds.
pub fn delay_stats_us(values: &mut [SimDuration]) -> DelayStatsUs {
    if values.is_empty() {
        return DelayStatsUs {
            count: 0,
            mean: None,
            p50: None,
            p90: None,
            p99: None,
            max: None,
        };
    }
    values.sort_unstable();
    let n = values.len();
    let us = |d: SimDuration| d.as_nanos() as f64 / 1000.0;
    let pct = |p: f64| {
        let rank = ((p * n as f64).ceil() as usize).clamp(1, n);
        us(values[rank - 1])
    };
    let sum: u128 = values.iter().map(|d| d.as_nanos() as u128).sum();
    DelayStatsUs {
        count: n,
        mean: Some(sum as f64 / n as f64 / 1000.0),
        p50: Some(pct(0.50)),
        p90: Some(pct(0.90)),
        p99: Some(pct(0.99)),
        max: Some(us(values[n - 1])),
    }
}

/// Jain's fairness index (sum x)^2 / (n sum x^2) of non-negative values (1 for no values).
pub fn jain_index(x: &[f64]) -> f64 {
    let s: f64 = x.iter().sum();
    let s2: f64 = x.iter().map(|v| v * v).sum();
    if x.is_empty() || s2 == 0.0 {
        1.0
    } else {
        s * s / (x.len() as f64 * s2)
    }
}

/// Time in [0, end] during which at least one frame was on air (at its transmitter).
pub fn busy_time(net: &WifiNetwork, end: SimTime) -> SimDuration {
    let mut busy = SimDuration::ZERO;
    let mut cur: Option<(SimTime, SimTime)> = None;
    // Frames are logged in order of start.
    for f in net.frame_log() {
        let (s, e) = (f.start.min(end), f.end.min(end));
        match cur {
            Some((cs, ce)) if s <= ce => cur = Some((cs, ce.max(e))),
            Some((cs, ce)) => {
                busy += ce - cs;
                cur = Some((s, e));
            }
            None => cur = Some((s, e)),
        }
    }
    if let Some((cs, ce)) = cur {
        busy += ce - cs;
    }
    busy
}

/// Counts of packet outcomes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Conservation {
    /// Packets handed to the MAC.
    pub enqueued: u64,
    /// Delivered to the application.
    pub delivered: u64,
    /// Discarded at the retry limit.
    pub dropped_retry_limit: u64,
    /// Dropped by the queue.
    pub dropped_queue: u64,
    /// Lost after the MAC.
    pub lost_post_mac: u64,
    /// Still in the MAC.
    pub still_queued: u64,
}

impl Conservation {
    /// `enqueued = delivered + dropped + lost + still queued`.
    pub fn holds(&self) -> bool {
        self.enqueued
            == self.delivered
                + self.dropped_retry_limit
                + self.dropped_queue
                + self.lost_post_mac
                + self.still_queued
    }
}

impl Conservation {
    fn count(&mut self, outcome: Option<Outcome>) {
        self.enqueued += 1;
        match outcome {
            Some(Outcome::Delivered) => self.delivered += 1,
            Some(Outcome::DroppedRetryLimit) => self.dropped_retry_limit += 1,
            Some(Outcome::DroppedQueue) => self.dropped_queue += 1,
            Some(Outcome::LostPostMac) => self.lost_post_mac += 1,
            None => self.still_queued += 1,
        }
    }
}

/// Outcome counts, for all nodes (`None`) or one source node.
pub fn conservation(net: &WifiNetwork, node: Option<NodeId>) -> Conservation {
    let mut c = Conservation::default();
    for p in net.packets() {
        if node.is_some_and(|n| n != p.src) {
            continue;
        }
        c.count(p.outcome);
    }
    c
}

/// Outcome counts with the conservation check, as the summary shows them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct ConservationLine {
    /// Packets handed to the MAC.
    pub enqueued: u64,
    /// Delivered to the application.
    pub delivered: u64,
    /// Discarded at the retry limit.
    pub dropped_retry_limit: u64,
    /// Dropped by the queue.
    pub dropped_queue: u64,
    /// Lost after the MAC.
    pub lost_post_mac: u64,
    /// Still in the MAC.
    pub still_queued: u64,
    /// `enqueued = delivered + dropped + lost + still queued`.
    pub holds: bool,
}

impl From<&Conservation> for ConservationLine {
    fn from(c: &Conservation) -> ConservationLine {
        ConservationLine {
            enqueued: c.enqueued,
            delivered: c.delivered,
            dropped_retry_limit: c.dropped_retry_limit,
            dropped_queue: c.dropped_queue,
            lost_post_mac: c.lost_post_mac,
            still_queued: c.still_queued,
            holds: c.holds(),
        }
    }
}

/// One station's figures (`nodes[]`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NodeFigures {
    /// Node id.
    pub id: NodeId,
    /// Node name.
    pub name: Option<String>,
    /// Payload bits delivered from this node per second of the window.
    pub throughput_bit_per_s: f64,
    /// Payload bytes delivered from this node.
    pub delivered_payload_bytes: u64,
    /// Channel accesses won.
    pub attempts: u64,
    /// Attempts that failed.
    pub failed_attempts: u64,
    /// `failed_attempts / unicast attempts` (0 without unicast attempts).
    pub collision_probability: f64,
    /// Receptions that ended in a PHY error or bad FCS.
    pub rx_errors: u64,
    /// Frames its per-attempt loss destroyed.
    pub per_attempt_losses: u64,
    /// Time its transmissions were on air (s).
    pub airtime_s: f64,
    /// MAC access delay of its delivered packets.
    pub access_delay_us: DelayStatsUs,
    /// Outcomes of its packets.
    pub packets: ConservationLine,
}

/// Drops by cause (`total.drops_by_cause`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct DropsByCause {
    /// Discarded at the retry limit.
    pub dropped_retry_limit: u64,
    /// Dropped by the queue.
    pub dropped_queue: u64,
    /// Lost after the MAC.
    pub lost_post_mac: u64,
}

/// The whole channel's figures (`total`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TotalFigures {
    /// Payload bits delivered per second of the window.
    pub throughput_bit_per_s: f64,
    /// Channel accesses won.
    pub attempts: u64,
    /// Attempts that failed.
    pub failed_attempts: u64,
    /// `failed_attempts / unicast attempts`.
    pub collision_probability: f64,
    /// `failed_attempts / attempts`.
    pub attempt_loss_rate: f64,
    /// Packets not delivered / finished packets.
    pub delivery_loss_rate: f64,
    /// Fraction of the window with a frame on air.
    pub channel_busy_fraction: f64,
    /// MAC access delay of every delivered packet.
    pub access_delay_us: DelayStatsUs,
    /// Drops by cause.
    pub drops_by_cause: DropsByCause,
    /// Jain's index of the per-node throughputs (nodes that sent).
    pub jain_fairness_index: f64,
    /// Unicast packets the MAC delivered (including those lost after it).
    pub mac_delivered_unicast_packets: usize,
}

/// One traffic source's draw counters (`traffic_sources[]`).
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct SourceFigures {
    /// Source name.
    pub name: String,
    /// Its flow.
    pub flow: crate::net::FlowId,
    /// Random draws (on-off and disturbance sources).
    pub draws: u64,
    /// Draws that enqueued a packet.
    pub draws_enqueuing: u64,
}

/// The channel's statistics at the end of a run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WifiStats {
    /// Always `"wifi80211b"`.
    pub model: &'static str,
    /// `"standard"` or `"truetime"`.
    pub fidelity: &'static str,
    /// Length of the measurement window (s).
    pub duration_s: f64,
    /// Per station, by node id.
    pub nodes: Vec<NodeFigures>,
    /// The whole channel.
    pub total: TotalFigures,
    /// Outcomes of every counted packet.
    pub conservation: ConservationLine,
    /// Traffic sources.
    pub traffic_sources: Vec<SourceFigures>,
    /// Internal events of the model.
    pub events_processed: u64,
    /// `events_processed / delivered`.
    pub events_per_delivered_packet: f64,
    /// Start of the measurement window (s), with a warm-up.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub warmup_s: Option<f64>,
}

/// Every station's counters, by node id. Without a warm-up, the channel's own counters; with
/// one (`from` > 0), the packet-derived ones over the packets enqueued at or after `from`, in
/// one pass over the packet log: attempts, failed attempts (every attempt of a packet except
/// the one the MAC delivered, or the last one of a packet still in the MAC at the end;
/// broadcast attempts never fail), unicast attempts, delivered packets and payload bytes. The
/// other counters (receive errors, per-attempt losses, airtime) stay the whole run's.
fn station_counters(net: &WifiNetwork, from: SimTime) -> Vec<StationStats> {
    let n = net.node_count();
    let mut st: Vec<StationStats> = (0..n as NodeId)
        .map(|id| net.station_stats(id).unwrap_or_default())
        .collect();
    if from == SimTime::ZERO {
        return st;
    }
    for s in &mut st {
        (s.attempts, s.failed_attempts, s.unicast_attempts) = (0, 0, 0);
        (s.delivered, s.delivered_bytes) = (0, 0);
    }
    for p in net.packets().iter().filter(|p| p.t_enqueue >= from) {
        let Some(s) = st.get_mut(p.src as usize) else {
            continue;
        };
        let a = u64::from(p.attempts);
        s.attempts += a;
        if matches!(p.dst, Destination::Node(_)) {
            s.unicast_attempts += a;
            // A packet the MAC delivered: all attempts but the last failed; a packet still
            // in the MAC at the end: its last attempt is taken as pending, not failed.
            s.failed_attempts += match p.outcome {
                Some(Outcome::Delivered | Outcome::LostPostMac) | None => a.saturating_sub(1),
                Some(Outcome::DroppedRetryLimit | Outcome::DroppedQueue) => a,
            };
        }
        if p.outcome == Some(Outcome::Delivered) {
            s.delivered += 1;
            s.delivered_bytes += u64::from(p.bytes);
        }
    }
    st
}

/// Builds the summary (see `docs/wifi.md` for every field). With a warm-up
/// ([`Network::set_warmup`](crate::net::Network::set_warmup)) the figures count only packets
/// enqueued at or after it, rates are per second of the window [warmup, end], and the busy
/// fraction is that of the window.
pub fn stats(net: &WifiNetwork, end: SimTime) -> WifiStats {
    let from = net.warmup.min(end);
    let window = from > SimTime::ZERO;
    let dur_s = (end - from).as_secs_f64();
    let mut nodes = Vec::new();
    let mut thr = Vec::new();
    let (mut att, mut fail, mut uni) = (0u64, 0u64, 0u64);
    let mut all_delays = Vec::new();
    // One pass over the packet log (not one per node): outcome counts and access delays by
    // source node, each in packet order.
    let n = net.node_count();
    let mut per_node = vec![Conservation::default(); n];
    let mut node_delays: Vec<Vec<SimDuration>> = vec![Vec::new(); n];
    for p in net.packets().iter().filter(|p| p.t_enqueue >= from) {
        if let Some(c) = per_node.get_mut(p.src as usize) {
            c.count(p.outcome);
            if let Some(d) = p.access_delay() {
                node_delays[p.src as usize].push(d);
            }
        }
    }
    let counters = station_counters(net, from);
    for id in 0..n as NodeId {
        let s = counters[id as usize];
        let c = per_node[id as usize];
        let mut delays = std::mem::take(&mut node_delays[id as usize]);
        all_delays.extend_from_slice(&delays);
        let t = if dur_s > 0.0 {
            8.0 * s.delivered_bytes as f64 / dur_s
        } else {
            0.0
        };
        if c.enqueued > 0 {
            thr.push(t);
        }
        att += s.attempts;
        fail += s.failed_attempts;
        uni += s.unicast_attempts;
        nodes.push(NodeFigures {
            id,
            name: net.node_name(id).map(str::to_string),
            throughput_bit_per_s: t,
            delivered_payload_bytes: s.delivered_bytes,
            attempts: s.attempts,
            failed_attempts: s.failed_attempts,
            collision_probability: if s.unicast_attempts > 0 {
                s.failed_attempts as f64 / s.unicast_attempts as f64
            } else {
                0.0
            },
            rx_errors: s.rx_errors,
            per_attempt_losses: s.per_attempt_losses,
            airtime_s: s.airtime.as_secs_f64(),
            access_delay_us: delay_stats_us(&mut delays),
            packets: ConservationLine::from(&c),
        });
    }
    let c = if window {
        per_node.iter().fold(Conservation::default(), |mut a, n| {
            a.enqueued += n.enqueued;
            a.delivered += n.delivered;
            a.dropped_retry_limit += n.dropped_retry_limit;
            a.dropped_queue += n.dropped_queue;
            a.lost_post_mac += n.lost_post_mac;
            a.still_queued += n.still_queued;
            a
        })
    } else {
        conservation(net, None)
    };
    let total_bytes: u64 = counters.iter().map(|s| s.delivered_bytes).sum();
    let finished = c.delivered + c.dropped_retry_limit + c.dropped_queue + c.lost_post_mac;
    let unicast_delivered_mac = net
        .packets()
        .iter()
        .filter(|p| p.t_enqueue >= from && matches!(p.dst, Destination::Node(_)))
        .filter(|p| matches!(p.outcome, Some(Outcome::Delivered | Outcome::LostPostMac)))
        .count();
    let events = net.events_processed();
    let traffic_sources = net
        .sources()
        .iter()
        .map(|s| SourceFigures {
            name: s.name.clone(),
            flow: s.flow,
            draws: s.draws,
            draws_enqueuing: s.hits,
        })
        .collect();
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { 0.0 };
    WifiStats {
        model: "wifi80211b",
        fidelity: match net.config().fidelity {
            Fidelity::Standard => "standard",
            Fidelity::Truetime => "truetime",
        },
        duration_s: dur_s,
        nodes,
        total: TotalFigures {
            throughput_bit_per_s: ratio(8.0 * total_bytes as f64, dur_s),
            attempts: att,
            failed_attempts: fail,
            collision_probability: ratio(fail as f64, uni as f64),
            attempt_loss_rate: ratio(fail as f64, att as f64),
            delivery_loss_rate: ratio(
                (c.dropped_retry_limit + c.dropped_queue + c.lost_post_mac) as f64,
                finished as f64,
            ),
            channel_busy_fraction: if end > from {
                (busy_time(net, end) - busy_time(net, from)).as_nanos() as f64
                    / (end - from).as_nanos() as f64
            } else {
                0.0
            },
            access_delay_us: delay_stats_us(&mut all_delays),
            drops_by_cause: DropsByCause {
                dropped_retry_limit: c.dropped_retry_limit,
                dropped_queue: c.dropped_queue,
                lost_post_mac: c.lost_post_mac,
            },
            jain_fairness_index: jain_index(&thr),
            mac_delivered_unicast_packets: unicast_delivered_mac,
        },
        conservation: ConservationLine::from(&c),
        traffic_sources,
        events_processed: events,
        events_per_delivered_packet: ratio(events as f64, c.delivered as f64),
        warmup_s: window.then(|| from.as_secs_f64()),
    }
}
