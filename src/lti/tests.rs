use super::*;

/// The slice kernels give nalgebra's `gemv` and `dot` bit for bit (the pinned outputs rely
/// on it), for every row count (the unrolled ones and the general one), with values
/// spanning many magnitudes so that a different order of additions would show.
#[test]
fn slice_kernels_equal_nalgebra_bit_for_bit() {
    let mut x: u64 = 0x2545_F491_4F6C_DD1D;
    let mut next = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let m = (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
        m * 10f64.powi((x % 13) as i32 - 6)
    };
    for rows in 0..10 {
        for cols in 0..11 {
            let a = DMatrix::from_fn(rows, cols, |_, _| next());
            let v = DVector::from_fn(cols, |_, _| next());
            let mut want = DVector::from_element(rows, f64::NAN);
            want.gemv(1.0, &a, &v, 0.0);
            let mut got = vec![f64::NAN; rows];
            mat_vec(&mut got, a.as_slice(), v.as_slice());
            let bits = |s: &[f64]| s.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&got), bits(want.as_slice()), "{rows} x {cols}");
            let w = DVector::from_fn(cols, |_, _| next());
            assert_eq!(
                dot(v.as_slice(), w.as_slice()).to_bits(),
                v.dot(&w).to_bits(),
                "dot of {cols}"
            );
        }
    }
}

#[test]
fn a_length_met_once_costs_no_exponential_of_its_own() {
    // 1000 different interval lengths (odd ns counts near 1 ms): only power-of-two steps
    // are computed (at most 64), never one per length; the state equals the closed form of
    // the free decay over their sum.
    let sys = Lti::new(
        DMatrix::from_element(1, 1, -2.0),
        DMatrix::from_element(1, 1, 1.0),
        DMatrix::from_element(1, 1, 1.0),
        None,
        None,
    )
    .unwrap();
    let q = QuadraticCost::new(&sys, Some(DMatrix::from_element(1, 1, 1.0)), None, None).unwrap();
    let mut p = LtiPlant::new(sys, DVector::from_element(1, 1.0), &[q]).unwrap();
    let mut total_ns = 0u64;
    let mut acc = [0.0];
    for i in 0..1000u64 {
        let ns = 1_000_000 + 2 * i + 1;
        total_ns += ns;
        p.advance(SimDuration::from_nanos(ns), &[0.0], &[], &[0.0], &mut acc);
    }
    // Each power of two costs Φ and one Van Loan weight: 2 per piece.
    assert!(p.exponentials() <= 2 * 64, "{}", p.exponentials());
    let t = total_ns as f64 * 1e-9;
    assert!(rel(p.state()[0], (-2.0 * t).exp()) < 1e-12);
    // ∫ e^{-4t} dt = (1 − e^{−4T}) / 4.
    assert!(rel(acc[0], (1.0 - (-4.0 * t).exp()) / 4.0) < 1e-12);
}

