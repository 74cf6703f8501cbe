//! Integration tests: the 802.11b channel (standard DCF and TrueTime mode).
//!
//! Every run goes through [`checked`], which applies the reusable invariant checker
//! (`kairos::net::wifi::check::check_invariants`) to the frame and packet logs.

use kairos::net::wifi::check::check_invariants;
use kairos::net::wifi::config::Fidelity;
use kairos::net::wifi::log::Outcome;
use kairos::net::wifi::phy::{Phy, Preamble, Rate, sizes, truetime_airtime, txtime_with};
use kairos::net::wifi::{WifiConfig, WifiNetwork, run_network_only};
use kairos::net::{Destination, FrameKind, NetEvent, Network, SendRequest};
use kairos::rng::StreamFactory;
use kairos::time::{SimDuration, SimTime};

fn us(x: u64) -> SimTime {
    SimTime::from_nanos(x * 1000)
}

fn parse(text: &str) -> WifiConfig {
    WifiConfig::from_toml_str(text).unwrap_or_else(|e| panic!("bad test config: {e}\n{text}"))
}

/// Runs the config alone for `secs` and checks the invariants.
fn checked(cfg: &WifiConfig, seed: u64, dur: SimDuration) -> WifiNetwork {
    let net = run_network_only(cfg, &StreamFactory::new(seed, 0), dur).expect("valid config");
    if let Err(e) = check_invariants(&net) {
        panic!("invariant violated: {e}");
    }
    net
}

/// Drives a network by hand until `end`, collecting outcomes, and checks the invariants.
fn drive(net: &mut WifiNetwork, end: SimTime) -> Vec<NetEvent> {
    let mut out = Vec::new();
    while let Some(t) = net.poll_at() {
        if t > end {
            break;
        }
        net.poll(t, &mut out);
    }
    if let Err(e) = check_invariants(net) {
        panic!("invariant violated: {e}");
    }
    out
}

/// `n` saturated stations sending `bytes` to an AP; `extra` is appended (TOML).
fn saturated(n: usize, bytes: u32, extra: &str) -> WifiConfig {
    let mut t = String::from("nodes = [{ name = \"ap\" }");
    for i in 0..n {
        t += &format!(", {{ name = \"sta{i}\" }}");
    }
    t += "]\n";
    t += extra;
    t += "\n";
    for i in 0..n {
        t += &format!(
            "[[traffic]]\nname = \"sat{i}\"\nkind = \"saturated\"\nsrc = \"sta{i}\"\ndst = \"ap\"\nbytes = {bytes}\n"
        );
    }
    parse(&t)
}

fn throughput_bit_per_s(net: &WifiNetwork, dur: SimDuration) -> f64 {
    let bytes: u64 = net
        .packets()
        .iter()
        .filter(|p| p.outcome == Some(Outcome::Delivered))
        .map(|p| p.bytes as u64)
        .sum();
    8.0 * bytes as f64 / dur.as_secs_f64()
}

fn collision_probability(net: &WifiNetwork) -> f64 {
    let (mut a, mut f) = (0u64, 0u64);
    for i in 0..net.node_count() as u32 {
        let s = net.station_stats(i).unwrap();
        a += s.unicast_attempts;
        f += s.failed_attempts;
    }
    f as f64 / a as f64
}

// ----- PHY constants --------------------------------------------------------------------------

#[test]
fn phy_constants_match_the_standard() {
    let p = Phy::standard(Preamble::Long);
    assert_eq!(p.difs(), SimDuration::from_micros(50));
    assert_eq!(p.eifs(), SimDuration::from_micros(364));
    assert_eq!(p.ack_timeout(), SimDuration::from_micros(222));
    // 1500-byte MSDU + 28 bytes at 11 Mbit/s: 192 + ceil(12224 / 11) = 192 + 1112 us.
    assert_eq!(p.txtime(1528, Rate::R11), SimDuration::from_micros(1304));
    assert_eq!(
        p.txtime(sizes::ACK, Rate::R2),
        SimDuration::from_micros(248)
    );
    assert_eq!(
        txtime_with(Preamble::Short, sizes::ACK, Rate::R2),
        SimDuration::from_micros(96 + 56)
    );
    // TrueTime: max(bits, 272) / rate.
    assert_eq!(
        truetime_airtime(80, 272, Rate::R11),
        SimDuration::from_nanos(24_728)
    );
    assert_eq!(
        truetime_airtime(8 * 1500, 272, Rate::R11),
        SimDuration::from_nanos(1_090_910)
    );
}

// ----- closed forms ----------------------------------------------------------------------------

fn one_station_closed_form(bytes: u32) -> f64 {
    let p = Phy::standard(Preamble::Long);
    let t_data = p.txtime(bytes + 28, Rate::R11).as_secs_f64();
    let t_ack = p.txtime(14, Rate::R2).as_secs_f64();
    let cycle = p.difs().as_secs_f64()
        + 15.5 * p.slot.as_secs_f64()
        + t_data
        + p.sifs.as_secs_f64()
        + t_ack;
    8.0 * bytes as f64 / cycle
}

#[test]
fn one_saturated_station_matches_the_closed_form() {
    for bytes in [100u32, 1500] {
        let dur = SimDuration::from_secs(20);
        let net = checked(&saturated(1, bytes, ""), 11, dur);
        let s = throughput_bit_per_s(&net, dur);
        let expect = one_station_closed_form(bytes);
        let rel = (s - expect).abs() / expect;
        assert!(
            rel < 0.005,
            "{bytes} B: {s} vs closed form {expect} ({rel})"
        );
        assert_eq!(collision_probability(&net), 0.0);
    }
}

// ----- Bianchi (2000) saturation model ----------------------------------------------------------

