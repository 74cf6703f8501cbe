//! Invariants of a finished (or paused) run, checked from the logs alone. Every wifi test
//! calls [`check_invariants`]; users may call it on their own runs.
//!
//! 1. The frame log is ordered by start and every frame has positive airtime.
//! 2. No two successful frames overlap: at the intended receiver of a decoded frame, no other
//!    signal it hears overlaps the frame's arrival (which, when every node hears every other,
//!    is "no two successful frames overlap in time").
//! 3. Every transmission that is not a SIFS response starts after at least DIFS of idle
//!    medium at its transmitter (own frames and every frame it hears, delayed by
//!    propagation). EIFS is a longer wait, so this is a necessary condition for it; EIFS is
//!    asserted exactly by the timeline tests. TrueTime mode: DIFS is zero, so this checks
//!    that no sensed signal was on the medium.
//! 4. Every backoff draw lies in [0, CW], with CW = 2^k (aCWmin + 1) - 1 <= aCWmax.
//! 5. Conservation: enqueued = delivered + dropped + lost + still queued, and the packets
//!    still queued are those in the station queues (a queue may also hold one delivered
//!    packet whose ACK is outstanding).
//! 6. Delay breakdown: for every finished packet the parts add up to its delay exactly.

use super::log::Breakdown;
use super::network::{BackoffDraw, WifiNetwork};
use super::stats::{Conservation, conservation};
use crate::net::{FrameKind, NodeId, PacketId};
use crate::time::{SimDuration, SimTime};

/// The first invariant a run violates ([`check_invariants`]), numbered as in the module doc.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Violation {
    /// 1: a frame of zero or negative airtime.
    #[error("frame {0}: non-positive airtime")]
    Airtime(usize),
    /// 1: a frame that starts before the one logged before it.
    #[error("frame {0}: log not ordered by start")]
    Order(usize),
    /// 2: a frame received by a node out of its range.
    #[error("frame {0}: received by a node that does not hear it")]
    Unheard(usize),
    /// 2: a decoded frame overlapped at its receiver by another it hears.
    #[error(
        "frame {frame} ({kind:?} {tx}->{rx}) decoded at {rx} but frame {other} overlaps it there"
    )]
    Overlap {
        /// The decoded frame.
        frame: usize,
        /// Its kind.
        kind: FrameKind,
        /// Its transmitter.
        tx: NodeId,
        /// Its receiver.
        rx: NodeId,
        /// The overlapping frame.
        other: usize,
    },
    /// 3: a transmission after less than DIFS of idle medium.
    #[error(
        "frame {frame} ({kind:?} from {tx}) starts at {start} after {idle} of idle medium (frame {other} sensed until {sensed_until}); DIFS is {difs}"
    )]
    Difs {
        /// The frame.
        frame: usize,
        /// Its kind.
        kind: FrameKind,
        /// Its transmitter.
        tx: NodeId,
        /// Its start.
        start: SimTime,
        /// The idle time before it.
        idle: SimDuration,
        /// The frame sensed last before it.
        other: usize,
        /// When that frame stopped being sensed.
        sensed_until: SimTime,
        /// DIFS.
        difs: SimDuration,
    },
    /// 4: a backoff draw outside [0, CW], or a CW that is not one of the standard's.
    #[error(
        "backoff draw {} slots from CW {} at node {} at {} is outside [0, CW]",
        .0.slots,
        .0.cw,
        .0.node,
        .0.at
    )]
    Backoff(BackoffDraw),
    /// 5: the outcome counts do not add up.
    #[error("conservation fails: {0:?}")]
    Conservation(Conservation),
    /// 5: a node whose queue does not hold its unfinished packets.
    #[error("node {node}: {pending} unfinished packets but {queued} queued")]
    Queue {
        /// The node.
        node: NodeId,
        /// Its unfinished packets.
        pending: usize,
        /// Its queued packets.
        queued: usize,
    },
    /// 6: a delay breakdown that does not add up to the delay.
    #[error(
        "packet {packet}: breakdown {breakdown:?} sums to {} but the delay is {delay}",
        .breakdown.total()
    )]
    Breakdown {
        /// The packet.
        packet: PacketId,
        /// Its breakdown.
        breakdown: Breakdown,
        /// Its delay.
        delay: SimDuration,
    },
}

/// What the checker looked at.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CheckReport {
    /// Frames checked.
    pub frames: usize,
    /// Successful frames checked for overlap.
    pub successful_frames: usize,
    /// Non-response transmissions checked for DIFS.
    pub deferrals: usize,
    /// Backoff draws checked.
    pub draws: usize,
    /// Finished packets whose breakdown was checked.
    pub packets: usize,
}