fn ms(v: u64) -> SimDuration {
    SimDuration::from_millis(v)
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

#[test]
fn a_first_order_plant_follows_its_closed_form_state_and_cost() {
    // x' = −α x + β u; x(h) = e^{−αh} x0 + β/α (1 − e^{−αh}) u.
    let (alpha, beta, q, rho, x0, u) = (3.0, 2.0, 5.0, 0.25, 1.5, -0.7);
    let sys = Lti::new(
        DMatrix::from_element(1, 1, -alpha),
        DMatrix::from_element(1, 1, beta),
        DMatrix::from_element(1, 1, 1.0),
        None,
        None,
    )
    .unwrap();
    let cost = QuadraticCost::new(
        &sys,
        Some(DMatrix::from_element(1, 1, q)),
        None,
        Some(DMatrix::from_element(1, 1, rho)),
    )
    .unwrap();
    let mut p = LtiPlant::new(sys, DVector::from_element(1, x0), &[cost]).unwrap();
    let h = 0.4;
    let mut acc = [0.0];
    p.advance(ms(400), &[u], &[], &[0.0], &mut acc);
    let j = acc[0];
    let e1 = (-alpha * h).exp();
    let xinf = beta * u / alpha;
    let want_x = e1 * x0 + xinf * (1.0 - e1);
    assert!(
        rel(p.state()[0], want_x) < 1e-13,
        "{} {want_x}",
        p.state()[0]
    );
    // ∫ x² = x∞² h + 2 x∞ (x0 − x∞)(1 − e^{−αh})/α + (x0 − x∞)²(1 − e^{−2αh})/(2α).
    let d = x0 - xinf;
    let int_x2 = xinf * xinf * h
        + 2.0 * xinf * d * (1.0 - e1) / alpha
        + d * d * (1.0 - e1 * e1) / (2.0 * alpha);
    let want_j = q * int_x2 + rho * u * u * h;
    assert!(rel(j, want_j) < 1e-12, "{j} {want_j}");
}

#[test]
fn the_dc_servo_moves_as_its_closed_form_zero_order_hold_model() {
    // G(s) = 1000/(s(s+1)): x1' = x2, x2' = −x2 + 1000 u.
    // Φ = [[1, 1 − e^{−h}], [0, e^{−h}]], Γ = 1000 [h − 1 + e^{−h}, 1 − e^{−h}]ᵀ.
    let sys = Lti::new(
        DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, -1.0]),
        DMatrix::from_row_slice(2, 1, &[0.0, 1000.0]),
        DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
        None,
        None,
    )
    .unwrap();
    let (x0, u) = ([0.3, -2.0], 0.01);
    let mut p = LtiPlant::new(sys, DVector::from_row_slice(&x0), &[]).unwrap();
    let h: f64 = 0.006;
    // The peek meets 6 ms first (power-of-two pieces), the advance second (its own step):
    // the same state to rounding.
    let peeked = p.peek(ms(6), &[u], &[]);
    p.advance(ms(6), &[u], &[], &[], &mut []);
    for i in 0..2 {
        assert!(
            rel(peeked[i], p.state()[i]) < 1e-14,
            "{peeked} {}",
            p.state()
        );
    }
    let eh = (-h).exp();
    let want = [
        x0[0] + (1.0 - eh) * x0[1] + 1000.0 * (h - 1.0 + eh) * u,
        eh * x0[1] + 1000.0 * (1.0 - eh) * u,
    ];
    for (i, w) in want.iter().enumerate() {
        assert!(rel(p.state()[i], *w) < 1e-12, "{i}: {} {w}", p.state()[i]);
    }
}

#[test]
fn intervals_compose_and_cost_adds_up() {
    // Φ(a)Φ(b) = Φ(a + b) and W splits additively along the trajectory: advancing 7 ms
    // then 5 ms equals advancing 12 ms, with a disturbance input and a reference held.
    let sys = Lti::new(
        DMatrix::from_row_slice(3, 3, &[0.0, 1.0, 0.0, -4.0, -0.4, 1.0, 0.0, 0.0, -2.0]),
        DMatrix::from_row_slice(3, 2, &[0.0, 0.0, 1.0, 0.5, 0.0, 2.0]),
        DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.0, 0.0, 0.0, 1.0]),
        Some(DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.1, 0.0])),
        Some(DMatrix::from_row_slice(3, 1, &[0.0, 1.0, 0.0])),
    )
    .unwrap();
    let cost = QuadraticCost::new(
        &sys,
        Some(DMatrix::from_row_slice(
            3,
            3,
            &[2.0, 0.5, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0, 0.1],
        )),
        Some(DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 3.0])),
        Some(DMatrix::from_row_slice(2, 2, &[0.01, 0.0, 0.0, 0.02])),
    )
    .unwrap();
    let x0 = DVector::from_row_slice(&[0.2, -0.1, 0.4]);
    let (u, w, r) = ([0.3, -0.2], [0.05], [1.0, -0.5]);
    let forms = [
        cost,
        QuadraticCost::output_error(&sys, 0),
        QuadraticCost::output_error(&sys, 1),
    ];
    let mut one = LtiPlant::new(sys.clone(), x0.clone(), &forms).unwrap();
    let mut j1 = [0.0; 3];
    one.advance(ms(12), &u, &w, &r, &mut j1);
    let mut two = LtiPlant::new(sys, x0, &forms).unwrap();
    let mut j2 = [0.0; 3];
    two.advance(ms(7), &u, &w, &r, &mut j2);
    two.advance(ms(5), &u, &w, &r, &mut j2);
    for i in 0..3 {
        assert!(rel(one.state()[i], two.state()[i]) < 1e-12);
        assert!(rel(j1[i], j2[i]) < 1e-12, "{j1:?} {j2:?}");
        assert!(j1[i] > 0.0);
    }
}