/// Bianchi's fixed point: (tau, p) for n stations, W = CWmin + 1, m backoff stages.
fn bianchi_fixed_point(n: usize, w: f64, m: i32) -> (f64, f64) {
    // Bianchi's eq. (7), with (1 - (2p)^m) / (1 - 2p) written as a finite geometric sum so
    // that p = 1/2 is not a removable singularity.
    let tau_of = |p: f64| {
        let geo: f64 = (0..m).map(|k| (2.0 * p).powi(k)).sum();
        2.0 / (w + 1.0 + p * w * geo)
    };
    if n == 1 {
        return (tau_of(0.0), 0.0);
    }
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..200 {
        let p = 0.5 * (lo + hi);
        let g = 1.0 - (1.0 - tau_of(p)).powi(n as i32 - 1);
        if g > p {
            lo = p;
        } else {
            hi = p;
        }
    }
    let p = 0.5 * (lo + hi);
    (tau_of(p), p)
}

/// Bianchi's saturation throughput (bit/s) with collision time DATA + DIFS.
fn bianchi_throughput(n: usize, bytes: u32) -> (f64, f64) {
    let phy = Phy::standard(Preamble::Long);
    let (tau, p) = bianchi_fixed_point(n, 32.0, 5);
    let ptr = 1.0 - (1.0 - tau).powi(n as i32);
    let ps = n as f64 * tau * (1.0 - tau).powi(n as i32 - 1) / ptr;
    let t_data = phy.txtime(bytes + 28, Rate::R11).as_secs_f64();
    let t_ack = phy.txtime(14, Rate::R2).as_secs_f64();
    let difs = phy.difs().as_secs_f64();
    let ts = t_data + phy.sifs.as_secs_f64() + t_ack + difs;
    let tc = t_data + difs;
    let sigma = phy.slot.as_secs_f64();
    let s = ps * ptr * 8.0 * bytes as f64
        / ((1.0 - ptr) * sigma + ptr * ps * ts + ptr * (1.0 - ps) * tc);
    (s, p)
}

#[test]
fn bianchi_fixed_point_reproduces_the_paper_regime() {
    // Sanity of the reference itself: p grows with n, tau shrinks, and for n = 1 the
    // throughput is the one-station closed form (no collisions).
    let (t5, p5) = bianchi_fixed_point(5, 32.0, 5);
    let (t50, p50) = bianchi_fixed_point(50, 32.0, 5);
    assert!(p5 < p50 && t5 > t50);
    let (s1, _) = bianchi_throughput(1, 1500);
    let rel = (s1 - one_station_closed_form(1500)).abs() / s1;
    assert!(rel < 1e-9, "{s1} {} {rel}", one_station_closed_form(1500));
}

/// Mean throughput and collision probability over `seeds` runs of `secs` each.
fn saturation_point(n: usize, bytes: u32, extra: &str, seeds: u64, secs: u64) -> (f64, f64) {
    let dur = SimDuration::from_secs(secs);
    let cfg = saturated(
        n,
        bytes,
        &format!("[mac]\nshort_retry_limit = 1000000\n{extra}"),
    );
    let (mut s, mut p) = (0.0, 0.0);
    for seed in 0..seeds {
        let net = checked(&cfg, 1000 * seed + n as u64, dur);
        s += throughput_bit_per_s(&net, dur) / seeds as f64;
        p += collision_probability(&net) / seeds as f64;
    }
    (s, p)
}

/// Bianchi comparison table; returns the worst |relative throughput error| and |p error|.
fn bianchi_table(extra: &str, label: &str) -> (f64, f64) {
    let (mut ws, mut wp) = (0.0f64, 0.0f64);
    eprintln!("{label}");
    eprintln!(
        "| n | payload B | Bianchi Mbit/s | kairos Mbit/s | diff | Bianchi p | kairos p | diff |"
    );
    eprintln!("|---|---|---|---|---|---|---|---|");
    for bytes in [100u32, 1000] {
        for n in [2usize, 5, 10, 20, 50] {
            let secs = if n == 50 && bytes == 100 { 6 } else { 10 };
            let (s, p) = saturation_point(n, bytes, extra, 2, secs);
            let (sb, pb) = bianchi_throughput(n, bytes);
            eprintln!(
                "| {n} | {bytes} | {:.3} | {:.3} | {:+.2}% | {pb:.4} | {p:.4} | {:+.4} |",
                sb / 1e6,
                s / 1e6,
                100.0 * (s - sb) / sb,
                p - pb
            );
            ws = ws.max(((s - sb) / sb).abs());
            wp = wp.max((p - pb).abs());
        }
    }
    (ws, wp)
}

/// N saturated stations against Bianchi (2000), with the standard's ACK timeout (222 us).
/// Residual: stations whose frames collided wait the ACK timeout while the others resume
/// after DIFS (Bianchi charges everyone DATA + DIFS); see docs/wifi.md.
#[test]
fn saturation_matches_bianchi() {
    let (ws, wp) = bianchi_table("", "standard ACK timeout (222 us)");
    assert!(ws < 0.04, "worst throughput error {ws}");
    assert!(wp < 0.015, "worst collision-probability error {wp}");
}

/// The same with the ACK timeout set to DIFS, so that a collision costs every station
/// DATA + DIFS exactly as in Bianchi's model: the residual of the collision probability
/// shrinks to sampling noise plus the model's own approximation.
#[test]
fn saturation_with_bianchis_collision_time() {
    let (ws, wp) = bianchi_table(
        "ack_timeout = \"50 us\"\n",
        "ACK timeout = DIFS (Bianchi's T_c)",
    );
    assert!(ws < 0.04, "worst throughput error {ws}");
    assert!(wp < 0.01, "worst collision-probability error {wp}");
}

// ----- timelines (zero propagation delay, carrier sense at arrival, forced draws) -----------

/// Nodes on a line, no propagation delay, CCA busy at the first arrival: hand-checkable times.
fn timeline(nodes: &[&str], extra: &str) -> WifiNetwork {
    timeline_with(nodes, "", extra)
}

/// As [`timeline`], with top-level keys `top`.
fn timeline_with(nodes: &[&str], top: &str, extra: &str) -> WifiNetwork {
    let list: Vec<String> = nodes
        .iter()
        .map(|n| format!("{{ name = \"{n}\" }}"))
        .collect();
    let text = format!(
        "{top}nodes = [{}]\n[phy]\npropagation = false\ncca_busy_delay = \"0 us\"\n{extra}",
        list.join(", ")
    );
    WifiNetwork::new(&parse(&text), &StreamFactory::new(5, 0)).unwrap()
}

