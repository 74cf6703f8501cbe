//! `WifiConfig`: the body of a scenario's `[network]` table when `model = "wifi80211b"`.
//!
//! Every field has a documented default (see `docs/wifi.md` for the full table). Units are in
//! the strings: rates as `"11 Mbit/s"`, durations as `"20 us"`. Unknown keys are rejected.
//! Validation against node names and value ranges happens in [`WifiConfig::validate`], called
//! by `WifiNetwork::new`; it returns a [`WifiConfigError`] and never panics.

mod validate;

use super::phy::{Preamble, Rate};
use crate::time::SimDuration;
use serde::Deserialize;

/// Largest number of stations (hard limit, `docs/limits.md`): the channel's memory is O(n) in
/// the station count (plus a bounded cache of arrival orders), and per-frame work is O(n).
pub const MAX_STATIONS: usize = 10_000;

/// Largest absolute value of a position coordinate in metres (hard limit): the farthest pair is
/// then 2e9 * sqrt(3) m apart, 11.6 s of propagation, far from any overflow of 64-bit ns.
pub const MAX_POSITION_M: f64 = 1e9;

/// Largest value of every PHY and MAC timing parameter (slot, SIFS, preamble detection, CCA
/// delay, ACK timeouts): a hard limit, 1 s, some 10^4 times the standard values; every IFS sum
/// and `slot * cw_max` then stays far below the 64-bit range.
pub const MAX_TIMING: SimDuration = SimDuration::from_secs(1);

/// Largest packet rate of one traffic source, packets per second (soft limit, lifted by
/// `--allow-large`): an 802.11b channel carries at most about 10^4 frames per second.
pub const MAX_SOURCE_RATE_PER_S: f64 = 1e5;

/// Largest number of packets the traffic sources of one run may generate (soft limit, lifted
/// by `--allow-large`): each packet costs a packet-log entry and a `packets.csv` row.
pub const MAX_RUN_PACKETS: u64 = 2_000_000;

/// Which model of the channel to run.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize, serde::Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Fidelity {
    /// IEEE 802.11-2016 DCF over the HR/DSSS PHY.
    #[default]
    Standard,
    /// TrueTime 2.0's simplified 802.11b model (no preamble, no SIFS, no ACK on air).
    Truetime,
}

/// What a receiver does with a frame it locked onto and then saw overlapped.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize, serde::Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum CollisionRx {
    /// As ns-3: if a second signal starts within `preamble_detection` of the first, no
    /// preamble is locked (energy only: the medium is busy, then DIFS). A later overlap
    /// corrupts the locked frame: PHY receive error, then EIFS.
    #[default]
    EnergyOnly,
    /// Every overlapped frame the receiver started on is a PHY receive error (then EIFS).
    RxError,
}

/// The whole channel. Read from [`super::stations::WifiConfigInput`], which expands the
/// station templates (`[[network.stations]]`) into `nodes` and `traffic`.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(try_from = "super::stations::WifiConfigInput")]
#[schemars(with = "super::stations::WifiConfigInput")]
pub struct WifiConfig {
    /// Model fidelity: `"standard"` (default) or `"truetime"`.
    #[serde(default)]
    pub fidelity: Fidelity,
    /// The nodes, in NodeId order (ids are indices in this list).
    pub nodes: Vec<NodeConfig>,
    /// PHY parameters.
    #[serde(default)]
    pub phy: PhyConfig,
    /// MAC parameters.
    #[serde(default)]
    pub mac: MacConfig,
    /// Loss models (which layer each acts on is in its name).
    #[serde(default)]
    pub loss: LossConfig,
    /// Optional log-distance path loss with a receive threshold (default: every node hears
    /// every other).
    #[serde(default)]
    pub path_loss: Option<PathLossConfig>,
    /// Traffic sources owned by the network (nodes that are not control-loop endpoints).
    #[serde(default)]
    pub traffic: Vec<TrafficConfig>,
    /// Parameters of the `truetime` fidelity mode.
    #[serde(default)]
    pub truetime: TrueTimeConfig,
}

/// One node.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct NodeConfig {
    /// Unique name (used in random stream keys and traffic definitions).
    pub name: String,
    /// Position in metres; default `[i, 0, 0]` for the i-th node (a line, 1 m spacing).
    #[serde(default)]
    pub position_m: Option<[f64; 3]>,
}

/// PHY parameters (defaults: HR/DSSS, clause 16 of IEEE 802.11-2016).
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PhyConfig {
    /// Rate of data frames (default `"11 Mbit/s"`).
    pub data_rate: Rate,
    /// Basic rate set (default `["1 Mbit/s", "2 Mbit/s"]`); ACK/CTS/RTS rates come from it.
    pub basic_rates: Vec<Rate>,
    /// `"long"` (192 us, default) or `"short"` (96 us) PLCP preamble + header.
    pub preamble: Preamble,
    /// aSlotTime (default `"20 us"`).
    pub slot: SimDuration,
    /// aSIFSTime (default `"10 us"`).
    pub sifs: SimDuration,
    /// Window after a preamble starts during which a second arrival prevents locking
    /// (default `"4 us"`, ns-3's preamble detection duration).
    pub preamble_detection: SimDuration,
    /// Collision reception rule (default `"energy_only"`).
    pub collision_rx: CollisionRx,
    /// Time from the arrival of a signal's first energy to the carrier sense reporting busy
    /// (default `"4 us"`, ns-3's preamble detection period; clause 16 bounds aCCATime by
    /// 15 us). Stations whose backoff ends within this time of each other collide: that is
    /// the "same slot" of the standard once positions differ.
    pub cca_busy_delay: SimDuration,
    /// Propagation at the speed of light from positions (default `true`); `false` gives zero
    /// delay.
    pub propagation: bool,
}

