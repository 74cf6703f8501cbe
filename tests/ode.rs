//! Integration tests: ode. Every reference is a closed-form solution or a textbook order of
//! convergence (Hairer, Nørsett & Wanner, Solving ODEs I, II.3 and II.6).

use kairos::ode::{
    DVector, Method, OdeError, OdeSystem, SegmentStats, Segmented, Workspace, integrate_segment,
};
use kairos::time::{SimDuration, SimTime};

/// x'' = -x as x0' = x1, x1' = -x0. From (1, 0): x0 = cos t, x1 = -sin t.
struct Oscillator;
impl OdeSystem for Oscillator {
    fn dim(&self) -> usize {
        2
    }
    fn rhs(&self, _t: f64, x: &DVector<f64>, dx: &mut DVector<f64>) {
        dx[0] = x[1];
        dx[1] = -x[0];
    }
}
fn osc_exact(t: f64) -> [f64; 2] {
    [t.cos(), -t.sin()]
}

/// x' = -k x. From 1: x = exp(-k t).
struct Decay {
    k_per_s: f64,
}
impl OdeSystem for Decay {
    fn dim(&self) -> usize {
        1
    }
    fn rhs(&self, _t: f64, x: &DVector<f64>, dx: &mut DVector<f64>) {
        dx[0] = -self.k_per_s * x[0];
    }
}

/// x' = cos t. From 0: x = sin t.
struct Forced;
impl OdeSystem for Forced {
    fn dim(&self) -> usize {
        1
    }
    fn rhs(&self, t: f64, _x: &DVector<f64>, dx: &mut DVector<f64>) {
        dx[0] = t.cos();
    }
}

/// x' = x^2. From 1: x = 1 / (1 - t), which escapes to infinity at t = 1.
struct Square;
impl OdeSystem for Square {
    fn dim(&self) -> usize {
        1
    }
    fn rhs(&self, _t: f64, x: &DVector<f64>, dx: &mut DVector<f64>) {
        dx[0] = x[0] * x[0];
    }
}

/// x' = -x before `t_bad_s`, NaN from then on (a model that breaks down).
struct NanAfter {
    t_bad_s: f64,
}
impl OdeSystem for NanAfter {
    fn dim(&self) -> usize {
        1
    }
    fn rhs(&self, t: f64, x: &DVector<f64>, dx: &mut DVector<f64>) {
        dx[0] = if t < self.t_bad_s { -x[0] } else { f64::NAN };
    }
}

/// x' = u, with u held constant between events.
struct Hold {
    u: f64,
}
impl OdeSystem for Hold {
    fn dim(&self) -> usize {
        1
    }
    fn rhs(&self, _t: f64, _x: &DVector<f64>, dx: &mut DVector<f64>) {
        dx[0] = self.u;
    }
}

fn dopri(tol: f64) -> Method {
    Method::Dopri5 {
        rtol: tol,
        atol: tol,
        h_max: None,
        h_init: None,
    }
}

fn rk4(step: SimDuration) -> Method {
    Method::Rk4 { step }
}

struct Run {
    x: DVector<f64>,
    stats: SegmentStats,
    samples: Vec<(f64, DVector<f64>)>,
}

fn run<S: OdeSystem>(sys: &S, m: &Method, x0: &[f64], t1: f64, samples: &[f64]) -> Run {
    let mut x = DVector::from_column_slice(x0);
    let mut ws = Workspace::new();
    let mut out = Vec::new();
    let stats = integrate_segment(sys, m, &mut ws, 0.0, t1, &mut x, samples, &mut |t, xs| {
        out.push((t, xs.clone()))
    })
    .unwrap();
    Run {
        x,
        stats,
        samples: out,
    }
}

fn no_log(_t: f64, _x: &DVector<f64>) {}

fn osc_error(x: &DVector<f64>, t: f64) -> f64 {
    let e = osc_exact(t);
    (x[0] - e[0]).abs().max((x[1] - e[1]).abs())
}

#[test]
fn rk4_global_error_falls_16x_when_the_step_halves() {
    // T = 6.4 s and steps 160, 80, 40 ms: whole numbers of nanoseconds and of steps.
    let t_end = 6.4;
    let errs: Vec<f64> = [160u64, 80, 40]
        .iter()
        .map(|&ms| {
            let r = run(
                &Oscillator,
                &rk4(SimDuration::from_millis(ms)),
                &[1.0, 0.0],
                t_end,
                &[],
            );
            assert_eq!(r.stats.steps, 6400 / ms);
            assert_eq!(r.stats.rhs_evals, 4 * r.stats.steps);
            osc_error(&r.x, t_end)
        })
        .collect();
    for w in errs.windows(2) {
        let ratio = w[0] / w[1];
        assert!(
            (14.4..=17.6).contains(&ratio),
            "errors {errs:?}, ratio {ratio}"
        );
    }
}

#[test]
fn rk4_hermite_samples_converge_at_fourth_order() {
    // Samples strictly inside steps: cubic Hermite error O(h^4) (plus RK4's own O(h^4)).
    let samples: Vec<f64> = (1..64).map(|i| i as f64 * 0.1 + 0.0123).collect();
    let errs: Vec<f64> = [160u64, 80, 40]
        .iter()
        .map(|&ms| {
            let r = run(
                &Oscillator,
                &rk4(SimDuration::from_millis(ms)),
                &[1.0, 0.0],
                6.4,
                &samples,
            );
            assert_eq!(r.samples.len(), samples.len());
            r.samples
                .iter()
                .map(|(t, x)| osc_error(x, *t))
                .fold(0.0, f64::max)
        })
        .collect();
    for w in errs.windows(2) {
        let ratio = w[0] / w[1];
        assert!(
            (14.4..=17.6).contains(&ratio),
            "errors {errs:?}, ratio {ratio}"
        );
    }
}

