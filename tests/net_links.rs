//! Integration tests: link models (`kairos::net::link`) and pcap output (`kairos::net::pcap`).
//!
//! Statistical tests compare sample statistics with closed forms at 4.5 sigma: for a correct
//! model each such check fails with probability about 7e-6 (two-sided normal tail), and the
//! draws are seeded, so a pass is reproducible; a model error of a few sigma shows up.

use std::collections::BTreeMap;

use kairos::net::link::{LinkConfig, LinkNetwork};
use kairos::net::{Destination, NetEvent, Network, PacketId, SendRequest};
use kairos::rng::StreamFactory;
use kairos::time::{SimDuration, SimTime};
use rand::Rng;

/// Tolerance of every statistical check, in standard deviations.
const SIGMA: f64 = 4.5;

fn names() -> Vec<String> {
    vec!["plant".to_string(), "controller".to_string()]
}

fn net(toml_body: &str, seed: u64) -> LinkNetwork {
    let cfg: LinkConfig = toml::from_str(toml_body).expect("valid config");
    LinkNetwork::new(&cfg, &names(), &StreamFactory::new(seed, 0)).expect("valid network")
}

fn req(src: u32, dst: u32) -> SendRequest {
    SendRequest {
        src,
        dst: Destination::Node(dst),
        flow: src,
        bytes: 64,
    }
}

/// Sends `n` packets plant -> controller at t = 0 and returns each packet's delay in ns
/// (`None` if lost), in send order.
fn delays_at_zero(net: &mut LinkNetwork, n: usize) -> Vec<Option<u64>> {
    let ids: Vec<PacketId> = (0..n).map(|_| net.send(SimTime::ZERO, req(0, 1))).collect();
    let mut out = Vec::new();
    net.poll(SimTime::MAX, &mut out);
    let mut by_id = BTreeMap::new();
    for e in out {
        match e {
            NetEvent::Delivered { id, at, .. } => by_id.insert(id, Some(at.as_nanos())),
            NetEvent::Dropped { id, .. } => by_id.insert(id, None),
        };
    }
    assert_eq!(by_id.len(), n, "every packet has exactly one outcome");
    ids.iter().map(|id| by_id[id]).collect()
}

fn mean_var(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    let v = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
    (m, v)
}

/// Asserts `count` successes in `n` trials are within SIGMA binomial sigmas of `p`.
fn assert_binomial(count: u64, n: u64, p: f64, what: &str) {
    let expect = n as f64 * p;
    let sigma = (n as f64 * p * (1.0 - p)).sqrt();
    assert!(
        (count as f64 - expect).abs() <= SIGMA * sigma,
        "{what}: {count} of {n}, expected {expect:.1} +- {:.1}",
        SIGMA * sigma
    );
}

#[test]
fn ideal_delivers_at_the_send_instant() {
    let mut net = LinkNetwork::ideal(3);
    assert_eq!(net.poll_at(), None);
    let t = SimTime::from_nanos(7_000_123);
    let id = net.send(t, req(0, 2));
    assert_eq!(
        net.poll_at(),
        Some(t),
        "the caller must deliver in the same instant"
    );
    let mut out = Vec::new();
    net.poll(t, &mut out);
    assert_eq!(
        out,
        vec![NetEvent::Delivered {
            id,
            flow: 0,
            dst: 2,
            at: t
        }]
    );
    assert_eq!(net.poll_at(), None);
    // Broadcast: one copy per other node, same instant, increasing dst.
    let id = net.send(
        t,
        SendRequest {
            src: 1,
            dst: Destination::Broadcast,
            flow: 9,
            bytes: 10,
        },
    );
    out.clear();
    net.poll(t, &mut out);
    let dsts: Vec<_> = out
        .iter()
        .map(|e| match *e {
            NetEvent::Delivered { id: i, dst, at, .. } => {
                assert_eq!((i, at), (id, t));
                dst
            }
            other => panic!("unexpected {other:?}"),
        })
        .collect();
    assert_eq!(dsts, vec![0, 2]);
}

