//! Rigid-body dynamics per call: forward dynamics (ABA and Cholesky of the CRBA matrix),
//! RNEA, CRBA and the Coriolis matrix, for the paper's 4-DOF arm and the 6-DOF UR5-like arm.
//! Run: `cargo bench --bench dynamics`. Figures go to docs/performance.md.

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use kairos::dynamics::Chain;
use nalgebra::DMatrix;

fn robot(name: &str) -> Chain {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios/robots")
        .join(name);
    Chain::from_urdf_file(&p).expect("robot loads")
}

fn bench_robot(c: &mut Criterion, label: &str, chain: &Chain) {
    let n = chain.dof();
    let mut ws = chain.workspace();
    // A generic state (no zeros, so no trigonometric shortcuts).
    let q: Vec<f64> = (0..n).map(|i| 0.3 + 0.41 * i as f64).collect();
    let qd: Vec<f64> = (0..n).map(|i| -0.7 + 0.23 * i as f64).collect();
    let qdd: Vec<f64> = (0..n).map(|i| 1.1 - 0.37 * i as f64).collect();
    let mut tau = vec![0.0; n];
    chain.inverse_dynamics_with(&mut ws, &q, &qd, &qdd, &mut tau);
    let mut out = vec![0.0; n];
    let mut m = DMatrix::zeros(n, n);
    let mut g = c.benchmark_group(label);
    g.bench_function("forward_dynamics_aba", |b| {
        b.iter(|| {
            chain
                .forward_dynamics_aba_with(
                    &mut ws,
                    black_box(&q),
                    black_box(&qd),
                    black_box(&tau),
                    &mut out,
                )
                .unwrap();
            black_box(&out);
        })
    });
    g.bench_function("forward_dynamics_crba_cholesky", |b| {
        b.iter(|| {
            chain
                .forward_dynamics_crba_with(
                    &mut ws,
                    black_box(&q),
                    black_box(&qd),
                    black_box(&tau),
                    &mut out,
                )
                .unwrap();
            black_box(&out);
        })
    });
    g.bench_function("inverse_dynamics_rnea", |b| {
        b.iter(|| {
            chain.inverse_dynamics_with(
                &mut ws,
                black_box(&q),
                black_box(&qd),
                black_box(&qdd),
                &mut out,
            );
            black_box(&out);
        })
    });
    g.bench_function("mass_matrix_crba", |b| {
        b.iter(|| {
            chain.mass_matrix_with(&mut ws, black_box(&q), &mut m);
            black_box(&m);
        })
    });
    g.bench_function("coriolis_matrix", |b| {
        b.iter(|| {
            chain.coriolis_matrix_with(&mut ws, black_box(&q), black_box(&qd), &mut m);
            black_box(&m);
        })
    });
    // What the PBASC loop's right-hand side needs: M(q) and C(q, q') s from one kinematics pass.
    let mut cs = vec![0.0; chain.dof()];
    g.bench_function("mass_matrix_and_coriolis_product", |b| {
        b.iter(|| {
            chain.mass_matrix_and_coriolis_product_with(
                &mut ws,
                black_box(&q),
                black_box(&qd),
                black_box(&qdd),
                &mut m,
                &mut cs,
            );
            black_box((&m, &cs));
        })
    });
    g.finish();
}

fn dynamics(c: &mut Criterion) {
    bench_robot(c, "pbasc_arm_4dof", &robot("pbasc_arm.urdf"));
    bench_robot(c, "ur5_like_6dof", &robot("ur5_like.urdf"));
}

criterion_group!(benches, dynamics);
criterion_main!(benches);