#[test]
fn dopri5_meets_the_requested_tolerance() {
    // Global error below 10 x tol (rtol = atol = tol) on three problems with closed forms.
    for tol in [1e-6, 1e-9] {
        let m = dopri(tol);
        let r = run(&Decay { k_per_s: 1.5 }, &m, &[1.0], 5.0, &[]);
        let e = (r.x[0] - (-1.5f64 * 5.0).exp()).abs();
        assert!(e < 10.0 * tol, "decay tol {tol}: error {e}");

        let r = run(&Oscillator, &m, &[1.0, 0.0], 10.0, &[]);
        let e = osc_error(&r.x, 10.0);
        assert!(e < 10.0 * tol, "oscillator tol {tol}: error {e}");

        let r = run(&Forced, &m, &[0.0], 10.0, &[]);
        let e = (r.x[0] - 10f64.sin()).abs();
        assert!(e < 10.0 * tol, "forced tol {tol}: error {e}");
    }
    // Tighter tolerance, fewer errors but more steps: the controller really adapts.
    let loose = run(&Oscillator, &dopri(1e-6), &[1.0, 0.0], 10.0, &[]);
    let tight = run(&Oscillator, &dopri(1e-9), &[1.0, 0.0], 10.0, &[]);
    assert!(tight.stats.steps > 3 * loose.stats.steps);
}

#[test]
fn dopri5_dense_output_matches_the_exact_solution_between_steps() {
    // The continuous extension is one order lower than the step (4 vs 5), so between steps the
    // error may exceed the grid error: bound 100 x tol rather than 10 x.
    let samples: Vec<f64> = (1..=997).map(|i| 10.0 * i as f64 / 997.0).collect();
    for tol in [1e-6, 1e-9] {
        let m = dopri(tol);
        let r = run(&Oscillator, &m, &[1.0, 0.0], 10.0, &samples);
        assert_eq!(r.samples.len(), samples.len());
        for ((t, x), s) in r.samples.iter().zip(&samples) {
            assert_eq!(t, s);
            let e = osc_error(x, *t);
            assert!(e < 100.0 * tol, "tol {tol}: error {e} at t = {t}");
        }
        // Far fewer steps than samples: the samples came from the interpolant.
        assert!(r.stats.steps * 3 < samples.len() as u64, "{:?}", r.stats);
        let r = run(&Forced, &m, &[0.0], 10.0, &samples);
        for (t, x) in &r.samples {
            let e = (x[0] - t.sin()).abs();
            assert!(e < 100.0 * tol, "forced tol {tol}: error {e} at t = {t}");
        }
    }
}

#[test]
fn sampling_never_changes_the_trajectory() {
    let samples: Vec<f64> = (1..=500).map(|i| i as f64 * 0.0123).collect();
    for m in [dopri(1e-8), rk4(SimDuration::from_millis(7))] {
        let with = run(&Oscillator, &m, &[1.0, 0.0], 6.15, &samples);
        let without = run(&Oscillator, &m, &[1.0, 0.0], 6.15, &[]);
        assert_eq!(with.x, without.x, "{m:?}");
        assert_eq!(with.stats.steps, without.stats.steps);
    }
}

/// Local error of one Dormand-Prince step of size h on x' = x from x(0) = 1, at θ = 0.37 (dense
/// output) and θ = 1 (the step itself).
fn one_step_errors(h: f64) -> (f64, f64) {
    struct Grow;
    impl OdeSystem for Grow {
        fn dim(&self) -> usize {
            1
        }
        fn rhs(&self, _t: f64, x: &DVector<f64>, dx: &mut DVector<f64>) {
            dx[0] = x[0];
        }
    }
    let d = SimDuration::from_secs_f64(h);
    let m = Method::Dopri5 {
        rtol: 1.0,
        atol: 1.0,
        h_max: Some(d),
        h_init: Some(d),
    };
    let r = run(&Grow, &m, &[1.0], h, &[0.37 * h]);
    assert_eq!(r.stats.steps, 1);
    let (ts, xs) = &r.samples[0];
    ((xs[0] - ts.exp()).abs(), (r.x[0] - h.exp()).abs())
}

#[test]
fn dopri5_local_errors_have_the_textbook_orders() {
    // Order-5 step: local error O(h^6), ratio 64 per halving. Order-4 continuous extension:
    // O(h^5), ratio 32 (HNW I, II.6). Both within 20 %.
    let hs = [0.1, 0.05, 0.025];
    let errs: Vec<(f64, f64)> = hs.iter().map(|&h| one_step_errors(h)).collect();
    for w in errs.windows(2) {
        let dense = w[0].0 / w[1].0;
        let step = w[0].1 / w[1].1;
        assert!(
            (25.6..=38.4).contains(&dense),
            "dense ratio {dense}: {errs:?}"
        );
        assert!((51.2..=76.8).contains(&step), "step ratio {step}: {errs:?}");
    }
}

