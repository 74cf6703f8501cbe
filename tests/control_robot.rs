//! `[loops.plant] kind = "urdf"` under the general laws (`docs/control-loops.md`, "URDF plants
//! under any law") against oracles computed here: a damped cart on a rail is the LTI system
//! m q'' = u − c q', so its loop must give the exact (matrix-exponential) LTI loop's states,
//! controls and cost; a pendulum under gravity must follow an independent RK4 integration of
//! (I + m l²) θ'' = τ − m g l sin θ − c θ' with the sampled-data timeline written out here.
//! Bad input: exit 2 at the key.

use std::collections::BTreeMap;
use std::path::Path;

use crate::guard::expect_input_error;

fn run(text: &str) -> (serde_json::Value, BTreeMap<String, Vec<u8>>) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/control_robot.toml");
    crate::scenarios::run_text(&path, text.to_string(), &[])
}

/// The column `name` of `trace.csv`, parsed.
fn column(files: &BTreeMap<String, Vec<u8>>, name: &str) -> Vec<f64> {
    crate::control_loops::column(files, "trace.csv", name)
}

const CART_LOOP: &str = r#"
[loops.sampler]
kind = "periodic"
period = "10 ms"
[loops.controller]
kind = "pid"
k = 4.0
ti = "1 s"
td = "200 ms"
n = 10.0
b = 0.5
[[loops.reference]]
kind = "square"
amplitude = 0.5
period = "4 s"
[loops.cost]
q_x = [[1.0, 0.0], [0.0, 0.1]]
q_y = [[2.0]]
r = [[0.01]]
"#;

fn cart_scenario(plant: &str) -> String {
    format!(
        r#"
[simulation]
kind = "control"
duration = "8 s"
log_period = "5 ms"
integrator = {{ method = "dopri5", rtol = 1e-11, atol = 1e-13 }}
[network]
model = "delay"
delay = {{ kind = "constant", value = "3 ms" }}
[[loops]]
name = "cart"
[loops.plant]
{plant}
{CART_LOOP}"#
    )
}

#[test]
fn a_damped_cart_urdf_gives_the_exact_lti_loop_of_its_equations() {
    // slider.urdf: m = 2 kg, c = 0.5 N s/m, so x' = [[0, 1], [0, -c/m]] x + [[0], [1/m]] u.
    let (robot, rf) = run(&cart_scenario(
        "kind = \"urdf\"\nurdf = \"data/robots/slider.urdf\"\nq0 = [0.1]",
    ));
    let (lti, lf) = run(&cart_scenario(
        "kind = \"lti\"\na = [[0.0, 1.0], [0.0, -0.25]]\nb = [[0.0], [0.5]]\nc = [[1.0, 0.0]]\nx0 = [0.1, 0.0]",
    ));
    let (r, l) = (&robot["loops"][0], &lti["loops"][0]);
    for key in ["samples_sent", "controls_applied"] {
        assert_eq!(r[key], l[key], "{key}");
    }
    assert_eq!(r["samples_sent"], 800);
    let rel = |a: &serde_json::Value, b: &serde_json::Value| {
        let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
        (a - b).abs() / b.abs()
    };
    assert!(rel(&r["cost"]["integral"], &l["cost"]["integral"]) < 1e-9);
    assert!(rel(&r["outputs"][0]["ise"], &l["outputs"][0]["ise"]) < 1e-9);
    // The LTI loop's IAE is Simpson's rule per interval (docs/control-loops.md); the robot's
    // is integrated with the plant.
    assert!(rel(&r["outputs"][0]["iae"], &l["outputs"][0]["iae"]) < 1e-5);
    for c in ["cart.x1", "cart.x2", "cart.y1", "cart.u1"] {
        let (a, b) = (column(&rf, c), column(&lf, c));
        assert_eq!(a.len(), 1601, "{c}");
        let worst = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-9, "{c}: worst difference {worst}");
    }
}

/// (I + m l²) θ'' = τ − m g l sin θ − c θ' for pendulum.urdf, as (θ', θ'').
fn pendulum_rhs(x: [f64; 2], tau: f64) -> [f64; 2] {
    let (m, l, i, c, g) = (0.8, 0.5, 0.002, 0.05, 9.81);
    [
        x[1],
        (tau - m * g * l * x[0].sin() - c * x[1]) / (i + m * l * l),
    ]
}

/// Classical RK4 over `s` seconds in `steps` steps with τ held.
fn rk4(mut x: [f64; 2], tau: f64, s: f64, steps: usize) -> [f64; 2] {
    let h = s / steps as f64;
    let add = |x: [f64; 2], k: [f64; 2], f: f64| [x[0] + f * k[0], x[1] + f * k[1]];
    for _ in 0..steps {
        let k1 = pendulum_rhs(x, tau);
        let k2 = pendulum_rhs(add(x, k1, h / 2.0), tau);
        let k3 = pendulum_rhs(add(x, k2, h / 2.0), tau);
        let k4 = pendulum_rhs(add(x, k3, h), tau);
        x = [
            x[0] + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            x[1] + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        ];
    }
    x
}

