//! A network model's statistics and logs as files: the `network` object of `summary.json`,
//! `packets.csv` and `frames.pcap`. The models hand over typed records
//! ([`crate::net::Network::statistics`], [`crate::net::Network::logs`]); the formats live here.

use crate::net::wifi::log::{Outcome, PacketRecord};
use crate::net::{Destination, FrameRecord, NetStats};
use crate::time::{NANOS_PER_SEC, SimDuration, SimTime};

/// The `network` object of `summary.json` (`null` for a model without statistics).
pub fn summary_json(stats: Option<&NetStats>) -> serde_json::Value {
    match stats {
        Some(s) => serde_json::to_value(s).unwrap_or(serde_json::Value::Null),
        None => serde_json::Value::Null,
    }
}

/// `frames.pcap` in memory (radiotap link type; `docs/pcap.md`).
pub fn pcap_bytes(frames: &[FrameRecord]) -> std::io::Result<Vec<u8>> {
    crate::net::pcap::pcap_bytes(frames, &crate::net::pcap::default_node_mac)
}

/// `frames.pcap` in chunks of about `chunk` bytes, each handed to `sink` (for streaming to
/// disk).
pub fn pcap_chunks(
    frames: &[FrameRecord],
    chunk: usize,
    sink: &mut dyn FnMut(&[u8]),
) -> std::io::Result<()> {
    crate::net::pcap::pcap_chunks(frames, &crate::net::pcap::default_node_mac, chunk, sink)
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
pub const PACKETS_CSV_HEADER: &str = "packet_id,flow,src,dst,bytes,outcome,attempts,backoff_slots_drawn,\
t_enqueue_s,t_first_attempt_s,t_done_s,delay_us,queue_us,ifs_us,backoff_us,frozen_us,\
failed_attempts_us,final_exchange_us";

/// The packet log as `packets.csv` (unfinished packets have outcome `pending` and empty
/// times).
pub fn packets_csv(records: &[PacketRecord]) -> Vec<u8> {
    // Built in one buffer with integer formatting (about 120 bytes a row), written once.
    let mut b = String::with_capacity(PACKETS_CSV_HEADER.len() + 1 + 128 * records.len());
    b.push_str(PACKETS_CSV_HEADER);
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
    b.into_bytes()
}
