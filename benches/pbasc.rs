//! Whole runs of the paper's experiment: on the ideal link (issue "PBASC" benchmark) and the
//! four 802.11b scenarios end to end (parse, simulate, write outputs, no plots), and the same
//! runs without output files (`simulate_only`: what a sweep replication costs; the error
//! statistics and `summary.json` are still computed on the 1 ms log grid).
//! Run: `cargo bench --bench pbasc`.

use criterion::{Criterion, criterion_group, criterion_main};
use kairos::experiment::{self, RunOptions};
use kairos::scenario;
use std::path::Path;

fn run_once(path: &Path, dir: Option<&Path>) {
    let l = scenario::load(path, &[]).expect("bundled scenario loads");
    let r = experiment::run(
        &l,
        &RunOptions {
            outputs: dir.is_some(),
            ..Default::default()
        },
    )
    .expect("bundled scenario runs");
    if let Some(dir) = dir {
        for (name, bytes) in &r.files {
            std::fs::write(dir.join(name), bytes).expect("write");
        }
    }
    std::hint::black_box(r.summary);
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
}

criterion_group!(benches, bench);
criterion_main!(benches);
