//! The PBASC closed loop end to end (kind = "pbasc"): against the closed form of
//! docs/pbasc.md, the paper's theorems, and the energy inequalities (22)-(24) in every run.

use kairos::control::closed_form::{BiasSteps, ScalarLoop, simulate_sampled, tracking_error};
use kairos::control::packet::ReplyTiming;
use kairos::control::trigger::{Comparison, Fsp, GammaD, GammaDParams, RhoSpec, SamplingPolicy};
use kairos::experiment::{self, RunOptions};
use kairos::scenario;
use kairos::time::{SimDuration, SimTime};
use nalgebra::{DMatrix, DVector};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Runs a scenario file with overrides; returns (summary, files).
pub fn run(path: &Path, set: &[&str]) -> (serde_json::Value, Vec<(String, Vec<u8>)>) {
    let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
    let l = scenario::load(path, &set).unwrap_or_else(|e| panic!("{e}"));
    let r = experiment::run(
        &experiment::prepare(&l).unwrap_or_else(|e| panic!("{e}")),
        &RunOptions {
            outputs: true,
            ..Default::default()
        },
    )
    .unwrap_or_else(|e| panic!("{e}"));
    (r.summary, r.files)
}

fn csv(files: &[(String, Vec<u8>)], name: &str) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::str::from_utf8(&files.iter().find(|f| f.0 == name).expect(name).1).unwrap();
    let mut lines = text.lines();
    let header = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    (header, rows)
}

fn col(header: &[String], name: &str) -> usize {
    header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"))
}

/// Every closed-loop run must report that (22), (23), (24) held.
fn assert_energy_holds(s: &serde_json::Value) {
    let e = &s["energy"];
    for k in ["vps_23", "vph_24", "sample_hold_22"] {
        assert_eq!(e[k]["holds"], true, "{k} violated: {}", e[k]);
    }
    assert_eq!(e["all_hold"], true);
}

/// A 1-DOF scenario (yaw joint: M constant, C = 0, no gravity torque) in a temp dir.
fn one_dof(dir: &Path, sampling: &str, extra: &str) -> PathBuf {
    let urdf = root().join("tests/data/robots/one_dof_yaw.urdf");
    let text = format!(
        r#"
[simulation]
kind = "pbasc"
duration = "12 s"
log_period = "1 ms"
integrator = {{ method = "dopri5", rtol = 1e-10, atol = 1e-12 }}
[plant]
urdf = "{}"
[local_controller]
lambda_per_s = 10.0
[wave]
b = 1.0
[sampling]
{sampling}
[controller]
k_c = 1.0
[[controller.bias]]
joint = 0
value = 0.9
from = "3 s"
until = "10 s"
[[trajectory]]
kind = "sine"
offset = 0.17
amplitude = 0.5
period = "5 s"
{extra}
"#,
        urdf.display()
    );
    let p = dir.join("one_dof.toml");
    std::fs::write(&p, text).unwrap();
    p
}

const M_ONE_DOF: f64 = 0.5 * 0.2 * 0.2 + 1e-5; // m r^2 + I_zz of one_dof_yaw.urdf

fn check_against_closed_form(sampling: &str, policy: &dyn SamplingPolicy) {
    let dir = tempfile::tempdir().unwrap();
    let (summary, files) = run(&one_dof(dir.path(), sampling, ""), &[]);
    assert_energy_holds(&summary);
    // The closed form sees the tracking error of a sine: write y = y_d + e with y_d known, so
    // compare e directly. At rest on the trajectory: e(0) = 0, s(0) = -y_d'(0) = -0.2 pi.
    let yd_dot0 = 0.5 * 2.0 * std::f64::consts::PI / 5.0;
    // The closed form is for e' = -lambda e + s with y_d entering only through s(0): the
    // sliding dynamics (33) do not depend on y_d for a 1-DOF plant with C = 0.
    let p = ScalarLoop::new(10.0, 1.0, M_ONE_DOF, 0.0, -yd_dot0).unwrap();
    let r_c = |t: SimTime| {
        if t >= SimTime::from_nanos(3_000_000_000) && t < SimTime::from_nanos(10_000_000_000) {
            0.9
        } else {
            0.0
        }
    };
    let end = SimTime::from_nanos(12_000_000_000);
    let (times, steps) = simulate_sampled(&p, policy, r_c, ReplyTiming::OnArrival, end);
    let (sh, samples) = csv(&files, "samples.csv");
    let sim_times: Vec<f64> = samples.iter().map(|r| r[col(&sh, "t_s")]).collect();
    // simulate_sampled includes a last instant <= end; the run samples in [0, end).
    let expect: Vec<f64> = times
        .iter()
        .map(|t| t.as_secs_f64())
        .filter(|t| *t < 12.0)
        .collect();
    assert_eq!(sim_times.len(), expect.len(), "number of sampling instants");
    for (a, b) in sim_times.iter().zip(&expect) {
        assert!(
            (a - b).abs() < 1e-12,
            "sampling instant {a} vs closed form {b}"
        );
    }
    let steps = BiasSteps::new(steps.steps().to_vec()).unwrap();
    let (h, rows) = csv(&files, "trace.csv");
    let (it, ie, is) = (col(&h, "t"), col(&h, "e1"), col(&h, "s1"));
    let mut worst: f64 = 0.0;
    for r in &rows {
        let (e, s) = tracking_error(r[it], &p, &steps);
        let d = (r[ie] - e).abs().max((r[is] - s).abs() * 0.1);
        if d > 1e-6 && worst <= 1e-6 {
            eprintln!(
                "first departure t={} e={} ce={} s={} cs={}",
                r[it], r[ie], e, r[is], s
            );
        }
        worst = worst.max(d);
    }
    assert!(
        worst < 1e-6,
        "simulation departs from the closed form by {worst}"
    );
}

