//! `channel_timeline.svg`: who is on the 802.11b channel over the window of `[outputs]
//! schedule_window` (the schedule charts' window), one row per station (the nodes of
//! `summary.json`'s `network.nodes`, in node-id order).
//!
//! Drawn from `frames.pcap` (so `kairos plot DIR` redraws it; without the pcap, `[outputs] pcap
//! = false`, there is none): every frame is a block on its transmitter's row from its first
//! preamble instant (the pcap timestamp) for its airtime — the clause 16 TXTIME of its length at
//! its rate and preamble (`fidelity = "standard"`), or the TrueTime airtime
//! `max(8 * bytes, min_frame_bits) / rate` (`fidelity = "truetime"`, from the run's
//! `scenario.resolved.toml`). DATA frames are blue, ACKs green, RTS/CTS purple. An ACK or CTS
//! names only its receiver: its transmitter is the receiver of the latest DATA or RTS that
//! receiver sent before it (the frame it answers). Frames that overlap in time on air (at the
//! transmitters) get a red outline, and a translucent red band covers, on each row, the instants
//! where a frame of that station overlaps another frame (the union of its overlaps): the
//! collisions. Blocks are clipped to the window.

use std::path::Path;

use plotters::style::RGBColor;

use super::chart::PlotError;
use super::chart::rows::{Block, Height, RowChart, Swatch, window_label, window_of};
use super::chart::{Format, title_for};
use crate::net::FrameKind;
use crate::net::pcap::radiotap::FLAG_SHORT_PREAMBLE;
use crate::net::pcap::{node_of_default_mac, read_pcap};
use crate::net::wifi::phy::{Preamble, Rate, truetime_airtime, txtime_with};

/// DATA frames.
pub const DATA: RGBColor = RGBColor(31, 119, 180);
/// ACK frames.
pub const ACK: RGBColor = RGBColor(44, 160, 44);
/// RTS and CTS frames.
pub const RTS_CTS: RGBColor = RGBColor(148, 103, 189);
/// Collisions: the outline of an overlapping frame and the band over an overlap.
pub const COLLISION: RGBColor = RGBColor(220, 0, 0);

/// One frame on air (ns).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OnAir {
    /// Transmitting node.
    pub tx: u32,
    /// First preamble instant.
    pub start: u64,
    /// End of the frame at the transmitter.
    pub end: u64,
    /// Kind.
    pub kind: FrameKind,
}

/// How airtime is computed from a frame's length and rate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Airtime {
    /// Clause 16 TXTIME (preamble + PLCP header + ceil(8 bytes / rate)).
    Standard,
    /// TrueTime's `max(8 bytes, min_bits) / rate`.
    Truetime {
        /// `network.truetime.min_frame_bits`.
        min_bits: u64,
    },
}

/// The frames of a `frames.pcap`, with their transmitters and ends; `None` if it cannot be
/// read. Frames whose transmitter cannot be told are left out.
pub fn frames_on_air(pcap: &[u8], airtime: Airtime) -> Option<Vec<OnAir>> {
    let recs = read_pcap(pcap).ok()?;
    let mut out: Vec<OnAir> = Vec::with_capacity(recs.len());
    // Per node, the receiver of its latest DATA or RTS (who answers an ACK or CTS to it).
    let mut answered_by: std::collections::BTreeMap<u32, u32> = Default::default();
    for r in &recs {
        let kind = r.mac.kind;
        let tx = match kind {
            FrameKind::Data | FrameKind::Rts => {
                let tx = r.mac.ta.and_then(node_of_default_mac);
                if let (Some(t), Some(rx)) = (tx, node_of_default_mac(r.mac.ra)) {
                    answered_by.insert(t, rx);
                }
                tx
            }
            FrameKind::Ack | FrameKind::Cts => {
                node_of_default_mac(r.mac.ra).and_then(|to| answered_by.get(&to).copied())
            }
        };
        let Some(tx) = tx else { continue };
        let Some(rate) = r
            .radiotap
            .rate_500kbps
            .and_then(|u| Rate::from_kbps(u32::from(u) * 500))
        else {
            continue;
        };
        let short = r
            .radiotap
            .flags
            .is_some_and(|f| f & FLAG_SHORT_PREAMBLE != 0);
        let air = match airtime {
            Airtime::Standard => {
                let p = if short {
                    Preamble::Short
                } else {
                    Preamble::Long
                };
                txtime_with(p, r.mpdu_bytes, rate)
            }
            Airtime::Truetime { min_bits } => {
                truetime_airtime(8 * u64::from(r.mpdu_bytes), min_bits, rate)
            }
        };
        out.push(OnAir {
            tx,
            start: r.ts_ns,
            end: r.ts_ns.saturating_add(air.as_nanos()),
            kind,
        });
    }
    Some(out)
}

