//! Networks between nodes: ideal, delayed and lossy links, and the 802.11b DCF channel.
//!
//! Every model here is a sans-IO state machine (see `docs/architecture.md`): it never reads a
//! clock and never schedules callbacks. The caller hands it packets with [`Network::send`],
//! asks when it next needs attention with [`Network::poll_at`], and calls [`Network::poll`] at
//! that instant to collect what happened ([`NetEvent`]s: deliveries and drops). The glue in
//! `component/` turns that into one kernel timer, so the kernel knows nothing of networks and
//! these models can be tested with hand-written timelines and no kernel at all.
//!
//! A network carries no application payload: it moves [`PacketId`]s with a size in bytes. The
//! sender keeps the payload (wave vectors, sequence number, timestamp) keyed by the id.

use crate::time::SimTime;

pub mod link;
pub mod pcap;
pub mod wifi;

/// A node of the network, numbered by the scenario (0, 1, 2, ... in declaration order).
pub type NodeId = u32;

/// Identifies one packet (MSDU) handed to a network; unique within a run, increasing.
pub type PacketId = u64;

/// Identifies a flow (a stream of packets between two nodes with one purpose).
pub type FlowId = u32;

/// Where a packet goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Destination {
    /// One node (unicast: acknowledged and retried on 802.11).
    Node(NodeId),
    /// Every node (broadcast: no ACK, no retry).
    Broadcast,
}

/// A packet handed to the network by an application.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SendRequest {
    /// The sending node.
    pub src: NodeId,
    /// The receiving node(s).
    pub dst: Destination,
    /// The flow it belongs to (statistics are kept per flow).
    pub flow: FlowId,
    /// Application payload size in bytes (the MSDU; headers are added by the model).
    pub bytes: u32,
}

/// Why a packet never reached its destination's application.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DropReason {
    /// 802.11: the retry limit was reached without an ACK.
    DroppedRetryLimit,
    /// The transmit queue was full (drop-tail) or the packet was superseded ("keep newest").
    DroppedQueue,
    /// Delivered by the MAC but dropped before the application (a data dropout, `post_mac`),
    /// or lost by a lossy link model.
    LostPostMac,
}

/// What a network reports from [`Network::poll`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NetEvent {
    /// The packet reached the application at `dst` at instant `at`.
    Delivered {
        /// The packet.
        id: PacketId,
        /// Its flow.
        flow: FlowId,
        /// The receiving node.
        dst: NodeId,
        /// Delivery instant (end of the successful frame plus propagation, or link delay).
        at: SimTime,
    },
    /// The packet will never be delivered.
    Dropped {
        /// The packet.
        id: PacketId,
        /// Its flow.
        flow: FlowId,
        /// The node that sent it.
        src: NodeId,
        /// Instant the drop was decided.
        at: SimTime,
        /// Why.
        reason: DropReason,
    },
}

/// A network model driven by its caller (sans-IO).
///
/// Contract: the caller calls `poll(now)` no later than `poll_at()` whenever that is `Some`, with
/// non-decreasing `now`; `send(now, ..)` is called with `now` no earlier than the last poll. The
/// model reports each outcome exactly once, with `at <= now` of the poll that reports it.
pub trait Network {
    /// Hands a packet to the network at `now`; returns its id.
    fn send(&mut self, now: SimTime, req: SendRequest) -> PacketId;
    /// The earliest instant at which the model has work to do, or `None` if idle for ever.
    fn poll_at(&self) -> Option<SimTime>;
    /// Processes everything due at or before `now`, appending outcomes to `out` in the order
    /// they happened.
    fn poll(&mut self, now: SimTime, out: &mut Vec<NetEvent>);
    /// Processes, in order, the events due strictly before `before`, stopping after the first
    /// one that produces outcomes (the next [`Network::poll`] returns them; [`Network::poll_at`]
    /// is then that event's instant). For a driver that knows nothing outside the model
    /// happens before `before` (a kernel's lookahead): the results are those of polling at
    /// every `poll_at`, with fewer calls. Default: does nothing (the driver polls at every
    /// `poll_at`).
    fn advance_quiet(&mut self, _before: SimTime) {}
    /// Statistics count only packets handed to the model at or after `from` (the measurement
    /// window's start, `[analysis] warmup`); the packet log keeps every packet. Default: a
    /// model without statistics ignores it.
    fn set_warmup(&mut self, _from: SimTime) {}
    /// Whether the model creates packets of its own (traffic sources) besides those handed to
    /// [`Network::send`]: their drops name a sending node that did not send them through the
    /// caller. Default: no.
    fn has_own_sources(&self) -> bool {
        false
    }
    /// The model's statistics at the end of a run, as typed records (`output::network`
    /// writes them into `summary.json`). Default: none.
    fn statistics(&self, _end: SimTime) -> Option<NetStats> {
        None
    }
    /// The logs the model keeps (`output::network` encodes them as `packets.csv` and
    /// `frames.pcap`). Default: none.
    fn logs(&self) -> NetLogs<'_> {
        NetLogs::default()
    }
}

/// A network model's statistics at the end of a run, by model. Serialised as the `network`
/// object of `summary.json` (units in the field names).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(untagged)]
pub enum NetStats {
    /// An ideal, delay or loss link network ([`link::LinkStats`]).
    Link(link::LinkStats),
    /// The 802.11b channel ([`wifi::stats::WifiStats`]).
    Wifi(Box<wifi::stats::WifiStats>),
}

/// The logs a network model keeps, borrowed for the outputs.
#[derive(Clone, Copy, Debug, Default)]
pub struct NetLogs<'a> {
    /// One record per packet handed to the model, by id (`packets.csv`).
    pub packets: Option<&'a [wifi::log::PacketRecord]>,
    /// Every frame put on air, in order of start (`frames.pcap`).
    pub frames: Option<&'a [FrameRecord]>,
}

/// Kinds of 802.11 frame that a model puts on air.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameKind {
    /// A data frame (type 2, subtype 0).
    Data,
    /// An acknowledgement (control, subtype 13).
    Ack,
    /// Request to send (control, subtype 11).
    Rts,
    /// Clear to send (control, subtype 12).
    Cts,
}

/// One frame on air, as the pcap writer and the frame-log invariants see it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameRecord {
    /// First instant of the PLCP preamble at the transmitter.
    pub start: SimTime,
    /// Last instant of the frame at the transmitter (start + TXTIME).
    pub end: SimTime,
    /// Frame kind.
    pub kind: FrameKind,
    /// Transmitting node.
    pub tx: NodeId,
    /// Receiver address: a node, or `None` for broadcast.
    pub rx: Option<NodeId>,
    /// PHY rate in kbit/s (1000, 2000, 5500, 11000).
    pub rate_kbps: u32,
    /// Short (96 us) rather than long (192 us) PLCP preamble + header.
    pub short_preamble: bool,
    /// MAC frame length in bytes including the MAC header and the 4-byte FCS.
    pub mpdu_bytes: u32,
    /// Duration/ID field (NAV) in microseconds.
    pub duration_us: u16,
    /// Sequence number (12 bits) of data frames; 0 for control frames.
    pub seq: u16,
    /// Retry bit.
    pub retry: bool,
    /// The packet a data frame carries, if any.
    pub packet: Option<PacketId>,
    /// `true` if the intended receiver decoded it without error (broadcast: every node did).
    pub received: bool,
}
