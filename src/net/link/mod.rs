//! Simple link models: ideal, constant or random delay, Bernoulli loss, per direction.
//!
//! [`LinkNetwork`] is a sans-IO [`Network`] (see [`crate::net`]) for the PBASC loop between
//! named nodes ("plant", "controller"). Every ordered pair of nodes `(src, dst)` is a
//! *direction* with its own delay law, loss probability, optional FIFO discipline, random
//! streams and statistics. A packet sent from `src` to `dst` at `now`:
//!
//! 1. draws a delay `d` from the direction's delay law (always, even if the packet is then lost,
//!    so that the k-th packet of a direction gets the same delay whatever the loss probability:
//!    common random numbers across a loss sweep);
//! 2. is lost with probability `p` (independent Bernoulli trial per packet and direction); a
//!    loss is reported as [`NetEvent::Dropped`] with [`DropReason::LostPostMac`] and `at = now`;
//! 3. otherwise is delivered at `now + d`, or with `fifo = true` at
//!    `max(now + d, previous delivery instant on that direction)`.
//!
//! A broadcast is one independent copy per other node (each copy has its own delay and loss
//! draw on its own direction). Every copy is one outcome: one `Delivered` (with its `dst`) or
//! one `Dropped` (which carries no `dst`; the copies of a broadcast are reported in increasing
//! `dst` order).
//!
//! # Guarantees
//! - Each outcome is reported exactly once, by the first `poll(now)` with `now >= at`, with
//!   `at <= now`, in increasing `(at, send order)`: outcomes due at the same instant come out in
//!   the order their packets were sent (a stable sequence number, as in the kernel).
//! - Zero delay (the ideal link) delivers at the send instant: after `send(now, ..)`,
//!   [`Network::poll_at`] returns `Some(now)` so the caller delivers in the same instant.
//! - Random delays may **reorder** packets of one direction (a later packet with a shorter
//!   delay overtakes an earlier one). `fifo = true` forbids overtaking; it then delays some
//!   packets beyond their drawn delay (head-of-line blocking), so the delivered delay law is no
//!   longer the configured one.
//! - Randomness comes only from [`StreamFactory`] streams with stable keys
//!   `"net.link.<src>-><dst>.delay"` and `"net.link.<src>-><dst>.loss"` (node names, not ids):
//!   adding a node or changing one direction's parameters leaves every other direction's draws
//!   unchanged. Same configuration + seed + run gives the same outcomes.
//!
//! # Delay laws (all delays are integer nanoseconds)
//! - `constant { value }`: exactly `value`.
//! - `uniform { min, max }`: uniform on the integers `[min, max]` ns, drawn with integer
//!   arithmetic (`random_range(min..=max)` on `u64`); mean `(min+max)/2`, variance
//!   `((max-min+1)^2 - 1)/12` ns², i.e. `(max-min)^2/12` in the continuous limit.
//! - `exponential { mean, offset = "0 s" }`: `offset + X`, `X ~ Exp(1/mean)` drawn by inverse
//!   transform `X = -mean * ln(1 - U)`, `U` uniform on `[0, 1)` with 53 bits, computed in f64
//!   seconds and rounded to the nearest ns by [`SimDuration::from_secs_f64`] (so `X` is exact to
//!   about 1 ns, and the rounding is deterministic IEEE-754 arithmetic).
//! - `empirical { table = [["5 ms", 0.5], ["10 ms", 0.5]] }`: a discrete law on the listed
//!   delays; the probabilities must be non-negative and sum to 1 within 1e-6. Drawn by
//!   inverting the cumulative sum with one f64 `U` in `[0, 1)`.
//!
//! # Configuration
//! [`LinkConfig`] is the body of the scenario's `[network]` table for the `ideal`, `delay` and
//! `loss` models (the `model` key itself is the caller's: e.g. an internally tagged enum
//! `#[serde(tag = "model")]` whose variants wrap `LinkConfig`). Every field has a default, and
//! the all-default configuration is the ideal link.
//!
//! ```toml
//! [network]
//! model = "delay"
//! delay = { kind = "uniform", min = "0 ms", max = "20 ms" }
//! loss = 0.3                 # Bernoulli, every direction
//! fifo = false               # default: random delays may reorder
//! [[network.direction]]      # optional per-direction overrides
//! from = "plant"
//! to = "controller"
//! loss = 0.1
//! ```
//!
//! ```
//! use kairos::net::link::{LinkConfig, LinkNetwork};
//! use kairos::net::{Destination, NetEvent, Network, SendRequest};
//! use kairos::rng::StreamFactory;
//! use kairos::time::{SimDuration, SimTime};
//!
//! let cfg: LinkConfig = toml::from_str(r#"delay = { kind = "constant", value = "5 ms" }"#).unwrap();
//! let names = vec!["plant".to_string(), "controller".to_string()];
//! let mut net = LinkNetwork::new(&cfg, &names, &StreamFactory::new(1, 0)).unwrap();
//! let id = net.send(SimTime::ZERO, SendRequest { src: 0, dst: Destination::Node(1), flow: 0, bytes: 64 });
//! let due = net.poll_at().unwrap();
//! assert_eq!(due, SimTime::ZERO + SimDuration::from_millis(5));
//! let mut out = Vec::new();
//! net.poll(due, &mut out);
//! assert_eq!(out, vec![NetEvent::Delivered { id, flow: 0, dst: 1, at: due }]);
//! ```

