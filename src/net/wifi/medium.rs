//! The shared medium: geometry (propagation delay, connectivity) and the per-receiver
//! reception rule.
//!
//! - Propagation delay from node positions, distance / c with c = 299 792 458 m/s, rounded to
//!   the nanosecond (`phy.propagation = false` gives zero delay). Delays and connectivity are
//!   computed from the positions when needed, never stored per pair: memory is O(n).
//! - Connectivity: without path loss every node hears every other. With the log-distance model
//!   a node hears a transmitter iff the received power is at least the threshold; carrier
//!   sense follows the same connectivity (a node that does not hear a frame does not sense
//!   it either), so hidden terminals appear.
//! - Reception: a receiver locks onto a frame whose preamble arrives while the medium is quiet
//!   at the receiver and the receiver is not transmitting. A frame is received iff nothing
//!   else overlaps it at the receiver (no capture). What an overlap does to the lock is the
//!   [`CollisionRx`](super::config::CollisionRx) option.

use super::config::{PathLossConfig, WifiConfig};
use crate::time::{SimDuration, SimTime};
use std::rc::Rc;

/// Speed of light in vacuum, m/s (exact by definition of the metre).
pub const SPEED_OF_LIGHT_M_PER_S: f64 = 299_792_458.0;

/// Entries of arrival orders kept between transmissions (16 bytes each, the delay table kept
/// beside each order counting half an entry a node: 64 MiB). Beyond it an
/// order is computed for each transmission (O(n log n)) instead of being kept.
pub const ARRIVAL_CACHE_ENTRIES: usize = 4 << 20;

/// One arrival of a frame: the receiver, its propagation delay, and its position among the
/// transmitter's hearers in NodeId order (which fixes the arrival's sequence number).
pub type Arrival = (u32, SimDuration, u32);

/// The order in which a frame from one transmitter reaches the nodes that hear it: sorted by
/// (delay, position in NodeId order).
#[derive(Clone, Debug)]
pub enum ArrivalOrder {
    /// Every other node, in NodeId order, all at zero delay (no path loss, no propagation
    /// delay): nothing is stored.
    AllAtOnce {
        /// Nodes in the network.
        n: u32,
        /// The transmitter (skipped).
        from: u32,
    },
    /// An explicit list.
    List(Rc<[Arrival]>),
}

impl ArrivalOrder {
    /// Number of arrivals.
    #[inline]
    pub fn len(&self) -> u32 {
        match self {
            ArrivalOrder::AllAtOnce { n, .. } => n.saturating_sub(1),
            ArrivalOrder::List(l) => l.len() as u32,
        }
    }

    /// `true` if nobody hears the transmitter.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The `k`-th arrival (`k < len()`).
    #[inline]
    pub fn get(&self, k: u32) -> Arrival {
        match self {
            ArrivalOrder::AllAtOnce { from, .. } => {
                let j = if k < *from { k } else { k + 1 };
                (j, SimDuration::ZERO, k)
            }
            ArrivalOrder::List(l) => l[k as usize],
        }
    }

    /// The largest propagation delay (that of the last arrival).
    pub fn max_delay(&self) -> SimDuration {
        match self {
            ArrivalOrder::AllAtOnce { .. } => SimDuration::ZERO,
            ArrivalOrder::List(l) => l.last().map_or(SimDuration::ZERO, |a| a.1),
        }
    }
}

/// Distances, delays and who hears whom, computed from the positions on demand: O(n) memory
/// whatever the connectivity. Arrival orders are kept per transmitter once computed, up to
/// [`ARRIVAL_CACHE_ENTRIES`] entries in all.
#[derive(Clone, Debug)]
pub struct Geometry {
    n: usize,
    propagation: bool,
    path_loss: Option<PathLossConfig>,
    /// Every delay is zero and every node hears every other.
    all_at_once: bool,
    orders: Vec<Option<Rc<[Arrival]>>>,
    /// Beside each cached order: the delay (ns) to every node, by node id (`u64::MAX` for the
    /// transmitter and the nodes that do not hear it).
    delays: Vec<Option<Rc<[u64]>>>,
    cached_entries: usize,
    /// Positions used (metres).
    pub positions_m: Vec<[f64; 3]>,
}

/// The Euclidean distance between two positions (m).
pub fn distance_m(p: [f64; 3], q: [f64; 3]) -> f64 {
    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
}

