//! Hostile network input: every reproducer ends in exit 2 at its key, within the time and memory
//! limits of `guard.rs`, for `kairos check` and for `kairos run`; the soft limits (traffic rates,
//! packets per run) are lifted by `allow_large`, the hard ones (positions, PHY/MAC timing,
//! station count) are not; an all-hear-all channel needs O(n) memory.

use crate::guard::{expect_input_error, kairos_bounded};
use kairos::net::wifi::{WifiConfig, WifiNetwork};
use kairos::net::{Destination, NetEvent, Network};
use kairos::rng::StreamFactory;
use kairos::time::{SimDuration, SimTime};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A network-only scenario: nodes `ap` and `sta` (the `sta` entry ends with `sta_extra`), one
/// saturated source `sta -> ap`, then `extra` appended (more `[[network.traffic]]` entries).
fn network_scenario(network_extra: &str, sta_extra: &str, extra: &str) -> String {
    format!(
        r#"[simulation]
kind = "network"
duration = "100 ms"
seed = 1

[network]
model = "wifi80211b"
{network_extra}

[[network.nodes]]
name = "ap"
[[network.nodes]]
name = "sta"
{sta_extra}

[[network.traffic]]
name = "load"
kind = "saturated"
src = "sta"
dst = "ap"
{extra}
"#
    )
}

/// `network_scenario` with a second source `ap -> sta` whose kind-specific keys are `keys`.
fn with_source(kind: &str, keys: &str) -> String {
    network_scenario(
        "",
        "",
        &format!(
            "[[network.traffic]]\nname = \"extra\"\nkind = \"{kind}\"\nsrc = \"ap\"\ndst = \"sta\"\n{keys}\n"
        ),
    )
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// `kairos check FILE` and `kairos run FILE --out DIR --no-plots -q` both exit 2 naming every
/// needle, and `run` leaves no output directory.
fn refused_by_check_and_run(text: &str, needles: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "s.toml", text);
    expect_input_error(dir.path(), &["check", "s.toml"], needles);
    expect_input_error(
        dir.path(),
        &["run", "s.toml", "--out", "out", "--no-plots", "-q"],
        needles,
    );
    assert!(!dir.path().join("out").exists(), "run left an output");
}

/// The PBASC delay experiment with its disturbance node moved to `position`.
fn pbasc_with_disturbance_at(position: &str) -> String {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("scenarios/pbasc_delay.toml")).unwrap();
    let robot = root.join("scenarios/robots/pbasc_arm.urdf");
    let old = "position_m = [1.5, 2.0, 0.0]";
    assert!(text.contains(old));
    text.replace(old, &format!("position_m = {position}"))
        .replace(
            "urdf = \"robots/pbasc_arm.urdf\"",
            &format!("urdf = {:?}", robot.display().to_string()),
        )
        .replace("duration = \"20 s\"", "duration = \"200 ms\"")
}

#[test]
fn huge_position_in_a_network_scenario_is_refused_at_its_key() {
    refused_by_check_and_run(
        &network_scenario("", "position_m = [6e18, 0.0, 0.0]", ""),
        &["network.nodes.1.position_m", "1e9"],
    );
}

#[test]
fn huge_position_in_a_pbasc_scenario_is_refused_at_its_key() {
    refused_by_check_and_run(
        &pbasc_with_disturbance_at("[6e18, 0.0, 0.0]"),
        &["network.nodes.2.position_m", "1e9"],
    );
}

#[test]
fn positions_at_the_bound_are_accepted() {
    // 1e9 m is allowed as a coordinate: without propagation (the distance then only decides
    // who hears whom), and with it for nodes near each other.
    for (network, ap, sta) in [
        (
            "phy = { propagation = false }",
            "",
            "position_m = [-1e9, 1e9, 1e9]",
        ),
        (
            "",
            "position_m = [-1e9, 1e9, 1e9]",
            "position_m = [-1e9, 1e9, 999999990.0]",
        ),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let s = network_scenario(network, sta, "").replacen(
            "name = \"ap\"",
            &format!("name = \"ap\"\n{ap}"),
            1,
        );
        write(dir.path(), "s.toml", &s);
        kairos_bounded(dir.path())
            .args(["run", "s.toml", "--out", "out", "--no-plots", "-q"])
            .assert()
            .success();
    }
}