use std::cmp::Reverse;
use std::collections::{BTreeMap, BTreeSet, BinaryHeap, VecDeque};

use crate::hash::IntMap;

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::net::{
    Destination, DropReason, NetEvent, NetStats, Network, NodeId, PacketId, SendRequest,
};
use crate::rng::{Stream, StreamFactory};
use crate::time::{NANOS_PER_SEC, SimDuration, SimTime};

/// Tolerance on the sum of an empirical table's probabilities.
pub const EMPIRICAL_SUM_TOLERANCE: f64 = 1e-6;

/// The `[network]` table of a link model (`model = "ideal" | "delay" | "loss"`).
#[derive(Clone, Debug, Default, PartialEq, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LinkConfig {
    /// Delay law of every direction (default: zero delay).
    #[serde(default)]
    pub delay: DelaySpec,
    /// Bernoulli loss probability of every direction, in `[0, 1]` (default 0).
    #[serde(default)]
    #[schemars(range(min = 0.0, max = 1.0))]
    pub loss: f64,
    /// Forbid overtaking on every direction (default `false`: random delays may reorder).
    #[serde(default)]
    pub fifo: bool,
    /// Per-direction overrides (`[[network.direction]]`), at most one per ordered pair.
    #[serde(default, rename = "direction")]
    pub directions: Vec<DirectionConfig>,
}

/// Overrides for one ordered pair of nodes; absent fields keep the network-wide value.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DirectionConfig {
    /// Sending node name.
    pub from: String,
    /// Receiving node name.
    pub to: String,
    /// Delay law of this direction.
    #[serde(default)]
    pub delay: Option<DelaySpec>,
    /// Loss probability of this direction, in `[0, 1]`.
    #[serde(default)]
    #[schemars(range(min = 0.0, max = 1.0))]
    pub loss: Option<f64>,
    /// FIFO discipline of this direction.
    #[serde(default)]
    pub fifo: Option<bool>,
}

/// A delay law (`delay = { kind = "...", ... }`); see the module doc for the sampling rules.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DelaySpec {
    /// Always `value`.
    Constant {
        /// The delay.
        value: SimDuration,
    },
    /// Uniform on the integer nanoseconds `[min, max]`.
    Uniform {
        /// Smallest delay.
        min: SimDuration,
        /// Largest delay (inclusive).
        max: SimDuration,
    },
    /// `offset` plus an exponential variable of mean `mean`.
    Exponential {
        /// Mean of the exponential part (not counting the offset).
        mean: SimDuration,
        /// Constant added to every draw (default 0).
        #[serde(default)]
        offset: SimDuration,
    },
    /// A discrete law: `table = [[delay, probability], ...]`.
    Empirical {
        /// `(delay, probability)` pairs; probabilities non-negative, summing to 1.
        table: Vec<(SimDuration, f64)>,
    },
}

impl Default for DelaySpec {
    fn default() -> Self {
        DelaySpec::Constant {
            value: SimDuration::ZERO,
        }
    }
}