#[test]
fn event_boundaries_with_unchanged_inputs_do_not_change_the_answer() {
    let bounds = [
        0.0, 0.013, 0.5, 0.5000001, 1.7, 2.0, 3.2, 5.0, 7.77, 9.999, 10.0,
    ];
    for (m, tol) in [
        (dopri(1e-9), 1e-9 * 100.0),
        (rk4(SimDuration::from_millis(1)), 1e-9),
    ] {
        let one = run(&Oscillator, &m, &[1.0, 0.0], 10.0, &[]);
        let mut x = DVector::from_column_slice(&[1.0, 0.0]);
        let mut ws = Workspace::new();
        for w in bounds.windows(2) {
            integrate_segment(
                &Oscillator,
                &m,
                &mut ws,
                w[0],
                w[1],
                &mut x,
                &[],
                &mut no_log,
            )
            .unwrap();
        }
        let diff = (&x - &one.x).amax();
        assert!(diff < tol, "{m:?}: {diff}");
        assert!(osc_error(&x, 10.0) < tol, "{m:?}");
    }
}

#[test]
fn the_step_hint_makes_short_segments_cost_one_step_each() {
    // 1000 segments of 1 ms; the accurate step for rtol 1e-8 on the oscillator is far longer,
    // so with the carried hint each segment is one accepted step: 7 rhs calls (k1 is
    // re-evaluated at each segment start because inputs may change there) plus one call of the
    // starting-step algorithm at the very first segment.
    let mut x = DVector::from_column_slice(&[1.0, 0.0]);
    let mut ws = Workspace::new();
    let mut total = SegmentStats::default();
    let segs = 1000u64;
    for i in 0..segs {
        let t0 = SimTime::from_nanos(i * 1_000_000).as_secs_f64();
        let t1 = SimTime::from_nanos((i + 1) * 1_000_000).as_secs_f64();
        total += integrate_segment(
            &Oscillator,
            &Method::default(),
            &mut ws,
            t0,
            t1,
            &mut x,
            &[],
            &mut no_log,
        )
        .unwrap();
    }
    assert_eq!(total.steps, segs);
    assert_eq!(total.rejected, 0);
    assert!(total.rhs_evals <= 7 * segs + 1, "{total:?}");
    assert!(ws.step_hint_s().unwrap() > 1e-3);
    assert!(osc_error(&x, 1.0) < 1e-7);
}

#[test]
fn segmented_log_instants_are_exact_multiples_of_the_period() {
    for period_ns in [1_000_000u64, 333_333] {
        let mut p = Segmented::new(
            Oscillator,
            DVector::from_column_slice(&[1.0, 0.0]),
            Method::default(),
            Some(SimDuration::from_nanos(period_ns)),
        );
        let mut times = Vec::new();
        let mut states = Vec::new();
        // Event instants: between samples, exactly on samples, repeated, a long gap.
        let events_ns = [
            0u64,
            0,
            250_000,
            1_000_000,
            1_000_000,
            2_999_999,
            3_000_000,
            3_000_001,
            3_333_333,
            10_000_000,
            57_123_457,
            100_000_000,
        ];
        for &ns in &events_ns {
            p.advance_to(SimTime::from_nanos(ns), &mut |t, x| {
                times.push(t);
                states.push(x.clone());
            })
            .unwrap();
            assert_eq!(p.time().as_nanos(), ns);
        }
        let n = 100_000_000 / period_ns + 1; // k = 0 ..= floor(100 ms / period)
        assert_eq!(times.len() as u64, n, "period {period_ns}");
        for (k, (t, x)) in times.iter().zip(&states).enumerate() {
            assert_eq!(SimTime::from_secs_f64(*t).as_nanos(), k as u64 * period_ns);
            assert!(osc_error(x, *t) < 1e-6, "at {t}");
        }
    }
}

#[test]
fn segmented_sample_at_an_event_sees_the_state_before_the_event() {
    // x' = u with u switching at events: x is piecewise linear, checked at every 1 ms sample.
    let mut p = Segmented::new(
        Hold { u: 0.0 },
        DVector::zeros(1),
        Method::default(),
        Some(SimDuration::from_millis(1)),
    );
    let mut log: Vec<(u64, f64)> = Vec::new();
    let mut rec = |t: f64, x: &DVector<f64>| log.push((SimTime::from_secs_f64(t).as_nanos(), x[0]));
    // u = 0 on [0, 2 ms), 1 on [2 ms, 3.5 ms), -2 on [3.5 ms, 6 ms].
    for (ns, u_after) in [(2_000_000u64, 1.0), (3_500_000, -2.0), (6_000_000, -2.0)] {
        p.advance_to(SimTime::from_nanos(ns), &mut rec).unwrap();
        p.system_mut().u = u_after;
    }
    let exact = |ms: f64| {
        if ms <= 2.0 {
            0.0
        } else if ms <= 3.5 {
            (ms - 2.0) * 1e-3
        } else {
            1.5e-3 - 2.0 * (ms - 3.5) * 1e-3
        }
    };
    assert_eq!(log.len(), 7);
    for (k, (ns, x)) in log.iter().enumerate() {
        assert_eq!(*ns, k as u64 * 1_000_000);
        assert!(
            (x - exact(k as f64)).abs() < 1e-15,
            "{k} ms: {x} vs {}",
            exact(k as f64)
        );
    }
    assert_eq!(log[2].1, 0.0); // at the 2 ms event: before u changed
}

#[test]
fn segmented_state_jumps_and_input_changes_apply_from_the_event_on() {
    // Decay from 1 for 1 s, jump x to 2, then decay at a doubled rate: x(t) = 2 e^{-2 (t-1)}.
    let mut p = Segmented::new(
        Decay { k_per_s: 1.0 },
        DVector::from_element(1, 1.0),
        dopri(1e-10),
        None,
    );
    p.advance_to(SimTime::from_nanos(1_000_000_000), &mut no_log)
        .unwrap();
    assert!((p.state()[0] - (-1f64).exp()).abs() < 1e-8);
    p.state_mut()[0] = 2.0;
    p.system_mut().k_per_s = 2.0;
    p.advance_to(SimTime::from_nanos(1_500_000_000), &mut no_log)
        .unwrap();
    assert!((p.state()[0] - 2.0 * (-1f64).exp()).abs() < 1e-8);
    assert!(p.stats().steps > 0);
}