#[test]
fn nodes_farther_apart_than_the_shortest_frame_are_refused_at_the_position() {
    // 2e9 m apart, 6.67 s of propagation: a frame's last signal start would come after its
    // first end, which the model's walk of the arrivals cannot order (a node 1 000 km away
    // made its clock run backwards and panic).
    refused_by_check_and_run(
        &network_scenario("", "position_m = [-1e9, 1e9, 1e9]", "").replacen(
            "name = \"ap\"",
            "name = \"ap\"\nposition_m = [1e9, -1e9, -1e9]",
            1,
        ),
        &[
            "network.nodes.1.position_m",
            "shortest frame's airtime (192 us)",
            "56360 m",
        ],
    );
}

#[test]
fn absurd_sifs_is_refused_at_its_key() {
    refused_by_check_and_run(
        &network_scenario("phy = { sifs = \"3000000 h\" }", "", ""),
        &["network.phy.sifs", "1 s"],
    );
}

#[test]
fn every_phy_and_mac_timing_is_bounded_at_its_key() {
    for (table, key) in [
        ("phy = { slot = \"1000000 h\" }", "network.phy.slot"),
        (
            "phy = { preamble_detection = \"5000000 h\" }",
            "network.phy.preamble_detection",
        ),
        (
            "phy = { cca_busy_delay = \"5000000 h\" }",
            "network.phy.cca_busy_delay",
        ),
        (
            "mac = { ack_timeout = \"5000000 h\" }",
            "network.mac.ack_timeout",
        ),
        (
            "fidelity = \"truetime\"\ntruetime = { ack_timeout = \"5000000 h\" }",
            "network.truetime.ack_timeout",
        ),
    ] {
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), "s.toml", &network_scenario(table, "", ""));
        expect_input_error(dir.path(), &["check", "s.toml"], &[key]);
    }
}

#[test]
fn periodic_source_at_one_nanosecond_is_refused_with_estimate_and_limit() {
    refused_by_check_and_run(
        &with_source("periodic", "period = \"1 ns\""),
        &[
            "network.traffic.1.period",
            "1000000000 packets/s",
            "100000 packets/s",
            "--allow-large",
        ],
    );
}

#[test]
fn poisson_source_at_1e12_per_second_is_refused_with_estimate_and_limit() {
    refused_by_check_and_run(
        &with_source("poisson", "rate_per_s = 1e12"),
        &[
            "network.traffic.1.rate_per_s",
            "1000000000000 packets/s",
            "100000 packets/s",
        ],
    );
}

#[test]
fn huge_count_is_refused_with_estimate_and_limit() {
    refused_by_check_and_run(
        &with_source("periodic", "period = \"1 s\"\ncount = 4294967295"),
        &[
            "network.traffic.1.count",
            "4294967295 packets/s",
            "100000 packets/s",
        ],
    );
}

#[test]
fn packets_per_run_are_bounded_with_estimate_and_limit() {
    // 50 000 packets/s is within the per-source rate, but over 100 s it is 5 000 001 packets.
    let text = with_source("periodic", "period = \"20 us\"")
        .replace("duration = \"100 ms\"", "duration = \"100 s\"");
    refused_by_check_and_run(
        &text,
        &[
            "network.traffic.1.period",
            "5000001 packets",
            "2000000 packets",
        ],
    );
}

/// Checks `text` in process with `allow_large` set as given.
fn check_in_process(text: &str, allow_large: bool) -> Result<(), String> {
    let dir = tempfile::tempdir().unwrap();
    let path = write(dir.path(), "s.toml", text);
    let mut l =
        kairos::scenario::load_str(&path, text.to_string(), &[]).map_err(|e| e.to_string())?;
    l.allow_large = allow_large;
    kairos::experiment::prepare(&l)
        .map(|_| ())
        .map_err(|e| e.to_string())
}