#[test]
fn the_cost_integral_matches_quadrature_of_the_exact_trajectory() {
    // An independent oracle: Simpson's rule on 2 000 panels of the integrand, with the
    // state at each node from x(t) = e^{At} x0 + ∫ e^{As} ds B u computed by a separate
    // exponential per node (not through the cached W).
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -9.0, -0.6]);
    let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
    let c = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
    let sys = Lti::new(a.clone(), b.clone(), c.clone(), None, None).unwrap();
    let qx = DMatrix::from_row_slice(2, 2, &[1.0, 0.2, 0.2, 0.5]);
    let qy = DMatrix::from_element(1, 1, 4.0);
    let rr = DMatrix::from_element(1, 1, 0.3);
    let cost =
        QuadraticCost::new(&sys, Some(qx.clone()), Some(qy.clone()), Some(rr.clone())).unwrap();
    let x0 = DVector::from_row_slice(&[1.0, -0.5]);
    let (u, r) = (0.7, 0.25);
    let ise = QuadraticCost::output_error(&sys, 0);
    let mut p = LtiPlant::new(sys, x0.clone(), &[cost, ise]).unwrap();
    let h = 0.8;
    let mut acc = [0.0; 2];
    p.advance(ms(800), &[u], &[], &[r], &mut acc);
    let j = acc[0];
    let state_at = |t: f64| {
        let mut f = DMatrix::zeros(3, 3);
        f.view_mut((0, 0), (2, 2)).copy_from(&a);
        f.view_mut((0, 2), (2, 1)).copy_from(&b);
        let e = (f * t).exp();
        e.view((0, 0), (2, 2)) * &x0 + e.view((0, 2), (2, 1)) * DVector::from_element(1, u)
    };
    let integrand = |t: f64| {
        let x = state_at(t);
        let e = r - (&c * &x)[0];
        (x.transpose() * &qx * &x)[(0, 0)] + qy[(0, 0)] * e * e + rr[(0, 0)] * u * u
    };
    let sq_err = |t: f64| (r - (&c * state_at(t))[0]).powi(2);
    let simpson = |f: &dyn Fn(f64) -> f64| {
        let panels = 2000;
        let dt = h / panels as f64;
        let mut s = f(0.0) + f(h);
        for k in 1..panels {
            s += f(k as f64 * dt) * if k % 2 == 1 { 4.0 } else { 2.0 };
        }
        s * dt / 3.0
    };
    let want = simpson(&integrand);
    assert!(rel(j, want) < 1e-10, "{j} {want}");
    let want_ise = simpson(&sq_err);
    assert!(rel(acc[1], want_ise) < 1e-10, "{} {want_ise}", acc[1]);
}

#[test]
fn repeated_interval_lengths_reuse_their_matrices() {
    let sys = Lti::new(
        DMatrix::from_element(1, 1, -1.0),
        DMatrix::from_element(1, 1, 1.0),
        DMatrix::from_element(1, 1, 1.0),
        None,
        None,
    )
    .unwrap();
    let mut p = LtiPlant::new(sys, DVector::from_element(1, 1.0), &[]).unwrap();
    // Round 1 meets each length first (its power-of-two pieces, at most 24 exponentials
    // each), round 2 computes each length's own step; then nothing more is computed.
    for _ in 0..2 {
        p.advance(ms(10), &[0.0], &[], &[], &mut []);
        p.advance(ms(3), &[0.0], &[], &[], &mut []);
    }
    let after_two = p.exponentials();
    assert!((2..=2 + 2 * 24).contains(&after_two), "{after_two}");
    for _ in 2..50 {
        p.advance(ms(10), &[0.0], &[], &[], &mut []);
        p.advance(ms(3), &[0.0], &[], &[], &mut []);
    }
    assert_eq!(p.exponentials(), after_two);
    // 50 x 13 ms of free decay from 1.
    assert!(rel(p.state()[0], (-0.65f64).exp()) < 1e-12);
}

#[test]
fn bad_shapes_and_weights_are_named() {
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, -1.0]);
    let b3 = DMatrix::from_row_slice(3, 1, &[0.0, 1.0, 2.0]);
    let c = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
    let e = Lti::new(a.clone(), b3, c.clone(), None, None).unwrap_err();
    assert!(
        matches!(
            e,
            LtiError::Shape {
                name: "b",
                rows: 3,
                ..
            }
        ),
        "{e}"
    );
    let ns = DMatrix::from_row_slice(2, 3, &[0.0; 6]);
    let e = Lti::new(ns, DMatrix::zeros(2, 1), c.clone(), None, None).unwrap_err();
    assert!(matches!(e, LtiError::Shape { name: "a", .. }), "{e}");
    let sys = Lti::new(a, DMatrix::from_row_slice(2, 1, &[0.0, 1.0]), c, None, None).unwrap();
    let asym = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.0, 1.0]);
    let e = QuadraticCost::new(&sys, Some(asym), None, None).unwrap_err();
    assert!(matches!(e, LtiError::NotPsd { name: "q_x", .. }), "{e}");
    let indefinite = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
    let e = QuadraticCost::new(&sys, Some(indefinite), None, None).unwrap_err();
    assert!(matches!(e, LtiError::NotPsd { name: "q_x", .. }), "{e}");
}