#[test]
fn constant_delay_is_exact() {
    let mut net = net(r#"delay = { kind = "constant", value = "5 ms" }"#, 1);
    let d = SimDuration::from_millis(5);
    let mut out = Vec::new();
    // Sends 1.3 ms apart (not a multiple of the delay) in both directions.
    for k in 0..1000u64 {
        let t = SimTime::from_nanos(k * 1_300_000);
        net.poll(t, &mut out);
        net.send(t, req((k % 2) as u32, 1 - (k % 2) as u32));
    }
    net.poll(SimTime::MAX, &mut out);
    assert_eq!(out.len(), 1000);
    for e in out {
        let NetEvent::Delivered { id, at, .. } = e else {
            panic!("no loss configured: {e:?}")
        };
        assert_eq!(at, SimTime::from_nanos(id * 1_300_000) + d);
    }
    let s = kairos::output::network::summary_json(net.statistics(SimTime::MAX).as_ref());
    assert_eq!(s["total"]["delay_max_s"], 0.005);
    assert_eq!(s["total"]["delay_mean_s"], 0.005);
}

#[test]
fn uniform_delay_bounds_mean_and_variance() {
    // Continuous-limit moments of U[a, b]: mean (a+b)/2, variance (b-a)^2/12. The sample
    // mean has sigma sqrt(var/N); the sample variance has sigma (b-a)^2 / sqrt(180 N)
    // (mu4 - sigma^4 = (b-a)^4 (1/80 - 1/144)). The integer grid changes the variance by
    // 1/12 ns^2, far below the tolerance.
    let (a, b) = (2_000_000.0, 22_000_000.0);
    let mut net = net(
        r#"delay = { kind = "uniform", min = "2 ms", max = "22 ms" }"#,
        2,
    );
    let n = 200_000;
    let xs: Vec<f64> = delays_at_zero(&mut net, n)
        .into_iter()
        .map(|d| d.expect("no loss") as f64)
        .collect();
    assert!(
        xs.iter().all(|&x| (a..=b).contains(&x)),
        "a delay out of [min, max]"
    );
    let (m, v) = mean_var(&xs);
    let var = (b - a) * (b - a) / 12.0;
    let nf = n as f64;
    assert!(
        (m - (a + b) / 2.0).abs() <= SIGMA * (var / nf).sqrt(),
        "mean {m}"
    );
    let sigma_v = (b - a).powi(2) / (180.0 * nf).sqrt();
    assert!((v - var).abs() <= SIGMA * sigma_v, "variance {v} vs {var}");
}

#[test]
fn uniform_delay_is_uniform_on_the_integer_grid_including_both_ends() {
    // U{100..=104} ns: each of the 5 values has probability 1/5.
    let mut net = net(
        r#"delay = { kind = "uniform", min = "100 ns", max = "104 ns" }"#,
        3,
    );
    let n = 50_000u64;
    let mut counts = BTreeMap::new();
    for d in delays_at_zero(&mut net, n as usize) {
        *counts.entry(d.unwrap()).or_insert(0u64) += 1;
    }
    assert_eq!(
        counts.keys().copied().collect::<Vec<_>>(),
        vec![100, 101, 102, 103, 104]
    );
    for (v, c) in counts {
        assert_binomial(c, n, 0.2, &format!("value {v} ns"));
    }
}

#[test]
fn exponential_delay_with_offset() {
    // offset + Exp(mean): mean offset + mean (sigma of the sample mean: mean / sqrt(N)),
    // never below the offset, P(X - offset > mean) = e^-1.
    let (offset, mean) = (1_000_000.0, 4_000_000.0);
    let mut net = net(
        r#"delay = { kind = "exponential", mean = "4 ms", offset = "1 ms" }"#,
        4,
    );
    let n = 100_000u64;
    let xs: Vec<f64> = delays_at_zero(&mut net, n as usize)
        .into_iter()
        .map(|d| d.unwrap() as f64)
        .collect();
    assert!(xs.iter().all(|&x| x >= offset));
    let (m, v) = mean_var(&xs);
    assert!(
        (m - offset - mean).abs() <= SIGMA * mean / (n as f64).sqrt(),
        "mean {m}"
    );
    // Variance of Exp is mean^2; sigma of the sample variance is mean^2 sqrt(8/N)
    // (mu4 = 9 mean^4).
    assert!(
        (v - mean * mean).abs() <= SIGMA * mean * mean * (8.0 / n as f64).sqrt(),
        "variance {v}"
    );
    let above = xs.iter().filter(|&&x| x - offset > mean).count() as u64;
    assert_binomial(above, n, (-1.0f64).exp(), "tail beyond the mean");
}

#[test]
fn empirical_delay_frequencies() {
    let mut net = net(
        r#"delay = { kind = "empirical", table = [["5 ms", 0.1], ["10 ms", 0.0], ["20 ms", 0.6], ["40 ms", 0.3]] }"#,
        5,
    );
    let n = 60_000u64;
    let mut counts = BTreeMap::new();
    for d in delays_at_zero(&mut net, n as usize) {
        *counts.entry(d.unwrap()).or_insert(0u64) += 1;
    }
    assert_eq!(
        counts.get(&10_000_000),
        None,
        "zero-probability delay drawn"
    );
    assert_eq!(counts.len(), 3);
    for (ms, p) in [(5u64, 0.1), (20, 0.6), (40, 0.3)] {
        assert_binomial(counts[&(ms * 1_000_000)], n, p, &format!("{ms} ms"));
    }
}

#[test]
fn bernoulli_loss_rate_matches_p() {
    let mut net = net("loss = 0.3", 6);
    let n = 100_000u64;
    let outcomes = delays_at_zero(&mut net, n as usize);
    let lost = outcomes.iter().filter(|d| d.is_none()).count() as u64;
    assert_binomial(lost, n, 0.3, "losses");
    // Delivered packets keep the (zero) delay.
    assert!(outcomes.iter().flatten().all(|&d| d == 0));
    let s = net.stats(0, 1).unwrap();
    assert_eq!((s.sent, s.lost, s.delivered), (n, lost, n - lost));
    let summary = kairos::output::network::summary_json(net.statistics(SimTime::MAX).as_ref());
    assert_eq!(summary["directions"][0]["from"], "plant");
    assert_eq!(summary["directions"][0]["lost"], lost);
    assert_eq!(
        summary["directions"][0]["loss_rate"],
        lost as f64 / n as f64
    );
    // p = 0 and p = 1 are exact.
    let mut all = net_with_loss(1.0);
    assert!(delays_at_zero(&mut all, 100).iter().all(|d| d.is_none()));
    let mut none = net_with_loss(0.0);
    assert!(delays_at_zero(&mut none, 100).iter().all(|d| d.is_some()));
}

fn net_with_loss(p: f64) -> LinkNetwork {
    net(&format!("loss = {p:?}"), 7)
}

/// Sends `n` rounds of (plant -> controller, controller -> plant) and returns, per round, the
/// pair (forward lost, backward lost).
fn loss_pairs(net: &mut LinkNetwork, n: usize) -> Vec<(bool, bool)> {
    let mut rounds = Vec::new();
    let mut out = Vec::new();
    for k in 0..n {
        let t = SimTime::from_nanos(k as u64 * 1000);
        let fwd = net.send(t, req(0, 1));
        let bwd = net.send(t, req(1, 0));
        out.clear();
        net.poll(t, &mut out);
        // A drop names the node that sent the packet (the driver hands it to that node).
        let lost = |id, from| {
            out.iter().any(
                |e| matches!(*e, NetEvent::Dropped { id: i, src, .. } if i == id && src == from),
            )
        };
        rounds.push((lost(fwd, 0), lost(bwd, 1)));
    }
    rounds
}

#[test]
fn directions_are_independent() {
    let body = |back: f64| {
        format!(
            "loss = {back:?}\n[[direction]]\nfrom = \"plant\"\nto = \"controller\"\nloss = 0.1\n"
        )
    };
    let n = 100_000usize;
    let rounds = loss_pairs(&mut net(&body(0.3), 8), n);
    let fwd = rounds.iter().filter(|r| r.0).count() as u64;
    let bwd = rounds.iter().filter(|r| r.1).count() as u64;
    let both = rounds.iter().filter(|r| r.0 && r.1).count() as u64;
    assert_binomial(fwd, n as u64, 0.1, "override direction");
    assert_binomial(bwd, n as u64, 0.3, "default direction");
    assert_binomial(both, n as u64, 0.1 * 0.3, "joint loss (independence)");
    // Stream separation: changing the backward loss leaves the forward draws unchanged.
    let rounds2 = loss_pairs(&mut net(&body(0.8), 8), n);
    assert!(rounds.iter().zip(&rounds2).all(|(a, b)| a.0 == b.0));
    assert!(rounds.iter().zip(&rounds2).any(|(a, b)| a.1 != b.1));
}

fn trace(seed: u64) -> Vec<NetEvent> {
    let mut net = net(
        r#"loss = 0.2
delay = { kind = "uniform", min = "0 ms", max = "20 ms" }"#,
        seed,
    );
    let mut out = Vec::new();
    for k in 0..2000u64 {
        let t = SimTime::from_nanos(k * 1_000_000);
        net.poll(t, &mut out);
        net.send(t, req((k % 2) as u32, 1 - (k % 2) as u32));
    }
    net.poll(SimTime::MAX, &mut out);
    out
}

#[test]
fn same_seed_same_sequence() {
    let a = trace(11);
    assert_eq!(a.len(), 2000);
    assert_eq!(a, trace(11));
    assert_ne!(a, trace(12));
}

#[test]
fn fifo_never_reorders() {
    let body = |fifo: bool| {
        format!("fifo = {fifo}\ndelay = {{ kind = \"uniform\", min = \"1 ms\", max = \"20 ms\" }}")
    };
    for fifo in [true, false] {
        let mut net = net(&body(fifo), 13);
        let mut out = Vec::new();
        let mut sent_at = BTreeMap::new();
        // One packet per ms each way: delays up to 20 ms make overtaking likely without FIFO.
        for k in 0..5000u64 {
            let t = SimTime::from_nanos(k * 1_000_000);
            net.poll(t, &mut out);
            sent_at.insert(net.send(t, req(0, 1)), t);
            sent_at.insert(net.send(t, req(1, 0)), t);
        }
        net.poll(SimTime::MAX, &mut out);
        let mut reordered = false;
        for dst in [0, 1] {
            let ids: Vec<_> = out
                .iter()
                .filter_map(|e| match *e {
                    NetEvent::Delivered { id, dst: d, at, .. } if d == dst => {
                        let delay = at - sent_at[&id];
                        assert!(delay >= SimDuration::from_millis(1));
                        if !fifo {
                            assert!(delay <= SimDuration::from_millis(20));
                        }
                        Some(id)
                    }
                    _ => None,
                })
                .collect();
            assert_eq!(ids.len(), 5000);
            reordered |= ids.windows(2).any(|w| w[0] > w[1]);
        }
        assert_eq!(reordered, !fifo, "fifo = {fifo}");
    }
}

#[test]
fn poll_contract_each_outcome_once_at_or_before_now() {
    let mut net = net(
        r#"loss = 0.25
delay = { kind = "exponential", mean = "3 ms", offset = "0.5 ms" }
[[direction]]
from = "controller"
to = "plant"
delay = { kind = "constant", value = "0 s" }"#,
        21,
    );
    let mut driver = StreamFactory::new(99, 0).stream("test.driver");
    let mut now = SimTime::ZERO;
    let mut outcomes: BTreeMap<PacketId, u32> = BTreeMap::new();
    let mut sent = Vec::new();
    let mut last_at = SimTime::ZERO;
    for _ in 0..20_000 {
        // Advance to a random instant, never past poll_at.
        let step = SimDuration::from_nanos(driver.random_range(0..=2_000_000));
        let mut next = now + step;
        if let Some(due) = net.poll_at() {
            assert!(due >= now, "poll_at {due} in the past of {now}");
            next = next.min(due);
        }
        now = next;
        let mut out = Vec::new();
        net.poll(now, &mut out);
        for e in &out {
            let (id, at) = match *e {
                NetEvent::Delivered { id, at, .. } | NetEvent::Dropped { id, at, .. } => (id, at),
            };
            assert!(at <= now, "outcome at {at} reported at {now}");
            assert!(at >= last_at, "outcomes out of time order");
            last_at = at;
            *outcomes.entry(id).or_insert(0) += 1;
        }
        if driver.random_bool(0.5) {
            let src = driver.random_range(0..2u32);
            sent.push(net.send(now, req(src, 1 - src)));
        }
    }
    let mut out = Vec::new();
    net.poll(SimTime::MAX, &mut out);
    for e in &out {
        let (NetEvent::Delivered { id, .. } | NetEvent::Dropped { id, .. }) = *e;
        *outcomes.entry(id).or_insert(0) += 1;
    }
    assert_eq!(net.poll_at(), None);
    assert_eq!(outcomes.len(), sent.len());
    assert!(
        outcomes.values().all(|&c| c == 1),
        "an outcome reported twice"
    );
    assert!(sent.windows(2).all(|w| w[0] < w[1]), "ids increase");
    let s = kairos::output::network::summary_json(net.statistics(now).as_ref());
    let total = &s["total"];
    assert_eq!(total["sent"], sent.len() as u64);
    assert_eq!(total["in_flight"], 0);
    assert_eq!(
        total["delivered"].as_u64().unwrap() + total["lost"].as_u64().unwrap(),
        sent.len() as u64
    );
}

/// pcap + radiotap output, checked by our reader and (if installed) by tshark.
mod pcap {
    use kairos::net::pcap::radiotap::{FLAG_FCS_AT_END, FLAG_SHORT_PREAMBLE};
    use kairos::net::pcap::{
        BROADCAST, BSSID, LLC_SNAP, PLCP_LONG_US, PLCP_SHORT_US, default_node_mac,
        node_of_default_mac, pcap_chunks, read_pcap, write_pcap,
    };
    use kairos::net::{FrameKind, FrameRecord, NodeId};
    use kairos::time::{SimDuration, SimTime};

    /// SIFS of 802.11b (IEEE 802.11-2016 clause 16, HR/DSSS PHY characteristics: aSIFSTime = 10 us).
    const SIFS_US: u64 = 10;

    /// HR/DSSS TXTIME in us (IEEE 802.11-2016 16.3.4): PLCP preamble + header (192 us long,
    /// 96 us short) + ceil(8 * LENGTH / rate).
    fn txtime_us(mpdu_bytes: u32, rate_kbps: u32, short: bool) -> u64 {
        let plcp = if short { PLCP_SHORT_US } else { PLCP_LONG_US };
        plcp + (8 * u64::from(mpdu_bytes) * 1000).div_ceil(u64::from(rate_kbps))
    }

    /// Builds frames back to back; `start` of each is `gap_us` after the previous end.
    struct Air {
        t: SimTime,
        frames: Vec<FrameRecord>,
    }

    impl Air {
        #[allow(clippy::too_many_arguments)]
        fn push(
            &mut self,
            gap_ns: u64,
            kind: FrameKind,
            tx: NodeId,
            rx: Option<NodeId>,
            rate_kbps: u32,
            short: bool,
            mpdu_bytes: u32,
            duration_us: u16,
            seq: u16,
            retry: bool,
        ) {
            let start = self.t + SimDuration::from_nanos(gap_ns);
            let end = start + SimDuration::from_micros(txtime_us(mpdu_bytes, rate_kbps, short));
            self.frames.push(FrameRecord {
                start,
                end,
                kind,
                tx,
                rx,
                rate_kbps,
                short_preamble: short,
                mpdu_bytes,
                duration_us,
                seq,
                retry,
                packet: (kind == FrameKind::Data).then_some(u64::from(seq)),
                received: true,
            });
            self.t = end;
        }
    }

    /// A DATA/ACK exchange, a lost data frame and its retry, a broadcast, an RTS/CTS/DATA/ACK
    /// exchange at 11 Mbit/s with short preamble, data at 5.5 and 2 Mbit/s; starts off the
    /// microsecond grid (…_123 ns) and crosses a second boundary.
    fn synthetic() -> Vec<FrameRecord> {
        use FrameKind::*;
        let mut a = Air {
            t: SimTime::from_nanos(999_000_123),
            frames: Vec::new(),
        };
        let sifs = SIFS_US * 1000;
        let ack_long = (SIFS_US + txtime_us(14, 1000, false)) as u16; // 314 us
        // DATA 0 -> 1 at 11 Mbit/s (24 + 8 LLC + 100 + 4 bytes), ACK at 1 Mbit/s.
        a.push(0, Data, 0, Some(1), 11000, false, 136, ack_long, 1, false);
        a.push(sifs, Ack, 1, Some(0), 1000, false, 14, 0, 0, false);
        // DATA seq 2 not received, then its retry after an ACK timeout and backoff.
        a.push(
            50_000,
            Data,
            0,
            Some(1),
            11000,
            false,
            136,
            ack_long,
            2,
            false,
        );
        a.frames.last_mut().unwrap().received = false;
        a.push(
            400_007,
            Data,
            0,
            Some(1),
            11000,
            false,
            136,
            ack_long,
            2,
            true,
        );
        a.push(sifs, Ack, 1, Some(0), 1000, false, 14, 0, 0, false);
        // Broadcast from node 2 at 2 Mbit/s, NAV 0.
        a.push(50_000, Data, 2, None, 2000, false, 60, 0, 4095, false);
        // RTS/CTS at 1 Mbit/s, DATA at 11 Mbit/s short preamble, ACK at 2 Mbit/s short.
        let ack_short = txtime_us(14, 2000, true);
        let data_short = txtime_us(1500, 11000, true);
        let cts_long = txtime_us(14, 1000, false);
        let nav_cts = (2 * SIFS_US + data_short + ack_short) as u16;
        let nav_rts = (SIFS_US + cts_long) as u16 + nav_cts + SIFS_US as u16;
        a.push(50_000, Rts, 1, Some(2), 1000, false, 20, nav_rts, 0, false);
        a.push(sifs, Cts, 2, Some(1), 1000, false, 14, nav_cts, 0, false);
        let nav_data = (SIFS_US + ack_short) as u16;
        a.push(
            sifs,
            Data,
            1,
            Some(2),
            11000,
            true,
            1500,
            nav_data,
            77,
            false,
        );
        a.push(sifs, Ack, 2, Some(1), 2000, true, 14, 0, 0, false);
        // 5.5 Mbit/s data with the smallest body that still holds the LLC/SNAP header.
        a.push(
            50_000,
            Data,
            2,
            Some(0),
            5500,
            false,
            36,
            ack_long,
            9,
            false,
        );
        a.frames
    }

    fn written(frames: &[FrameRecord]) -> Vec<u8> {
        let mut file = Vec::new();
        write_pcap(frames, &default_node_mac, &mut file).expect("valid frames");
        file
    }

    /// The chunked writer (`kairos run` streams `frames.pcap` with it) hands over exactly the
    /// bytes of the one-buffer writer, every record whole, for chunk sizes from one byte up.
    #[test]
    fn chunks_concatenate_to_the_whole_file() {
        let frames = synthetic();
        let whole = written(&frames);
        for chunk in [1, 100, 4096, 1 << 20] {
            let mut pieces: Vec<Vec<u8>> = Vec::new();
            pcap_chunks(&frames, &default_node_mac, chunk, &mut |b| {
                pieces.push(b.to_vec())
            })
            .expect("valid frames");
            assert_eq!(pieces.concat(), whole, "chunk {chunk}");
            // Every piece but the last reaches the chunk size and ends on a record boundary.
            let mut at = 0;
            for p in &pieces[..pieces.len() - 1] {
                assert!(p.len() >= chunk.min(whole.len()), "chunk {chunk}");
                at += p.len();
                let ok = at == 24 || read_pcap(&whole[..at]).is_ok();
                assert!(ok, "chunk {chunk}: piece ends inside a record at byte {at}");
            }
        }
    }

    #[test]
    fn round_trip_preserves_every_field() {
        let frames = synthetic();
        assert!(frames.last().unwrap().start.as_nanos() > 1_000_000_000);
        let file = written(&frames);
        // Global header: nanosecond magic, 2.4, snaplen 65535, linktype 127.
        assert_eq!(&file[..4], &[0x4d, 0x3c, 0xb2, 0xa1]);
        assert_eq!(&file[4..8], &[2, 0, 4, 0]);
        assert_eq!(&file[16..24], &[0xff, 0xff, 0, 0, 127, 0, 0, 0]);
        let recs = read_pcap(&file).expect("readable");
        assert_eq!(recs.len(), frames.len());
        let expected_len: usize = frames.iter().map(|f| 16 + 22 + f.mpdu_bytes as usize).sum();
        assert_eq!(file.len(), 24 + expected_len);
        for (i, (r, f)) in recs.iter().zip(&frames).enumerate() {
            assert_eq!(r.ts_ns, f.start.as_nanos(), "#{i} timestamp");
            assert_eq!(r.mac.kind, f.kind, "#{i}");
            assert_eq!(r.mac.retry, f.retry, "#{i}");
            assert_eq!(r.mac.duration_us, f.duration_us, "#{i}");
            assert_eq!(r.mpdu_bytes, f.mpdu_bytes, "#{i}");
            assert_eq!(r.orig_len, 22 + f.mpdu_bytes, "#{i}");
            assert_eq!(r.mac.ra, f.rx.map_or(BROADCAST, default_node_mac), "#{i}");
            assert_eq!(r.mac.ra == BROADCAST, f.rx.is_none());
            assert_eq!(node_of_default_mac(r.mac.ra), f.rx);
            match f.kind {
                FrameKind::Data => {
                    assert_eq!(r.mac.seq, f.seq, "#{i}");
                    assert_eq!(r.mac.ta.and_then(node_of_default_mac), Some(f.tx));
                    assert_eq!(r.mac.bssid, Some(BSSID));
                    assert_eq!(r.body.len() as u32, f.mpdu_bytes - 28);
                    assert_eq!(&r.body[..8], &LLC_SNAP);
                    assert!(r.body[8..].iter().all(|&b| b == 0));
                }
                FrameKind::Rts => {
                    assert_eq!(r.mac.ta.and_then(node_of_default_mac), Some(f.tx));
                    assert_eq!((r.mac.bssid, r.mac.seq), (None, 0));
                }
                FrameKind::Ack | FrameKind::Cts => {
                    assert_eq!((r.mac.ta, r.mac.bssid, r.mac.seq), (None, None, 0));
                    assert!(r.body.is_empty());
                }
            }
            let rt = &r.radiotap;
            assert_eq!(rt.rate_500kbps, Some((f.rate_kbps / 500) as u8));
            let plcp = if f.short_preamble { 96 } else { 192 };
            assert_eq!(rt.tsft_us, Some(f.start.as_nanos() / 1000 + plcp));
            let flags = rt.flags.unwrap();
            assert_ne!(flags & FLAG_FCS_AT_END, 0);
            assert_eq!(flags & FLAG_SHORT_PREAMBLE != 0, f.short_preamble);
            let ch = rt.channel.unwrap();
            assert_eq!((ch.freq_mhz, ch.flags), (2412, 0x00a0));
            assert_eq!(r.fcs_valid, Some(true), "#{i} FCS");
        }
        // Fixed control frame sizes (IEEE 802.11-2016 9.3.1): RTS 20, CTS and ACK 14 bytes.
        for (k, n) in [
            (FrameKind::Rts, 20),
            (FrameKind::Cts, 14),
            (FrameKind::Ack, 14),
        ] {
            assert!(
                recs.iter()
                    .filter(|r| r.mac.kind == k)
                    .all(|r| r.mpdu_bytes == n)
            );
        }
    }

    #[test]
    fn fcs_detects_a_flipped_bit() {
        let frames = synthetic();
        let mut file = written(&frames[..1]);
        // Flip one bit of the sequence control (inside the MAC header, covered by the FCS).
        let seq_off = 24 + 16 + 22 + 22;
        file[seq_off] ^= 0x10;
        let r = &read_pcap(&file).unwrap()[0];
        assert_eq!(r.fcs_valid, Some(false));
        assert_eq!(r.mac.seq, frames[0].seq ^ 1);
    }

    #[test]
    fn unrepresentable_frames_are_rejected_before_writing() {
        let good = synthetic();
        let mut bad_rate = good.clone();
        bad_rate[3].rate_kbps = 1234;
        let mut bad_ack = good.clone();
        bad_ack[1].mpdu_bytes = 20;
        let mut short_data = good.clone();
        short_data[0].mpdu_bytes = 27;
        for frames in [bad_rate, bad_ack, short_data] {
            let mut file = Vec::new();
            let err = write_pcap(&frames, &default_node_mac, &mut file).unwrap_err();
            assert_eq!(err.kind(), std::io::ErrorKind::InvalidInput);
            assert!(file.is_empty(), "partial output: {err}");
        }
        assert!(read_pcap(&[0u8; 24]).is_err());
        let file = written(&good);
        for cut in [3, 23, 30, file.len() - 1] {
            assert!(read_pcap(&file[..cut]).is_err(), "cut at {cut}");
        }
    }

    #[test]
    fn custom_address_mapping() {
        let frames = synthetic();
        let mac = |n: NodeId| [0x0a, 0xbb, 0xcc, 0xdd, 0xee, n as u8];
        let mut file = Vec::new();
        write_pcap(&frames, &mac, &mut file).unwrap();
        let recs = read_pcap(&file).unwrap();
        assert_eq!(recs[0].mac.ra, mac(1));
        assert_eq!(recs[0].mac.ta, Some(mac(0)));
    }

    fn tshark_present() -> bool {
        std::process::Command::new("tshark")
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    }

    /// Wireshark's dissectors as an independent reader: no malformed packet, FCS good, the
    /// fields we wrote, and Wireshark's own 802.11b airtime (wlan_radio) equal to our TXTIME.
    #[test]
    fn tshark_reads_the_file() {
        if !tshark_present() {
            if std::env::var_os("CI").is_some() {
                panic!("tshark is not on PATH but CI is set: CI must install tshark");
            }
            eprintln!("SKIP tshark_reads_the_file: tshark not on PATH");
            return;
        }
        let frames = synthetic();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("frames.pcap");
        std::fs::write(&path, written(&frames)).unwrap();
        if let Some(keep) = std::env::var_os("KAIROS_KEEP_PCAP") {
            std::fs::copy(&path, keep).unwrap();
        }
        let run = |args: &[&str]| {
            let out = std::process::Command::new("tshark")
                .arg("-r")
                .arg(&path)
                // wlan.check_checksum validates the FCS (Wireshark 4.x; wlan.check_fcs only
                // means "assume an FCS"); tsf_at_end FALSE: TSFT marks the MPDU start.
                .args(["-o", "wlan.check_checksum:TRUE"])
                .args(["-o", "wlan_radio.tsf_at_end:FALSE"])
                .args(args)
                .output()
                .expect("tshark runs");
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            String::from_utf8(out.stdout).unwrap()
        };
        let verbose = run(&["-V"]);
        assert!(!verbose.to_lowercase().contains("malformed"), "{verbose}");
        let fields = [
            "frame.number",
            "wlan.fc.type_subtype",
            "wlan.fcs.status",
            "wlan.fc.retry",
            "wlan.seq",
            "wlan.duration",
            "wlan.ra",
            "wlan.ta",
            "radiotap.datarate",
            "wlan_radio.start_tsf",
            "wlan_radio.end_tsf",
            "frame.time_epoch",
        ];
        let mut args = vec!["-T", "fields", "-E", "separator=;"];
        for f in &fields {
            args.extend(["-e", f]);
        }
        let table = run(&args);
        let rows: Vec<Vec<&str>> = table.lines().map(|l| l.split(';').collect()).collect();
        assert_eq!(rows.len(), frames.len(), "{table}");
        let mac_text = |m: [u8; 6]| {
            m.iter()
                .map(|b| format!("{b:02x}"))
                .collect::<Vec<_>>()
                .join(":")
        };
        for (i, (row, f)) in rows.iter().zip(&frames).enumerate() {
            let ctx = format!("frame {} row {row:?}", i + 1);
            assert_eq!(row[0], (i + 1).to_string(), "{ctx}");
            // Type/subtype as Wireshark numbers them: (type << 4) | subtype.
            let subtype = match f.kind {
                FrameKind::Data => "0x0020",
                FrameKind::Rts => "0x001b",
                FrameKind::Cts => "0x001c",
                FrameKind::Ack => "0x001d",
            };
            assert_eq!(row[1], subtype, "{ctx}");
            assert_eq!(row[2], "1", "{ctx}: FCS status 1 = good");
            assert_eq!(row[3] == "1" || row[3] == "True", f.retry, "{ctx}");
            if f.kind == FrameKind::Data {
                assert_eq!(row[4], f.seq.to_string(), "{ctx}");
            }
            assert_eq!(row[5], f.duration_us.to_string(), "{ctx}");
            assert_eq!(
                row[6],
                mac_text(f.rx.map_or(BROADCAST, default_node_mac)),
                "{ctx}"
            );
            if matches!(f.kind, FrameKind::Data | FrameKind::Rts) {
                assert_eq!(row[7], mac_text(default_node_mac(f.tx)), "{ctx}");
            }
            let rate_mbps: f64 = row[8].parse().unwrap();
            assert_eq!(rate_mbps * 1000.0, f64::from(f.rate_kbps), "{ctx}");
            // Wireshark computes the airtime itself from rate, preamble and length.
            let start_us = f.start.as_nanos() / 1000;
            assert_eq!(row[9], start_us.to_string(), "{ctx}: start_tsf");
            let end_us = start_us + (f.end - f.start).as_nanos() / 1000;
            assert_eq!(row[10], end_us.to_string(), "{ctx}: end_tsf");
            let ns = f.start.as_nanos();
            let epoch = format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000);
            assert_eq!(row[11], epoch, "{ctx}: timestamp");
        }
        // The FCS check is live: a flipped bit shows as bad (status 0).
        let mut corrupt = written(&frames[..1]);
        corrupt[24 + 16 + 22 + 22] ^= 0x10;
        std::fs::write(&path, corrupt).unwrap();
        assert_eq!(run(&["-T", "fields", "-e", "wlan.fcs.status"]).trim(), "0");
    }
}