fn send_at(
    net: &mut WifiNetwork,
    out: &mut Vec<NetEvent>,
    t: SimTime,
    src: u32,
    dst: Option<u32>,
    bytes: u32,
) -> u64 {
    net.poll(t, out);
    net.send(
        t,
        SendRequest {
            src,
            dst: dst.map(Destination::Node).unwrap_or(Destination::Broadcast),
            flow: 1,
            bytes,
        },
    )
}

fn starts(net: &WifiNetwork, kind: FrameKind) -> Vec<(u32, SimTime)> {
    net.frame_log()
        .iter()
        .filter(|f| f.kind == kind)
        .map(|f| (f.tx, f.start))
        .collect()
}

/// ```text
/// a:  | difs | DATA a (940)      | sifs | ACK (248) | difs | s s s |  (frozen, 2 left) ...
/// b:  frame at 100 finds the medium busy: backoff 3  ... | difs | s s s | DATA b ...
/// a:  post-backoff 5, 3 counted by 1358, resumes after b's ACK: | difs | s s | DATA a
/// ```
#[test]
fn timeline_deferral_freeze_and_resume() {
    let mut net = timeline(&["ap", "a", "b"], "");
    let (ap, a, b) = (0, 1, 2);
    net.force_backoff(b, [3, 7]);
    net.force_backoff(a, [5, 9]);
    let mut out = Vec::new();
    send_at(&mut net, &mut out, us(0), a, Some(ap), 1000);
    send_at(&mut net, &mut out, us(100), b, Some(ap), 1000);
    let p2 = send_at(&mut net, &mut out, us(1200), a, Some(ap), 1000);
    out.extend(drive(&mut net, us(10_000)));
    assert_eq!(
        starts(&net, FrameKind::Data),
        vec![(a, us(50)), (b, us(1358)), (a, us(2646))]
    );
    assert_eq!(
        starts(&net, FrameKind::Ack),
        vec![(ap, us(1000)), (ap, us(2308)), (ap, us(3596))]
    );
    // Immediate access at 50 us: no draw. b drew 3 at 100 us from CW 31.
    let d = net.backoff_draws();
    assert_eq!(
        (d[0].node, d[0].at, d[0].slots, d[0].cw),
        (b, us(100), 3, 31)
    );
    // The second packet of a: queue 48, DIFS 50 + 50, slots 60 + 40, frozen 1198, final 940.
    let r = &net.packets()[p2 as usize];
    let bd = r.breakdown;
    assert_eq!(bd.queue, SimDuration::from_micros(48));
    assert_eq!(bd.ifs, SimDuration::from_micros(100));
    assert_eq!(bd.backoff, SimDuration::from_micros(100));
    assert_eq!(bd.frozen, SimDuration::from_micros(1198));
    assert_eq!(bd.failed_attempts, SimDuration::ZERO);
    assert_eq!(bd.final_exchange, SimDuration::from_micros(940));
    assert_eq!(r.t_done, Some(us(3586)));
    assert_eq!(r.backoff_slots_drawn, 5);
    let delivered = out
        .iter()
        .filter(|e| matches!(e, NetEvent::Delivered { .. }))
        .count();
    assert_eq!(delivered, 3);
}

/// Nodes a, c, b (ids 0, 1, 2) on a line 40 m apart with path loss on and no propagation
/// delay: a and b are hidden from each other (80 m, range about 54 m), both reach c. `phy`
/// adds keys to `[phy]`.
fn hidden_terminals(phy: &str) -> WifiNetwork {
    let text = format!(
        r#"
        nodes = [{{ name = "a", position_m = [-40.0, 0.0, 0.0] }},
                 {{ name = "c", position_m = [0.0, 0.0, 0.0] }},
                 {{ name = "b", position_m = [40.0, 0.0, 0.0] }}]
        [phy]
        propagation = false
        {phy}
        [path_loss]
    "#
    );
    WifiNetwork::new(&parse(&text), &StreamFactory::new(5, 0)).unwrap()
}

/// Hidden terminals a and b (80 m apart, range about 54 m) both reach c. c locks on a's
/// frame at 50 us; b's starts at 150 us (after the preamble window): PHY receive error at
/// 990 us, medium idle at 1090 us, so c defers EIFS (364 us), not DIFS: DATA at 1454 us.
#[test]
fn timeline_eifs_after_a_corrupted_reception() {
    let mut net = hidden_terminals("cca_busy_delay = \"0 us\"");
    let (a, c, b) = (0, 1, 2);
    assert!(!net.geometry().hears(a, b) && net.geometry().hears(a, c));
    net.force_backoff(c, [0]);
    net.force_backoff(a, [20]);
    net.force_backoff(b, [30]);
    let mut out = Vec::new();
    send_at(&mut net, &mut out, us(0), a, Some(c), 1000);
    send_at(&mut net, &mut out, us(150), b, Some(c), 1000);
    send_at(&mut net, &mut out, us(500), c, Some(a), 1000);
    drive(&mut net, us(1500));
    let data = starts(&net, FrameKind::Data);
    assert_eq!(data[..3], [(a, us(50)), (b, us(150)), (c, us(1454))]);
    assert_eq!(net.station_stats(c).unwrap().rx_errors, 1);
    // a's ACK timeout at 990 + 222 us: retry with CW doubled to 63.
    let d = net
        .backoff_draws()
        .iter()
        .find(|d| d.node == a)
        .copied()
        .unwrap();
    assert_eq!((d.at, d.cw, d.slots), (us(1212), 63, 20));
}

