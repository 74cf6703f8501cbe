//! FMU plants (`docs/control-loops.md`, "FMU plants") against the native LTI plant, on the
//! test mass-spring-damper FMUs of `tests/fmu_support` (built here with the C compiler):
//! - `me_rhs_fmi{2,3}`: one Model Exchange right-hand side as the integrator calls it
//!   (SetTime, SetContinuousStates, GetDerivatives, GetReal of the outputs, the cost
//!   integrands); `lti_rhs`: A x + B u and the same integrands natively;
//! - `cs_step_1ms_fmi{2,3}`: one 1 ms Co-Simulation interval (two doSteps of 0.5 ms, the test
//!   FMU's RK4 in 0.1 ms substeps, reads and Simpson's rule); `lti_step_1ms`: one 1 ms step
//!   of the exact LTI plant (cached exponential and cost weights);
//! - `loop_5s_{lti,me_fmi2,cs_fmi2}`: the 5 s state-feedback loop of `tests/fmu.rs`, sampled at
//!   100 Hz, with each plant.
//!
//! Run: `cargo bench --bench fmu`. Figures go to docs/performance.md.

#[path = "../tests/fmu_support/mod.rs"]
mod fmu_support;

use criterion::{Criterion, criterion_group, criterion_main};
use kairos::experiment::{self, RunOptions};
use kairos::fmu::{FmuPlant, FmuSpec, Mode, Weights};
use kairos::lti::{Lti, LtiPlant, QuadraticCost};
use kairos::time::SimDuration;
use nalgebra::{DMatrix, DVector};
use std::hint::black_box;
use std::path::{Path, PathBuf};

fn dir() -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join("fmu_bench")
}

fn scenario(plant: &str) -> String {
    format!(
        r#"[simulation]
kind = "control"
duration = "5 s"
log_period = "10 ms"
[[loops]]
name = "msd"
[loops.plant]
{plant}
[loops.sampler]
kind = "periodic"
period = "10 ms"
[loops.controller]
kind = "state_feedback"
k = [[3.0, 1.5]]
[loops.cost]
q_x = [[1.0, 0.0], [0.0, 0.5]]
r = [[0.1]]
"#
    )
}

fn fmu_table(v: u8, mode: &str) -> String {
    format!(
        "kind = \"fmu\"\npath = \"msd{v}.fmu\"\nmode = \"{mode}\"\ninputs = [\"F\"]\noutputs = [\"x\", \"v\"]\nstart = {{ x = 1.0 }}"
    )
}

const LTI: &str = "kind = \"lti\"\na = [[0.0, 1.0], [-4.0, -0.4]]\nb = [[0.0], [1.0]]\nc = [[1.0, 0.0], [0.0, 1.0]]\nx0 = [1.0, 0.0]";

fn load(text: &str) -> kairos::scenario::Loaded {
    kairos::scenario::load_str(&dir().join("bench.toml"), text.to_string(), &[]).unwrap()
}

fn weights() -> Weights {
    Weights {
        q_x: DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 0.5]),
        q_y: DMatrix::zeros(2, 2),
        r: DMatrix::from_element(1, 1, 0.1),
    }
}

fn plant(v: u8, mode: Mode) -> FmuPlant {
    let l = load(&scenario(&fmu_table(v, mode.name())));
    let spec = FmuSpec {
        path: format!("msd{v}.fmu").into(),
        mode: Some(mode),
        inputs: vec!["F".into()],
        outputs: vec!["x".into(), "v".into()],
        start: [("x".to_string(), 1.0)].into_iter().collect(),
        tolerance: None,
        step: None,
    };
    FmuPlant::new(&l, "loops.0.plant", &spec, "msd", weights()).unwrap()
}

fn bench(c: &mut Criterion) {
    let d = dir();
    std::fs::create_dir_all(&d).unwrap();
    for v in [2u8, 3] {
        fmu_support::build(
            &d.join(format!("build{v}")),
            &d.join(format!("msd{v}.fmu")),
            &fmu_support::Variant::good(v),
        );
    }
    let mut g = c.benchmark_group("fmu");
    g.sample_size(20);
    let (u, r) = ([0.3], [0.0, 0.0]);
    for v in [2u8, 3] {
        let mut p = plant(v, Mode::ModelExchange);
        let z = [0.7, -0.2, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut dz = [0.0; 7];
        let mut t = 0.0;
        g.bench_function(format!("me_rhs_fmi{v}"), |b| {
            b.iter(|| {
                t += 1e-6;
                p.me_rhs(t, black_box(&z), &mut dz, &u, &r).unwrap();
                black_box(dz[1])
            })
        });
    }
    {
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -4.0, -0.4]);
        let bm = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let w = weights();
        let x = DVector::from_vec(vec![0.7, -0.2]);
        let uu = DVector::from_vec(vec![0.3]);
        g.bench_function("lti_rhs", |b| {
            b.iter(|| {
                let x = black_box(&x);
                let dx = &a * x + &bm * &uu;
                let j = (x.transpose() * &w.q_x * x)[0] + (uu.transpose() * &w.r * &uu)[0];
                black_box((dx, j))
            })
        });
    }
    for v in [2u8, 3] {
        let mut p = plant(v, Mode::CoSimulation);
        let mut t = 0.0;
        let mut acc = [0.0; 3];
        let mut iae = [0.0; 2];
        g.bench_function(format!("cs_step_1ms_fmi{v}"), |b| {
            b.iter(|| {
                t += 1e-3;
                p.advance(t, &u, &r, &mut acc, &mut iae);
                black_box(acc[0])
            })
        });
        assert!(p.failure().is_none());
    }
    {
        let sys = Lti::new(
            DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -4.0, -0.4]),
            DMatrix::from_row_slice(2, 1, &[0.0, 1.0]),
            DMatrix::identity(2, 2),
            None,
            None,
        )
        .unwrap();
        let w = weights();
        let cost = QuadraticCost::new(&sys, Some(w.q_x), None, Some(w.r)).unwrap();
        let forms = vec![
            cost,
            QuadraticCost::output_error(&sys, 0),
            QuadraticCost::output_error(&sys, 1),
        ];
        let mut p = LtiPlant::new(sys, DVector::from_vec(vec![1.0, 0.0]), &forms).unwrap();
        let mut acc = [0.0; 3];
        let h = SimDuration::from_nanos(1_000_000);
        g.bench_function("lti_step_1ms", |b| {
            b.iter(|| {
                p.advance(h, &u, &[], &r, &mut acc);
                black_box(acc[0])
            })
        });
    }
    for (name, table) in [
        ("loop_5s_lti", LTI.to_string()),
        ("loop_5s_me_fmi2", fmu_table(2, "model_exchange")),
        ("loop_5s_cs_fmi2", fmu_table(2, "co_simulation")),
    ] {
        let l = load(&scenario(&table));
        g.bench_function(name, |b| {
            b.iter(|| {
                let r = experiment::run(
                    &experiment::prepare(&l).expect("valid"),
                    &RunOptions {
                        outputs: false,
                        ..Default::default()
                    },
                )
                .unwrap();
                black_box(r.summary)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
