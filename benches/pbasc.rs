//! Whole runs of the paper's experiment: on the ideal link (issue "PBASC" benchmark) and the
//! four 802.11b scenarios end to end (parse, simulate, write outputs, no plots).
//! Run: `cargo bench --bench pbasc`.

use criterion::{Criterion, criterion_group, criterion_main};
use kairos::experiment::{self, RunOptions};
use kairos::scenario;
use std::path::Path;

fn run_once(path: &Path, dir: &Path) {
    let l = scenario::load(path, &[]).expect("bundled scenario loads");
    let r = experiment::run(
        &l,
        &RunOptions {
            outputs: true,
            ..Default::default()
        },
    )
    .expect("bundled scenario runs");
    for (name, bytes) in &r.files {
        std::fs::write(dir.join(name), bytes).expect("write");
    }
}

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut g = c.benchmark_group("scenario_end_to_end");
    g.sample_size(10);
    for name in [
        "pbasc_ideal",
        "fsp_ideal",
        "pbasc_nominal",
        "fsp_nominal",
        "pbasc_delay",
        "pbasc_loss",
        "pbasc_nodes",
    ] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("scenarios")
            .join(format!("{name}.toml"));
        if !path.exists() {
            continue;
        }
        g.bench_function(name, |b| b.iter(|| run_once(&path, dir.path())));
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
