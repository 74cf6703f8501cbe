//! The packet log: one record per MSDU, with its end-to-end delay split by cause.
//!
//! Guarantee: for every finished packet,
//! `queue + ifs + backoff + frozen + failed_attempts + final_exchange = t_done - t_enqueue`
//! exactly, in integer nanoseconds. Every instant from enqueue to outcome is attributed to
//! exactly one bucket, by the state of the sending station at that instant:
//! - `queue`: waiting behind other frames of the same station;
//! - `ifs`: head of line, medium idle, within DIFS (EIFS after a receive error);
//! - `backoff`: head of line, medium idle after DIFS/EIFS, counting backoff slots (including
//!   a partial slot cut short by a busy medium, which the standard does not count);
//! - `frozen`: head of line, medium busy because of other stations (physical or virtual
//!   carrier sense), or the station busy answering others (SIFS + ACK/CTS);
//! - `failed_attempts`: its own attempts that failed, each from the first bit on air to the
//!   end of the ACK (or CTS) timeout;
//! - `final_exchange`: the attempt that delivered it, from its first bit on air to delivery
//!   at the receiver (end of the frame plus propagation). Zero for dropped packets.

use crate::net::{Destination, FlowId, NodeId, PacketId};
use crate::time::{SimDuration, SimTime};

/// What finally happened to a packet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Reached the destination's application.
    Delivered,
    /// Discarded after the retry limit (also: a broadcast no node received).
    DroppedRetryLimit,
    /// Dropped by the queue (full, or superseded by a newer packet of a keep-newest flow).
    DroppedQueue,
    /// Delivered by the MAC, then dropped before the application (`post_mac` loss).
    LostPostMac,
}

impl Outcome {
    /// The CSV spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Delivered => "delivered",
            Outcome::DroppedRetryLimit => "dropped_retry_limit",
            Outcome::DroppedQueue => "dropped_queue",
            Outcome::LostPostMac => "lost_post_mac",
        }
    }
}

/// The delay of one packet split by cause (see the module doc).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Breakdown {
    /// Behind other frames in the queue.
    pub queue: SimDuration,
    /// DIFS / EIFS deferral.
    pub ifs: SimDuration,
    /// Idle backoff slots.
    pub backoff: SimDuration,
    /// Medium busy with others.
    pub frozen: SimDuration,
    /// Own failed attempts and their timeouts.
    pub failed_attempts: SimDuration,
    /// The delivering exchange.
    pub final_exchange: SimDuration,
}

impl Breakdown {
    /// Sum of all buckets.
    pub fn total(&self) -> SimDuration {
        self.queue
            + self.ifs
            + self.backoff
            + self.frozen
            + self.failed_attempts
            + self.final_exchange
    }
}

/// One MSDU's life.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PacketRecord {
    /// Packet id (index in the log).
    pub id: PacketId,
    /// Flow.
    pub flow: FlowId,
    /// Sending node.
    pub src: NodeId,
    /// Destination.
    pub dst: Destination,
    /// MSDU bytes (payload as given).
    pub bytes: u32,
    /// Handed to the MAC.
    pub t_enqueue: SimTime,
    /// Became head of line.
    pub t_hol: Option<SimTime>,
    /// First bit of the first attempt on air.
    pub t_first_attempt: Option<SimTime>,
    /// Delivery or drop instant.
    pub t_done: Option<SimTime>,
    /// Channel accesses won for this packet (DATA, or RTS when RTS/CTS is used).
    pub attempts: u32,
    /// Sum of the backoff counters drawn while this packet was waiting.
    pub backoff_slots_drawn: u64,
    /// Outcome (`None`: still in the MAC at the end of the run).
    pub outcome: Option<Outcome>,
    /// Delay split; complete when `outcome` is set.
    pub breakdown: Breakdown,
}

impl PacketRecord {
    /// The record of a packet just handed to the MAC at `now`.
    pub fn new(id: PacketId, req: &crate::net::SendRequest, now: SimTime) -> PacketRecord {
        PacketRecord {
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
            breakdown: Breakdown::default(),
        }
    }
    /// End-to-end delay, if finished.
    pub fn delay(&self) -> Option<SimDuration> {
        self.t_done.map(|t| t - self.t_enqueue)
    }
    /// MAC access delay (head of line to delivery), for delivered packets.
    pub fn access_delay(&self) -> Option<SimDuration> {
        match (self.outcome, self.t_hol, self.t_done) {
            (Some(Outcome::Delivered | Outcome::LostPostMac), Some(h), Some(d)) => Some(d - h),
            _ => None,
        }
    }
}