#[test]
fn many_nodes_cost_memory_for_the_directions_used_only() {
    // 20 000 nodes: an n x n table of directions (two ChaCha streams each) would need 4e8
    // entries; directions are created when they first carry a packet, so this is instant and
    // small, and the numbers a direction draws do not depend on when it was created.
    let names: Vec<String> = (0..20_000).map(|i| format!("n{i}")).collect();
    let cfg: LinkConfig = toml::from_str(
        "delay = { kind = \"uniform\", min = \"1 ms\", max = \"3 ms\" }\nloss = 0.5",
    )
    .unwrap();
    let streams = StreamFactory::new(9, 0);
    let mut big = LinkNetwork::new(&cfg, &names, &streams).unwrap();
    let mut small = LinkNetwork::new(&cfg, &names[..2], &streams).unwrap();
    let got = |net: &mut LinkNetwork| {
        let mut out = Vec::new();
        for _ in 0..50 {
            net.send(SimTime::ZERO, req(0, 1));
        }
        net.poll(SimTime::MAX, &mut out);
        out
    };
    assert_eq!(
        got(&mut big),
        got(&mut small),
        "the same streams for n0 -> n1"
    );
    assert_eq!(big.stats(5, 6).unwrap().sent, 0);
    assert_eq!(big.stats(0, 1).unwrap().sent, 50);
}
