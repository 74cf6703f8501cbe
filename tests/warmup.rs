//! `[analysis] warmup` (`docs/outputs.md`): statistics count from the warm-up instant on,
//! against hand counts on forced timelines, the additivity of the cost integral, and the
//! packet log (which keeps every row).

use std::path::Path;

fn run(
    text: &str,
) -> (
    serde_json::Value,
    std::collections::BTreeMap<String, Vec<u8>>,
) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/warmup_test.toml");
    crate::scenarios::run_text(&path, text.to_string(), &[])
}

/// One station sends a 100-byte frame to the access point every 10 ms from t = 0 for 1 s, on
/// an otherwise silent channel: 100 packets, each delivered within about 1 ms.
const PERIODIC: &str = r#"
[simulation]
kind = "network"
duration = "1 s"
[network]
model = "wifi80211b"
[[network.nodes]]
name = "ap"
position_m = [0.0, 0.0, 0.0]
[[network.nodes]]
name = "s"
position_m = [5.0, 0.0, 0.0]
[[network.traffic]]
name = "s"
kind = "periodic"
src = "s"
dst = "ap"
bytes = 100
period = "10 ms"
"#;

#[test]
fn network_statistics_count_the_packets_enqueued_in_the_window() {
    let (all, _) = run(PERIODIC);
    // At 0, 0.01, ..., 1.00 s: the end instant is inside the run.
    assert_eq!(all["conservation"]["enqueued"], 101);
    let (w, files) = run(&format!("{PERIODIC}[analysis]\nwarmup = \"0.5 s\"\n"));
    // Enqueued at 0.50, 0.51, ..., 1.00 s: 51 packets; 50 delivered with one attempt each,
    // the last still in the MAC at the end (its attempt, if it began at 1 s, is pending).
    assert_eq!(w["conservation"]["enqueued"], 51);
    assert_eq!(w["conservation"]["delivered"], 50);
    assert_eq!(w["conservation"]["still_queued"], 1);
    let a = w["total"]["attempts"].as_u64().unwrap();
    assert!(a == 50 || a == 51, "{a}");
    assert_eq!(w["total"]["failed_attempts"], 0);
    assert_eq!(w["warmup_s"], 0.5);
    // 50 x 100 bytes x 8 bit = 40 000 bit over the 0.5 s window.
    let thr = w["total"]["throughput_bit_per_s"].as_f64().unwrap();
    assert!((thr - 80_000.0).abs() < 1e-9, "{thr}");
    let s = &w["nodes"][1];
    assert_eq!(s["name"], "s");
    assert!((s["throughput_bit_per_s"].as_f64().unwrap() - 80_000.0).abs() < 1e-9);
    // In the window every frame finds the medium idle for long: one access delay for all
    // (the first frame of the run, at t = 0, waited DIFS and is outside).
    let d = &w["total"]["access_delay_us"];
    assert_eq!(d["count"], 50, "{d}");
    assert_eq!(d["p50"], d["max"], "{d}");
    assert_eq!(d["mean"], d["max"], "{d}");
    // The busy fraction of the window: half the frames in half the time.
    let (b_all, b_w) = (
        all["total"]["channel_busy_fraction"].as_f64().unwrap(),
        w["total"]["channel_busy_fraction"].as_f64().unwrap(),
    );
    assert!((b_all - b_w).abs() < 1e-3 * b_all, "{b_all} {b_w}");
    // packets.csv keeps every row.
    let csv = String::from_utf8(files["packets.csv"].clone()).unwrap();
    assert_eq!(csv.lines().count(), 102);
}