/// Hidden terminals a and b both reach c (no propagation delay, CCA busy 4 us after a signal's
/// energy). a's DATA is on the air at c over [50, 990] us; b's starts at 988 us, 2 us before
/// a's ends: its energy overlaps a's last 2 us at c although c's carrier sense reports it only
/// at 992 us, after a's end; and a's energy left c at 990 us, 2 us after b's arrived. Neither
/// frame is received at c (two receive errors, no ACK), and
/// the invariant checker, which compares the energy intervals, finds no decoded frame
/// overlapped. Counting the overlap from the CCA instant instead, c would decode a and ACK it
/// at 1000 us.
#[test]
fn timeline_an_overlap_within_the_last_cca_delay_of_a_frame_corrupts_it() {
    let mut net = hidden_terminals("");
    let (a, c, b) = (0, 1, 2);
    assert!(!net.geometry().hears(a, b) && net.geometry().hears(b, c));
    // Retries only after b's frame has ended at c (a's ACK timeout at 1212 us plus 60 slots).
    net.force_backoff(a, [60]);
    net.force_backoff(b, [30]);
    let mut out = Vec::new();
    send_at(&mut net, &mut out, us(0), a, Some(c), 1000);
    send_at(&mut net, &mut out, us(988), b, Some(c), 1000);
    drive(&mut net, us(2000));
    let data = starts(&net, FrameKind::Data);
    assert_eq!(data[..2], [(a, us(50)), (b, us(988))]);
    assert!(starts(&net, FrameKind::Ack).is_empty());
    assert_eq!(net.station_stats(c).unwrap().rx_errors, 2);
}

/// Same-instant collision seen by a third station: with `energy_only` (default) no preamble
/// is locked and it defers DIFS; with `rx_error` it defers EIFS.
#[test]
fn timeline_same_slot_collision_energy_or_error() {
    for (mode, expect) in [("energy_only", 990 + 50), ("rx_error", 990 + 364)] {
        let mut net = timeline(&["a", "b", "c"], &format!("collision_rx = \"{mode}\"\n"));
        net.force_backoff(2, [0]);
        let mut out = Vec::new();
        send_at(&mut net, &mut out, us(0), 0, Some(2), 1000);
        send_at(&mut net, &mut out, us(0), 1, Some(2), 1000);
        send_at(&mut net, &mut out, us(100), 2, Some(0), 1000);
        drive(&mut net, us(1500));
        let data = starts(&net, FrameKind::Data);
        assert_eq!(
            data[..3],
            [(0, us(50)), (1, us(50)), (2, us(expect))],
            "{mode}"
        );
    }
}

/// Every attempt lost (per-link frame error 1): three attempts with CW 31 -> 63 -> 127, the
/// Retry bit on retransmissions, discard at the retry limit, CW reset to 31.
/// ```text
/// | difs | DATA (940) | ack timeout (222) | s s | DATA R | timeout | s | DATA R | timeout | drop
/// 0     50          990               1212 1252      2192    2414 2434     3374    3596
/// ```
#[test]
fn timeline_retry_with_cw_doubling_until_the_limit() {
    let mut net = timeline(
        &["ap", "a"],
        "[mac]\nshort_retry_limit = 3\n[loss]\nlinks = [{ from = \"a\", to = \"ap\", per_attempt = 1.0 }]\n",
    );
    net.force_backoff(1, [2, 1, 0]);
    let mut out = Vec::new();
    let p = send_at(&mut net, &mut out, us(0), 1, Some(0), 1000);
    out.extend(drive(&mut net, us(5000)));
    let data: Vec<_> = net
        .frame_log()
        .iter()
        .filter(|f| f.kind == FrameKind::Data)
        .collect();
    assert_eq!(
        data.iter().map(|f| f.start).collect::<Vec<_>>(),
        [us(50), us(1252), us(2434)]
    );
    assert_eq!(
        data.iter().map(|f| f.retry).collect::<Vec<_>>(),
        [false, true, true]
    );
    assert!(data.iter().all(|f| f.seq == data[0].seq && !f.received));
    let cws: Vec<u32> = net.backoff_draws().iter().map(|d| d.cw).collect();
    assert_eq!(cws, [63, 127, 31]);
    let r = &net.packets()[p as usize];
    assert_eq!(r.outcome, Some(Outcome::DroppedRetryLimit));
    assert_eq!(r.t_done, Some(us(3596)));
    assert_eq!(r.attempts, 3);
    assert_eq!(r.breakdown.ifs, SimDuration::from_micros(50));
    assert_eq!(r.breakdown.backoff, SimDuration::from_micros(60));
    assert_eq!(
        r.breakdown.failed_attempts,
        SimDuration::from_micros(3 * 1162)
    );
    assert!(out.iter().any(|e| matches!(e, NetEvent::Dropped { id, reason: kairos::net::DropReason::DroppedRetryLimit, .. } if *id == p)));
}

/// ACKs lost (per-link frame error 1 from ap to a): the ap delivers the first copy, filters
/// the retransmission (same transmitter and sequence number, Retry bit set) and still ACKs it.
#[test]
fn timeline_duplicate_filtering() {
    let mut net = timeline(
        &["ap", "a"],
        "[mac]\nshort_retry_limit = 2\n[loss]\nlinks = [{ from = \"ap\", to = \"a\", per_attempt = 1.0 }]\n",
    );
    net.force_backoff(1, [0, 0]);
    let mut out = Vec::new();
    let p = send_at(&mut net, &mut out, us(0), 1, Some(0), 1000);
    out.extend(drive(&mut net, us(5000)));
    let data: Vec<_> = net
        .frame_log()
        .iter()
        .filter(|f| f.kind == FrameKind::Data)
        .collect();
    // The ACK (1000..1248) is locked at a when the timeout expires at 1212: a decides at its
    // end (bad FCS), then EIFS 364: retransmission at 1248 + 364 = 1612.
    assert_eq!(
        data.iter().map(|f| (f.start, f.retry)).collect::<Vec<_>>(),
        [(us(50), false), (us(1612), true)]
    );
    assert_eq!(
        starts(&net, FrameKind::Ack),
        vec![(0, us(1000)), (0, us(2562))]
    );
    let delivered: Vec<_> = out
        .iter()
        .filter(|e| matches!(e, NetEvent::Delivered { .. }))
        .collect();
    assert_eq!(delivered.len(), 1);
    let r = &net.packets()[p as usize];
    assert_eq!(
        (r.outcome, r.t_done, r.attempts),
        (Some(Outcome::Delivered), Some(us(990)), 2)
    );
    assert!(!out.iter().any(|e| matches!(e, NetEvent::Dropped { .. })));
}