/// Why a [`LinkConfig`] was rejected.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LinkConfigError {
    /// Two nodes have the same name (stream keys would collide).
    #[error("duplicate node name {0:?}")]
    DuplicateNode(String),
    /// A node name is empty.
    #[error("empty node name")]
    EmptyNodeName,
    /// A direction override names a node that does not exist.
    #[error("direction override names unknown node {0:?}")]
    UnknownNode(String),
    /// A direction override has `from == to`.
    #[error("direction override from {0:?} to itself")]
    SelfDirection(String),
    /// Two overrides for the same ordered pair.
    #[error("two overrides for direction {from:?} -> {to:?}")]
    DuplicateDirection {
        /// Sending node.
        from: String,
        /// Receiving node.
        to: String,
    },
    /// A loss probability outside `[0, 1]` or NaN.
    #[error("loss probability {value} of {place} is not in [0, 1]")]
    LossOutOfRange {
        /// The value given.
        value: f64,
        /// `"network"` or `"<from> -> <to>"`.
        place: String,
    },
    /// `uniform` with `min > max`.
    #[error("uniform delay of {place}: min {min} > max {max}")]
    UniformMinAboveMax {
        /// Smallest delay given.
        min: SimDuration,
        /// Largest delay given.
        max: SimDuration,
        /// `"network"` or `"<from> -> <to>"`.
        place: String,
    },
    /// An empirical table that is empty, has a negative/NaN probability, or does not sum to 1.
    #[error("empirical delay table of {place}: {reason}")]
    BadEmpiricalTable {
        /// What is wrong.
        reason: String,
        /// `"network"` or `"<from> -> <to>"`.
        place: String,
    },
}

/// A validated delay law, ready to sample.
#[derive(Clone, Debug)]
enum DelayLaw {
    Constant(u64),
    Uniform {
        min_ns: u64,
        max_ns: u64,
    },
    Exponential {
        offset_ns: u64,
        mean_s: f64,
    },
    Empirical {
        delays_ns: Vec<u64>,
        cumulative: Vec<f64>,
    },
}

impl DelayLaw {
    fn from_spec(spec: &DelaySpec, place: &str) -> Result<DelayLaw, LinkConfigError> {
        Ok(match spec {
            DelaySpec::Constant { value } => DelayLaw::Constant(value.as_nanos()),
            DelaySpec::Uniform { min, max } => {
                if min > max {
                    return Err(LinkConfigError::UniformMinAboveMax {
                        min: *min,
                        max: *max,
                        place: place.to_string(),
                    });
                }
                if min == max {
                    DelayLaw::Constant(min.as_nanos())
                } else {
                    DelayLaw::Uniform {
                        min_ns: min.as_nanos(),
                        max_ns: max.as_nanos(),
                    }
                }
            }
            DelaySpec::Exponential { mean, offset } => {
                if mean.is_zero() {
                    DelayLaw::Constant(offset.as_nanos())
                } else {
                    DelayLaw::Exponential {
                        offset_ns: offset.as_nanos(),
                        mean_s: mean.as_secs_f64(),
                    }
                }
            }
            DelaySpec::Empirical { table } => {
                let bad = |reason: String| LinkConfigError::BadEmpiricalTable {
                    reason,
                    place: place.to_string(),
                };
                if table.is_empty() {
                    return Err(bad("the table is empty".into()));
                }
                let mut cumulative = Vec::with_capacity(table.len());
                let mut sum = 0.0;
                for (d, p) in table {
                    if !(p.is_finite() && *p >= 0.0) {
                        return Err(bad(format!("probability {p} of delay {d} is not >= 0")));
                    }
                    sum += p;
                    cumulative.push(sum);
                }
                if (sum - 1.0).abs() > EMPIRICAL_SUM_TOLERANCE {
                    return Err(bad(format!("probabilities sum to {sum}, not 1")));
                }
                DelayLaw::Empirical {
                    delays_ns: table.iter().map(|(d, _)| d.as_nanos()).collect(),
                    cumulative,
                }
            }
        })
    }

    /// One delay in ns; a constant law consumes no randomness.
    fn sample(&self, rng: &mut Stream) -> u64 {
        match self {
            DelayLaw::Constant(ns) => *ns,
            DelayLaw::Uniform { min_ns, max_ns } => rng.random_range(*min_ns..=*max_ns),
            DelayLaw::Exponential { offset_ns, mean_s } => {
                let u: f64 = rng.random();
                let x = -mean_s * (1.0 - u).ln();
                offset_ns.saturating_add(SimDuration::from_secs_f64(x).as_nanos())
            }
            DelayLaw::Empirical {
                delays_ns,
                cumulative,
            } => {
                let total = *cumulative.last().expect("validated non-empty");
                let u = rng.random::<f64>() * total;
                let i = cumulative.partition_point(|&c| c <= u);
                delays_ns[i.min(delays_ns.len() - 1)]
            }
        }
    }
}

