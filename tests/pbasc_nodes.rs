//! PBASC on node kernels (`[nodes.plant]`, `[nodes.controller]`): zero execution times and
//! ideal clocks change nothing, byte for byte; with execution times and a drifting clock the
//! sampling instants, response times and input-output latencies are the hand-computed ones.

use std::collections::BTreeMap;
use std::path::PathBuf;

fn scenario_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios")
        .join(format!("{name}.toml"))
}

/// Runs a bundled scenario with `extra` TOML appended; returns (summary, files by name).
fn run_with(name: &str, extra: &str) -> (serde_json::Value, BTreeMap<String, Vec<u8>>) {
    crate::scenarios::run_bundled_with(name, extra, &[])
}

/// Every table and knob present, every execution time zero, ideal clocks.
const ZERO_NODES: &str = r#"
[nodes.plant]
scheduler = { policy = "fixed_priority", preemptive = true }
context_switch = "0 s"
clock = { offset_ns = 0, drift_ppb = 0 }
sampler = { priority = 0, read = { constant = "0 s" }, send = { table = ["0 s"] } }
net_rx = { constant = "0 s" }
[nodes.controller]
scheduler = { policy = "edf", preemptive = false }
net_rx = { uniform = ["0 s", "0 s"] }
[nodes.controller.controller]
compute = { constant = "0 s" }
send = { constant = "0 s" }
"#;

/// Pretty-printed `summary.json` without its top-level `"nodes"` entry (not the last key).
fn without_nodes(text: &str) -> String {
    let lines: Vec<&str> = text.lines().collect();
    let start = lines
        .iter()
        .position(|l| *l == "  \"nodes\": {")
        .expect("a nodes entry");
    let end = start
        + lines[start..]
            .iter()
            .position(|l| *l == "  },")
            .expect("its end");
    let mut out: Vec<&str> = lines[..start].to_vec();
    out.extend(&lines[end + 1..]);
    out.join("\n") + "\n"
}

fn zero_nodes_reproduce(name: &str) {
    let (base_summary, base) = run_with(name, "");
    let (summary, files) = run_with(name, ZERO_NODES);
    assert!(base_summary.get("nodes").is_none(), "{name}: no nodes key");
    for (f, bytes) in &base {
        let other = files
            .get(f)
            .unwrap_or_else(|| panic!("{name}: {f} missing"));
        match f.as_str() {
            "summary.json" => {
                // The same bytes once the nodes section (absent without tables) is cut out of
                // the text (text, not parsed values: every float digit is compared).
                let text = std::str::from_utf8(other).unwrap();
                assert!(
                    without_nodes(text) == std::str::from_utf8(bytes).unwrap(),
                    "{name}: summary.json differs beyond `nodes`"
                );
            }
            "scenario.resolved.toml" => {
                // The scenario differs only by the [nodes] tables the second run was given.
                let mut t: toml::Table =
                    toml::from_str(std::str::from_utf8(other).unwrap()).unwrap();
                assert!(t.remove("nodes").is_some());
                let b: toml::Table = toml::from_str(std::str::from_utf8(bytes).unwrap()).unwrap();
                assert_eq!(t, b, "{name}: resolved scenario");
            }
            "manifest.json" => {
                let strip = |v: &[u8]| {
                    let mut m: serde_json::Value = serde_json::from_slice(v).unwrap();
                    let o = m.as_object_mut().unwrap();
                    o.remove("scenario_sha256");
                    let h = o["files_sha256"].as_object_mut().unwrap();
                    h.retain(|k, _| {
                        k != "summary.json"
                            && k != "scenario.resolved.toml"
                            && !k.starts_with("schedule_")
                    });
                    m
                };
                assert_eq!(strip(other), strip(bytes), "{name}: manifest");
            }
            _ => assert!(other == bytes, "{name}: {f} differs"),
        }
    }
    // The kernel run adds exactly one schedule trace per node.
    let extra: Vec<&String> = files.keys().filter(|f| !base.contains_key(*f)).collect();
    assert_eq!(extra, ["schedule_controller.csv", "schedule_plant.csv"]);
    let sent = base_summary["samples_sent"].as_u64().unwrap();
    let sampler = &summary["nodes"]["plant"]["tasks"]["sampler"];
    assert_eq!(sampler["jobs"], sent);
    assert_eq!(sampler["response_time_max_s"], 0.0);
    assert_eq!(sampler["io_latency_samples"], sent);
    let ctrl = &summary["nodes"]["controller"]["tasks"]["controller"];
    assert_eq!(
        ctrl["jobs"].as_u64().unwrap(),
        base_summary["samples_received"].as_u64().unwrap()
            - base_summary["samples_dropped_stale"].as_u64().unwrap()
    );
    assert_eq!(ctrl["io_latency_max_s"], 0.0);
}