/// The pairs `(i, j)`, `i < j`, of frames that overlap in time on air, with the overlap
/// `[from, to)` (ns). `frames` in order of their start, as the pcap has them.
pub fn overlaps(frames: &[OnAir]) -> Vec<(usize, usize, u64, u64)> {
    let mut out = Vec::new();
    for (i, a) in frames.iter().enumerate() {
        for (j, b) in frames.iter().enumerate().skip(i + 1) {
            if b.start >= a.end {
                // Sorted by start: every later frame starts after `a` ends too.
                break;
            }
            let (from, to) = (a.start.max(b.start), a.end.min(b.end));
            if to > from {
                out.push((i, j, from, to));
            }
        }
    }
    out
}

/// Per transmitter (in node order), the collision bands of its row: the union of the overlaps
/// of `pairs` that involve one of its frames, as disjoint intervals `[from, to)` (ns) in order.
pub fn collision_bands(
    frames: &[OnAir],
    pairs: &[(usize, usize, u64, u64)],
) -> std::collections::BTreeMap<u32, Vec<(u64, u64)>> {
    let mut by_row: std::collections::BTreeMap<u32, Vec<(u64, u64)>> = Default::default();
    for &(i, j, from, to) in pairs {
        for k in [i, j] {
            by_row.entry(frames[k].tx).or_default().push((from, to));
        }
    }
    for v in by_row.values_mut() {
        v.sort_unstable();
        let mut merged: Vec<(u64, u64)> = Vec::with_capacity(v.len());
        for &(a, b) in v.iter() {
            match merged.last_mut() {
                Some(last) if a <= last.1 => last.1 = last.1.max(b),
                _ => merged.push((a, b)),
            }
        }
        *v = merged;
    }
    by_row
}

/// The airtime rule of the run in `dir` (`network.fidelity` of its `scenario.resolved.toml`).
fn airtime_of(dir: &Path) -> Airtime {
    let t: Option<toml::Table> =
        super::chart::resolved_toml(dir).and_then(|t| toml::from_str(&t).ok());
    let net = t.as_ref().and_then(|t| t.get("network"));
    match net.and_then(|n| n.get("fidelity")?.as_str()) {
        Some("truetime") => Airtime::Truetime {
            min_bits: net
                .and_then(|n| n.get("truetime")?.get("min_frame_bits")?.as_integer())
                .and_then(|b| u64::try_from(b).ok())
                .unwrap_or(272),
        },
        _ => Airtime::Standard,
    }
}

