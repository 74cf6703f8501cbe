//! `kind = "control"` (`docs/control-loops.md`) against oracles computed here, independently of
//! the simulator: the exact sampled-data recursion with constant delays written event by event
//! with closed-form exponentials (Åström & Wittenmark ch. 2-3), the cost integral by Gauss-
//! Legendre quadrature (exact for the polynomial trajectories used) and a scalar closed form,
//! the PID of listing 8.1 on a first-order plant, and the event-triggered rule's sample count.
//! Bad input: exit 2 at the key.

use std::collections::BTreeMap;
use std::path::Path;

use crate::guard::expect_input_error;

/// Runs a control scenario given as text in process; returns (summary, files).
pub(crate) fn run(text: &str) -> (serde_json::Value, BTreeMap<String, Vec<u8>>) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/control_test.toml");
    crate::scenarios::run_text(&path, text.to_string(), &[])
}

/// A CSV file as (header, rows of strings).
pub(crate) fn csv(
    files: &BTreeMap<String, Vec<u8>>,
    name: &str,
) -> (Vec<String>, Vec<Vec<String>>) {
    let text = String::from_utf8(files[name].clone()).unwrap();
    let mut lines = text.lines();
    let header = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    (header, rows)
}

/// The column `name` of a numeric CSV, parsed.
pub(crate) fn column(files: &BTreeMap<String, Vec<u8>>, file: &str, name: &str) -> Vec<f64> {
    let (h, rows) = csv(files, file);
    let i = h
        .iter()
        .position(|c| c == name)
        .unwrap_or_else(|| panic!("{file} has no column {name}: {h:?}"));
    rows.iter().map(|r| r[i].parse().unwrap()).collect()
}

pub(crate) fn close(a: f64, b: f64, rel: f64, scale: f64) -> bool {
    (a - b).abs() <= rel * b.abs().max(scale)
}

/// The double integrator x1' = x2, x2' = u: over `s` seconds with u held,
/// x1 += x2 s + u s²/2, x2 += u s (the closed-form e^{As} and ∫e^{Aσ}dσ B).
pub(crate) fn di_step(x: [f64; 2], u: f64, s: f64) -> [f64; 2] {
    [x[0] + x[1] * s + u * s * s / 2.0, x[1] + u * s]
}

/// ∫_0^s (q1 x1² + q2 x2² + r u²) dσ along [`di_step`] by 4-point Gauss-Legendre, exact for
/// the polynomial of degree 4 the integrand is.
pub(crate) fn di_cost(x: [f64; 2], u: f64, s: f64, q: [f64; 2], r: f64) -> f64 {
    let a = (3.0 / 7.0 - 2.0 / 7.0 * (6.0f64 / 5.0).sqrt()).sqrt();
    let b = (3.0 / 7.0 + 2.0 / 7.0 * (6.0f64 / 5.0).sqrt()).sqrt();
    let wa = (18.0 + 30f64.sqrt()) / 36.0;
    let wb = (18.0 - 30f64.sqrt()) / 36.0;
    [(-b, wb), (-a, wa), (a, wa), (b, wb)]
        .iter()
        .map(|&(node, w)| {
            let t = s / 2.0 * (node + 1.0);
            let xt = di_step(x, u, t);
            w * s / 2.0 * (q[0] * xt[0] * xt[0] + q[1] * xt[1] * xt[1] + r * u * u)
        })
        .sum()
}

/// The exact sampled-data loop of the double integrator under u = −K x with a constant loop
/// delay `delay_s` (sample → control applied), sampled every `h_s` from t = 0, u = 0 before the
/// first control: returns the states at every sampling instant k h ≤ T and the cost integral.
/// Written as a timeline of the two kinds of events (sample, control applied), which is the
/// augmented-state recursion of Åström & Wittenmark §2.3 for any delay, shorter or longer
/// than h.
fn di_delayed(
    k: [f64; 2],
    x0: [f64; 2],
    h_ns: u64,
    delay_ns: u64,
    t_ns: u64,
    q: [f64; 2],
    r: f64,
) -> (Vec<[f64; 2]>, f64) {
    di_timeline(k, x0, h_ns, 0, delay_ns, t_ns, q, r)
}

/// As [`di_delayed`], with the measurement read `read_ns` after each grid instant k h (a
/// sampler task's read segment) and the control applied `delay_ns` after the read; the states
/// are returned at the grid instants k h ≤ T (the trace's rows when log_period = h).
#[allow(clippy::too_many_arguments)]
pub(crate) fn di_timeline(
    k: [f64; 2],
    x0: [f64; 2],
    h_ns: u64,
    read_ns: u64,
    delay_ns: u64,
    t_ns: u64,
    q: [f64; 2],
    r: f64,
) -> (Vec<[f64; 2]>, f64) {
    let mut x = x0;
    let mut u = 0.0;
    let mut t = 0u64;
    let mut cost = 0.0;
    let mut pending: std::collections::VecDeque<(u64, f64)> = Default::default();
    let mut states = Vec::new();
    let mut next_grid = 0u64;
    let mut next_read = read_ns;
    loop {
        let next_apply = pending.front().map_or(u64::MAX, |p| p.0);
        let next = next_grid.min(next_read).min(next_apply).min(t_ns);
        let s = (next - t) as f64 * 1e-9;
        cost += di_cost(x, u, s, q, r);
        x = di_step(x, u, s);
        t = next;
        if next_grid == t && t <= t_ns {
            states.push(x);
            next_grid += h_ns;
        }
        if next_apply == t {
            u = pending.pop_front().unwrap().1;
        }
        // Reads happen at instants before T only.
        if next_read == t && t < t_ns {
            pending.push_back((t + delay_ns, -(k[0] * x[0] + k[1] * x[1])));
            next_read += h_ns;
        }
        if t == t_ns && next_grid > t_ns {
            break;
        }
    }
    (states, cost)
}