#[test]
fn allow_large_lifts_the_rate_limits_but_not_the_hard_limits() {
    for soft in [
        with_source("periodic", "period = \"1 ns\""),
        with_source("poisson", "rate_per_s = 1e12"),
        with_source("periodic", "period = \"1 s\"\ncount = 4294967295"),
    ] {
        let e = check_in_process(&soft, false).unwrap_err();
        assert!(e.contains("--allow-large"), "{e}");
        check_in_process(&soft, true).unwrap();
    }
    let pbasc = pbasc_with_disturbance_at("[1.5, 2.0, 0.0]")
        .replace("period = \"50 ms\"\nd = 0.1", "period = \"1 ns\"\nd = 0.1");
    assert!(
        check_in_process(&pbasc, false)
            .unwrap_err()
            .contains("network.traffic.0.period")
    );
    check_in_process(&pbasc, true).unwrap();
    for (hard, key) in [
        (
            network_scenario("", "position_m = [6e18, 0.0, 0.0]", ""),
            "network.nodes.1.position_m",
        ),
        (
            network_scenario("phy = { sifs = \"3000000 h\" }", "", ""),
            "network.phy.sifs",
        ),
        (many_nodes(10_001, ""), "network.nodes"),
    ] {
        let e = check_in_process(&hard, true).unwrap_err();
        assert!(e.contains(key), "{e}");
    }
}

#[test]
fn bundled_network_scenarios_are_well_inside_the_limits() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for (name, sets) in [
        ("wifi_saturation", vec![]),
        ("pbasc_delay", vec![]),
        ("multi_loop", vec![]),
        ("multi_loop", vec!["loops.count=50".to_string()]),
        ("wifi_disturbance_timing", vec![]),
        ("sweep_disturbance", vec![]),
    ] {
        let path = root.join("scenarios").join(format!("{name}.toml"));
        let text = std::fs::read_to_string(&path).unwrap();
        let l = kairos::scenario::load_str(&path, text, &sets).unwrap();
        kairos::experiment::prepare(&l).unwrap_or_else(|e| panic!("{name}: {e}"));
        // Ten times the duration still passes: the limits are not close.
        let long = kairos::scenario::load_str(
            &path,
            std::fs::read_to_string(&path).unwrap(),
            &[
                sets.clone(),
                vec!["simulation.duration=\"200 s\"".to_string()],
            ]
            .concat(),
        )
        .unwrap();
        kairos::experiment::prepare(&long).unwrap_or_else(|e| panic!("{name} x10: {e}"));
    }
}

#[test]
fn on_off_and_poisson_sources_with_extreme_times_do_not_overflow() {
    // The first firing is at t = 0 or 1 ns, the next one lies beyond 2^64 ns: it is never
    // fired, and the run ends normally.
    for keys in [
        "period = \"5000000 h\"\non = \"1 s\"\noff = \"4000000 h\"",
        "period = \"1 s\"\non = \"5000000 h\"\noff = \"1 s\"",
    ] {
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), "s.toml", &with_source("on_off", keys));
        kairos_bounded(dir.path())
            .args(["run", "s.toml", "--out", "out", "--no-plots", "-q"])
            .assert()
            .success();
    }
    for keys in [
        "rate_per_s = 1e-300\nstart = \"1 ns\"",
        "rate_per_s = 0.001\nstart = \"5124095 h\"",
    ] {
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), "s.toml", &with_source("poisson", keys));
        kairos_bounded(dir.path())
            .args(["run", "s.toml", "--out", "out", "--no-plots", "-q"])
            .assert()
            .success();
    }
}

#[test]
fn on_off_cycle_that_overflows_is_refused_at_its_key() {
    refused_by_check_and_run(
        &with_source(
            "on_off",
            "period = \"1 s\"\non = \"5000000 h\"\noff = \"5000000 h\"",
        ),
        &["network.traffic.1.off"],
    );
}