/// Draws `channel_timeline.{svg,png}` if `dir` holds a `frames.pcap`; returns the files
/// written.
pub fn draw_channel(
    dir: &Path,
    fmt: Format,
    summary: &serde_json::Value,
) -> Result<Vec<String>, PlotError> {
    let Some(bytes) = super::chart::read_run_file(&dir.join("frames.pcap"), u64::MAX)? else {
        return Ok(Vec::new());
    };
    let Some(mut frames) = frames_on_air(&bytes, airtime_of(dir)) else {
        return Ok(Vec::new());
    };
    // A transmitter at or beyond the station limit is no node of a kairos run (a damaged
    // pcap): its frames are left out, rather than a row drawn for every id below it.
    frames.retain(|f| (f.tx as usize) < crate::net::wifi::config::MAX_STATIONS);
    // In order of their start, as kairos writes them (the overlap search relies on it; a
    // stable sort leaves a kairos pcap's order as it is).
    frames.sort_by_key(|f| f.start);
    let net = summary.get("network").unwrap_or(summary);
    let mut rows: Vec<String> = net["nodes"]
        .as_array()
        .map(|a| {
            a.iter()
                .enumerate()
                .map(|(i, n)| {
                    n["name"]
                        .as_str()
                        .map_or(format!("node {i}"), str::to_string)
                })
                .collect()
        })
        .unwrap_or_default();
    if let Some(max) = frames.iter().map(|f| f.tx as usize).max() {
        while rows.len() <= max {
            rows.push(format!("node {}", rows.len()));
        }
    }
    if rows.is_empty() {
        return Ok(Vec::new());
    }
    let window = window_of(dir);
    let (w0, w1) = (window.0 * 1e6, window.1 * 1e6);
    let clip = |from: u64, to: u64| {
        let (a, b) = ((from as f64).max(w0), (to as f64).min(w1));
        (b > a).then_some((a / 1e6, b / 1e6))
    };
    // Only the frames within the longest airtime of the window can be drawn or overlap one
    // drawn: the others are left out before the overlaps are searched (a long run's pcap has
    // a thousand times more frames than the window).
    let longest = frames.iter().map(|f| f.end - f.start).max().unwrap_or(0) as f64;
    frames.retain(|f| (f.end as f64) > w0 - longest && (f.start as f64) < w1 + longest);
    let pairs = overlaps(&frames);
    let mut collided = vec![false; frames.len()];
    for &(i, j, _, _) in &pairs {
        collided[i] = true;
        collided[j] = true;
    }
    let mut blocks = Vec::new();
    for (row, bands) in collision_bands(&frames, &pairs) {
        for (from, to) in bands {
            if let Some((a, b)) = clip(from, to) {
                blocks.push(Block {
                    row: row as usize,
                    from: a,
                    to: b,
                    fill: COLLISION,
                    alpha: 0.3,
                    outline: None,
                    height: Height::Band,
                });
            }
        }
    }
    for (k, f) in frames.iter().enumerate() {
        let Some((a, b)) = clip(f.start, f.end) else {
            continue;
        };
        blocks.push(Block {
            row: f.tx as usize,
            from: a,
            to: b,
            fill: match f.kind {
                FrameKind::Data => DATA,
                FrameKind::Ack => ACK,
                FrameKind::Rts | FrameKind::Cts => RTS_CTS,
            },
            alpha: 1.0,
            outline: collided[k].then_some(COLLISION),
            height: Height::Full,
        });
    }
    let legend = vec![
        (
            Swatch::Block(DATA, 1.0, Height::Full, None),
            "DATA frame".to_string(),
        ),
        (Swatch::Block(ACK, 1.0, Height::Full, None), "ACK".into()),
        (
            Swatch::Block(RTS_CTS, 1.0, Height::Full, None),
            "RTS / CTS".into(),
        ),
        (
            Swatch::Block(RGBColor(255, 255, 255), 1.0, Height::Full, Some(COLLISION)),
            "frame overlapped another".into(),
        ),
        (
            Swatch::Block(COLLISION, 0.3, Height::Band, None),
            "overlap (collision)".into(),
        ),
    ];
    let chart = RowChart {
        title: title_for(
            dir,
            &format!("802.11b channel: frames on air, {}", window_label(window)),
        ),
        rows,
        window_ms: window,
        blocks,
        marks: Vec::new(),
        legend,
    };
    Ok(vec![super::chart::rows::write(
        dir,
        "channel_timeline",
        fmt,
        &chart,
    )?])
}
