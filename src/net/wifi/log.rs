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
use crate::time::{NANOS_PER_SEC, SimDuration, SimTime};
use std::io::Write;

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

/// Appends `t` in seconds with nine decimals (`12.000250000`).
fn push_secs(b: &mut String, t: SimTime) {
    push_fixed(b, t.as_nanos(), NANOS_PER_SEC, 9);
}

/// Appends `d` in microseconds with three decimals (`251.010`).
fn push_micros(b: &mut String, d: SimDuration) {
    push_fixed(b, d.as_nanos(), 1000, 3);
}

/// Appends `v / unit` as `<integer>.<digits zero-padded decimals>` (`unit = 10^digits`).
fn push_fixed(b: &mut String, v: u64, unit: u64, digits: usize) {
    let mut buf = itoa::Buffer::new();
    b.push_str(buf.format(v / unit));
    b.push('.');
    let frac = buf.format(v % unit);
    for _ in frac.len()..digits {
        b.push('0');
    }
    b.push_str(frac);
}

fn push_u64(b: &mut String, v: u64) {
    b.push_str(itoa::Buffer::new().format(v));
}

/// The `packets.csv` header (every column is documented in `docs/wifi.md`).
pub const CSV_HEADER: &str = "packet_id,flow,src,dst,bytes,outcome,attempts,backoff_slots_drawn,\
t_enqueue_s,t_first_attempt_s,t_done_s,delay_us,queue_us,ifs_us,backoff_us,frozen_us,\
failed_attempts_us,final_exchange_us";

/// Writes the packet log as CSV (unfinished packets have outcome `pending` and empty times).
pub fn write_csv(records: &[PacketRecord], w: &mut dyn Write) -> std::io::Result<()> {
    // Built in one buffer with integer formatting (about 120 bytes a row), written once.
    let mut b = String::with_capacity(CSV_HEADER.len() + 1 + 128 * records.len());
    b.push_str(CSV_HEADER);
    b.push('\n');
    for r in records {
        push_u64(&mut b, r.id);
        b.push(',');
        push_u64(&mut b, u64::from(r.flow));
        b.push(',');
        push_u64(&mut b, u64::from(r.src));
        b.push(',');
        match r.dst {
            Destination::Node(n) => push_u64(&mut b, u64::from(n)),
            Destination::Broadcast => b.push_str("broadcast"),
        }
        b.push(',');
        push_u64(&mut b, u64::from(r.bytes));
        b.push(',');
        b.push_str(r.outcome.map(Outcome::as_str).unwrap_or("pending"));
        b.push(',');
        push_u64(&mut b, u64::from(r.attempts));
        b.push(',');
        push_u64(&mut b, r.backoff_slots_drawn);
        b.push(',');
        push_secs(&mut b, r.t_enqueue);
        for t in [r.t_first_attempt, r.t_done] {
            b.push(',');
            if let Some(t) = t {
                push_secs(&mut b, t);
            }
        }
        if r.outcome.is_some() {
            b.push(',');
            if let Some(d) = r.delay() {
                push_micros(&mut b, d);
            }
            let p = &r.breakdown;
            for d in [
                p.queue,
                p.ifs,
                p.backoff,
                p.frozen,
                p.failed_attempts,
                p.final_exchange,
            ] {
                b.push(',');
                push_micros(&mut b, d);
            }
        } else {
            b.push_str(",,,,,,,");
        }
        b.push('\n');
    }
    w.write_all(b.as_bytes())
}
