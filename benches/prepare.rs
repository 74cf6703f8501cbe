//! The resolved stage on `scenarios/sweep_loss.toml` (`kind = "pbasc"`, 802.11b, a URDF arm),
//! at its grid point `network.loss.post_mac = 0.3` with FSP, outputs off as a sweep runs it:
//! - `prepare`: `experiment::prepare` (parse, validate, read the URDF), done once per grid
//!   point; before the resolved stage every replication did it again;
//! - `run`: one replication from the prepared scenario (`experiment::run`).
//!
//! Run: `cargo bench --bench prepare`. Figures go to docs/performance.md.

use criterion::{Criterion, criterion_group, criterion_main};
use kairos::experiment::{self, RunOptions};
use kairos::scenario;
use std::path::Path;

fn bench(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/sweep_loss.toml");
    let sets = [
        "network.loss.post_mac=0.3".to_string(),
        "sampling={ policy = \"fsp\", period = \"10 ms\" }".to_string(),
    ];
    let l = scenario::load(&path, &sets).expect("bundled scenario loads");
    let mut g = c.benchmark_group("resolved_stage");
    g.sample_size(20);
    g.bench_function("prepare_sweep_loss", |b| {
        b.iter(|| std::hint::black_box(experiment::prepare(&l).expect("valid")))
    });
    let r = experiment::prepare(&l).expect("valid");
    let opts = RunOptions {
        seed: Some(1),
        outputs: false,
        ..Default::default()
    };
    g.bench_function("run_sweep_loss", |b| {
        b.iter(|| std::hint::black_box(experiment::run(&r, &opts).expect("runs").summary))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