#[test]
fn a_pendulum_urdf_under_state_feedback_follows_an_independent_integration() {
    // u = −K y + L r with y = θ, K = 6, L = K + m g l = 9.924 (the small-angle static
    // compensation; the test replays the law, whatever its quality). Samples every 20 ms
    // from t = 0, 4 ms each way on the link: the control of the sample at t_k is computed at
    // t_k + 4 ms (the reference read then) and applied at t_k + 8 ms; u = 0 before.
    let text = r#"
[simulation]
kind = "control"
duration = "3 s"
log_period = "20 ms"
integrator = { method = "dopri5", rtol = 1e-11, atol = 1e-13 }
[network]
model = "delay"
delay = { kind = "constant", value = "4 ms" }
[[loops]]
name = "p"
[loops.plant]
kind = "urdf"
urdf = "data/robots/pendulum.urdf"
q0 = [0.8]
qd0 = [-0.5]
[loops.sampler]
kind = "periodic"
period = "20 ms"
[loops.controller]
kind = "state_feedback"
k = [[6.0]]
l = [[9.924]]
[[loops.reference]]
kind = "constant"
value = 0.3
"#;
    let (s, files) = run(text);
    assert_eq!(s["loops"][0]["controls_applied"], 150);
    let theta = column(&files, "p.x1");
    let omega = column(&files, "p.x2");
    let u_col = column(&files, "p.u1");
    // The timeline: samples at 20k ms, controls applied at 20k + 8 ms; trace rows every 20 ms
    // (before the sample and the control of that instant: none coincide here but t = 0).
    let (h, d) = (0.020, 0.008);
    let mut x = [0.8, -0.5];
    let mut tau = 0.0;
    let mut t = 0.0;
    let substeps = |s: f64| ((s / 1e-5).ceil() as usize).max(1);
    for k in 0..150usize {
        let tk = k as f64 * h;
        // Row at t_k: the state before the sample (u of the previous control).
        x = rk4(x, tau, tk - t, substeps(tk - t));
        t = tk;
        assert!(
            (theta[k] - x[0]).abs() < 1e-8,
            "θ at {tk} s: {} vs {}",
            theta[k],
            x[0]
        );
        assert!((omega[k] - x[1]).abs() < 1e-8, "θ' at {tk} s");
        assert!((u_col[k] - tau).abs() < 1e-9, "u at {tk} s");
        let y = x[0];
        // The control of this sample, applied d later.
        x = rk4(x, tau, d, substeps(d));
        t += d;
        tau = -6.0 * y + 9.924 * 0.3;
    }
    x = rk4(x, tau, 3.0 - t, substeps(3.0 - t));
    let n = theta.len() - 1;
    assert!((theta[n] - x[0]).abs() < 1e-8, "θ(T)");
    // The run moved: the pendulum swung from 0.8 rad through the reference.
    assert!(theta.iter().any(|v| *v < 0.3) && theta.iter().any(|v| *v > 0.7));
}

fn bad(dir: &Path, body: &str, needles: &[&str]) {
    let p = dir.join("bad.toml");
    std::fs::write(&p, body).unwrap();
    expect_input_error(dir, &["check", "bad.toml"], needles);
}

#[test]
fn bad_robot_loops_exit_2_at_the_key() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/robots/slider.urdf"),
        dir.path().join("slider.urdf"),
    )
    .unwrap();
    let good = cart_scenario("kind = \"urdf\"\nurdf = \"slider.urdf\"");
    let cases: &[(&str, &str, &[&str])] = &[
        (
            "kind = \"urdf\"\nurdf = \"slider.urdf\"",
            "kind = \"urdf\"\nurdf = \"slider.urdf\"\nq0 = [0.1, 0.2]",
            &["loops.0.plant.q0", "2 entries; the robot has 1 joints"],
        ),
        (
            "q_x = [[1.0, 0.0], [0.0, 0.1]]",
            "q_x = [[1.0]]",
            &["loops.0.cost", "q_x"],
        ),
        (
            "urdf = \"slider.urdf\"",
            "urdf = \"missing.urdf\"",
            &["loops.0.plant.urdf"],
        ),
        (
            "kind = \"urdf\"\nurdf = \"slider.urdf\"",
            "kind = \"urdf\"\nurdf = \"slider.urdf\"\ng = [[1.0]]",
            &["loops.0.plant", "g"],
        ),
        (
            "kind = \"periodic\"\nperiod = \"10 ms\"",
            "kind = \"gamma_d\"\nt_min = \"10 ms\"\nt_max = \"100 ms\"\ndelta = \"1 ms\"\np = 0.5",
            &[
                "loops.0.controller.kind",
                "gamma_d sampler runs with the pbasc controller",
            ],
        ),
    ];
    for (from, to, needles) in cases {
        assert!(good.contains(from), "{from}");
        bad(dir.path(), &good.replacen(from, to, 1), needles);
    }
}