pub(crate) fn di_scenario(delay: &str, k: [f64; 2]) -> String {
    format!(
        r#"
[simulation]
kind = "control"
duration = "1 s"
log_period = "10 ms"

[network]
model = "delay"
delay = {{ kind = "constant", value = "{delay}" }}

[[loops]]
name = "di"
[loops.plant]
kind = "lti"
a = [[0.0, 1.0], [0.0, 0.0]]
b = [[0.0], [1.0]]
c = [[1.0, 0.0], [0.0, 1.0]]
x0 = [1.0, 0.5]
[loops.sampler]
kind = "periodic"
period = "10 ms"
[loops.controller]
kind = "state_feedback"
k = [[{}, {}]]
[loops.cost]
q_x = [[1.0, 0.0], [0.0, 0.5]]
r = [[0.01]]
"#,
        k[0], k[1]
    )
}

/// States at every sampling instant and the cost, against the delayed recursion; the network
/// delay is one way, so the loop delay is twice it.
fn check_delayed(delay_one_way_ns: u64) {
    let k = [10.0, 5.0];
    let text = di_scenario(&format!("{delay_one_way_ns} ns"), k);
    let (summary, files) = run(&text);
    let h = 10_000_000;
    let (states, cost) = di_delayed(
        k,
        [1.0, 0.5],
        h,
        2 * delay_one_way_ns,
        1_000_000_000,
        [1.0, 0.5],
        0.01,
    );
    let t = column(&files, "trace.csv", "t");
    let x1 = column(&files, "trace.csv", "di.x1");
    let x2 = column(&files, "trace.csv", "di.x2");
    assert_eq!(t.len(), 101, "one trace row per 10 ms from 0 to 1 s");
    assert_eq!(states.len(), 101);
    for (i, s) in states.iter().enumerate() {
        assert!((t[i] - i as f64 * 0.01).abs() < 1e-12);
        let scale = s[0].abs().max(s[1].abs()).max(1e-12);
        assert!(
            close(x1[i], s[0], 1e-9, scale) && close(x2[i], s[1], 1e-9, scale),
            "delay {delay_one_way_ns} ns, t = {} s: kairos ({}, {}), recursion ({}, {})",
            t[i],
            x1[i],
            x2[i],
            s[0],
            s[1]
        );
    }
    let lp = &summary["loops"][0];
    let j = lp["cost"]["integral"].as_f64().unwrap();
    assert!(close(j, cost, 1e-9, 0.0), "cost {j} vs {cost}");
    assert!(close(
        lp["cost"]["mean"].as_f64().unwrap(),
        cost,
        1e-12,
        0.0
    ));
    // Every sample's control is applied exactly one loop delay after it was taken.
    let (hdr, rows) = csv(&files, "samples.csv");
    assert_eq!(
        hdr,
        ["loop", "seq", "t_sampled_s", "t_received_s", "t_applied_s"]
    );
    let applied = rows.iter().filter(|r| !r[4].is_empty()).count();
    assert_eq!(lp["controls_applied"], applied as u64);
    for r in rows.iter().filter(|r| !r[4].is_empty()) {
        let ts: f64 = r[2].parse().unwrap();
        let ta: f64 = r[4].parse().unwrap();
        assert!(
            (ta - ts - 2e-9 * delay_one_way_ns as f64).abs() < 1e-12,
            "{r:?}"
        );
    }
}

#[test]
fn states_at_sampling_instants_follow_the_exact_recursion_with_a_delay_shorter_than_h() {
    check_delayed(3_000_000); // loop delay 6 ms < h = 10 ms
}

#[test]
fn states_at_sampling_instants_follow_the_exact_recursion_with_a_delay_longer_than_h() {
    check_delayed(7_000_000); // loop delay 14 ms > h = 10 ms: two controls in flight
}

#[test]
fn scalar_cost_equals_the_closed_form_sum_over_intervals() {
    // x' = a x + b u, u = −k x(t_k) held over [t_k, t_k + h), ideal link (no delay):
    // x(t_k + s) = e^{as}(x_k + c) − c with c = b u_k / a, so over one interval
    // ∫ q x² + r u² = q[(x_k+c)² (e^{2ah}−1)/(2a) − 2c(x_k+c)(e^{ah}−1)/a + c² h] + r u_k² h.
    let (a, b, k, q, r, h) = (0.5, 2.0, 1.5, 3.0, 0.2, 0.02);
    let text = format!(
        r#"
[simulation]
kind = "control"
duration = "2 s"
[[loops]]
name = "s"
[loops.plant]
kind = "lti"
a = [[{a}]]
b = [[{b}]]
c = [[1.0]]
x0 = [1.0]
[loops.sampler]
kind = "periodic"
period = "20 ms"
[loops.controller]
kind = "state_feedback"
k = [[{k}]]
[loops.cost]
q_x = [[{q}]]
r = [[{r}]]
"#
    );
    let (summary, _) = run(&text);
    let mut x: f64 = 1.0;
    let mut cost = 0.0;
    for _ in 0..100 {
        let u = -k * x;
        let c = b * u / a;
        let e1 = (a * h).exp();
        let e2 = (2.0 * a * h).exp();
        cost += q
            * ((x + c).powi(2) * (e2 - 1.0) / (2.0 * a) - 2.0 * c * (x + c) * (e1 - 1.0) / a
                + c * c * h)
            + r * u * u * h;
        x = e1 * (x + c) - c;
    }
    let lp = &summary["loops"][0];
    let j = lp["cost"]["integral"].as_f64().unwrap();
    assert!(close(j, cost, 1e-9, 0.0), "cost {j} vs closed form {cost}");
    assert_eq!(lp["samples_sent"], 100, "samples at 0, 20 ms, ..., 1.98 s");
    assert_eq!(lp["controls_applied"], 100);
}