#[test]
fn finite_time_blow_up_is_an_error_near_the_escape_time() {
    for m in [dopri(1e-8), Method::default()] {
        let mut x = DVector::from_element(1, 1.0);
        let err = integrate_segment(
            &Square,
            &m,
            &mut Workspace::new(),
            0.0,
            2.0,
            &mut x,
            &[],
            &mut no_log,
        )
        .unwrap_err();
        let t_s = match err {
            OdeError::NonFinite { t_s } | OdeError::StepSizeUnderflow { t_s, .. } => t_s,
            e => panic!("unexpected {e:?}"),
        };
        assert!((t_s - 1.0).abs() < 1e-6, "{err}");
        // Near the singularity the problem is ill-conditioned (the numerical escape time is
        // off by ~ tol), so only check that the state left behind is finite and huge.
        assert!(x[0].is_finite() && x[0] > 1e5, "last state {}", x[0]);
    }
    // RK4 at 1 ms cannot follow the escape; its numerical solution overflows within a few
    // steps once h x = O(1), i.e. within ~10 ms of t = 1.
    let mut x = DVector::from_element(1, 1.0);
    let m = rk4(SimDuration::from_millis(1));
    let err = integrate_segment(
        &Square,
        &m,
        &mut Workspace::new(),
        0.0,
        2.0,
        &mut x,
        &[],
        &mut no_log,
    )
    .unwrap_err();
    match err {
        OdeError::NonFinite { t_s } => assert!((t_s - 1.0).abs() < 0.01, "{err}"),
        e => panic!("unexpected {e:?}"),
    }
    assert!(x[0].is_finite());
}

#[test]
fn a_nan_derivative_is_reported_at_the_right_time() {
    let sys = NanAfter { t_bad_s: 0.5 };
    let mut x = DVector::from_element(1, 1.0);
    let err = integrate_segment(
        &sys,
        &Method::default(),
        &mut Workspace::new(),
        0.0,
        1.0,
        &mut x,
        &[],
        &mut no_log,
    )
    .unwrap_err();
    match err {
        OdeError::NonFinite { t_s } => assert!((t_s - 0.5).abs() < 1e-9 && t_s < 0.5, "{t_s}"),
        e => panic!("unexpected {e:?}"),
    }
    assert!((x[0] - (-0.5f64).exp()).abs() < 1e-7);

    // RK4 (10 ms steps): the step [0.49, 0.5] evaluates f at 0.5; the last finite state is 0.49.
    let mut x = DVector::from_element(1, 1.0);
    let m = rk4(SimDuration::from_millis(10));
    let err = integrate_segment(
        &sys,
        &m,
        &mut Workspace::new(),
        0.0,
        1.0,
        &mut x,
        &[],
        &mut no_log,
    )
    .unwrap_err();
    match err {
        OdeError::NonFinite { t_s } => assert!((t_s - 0.49).abs() < 1e-12, "{t_s}"),
        e => panic!("unexpected {e:?}"),
    }

    // NaN already at the segment start.
    let mut x = DVector::from_element(1, 1.0);
    let err = integrate_segment(
        &sys,
        &Method::default(),
        &mut Workspace::new(),
        0.7,
        1.0,
        &mut x,
        &[],
        &mut no_log,
    )
    .unwrap_err();
    assert_eq!(err, OdeError::NonFinite { t_s: 0.7 });
    assert!(err.to_string().contains("cannot continue"));
}

#[test]
fn too_many_steps_stops_with_the_last_accepted_state() {
    let mut x = DVector::from_column_slice(&[1.0, 0.0]);
    let mut ws = Workspace::new();
    ws.max_steps = 20;
    let err = integrate_segment(
        &Oscillator,
        &dopri(1e-8),
        &mut ws,
        0.0,
        100.0,
        &mut x,
        &[],
        &mut no_log,
    )
    .unwrap_err();
    let OdeError::TooManySteps { t_s } = err else {
        panic!("unexpected {err:?}")
    };
    assert!(t_s > 0.0 && t_s < 100.0);
    assert!(osc_error(&x, t_s) < 1e-6);
}

#[test]
fn segmented_is_poisoned_after_a_numerical_failure() {
    let mut p = Segmented::new(
        Square,
        DVector::from_element(1, 1.0),
        Method::default(),
        None,
    );
    let e1 = p
        .advance_to(SimTime::from_nanos(2_000_000_000), &mut no_log)
        .unwrap_err();
    assert_eq!(p.time(), SimTime::ZERO);
    assert_eq!(p.error(), Some(&e1));
    let e2 = p
        .advance_to(SimTime::from_nanos(3_000_000_000), &mut no_log)
        .unwrap_err();
    assert_eq!(e1, e2);
}