/// `n` nodes `n0 .. n{n-1}` at the default positions, `n1 -> n0` saturated, `extra` appended
/// to `[network]`.
fn many_nodes(n: usize, network_extra: &str) -> String {
    let mut s = String::from(
        "[simulation]\nkind = \"network\"\nduration = \"5 ms\"\nseed = 1\n\n[network]\nmodel = \"wifi80211b\"\n",
    );
    s.push_str(network_extra);
    s.push('\n');
    for i in 0..n {
        writeln!(s, "[[network.nodes]]\nname = \"n{i}\"").unwrap();
    }
    s.push_str(
        "[[network.traffic]]\nname = \"load\"\nkind = \"saturated\"\nsrc = \"n1\"\ndst = \"n0\"\n",
    );
    s
}

#[test]
fn twenty_thousand_stations_are_refused_at_the_station_limit() {
    refused_by_check_and_run(
        &many_nodes(20_000, ""),
        &["network.nodes", "20000 nodes", "10000"],
    );
}

#[test]
fn five_thousand_all_hear_all_stations_check_and_run_in_bounded_memory() {
    for extra in ["", "phy = { propagation = false }"] {
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), "s.toml", &many_nodes(5_000, extra));
        kairos_bounded(dir.path())
            .args(["check", "s.toml"])
            .assert()
            .success();
        kairos_bounded(dir.path())
            .args(["run", "s.toml", "--out", "out", "--no-plots", "-q"])
            .assert()
            .success();
        let summary: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.path().join("out/summary.json")).unwrap())
                .unwrap();
        let delivered = summary["conservation"]["delivered"].as_u64();
        assert!(delivered.is_some_and(|d| d > 0), "{summary}");
    }
}

#[test]
fn ten_thousand_stations_with_path_loss_check_in_bounded_memory() {
    let dir = tempfile::tempdir().unwrap();
    write(
        dir.path(),
        "s.toml",
        &many_nodes(10_000, "path_loss = { exponent = 3.0 }"),
    );
    kairos_bounded(dir.path())
        .args(["check", "s.toml"])
        .assert()
        .success();
}

/// The speed of light, m/s.
const C: f64 = 299_792_458.0;

#[test]
fn a_broadcast_arrives_in_order_of_distance_at_end_plus_distance_over_c() {
    // A hand-placed line: the transmitter at 0, receivers at 300 m, 30 m, 3000 m, 600 m, 3 m,
    // and one at 30 m on the other side (same delay as the one at 30 m: node order breaks the
    // tie). Expected: deliveries sorted by (distance, node id), each at frame end + d / c
    // rounded to the nanosecond.
    let xs: [f64; 7] = [0.0, 300.0, 30.0, 3000.0, 600.0, 3.0, -30.0];
    let mut toml = String::from("nodes = [\n");
    for (i, x) in xs.iter().enumerate() {
        writeln!(
            toml,
            "  {{ name = \"n{i}\", position_m = [{x:?}, 0.0, 0.0] }},"
        )
        .unwrap();
    }
    toml.push_str(
        "]\n[[traffic]]\nname = \"b\"\nkind = \"periodic\"\nsrc = \"n0\"\ndst = \"broadcast\"\nperiod = \"1 s\"\nbytes = 100\n",
    );
    let cfg = WifiConfig::from_toml_str(&toml).unwrap();
    let mut net = WifiNetwork::new(&cfg, &StreamFactory::new(1, 0)).unwrap();
    let mut out = Vec::new();
    net.poll(SimTime::ZERO + SimDuration::from_millis(10), &mut out);
    let frames = net.logs().frames.unwrap();
    assert_eq!(frames.len(), 1);
    let end = frames[0].end;
    let got: Vec<(u32, SimTime)> = out
        .iter()
        .filter_map(|e| match *e {
            NetEvent::Delivered { dst, at, .. } => Some((dst, at)),
            _ => None,
        })
        .collect();
    let mut want: Vec<(u32, SimTime)> = (1..xs.len() as u32)
        .map(|j| {
            let ns = (xs[j as usize].abs() / C * 1e9).round() as u64;
            (j, end + SimDuration::from_nanos(ns))
        })
        .collect();
    want.sort_by_key(|&(j, at)| (at, j));
    assert_eq!(got, want);
    assert_eq!(net.packets()[0].dst, Destination::Broadcast);
    kairos::net::wifi::check::check_invariants(&net).unwrap();
}