#[test]
fn output_errors_integrate_to_ise_and_iae() {
    // r = 0, y = x: ISE_j = ∫ x_j², exact; IAE_j = ∫ |x_j| by Simpson's rule per segment
    // between events (docs/control-loops.md), compared to a fine quadrature of the closed
    // form at 1e-4 (Simpson loses accuracy on a segment where the error crosses zero).
    let k = [10.0, 5.0];
    let text = di_scenario("3 ms", k);
    let (summary, _) = run(&text);
    let (_, ise1) = di_delayed(
        k,
        [1.0, 0.5],
        10_000_000,
        6_000_000,
        1_000_000_000,
        [1.0, 0.0],
        0.0,
    );
    let (_, ise2) = di_delayed(
        k,
        [1.0, 0.5],
        10_000_000,
        6_000_000,
        1_000_000_000,
        [0.0, 1.0],
        0.0,
    );
    let outs = &summary["loops"][0]["outputs"];
    assert!(close(outs[0]["ise"].as_f64().unwrap(), ise1, 1e-9, 0.0));
    assert!(close(outs[1]["ise"].as_f64().unwrap(), ise2, 1e-9, 0.0));
    // IAE: the trajectory on 1 µs steps from the same timeline (trapezoid error ~ 1e-12).
    let fine = |idx: usize| -> f64 {
        let mut x = [1.0, 0.5];
        let mut u = 0.0;
        let mut pend: std::collections::VecDeque<(u64, f64)> = Default::default();
        let mut acc = 0.0;
        let step = 1_000u64;
        let mut t = 0u64;
        while t < 1_000_000_000 {
            if t % 10_000_000 == 0 {
                pend.push_back((t + 6_000_000, -(k[0] * x[0] + k[1] * x[1])));
            }
            if pend.front().is_some_and(|p| p.0 == t) {
                u = pend.pop_front().unwrap().1;
            }
            let x1 = di_step(x, u, step as f64 * 1e-9);
            acc += (x[idx].abs() + x1[idx].abs()) / 2.0 * step as f64 * 1e-9;
            x = x1;
            t += step;
        }
        acc
    };
    for (j, o) in outs.as_array().unwrap().iter().enumerate() {
        let iae = o["iae"].as_f64().unwrap();
        let want = fine(j);
        assert!(close(iae, want, 1e-4, 0.0), "iae{}: {iae} vs {want}", j + 1);
    }
}

#[test]
fn pid_follows_listing_8_1_on_a_first_order_plant() {
    // x' = −x + u, y = x, r = 1; h = 10 ms, no delay. Listing 8.1 with y_old = y(0), limits
    // [−1.2, 1.2] and tracking time T_t = 0.1 s, so anti-windup acts early on.
    let (kp, ti, td, n, bw, umin, umax, tt, h) = (2.0, 0.5, 0.05, 10.0, 0.7, -1.2, 1.2, 0.1, 0.01);
    let text = format!(
        r#"
[simulation]
kind = "control"
duration = "3 s"
log_period = "10 ms"
[[loops]]
name = "p"
[loops.plant]
kind = "lti"
a = [[-1.0]]
b = [[1.0]]
c = [[1.0]]
[loops.sampler]
kind = "periodic"
period = "10 ms"
[loops.controller]
kind = "pid"
k = {kp}
ti = "0.5 s"
td = "50 ms"
n = {n}
b = {bw}
u_min = {umin}
u_max = {umax}
tt = "100 ms"
[[loops.reference]]
kind = "constant"
value = 1.0
"#
    );
    let (_, files) = run(&text);
    let x = column(&files, "trace.csv", "p.x1");
    let (mut xs, mut i, mut d, mut y_old) = (0.0f64, 0.0, 0.0, None::<f64>);
    let (ad, bd) = (td / (td + n * h), kp * td * n / (td + n * h));
    let mut saturated = 0;
    for (k, xk) in x.iter().enumerate() {
        assert!(
            close(*xk, xs, 1e-9, 1e-9),
            "t = {} s: kairos {xk}, recursion {xs}",
            k as f64 * h
        );
        let y = xs;
        let p = kp * (bw * 1.0 - y);
        d = ad * d + bd * (y_old.unwrap_or(y) - y);
        let v = p + i + d;
        let u = v.clamp(umin, umax);
        saturated += usize::from(u != v);
        i += kp * h / ti * (1.0 - y) + h / tt * (u - v);
        y_old = Some(y);
        xs = (-h).exp() * xs + (1.0 - (-h).exp()) * u;
    }
    assert_eq!(x.len(), 301);
    assert!(saturated > 0, "the test must exercise the limits");
}

#[test]
fn event_triggered_sends_what_the_rule_says_on_the_period_grid() {
    // Scalar x' = x + u, u = −3 y, checks every 10 ms, sends iff |y − ŷ| > σ |y|; ideal link,
    // so the control changes at the instant of a sample.
    let sigma = 0.1;
    let scen = |sampler: &str| {
        format!(
            r#"
[simulation]
kind = "control"
duration = "2 s"
[[loops]]
name = "e"
[loops.plant]
kind = "lti"
a = [[1.0]]
b = [[1.0]]
c = [[1.0]]
x0 = [1.0]
[loops.sampler]
{sampler}
[loops.controller]
kind = "state_feedback"
k = [[3.0]]
[loops.cost]
q_x = [[1.0]]
"#
        )
    };
    let (et, files) = run(&scen(&format!(
        "kind = \"event_triggered\"\nperiod = \"10 ms\"\nsigma = {sigma}"
    )));
    let (per, _) = run(&scen("kind = \"periodic\"\nperiod = \"10 ms\""));
    let h: f64 = 0.01;
    let (mut x, mut u, mut last, mut sent) = (1.0f64, 0.0, None::<f64>, 0u64);
    let mut times = Vec::new();
    for k in 0..200 {
        let send = last.is_none_or(|l| (x - l).abs() > sigma * x.abs());
        if send {
            sent += 1;
            last = Some(x);
            u = -3.0 * x;
            times.push(k);
        }
        x = h.exp() * x + (h.exp() - 1.0) * u;
    }
    let lp = &et["loops"][0];
    assert_eq!(lp["checks"], 200);
    assert_eq!(lp["samples_sent"], sent, "the recursion sends {sent}");
    let sampled = column(&files, "samples.csv", "t_sampled_s");
    let grid: Vec<f64> = times.iter().map(|k| *k as f64 * h).collect();
    assert_eq!(sampled.len(), grid.len());
    for (a, b) in sampled.iter().zip(&grid) {
        assert!((a - b).abs() < 1e-12, "sample at {a} s, rule at {b} s");
    }
    assert!(sent < per["loops"][0]["samples_sent"].as_u64().unwrap() / 2);
}

fn bad(dir: &Path, body: &str, needles: &[&str]) {
    let p = dir.join("bad.toml");
    std::fs::write(&p, body).unwrap();
    expect_input_error(dir, &["check", "bad.toml"], needles);
}

const GOOD_LOOP: &str = r#"
[simulation]
kind = "control"
duration = "1 s"
[[loops]]
name = "l"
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
"#;