#[test]
fn a_zero_length_segment_is_a_no_op() {
    let mut x = DVector::from_column_slice(&[0.3, -0.7]);
    let mut ws = Workspace::new();
    integrate_segment(
        &Oscillator,
        &Method::default(),
        &mut ws,
        0.0,
        0.25,
        &mut x,
        &[],
        &mut no_log,
    )
    .unwrap();
    let (x_before, hint_before) = (x.clone(), ws.step_hint_s());
    let mut calls = 0;
    for m in [Method::default(), rk4(SimDuration::from_millis(1))] {
        let s = integrate_segment(
            &Oscillator,
            &m,
            &mut ws,
            0.25,
            0.25,
            &mut x,
            &[],
            &mut |_, _| calls += 1,
        )
        .unwrap();
        assert_eq!(s, SegmentStats::default());
    }
    assert_eq!(x, x_before);
    assert_eq!(ws.step_hint_s(), hint_before);
    assert_eq!(calls, 0);

    // Segmented: a repeated instant emits nothing and does no work.
    let mut p = Segmented::new(
        Oscillator,
        x_before.clone(),
        Method::default(),
        Some(SimDuration::from_millis(1)),
    );
    let mut n = 0;
    p.advance_to(SimTime::from_nanos(5_000_000), &mut |_, _| n += 1)
        .unwrap();
    let (stats, state) = (p.stats(), p.state().clone());
    p.advance_to(SimTime::from_nanos(5_000_000), &mut |_, _| n += 1)
        .unwrap();
    assert_eq!(n, 6);
    assert_eq!(p.stats(), stats);
    assert_eq!(p.state(), &state);
}

#[test]
fn invalid_arguments_are_errors_that_change_nothing() {
    let mut x = DVector::from_column_slice(&[1.0, 0.0]);
    let mut ws = Workspace::new();
    let m = Method::default();
    let bad: [(f64, f64, Vec<f64>); 5] = [
        (1.0, 0.5, vec![]),
        (0.0, f64::NAN, vec![]),
        (0.0, 1.0, vec![0.5, 0.5]),
        (0.0, 1.0, vec![0.0]),
        (0.0, 1.0, vec![1.5]),
    ];
    for (t0, t1, s) in bad {
        let e = integrate_segment(&Oscillator, &m, &mut ws, t0, t1, &mut x, &s, &mut no_log)
            .unwrap_err();
        assert!(matches!(e, OdeError::InvalidSegment { .. }), "{e:?}");
    }
    let mut short = DVector::from_element(1, 1.0);
    let e = integrate_segment(
        &Oscillator,
        &m,
        &mut ws,
        0.0,
        1.0,
        &mut short,
        &[],
        &mut no_log,
    )
    .unwrap_err();
    assert!(matches!(e, OdeError::InvalidSegment { .. }));
    assert_eq!(x, DVector::from_column_slice(&[1.0, 0.0]));

    // advance_to into the past is refused without poisoning.
    let mut p = Segmented::new(Oscillator, x.clone(), m, Some(SimDuration::from_millis(1)));
    p.advance_to(SimTime::from_nanos(2_000_000), &mut no_log)
        .unwrap();
    assert!(
        p.advance_to(SimTime::from_nanos(1_000_000), &mut no_log)
            .is_err()
    );
    assert!(p.error().is_none());
    let mut n = 0;
    p.advance_to(SimTime::from_nanos(3_000_000), &mut |_, _| n += 1)
        .unwrap();
    assert_eq!(n, 1);

    // A zero log period is reported, not looped on.
    let mut p = Segmented::new(Oscillator, x, Method::default(), Some(SimDuration::ZERO));
    assert!(p.advance_to(SimTime::from_nanos(1), &mut no_log).is_err());
}

// ---------------------------------------------------------------------------------------------
// Method::Rosenbrock (ROS34PW2, Rang & Angermann 2005): order 3, L-stable, W-method.

fn ros(tol: f64) -> Method {
    Method::Rosenbrock {
        rtol: tol,
        atol: tol,
        h_max: None,
        h_init: None,
    }
}

/// Fixed steps of `h` through the public API: an absolute tolerance so loose that every step is
/// accepted and the controller, capped by h_max, never changes the step.
fn ros_fixed(h: SimDuration) -> Method {
    Method::Rosenbrock {
        rtol: 0.0,
        atol: 1e30,
        h_max: Some(h),
        h_init: Some(h),
    }
}

/// x' = -x^2. From 1: x = 1 / (1 + t). Nonlinear: the Jacobian -2x changes along the solution,
/// while the method reuses the one of the segment start (a W-method keeps its order).
struct Riccati;
impl OdeSystem for Riccati {
    fn dim(&self) -> usize {
        1
    }
    fn rhs(&self, _t: f64, x: &DVector<f64>, dx: &mut DVector<f64>) {
        dx[0] = -x[0] * x[0];
    }
}

/// x' = A x with A = V diag(-1, -10 000) V^-1, V = [[1, 1], [1, -1]]. From (1, 0):
/// x = 0.5 e^{-t} (1, 1) + 0.5 e^{-10^4 t} (1, -1).
struct StiffLinear;
const STIFF_L1: f64 = -1.0;
const STIFF_L2: f64 = -10_000.0;
impl OdeSystem for StiffLinear {
    fn dim(&self) -> usize {
        2
    }
    fn rhs(&self, _t: f64, x: &DVector<f64>, dx: &mut DVector<f64>) {
        let (s, d) = (0.5 * (STIFF_L1 + STIFF_L2), 0.5 * (STIFF_L1 - STIFF_L2));
        dx[0] = s * x[0] + d * x[1];
        dx[1] = d * x[0] + s * x[1];
    }
}
fn stiff_exact(t: f64) -> [f64; 2] {
    let (a, b) = (0.5 * (STIFF_L1 * t).exp(), 0.5 * (STIFF_L2 * t).exp());
    [a + b, a - b]
}