impl Default for PhyConfig {
    fn default() -> Self {
        PhyConfig {
            data_rate: Rate::R11,
            basic_rates: vec![Rate::R1, Rate::R2],
            preamble: Preamble::Long,
            slot: SimDuration::from_micros(20),
            sifs: SimDuration::from_micros(10),
            preamble_detection: SimDuration::from_micros(4),
            collision_rx: CollisionRx::EnergyOnly,
            cca_busy_delay: SimDuration::from_micros(4),
            propagation: true,
        }
    }
}

/// MAC parameters (defaults: DCF of IEEE 802.11-2016 clause 10.3, HR/DSSS values).
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct MacConfig {
    /// aCWmin (default 31).
    pub cw_min: u32,
    /// aCWmax (default 1023).
    pub cw_max: u32,
    /// dot11ShortRetryLimit: transmission attempts of a frame not protected by RTS (and of
    /// the RTS) before it is discarded (default 7). Use a large value (1000000) for
    /// "unlimited", as Bianchi's model assumes.
    pub short_retry_limit: u32,
    /// dot11LongRetryLimit: attempts of a data frame sent after RTS/CTS (default 4).
    pub long_retry_limit: u32,
    /// dot11RTSThreshold in bytes of MPDU: frames longer than this use RTS/CTS; absent
    /// (default) means RTS/CTS is off.
    pub rts_threshold_bytes: Option<u32>,
    /// ACKTimeout (and CTSTimeout); default SIFS + slot + preamble and header = 222 us
    /// (10.3.2). Setting it to DIFS reproduces the collision time of Bianchi's model.
    pub ack_timeout: Option<SimDuration>,
    /// Transmit queue capacity per station, including the frame in service (default 100).
    pub queue_length: u32,
    /// Flows (of packets handed to `send`) whose queue keeps only the newest packet.
    pub keep_newest_flows: Vec<u32>,
    /// Add an 8-byte LLC/SNAP header to every MSDU (default `false`).
    pub llc_snap: bool,
    /// A frame reaching an empty queue while the medium is idle (and no backoff is pending)
    /// is sent at once if the medium has been idle for DIFS (EIFS) already (`true`, default:
    /// our reading of 10.3.4.2), or only after DIFS (EIFS) of idle medium counted from its
    /// arrival (`false`: ns-3 3.44's behaviour). `docs/wifi.md`, "Immediate access".
    pub immediate_access: bool,
}

impl Default for MacConfig {
    fn default() -> Self {
        MacConfig {
            cw_min: 31,
            cw_max: 1023,
            short_retry_limit: 7,
            long_retry_limit: 4,
            rts_threshold_bytes: None,
            ack_timeout: None,
            queue_length: 100,
            keep_newest_flows: Vec::new(),
            llc_snap: false,
            immediate_access: true,
        }
    }
}

/// Loss models, named by the layer they act on.
#[derive(Clone, Debug, PartialEq, Default, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct LossConfig {
    /// Frame error probability of one transmission attempt at one receiver (every frame
    /// kind; repaired by MAC retries). Default 0.
    #[schemars(range(min = 0.0, max = 1.0))]
    pub per_attempt: f64,
    /// Probability that a packet the MAC delivered is dropped before the application (a data
    /// dropout). Default 0.
    #[schemars(range(min = 0.0, max = 1.0))]
    pub post_mac: f64,
    /// Per-link overrides of `per_attempt`.
    pub links: Vec<LinkLossConfig>,
}

/// A per-link frame error probability.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LinkLossConfig {
    /// Transmitter name.
    pub from: String,
    /// Receiver name.
    pub to: String,
    /// Frame error probability per attempt on this link.
    #[schemars(range(min = 0.0, max = 1.0))]
    pub per_attempt: f64,
    /// Also apply to the reverse direction (default `false`).
    #[serde(default)]
    pub symmetric: bool,
}

/// Log-distance path loss: PL(d) = reference_loss_db + 10 * exponent * log10(d / 1 m); a node
/// hears (and carrier-senses) another iff tx_power_dbm - PL(d) >= rx_threshold_dbm.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PathLossConfig {
    /// Transmit power (default 16.0206 dBm = 40 mW, ns-3's default).
    pub tx_power_dbm: f64,
    /// Loss at 1 m (default 40.05 dB: free space at 2.4 GHz).
    pub reference_loss_db: f64,
    /// Path-loss exponent (default 3.0).
    pub exponent: f64,
    /// Receive (and carrier-sense) threshold (default -76 dBm, the 11 Mbit/s sensitivity of
    /// clause 16).
    pub rx_threshold_dbm: f64,
}