#[test]
fn bad_loops_exit_2_at_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The good scenario passes, so each case below fails for its own reason.
    let p = d.join("good.toml");
    std::fs::write(&p, GOOD_LOOP).unwrap();
    crate::guard::kairos_bounded(d)
        .args(["check", "good.toml"])
        .assert()
        .success();
    bad(
        d,
        &GOOD_LOOP.replace("b = [[0.0], [1000.0]]", "b = [[0.0], [1000.0], [1.0]]"),
        &["loops.0.plant.b", "3x1", "expected 2 rows"],
    );
    bad(
        d,
        &GOOD_LOOP.replace("a = [[0.0, 1.0], [0.0, -1.0]]", "a = [[0.0, 1.0]]"),
        &["loops.0.plant.a", "square"],
    );
    bad(
        d,
        &GOOD_LOOP.replace("ti = \"0.12 s\"", "ti = \"0 s\""),
        &["loops.0.controller.ti"],
    );
    let sf = GOOD_LOOP.replace(
        "kind = \"pid\"\nk = 0.96\nti = \"0.12 s\"\ntd = \"49 ms\"",
        "kind = \"state_feedback\"\nk = [[1.0, 2.0]]",
    );
    bad(d, &sf, &["loops.0.controller.k"]);
    bad(
        d,
        &format!("{GOOD_LOOP}[loops.cost]\nq_x = [[1.0, 2.0], [0.0, 1.0]]\n"),
        &["loops.0.cost.q_x", "symmetric"],
    );
    bad(
        d,
        &format!("{GOOD_LOOP}[loops.cost]\nq_x = [[-1.0, 0.0], [0.0, 1.0]]\n"),
        &["loops.0.cost.q_x", "positive semidefinite"],
    );
    // On 802.11b every endpoint needs a station: a controller node the loop names but the
    // node list lacks is an unknown node.
    let wifi = "[network]\nmodel = \"wifi80211b\"\n[[network.nodes]]\nname = \"l.plant\"\nposition_m = [0.0, 0.0, 0.0]\n[[network.nodes]]\nname = \"l.controller\"\nposition_m = [3.0, 0.0, 0.0]\n";
    let with_wifi = GOOD_LOOP.replace("[[loops]]", &format!("{wifi}[[loops]]"));
    std::fs::write(&p, &with_wifi).unwrap();
    crate::guard::kairos_bounded(d)
        .args(["check", "good.toml"])
        .assert()
        .success();
    bad(
        d,
        &with_wifi.replace(
            "name = \"l\"",
            "name = \"l\"\ncontroller_node = \"nowhere\"",
        ),
        &["loops.0.controller_node", "nowhere"],
    );
    bad(
        d,
        &GOOD_LOOP.replace("kind = \"periodic\"", "kind = \"gamma_e\""),
        &["loops.0.sampler.kind", "gamma_e"],
    );
}

/// exp(M) by scaling and squaring with a 30-term Taylor series.
fn expm(m: &nalgebra::DMatrix<f64>) -> nalgebra::DMatrix<f64> {
    let n = m.nrows();
    let s = (m.amax() * n as f64 / 0.25).log2().ceil().max(0.0) as i32;
    let a = m / 2f64.powi(s);
    let mut term = nalgebra::DMatrix::identity(n, n);
    let mut sum = term.clone();
    for k in 1..=30 {
        term = &term * &a / k as f64;
        sum += &term;
    }
    for _ in 0..s {
        sum = &sum * &sum;
    }
    sum
}

fn rows(v: &toml::Value) -> nalgebra::DMatrix<f64> {
    let r: Vec<Vec<f64>> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|row| {
            row.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_float().unwrap())
                .collect()
        })
        .collect();
    nalgebra::DMatrix::from_fn(r.len(), r[0].len(), |i, j| r[i][j])
}

#[test]
fn pendulum_etc_gain_is_the_discrete_lqr_gain_its_comment_states() {
    // Q = diag(10, 1, 100, 1), R = 0.1, h = 10 ms, ZOH: Φ, Γ from exp([[A, B], [0, 0]] h), then
    // the Riccati iteration P = Q + KᵀRK + (Φ − ΓK)ᵀ P (Φ − ΓK), K = (R + ΓᵀPΓ)⁻¹ ΓᵀPΦ.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/pendulum_etc.toml");
    let doc: toml::Table = std::fs::read_to_string(path).unwrap().parse().unwrap();
    let lp = &doc["loops"].as_array().unwrap()[0];
    let a = rows(&lp["plant"]["a"]);
    let b = rows(&lp["plant"]["b"]);
    let k_file = rows(&lp["controller"]["k"]);
    let h = 0.01;
    let mut f = nalgebra::DMatrix::zeros(5, 5);
    f.view_mut((0, 0), (4, 4)).copy_from(&(&a * h));
    f.view_mut((0, 4), (4, 1)).copy_from(&(&b * h));
    let e = expm(&f);
    let phi = e.view((0, 0), (4, 4)).into_owned();
    let gam = e.view((0, 4), (4, 1)).into_owned();
    let q =
        nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![10.0, 1.0, 100.0, 1.0]));
    let r = 0.1;
    let mut p = q.clone();
    let mut k = nalgebra::DMatrix::zeros(1, 4);
    for _ in 0..5000 {
        let s = r + (gam.transpose() * &p * &gam)[(0, 0)];
        k = gam.transpose() * &p * &phi / s;
        let acl = &phi - &gam * &k;
        let pn = &q + k.transpose() * &k * r + acl.transpose() * &p * &acl;
        p = (&pn + pn.transpose()) / 2.0;
    }
    for j in 0..4 {
        assert!(
            close(k_file[(0, j)], k[(0, j)], 1e-9, 0.0),
            "K[{j}]: scenario {} vs DLQR {}",
            k_file[(0, j)],
            k[(0, j)]
        );
    }
    // Both loops of the file carry the same plant and gain.
    let lp2 = &doc["loops"].as_array().unwrap()[1];
    assert_eq!(lp["plant"], lp2["plant"]);
    assert_eq!(lp["controller"], lp2["controller"]);
}