/// Van der Pol in the singular-perturbation scaling of Hairer & Wanner II (section IV.1,
/// (1.5')): y1' = y2, y2' = ((1 - y1^2) y2 - y1) / ε, ε = 1e-6 (μ = 1000 after rescaling time).
struct VanDerPol {
    eps: f64,
}
impl OdeSystem for VanDerPol {
    fn dim(&self) -> usize {
        2
    }
    fn rhs(&self, _t: f64, x: &DVector<f64>, dx: &mut DVector<f64>) {
        dx[0] = x[1];
        dx[1] = ((1.0 - x[0] * x[0]) * x[1] - x[0]) / self.eps;
    }
}

#[test]
fn rosenbrock_global_error_falls_8x_when_the_step_halves() {
    // Order 3: the global error falls by 2^3 per halving. Steps 1/32 .. 1/256 s (whole ns).
    let steps_ns = [31_250_000u64, 15_625_000, 7_812_500, 3_906_250];
    let t_end = 2.0;
    type Case<'a> = (&'a str, Box<dyn Fn(&Method) -> f64>);
    let cases: Vec<Case> = vec![
        (
            "oscillator",
            Box::new(move |m: &Method| {
                osc_error(&run(&Oscillator, m, &[1.0, 0.0], t_end, &[]).x, t_end)
            }),
        ),
        (
            "riccati (stale Jacobian)",
            Box::new(move |m: &Method| {
                (run(&Riccati, m, &[1.0], t_end, &[]).x[0] - 1.0 / (1.0 + t_end)).abs()
            }),
        ),
        (
            "forced (f_t term)",
            Box::new(move |m: &Method| {
                (run(&Forced, m, &[0.0], t_end, &[]).x[0] - t_end.sin()).abs()
            }),
        ),
    ];
    for (name, err_of) in &cases {
        let errs: Vec<f64> = steps_ns
            .iter()
            .map(|&ns| {
                let m = ros_fixed(SimDuration::from_nanos(ns));
                let r = run(&Oscillator, &m, &[1.0, 0.0], t_end, &[]);
                assert_eq!(r.stats.steps, 2_000_000_000 / ns, "{name}");
                assert_eq!(r.stats.rejected, 0);
                err_of(&m)
            })
            .collect();
        for w in errs.windows(2) {
            let ratio = w[0] / w[1];
            assert!(
                (6.8..=9.2).contains(&ratio),
                "{name}: errors {errs:?}, ratio {ratio}"
            );
        }
    }
}

#[test]
fn rosenbrock_meets_the_requested_tolerance() {
    // Global error below 10 x tol (rtol = atol = tol) on problems with closed forms.
    for tol in [1e-5, 1e-8] {
        let m = ros(tol);
        let r = run(&Decay { k_per_s: 1.5 }, &m, &[1.0], 5.0, &[]);
        let e = (r.x[0] - (-1.5f64 * 5.0).exp()).abs();
        assert!(e < 10.0 * tol, "decay tol {tol}: error {e}");

        let r = run(&Oscillator, &m, &[1.0, 0.0], 10.0, &[]);
        let e = osc_error(&r.x, 10.0);
        assert!(e < 10.0 * tol, "oscillator tol {tol}: error {e}");

        let r = run(&Forced, &m, &[0.0], 10.0, &[]);
        let e = (r.x[0] - 10f64.sin()).abs();
        assert!(e < 10.0 * tol, "forced tol {tol}: error {e}");
    }
    let loose = run(&Oscillator, &ros(1e-5), &[1.0, 0.0], 10.0, &[]);
    let tight = run(&Oscillator, &ros(1e-8), &[1.0, 0.0], 10.0, &[]);
    assert!(tight.stats.steps > 5 * loose.stats.steps);
}

#[test]
fn rosenbrock_is_not_stability_limited_on_a_stiff_linear_system() {
    // Eigenvalues -1 and -10 000: an explicit method needs h < 3.3e-4 s for stability over
    // the whole interval; an L-stable one only resolves the initial layer. At tight tolerances
    // (1e-8) the order-3 method becomes accuracy-limited and the advantage shrinks (~10x), so
    // the step-count comparison is made at 1e-4 and 1e-6.
    let samples: Vec<f64> = (1..=200).map(|i| i as f64 * 0.01).collect();
    for tol in [1e-4, 1e-6, 1e-8] {
        let r = run(&StiffLinear, &ros(tol), &[1.0, 0.0], 2.0, &samples);
        let ex = stiff_exact(2.0);
        let e = (r.x[0] - ex[0]).abs().max((r.x[1] - ex[1]).abs());
        assert!(e < 10.0 * tol, "tol {tol}: error {e}");
        for (t, x) in &r.samples {
            let ex = stiff_exact(*t);
            let e = (x[0] - ex[0]).abs().max((x[1] - ex[1]).abs());
            assert!(e < 100.0 * tol, "tol {tol}: sample error {e} at {t}");
        }
        if tol < 1e-7 {
            continue;
        }
        let d = run(&StiffLinear, &dopri(tol), &[1.0, 0.0], 2.0, &[]);
        assert!(
            r.stats.steps * 20 < d.stats.steps,
            "rosenbrock {:?} vs dopri5 {:?}",
            r.stats,
            d.stats
        );
    }
}