#[test]
fn zero_execution_times_reproduce_pbasc_ideal_byte_for_byte() {
    zero_nodes_reproduce("pbasc_ideal");
}

#[test]
fn zero_execution_times_reproduce_pbasc_over_80211b_byte_for_byte() {
    zero_nodes_reproduce("pbasc_nominal");
}

/// `s.nnnnnnnnn` (exact, as written by `fmt_time_s`) to integer ns.
fn ns(s: &str) -> u64 {
    let (a, b) = s.split_once('.').unwrap();
    a.parse::<u64>().unwrap() * 1_000_000_000 + b.parse::<u64>().unwrap()
}

/// FSP at 10 ms on an ideal network; the plant's clock runs 100 ppm fast, its sampler reads
/// for 300 us and sends for 50 us; the controller's receive handler takes 20 us, its task
/// computes for 1 ms and sends for 10 us.
#[test]
fn a_drifting_plant_clock_and_execution_times_move_the_samples_as_computed() {
    let (s, files) = run_with(
        "fsp_ideal",
        r#"
[nodes.plant]
clock = { drift_ppb = 100000 }
sampler = { read = { constant = "300 us" }, send = { constant = "50 us" } }
[nodes.controller]
net_rx = { constant = "20 us" }
[nodes.controller.controller]
compute = { constant = "1 ms" }
send = { constant = "10 us" }
"#,
    );
    // Release k at the first ns at which the plant clock shows k * 10 ms (docs/node-kernels.md:
    // t = ceil(λ 1e9 / (1e9 + drift))), while inside the 20 s run; the sensor is read 300 us later.
    let end: u64 = 20_000_000_000;
    let expected: Vec<u64> = (0u64..)
        .map(|k| (k as u128 * 10_000_000 * 1_000_000_000).div_ceil(1_000_100_000) as u64)
        .take_while(|&t| t < end)
        .map(|t| t + 300_000)
        .collect();
    assert_eq!(expected.len(), 2001, "20 s / (10 ms / 1.0001)");
    let samples = std::str::from_utf8(&files["samples.csv"]).unwrap();
    let got: Vec<u64> = samples
        .lines()
        .skip(1)
        .map(|l| ns(l.split(',').nth(1).unwrap()))
        .collect();
    assert_eq!(got, expected);
    let sampler = &s["nodes"]["plant"]["tasks"]["sampler"];
    assert_eq!(sampler["jobs"], 2001);
    assert_eq!(sampler["response_time_max_s"], 350e-6);
    assert_eq!(sampler["start_latency_max_s"], 0.0);
    assert_eq!(sampler["io_latency_max_s"], 50e-6, "read end -> send end");
    assert_eq!(sampler["io_latency_mean_s"], 50e-6);
    let ctrl = &s["nodes"]["controller"]["tasks"]["controller"];
    assert_eq!(ctrl["jobs"], 2001);
    assert_eq!(ctrl["response_time_max_s"], 1.01e-3);
    assert_eq!(ctrl["response_time_mean_s"], 1.01e-3);
    assert_eq!(ctrl["io_latency_max_s"], 1.01e-3, "receipt -> send end");
    // The controller's trace: job k released 20 us after sample k left the plant (ideal
    // network: delivery at the send instant), its two segments end 1 ms and 10 us later.
    let sched = std::str::from_utf8(&files["schedule_controller.csv"]).unwrap();
    let rows: Vec<Vec<&str>> = sched
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let release: Vec<u64> = rows
        .iter()
        .filter(|r| r[3] == "controller" && r[5] == "release")
        .map(|r| r[0].parse().unwrap())
        .collect();
    let want: Vec<u64> = expected.iter().map(|t| t + 50_000 + 20_000).collect();
    assert_eq!(release, want);
    let first: Vec<String> = rows[..6].iter().map(|r| r.join(",")).collect();
    let t0 = 370_000u64;
    assert_eq!(
        first,
        [
            "350000,0.000350000,controller,net_rx,,handler_start".to_string(),
            format!("{t0},0.000370000,controller,net_rx,,handler_end"),
            format!("{t0},0.000370000,controller,controller,0,release"),
            format!("{t0},0.000370000,controller,controller,0,start"),
            format!(
                "{},0.001370000,controller,controller,0,segment_end",
                t0 + 1_000_000
            ),
            format!(
                "{},0.001380000,controller,controller,0,segment_end",
                t0 + 1_010_000
            ),
        ]
    );
}