#[test]
fn pendulum_etc_event_triggered_loop_sends_far_fewer_samples_for_a_small_cost_increase() {
    let (s, files) = crate::scenarios::run_bundled_with("pendulum_etc", "", &[]);
    let (per, etc) = (&s["loops"][0], &s["loops"][1]);
    assert_eq!(per["name"], "periodic");
    assert_eq!(etc["name"], "etc");
    let sent = |l: &serde_json::Value| l["samples_sent"].as_u64().unwrap();
    let cost = |l: &serde_json::Value| l["cost"]["integral"].as_f64().unwrap();
    assert_eq!(per["checks"], 500);
    assert_eq!(etc["checks"], 500);
    assert!(sent(per) >= 499, "the periodic loop sends every check");
    assert!(
        sent(etc) * 3 < sent(per),
        "event-triggered {} vs periodic {}",
        sent(etc),
        sent(per)
    );
    assert!(cost(etc) > cost(per) && cost(etc) < 1.2 * cost(per));
    // Both pendulums are upright and the carts back home at the end.
    for name in ["periodic", "etc"] {
        for i in 1..=4 {
            let x = column(&files, "trace.csv", &format!("{name}.x{i}"));
            assert!(
                x.last().unwrap().abs() < 5e-3,
                "{name}.x{i} ends at {:?}",
                x.last()
            );
        }
    }
}

#[test]
fn node_cpus_delay_the_loop_by_their_segments_exactly() {
    // Ideal link; the plant's sampler reads 1 ms after each grid instant and sends 0.5 ms
    // later; the controller computes for 2 ms and sends 0.3 ms later: each control is applied
    // 1 ms + 0.5 ms + 2 ms + 0.3 ms after its grid instant, 2.8 ms after its read.
    let k = [10.0, 5.0];
    let text = di_scenario("0 ms", k).replace(
        "[network]\nmodel = \"delay\"\ndelay = { kind = \"constant\", value = \"0 ms\" }\n",
        "",
    ) + r#"
[nodes."di.plant"]
sampler = { read = { constant = "1 ms" }, send = { constant = "0.5 ms" } }
[nodes."di.controller"]
controller = { compute = { constant = "2 ms" }, send = { constant = "0.3 ms" } }
"#;
    assert!(!text.contains("model = \"delay\""));
    let (summary, files) = run(&text);
    let (states, cost) = di_timeline(
        k,
        [1.0, 0.5],
        10_000_000,
        1_000_000,
        2_800_000,
        1_000_000_000,
        [1.0, 0.5],
        0.01,
    );
    let x1 = column(&files, "trace.csv", "di.x1");
    let x2 = column(&files, "trace.csv", "di.x2");
    assert_eq!(x1.len(), states.len());
    for (i, s) in states.iter().enumerate() {
        let scale = s[0].abs().max(s[1].abs()).max(1e-12);
        assert!(
            close(x1[i], s[0], 1e-9, scale) && close(x2[i], s[1], 1e-9, scale),
            "row {i}: kairos ({}, {}), timeline ({}, {})",
            x1[i],
            x2[i],
            s[0],
            s[1]
        );
    }
    let j = summary["loops"][0]["cost"]["integral"].as_f64().unwrap();
    assert!(close(j, cost, 1e-9, 0.0), "cost {j} vs {cost}");
    // The schedules and the summary say the same: every controller job takes 2.3 ms.
    let ctl = &summary["nodes"]["di.controller"]["tasks"]["di.controller"];
    assert_eq!(ctl["jobs"], 100);
    assert!((ctl["response_time_max_s"].as_f64().unwrap() - 0.0023).abs() < 1e-12);
    let smp = &summary["nodes"]["di.plant"]["tasks"]["di.sampler"];
    assert_eq!(smp["jobs"], 100);
    // Input-output latency (docs/outputs.md): the sampler's from its sensor read (end of the
    // 1 ms read segment) to the end of its send segment, 0.5 ms; the controller's from the
    // receipt of the sample (its release) to the end of its send segment, 2.3 ms.
    assert_eq!(smp["io_latency_samples"], 100);
    assert!((smp["io_latency_max_s"].as_f64().unwrap() - 0.0005).abs() < 1e-12);
    assert!((smp["io_latency_mean_s"].as_f64().unwrap() - 0.0005).abs() < 1e-12);
    assert!((ctl["io_latency_max_s"].as_f64().unwrap() - 0.0023).abs() < 1e-12);
    let (h, rows) = csv(&files, "schedule_di.controller.csv");
    assert_eq!(h, ["t_ns", "t_s", "node", "task", "job", "event"]);
    let at = |ev: &str| -> Vec<u64> {
        rows.iter()
            .filter(|r| r[5] == ev)
            .map(|r| r[0].parse().unwrap())
            .collect()
    };
    let (rel, fin) = (at("release"), at("finish"));
    assert_eq!(rel.len(), 100);
    for (i, (a, b)) in rel.iter().zip(&fin).enumerate() {
        assert_eq!(*a, i as u64 * 10_000_000 + 1_500_000, "release of job {i}");
        assert_eq!(b - a, 2_300_000);
    }
}

#[test]
fn bad_node_tables_and_node_names_exit_2_at_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    bad(
        d,
        &format!(
            "{GOOD_LOOP}[nodes.nowhere]\ncontroller = {{ compute = {{ constant = \"1 ms\" }} }}\n"
        ),
        &[
            "nodes.nowhere",
            "not a loop endpoint",
            "l.plant, l.controller",
        ],
    );
    bad(
        d,
        &GOOD_LOOP.replace("name = \"l\"", "name = \"l\"\ncontroller_node = \"../x\""),
        &["loops.0.controller_node", "a node name is"],
    );
    bad(
        d,
        &format!(
            "{GOOD_LOOP}[nodes.\"l.controller\"]\ncontroller = {{ compute = {{ constant = \"1 ms\" }}, speed = 2 }}\n"
        ),
        &["speed"],
    );
}