#[test]
fn rosenbrock_integrates_stiff_van_der_pol_in_hundreds_of_steps() {
    // HW II, IV.1: ε = 1e-6, y(0) = (2, -0.66); the solution creeps along the slow manifold and
    // jumps near t = 0.8. Reference: Dopri5 at tight tolerance (stability-limited, ~10^6 steps).
    let sys = VanDerPol { eps: 1e-6 };
    let x0 = [2.0, -0.66];
    // An order-3 method is meant for moderate tolerances: 1e-4 here.
    let tol = 1e-4;
    let r = run(&sys, &ros(tol), &x0, 1.0, &[]);
    assert!(r.stats.steps < 1000, "{:?}", r.stats);
    let d = run(&sys, &dopri(1e-10), &x0, 1.0, &[]);
    assert!(d.stats.steps > 100 * r.stats.steps, "{:?}", d.stats);
    // Past the jump: y1(1) on the lower branch of the slow manifold.
    assert!(d.x[0] < -1.0, "{}", d.x[0]);
    let e = (r.x[0] - d.x[0]).abs();
    assert!(
        e < 10.0 * tol,
        "y1(1): rosenbrock {} vs dopri5 {}",
        r.x[0],
        d.x[0]
    );
}

#[test]
fn rosenbrock_segments_with_unchanged_inputs_and_dense_output_agree() {
    let bounds = [
        0.0, 0.013, 0.5, 0.5000001, 1.7, 2.0, 3.2, 5.0, 7.77, 9.999, 10.0,
    ];
    let tol = 1e-9;
    let m = ros(tol);
    let one = run(&Oscillator, &m, &[1.0, 0.0], 10.0, &[]);
    let mut x = DVector::from_column_slice(&[1.0, 0.0]);
    let mut ws = Workspace::new();
    for w in bounds.windows(2) {
        integrate_segment(
            &Oscillator,
            &m,
            &mut ws,
            w[0],
            w[1],
            &mut x,
            &[],
            &mut no_log,
        )
        .unwrap();
    }
    let diff = (&x - &one.x).amax();
    assert!(diff < 100.0 * tol, "{diff}");
    assert!(osc_error(&x, 10.0) < 100.0 * tol);

    // Dense output (cubic Hermite, order 3) between steps, and samples never cut steps.
    let samples: Vec<f64> = (1..=997).map(|i| 10.0 * i as f64 / 997.0).collect();
    for tol in [1e-6, 1e-9] {
        let with = run(&Oscillator, &ros(tol), &[1.0, 0.0], 10.0, &samples);
        let without = run(&Oscillator, &ros(tol), &[1.0, 0.0], 10.0, &[]);
        assert_eq!(with.x, without.x);
        assert_eq!(with.samples.len(), samples.len());
        for ((t, x), s) in with.samples.iter().zip(&samples) {
            assert_eq!(t, s);
            let e = osc_error(x, *t);
            assert!(e < 100.0 * tol, "tol {tol}: error {e} at t = {t}");
        }
    }

    // Segmented: a sample at an event sees the state before the event.
    let mut plant = Segmented::new(
        Hold { u: 1.0 },
        DVector::zeros(1),
        ros(1e-8),
        Some(SimDuration::from_millis(1)),
    );
    let mut log = Vec::new();
    plant
        .advance_to(SimTime::from_nanos(3_000_000), &mut |t, x| {
            log.push((t, x[0]))
        })
        .unwrap();
    plant.system_mut().u = -2.0;
    plant
        .advance_to(SimTime::from_nanos(5_000_000), &mut |t, x| {
            log.push((t, x[0]))
        })
        .unwrap();
    assert_eq!(log.len(), 6);
    for (t, x) in &log {
        let want = if *t <= 0.003 {
            *t
        } else {
            0.003 - 2.0 * (t - 0.003)
        };
        assert!((x - want).abs() < 1e-12, "{t}: {x} vs {want}");
    }
}

#[test]
fn rosenbrock_reports_a_nan_derivative_at_the_right_time() {
    let sys = NanAfter { t_bad_s: 0.5 };
    let mut x = DVector::from_element(1, 1.0);
    let err = integrate_segment(
        &sys,
        &ros(1e-8),
        &mut Workspace::new(),
        0.0,
        1.0,
        &mut x,
        &[],
        &mut no_log,
    )
    .unwrap_err();
    match err {
        OdeError::NonFinite { t_s } => assert!((t_s - 0.5).abs() < 1e-9 && t_s < 0.5, "{t_s}"),
        e => panic!("unexpected {e:?}"),
    }
    assert!((x[0] - (-0.5f64).exp()).abs() < 1e-6, "{}", x[0]);

    // NaN already at the segment start.
    let mut x = DVector::from_element(1, 1.0);
    let err = integrate_segment(
        &sys,
        &ros(1e-8),
        &mut Workspace::new(),
        0.7,
        1.0,
        &mut x,
        &[],
        &mut no_log,
    )
    .unwrap_err();
    assert_eq!(err, OdeError::NonFinite { t_s: 0.7 });
}

/// StiffLinear plus a quadrature x₂' = x₀², which the right-hand side never reads:
/// ∫₀ᵗ (a + b)² with a = ½e^{λ₁s}, b = ½e^{λ₂s}. `declare` sets `coupled_dim` to 2. A held
/// input `u` (0 for the closed form) is added to x₀' and x₂': the shape of the PBASC loop.
struct StiffWithQuadrature {
    declare: bool,
    u: f64,
}
impl OdeSystem for StiffWithQuadrature {
    fn dim(&self) -> usize {
        3
    }
    fn rhs(&self, t: f64, x: &DVector<f64>, dx: &mut DVector<f64>) {
        StiffLinear.rhs(t, &DVector::from_column_slice(&x.as_slice()[..2]), dx);
        dx[0] += self.u;
        dx[2] = x[0] * x[0] + self.u;
    }
    fn coupled_dim(&self) -> usize {
        if self.declare { 2 } else { 3 }
    }
}
fn quadrature_exact(t: f64) -> f64 {
    let term = |rate: f64, c: f64| c * ((rate * t).exp() - 1.0) / rate;
    term(2.0 * STIFF_L1, 0.25) + term(STIFF_L1 + STIFF_L2, 0.5) + term(2.0 * STIFF_L2, 0.25)
}