/// A link network's statistics at the end of a run (the `network` object of `summary.json`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LinkStats {
    /// Always `"link"`.
    pub model: &'static str,
    /// The directions that carried at least one packet, in `(src, dst)` id order.
    pub directions: Vec<LinkDirectionFigures>,
    /// Over every direction.
    pub total: LinkFigures,
}

/// One direction's figures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LinkDirectionFigures {
    /// Sending node.
    pub from: String,
    /// Receiving node.
    pub to: String,
    /// Its counters.
    #[serde(flatten)]
    pub figures: LinkFigures,
}

/// Counters and delays of a direction (or of all), as the summary shows them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct LinkFigures {
    /// Packets handed to it.
    pub sent: u64,
    /// Packets delivered.
    pub delivered: u64,
    /// Packets lost.
    pub lost: u64,
    /// Neither delivered nor lost at the end.
    pub in_flight: u64,
    /// `lost / sent` (null without packets).
    pub loss_rate: Option<f64>,
    /// Mean delay of delivered packets (s; null if none).
    pub delay_mean_s: Option<f64>,
    /// Largest delay of a delivered packet (s; null if none).
    pub delay_max_s: Option<f64>,
}

impl From<&DirectionStats> for LinkFigures {
    fn from(s: &DirectionStats) -> LinkFigures {
        LinkFigures {
            sent: s.sent,
            delivered: s.delivered,
            lost: s.lost,
            in_flight: s.in_flight(),
            loss_rate: s.loss_rate(),
            delay_mean_s: s.delay_mean_s(),
            delay_max_s: (s.delivered > 0).then(|| s.delay_max_ns as f64 / NANOS_PER_SEC as f64),
        }
    }
}

/// Counters of one direction.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DirectionStats {
    /// Packets (copies, for broadcast) handed to this direction.
    pub sent: u64,
    /// Packets delivered so far (reported by `poll`).
    pub delivered: u64,
    /// Packets lost (decided at send time).
    pub lost: u64,
    /// Sum of the delays of delivered packets, in ns (delivery instant minus send instant,
    /// including any FIFO hold).
    pub delay_sum_ns: u128,
    /// Largest delay of a delivered packet, in ns.
    pub delay_max_ns: u64,
}

impl DirectionStats {
    /// Packets sent but neither delivered nor lost yet.
    pub fn in_flight(&self) -> u64 {
        self.sent - self.delivered - self.lost
    }
    /// `lost / sent` (the unbiased estimate of the loss probability: losses are decided at
    /// send time), or `None` if nothing was sent.
    pub fn loss_rate(&self) -> Option<f64> {
        (self.sent > 0).then(|| self.lost as f64 / self.sent as f64)
    }
    /// Mean delay of delivered packets in seconds, or `None` if none was delivered.
    pub fn delay_mean_s(&self) -> Option<f64> {
        (self.delivered > 0)
            .then(|| self.delay_sum_ns as f64 / self.delivered as f64 / NANOS_PER_SEC as f64)
    }
}

/// One direction, small because a run of many nodes looks its directions up once per packet:
/// its parameters are an index into [`LinkNetwork`]'s `params` (the default set is shared),
/// and its two streams are kept apart, and only when its law or its loss draws (`None` for a
/// constant delay with loss 0 or 1; a ChaCha stream is about 330 bytes).
struct Direction {
    /// `src * n + dst`.
    key: usize,
    /// Index of its (delay law, loss, fifo) in `params`.
    params: u32,
    last_delivery: SimTime,
    stats: DirectionStats,
    /// (delay stream, loss stream).
    rngs: Option<Box<(Stream, Stream)>>,
}

/// One pending outcome, ordered by `(at, seq)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
struct Pending {
    at: SimTime,
    seq: u64,
    sent_at: SimTime,
    /// Index of its direction in `dirs`.
    dir: u32,
    id: PacketId,
    flow: u32,
    dst: NodeId,
    lost: bool,
}