/// Checks invariants 1-6; the error says which and where.
pub fn check_invariants(net: &WifiNetwork) -> Result<CheckReport, Violation> {
    let frames = net.frame_log();
    let meta = net.frame_meta();
    let geo = net.geometry();
    let mut rep = CheckReport {
        frames: frames.len(),
        successful_frames: 0,
        deferrals: 0,
        draws: 0,
        packets: 0,
    };
    // 1.
    for (k, f) in frames.iter().enumerate() {
        if f.end <= f.start {
            return Err(Violation::Airtime(k));
        }
        if k > 0 && frames[k - 1].start > f.start {
            return Err(Violation::Order(k));
        }
    }
    let max_air = frames
        .iter()
        .map(|f| f.end - f.start)
        .max()
        .unwrap_or_default();
    // An upper bound of every pairwise delay (O(n), not O(n^2)): it only widens the windows
    // searched below.
    let max_delay = geo.max_delay_bound();
    // Arrival interval of frame g at node n, if n senses it (its own frames included).
    let arrival = |g: usize, n: NodeId| -> Option<(SimTime, SimTime)> {
        let f = &frames[g];
        if f.tx == n {
            Some((f.start, f.end))
        } else if geo.hears(f.tx, n) {
            let d = geo.delay(f.tx, n);
            Some((f.start + d, f.end + d))
        } else {
            None
        }
    };
    // When n's carrier sense reports frame g busy (cca_busy_delay after its arrival).
    let cca = net.config().phy.cca_busy_delay;
    let sensed = |g: usize, n: NodeId| -> Option<(SimTime, SimTime)> {
        let (s, e) = arrival(g, n)?;
        if frames[g].tx == n {
            return Some((s, e));
        }
        let c = cca.min(SimDuration::from_nanos(
            (e - s).as_nanos().saturating_sub(1),
        ));
        Some((s + c, e))
    };
    // Frames whose start lies in [lo, hi].
    let window = |lo: SimTime, hi: SimTime| {
        let a = frames.partition_point(|f| f.start < lo);
        let b = frames.partition_point(|f| f.start <= hi);
        a..b
    };
    let difs = net.ifs().difs;
    for (k, f) in frames.iter().enumerate() {
        // 2.
        if f.received
            && let Some(r) = f.rx
        {
            rep.successful_frames += 1;
            let Some((s, e)) = arrival(k, r) else {
                return Err(Violation::Unheard(k));
            };
            let lo = SimTime::from_nanos(
                s.as_nanos()
                    .saturating_sub((max_air + max_delay).as_nanos()),
            );
            for g in window(lo, e) {
                if g == k {
                    continue;
                }
                if let Some((gs, ge)) = arrival(g, r)
                    && gs < e
                    && ge > s
                {
                    return Err(Violation::Overlap {
                        frame: k,
                        kind: f.kind,
                        tx: f.tx,
                        rx: r,
                        other: g,
                    });
                }
            }
        }
        // 3.
        if !meta[k].response {
            rep.deferrals += 1;
            let s = f.start;
            let lo = SimTime::from_nanos(
                s.as_nanos()
                    .saturating_sub((max_air + max_delay + difs).as_nanos()),
            );
            for g in window(lo, s) {
                if g == k {
                    continue;
                }
                if let Some((gs, ge)) = sensed(g, f.tx)
                    && gs < s
                    && ge + difs > s
                {
                    return Err(Violation::Difs {
                        frame: k,
                        kind: f.kind,
                        tx: f.tx,
                        start: s,
                        idle: s.saturating_since(ge),
                        other: g,
                        sensed_until: ge,
                        difs,
                    });
                }
            }
        }
    }
    // 4.
    let mac = &net.config().mac;
    for d in net.backoff_draws() {
        rep.draws += 1;
        let cw_ok = (d.cw + 1).is_power_of_two() && d.cw >= mac.cw_min && d.cw <= mac.cw_max;
        if !cw_ok || d.slots > d.cw {
            return Err(Violation::Backoff(*d));
        }
    }
    // 5.
    let c = conservation(net, None);
    if !c.holds() {
        return Err(Violation::Conservation(c));
    }
    let mut unfinished = vec![0usize; net.node_count()];
    for p in net.packets() {
        if p.outcome.is_none()
            && let Some(u) = unfinished.get_mut(p.src as usize)
        {
            *u += 1;
        }
    }
    for n in 0..net.node_count() as NodeId {
        let pending = unfinished[n as usize];
        let q = net.queued(n);
        if pending > q || q > pending + 1 {
            return Err(Violation::Queue {
                node: n,
                pending,
                queued: q,
            });
        }
    }
    // 6.
    for p in net.packets() {
        if let (Some(_), Some(d)) = (p.outcome, p.delay()) {
            rep.packets += 1;
            if p.breakdown.total() != d {
                return Err(Violation::Breakdown {
                    packet: p.id,
                    breakdown: p.breakdown,
                    delay: d,
                });
            }
        }
    }
    Ok(rep)
}