/// A plant of n states, m inputs, p disturbance inputs and q outputs with entries from `next`
/// (A stable enough for long horizons), with the loop cost and each output's squared error.
fn random_plant(
    (n, m, p, q): (usize, usize, usize, usize),
    next: &mut impl FnMut() -> f64,
) -> (Lti, Vec<QuadraticCost>) {
    let mut a = DMatrix::from_fn(n, n, |_, _| next());
    for i in 0..n {
        a[(i, i)] -= 2.0;
    }
    let sys = Lti::new(
        a,
        DMatrix::from_fn(n, m, |_, _| next()),
        DMatrix::from_fn(q, n, |_, _| next()),
        Some(DMatrix::from_fn(q, m, |_, _| next())),
        (p > 0).then(|| DMatrix::from_fn(n, p, |_, _| next())),
    )
    .unwrap();
    let qx = DMatrix::from_fn(n, n, |i, j| if i == j { 1.0 + i as f64 } else { 0.0 });
    let qy = DMatrix::from_fn(q, q, |i, j| if i == j { 2.0 } else { 0.0 });
    let rr = DMatrix::from_fn(m, m, |i, j| if i == j { 0.1 } else { 0.0 });
    let mut forms = vec![QuadraticCost::new(&sys, Some(qx), Some(qy), Some(rr)).unwrap()];
    forms.extend((0..q).map(|j| QuadraticCost::output_error(&sys, j)));
    (sys, forms)
}

/// `advance_with_errors` (its remembered-length path, its looked-up path, the pieces of a
/// length met once, odd lengths without a midpoint) gives the errors, integrals, state and
/// exponentials of the calls it stands for, to the last bit, for shapes with fixed-size
/// kernels and for shapes without; so does `output_extend`.
#[test]
fn advance_with_errors_equals_its_calls_bit_for_bit() {
    let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let lengths: Vec<u64> = [10_000_000u64; 4]
        .into_iter()
        .chain([3_000_001, 3_000_001, 10_000_000, 4_194_304, 4_194_304])
        .chain((0..20).map(|i| 1_000_000 + 7919 * i))
        .chain([10_000_000, 5_000_000, 10_000_000, 1, 2])
        .collect();
    for shape in [
        (1, 1, 0, 1),
        (2, 1, 0, 1),
        (2, 1, 1, 1),
        (4, 1, 0, 4),
        (3, 2, 1, 2),
    ] {
        let (n, m, p, q) = shape;
        let (sys, forms) = random_plant(shape, &mut next);
        let x0 = DVector::from_fn(n, |_, _| next());
        let mut fused = LtiPlant::new(sys.clone(), x0.clone(), &forms).unwrap();
        let mut calls = LtiPlant::new(sys.clone(), x0, &forms).unwrap();
        let (mut acc_f, mut acc_c) = (vec![0.0; forms.len()], vec![0.0; forms.len()]);
        let bits = |s: &[f64]| s.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        for (k, &ns) in lengths.iter().enumerate() {
            let u: Vec<f64> = (0..m).map(|_| next()).collect();
            let w: Vec<f64> = (0..p).map(|_| next()).collect();
            let r: Vec<f64> = (0..q).map(|_| next()).collect();
            let h = SimDuration::from_nanos(ns);
            let errors = |x: &DVector<f64>| {
                let y = sys.output(x, &DVector::from_column_slice(&u));
                r.iter()
                    .zip(y.iter())
                    .map(|(r, y)| (r - y).abs())
                    .collect::<Vec<_>>()
            };
            let e0 = errors(calls.state());
            let em =
                (ns % 2 == 0).then(|| errors(&calls.peek(SimDuration::from_nanos(ns / 2), &u, &w)));
            calls.advance(h, &u, &w, &r, &mut acc_c);
            let e1 = errors(calls.state());
            let mut e = [vec![f64::NAN; q], vec![f64::NAN; q], vec![f64::NAN; q]];
            let [f0, fm, f1] = &mut e;
            let mid = fused.advance_with_errors(h, (&u, &w, &r), &mut acc_f, [f0, fm, f1]);
            let at = format!("{shape:?}, interval {k} ({ns} ns)");
            assert_eq!(mid, em.is_some(), "{at}");
            assert_eq!(bits(&e[0]), bits(&e0), "{at}: start");
            if let Some(em) = em {
                assert_eq!(bits(&e[1]), bits(&em), "{at}: midpoint");
            }
            assert_eq!(bits(&e[2]), bits(&e1), "{at}: end");
            assert_eq!(bits(&acc_f), bits(&acc_c), "{at}: integrals");
            assert_eq!(
                bits(fused.state().as_slice()),
                bits(calls.state().as_slice()),
                "{at}: state"
            );
            assert_eq!(fused.exponentials(), calls.exponentials(), "{at}");
            let u_v = DVector::from_column_slice(&u);
            let mut y = Vec::new();
            fused.output_extend(&u, &mut y);
            assert_eq!(
                bits(&y),
                bits(sys.output(fused.state(), &u_v).as_slice()),
                "{at}"
            );
        }
    }
}

