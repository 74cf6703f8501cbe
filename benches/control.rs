//! `kind = "control"` runs (`docs/control-loops.md`), simulate + summary without output files
//! (each scenario read and validated once, before the measurement):
//! - `dc_servo_100_loops_ideal_20s`: 100 loops of TrueTime's DC servo, G(s) = 1000/(s(s+1)),
//!   under A&W's PID (K = 0.96, Ti = 0.12 s, Td = 0.049 s, N = 10, b = 0.5) sampled at 100 Hz,
//!   square-wave references, an ideal link, 20 s (the issue's target: at most 100 ms);
//! - `pendulum_etc_20s`: the bundled `scenarios/pendulum_etc.toml` (two LQR loops, one
//!   event-triggered, on 802.11b) run for 20 s;
//! - `dc_servo_wifi_20s`: the bundled `scenarios/dc_servo_wifi.toml` (three servo loops with
//!   controller CPUs and a disturbance node on 802.11b) run for 20 s (the issue's target: at
//!   most 50 ms).
//!
//! Run: `cargo bench --bench control`. Figures go to docs/performance.md.

use criterion::{Criterion, criterion_group, criterion_main};
use kairos::experiment::{self, RunOptions};
use kairos::scenario;
use std::path::Path;

fn servo_loops(k: usize) -> String {
    let mut s = String::from(
        "[simulation]\nkind = \"control\"\nduration = \"20 s\"\nlog_period = \"10 ms\"\n",
    );
    for i in 0..k {
        s.push_str(&format!(
            r#"
[[loops]]
name = "servo{i}"
[loops.plant]
kind = "lti"
a = [[0.0, 1.0], [0.0, -1.0]]
b = [[0.0], [1000.0]]
c = [[1.0, 0.0]]
[loops.sampler]
kind = "periodic"
period = "10 ms"
[loops.controller]
kind = "pid"
k = 0.96
ti = "0.12 s"
td = "49 ms"
n = 10.0
b = 0.5
[[loops.reference]]
kind = "square"
amplitude = 1.0
period = "1 s"
[loops.cost]
q_y = [[1.0]]
"#
        ));
    }
    s
}

/// Simulates a scenario validated once before the measurement (`kairos run` and a sweep's
/// replications run from one `prepare` too) and builds its summary.
fn run(r: &experiment::Resolved) -> serde_json::Value {
    let r = experiment::run(
        r,
        &RunOptions {
            outputs: false,
            ..Default::default()
        },
    )
    .expect("runs");
    std::hint::black_box(r.summary)
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("control");
    g.sample_size(10);
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/dc_servo_100.toml");
    let servo = scenario::load_str(&path, servo_loops(100), &[]).expect("servo loops load");
    let servo = experiment::prepare(&servo).expect("valid");
    let s = run(&servo);
    eprintln!(
        "dc_servo 100 loops: {} kernel events, {} matrix exponentials in loop 0",
        s["kernel"]["events"], s["loops"][0]["matrix_exponentials"]
    );
    g.bench_function("dc_servo_100_loops_ideal_20s", |b| b.iter(|| run(&servo)));
    let pend = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/pendulum_etc.toml");
    let pend = scenario::load(&pend, &["simulation.duration=\"20 s\"".to_string()])
        .expect("pendulum_etc loads");
    let pend = experiment::prepare(&pend).expect("valid");
    g.bench_function("pendulum_etc_20s", |b| b.iter(|| run(&pend)));
    let wifi = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/dc_servo_wifi.toml");
    let wifi = scenario::load(&wifi, &["simulation.duration=\"20 s\"".to_string()])
        .expect("dc_servo_wifi loads");
    let wifi = experiment::prepare(&wifi).expect("valid");
    g.bench_function("dc_servo_wifi_20s", |b| b.iter(|| run(&wifi)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
