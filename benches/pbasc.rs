//! Whole runs of the paper's experiment: on the ideal link (issue "PBASC" benchmark) and the
//! four 802.11b scenarios end to end (parse, simulate, write outputs, no plots), and the same
//! runs without output files (`simulate_only`: what a sweep replication costs; the error
//! statistics and `summary.json` are still computed on the 1 ms log grid).
//! Group `multi_loop`: `scenarios/multi_loop.toml` (node kernels on, a disturbance node) with
//! K = 1, 10, 50 loops on one 802.11b channel, 20 s, no output files; throughput is in kernel
//! events (events per simulated second are printed once per K).
//! Run: `cargo bench --bench pbasc` (one group: `cargo bench --bench pbasc -- multi_loop`).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use kairos::experiment::{self, RunOptions};
use kairos::scenario;
use std::path::Path;

fn run_once(path: &Path, dir: Option<&Path>) {
    run_set(path, dir, &[]);
}

fn run_set(path: &Path, dir: Option<&Path>, sets: &[String]) -> serde_json::Value {
    let l = scenario::load(path, sets).expect("bundled scenario loads");
    let r = experiment::run(
        &experiment::prepare(&l).expect("bundled scenario is valid"),
        &RunOptions {
            outputs: dir.is_some(),
            // As `kairos run`: the large files go straight into the directory.
            stream_dir: dir.map(Path::to_path_buf),
            ..Default::default()
        },
    )
    .expect("bundled scenario runs");
    if let Some(dir) = dir {
        for (name, bytes) in &r.files {
            std::fs::write(dir.join(name), bytes).expect("write");
        }
    }
    std::hint::black_box(r.summary)
}

const SCENARIOS: [&str; 7] = [
    "pbasc_ideal",
    "fsp_ideal",
    "pbasc_nominal",
    "fsp_nominal",
    "pbasc_delay",
    "pbasc_loss",
    "pbasc_nodes",
];

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("tempdir");
    for (group, out) in [
        ("scenario_end_to_end", Some(dir.path())),
        ("simulate_only", None),
    ] {
        let mut g = c.benchmark_group(group);
        g.sample_size(10);
        for name in SCENARIOS {
            let path = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("scenarios")
                .join(format!("{name}.toml"));
            if path.exists() {
                g.bench_function(name, |b| b.iter(|| run_once(&path, out)));
            }
        }
        g.finish();
    }
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/multi_loop.toml");
    let mut g = c.benchmark_group("multi_loop");
    g.sample_size(10);
    for k in [1u32, 10, 50] {
        let sets = vec![format!("loops.count={k}")];
        let s = run_set(&path, None, &sets);
        let events = s["kernel"]["events"].as_u64().unwrap_or(0);
        let mac_events = s["network"]["events_processed"].as_u64().unwrap_or(0);
        let sim_s = s["duration_s"].as_f64().unwrap_or(1.0);
        eprintln!(
            "multi_loop K = {k}: {events} kernel events ({:.0} per simulated second), \
             {mac_events} MAC events ({:.0} per simulated second), channel busy {:.3}",
            events as f64 / sim_s,
            mac_events as f64 / sim_s,
            s["network"]["total"]["channel_busy_fraction"]
                .as_f64()
                .unwrap_or(0.0)
        );
        g.throughput(Throughput::Elements(events));
        g.bench_function(format!("K{k}"), |b| b.iter(|| run_set(&path, None, &sets)));
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