#[test]
fn arm_pid_wifi_answers_every_sample_and_costs_more_than_on_an_ideal_link() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/arm_pid_wifi.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let (wifi, _) = crate::scenarios::run_text(&path, text.clone(), &[]);
    // The same loop without the [network] table: an ideal link.
    let ideal_text = text[..text.find("[network]").unwrap()].to_string();
    let (ideal, _) = crate::scenarios::run_text(&path, ideal_text, &[]);
    for s in [&wifi, &ideal] {
        let l = &s["loops"][0];
        // 20 s at h = 2 ms; two stations only (the disturbance node is silent): nothing lost.
        assert_eq!(l["samples_sent"], 10_000);
        assert_eq!(l["controls_applied"], 10_000);
    }
    assert_eq!(wifi["network"]["total"]["collision_probability"], 0.0);
    let j = |s: &serde_json::Value| s["loops"][0]["cost"]["integral"].as_f64().unwrap();
    // The scenario's comment: 0.050 rad²·s on an ideal link, 0.79 over 802.11b.
    assert!(j(&ideal) < 0.1, "ideal J = {}", j(&ideal));
    assert!(j(&wifi) > 5.0 * j(&ideal), "wifi J = {}", j(&wifi));
    // Tracking on the ideal link: the shoulder, which moves, within 0.02 rad on average.
    let iae2 = ideal["loops"][0]["outputs"][1]["iae"].as_f64().unwrap();
    assert!(iae2 / 20.0 < 0.02, "joint 2 mean |e| = {}", iae2 / 20.0);
}

#[test]
fn a_diverging_robot_stops_the_run_with_exit_1_naming_the_loop_and_writes_nothing() {
    // u = −1e300 q overflows at the first control: the integration fails.
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/robots/slider.urdf"),
        dir.path().join("slider.urdf"),
    )
    .unwrap();
    let text = cart_scenario("kind = \"urdf\"\nurdf = \"slider.urdf\"\nq0 = [0.1]");
    let start = text.find("[loops.controller]").unwrap();
    let end = text.find("[[loops.reference]]").unwrap();
    let text = format!(
        "{}[loops.controller]\nkind = \"state_feedback\"\nk = [[1e300]]\n\n{}",
        &text[..start],
        &text[end..]
    );
    std::fs::write(dir.path().join("diverge.toml"), text).unwrap();
    let out = crate::scenarios::kairos()
        .current_dir(dir.path())
        .args(["run", "diverge.toml", "--out", "o", "--quiet"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("loop 'cart': robot plant") && err.contains("NaN or infinite"),
        "{err}"
    );
    assert!(!dir.path().join("o").exists());
}

#[test]
fn an_lti_loop_past_the_range_of_f64_stops_with_exit_1_at_the_log_instant_it_is_seen() {
    // x' = a x with a = 400 /s, x(0) = 1, no control: x(t)² = e^{2at} overflows f64 (e^709.78)
    // at t₁ = 709.78 / 800 = 0.8872 s and the cost ∫ x² dt = (e^{2at} − 1) / 2a at
    // t₂ = (709.78 + ln 800) / 800 = 0.8956 s. Checked every 50 ms, both are first seen at
    // t = 0.90 s, and at 0.85 s everything is finite.
    let dir = tempfile::tempdir().unwrap();
    let text = r#"
[simulation]
kind = "control"
duration = "2 s"
log_period = "50 ms"

[[loops]]
name = "unstable"
[loops.plant]
kind = "lti"
a = [[400.0]]
b = [[1.0]]
c = [[1.0]]
x0 = [1.0]
[loops.sampler]
kind = "periodic"
period = "50 ms"
[loops.controller]
kind = "state_feedback"
k = [[0.0]]
[loops.cost]
q_x = [[1.0]]
"#;
    std::fs::write(dir.path().join("unstable.toml"), text).unwrap();
    let run = |duration: &str| {
        crate::scenarios::kairos()
            .current_dir(dir.path())
            .args([
                "run",
                "unstable.toml",
                "--out",
                "o",
                "--quiet",
                "--no-plots",
            ])
            .args(["--set", &format!("simulation.duration=\"{duration}\"")])
            .output()
            .unwrap()
    };
    let out = run("2 s");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("loop 'unstable'") && err.contains("no longer finite at t = 0.900000000 s"),
        "{err}"
    );
    assert!(!dir.path().join("o").exists());
    // Stopped at 0.85 s, the same loop is finite and the run succeeds.
    let out = run("850 ms");
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
