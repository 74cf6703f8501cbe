//! `WifiConfig`: the body of a scenario's `[network]` table when `model = "wifi80211b"`.
//!
//! Every field has a documented default (see `docs/wifi.md` for the full table). Units are in
//! the strings: rates as `"11 Mbit/s"`, durations as `"20 us"`. Unknown keys are rejected.
//! Validation against node names and value ranges happens in [`WifiConfig::validate`], called
//! by `WifiNetwork::new`; it returns a [`WifiConfigError`] and never panics.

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

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> WifiConfigError {
    WifiConfigError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

fn check_prob(field: &str, p: f64) -> Result<(), WifiConfigError> {
    if (0.0..=1.0).contains(&p) {
        Ok(())
    } else {
        Err(invalid(field, format!("probability {p} not in [0, 1]")))
    }
}

impl WifiConfig {
    /// Parses the TOML body of a `[network]` table (without the `model` key).
    pub fn from_toml_str(text: &str) -> Result<WifiConfig, toml::de::Error> {
        toml::from_str(text)
    }

    /// The id of the node named `name`.
    pub fn node_index(&self, name: &str) -> Option<u32> {
        self.nodes
            .iter()
            .position(|n| n.name == name)
            .map(|i| i as u32)
    }

    fn node(&self, context: &str, name: &str) -> Result<u32, WifiConfigError> {
        self.node_index(name)
            .ok_or_else(|| WifiConfigError::UnknownNode {
                context: context.to_string(),
                name: name.to_string(),
            })
    }

    /// Checks names and ranges.
    pub fn validate(&self) -> Result<(), WifiConfigError> {
        if self.nodes.is_empty() {
            return Err(WifiConfigError::NoNodes);
        }
        if self.nodes.len() > MAX_STATIONS {
            return Err(invalid(
                "nodes",
                format!(
                    "{} nodes exceed the limit of {MAX_STATIONS} stations (a hard limit, \
                     docs/limits.md)",
                    self.nodes.len()
                ),
            ));
        }
        let mut names = std::collections::HashSet::with_capacity(self.nodes.len());
        for (i, n) in self.nodes.iter().enumerate() {
            if !names.insert(n.name.as_str()) {
                return Err(WifiConfigError::DuplicateNode(n.name.clone()));
            }
            if let Some(p) = n.position_m
                && p.iter().any(|x| !x.is_finite() || x.abs() > MAX_POSITION_M)
            {
                return Err(invalid(
                    format!("nodes.{i}.position_m"),
                    format!(
                        "{p:?}: every coordinate must be a finite number within \
                         ±{MAX_POSITION_M:e} m (a hard limit: propagation delays stay far from \
                         64-bit overflow)"
                    ),
                ));
            }
        }
        if self.phy.basic_rates.is_empty() {
            return Err(invalid("phy.basic_rates", "must not be empty"));
        }
        if self.phy.slot.is_zero() {
            return Err(invalid("phy.slot", "must be positive"));
        }
        for (f, v) in [
            ("phy.slot", Some(self.phy.slot)),
            ("phy.sifs", Some(self.phy.sifs)),
            ("phy.preamble_detection", Some(self.phy.preamble_detection)),
            ("phy.cca_busy_delay", Some(self.phy.cca_busy_delay)),
            ("mac.ack_timeout", self.mac.ack_timeout),
            ("truetime.ack_timeout", Some(self.truetime.ack_timeout)),
        ] {
            if let Some(v) = v
                && v > MAX_TIMING
            {
                return Err(invalid(
                    f,
                    format!(
                        "{v} is longer than {MAX_TIMING} (a hard limit: the standard values are \
                         microseconds, and every IFS sum must stay far from 64-bit overflow)"
                    ),
                ));
            }
        }
        let m = &self.mac;
        if !(m.cw_min + 1).is_power_of_two() || !(m.cw_max + 1).is_power_of_two() {
            return Err(invalid("mac.cw_min/cw_max", "must be 2^k - 1"));
        }
        if m.cw_max < m.cw_min || m.cw_max > 65535 {
            return Err(invalid("mac.cw_max", "must be in [cw_min, 65535]"));
        }
        if m.short_retry_limit == 0 || m.long_retry_limit == 0 {
            return Err(invalid("mac.*_retry_limit", "must be at least 1 attempt"));
        }
        if m.queue_length == 0 {
            return Err(invalid("mac.queue_length", "must be at least 1"));
        }
        check_prob("loss.per_attempt", self.loss.per_attempt)?;
        check_prob("loss.post_mac", self.loss.post_mac)?;
        for l in &self.loss.links {
            self.node("loss.links.from", &l.from)?;
            self.node("loss.links.to", &l.to)?;
            check_prob("loss.links.per_attempt", l.per_attempt)?;
        }
        if let Some(pl) = &self.path_loss {
            for (f, v) in [
                ("tx_power_dbm", pl.tx_power_dbm),
                ("reference_loss_db", pl.reference_loss_db),
                ("exponent", pl.exponent),
                ("rx_threshold_dbm", pl.rx_threshold_dbm),
            ] {
                if !v.is_finite() {
                    return Err(invalid(format!("path_loss.{f}"), "not finite"));
                }
            }
        }
        if self.truetime.min_frame_bits == 0 {
            return Err(invalid("truetime.min_frame_bits", "must be positive"));
        }
        for (i, t) in self.traffic.iter().enumerate() {
            let ctx = format!("traffic.{}", t.name);
            if self.traffic[..i].iter().any(|u| u.name == t.name) {
                return Err(invalid(ctx, "duplicate traffic source name"));
            }
            let src = self.node(&format!("{ctx}.src"), &t.src)?;
            if let DstName::Node(d) = &t.dst {
                let dst = self.node(&format!("{ctx}.dst"), d)?;
                if dst == src {
                    return Err(invalid(format!("{ctx}.dst"), "equals src"));
                }
            }
            if t.bytes == 0 || t.bytes > super::phy::sizes::MAX_MSDU {
                return Err(invalid(format!("{ctx}.bytes"), "must be in [1, 2304]"));
            }
            let allowed: &[&str] = match t.kind {
                TrafficKind::Saturated => &[],
                TrafficKind::Periodic => &["period", "count"],
                TrafficKind::Poisson => &["rate_per_s"],
                TrafficKind::OnOff => &["period", "count", "on", "off"],
                TrafficKind::Disturbance => &["period", "count", "d"],
            };
            let given = [
                ("period", t.period.is_some()),
                ("count", t.count.is_some()),
                ("rate_per_s", t.rate_per_s.is_some()),
                ("on", t.on.is_some()),
                ("off", t.off.is_some()),
                ("d", t.d.is_some()),
            ];
            for (f, g) in given {
                if g && !allowed.contains(&f) {
                    return Err(invalid(
                        format!("{ctx}.{f}"),
                        format!("does not apply to kind {:?}", t.kind),
                    ));
                }
            }
            let needs = |f: &str, ok: bool| -> Result<(), WifiConfigError> {
                if ok {
                    Ok(())
                } else {
                    Err(invalid(format!("{ctx}.{f}"), "required for this kind"))
                }
            };
            match t.kind {
                TrafficKind::Periodic => needs("period", t.period.is_some())?,
                TrafficKind::Poisson => needs("rate_per_s", t.rate_per_s.is_some())?,
                TrafficKind::OnOff => {
                    needs("period", t.period.is_some())?;
                    needs("on", t.on.is_some())?;
                    needs("off", t.off.is_some())?;
                }
                _ => {}
            }
            if t.period.is_some_and(|p| p.is_zero()) {
                return Err(invalid(format!("{ctx}.period"), "must be positive"));
            }
            if t.count == Some(0) {
                return Err(invalid(format!("{ctx}.count"), "must be at least 1"));
            }
            if let Some(r) = t.rate_per_s
                && (!r.is_finite() || r <= 0.0)
            {
                return Err(invalid(format!("{ctx}.rate_per_s"), "must be positive"));
            }
            if let Some(d) = t.d {
                check_prob(&format!("{ctx}.d"), d)?;
            }
            if t.on.is_some_and(|p| p.is_zero()) {
                return Err(invalid(format!("{ctx}.on"), "must be positive"));
            }
            if let (Some(on), Some(off)) = (t.on, t.off)
                && on.checked_add(off).is_none()
            {
                return Err(invalid(
                    format!("{ctx}.off"),
                    format!("on + off = {on} + {off} overflows 64-bit nanoseconds"),
                ));
            }
        }
        self.longest_step()?;
        Ok(())
    }

    /// The longest interval the channel ever schedules ahead of the current instant: a
    /// deferral (EIFS + `slot * cw_max`), a frame with its propagation (airtime + largest
    /// delay + CCA delay), an ACK/CTS timeout, a NAV. Every sum is checked: an overflow is an
    /// error at the key that causes it (with the bounds of [`validate`](Self::validate) it
    /// cannot happen, and the sum stays below a few hours).
    pub fn longest_step(&self) -> Result<SimDuration, WifiConfigError> {
        use super::phy::{sizes, truetime_airtime, txtime_with};
        let over = |f: &str, what: &str| invalid(f, format!("{what} overflows 64-bit nanoseconds"));
        let p = &self.phy;
        let difs = p
            .slot
            .checked_mul(2)
            .and_then(|d| d.checked_add(p.sifs))
            .ok_or_else(|| over("phy.sifs", "DIFS = SIFS + 2 slots"))?;
        let ack_r1 = txtime_with(p.preamble, sizes::ACK, Rate::R1);
        let eifs = difs
            .checked_add(p.sifs)
            .and_then(|d| d.checked_add(ack_r1))
            .ok_or_else(|| over("phy.sifs", "EIFS = SIFS + DIFS + ACK time"))?;
        let backoff = p
            .slot
            .checked_mul(u64::from(self.mac.cw_max))
            .ok_or_else(|| over("phy.slot", "slot * cw_max"))?;
        let deferral = eifs
            .checked_add(backoff)
            .ok_or_else(|| over("phy.slot", "EIFS + slot * cw_max"))?;
        let llc = if self.mac.llc_snap {
            sizes::LLC_SNAP
        } else {
            0
        };
        let largest = sizes::MAX_MSDU + sizes::DATA_HEADER + sizes::FCS + llc;
        let airtime = txtime_with(p.preamble, largest, Rate::R1).max(truetime_airtime(
            8 * u64::from(sizes::MAX_MSDU),
            u64::from(self.truetime.min_frame_bits),
            Rate::R1,
        ));
        // Positions are within ±MAX_POSITION_M: no two nodes are farther apart than the
        // diagonal of that cube.
        let span = self
            .nodes
            .iter()
            .enumerate()
            .map(|(i, n)| n.position_m.unwrap_or([i as f64, 0.0, 0.0]))
            .fold(0.0f64, |m, q| {
                m.max(q.iter().fold(0.0f64, |a, x| a.max(x.abs())))
            });
        let delay = SimDuration::checked_from_secs_f64(
            2.0 * span * 3f64.sqrt() / super::medium::SPEED_OF_LIGHT_M_PER_S,
        )
        .ok_or_else(|| over("nodes", "the propagation delay"))?;
        let frame = airtime
            .checked_add(delay)
            .and_then(|d| d.checked_add(p.cca_busy_delay.min(airtime)))
            .ok_or_else(|| over("nodes", "airtime + propagation delay"))?;
        let ack_timeout = p
            .sifs
            .checked_add(p.slot)
            .and_then(|d| d.checked_add(p.preamble.duration()))
            .ok_or_else(|| over("phy.sifs", "SIFS + slot + preamble (ACK timeout)"))?
            .max(self.mac.ack_timeout.unwrap_or_default())
            .max(self.truetime.ack_timeout);
        // The Duration/ID field is at most 32767 us.
        let nav = SimDuration::from_micros(32_767);
        Ok(deferral.max(frame).max(ack_timeout).max(nav))
    }

    /// Checks what the traffic sources of a run of `duration` would generate, before any work:
    /// each source's packet rate (at most [`MAX_SOURCE_RATE_PER_S`]) and the packets of the
    /// whole run (at most [`MAX_RUN_PACKETS`]); both are soft limits, skipped when
    /// `allow_large`. Also checks (always) that the run's last instant plus the longest step
    /// the channel schedules ahead fits in 64-bit nanoseconds. Returns the estimate: an upper
    /// bound for periodic, on/off and disturbance sources (every draw enqueues), the expected
    /// count for Poisson ones; saturated sources are bounded by the channel itself: with path
    /// loss, one packet per airtime of its DATA frame for each (a station sends one frame at
    /// a time), and where every station hears every other one packet per DIFS + airtime for
    /// all of them together (the channel carries one frame at a time).
    pub fn check_load(
        &self,
        duration: SimDuration,
        allow_large: bool,
    ) -> Result<u64, WifiConfigError> {
        use super::phy::{sizes, truetime_airtime, txtime_with};
        let step = self.longest_step()?;
        if duration.checked_add(step).is_none() {
            return Err(invalid(
                "nodes",
                format!(
                    "the run ({duration}) plus the channel's longest step ({step}) overflows 64-bit nanoseconds"
                ),
            ));
        }
        let ns = |d: SimDuration| u128::from(d.as_nanos());
        let mut total: u128 = 0;
        // (packets, field) of the source that contributes most.
        let mut largest: Option<(u128, String)> = None;
        // (window, DATA airtime, key) of each saturated source of an all-hear-all channel.
        let mut saturated: Vec<(SimDuration, SimDuration, String)> = Vec::new();
        for t in &self.traffic {
            let ctx = format!("traffic.{}", t.name);
            // A source fires from `start` to the end of the run, both included.
            let window = duration.checked_sub(t.start);
            let (packets, field): (u128, String) = match t.kind {
                TrafficKind::Saturated => {
                    let air = match self.fidelity {
                        Fidelity::Standard => {
                            let llc = if self.mac.llc_snap {
                                sizes::LLC_SNAP
                            } else {
                                0
                            };
                            let mpdu = t.bytes + sizes::DATA_HEADER + sizes::FCS + llc;
                            txtime_with(self.phy.preamble, mpdu, self.phy.data_rate)
                        }
                        Fidelity::Truetime => truetime_airtime(
                            8 * u64::from(t.bytes),
                            u64::from(self.truetime.min_frame_bits),
                            self.phy.data_rate,
                        ),
                    };
                    let Some(w) = window else { continue };
                    if self.path_loss.is_none() {
                        // Counted below, for all saturated sources together.
                        saturated.push((w, air, format!("{ctx}.kind")));
                        continue;
                    }
                    (ns(w) / ns(air).max(1) + 1, format!("{ctx}.kind"))
                }
                TrafficKind::Poisson => {
                    let r = t.rate_per_s.unwrap_or(0.0);
                    if r > MAX_SOURCE_RATE_PER_S && !allow_large {
                        return Err(invalid(
                            format!("{ctx}.rate_per_s"),
                            format!(
                                "{r:.0} packets/s exceeds the limit of {MAX_SOURCE_RATE_PER_S:.0} \
                                 packets/s per traffic source (pass --allow-large to lift it, \
                                 docs/limits.md)"
                            ),
                        ));
                    }
                    let p = window.map_or(0.0, |w| (r * w.as_secs_f64()).ceil());
                    // Saturates at u128::MAX for an absurd product (only with allow_large).
                    (p as u128, format!("{ctx}.rate_per_s"))
                }
                TrafficKind::Periodic | TrafficKind::OnOff | TrafficKind::Disturbance => {
                    let period = t.period.unwrap_or(match t.kind {
                        TrafficKind::Disturbance => SimDuration::from_millis(50),
                        _ => SimDuration::from_secs(1),
                    });
                    let count = t.count.unwrap_or(1);
                    let firings_per_s = 1e9 / period.as_nanos().max(1) as f64;
                    let rate = f64::from(count) * firings_per_s;
                    let field = if firings_per_s > MAX_SOURCE_RATE_PER_S || count == 1 {
                        format!("{ctx}.period")
                    } else {
                        format!("{ctx}.count")
                    };
                    if rate > MAX_SOURCE_RATE_PER_S && !allow_large {
                        return Err(invalid(
                            field,
                            format!(
                                "{rate:.0} packets/s ({count} every {period}) exceeds the limit of \
                                 {MAX_SOURCE_RATE_PER_S:.0} packets/s per traffic source (pass \
                                 --allow-large to lift it, docs/limits.md)"
                            ),
                        ));
                    }
                    let firings = window.map_or(0, |w| ns(w) / ns(period).max(1) + 1);
                    (u128::from(count) * firings, field)
                }
            };
            total = total.saturating_add(packets);
            if largest.as_ref().is_none_or(|(p, _)| packets > *p) {
                largest = Some((packets, field));
            }
        }
        // Where every station hears every other, the channel carries one DATA frame at a time
        // (DIFS, then the frame): saturated sources together finish about one packet per
        // DIFS + airtime of their shortest frame over the longest window, plus the one each
        // holds at the end. The key is that of the source with the longest window.
        if let Some((w, _, field)) = saturated.iter().max_by_key(|(w, _, _)| *w).cloned() {
            // `longest_step` has checked DIFS; zero (a larger estimate) cannot happen.
            let difs = match self.fidelity {
                Fidelity::Standard => self
                    .phy
                    .slot
                    .checked_mul(2)
                    .and_then(|d| d.checked_add(self.phy.sifs))
                    .unwrap_or_default(),
                Fidelity::Truetime => SimDuration::ZERO,
            };
            let air = saturated
                .iter()
                .map(|(_, a, _)| *a)
                .min()
                .unwrap_or_default();
            let gap = difs.checked_add(air).unwrap_or(air);
            let packets = ns(w) / ns(gap).max(1) + saturated.len() as u128;
            total = total.saturating_add(packets);
            if largest.as_ref().is_none_or(|(p, _)| packets > *p) {
                largest = Some((packets, field));
            }
        }
        if total > u128::from(MAX_RUN_PACKETS)
            && !allow_large
            && let Some((packets, field)) = largest
        {
            let name = field.rsplit_once('.').map_or(field.as_str(), |(a, _)| a);
            return Err(invalid(
                field.clone(),
                format!(
                    "the traffic sources would generate up to {total} packets in {duration} \
                     ({name}: {packets} packets), over the limit of {MAX_RUN_PACKETS} packets \
                     per run (pass --allow-large to lift it, docs/limits.md)"
                ),
            ));
        }
        Ok(u64::try_from(total).unwrap_or(u64::MAX))
    }
}