/// Broadcast: no ACK, no retry even when a receiver missed it.
#[test]
fn timeline_broadcast_has_no_ack() {
    let mut net = timeline(
        &["a", "b", "c"],
        "[loss]\nlinks = [{ from = \"a\", to = \"b\", per_attempt = 1.0 }]\n",
    );
    let mut out = Vec::new();
    let p = send_at(&mut net, &mut out, us(0), 0, None, 200);
    out.extend(drive(&mut net, us(5000)));
    assert_eq!(net.frame_log().len(), 1);
    let f = net.frame_log()[0];
    assert_eq!(
        (f.kind, f.rx, f.start, f.received),
        (FrameKind::Data, None, us(50), false)
    );
    let got: Vec<u32> = out
        .iter()
        .filter_map(|e| match e {
            NetEvent::Delivered { dst, .. } => Some(*dst),
            _ => None,
        })
        .collect();
    assert_eq!(got, [2]);
    let r = &net.packets()[p as usize];
    assert_eq!((r.outcome, r.attempts), (Some(Outcome::Delivered), 1));
    assert_eq!(net.station_stats(0).unwrap().failed_attempts, 0);
}

/// RTS/CTS: `| difs | RTS 272 | sifs | CTS 248 | sifs | DATA 940 | sifs | ACK 248 |`.
#[test]
fn timeline_rts_cts_exchange() {
    let mut net = timeline(&["ap", "a", "b"], "[mac]\nrts_threshold_bytes = 500\n");
    let mut out = Vec::new();
    send_at(&mut net, &mut out, us(0), 1, Some(0), 1000);
    drive(&mut net, us(3000));
    let seq: Vec<(FrameKind, u32, SimTime, SimTime)> = net
        .frame_log()
        .iter()
        .map(|f| (f.kind, f.tx, f.start, f.end))
        .collect();
    assert_eq!(
        seq,
        [
            (FrameKind::Rts, 1, us(50), us(322)),
            (FrameKind::Cts, 0, us(332), us(580)),
            (FrameKind::Data, 1, us(590), us(1530)),
            (FrameKind::Ack, 0, us(1540), us(1788)),
        ]
    );
    // b set its NAV from the RTS: until 322 + 3 SIFS + CTS + DATA + ACK = 1788 us.
    assert_eq!(net.frame_log()[0].duration_us, 30 + 248 + 940 + 248);
}

// ----- hidden terminals ---------------------------------------------------------------------

fn two_senders(x: f64) -> WifiConfig {
    parse(&format!(
        r#"
        nodes = [{{ name = "a", position_m = [-{x}, 0.0, 0.0] }},
                 {{ name = "ap", position_m = [0.0, 0.0, 0.0] }},
                 {{ name = "b", position_m = [{x}, 0.0, 0.0] }}]
        [path_loss]
        [[traffic]]
        name = "a"
        kind = "saturated"
        src = "a"
        dst = "ap"
        bytes = 1000
        [[traffic]]
        name = "b"
        kind = "saturated"
        src = "b"
        dst = "ap"
        bytes = 1000
        "#
    ))
}

#[test]
fn hidden_terminals_collide_far_more_than_stations_in_range() {
    let dur = SimDuration::from_secs(5);
    let near = checked(&two_senders(20.0), 3, dur);
    let far = checked(&two_senders(40.0), 3, dur);
    assert!(near.geometry().fully_connected());
    assert!(
        !far.geometry().hears(0, 2) && far.geometry().hears(0, 1) && far.geometry().hears(2, 1)
    );
    let (pn, pf) = (collision_probability(&near), collision_probability(&far));
    eprintln!("hidden-terminal collision probability: in range {pn:.4}, hidden {pf:.4}");
    // In range: Bianchi's two-station value (about 0.06). Hidden: a frame overlaps the other
    // unless it fits in the other's idle gaps, a large fraction.
    assert!(pn < 0.1, "in range {pn}");
    assert!(pf > 0.3 && pf > 5.0 * pn, "hidden {pf} vs in range {pn}");
    assert!(throughput_bit_per_s(&far, dur) < throughput_bit_per_s(&near, dur));
}

// ----- TrueTime mode ------------------------------------------------------------------------

#[test]
fn truetime_airtime_and_closed_form() {
    for bytes in [20u32, 100, 1500] {
        let dur = SimDuration::from_secs(2);
        let net = checked(&saturated(1, bytes, "fidelity = \"truetime\"\n"), 1, dur);
        assert_eq!(net.config().fidelity, Fidelity::Truetime);
        let air = truetime_airtime(8 * bytes as u64, 272, Rate::R11);
        assert!(!net.frame_log().is_empty());
        for f in net.frame_log() {
            assert_eq!(f.kind, FrameKind::Data, "no ACK on air");
            assert_eq!(f.end - f.start, air);
        }
        // Back to back: success is known at the end of the frame at the receiver (1 m away),
        // no DIFS, no backoff after a success: one frame per airtime + propagation.
        let d = net.geometry().delay(1, 0);
        let expect = 8.0 * bytes as f64 / (air + d).as_secs_f64();
        let s = throughput_bit_per_s(&net, dur);
        assert!(
            (s - expect).abs() / expect < 0.005,
            "{bytes} B: {s} vs {expect}"
        );
    }
}