/// Ideal, delayed and lossy links between named nodes; see the module doc.
///
/// Memory is O(n + directions used + overrides), not O(n²): a direction (its parameters, its
/// two random streams, its counters) is created when it first carries a packet. Its streams
/// depend only on (seed, run, key), so creating them late draws the same numbers.
pub struct LinkNetwork {
    names: Vec<String>,
    /// The index in `params` of each `[[network.direction]]` override, by `src * n + dst`.
    overrides: BTreeMap<usize, u32>,
    /// The directions that carried a packet, in the order they first did (`dir_of` finds them).
    dirs: Vec<Direction>,
    /// (delay law, loss, fifo): the network-wide set first, then one per
    /// `[[network.direction]]` override, in the order given.
    params: Vec<(DelayLaw, f64, bool)>,
    /// `src * n + dst` → index in `dirs`.
    dir_of: IntMap<usize, u32>,
    streams: StreamFactory,
    /// Pending outcomes out of time order (a random delay shorter than an earlier one's).
    queue: BinaryHeap<Reverse<Pending>>,
    /// Pending outcomes in `(at, seq)` order: every outcome no earlier than the last one
    /// here goes to the back (an ideal or constant-delay link: all of them), so the heap
    /// holds only the rest. Outcomes leave in `(at, seq)` order from the two together.
    in_order: VecDeque<Pending>,
    next_id: PacketId,
    next_seq: u64,
    /// Packets sent before it are not counted in the statistics.
    warmup: SimTime,
}

impl LinkNetwork {
    /// Builds the network for nodes `node_names` (node id = index in the slice).
    ///
    /// Each direction `(src, dst)` gets streams `"net.link.<src>-><dst>.delay"` and
    /// `"net.link.<src>-><dst>.loss"` from `streams`. Sends with `src == dst` use the
    /// network-wide parameters (no override may name them).
    pub fn new(
        cfg: &LinkConfig,
        node_names: &[String],
        streams: &StreamFactory,
    ) -> Result<LinkNetwork, LinkConfigError> {
        let mut seen = BTreeSet::new();
        for name in node_names {
            if name.is_empty() {
                return Err(LinkConfigError::EmptyNodeName);
            }
            if !seen.insert(name.as_str()) {
                return Err(LinkConfigError::DuplicateNode(name.clone()));
            }
        }
        check_loss(cfg.loss, "network")?;
        let law = DelayLaw::from_spec(&cfg.delay, "network")?;
        let n = node_names.len();
        let by_name: std::collections::HashMap<&str, usize> = node_names
            .iter()
            .enumerate()
            .map(|(i, x)| (x.as_str(), i))
            .collect();
        let index = |name: &str| {
            by_name
                .get(name)
                .copied()
                .ok_or_else(|| LinkConfigError::UnknownNode(name.to_string()))
        };
        let default = (law, cfg.loss, cfg.fifo);
        let mut params = vec![default.clone()];
        let mut overrides = BTreeMap::new();
        for o in &cfg.directions {
            let (s, d) = (index(&o.from)?, index(&o.to)?);
            if s == d {
                return Err(LinkConfigError::SelfDirection(o.from.clone()));
            }
            if overrides.contains_key(&(s * n + d)) {
                return Err(LinkConfigError::DuplicateDirection {
                    from: o.from.clone(),
                    to: o.to.clone(),
                });
            }
            let place = format!("{} -> {}", o.from, o.to);
            let mut p = default.clone();
            if let Some(spec) = &o.delay {
                p.0 = DelayLaw::from_spec(spec, &place)?;
            }
            if let Some(loss) = o.loss {
                check_loss(loss, &place)?;
                p.1 = loss;
            }
            if let Some(fifo) = o.fifo {
                p.2 = fifo;
            }
            overrides.insert(s * n + d, params.len() as u32);
            params.push(p);
        }
        Ok(LinkNetwork {
            names: node_names.to_vec(),
            overrides,
            dirs: Vec::new(),
            params,
            dir_of: IntMap::default(),
            in_order: VecDeque::new(),
            warmup: SimTime::ZERO,
            streams: *streams,
            queue: BinaryHeap::new(),
            next_id: 0,
            next_seq: 0,
        })
    }