#[test]
fn one_dof_fsp_matches_the_closed_form() {
    check_against_closed_form(
        "policy = \"fsp\"\nperiod = \"10 ms\"",
        &Fsp::new(SimDuration::from_millis(10)).unwrap(),
    );
}

#[test]
fn one_dof_gamma_d_matches_the_closed_form() {
    let g = GammaD::new(
        DMatrix::from_element(1, 1, 0.5),
        DVector::from_element(1, 10.0),
        GammaDParams {
            t_min: SimDuration::from_millis(10),
            t_max: SimDuration::from_millis(100),
            delta: SimDuration::from_millis(1),
            rho: RhoSpec::FractionOfRho0(0.5),
            comparison: Comparison::default(),
        },
    )
    .unwrap();
    check_against_closed_form(
        "policy = \"gamma_d\"\nt_min = \"10 ms\"\nt_max = \"100 ms\"\ndelta = \"1 ms\"\np = 0.5",
        &g,
    );
}

fn paper(name: &str) -> PathBuf {
    root().join("scenarios").join(name)
}

#[test]
fn fsp_sends_duration_over_t_min_and_pbasc_sends_fewer() {
    let (fsp, _) = run(&paper("fsp_ideal.toml"), &["simulation.duration=\"5 s\""]);
    assert_eq!(fsp["samples_sent"], 500, "FSP: 5 s / 10 ms");
    assert_energy_holds(&fsp);
    let (pb, _) = run(&paper("pbasc_ideal.toml"), &["simulation.duration=\"5 s\""]);
    assert_energy_holds(&pb);
    let (a, b) = (
        pb["samples_sent"].as_u64().unwrap(),
        fsp["samples_sent"].as_u64().unwrap(),
    );
    assert!(a < b, "PBASC sent {a} samples, FSP {b}");
}

#[test]
fn corollary_1_without_bias_the_error_decays_below_1e3_within_2_s() {
    let (s, files) = run(
        &paper("pbasc_ideal.toml"),
        &["controller.bias=[]", "simulation.duration=\"6 s\""],
    );
    assert_energy_holds(&s);
    let (h, rows) = csv(&files, "trace.csv");
    for r in rows.iter().filter(|r| r[0] >= 2.0) {
        for j in 1..=4 {
            let e = r[col(&h, &format!("e{j}"))];
            assert!(e.abs() < 1e-3, "t = {}: |e{j}| = {e}", r[0]);
        }
    }
}

#[test]
fn theorem_2_the_output_tracks_y_d_plus_r_c_while_the_bias_is_on() {
    let (s, files) = run(
        &paper("pbasc_ideal.toml"),
        &["simulation.duration=\"10 s\""],
    );
    assert_energy_holds(&s);
    let (h, rows) = csv(&files, "trace.csv");
    let (y, yda) = (col(&h, "y2"), col(&h, "y_da2"));
    // Bias on [3 s, 10 s): after a few time constants (1/10 s and M22/b) y2 -> y_d2 + 0.9.
    for r in rows.iter().filter(|r| r[0] >= 6.0 && r[0] < 10.0) {
        assert!(
            (r[y] - r[yda]).abs() < 1e-3,
            "t = {}: y2 - y_da2 = {}",
            r[0],
            r[y] - r[yda]
        );
    }
}

#[test]
fn the_loop_stays_bounded_under_30_percent_loss_and_random_delay() {
    for set in [
        vec!["network.model=\"loss\"", "network.loss=0.3"],
        vec![
            "network.model=\"delay\"",
            "network.delay={kind=\"uniform\",min=\"0 ms\",max=\"20 ms\"}",
        ],
    ] {
        let (s, files) = run(&paper("pbasc_ideal.toml"), &set);
        assert_energy_holds(&s);
        let (h, rows) = csv(&files, "trace.csv");
        let e2 = col(&h, "e2");
        let worst = rows.iter().map(|r| r[e2].abs()).fold(0.0, f64::max);
        assert!(
            worst.is_finite() && worst < 2.0,
            "{set:?}: max |e2| = {worst}"
        );
        if set[0].contains("loss") {
            let lost = s["samples_lost"].as_u64().unwrap() + s["replies_lost"].as_u64().unwrap();
            assert!(lost > 0, "no packet was lost under 30% loss");
        }
    }
}

#[test]
fn with_the_dead_band_the_update_count_does_not_depend_on_the_integrator() {
    let dir = tempfile::tempdir().unwrap();
    let p = one_dof(
        dir.path(),
        "policy = \"gamma_d\"\nt_min = \"10 ms\"\nt_max = \"100 ms\"\ndelta = \"1 ms\"\np = 0.5",
        "",
    );
    let counts: Vec<u64> = [
        "simulation.integrator={method=\"dopri5\",rtol=1e-7,atol=1e-9}",
        "simulation.integrator={method=\"dopri5\",rtol=1e-10,atol=1e-12}",
        "simulation.integrator={method=\"rk4\",step=\"0.1 ms\"}",
    ]
    .iter()
    .map(|set| run(&p, &[set]).0["samples_sent"].as_u64().unwrap())
    .collect();
    assert!(
        counts.windows(2).all(|w| w[0] == w[1]),
        "update counts {counts:?}"
    );
}