#[test]
fn truetime_failure_waits_the_ack_timeout_then_backs_off() {
    let mut net = timeline_with(
        &["ap", "a"],
        "fidelity = \"truetime\"\n",
        "[loss]\nlinks = [{ from = \"a\", to = \"ap\", per_attempt = 1.0 }]\n",
    );
    net.force_backoff(1, [3, 0, 0, 0, 0, 0]);
    let mut out = Vec::new();
    let p = send_at(&mut net, &mut out, us(0), 1, Some(0), 100);
    out.extend(drive(&mut net, us(10_000)));
    // 800 bits at 11 Mbit/s = 72 728 ns; failure known at the end, 40 us ACK timeout, then
    // 3 slots of backoff: the retry starts at 72.728 + 40 + 60 us.
    let data = net.frame_log();
    assert_eq!(data[0].start, us(0));
    assert_eq!(data[1].start, SimTime::from_nanos(72_728 + 40_000 + 60_000));
    // Retry limit 5: 6 attempts, then the frame is discarded.
    assert_eq!(data.len(), 6);
    assert_eq!(
        net.packets()[p as usize].outcome,
        Some(Outcome::DroppedRetryLimit)
    );
}

// ----- traffic, queues, losses ----------------------------------------------------------------

#[test]
fn disturbance_source_is_a_bernoulli_process() {
    let cfg = parse(
        r#"
        nodes = [{ name = "c" }, { name = "dist" }]
        [[traffic]]
        name = "dist"
        kind = "disturbance"
        src = "dist"
        dst = "c"
        bytes = 1500
        period = "50 ms"
        d = 0.7
        count = 2
        "#,
    );
    let net = checked(&cfg, 9, SimDuration::from_secs(20));
    let s = &net.sources()[0];
    assert_eq!(s.draws, 401, "draws at 0, 50 ms, ..., 20 s");
    // hits ~ Binomial(401, 0.3): within 4 standard deviations.
    let mean = 401.0 * 0.3;
    let sd = (401.0f64 * 0.3 * 0.7).sqrt();
    assert!((s.hits as f64 - mean).abs() < 4.0 * sd, "{} hits", s.hits);
    assert_eq!(net.packets().len() as u64, 2 * s.hits);
    // Frames arrive in pairs every 50 ms on an idle channel: each pair delivered.
    let early = SimTime::ZERO + SimDuration::from_millis(19_900);
    assert!(
        net.packets()
            .iter()
            .filter(|p| p.t_enqueue < early)
            .all(|p| p.outcome == Some(Outcome::Delivered))
    );
}

#[test]
fn drop_tail_and_keep_newest_queues_conserve_packets() {
    let cfg = parse(
        r#"
        nodes = [{ name = "ap" }, { name = "a" }, { name = "b" }]
        [mac]
        queue_length = 3
        [[traffic]]
        name = "flood"
        kind = "periodic"
        src = "a"
        dst = "ap"
        bytes = 1500
        period = "0.5 ms"
        [[traffic]]
        name = "sensor"
        kind = "periodic"
        src = "b"
        dst = "ap"
        bytes = 64
        period = "0.2 ms"
        queue = "keep_newest"
        [[traffic]]
        name = "load"
        kind = "saturated"
        src = "b"
        dst = "ap"
        bytes = 1500
        "#,
    );
    let net = checked(&cfg, 4, SimDuration::from_secs(2));
    let s = kairos::output::network::summary_json(
        net.statistics(SimTime::ZERO + SimDuration::from_secs(2))
            .as_ref(),
    );
    let c = &s["conservation"];
    assert_eq!(c["holds"], true);
    assert!(c["dropped_queue"].as_u64().unwrap() > 100, "{c}");
    let e = c["enqueued"].as_u64().unwrap();
    let sum = [
        "delivered",
        "dropped_retry_limit",
        "dropped_queue",
        "lost_post_mac",
        "still_queued",
    ]
    .iter()
    .map(|k| c[*k].as_u64().unwrap())
    .sum::<u64>();
    assert_eq!(e, sum);
    // keep_newest: a sensor packet leaves the queue unsent only when a newer packet of its
    // flow arrives (at that instant), or by drop-tail at its own arrival.
    let sensor: Vec<_> = net
        .packets()
        .iter()
        .filter(|p| p.src == 2 && p.bytes == 64)
        .collect();
    let superseded: Vec<_> = sensor
        .iter()
        .filter(|p| p.outcome == Some(Outcome::DroppedQueue))
        .collect();
    assert!(superseded.len() > 10);
    for p in &superseded {
        let t = p.t_done.unwrap();
        assert!(
            t == p.t_enqueue || sensor.iter().any(|q| q.id > p.id && q.t_enqueue == t),
            "packet {} dropped at {t} with no newer packet",
            p.id
        );
        assert_eq!(p.attempts, 0, "a packet in service is never superseded");
    }
    assert!(sensor.iter().any(|p| p.outcome == Some(Outcome::Delivered)));
}

#[test]
fn loss_layers_per_attempt_and_post_mac() {
    let dur = SimDuration::from_secs(10);
    let per = checked(&saturated(1, 500, "[loss]\nper_attempt = 0.2\n"), 2, dur);
    let post = checked(&saturated(1, 500, "[loss]\npost_mac = 0.3\n"), 2, dur);
    let end = SimTime::ZERO + dur;
    let sp = kairos::output::network::summary_json(per.statistics(end).as_ref());
    let sq = kairos::output::network::summary_json(post.statistics(end).as_ref());
    // per_attempt acts on every frame at every receiver (DATA and ACK): an attempt fails if
    // either is lost, 1 - 0.8^2 = 0.36, and is repaired by retries (7 attempts).
    let a = sp["total"]["attempt_loss_rate"].as_f64().unwrap();
    assert!((a - 0.36).abs() < 0.02, "attempt loss {a}");
    assert!(sp["total"]["delivery_loss_rate"].as_f64().unwrap() < 0.001);
    // post_mac leaves the MAC alone and drops 30 % of the delivered packets.
    assert_eq!(sq["total"]["attempt_loss_rate"].as_f64().unwrap(), 0.0);
    let d = sq["total"]["delivery_loss_rate"].as_f64().unwrap();
    assert!((d - 0.3).abs() < 0.02, "delivery loss {d}");
}

// ----- outputs ----------------------------------------------------------------------------------