    /// The direction `i = src * n + dst`, created with its parameters and streams when it
    /// first carries a packet.
    fn direction(&mut self, i: usize) -> usize {
        match self.dir_of.get(&i) {
            Some(&slot) => slot as usize,
            None => {
                let n = self.names.len();
                let params = self.overrides.get(&i).map_or(0, |&k| k as usize);
                let (law, loss, _) = &self.params[params];
                let draws = !matches!(law, DelayLaw::Constant(_)) || (*loss != 0.0 && *loss != 1.0);
                let rngs = draws.then(|| {
                    let key = format!("net.link.{}->{}", self.names[i / n], self.names[i % n]);
                    Box::new((
                        self.streams.stream(&format!("{key}.delay")),
                        self.streams.stream(&format!("{key}.loss")),
                    ))
                });
                let slot = self.dirs.len() as u32;
                self.dirs.push(Direction {
                    key: i,
                    params: params as u32,
                    last_delivery: SimTime::ZERO,
                    stats: DirectionStats::default(),
                    rngs,
                });
                self.dir_of.insert(i, slot);
                slot as usize
            }
        }
    }

    /// The ideal network on `n_nodes` nodes (named `"0"`, `"1"`, ...): zero delay, no loss.
    pub fn ideal(n_nodes: usize) -> LinkNetwork {
        let names: Vec<String> = (0..n_nodes).map(|i| i.to_string()).collect();
        LinkNetwork::new(&LinkConfig::default(), &names, &StreamFactory::new(0, 0))
            .expect("the default configuration is valid")
    }

    /// Number of nodes.
    pub fn n_nodes(&self) -> usize {
        self.names.len()
    }

    /// Statistics of direction `src -> dst` (zero for a direction that carried nothing), or
    /// `None` if either is not a node.
    pub fn stats(&self, src: NodeId, dst: NodeId) -> Option<DirectionStats> {
        let n = self.n_nodes();
        let (s, d) = (src as usize, dst as usize);
        (s < n && d < n).then(|| {
            self.dir_of
                .get(&(s * n + d))
                .map_or_else(DirectionStats::default, |&k| self.dirs[k as usize].stats)
        })
    }

    fn enqueue(&mut self, now: SimTime, id: PacketId, flow: u32, src: usize, dst: usize) {
        let n = self.n_nodes();
        let dir_index = src * n + dst;
        let counted = now >= self.warmup;
        let slot = self.direction(dir_index);
        let dir = &mut self.dirs[slot];
        let (law, loss, fifo) = &self.params[dir.params as usize];
        // A constant delay, and p = 0 or p = 1, consume no randomness; otherwise one Bernoulli
        // trial (rand compares one u64 draw with round(p * 2^64): integer arithmetic).
        let (delay_ns, lost) = match (law, *loss, dir.rngs.as_deref_mut()) {
            (&DelayLaw::Constant(ns), 0.0, _) => (ns, false),
            (&DelayLaw::Constant(ns), 1.0, _) => (ns, true),
            (law, p, Some((delay_rng, loss_rng))) => {
                let d = law.sample(delay_rng);
                let lost = match p {
                    0.0 => false,
                    1.0 => true,
                    p => loss_rng.random_bool(p),
                };
                (d, lost)
            }
            (_, _, None) => unreachable!("a direction that draws has its streams"),
        };
        dir.stats.sent += u64::from(counted);
        let at = if lost {
            dir.stats.lost += u64::from(counted);
            now
        } else {
            let mut at = now
                .checked_add(SimDuration::from_nanos(delay_ns))
                .unwrap_or(SimTime::MAX);
            if *fifo {
                at = at.max(dir.last_delivery);
                dir.last_delivery = at;
            }
            at
        };
        let seq = self.next_seq;
        self.next_seq += 1;
        let p = Pending {
            at,
            seq,
            sent_at: now,
            dir: slot as u32,
            id,
            flow,
            dst: dst as NodeId,
            lost,
        };
        // `seq` grows, so an outcome at or after the last in-order one is in order.
        if self.in_order.back().is_none_or(|b| b.at <= at) {
            self.in_order.push_back(p);
        } else {
            self.queue.push(Reverse(p));
        }
    }

