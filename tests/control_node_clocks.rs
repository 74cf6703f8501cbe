//! Node CPUs of `kind = "control"` with a local clock and the receive interrupt handler
//! `net_rx` (`docs/control-loops.md`, "Node CPUs"), against the exact sampled-data timeline of
//! `control_loops.rs` (the double integrator under state feedback, written event by event with
//! closed-form steps) and the clock formula of `docs/node-kernels.md`, "Local clocks".

use crate::control_loops::{close, column, csv, di_cost, di_scenario, di_step, di_timeline, run};

/// The double-integrator loop on an ideal link with the given node tables.
fn di_with_nodes(k: [f64; 2], nodes: &str) -> String {
    di_scenario("0 ms", k).replace(
        "[network]\nmodel = \"delay\"\ndelay = { kind = \"constant\", value = \"0 ms\" }\n",
        "",
    ) + nodes
}

/// `samples.csv`'s (t_sampled, t_applied) in integer ns.
fn sample_times(files: &std::collections::BTreeMap<String, Vec<u8>>) -> Vec<(u64, u64)> {
    let (h, rows) = csv(files, "samples.csv");
    assert_eq!(
        h,
        ["loop", "seq", "t_sampled_s", "t_received_s", "t_applied_s"]
    );
    let ns = |s: &str| -> u64 {
        let (a, b) = s.split_once('.').unwrap();
        a.parse::<u64>().unwrap() * 1_000_000_000 + b.parse::<u64>().unwrap()
    };
    rows.iter().map(|r| (ns(&r[2]), ns(&r[4]))).collect()
}

#[test]
fn net_rx_handlers_delay_the_loop_by_their_execution_times_exactly() {
    // As node_cpus_delay_the_loop_by_their_segments_exactly, with a 30 us receive handler on
    // each node: the sample reaches the controller's software 30 us after delivery, the
    // control the plant's 40 us after delivery. Read 1 ms after the grid instant, then
    // 0.5 ms + 30 us + 2 ms + 0.3 ms + 40 us = 2.87 ms to the control's application.
    let k = [10.0, 5.0];
    let text = di_with_nodes(
        k,
        r#"
[nodes."di.plant"]
net_rx = { constant = "40 us" }
sampler = { read = { constant = "1 ms" }, send = { constant = "0.5 ms" } }
[nodes."di.controller"]
net_rx = { constant = "30 us" }
controller = { compute = { constant = "2 ms" }, send = { constant = "0.3 ms" } }
"#,
    );
    let (summary, files) = run(&text);
    let (states, cost) = di_timeline(
        k,
        [1.0, 0.5],
        10_000_000,
        1_000_000,
        2_870_000,
        1_000_000_000,
        [1.0, 0.5],
        0.01,
    );
    let x1 = column(&files, "trace.csv", "di.x1");
    assert_eq!(x1.len(), states.len());
    for (i, s) in states.iter().enumerate() {
        assert!(close(x1[i], s[0], 1e-9, s[0].abs().max(1e-12)), "row {i}");
    }
    let j = summary["loops"][0]["cost"]["integral"].as_f64().unwrap();
    assert!(close(j, cost, 1e-9, 0.0), "cost {j} vs {cost}");
    for (i, (sampled, applied)) in sample_times(&files).iter().enumerate() {
        assert_eq!(
            *sampled,
            i as u64 * 10_000_000 + 1_000_000,
            "read of sample {i}"
        );
        assert_eq!(applied - sampled, 2_870_000, "sample {i}");
    }
    // Each handler ran once per packet: 100 samples in, 100 controls back.
    for node in ["di.plant", "di.controller"] {
        let (_, rows) = csv(&files, &format!("schedule_{node}.csv"));
        let runs = rows
            .iter()
            .filter(|r| r[3] == "net_rx" && r[5].starts_with("handler_") && r[5].ends_with("end"))
            .count();
        assert_eq!(runs, 100, "{node}: {:?}", &rows[..rows.len().min(12)]);
    }
    assert_eq!(summary["loops"][0]["controls_applied"], 100);
}

#[test]
fn a_drifting_plant_clock_moves_the_sampler_checks_to_its_local_grid() {
    // +100 ppm: check k is at the local instant k 10 ms, i.e. at the simulated nanosecond
    // t_k = ceil(k 1e7 1e9 / (1e9 + drift_ppb)) (docs/node-kernels.md, "Local clocks"), for
    // t_k < T = 1 s. Zero execution times: each control applies at its check instant, so the
    // loop is u_k = −K x(t_k) held over [t_k, t_(k+1)).
    let k = [10.0, 5.0];
    let text = di_with_nodes(
        k,
        r#"
[nodes."di.plant"]
clock = { offset_ns = 0, drift_ppb = 100000 }
"#,
    );
    let (summary, files) = run(&text);
    let drift: i128 = 100_000;
    let grid: Vec<u64> = (0..)
        .map(|k: i128| {
            let num = k * 10_000_000 * 1_000_000_000;
            let den = 1_000_000_000 + drift;
            (num / den + i128::from(num % den != 0)) as u64
        })
        .take_while(|t| *t < 1_000_000_000)
        .collect();
    assert_eq!(grid.len(), 101, "{:?}", &grid[95..]);
    let times = sample_times(&files);
    assert_eq!(times.len(), grid.len());
    for (i, ((sampled, applied), t)) in times.iter().zip(&grid).enumerate() {
        assert_eq!(sampled, t, "check {i}");
        assert_eq!(applied, sampled);
    }
    // The cost along that grid, interval by interval in closed form.
    let (mut x, mut cost) = ([1.0, 0.5], 0.0);
    for (i, t) in grid.iter().enumerate() {
        let next = grid.get(i + 1).copied().unwrap_or(1_000_000_000);
        let u = -(k[0] * x[0] + k[1] * x[1]);
        let s = (next - t) as f64 * 1e-9;
        cost += di_cost(x, u, s, [1.0, 0.5], 0.01);
        x = di_step(x, u, s);
    }
    let j = summary["loops"][0]["cost"]["integral"].as_f64().unwrap();
    assert!(close(j, cost, 1e-9, 0.0), "cost {j} vs {cost}");
    // A clock offset shifts nothing in simulated time: checks are at L(0) + k period.
    let shifted = text.replace("offset_ns = 0", "offset_ns = 123456789");
    let (_, f2) = run(&shifted);
    assert_eq!(sample_times(&f2), times);
}

#[test]
fn zero_handler_times_and_ideal_clocks_change_no_loop_figure() {
    let k = [10.0, 5.0];
    let nodes = r#"
[nodes."di.plant"]
sampler = { read = { constant = "1 ms" } }
[nodes."di.controller"]
controller = { compute = { constant = "2 ms" } }
"#;
    let (plain, pf) = run(&di_with_nodes(k, nodes));
    let with = nodes
        .replace(
            "[nodes.\"di.plant\"]\n",
            "[nodes.\"di.plant\"]\nnet_rx = { constant = \"0 s\" }\nclock = { drift_ppb = 0 }\n",
        )
        .replace(
            "[nodes.\"di.controller\"]\n",
            "[nodes.\"di.controller\"]\nnet_rx = { constant = \"0 s\" }\n",
        );
    let (rx, rf) = run(&di_with_nodes(k, &with));
    assert_eq!(plain["loops"], rx["loops"]);
    assert_eq!(pf["trace.csv"], rf["trace.csv"]);
    assert_eq!(pf["samples.csv"], rf["samples.csv"]);
}