/// Plants sharing a [`StepMemo`] move and accrue exactly as a plant of their own does (same
/// bits, same exponential counts), whichever of them computed a length first; a plant of
/// another system, or of other forms, has another memo key.
#[test]
fn plants_sharing_a_memo_give_the_bits_of_a_plant_alone() {
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -9.0, -0.6]);
    let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
    let c = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
    let sys = Lti::new(a.clone(), b.clone(), c.clone(), None, None).unwrap();
    let qy = DMatrix::from_element(1, 1, 4.0);
    let cost = QuadraticCost::new(&sys, None, Some(qy), None).unwrap();
    let forms = [cost, QuadraticCost::output_error(&sys, 0)];
    let x0 = DVector::from_row_slice(&[1.0, -0.5]);
    let plant = || LtiPlant::new(sys.clone(), x0.clone(), &forms).unwrap();
    let memo = std::sync::Arc::new(StepMemo::default());
    let (mut alone, mut first, mut second) = (plant(), plant(), plant());
    first.share(memo.clone());
    second.share(memo.clone());
    // Lengths repeating, met once, and odd; `second` meets some only after `first` did.
    let lengths = [
        10_000_000u64,
        3_333_337,
        10_000_000,
        5_000_000,
        3_333_337,
        777,
        10_000_000,
    ];
    let mut accs = [[0.0; 2]; 3];
    for (k, &ns) in lengths.iter().enumerate() {
        let h = SimDuration::from_nanos(ns);
        let u = [0.1 * k as f64 - 0.2];
        alone.advance(h, &u, &[], &[0.5], &mut accs[0]);
        first.advance(h, &u, &[], &[0.5], &mut accs[1]);
        if k % 2 == 1 {
            second.advance(h, &u, &[], &[0.5], &mut accs[2]);
            second.advance(h, &u, &[], &[0.5], &mut accs[2]);
            alone.advance(h, &u, &[], &[0.5], &mut accs[0]);
            first.advance(h, &u, &[], &[0.5], &mut accs[1]);
        } else {
            second.advance(h, &u, &[], &[0.5], &mut accs[2]);
        }
    }
    // `second` advanced the same sequence in another interleaving with `first`.
    let bits = |p: &LtiPlant| p.state().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&first), bits(&alone));
    assert_eq!(bits(&second), bits(&alone));
    for acc in &accs[1..] {
        assert_eq!(acc.map(f64::to_bits), accs[0].map(f64::to_bits));
    }
    assert_eq!(first.exponentials(), alone.exponentials());
    assert_eq!(second.exponentials(), alone.exponentials());
    // Sharing plants hold the memo's matrices themselves, not copies; a plant alone its own.
    let ten_ms = |p: &LtiPlant| p.step_matrices(10_000_000).expect("10 ms is cached");
    assert!(std::sync::Arc::ptr_eq(&ten_ms(&first), &ten_ms(&second)));
    assert!(!std::sync::Arc::ptr_eq(&ten_ms(&first), &ten_ms(&alone)));
    let other = Lti::new(a * 2.0, b, c, None, None).unwrap();
    assert_ne!(StepMemo::key(&sys, &forms), StepMemo::key(&other, &forms));
    assert_ne!(
        StepMemo::key(&sys, &forms),
        StepMemo::key(&sys, &forms[..1])
    );
}