#[test]
fn packets_csv_columns_and_exact_sums() {
    let net = checked(&saturated(3, 300, ""), 8, SimDuration::from_millis(500));
    let buf = kairos::output::network::packets_csv(net.logs().packets.unwrap());
    let text = String::from_utf8(buf).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        header,
        kairos::output::network::PACKETS_CSV_HEADER
            .split(',')
            .collect::<Vec<_>>()
    );
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let mut rows = 0;
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), header.len());
        if f[col("outcome")] == "pending" {
            continue;
        }
        rows += 1;
        // Seconds with 9 decimals, microseconds with 3: integer nanoseconds both ways.
        let us_ns = |c: &str| {
            let (a, b) = f[col(c)].split_once('.').unwrap();
            a.parse::<u64>().unwrap() * 1000 + b.parse::<u64>().unwrap()
        };
        let parts: u64 = [
            "queue_us",
            "ifs_us",
            "backoff_us",
            "frozen_us",
            "failed_attempts_us",
            "final_exchange_us",
        ]
        .iter()
        .map(|c| us_ns(c))
        .sum();
        assert_eq!(parts, us_ns("delay_us"), "{line}");
        let s_ns = |c: &str| {
            let (a, b) = f[col(c)].split_once('.').unwrap();
            assert_eq!(b.len(), 9);
            a.parse::<u64>().unwrap() * 1_000_000_000 + b.parse::<u64>().unwrap()
        };
        assert_eq!(s_ns("t_done_s") - s_ns("t_enqueue_s"), us_ns("delay_us"));
    }
    assert!(rows > 100);
}

#[test]
fn summary_reports_units_and_conservation() {
    let dur = SimDuration::from_secs(2);
    let net = checked(&saturated(4, 1000, ""), 1, dur);
    let s = kairos::output::network::summary_json(net.statistics(SimTime::ZERO + dur).as_ref());
    let t = &s["total"];
    for k in [
        "throughput_bit_per_s",
        "collision_probability",
        "channel_busy_fraction",
        "jain_fairness_index",
    ] {
        assert!(t[k].is_number(), "{k}");
    }
    for k in ["mean", "p50", "p90", "p99", "max"] {
        assert!(t["access_delay_us"][k].is_number(), "{k}");
    }
    let busy = t["channel_busy_fraction"].as_f64().unwrap();
    assert!(busy > 0.7 && busy <= 1.0, "{busy}");
    let j = t["jain_fairness_index"].as_f64().unwrap();
    assert!(j > 0.95 && j <= 1.0 + 1e-12, "{j}");
    assert_eq!(s["conservation"]["holds"], true);
    assert_eq!(s["nodes"].as_array().unwrap().len(), 5);
}

#[test]
fn same_seed_same_logs_other_seed_other_logs() {
    let cfg = saturated(5, 500, "");
    let dur = SimDuration::from_millis(300);
    let csv = |seed| {
        let net = checked(&cfg, seed, dur);
        let b = kairos::output::network::packets_csv(net.logs().packets.unwrap());
        (b, net.frame_log().to_vec())
    };
    assert_eq!(csv(1), csv(1));
    assert_ne!(csv(1).0, csv(2).0);
}

#[test]
fn polling_at_every_deadline_equals_one_poll() {
    let cfg = saturated(4, 400, "[loss]\nper_attempt = 0.05\n");
    let end = SimTime::ZERO + SimDuration::from_millis(200);
    let a = run_network_only(
        &cfg,
        &StreamFactory::new(3, 0),
        SimDuration::from_millis(200),
    )
    .unwrap();
    let mut b = WifiNetwork::new(&cfg, &StreamFactory::new(3, 0)).unwrap();
    let mut out = Vec::new();
    while let Some(t) = b.poll_at() {
        if t > end {
            break;
        }
        b.poll(t, &mut out);
        for e in &out {
            let at = match e {
                NetEvent::Delivered { at, .. } | NetEvent::Dropped { at, .. } => *at,
            };
            assert!(at <= t, "outcome reported before it happened");
        }
        out.clear();
    }
    assert_eq!(a.frame_log(), b.frame_log());
    assert_eq!(a.packets(), b.packets());
}

/// A driver that lets the model run ahead (`advance_quiet`) up to the next instant at which
/// it would act itself must see exactly what a driver polling at every deadline sees: the same
/// outcomes at the same instants and the same frame and packet logs. The "other events" are
/// sends from node 1 to node 2 at pseudo-random instants, between which the lookahead runs.
#[test]
fn running_ahead_between_outside_events_equals_polling_at_every_deadline() {
    let cfg = saturated(3, 700, "[loss]\nper_attempt = 0.05\n");
    let end = SimTime::ZERO + SimDuration::from_millis(300);
    // Instants of the outside sends: an xorshift sequence of gaps in [0, 2 ms).
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut sends = Vec::new();
    let mut t = 0u64;
    while t < end.as_nanos() {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        t += x % 2_000_000;
        sends.push(SimTime::from_nanos(t));
    }
    let req = SendRequest {
        src: 1,
        dst: Destination::Node(2),
        flow: 9,
        bytes: 120,
    };
    // (instant the driver saw it, outcome)
    let run = |ahead: bool| {
        let mut net = WifiNetwork::new(&cfg, &StreamFactory::new(4, 0)).unwrap();
        let mut seen = Vec::new();
        let mut out = Vec::new();
        let mut next_send = 0;
        let mut polls = 0u64;
        loop {
            let outside = sends.get(next_send).copied().filter(|&s| s <= end);
            let due = net.poll_at().filter(|&p| p <= end);
            match (due, outside) {
                (None, None) => break,
                // The kernel's order: an outside event at the same instant as a poll was
                // scheduled first (it is known in advance), so it goes first.
                (Some(p), Some(s)) if s <= p => {
                    net.send(s, req);
                    next_send += 1;
                }
                (None, Some(s)) => {
                    net.send(s, req);
                    next_send += 1;
                }
                (Some(p), _) => {
                    polls += 1;
                    net.poll(p, &mut out);
                    let quiet = out.is_empty();
                    seen.extend(out.drain(..).map(|e| (p, e)));
                    if ahead && quiet {
                        let before = outside.unwrap_or(SimTime::from_nanos(end.as_nanos() + 1));
                        net.advance_quiet(before);
                    }
                }
            }
        }
        if let Err(e) = check_invariants(&net) {
            panic!("invariant violated: {e}");
        }
        (
            seen,
            net.frame_log().to_vec(),
            net.packets().to_vec(),
            polls,
        )
    };
    let (a, b) = (run(false), run(true));
    assert!(a.0.len() > 100, "enough outcomes to compare: {}", a.0.len());
    for (p, e) in &b.0 {
        let at = match e {
            NetEvent::Delivered { at, .. } | NetEvent::Dropped { at, .. } => *at,
        };
        assert_eq!(at, *p, "an outcome is seen at the instant it happens");
    }
    assert_eq!(a.0, b.0);
    assert_eq!(a.1, b.1);
    assert_eq!(a.2, b.2);
    assert!(
        b.3 * 3 < a.3,
        "the lookahead saves polls: {} against {}",
        b.3,
        a.3
    );
}