#[test]
fn dc_servo_pid_follows_listing_8_1_with_the_2_ms_computation() {
    // G(s) = 1000/(s(s+1)): over s seconds with u held, x1 += x2 (1 − e^{−s}) + 1000 u (s − 1 +
    // e^{−s}), x2 = e^{−s} x2 + 1000 u (1 − e^{−s}). Samples every 6 ms at t_k; the PID runs
    // for 2 ms and uses r at the end of its computation; u applies at t_k + 2 ms.
    let (s, files) = crate::scenarios::run_bundled_with("dc_servo_pid", "", &[]);
    let step = |x: [f64; 2], u: f64, s: f64| {
        let e = (-s).exp();
        [
            x[0] + x[1] * (1.0 - e) + 1000.0 * u * (s - 1.0 + e),
            e * x[1] + 1000.0 * u * (1.0 - e),
        ]
    };
    let r_at = |t_ns: u64| {
        if t_ns % 1_000_000_000 < 500_000_000 {
            1.0
        } else {
            -1.0
        }
    };
    let (kp, ti, td, n, b, h) = (0.96, 0.12, 0.049, 10.0, 0.5, 0.006);
    let (ad, bd) = (td / (td + n * h), kp * td * n / (td + n * h));
    let (mut i_term, mut d_term, mut y_old) = (0.0, 0.0, None::<f64>);
    // Timeline on the 1 ms trace grid: samples at multiples of 6 ms, controls 2 ms later.
    let (mut x, mut u) = ([0.0f64, 0.0], 0.0);
    let mut y_at_sample = 0.0;
    let mut want = Vec::new();
    for ms in 0..=2000u64 {
        let t = ms * 1_000_000;
        if ms > 0 {
            x = step(x, u, 1e-3);
        }
        if ms % 6 == 2 && t < 2_000_000_000 {
            // The PID computes on the sample taken 2 ms ago, with r now.
            let (y, r) = (y_at_sample, r_at(t));
            let p = kp * (b * r - y);
            d_term = ad * d_term + bd * (y_old.unwrap_or(y) - y);
            let v = p + i_term + d_term;
            i_term += kp * h / ti * (r - y);
            y_old = Some(y);
            u = v;
        }
        if ms % 6 == 0 && t < 2_000_000_000 {
            y_at_sample = x[0];
        }
        want.push(x[0]);
    }
    let y = column(&files, "trace.csv", "servo.y1");
    assert_eq!(y.len(), want.len());
    for (k, (a, b)) in y.iter().zip(&want).enumerate() {
        assert!(
            close(*a, *b, 1e-9, 1e-9),
            "t = {k} ms: kairos {a}, recursion {b}"
        );
    }
    // A stable step response with a moderate overshoot: within 15 % above the first set point.
    let peak = y[..500].iter().cloned().fold(f64::MIN, f64::max);
    assert!(peak > 1.0 && peak < 1.15, "peak {peak}");
    assert!((y[499] - 1.0).abs() < 0.02, "settled at {}", y[499]);
    let lp = &s["loops"][0];
    assert_eq!(lp["samples_sent"], 334);
    assert_eq!(
        s["nodes"]["servo.controller"]["tasks"]["servo.controller"]["response_time_max_s"],
        0.002
    );
}

#[test]
fn dc_servo_wifi_loops_lose_stability_on_the_saturated_channel_and_keep_it_at_half_the_load() {
    let (ideal, _) = crate::scenarios::run_bundled_with("dc_servo_pid", "", &[]);
    let j_ideal = ideal["loops"][0]["cost"]["integral"].as_f64().unwrap();
    let cost =
        |s: &serde_json::Value, i: usize| s["loops"][i]["cost"]["integral"].as_f64().unwrap();
    let (busy, _) = crate::scenarios::run_bundled_with("dc_servo_wifi", "", &[]);
    for i in 0..3 {
        assert!(
            cost(&busy, i) > 1e3 * j_ideal,
            "loop {i}: {}",
            cost(&busy, i)
        );
        // The loops are the single loop's: same sampling, same controller CPU.
        assert_eq!(busy["loops"][i]["samples_sent"], 334);
    }
    let (half, _) = crate::scenarios::run_bundled_with(
        "dc_servo_wifi",
        "",
        &["network.traffic.0.period=\"10 ms\""],
    );
    for i in 0..3 {
        let r = cost(&half, i) / j_ideal;
        assert!((0.9..1.1).contains(&r), "loop {i}: J / J_ideal = {r}");
    }
}

const NOISY: &str = r#"
[simulation]
kind = "control"
duration = "1 s"
seed = 7
log_period = "10 ms"
[[loops]]
name = "n"
[loops.plant]
kind = "lti"
a = [[0.5]]
b = [[1.0]]
c = [[1.0]]
g = [[1.0]]
x0 = [1.0]
disturbance = { kind = "piecewise_constant_gaussian", period = "10 ms", covariance = [[0.04]] }
[loops.sampler]
kind = "periodic"
period = "10 ms"
noise = { std = [0.01] }
[loops.controller]
kind = "state_feedback"
k = [[2.0]]
"#;

#[test]
fn disturbance_and_measurement_noise_follow_their_named_streams() {
    // x' = a x + u + w, w = 0.2 ξ_k on [k h, (k+1) h) (Cholesky of 0.04), u_k = −2 (x_k +
    // 0.01 η_k), ξ and η standard normals from the streams `loop.n.disturbance` and
    // `loop.n.measurement` of (seed 7, run 0), drawn in order.
    use rand_distr::{Distribution, StandardNormal};
    let (_, files) = run(NOISY);
    let f = kairos::rng::StreamFactory::new(7, 0);
    let (mut ds, mut ms) = (
        f.stream("loop.n.disturbance"),
        f.stream("loop.n.measurement"),
    );
    let (a, h): (f64, f64) = (0.5, 0.01);
    let e = (a * h).exp();
    let mut x = 1.0;
    let mut want = Vec::new();
    for k in 0..=100 {
        want.push(x);
        if k < 100 {
            let xi: f64 = StandardNormal.sample(&mut ds);
            let eta: f64 = StandardNormal.sample(&mut ms);
            let u = -2.0 * (x + 0.01 * eta);
            x = e * x + (e - 1.0) / a * (u + 0.2 * xi);
        }
    }
    let got = column(&files, "trace.csv", "n.x1");
    assert_eq!(got.len(), want.len());
    for (k, (g, w)) in got.iter().zip(&want).enumerate() {
        assert!(
            close(*g, *w, 1e-9, 1e-9),
            "t = {} s: kairos {g}, recursion {w}",
            k as f64 * h
        );
    }
    // Another seed draws other numbers.
    let (_, other) = run(&NOISY.replace("seed = 7", "seed = 8"));
    assert_ne!(column(&other, "trace.csv", "n.x1")[50], got[50]);
}