/// Declaring the quadrature (`OdeSystem::coupled_dim`) skips its Jacobian column and solves the
/// block-triangular system: the same accuracy against the closed form, fewer `rhs` calls; and a
/// Jacobian kept across segments still meets the tolerance when an input-free segment boundary
/// falls every 10 ms.
#[test]
fn rosenbrock_quadrature_states_cost_no_jacobian_column() {
    let tol = 1e-8;
    let t_end = 1.0;
    let mut rhs_calls = Vec::new();
    for declare in [false, true] {
        let sys = StiffWithQuadrature { declare, u: 0.0 };
        let r = run(&sys, &ros(tol), &[1.0, 0.0, 0.0], t_end, &[]);
        let [x0, x1] = stiff_exact(t_end);
        let q = quadrature_exact(t_end);
        assert!((r.x[0] - x0).abs() < 100.0 * tol, "declare={declare}: x0");
        assert!((r.x[1] - x1).abs() < 100.0 * tol, "declare={declare}: x1");
        assert!(
            (r.x[2] - q).abs() < 100.0 * tol * (1.0 + q),
            "declare={declare}: quadrature"
        );
        rhs_calls.push(r.stats.rhs_evals);
        // The same problem cut into 100 segments, one Workspace: J is reused across them.
        let mut seg = Segmented::new(sys, DVector::from_vec(vec![1.0, 0.0, 0.0]), ros(tol), None);
        for k in 1..=100u64 {
            seg.advance_to(SimTime::from_nanos(k * 10_000_000), &mut no_log)
                .unwrap();
        }
        let x = seg.state();
        assert!((x[0] - x0).abs() < 100.0 * tol && (x[2] - q).abs() < 100.0 * tol * (1.0 + q));
    }
    assert!(
        rhs_calls[1] < rhs_calls[0],
        "declared quadrature: {} rhs calls, undeclared {}",
        rhs_calls[1],
        rhs_calls[0]
    );
}

/// `Segmented` starts a Rosenbrock segment from the right-hand side the previous one ended
/// with when nothing it reads changed (no `system_mut`, the coupled state untouched); every
/// other boundary recomputes it. Checked against the same segments integrated by direct
/// `integrate_segment` calls, which always recompute: the states agree bit for bit at every
/// boundary, across input changes, jumps of a coupled state and quadrature restarts, and the
/// `rhs` count is lower by exactly the number of boundaries with nothing changed.
#[test]
fn segmented_reuses_the_end_rhs_only_while_inputs_and_coupled_state_are_unchanged() {
    let m = ros(1e-8);
    let segs = 120u64;
    // Boundary k (start of segment k): the input changes where k % 7 == 3, x₀ jumps where
    // k % 11 == 5, the quadrature restarts everywhere (as the VPS does at every sample).
    let u_at = |k: u64| 0.1 * (k / 7) as f64;
    let (changes, jumps) = (|k: u64| k % 7 == 3, |k: u64| k % 11 == 5);
    let x0 = DVector::from_vec(vec![1.0, 0.0, 0.0]);
    let mut seg = Segmented::new(
        StiffWithQuadrature {
            declare: true,
            u: 0.0,
        },
        x0.clone(),
        m.clone(),
        None,
    );
    let (mut sys, mut x, mut ws) = (
        StiffWithQuadrature {
            declare: true,
            u: 0.0,
        },
        x0,
        Workspace::new(),
    );
    let mut direct = SegmentStats::default();
    let mut unchanged_boundaries = 0;
    for k in 0..segs {
        if k > 0 {
            if changes(k) {
                seg.system_mut().u = u_at(k);
                sys.u = u_at(k);
            }
            if jumps(k) {
                seg.state_mut()[0] += 0.25;
                x[0] += 0.25;
            }
            if !changes(k) && !jumps(k) {
                unchanged_boundaries += 1;
            }
            seg.state_mut()[2] = 0.0;
            x[2] = 0.0;
        }
        let t1 = SimTime::from_nanos((k + 1) * 8_000_000);
        seg.advance_to(t1, &mut no_log).unwrap();
        direct += integrate_segment(
            &sys,
            &m,
            &mut ws,
            SimTime::from_nanos(k * 8_000_000).as_secs_f64(),
            t1.as_secs_f64(),
            &mut x,
            &[],
            &mut no_log,
        )
        .unwrap();
        let same = seg
            .state()
            .iter()
            .zip(x.iter())
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "segment {k}: {:?} vs {:?}", seg.state(), x);
    }
    assert!(unchanged_boundaries > 80, "{unchanged_boundaries}");
    let s = seg.stats();
    assert_eq!((s.steps, s.rejected), (direct.steps, direct.rejected));
    assert_eq!(s.rhs_evals + unchanged_boundaries, direct.rhs_evals);
    // `system_mut` alone (the value as it was) also recomputes: the segment then costs what
    // the direct call costs.
    let (t0, t1) = (
        SimTime::from_nanos(segs * 8_000_000),
        SimTime::from_nanos((segs + 1) * 8_000_000),
    );
    let before = seg.stats().rhs_evals;
    seg.system_mut();
    seg.advance_to(t1, &mut no_log).unwrap();
    let d = integrate_segment(
        &sys,
        &m,
        &mut ws,
        t0.as_secs_f64(),
        t1.as_secs_f64(),
        &mut x,
        &[],
        &mut no_log,
    )
    .unwrap();
    assert_eq!(seg.stats().rhs_evals - before, d.rhs_evals);
}