// ----- configuration ------------------------------------------------------------------------

#[test]
fn configuration_errors_are_reported_not_panicked() {
    assert!(WifiConfig::from_toml_str("nodes = [{ name = \"a\" }]\nbogus = 1\n").is_err());
    assert!(
        WifiConfig::from_toml_str("nodes = [{ name = \"a\" }]\n[phy]\ndata_rate = \"6 Mbit/s\"\n")
            .is_err()
    );
    let bad_node = parse(
        "nodes = [{ name = \"a\" }]\n[[traffic]]\nname = \"t\"\nkind = \"saturated\"\nsrc = \"a\"\ndst = \"zz\"\n",
    );
    assert!(WifiNetwork::new(&bad_node, &StreamFactory::new(1, 0)).is_err());
    let bad_field = parse(
        "nodes = [{ name = \"a\" }, { name = \"b\" }]\n[[traffic]]\nname = \"t\"\nkind = \"saturated\"\nsrc = \"a\"\ndst = \"b\"\nperiod = \"1 ms\"\n",
    );
    assert!(WifiNetwork::new(&bad_field, &StreamFactory::new(1, 0)).is_err());
    let bad_p = parse("nodes = [{ name = \"a\" }]\n[loss]\npost_mac = 1.5\n");
    assert!(WifiNetwork::new(&bad_p, &StreamFactory::new(1, 0)).is_err());
}

/// The bundled network-only scenarios parse (as the scenario loader does: the `[network]`
/// table minus `model`) and run with the invariants holding.
#[test]
fn bundled_scenarios_parse_and_run() {
    for file in ["wifi_saturation.toml", "wifi_disturbance_timing.toml"] {
        let path = format!("{}/scenarios/{file}", env!("CARGO_MANIFEST_DIR"));
        let text = std::fs::read_to_string(&path).unwrap();
        let mut top: toml::Table = toml::from_str(&text).unwrap();
        assert_eq!(top["simulation"]["kind"].as_str(), Some("network"));
        let mut net = top.remove("network").unwrap();
        let t = net.as_table_mut().unwrap();
        assert_eq!(t.remove("model").unwrap().as_str(), Some("wifi80211b"));
        let cfg: WifiConfig = net.try_into().unwrap_or_else(|e| panic!("{file}: {e}"));
        let run = checked(&cfg, 1, SimDuration::from_secs(1));
        assert!(
            run.packets()
                .iter()
                .any(|p| p.outcome == Some(Outcome::Delivered)),
            "{file}"
        );
    }
}

/// Every option together, on a topology with hidden nodes: the invariants hold and every
/// packet is accounted for.
#[test]
fn option_matrix_keeps_the_invariants() {
    for fidelity in ["standard", "truetime"] {
        for rts in ["", "rts_threshold_bytes = 500\n"] {
            for rx in ["energy_only", "rx_error"] {
                for pl in ["", "[path_loss]\n"] {
                    let text = format!(
                        r#"
                        fidelity = "{fidelity}"
                        nodes = [{{ name = "ap", position_m = [0.0, 0.0, 0.0] }},
                                 {{ name = "a", position_m = [-40.0, 0.0, 0.0] }},
                                 {{ name = "b", position_m = [40.0, 0.0, 0.0] }},
                                 {{ name = "c", position_m = [0.0, 30.0, 0.0] }}]
                        [phy]
                        collision_rx = "{rx}"
                        [mac]
                        queue_length = 5
                        {rts}
                        [loss]
                        per_attempt = 0.05
                        post_mac = 0.05
                        {pl}
                        [[traffic]]
                        name = "sat"
                        kind = "saturated"
                        src = "a"
                        dst = "ap"
                        bytes = 1000
                        [[traffic]]
                        name = "bcast"
                        kind = "periodic"
                        src = "ap"
                        dst = "broadcast"
                        bytes = 100
                        period = "3 ms"
                        [[traffic]]
                        name = "poisson"
                        kind = "poisson"
                        src = "b"
                        dst = "ap"
                        bytes = 700
                        rate_per_s = 400.0
                        queue = "keep_newest"
                        [[traffic]]
                        name = "onoff"
                        kind = "on_off"
                        src = "c"
                        dst = "b"
                        bytes = 200
                        period = "1 ms"
                        on = "20 ms"
                        off = "30 ms"
                        [[traffic]]
                        name = "dist"
                        kind = "disturbance"
                        src = "c"
                        dst = "ap"
                        bytes = 1500
                        period = "5 ms"
                        d = 0.3
                        count = 3
                        "#
                    );
                    let cfg = parse(&text);
                    let dur = SimDuration::from_secs(1);
                    let net = checked(&cfg, 17, dur);
                    let s = kairos::output::network::summary_json(
                        net.statistics(SimTime::ZERO + dur).as_ref(),
                    );
                    assert_eq!(
                        s["conservation"]["holds"], true,
                        "{fidelity} {rts} {rx} {pl}"
                    );
                    assert!(s["total"]["throughput_bit_per_s"].as_f64().unwrap() > 0.0);
                    if !rts.is_empty() && fidelity == "standard" {
                        assert!(net.frame_log().iter().any(|f| f.kind == FrameKind::Rts));
                    }
                }
            }
        }
    }
}