#[test]
fn saturated_statistics_in_the_window_equal_the_packet_log_counted_by_hand() {
    let text = r#"
[simulation]
kind = "network"
duration = "2 s"
[network]
model = "wifi80211b"
[[network.nodes]]
name = "ap"
position_m = [0.0, 0.0, 0.0]
[[network.stations]]
name = "sta"
count = 5
placement = { kind = "circle", radius_m = 3.0 }
[network.stations.traffic]
kind = "saturated"
dst = "ap"
bytes = 1000
[analysis]
warmup = "0.7 s"
"#;
    let (s, files) = run(text);
    let csv = String::from_utf8(files["packets.csv"].clone()).unwrap();
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| head.iter().position(|c| *c == n).unwrap();
    let (src, outcome, attempts, t_enq, bytes) = (
        col("src"),
        col("outcome"),
        col("attempts"),
        col("t_enqueue_s"),
        col("bytes"),
    );
    let (mut enq, mut del, mut att, mut fail, mut del_bytes) = (0u64, 0u64, 0u64, 0u64, 0u64);
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        if f[t_enq].parse::<f64>().unwrap() < 0.7 {
            continue;
        }
        let _ = f[src];
        enq += 1;
        let a: u64 = f[attempts].parse().unwrap();
        att += a;
        match f[outcome] {
            "delivered" => {
                del += 1;
                del_bytes += f[bytes].parse::<u64>().unwrap();
                fail += a - 1;
            }
            // Still in the MAC: its last attempt is pending.
            "pending" | "" => fail += a.saturating_sub(1),
            _ => fail += a,
        }
    }
    assert_eq!(s["conservation"]["enqueued"], enq);
    assert_eq!(s["conservation"]["delivered"], del);
    assert_eq!(s["total"]["attempts"], att);
    assert_eq!(s["total"]["failed_attempts"], fail);
    assert!(fail > 0, "five saturated stations collide");
    let thr = s["total"]["throughput_bit_per_s"].as_f64().unwrap();
    assert!((thr - 8.0 * del_bytes as f64 / 1.3).abs() < 1e-6 * thr);
}

/// A servo loop over a 1 ms link, sampled every 10 ms for `duration`, with `extra` appended.
fn servo(duration: &str, extra: &str) -> String {
    format!(
        r#"
[simulation]
kind = "control"
duration = "{duration}"
[network]
model = "delay"
delay = {{ kind = "constant", value = "1 ms" }}
[[loops]]
name = "l"
[loops.plant]
kind = "lti"
a = [[0.0, 1.0], [0.0, -1.0]]
b = [[0.0], [1000.0]]
c = [[1.0, 0.0]]
x0 = [1.0, 0.0]
[loops.sampler]
kind = "periodic"
period = "10 ms"
[loops.controller]
kind = "pid"
k = 0.96
ti = "0.12 s"
td = "49 ms"
[loops.cost]
q_y = [[1.0]]
r = [[0.001]]
{extra}"#
    )
}

#[test]
fn control_costs_count_from_the_warmup_and_add_up_to_the_whole_run() {
    let (full, _) = run(&servo("1 s", ""));
    let (head, _) = run(&servo("0.5 s", ""));
    let (win, _) = run(&servo("1 s", "[analysis]\nwarmup = \"0.5 s\"\n"));
    let j = |v: &serde_json::Value| v["loops"][0]["cost"]["integral"].as_f64().unwrap();
    // ∫_0^1 = ∫_0^0.5 + ∫_0.5^1: the run of 0.5 s is the first half of the run of 1 s.
    let want = j(&full) - j(&head);
    assert!(want > 0.0);
    assert!(
        (j(&win) - want).abs() <= 1e-9 * j(&full),
        "{} vs {want}",
        j(&win)
    );
    let mean = win["loops"][0]["cost"]["mean"].as_f64().unwrap();
    assert!((mean - j(&win) / 0.5).abs() <= 1e-12 * mean.abs());
    let ise = |v: &serde_json::Value| v["loops"][0]["outputs"][0]["ise"].as_f64().unwrap();
    assert!((ise(&win) - (ise(&full) - ise(&head))).abs() <= 1e-9 * ise(&full));
    // The link counts the samples sent at 0.50 ... 0.99 s and their controls.
    let dirs = win["network"]["directions"].as_array().unwrap();
    assert_eq!(dirs.len(), 2);
    for d in dirs {
        assert_eq!(d["sent"], 50, "{d}");
        assert_eq!(d["delivered"], 50, "{d}");
    }
    // The counters of the loop itself are the whole run's.
    assert_eq!(win["loops"][0]["samples_sent"], 100);
}

#[test]
fn a_warmup_at_or_after_the_end_exits_2_at_the_key() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("bad.toml"),
        servo("1 s", "[analysis]\nwarmup = \"1 s\"\n"),
    )
    .unwrap();
    crate::guard::expect_input_error(dir.path(), &["check", "bad.toml"], &["analysis.warmup"]);
}