#[test]
fn bad_noise_exits_2_at_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    bad(
        d,
        &NOISY.replace("g = [[1.0]]\n", ""),
        &["loops.0.plant.disturbance", "`g`"],
    );
    bad(
        d,
        &NOISY.replace("covariance = [[0.04]]", "covariance = [[-0.04]]"),
        &[
            "loops.0.plant.disturbance.covariance",
            "positive semidefinite",
        ],
    );
    bad(
        d,
        &NOISY.replace("std = [0.01]", "std = [0.01, 0.02]"),
        &["loops.0.sampler.noise.std", "1 outputs"],
    );
    bad(
        d,
        &NOISY.replace(
            "period = \"10 ms\", covariance",
            "period = \"0 s\", covariance",
        ),
        &["loops.0.plant.disturbance.period"],
    );
}

/// Relative closeness to 1e-12 (absolute below 1e-300: both zero).
fn same(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1e-300)
}

/// The update counts a PBASC loop reports (`loops[].pbasc`), integers.
const PBASC_COUNTS: [&str; 5] = [
    "samples_sent",
    "samples_received",
    "replies_sent",
    "replies_applied",
    "null_packets",
];

#[test]
fn pbasc_control_gives_pbasc_nominal_tracking_errors_and_updates() {
    let (nom, nom_files) = crate::scenarios::run_bundled_with("pbasc_nominal", "", &[]);
    let (ctl, ctl_files) = crate::scenarios::run_bundled_with("pbasc_control", "", &[]);
    assert_eq!(ctl["kind"], "control");
    let lp = &ctl["loops"][0];
    assert_eq!(lp["name"], "arm");
    let pb = &lp["pbasc"];
    // Update counts: samples sent and replies applied, the same integers.
    for k in PBASC_COUNTS {
        assert!(nom[k].as_u64().is_some(), "{k}");
        assert_eq!(pb[k], nom[k], "{k}");
    }
    assert_eq!(lp["samples_sent"], nom["samples_sent"]);
    assert_eq!(lp["controls_applied"], nom["replies_applied"]);
    assert!(nom["samples_sent"].as_u64().unwrap() > 100);
    // Tracking errors per joint, against y_da and y_d, to 1e-12.
    for j in 0..4 {
        for which in ["tracking_error_vs_yda_rad", "tracking_error_vs_yd_rad"] {
            for stat in ["mean", "rms", "max"] {
                let a = nom["joints"][j][which][stat].as_f64().unwrap();
                let b = pb["joints"][j][which][stat].as_f64().unwrap();
                assert!(same(a, b), "joint {} {which}.{stat}: {a} vs {b}", j + 1);
            }
        }
    }
    assert!(
        nom["joints"][1]["tracking_error_vs_yda_rad"]["mean"]
            .as_f64()
            .unwrap()
            > 1e-3
    );
    assert_eq!(pb["energy"]["all_hold"], true);
    // The traces hold the same numbers, column by column (the control kind names them
    // `<loop>.y1`, `<loop>.r1`, ...).
    let (nh, nrows) = csv(&nom_files, "trace.csv");
    let (ch, crows) = csv(&ctl_files, "trace.csv");
    assert_eq!(nh.len(), ch.len());
    assert_eq!(&ch[..3], &["t", "arm.y1", "arm.r1"]);
    assert_eq!(nrows, crows);
    // ISE and IAE of each joint (e = y_d − q): the trapezoid rule over the trace's log grid,
    // computed here; and ISE = rms² · T of the log-grid statistics up to the end weights.
    let t = column(&ctl_files, "trace.csv", "t");
    for j in 1..=4 {
        let y = column(&ctl_files, "trace.csv", &format!("arm.y{j}"));
        let r = column(&ctl_files, "trace.csv", &format!("arm.r{j}"));
        let e: Vec<f64> = y.iter().zip(&r).map(|(y, r)| r - y).collect();
        let (mut ise, mut iae) = (0.0, 0.0);
        for k in 1..t.len() {
            let h = t[k] - t[k - 1];
            ise += h / 2.0 * (e[k - 1] * e[k - 1] + e[k] * e[k]);
            iae += h / 2.0 * (e[k - 1].abs() + e[k].abs());
        }
        let out = &lp["outputs"][j - 1];
        // The trace's decimal text rounds the values: 1e-9 relative.
        assert!(
            close(out["ise"].as_f64().unwrap(), ise, 1e-9, 1e-12),
            "ise {j}"
        );
        assert!(
            close(out["iae"].as_f64().unwrap(), iae, 1e-9, 1e-12),
            "iae {j}"
        );
    }
    // J = ∫ eᵀ I e dt: the sum of the ISEs.
    let ise_sum: f64 = (0..4)
        .map(|j| lp["outputs"][j]["ise"].as_f64().unwrap())
        .sum();
    assert!(same(lp["cost"]["integral"].as_f64().unwrap(), ise_sum));
}

const PBASC_LOOP: &str = r#"
[simulation]
kind = "control"
duration = "1 s"
[[loops]]
name = "arm"
[loops.plant]
kind = "urdf"
urdf = "ROBOT"
[loops.sampler]
kind = "gamma_d"
t_min = "10 ms"
t_max = "100 ms"
delta = "1 ms"
p = 0.5
[loops.controller]
kind = "pbasc"
k_c = 1.0
lambda_per_s = 10.0
"#;