/// The CLI draws one Gantt chart per node kernel next to its schedule trace.
#[test]
fn the_run_directory_has_a_schedule_plot_per_node() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    crate::scenarios::kairos()
        .args(["run", "--quiet", "--out"])
        .arg(&out)
        .arg(scenario_path("pbasc_nodes"))
        .assert()
        .success();
    for node in ["plant", "controller"] {
        assert!(out.join(format!("schedule_{node}.csv")).exists());
        let svg = std::fs::read_to_string(out.join(format!("schedule_{node}.svg"))).unwrap();
        assert!(svg.contains("<rect"), "{node}: no bars drawn");
        assert!(svg.contains(&format!("Schedule of node {node}")));
    }
}

/// The sampler's releases (`release` or `release_skipped` of task `sampler`, ns) and the
/// samples read (`t_s` and `interval_s` of `samples.csv`, ns) of a run.
fn releases_and_reads(files: &BTreeMap<String, Vec<u8>>) -> (Vec<u64>, Vec<(u64, u64)>) {
    let sched = std::str::from_utf8(&files["schedule_plant.csv"]).unwrap();
    let releases = sched
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|r| r[3] == "sampler" && (r[5] == "release" || r[5] == "release_skipped"))
        .map(|r| r[0].parse().unwrap())
        .collect();
    let samples = std::str::from_utf8(&files["samples.csv"]).unwrap();
    let reads = samples
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            // `interval_s` is a shortest round-trip float ("0.01"), `t_s` fixed 9 digits.
            let interval = (f[2].parse::<f64>().unwrap() * 1e9).round() as u64;
            (ns(f[1]), interval)
        })
        .collect();
    (releases, reads)
}

/// Γ_d plans its next instant at the read: release k + 1 is release k plus the interval the
/// last read before it chose, `T_i` after a read and `T_{i-1}` after a release skipped
/// (`skip_next`: a long send keeps the job running past the next instant) or a job aborted
/// before its read (`abort`: a deadline shorter than the preempting load) (`docs/node-kernels.md`,
/// "Plant, next sampling instant"). Ideal clock; every read ends before the instant it plans,
/// so no release is late.
#[test]
fn gamma_d_plans_the_next_release_at_the_read_and_after_a_lost_one_from_the_interval_in_force() {
    for (overrun, sampler, skipped) in [
        (
            "skip_next",
            r#"read = { uniform = ["200 us", "400 us"] }
send = { uniform = ["9 ms", "12 ms"] }"#,
            "releases_skipped",
        ),
        (
            "abort",
            r#"deadline = "600 us"
read = { uniform = ["200 us", "400 us"] }
send = { constant = "100 us" }"#,
            "jobs_aborted",
        ),
    ] {
        let extra = format!(
            r#"
[nodes.plant]
[nodes.plant.sampler]
priority = 1
overrun = "{overrun}"
{sampler}
[[nodes.plant.background]]
name = "load"
period = "7 ms"
offset = "3 ms"
priority = 0
segments = [ {{ exec = {{ uniform = ["200 us", "1500 us"] }} }} ]
"#
        );
        let (s, files) = run_with("pbasc_ideal", &extra);
        let sampler = &s["nodes"]["plant"]["tasks"]["sampler"];
        let lost = sampler[skipped].as_u64().unwrap();
        assert!(
            lost > 10,
            "{overrun}: {lost} releases lost, the test needs some"
        );
        let (releases, reads) = releases_and_reads(&files);
        // Every release is read or lost (a job may also be aborted after its read).
        let (read, released) = (reads.len() as u64, releases.len() as u64);
        assert!(read + lost >= released && read < released, "{overrun}");
        if overrun == "skip_next" {
            assert_eq!(read + lost, released);
        }
        assert_eq!(releases[0], 0);
        for k in 1..releases.len() {
            let (prev, next) = (releases[k - 1], releases[k]);
            let &(_, interval) = reads.iter().rev().find(|(t, _)| *t < next).unwrap();
            assert_eq!(next - prev, interval, "{overrun}: release {k} at {next} ns");
        }
        let end: u64 = 20_000_000_000;
        let &(_, last) = reads.last().unwrap();
        assert!(
            *releases.last().unwrap() + last >= end,
            "{overrun}: none missing at the end"
        );
    }
}