impl Default for PathLossConfig {
    fn default() -> Self {
        PathLossConfig {
            tx_power_dbm: 16.0206,
            reference_loss_db: 40.05,
            exponent: 3.0,
            rx_threshold_dbm: -76.0,
        }
    }
}

/// TrueTime mode parameters (TrueTime 2.0 wireless network block defaults).
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TrueTimeConfig {
    /// Time a sender waits after a failed frame before backing off (default `"40 us"`).
    pub ack_timeout: SimDuration,
    /// Retransmissions before a frame is discarded (default 5, i.e. 6 attempts).
    pub retry_limit: u32,
    /// Minimum frame size in bits (default 272).
    pub min_frame_bits: u32,
}

impl Default for TrueTimeConfig {
    fn default() -> Self {
        TrueTimeConfig {
            ack_timeout: SimDuration::from_micros(40),
            retry_limit: 5,
            min_frame_bits: 272,
        }
    }
}

/// The kind of a traffic source.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum TrafficKind {
    /// Always one frame queued (a new one whenever the previous leaves the MAC).
    Saturated,
    /// `count` frames every `period` from `start`.
    Periodic,
    /// Poisson arrivals at `rate_per_s`.
    Poisson,
    /// Periodic during `on`, silent during `off`, alternating from `start`.
    OnOff,
    /// The paper's disturbance node: every `period` draw X uniform on the unit interval; if
    /// X > d, enqueue `count` frames.
    Disturbance,
}

/// Where a traffic source sends.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DstName {
    /// A node by name.
    Node(String),
    /// Every node.
    Broadcast,
}

impl serde::Serialize for DstName {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            DstName::Node(n) => s.serialize_str(n),
            DstName::Broadcast => s.serialize_str("broadcast"),
        }
    }
}

impl<'de> Deserialize<'de> for DstName {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        Ok(if s == "broadcast" {
            DstName::Broadcast
        } else {
            DstName::Node(s)
        })
    }
}

impl schemars::JsonSchema for DstName {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "DstName".into()
    }
    fn inline_schema() -> bool {
        true
    }
    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({
            "type": "string",
            "description": "A node name from [[network.nodes]], or \"broadcast\" (every node)."
        })
    }
}

/// Queue policy of a flow.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize, serde::Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum QueuePolicy {
    /// First in, first out, drop-tail when full (default).
    #[default]
    Fifo,
    /// A new packet replaces the queued (not yet in service) packets of the same flow.
    KeepNewest,
}

/// One traffic source. Fields that do not apply to `kind` are rejected by validation.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TrafficConfig {
    /// Unique name (random stream `net.wifi.traffic.<name>`).
    pub name: String,
    /// Source kind.
    pub kind: TrafficKind,
    /// Sending node name.
    pub src: String,
    /// Destination node name or `"broadcast"`.
    pub dst: DstName,
    /// MSDU size in bytes (default 1500).
    #[serde(default = "default_bytes")]
    pub bytes: u32,
    /// Flow id (default 1000 + index of the source in the list).
    #[serde(default)]
    pub flow: Option<u32>,
    /// First instant (default `"0 s"`).
    #[serde(default)]
    pub start: SimDuration,
    /// Period (periodic, on_off, disturbance; disturbance default `"50 ms"`).
    #[serde(default)]
    pub period: Option<SimDuration>,
    /// Frames per period / per successful draw (periodic, on_off, disturbance; default 1).
    #[serde(default)]
    pub count: Option<u32>,
    /// Mean arrival rate (poisson).
    #[serde(default)]
    pub rate_per_s: Option<f64>,
    /// On duration (on_off).
    #[serde(default)]
    pub on: Option<SimDuration>,
    /// Off duration (on_off).
    #[serde(default)]
    pub off: Option<SimDuration>,
    /// Threshold d of the disturbance draw (disturbance; default 0.5).
    #[serde(default)]
    #[schemars(range(min = 0.0, max = 1.0))]
    pub d: Option<f64>,
    /// Queue policy of this flow (default `"fifo"`).
    #[serde(default)]
    pub queue: QueuePolicy,
}

fn default_bytes() -> u32 {
    1500
}

/// Why a configuration was rejected. Fatal: no network is built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WifiConfigError {
    /// No nodes.
    #[error("network.nodes is empty: declare at least two [[network.nodes]]")]
    NoNodes,
    /// Two nodes with one name.
    #[error("duplicate node name {0:?}")]
    DuplicateNode(String),
    /// A name that is not a node.
    #[error("{context}: unknown node {name:?}")]
    UnknownNode {
        /// Where it was used.
        context: String,
        /// The name.
        name: String,
    },
    /// A value out of range.
    #[error("{field}: {reason}")]
    Invalid {
        /// Which field.
        field: String,
        /// What is wrong.
        reason: String,
    },
}