#[test]
fn bad_pbasc_loops_exit_2_at_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let robot = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/robots/pbasc_arm.urdf");
    let good = PBASC_LOOP.replace("ROBOT", robot.to_str().unwrap());
    std::fs::write(d.join("good.toml"), &good).unwrap();
    crate::guard::kairos_bounded(d)
        .args(["check", "good.toml"])
        .assert()
        .success();
    // A pbasc controller on an LTI plant: no robot for Γ_d and the wave channel.
    let lti =
        "kind = \"lti\"\na = [[0.0, 1.0], [0.0, -1.0]]\nb = [[0.0], [1000.0]]\nc = [[1.0, 0.0]]";
    let on_lti = good.replace(
        &format!("kind = \"urdf\"\nurdf = \"{}\"", robot.to_str().unwrap()),
        lti,
    );
    bad(d, &on_lti, &["loops.0.controller", "urdf", "lti"]);
    // Γ_d with another controller.
    bad(
        d,
        &on_lti.replace(
            "kind = \"pbasc\"\nk_c = 1.0\nlambda_per_s = 10.0",
            "kind = \"state_feedback\"\nk = [[1.0]]",
        ),
        &["loops.0.controller.kind", "gamma_d", "pbasc"],
    );
    // An event-triggered sampler on the PBASC loop.
    bad(
        d,
        &good.replace(
            "kind = \"gamma_d\"\nt_min = \"10 ms\"\nt_max = \"100 ms\"\ndelta = \"1 ms\"\np = 0.5",
            "kind = \"event_triggered\"\nperiod = \"10 ms\"\nsigma = 0.1",
        ),
        &["loops.0.sampler.kind", "gamma_d", "periodic"],
    );
    bad(
        d,
        &good.replace("t_min = \"10 ms\"", "t_min = \"200 ms\""),
        &["loops.0.sampler.t_min", "T_max"],
    );
    bad(
        d,
        &good.replace("lambda_per_s = 10.0", "lambda_per_s = -1.0"),
        &["loops.0.controller.lambda_per_s", "positive"],
    );
    bad(
        d,
        &good.replace("k_c = 1.0", "k_c = [1.0, 1.0]"),
        &["loops.0.controller.k_c"],
    );
    bad(
        d,
        &good.replace(robot.to_str().unwrap(), "missing.urdf"),
        &["loops.0.plant.urdf", "does not exist"],
    );
    bad(
        d,
        &format!("{good}[[loops.reference]]\nkind = \"constant\"\nvalue = 0.0\n"),
        &["loops.0.reference", "4 joints"],
    );
    bad(
        d,
        &format!("{good}[loops.cost]\nq_x = [[1.0]]\n"),
        &["loops.0.cost.q_x", "urdf"],
    );
    bad(
        d,
        &format!("{good}[loops.cost]\nq_y = [[1.0]]\n"),
        &["loops.0.cost.q_y", "4x4"],
    );
    bad(
        d,
        &format!("{good}[loops.hold]\nkind = \"zoh\"\n"),
        &["loops.0.hold.kind", "vph"],
    );
    bad(
        d,
        &format!(
            "{good}{}",
            GOOD_LOOP
                .split("[[loops]]")
                .nth(1)
                .map(|l| format!("[[loops]]{l}"))
                .unwrap()
        ),
        &["loops", "only loop"],
    );
}

/// A run cut into slices (a progress bar, a sweep's ETA) is the same run: the network's
/// lookahead is bounded by the run's end, not by a slice's. 802.11b with CPUs, where the
/// lookahead does most of the work.
#[test]
fn a_run_cut_into_slices_gives_the_same_summary_and_files() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/dc_servo_wifi.toml");
    let l = kairos::scenario::load(&path, &[]).unwrap();
    let l = kairos::experiment::prepare(&l).unwrap();
    let run = |sliced: bool| {
        let opts = kairos::experiment::RunOptions {
            outputs: true,
            sim_progress: sliced.then(|| std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0))),
            ..Default::default()
        };
        let r = kairos::experiment::run(&l, &opts).unwrap();
        (r.summary, r.files)
    };
    let (a, b) = (run(false), run(true));
    assert_eq!(a.0["kernel"], b.0["kernel"]);
    assert_eq!(a, b);
}

#[test]
fn pbasc_control_with_node_cpus_gives_pbasc_nodes_run() {
    // pbasc_nodes' CPUs (clock drift, net_rx, a background load, execution times) on
    // pbasc_control's loop, written as this kind's [nodes."<node>"] tables; the random read
    // time is made constant on both sides (this kind names the task `arm.sampler`, so its
    // stream differs from kind = "pbasc"'s `sampler`).
    let read = r#"nodes.plant.sampler.read={ constant = "300 us" }"#;
    let (pb, pb_files) = crate::scenarios::run_bundled_with("pbasc_nodes", "", &[read]);
    let tables = r#"
[nodes.plant]
scheduler = { policy = "fixed_priority", preemptive = true }
context_switch = "20 us"
clock = { drift_ppb = 100000 }
net_rx = { constant = "30 us" }
sampler = { priority = 1, deadline = "5 ms", read = { constant = "300 us" }, send = { constant = "100 us" } }
[[nodes.plant.background]]
name = "load"
period = "4 ms"
priority = 0
segments = [ { exec = { constant = "1 ms" } } ]
[nodes.controller]
net_rx = { constant = "30 us" }
controller = { compute = { constant = "2 ms" }, send = { constant = "50 us" } }
"#;
    let (ctl, ctl_files) = crate::scenarios::run_bundled_with("pbasc_control", tables, &[]);
    let c = &ctl["loops"][0]["pbasc"];
    for k in PBASC_COUNTS {
        assert_eq!(c[k], pb[k], "{k}");
    }
    for j in 0..4 {
        for stat in ["mean", "rms", "max"] {
            let a = pb["joints"][j]["tracking_error_vs_yda_rad"][stat]
                .as_f64()
                .unwrap();
            let b = c["joints"][j]["tracking_error_vs_yda_rad"][stat]
                .as_f64()
                .unwrap();
            assert!(same(a, b), "joint {} {stat}: {a} vs {b}", j + 1);
        }
    }
    assert_eq!(c["energy"]["all_hold"], true);
    // The CPUs did the same work: the same schedule events, and the same figures in the
    // summary (tasks under this kind's names).
    for node in ["plant", "controller"] {
        let events = |files: &BTreeMap<String, Vec<u8>>| -> Vec<String> {
            csv(files, &format!("schedule_{node}.csv"))
                .1
                .iter()
                .map(|r| format!("{} {}", r[0], r[5]))
                .collect()
        };
        let (a, b) = (events(&pb_files), events(&ctl_files));
        assert!(a.len() > 1000, "{node}: {} events", a.len());
        assert_eq!(a, b, "{node}");
    }
    let (pt, ct) = (
        &pb["nodes"]["plant"]["tasks"]["sampler"],
        &ctl["nodes"]["plant"]["tasks"]["arm.sampler"],
    );
    assert_eq!(pt, ct);
    assert!(pt["jobs"].as_u64().unwrap() > 100);
}