impl Geometry {
    /// Builds the geometry of a validated configuration.
    pub fn new(cfg: &WifiConfig) -> Geometry {
        let n = cfg.nodes.len();
        let positions_m: Vec<[f64; 3]> = cfg.positions_m().collect();
        let same_place = positions_m.windows(2).all(|w| w[0] == w[1]);
        Geometry {
            n,
            propagation: cfg.phy.propagation,
            path_loss: cfg.path_loss.clone(),
            all_at_once: cfg.path_loss.is_none() && (!cfg.phy.propagation || same_place),
            orders: vec![None; n],
            delays: vec![None; n],
            cached_entries: 0,
            positions_m,
        }
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.n
    }

    /// `true` if there are no nodes.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    fn distance_m(&self, a: u32, b: u32) -> f64 {
        distance_m(self.positions_m[a as usize], self.positions_m[b as usize])
    }

    /// Propagation delay from `a` to `b`: distance / c rounded to the nanosecond (zero
    /// without propagation).
    pub fn delay(&self, a: u32, b: u32) -> SimDuration {
        if self.propagation {
            SimDuration::from_secs_f64(self.distance_m(a, b) / SPEED_OF_LIGHT_M_PER_S)
        } else {
            SimDuration::ZERO
        }
    }

    /// `true` if `rx` hears (and carrier-senses) transmissions of `tx`.
    pub fn hears(&self, tx: u32, rx: u32) -> bool {
        if tx == rx {
            return false;
        }
        match &self.path_loss {
            None => true,
            Some(pl) => {
                let d = self.distance_m(tx, rx);
                let loss = pl.reference_loss_db + 10.0 * pl.exponent * d.max(1e-3).log10();
                pl.tx_power_dbm - loss >= pl.rx_threshold_dbm
            }
        }
    }

    /// `true` if every node hears every other.
    pub fn fully_connected(&self) -> bool {
        self.path_loss.is_none()
            || (0..self.n as u32).all(|i| (0..self.n as u32).all(|j| i == j || self.hears(i, j)))
    }

    /// An upper bound of every propagation delay: the diagonal of the positions' bounding box
    /// over c, rounded as [`Self::delay`] rounds (rounding is monotone).
    pub fn max_delay_bound(&self) -> SimDuration {
        if !self.propagation || self.positions_m.is_empty() {
            return SimDuration::ZERO;
        }
        let mut lo = self.positions_m[0];
        let mut hi = lo;
        for p in &self.positions_m {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let d =
            ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2) + (hi[2] - lo[2]).powi(2)).sqrt();
        SimDuration::from_secs_f64(d / SPEED_OF_LIGHT_M_PER_S)
    }

    /// Computes the arrival order of `from` (O(n log n)).
    fn compute_order(&self, from: u32) -> Rc<[Arrival]> {
        let mut v: Vec<Arrival> = (0..self.n as u32)
            .filter(|&j| self.hears(from, j))
            .enumerate()
            .map(|(k, j)| (j, self.delay(from, j), k as u32))
            .collect();
        v.sort_by_key(|&(_, d, k)| (d, k));
        v.into()
    }

    /// The arrival order of a frame sent by `from`.
    pub fn arrival_order(&mut self, from: u32) -> ArrivalOrder {
        if self.all_at_once {
            return ArrivalOrder::AllAtOnce {
                n: self.n as u32,
                from,
            };
        }
        if let Some(o) = &self.orders[from as usize] {
            return ArrivalOrder::List(o.clone());
        }
        let o = self.compute_order(from);
        // The delays by node id take 8 bytes a node: half an entry.
        let entries = o.len() + self.n.div_ceil(2);
        if self.cached_entries + entries <= ARRIVAL_CACHE_ENTRIES {
            self.cached_entries += entries;
            let mut by_node = vec![u64::MAX; self.n];
            for &(j, d, _) in o.iter() {
                by_node[j as usize] = d.as_nanos();
            }
            self.orders[from as usize] = Some(o.clone());
            self.delays[from as usize] = Some(by_node.into());
        }
        ArrivalOrder::List(o)
    }

    /// The delays (ns) from `from` to every node, by node id (`u64::MAX` for `from` and the
    /// nodes that do not hear it), once `from`'s arrival order is cached as a list.
    pub fn delays_from(&self, from: u32) -> Option<Rc<[u64]>> {
        self.delays[from as usize].clone()
    }
}

/// A receiver's lock on one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Lock {
    /// The frame (index in the frame log).
    pub tx: u32,
    /// Arrival instant of its preamble at this receiver.
    pub start: SimTime,
    /// Another signal overlapped it after the lock.
    pub corrupted: bool,
}