    /// The earliest pending outcome by `(at, seq)`, removed if `take`.
    fn next_pending(&mut self, now: SimTime) -> Option<Pending> {
        let heap = self.queue.peek().map(|Reverse(p)| *p);
        let fifo = self.in_order.front().copied();
        let from_heap = match (heap, fifo) {
            (Some(h), Some(f)) => h < f,
            (Some(_), None) => true,
            (None, Some(_)) => false,
            (None, None) => return None,
        };
        let p = if from_heap { heap? } else { fifo? };
        if p.at > now {
            return None;
        }
        if from_heap {
            self.queue.pop();
        } else {
            self.in_order.pop_front();
        }
        Some(p)
    }
}

fn check_loss(p: f64, place: &str) -> Result<(), LinkConfigError> {
    if (0.0..=1.0).contains(&p) {
        Ok(())
    } else {
        Err(LinkConfigError::LossOutOfRange {
            value: p,
            place: place.to_string(),
        })
    }
}

impl Network for LinkNetwork {
    /// # Panics
    /// If `req.src` or a unicast `req.dst` is not a node id (`>= n_nodes`): a caller bug.
    fn send(&mut self, now: SimTime, req: SendRequest) -> PacketId {
        let n = self.n_nodes();
        let src = req.src as usize;
        assert!(src < n, "LinkNetwork::send: source node {src} of {n} nodes");
        let id = self.next_id;
        self.next_id += 1;
        match req.dst {
            Destination::Node(dst) => {
                let dst = dst as usize;
                assert!(
                    dst < n,
                    "LinkNetwork::send: destination node {dst} of {n} nodes"
                );
                self.enqueue(now, id, req.flow, src, dst);
            }
            Destination::Broadcast => {
                for dst in (0..n).filter(|&d| d != src) {
                    self.enqueue(now, id, req.flow, src, dst);
                }
            }
        }
        id
    }

    fn set_warmup(&mut self, from: SimTime) {
        self.warmup = from;
    }

    fn poll_at(&self) -> Option<SimTime> {
        let heap = self.queue.peek().map(|Reverse(p)| p.at);
        let fifo = self.in_order.front().map(|p| p.at);
        match (heap, fifo) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    fn poll(&mut self, now: SimTime, out: &mut Vec<NetEvent>) {
        while let Some(p) = self.next_pending(now) {
            if p.lost {
                out.push(NetEvent::Dropped {
                    id: p.id,
                    flow: p.flow,
                    src: (self.dirs[p.dir as usize].key / self.names.len()) as NodeId,
                    at: p.at,
                    reason: DropReason::LostPostMac,
                });
            } else {
                let counted = p.sent_at >= self.warmup;
                let stats = &mut self.dirs[p.dir as usize].stats;
                let delay_ns = (p.at - p.sent_at).as_nanos();
                if counted {
                    stats.delivered += 1;
                    stats.delay_sum_ns += u128::from(delay_ns);
                    stats.delay_max_ns = stats.delay_max_ns.max(delay_ns);
                }
                out.push(NetEvent::Delivered {
                    id: p.id,
                    flow: p.flow,
                    dst: p.dst,
                    at: p.at,
                });
            }
        }
    }

    /// One entry per direction that carried at least one packet, in `(src, dst)` id order,
    /// and the totals ([`LinkStats`]).
    fn statistics(&self, _end: SimTime) -> Option<NetStats> {
        let n = self.n_nodes();
        let mut total = DirectionStats::default();
        let mut directions = Vec::new();
        // In (src, dst) id order: the directions that carried a packet, sorted.
        let mut used: Vec<&Direction> = self.dirs.iter().collect();
        used.sort_unstable_by_key(|d| d.key);
        for d in used {
            let i = d.key;
            if d.stats.sent == 0 {
                continue;
            }
            total.sent += d.stats.sent;
            total.delivered += d.stats.delivered;
            total.lost += d.stats.lost;
            total.delay_sum_ns += d.stats.delay_sum_ns;
            total.delay_max_ns = total.delay_max_ns.max(d.stats.delay_max_ns);
            directions.push(LinkDirectionFigures {
                from: self.names[i / n].clone(),
                to: self.names[i % n].clone(),
                figures: LinkFigures::from(&d.stats),
            });
        }
        Some(NetStats::Link(LinkStats {
            model: "link",
            directions,
            total: LinkFigures::from(&total),
        }))
    }
}

#[cfg(test)]
mod tests;
