//! `network.mac.immediate_access` (`docs/wifi.md`, "Immediate access"): on a hand-built
//! timeline (a lone station, a frame every 10 ms on an idle medium) the first bit goes on air
//! at the arrival (`true`) or DIFS = 50 us after it (`false`, ns-3's reading); on the low-load
//! control case the mean delays differ by about one DIFS per access.

use std::path::Path;

fn run(text: &str, sets: &[&str]) -> std::collections::BTreeMap<String, Vec<u8>> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/mac_access_test.toml");
    crate::scenarios::run_text(&path, text.to_string(), sets).1
}

/// (t_enqueue, t_first_attempt, ifs_us) of every delivered packet, from packets.csv.
fn timeline(files: &std::collections::BTreeMap<String, Vec<u8>>) -> Vec<(f64, f64, f64)> {
    let csv = String::from_utf8(files["packets.csv"].clone()).unwrap();
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let c = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let (e, f, i, o) = (
        c("t_enqueue_s"),
        c("t_first_attempt_s"),
        c("ifs_us"),
        c("outcome"),
    );
    lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|r| r[o] == "delivered")
        .map(|r| {
            (
                r[e].parse().unwrap(),
                r[f].parse().unwrap(),
                r[i].parse().unwrap(),
            )
        })
        .collect()
}

const LONE: &str = r#"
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
fn a_frame_on_an_idle_medium_waits_difs_from_its_arrival_only_without_immediate_access() {
    let difs = 50e-6; // SIFS 10 us + 2 slots of 20 us (802.11b long slot, 10.3.2.3.7)
    for (immediate, wait) in [(true, 0.0), (false, difs)] {
        let t = timeline(&run(
            LONE,
            &[&format!("network.mac.immediate_access={immediate}")],
        ));
        assert_eq!(t.len(), 100);
        // The first frame, at t = 0, finds a medium idle only since 0: DIFS either way.
        assert!((t[0].1 - difs).abs() < 1e-12);
        for &(enq, first, ifs_us) in &t[1..] {
            assert!(
                (first - enq - wait).abs() < 1e-12,
                "immediate_access = {immediate}: enqueued {enq}, first bit {first}"
            );
            assert!((ifs_us - wait * 1e6).abs() < 1e-9, "ifs bucket {ifs_us}");
        }
    }
}

#[test]
fn on_the_low_load_control_case_each_access_costs_about_one_difs_more() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/wifi_disturbance_timing.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let mean = |immediate: bool, bytes: &str| {
        let files = crate::scenarios::run_text(
            &path,
            text.clone(),
            &[&format!("network.mac.immediate_access={immediate}")],
        )
        .1;
        let csv = String::from_utf8(files["packets.csv"].clone()).unwrap();
        let mut lines = csv.lines();
        let head: Vec<&str> = lines.next().unwrap().split(',').collect();
        let c = |n: &str| head.iter().position(|h| *h == n).unwrap();
        let d: Vec<f64> = lines
            .map(|l| l.split(',').collect::<Vec<_>>())
            .filter(|r| r[c("outcome")] == "delivered" && r[c("bytes")] == bytes)
            .map(|r| r[c("delay_us")].parse::<f64>().unwrap())
            .collect();
        d.iter().sum::<f64>() / d.len() as f64
    };
    // The 64-byte sensor and actuation frames mostly find the medium idle: about 50 us
    // (one DIFS) more per access, a little less where a frame found the medium busy anyway.
    let (a, b) = (mean(true, "64"), mean(false, "64"));
    assert!((40.0..=55.0).contains(&(b - a)), "{a} -> {b}");
}
