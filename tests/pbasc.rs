//! Integration tests: the PBASC control components (`kairos::control`). Every expected value is
//! a closed form, a hand computation or an identity of the paper; nothing is copied from a run.

use kairos::control::closed_form::{self, BiasSteps, ScalarLoop};
use kairos::control::controller::{BiasSchedule, NetworkedController};
use kairos::control::energy::{EnergyMonitor, EnergyTolerance, IntervalQuadrature};
use kairos::control::local::LocalController;
use kairos::control::packet::{
    HoldConfig, MissingReply, PlantReceiver, ReplyOutcome, ReplyTiming, SeqFilter,
};
use kairos::control::scattering::Scattering;
use kairos::control::trajectory::{JointTrajectories, Trajectory, TrajectorySample};
use kairos::control::trigger::{
    Comparison, Fsp, GammaD, GammaDParams, RhoSpec, SamplingPolicy, decay_rate,
};
use kairos::control::vps;
use kairos::time::{SimDuration, SimTime};
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

const MS: SimDuration = SimDuration::from_millis(1);

fn paper_params() -> GammaDParams {
    GammaDParams {
        t_min: SimDuration::from_millis(10),
        t_max: SimDuration::from_millis(100),
        delta: MS,
        rho: RhoSpec::default(),
        comparison: Comparison::default(),
    }
}

fn v1(x: f64) -> DVector<f64> {
    DVector::from_element(1, x)
}

// ---------------------------------------------------------------------------------------------
// VPS (25), VPH (26) and the monitors (22)-(24)
// ---------------------------------------------------------------------------------------------

/// A cubic `c0 + c1 tau + c2 tau^2 + c3 tau^3` on `[0, T]`: exact integrals of `u` and `u^2`.
fn poly_integrals(c: &[f64; 4], t: f64) -> (f64, f64) {
    let int_u: f64 = (0..4)
        .map(|k| c[k] * t.powi(k as i32 + 1) / (k as f64 + 1.0))
        .sum();
    let mut int_u2 = 0.0;
    for k in 0..4 {
        for l in 0..4 {
            int_u2 += c[k] * c[l] * t.powi((k + l) as i32 + 1) / ((k + l) as f64 + 1.0);
        }
    }
    (int_u, int_u2)
}

/// Feeds a VPS/VPH pair with piecewise-cubic `u_p` (per interval, per component) and held
/// values `v`, with the given sampler; returns the report.
fn run_sampler(
    intervals_ms: &[u64],
    coeffs: &[Vec<[f64; 4]>],
    held: &[Vec<f64>],
    sampler: impl Fn(&DVector<f64>, SimDuration, SimDuration) -> DVector<f64>,
) -> kairos::control::energy::EnergyReport {
    let m = coeffs[0].len();
    let mut mon = EnergyMonitor::new(m, EnergyTolerance::default());
    let mut t = SimTime::ZERO;
    let ti = |i: usize| MS * intervals_ms[i];
    mon.on_sample(t, None, &vps::first_sample(m), ti(0));
    mon.hold_changed(t, &DVector::from_vec(held[0].clone()));
    for i in 1..intervals_ms.len() {
        // Interval i-1 = [t_{i-1}, t_i] ends now.
        let tp = ti(i - 1);
        let mut integral = DVector::zeros(m);
        let mut q = IntervalQuadrature::default();
        for j in 0..m {
            let (iu, iu2) = poly_integrals(&coeffs[i - 1][j], tp.as_secs_f64());
            integral[j] = iu;
            q.up_sq += iu2;
        }
        let v = DVector::from_vec(held[i - 1].clone());
        q.vcd_sq = tp.as_secs_f64() * v.norm_squared();
        t += tp;
        let u = sampler(&integral, tp, ti(i));
        mon.on_sample(t, Some(q), &u, ti(i));
        mon.hold_changed(t, &DVector::from_vec(held[i].clone()));
    }
    mon.report()
}

/// Interval lengths (ms), cubic coefficients per interval and joint, held values per interval.
type SamplerInputs = (Vec<u64>, Vec<Vec<[f64; 4]>>, Vec<Vec<f64>>);

fn sampler_inputs() -> impl Strategy<Value = SamplerInputs> {
    (1usize..4, 2usize..40).prop_flat_map(|(m, n)| {
        (
            prop::collection::vec(1u64..=100, n),
            prop::collection::vec(
                prop::collection::vec(prop::array::uniform4(-50.0f64..50.0), m),
                n,
            ),
            prop::collection::vec(prop::collection::vec(-5.0f64..5.0, m), n),
        )
    })
}

proptest! {
    /// (23), (24) and (22) hold for the VPS (25) and VPH (26) on random signals and random
    /// interval sequences; with VPS even the sample at t_N is paid for by [0, t_N].
    #[test]
    fn vps_vph_satisfy_22_23_24((ints, coeffs, held) in sampler_inputs()) {
        let r = run_sampler(&ints, &coeffs, &held, |i, tp, tn| vps::sample(i, tp, tn).unwrap());
        prop_assert!(r.holds_23, "(23): {} < {}", r.lhs_23, r.rhs_23);
        prop_assert!(r.holds_24, "(24): {} < {}", r.lhs_24, r.rhs_24);
        prop_assert!(r.holds_22, "(22): {} < {}", r.lhs_22, r.rhs_22);
        prop_assert!(EnergyTolerance::default().geq(r.lhs_23, r.rhs_23 + r.pending_sample_23));
        // (24) with VPH is an equality.
        prop_assert!((r.lhs_24 - r.rhs_24).abs() <= 1e-9 * r.lhs_24.max(1e-300));
        prop_assert_eq!(r.intervals, ints.len() as u64 - 1);
    }

    /// (17): `s^T z = 1/2 (u_p^T u_p - v_cd^T v_cd)` for the plant-side scattering (18).
    #[test]
    fn scattering_identity_17(b in 0.01f64..100.0, s in prop::collection::vec(-10.0f64..10.0, 4),
                              v in prop::collection::vec(-10.0f64..10.0, 4)) {
        let w = Scattering::new(b).unwrap();
        let (s, v) = (DVector::from_vec(s), DVector::from_vec(v));
        let (z, u_p) = w.plant(&s, &v);
        let lhs = 0.5 * (u_p.norm_squared() - v.norm_squared());
        prop_assert!((lhs - s.dot(&z)).abs() <= 1e-10 * (1.0 + lhs.abs()));
        // (18) itself: both waves from (s, z).
        let k = (2.0 * b).sqrt();
        prop_assert!(((&s * b + &z) / k - &u_p).amax() < 1e-10);
        prop_assert!(((&s * b - &z) / k - &v).amax() < 1e-10);
        let mut f_p = DVector::zeros(4);
        w.plant_input_into(&s, &v, None, &mut f_p);
        prop_assert!((f_p + z).amax() < 1e-12);
    }

    /// The controller solves (20)+(27) consistently: (19), (20) and (27) all hold.
    #[test]
    fn controller_solves_the_loop(b in 0.05f64..20.0, k in prop::collection::vec(0.05f64..20.0, 3),
                                  lam in prop::collection::vec(0.1f64..50.0, 3),
                                  u in prop::collection::vec(-10.0f64..10.0, 3),
                                  r in prop::collection::vec(-2.0f64..2.0, 3)) {
        let (k, lam) = (DVector::from_vec(k), DVector::from_vec(lam));
        let h = NetworkedController::new(b, k.clone(), lam.clone()).unwrap();
        let (u, r) = (DVector::from_vec(u), DVector::from_vec(r));
        let rep = h.reply(&u, &r);
        let sq = (2.0 * b).sqrt();
        // (20)
        prop_assert!(((&rep.s_c * b + &rep.z_c) / sq - &u).amax() < 1e-9);
        prop_assert!(((&rep.s_c * b - &rep.z_c) / sq - &rep.v_c).amax() < 1e-9);
        // (27)
        let z27 = k.component_mul(&(&rep.s_c - lam.component_mul(&r)));
        prop_assert!((&z27 - &rep.z_c).amax() < 1e-9 * (1.0 + z27.amax()));
        // (19)
        let lhs = 0.5 * (u.norm_squared() - rep.v_c.norm_squared());
        prop_assert!((lhs - rep.z_c.dot(&rep.s_c)).abs() < 1e-8 * (1.0 + lhs.abs()));
    }

    /// With `K_c = b I` the reply is `sqrt(b/2) Lambda r_c`, whatever `u_pd` is.
    #[test]
    fn kc_equal_b_makes_reply_independent_of_upd(b in 0.05f64..20.0,
                                                 lam in prop::collection::vec(0.1f64..50.0, 4),
                                                 u1 in prop::collection::vec(-100.0f64..100.0, 4),
                                                 u2 in prop::collection::vec(-100.0f64..100.0, 4),
                                                 r in prop::collection::vec(-2.0f64..2.0, 4)) {
        let lam = DVector::from_vec(lam);
        let h = NetworkedController::new(b, DVector::from_element(4, b), lam.clone()).unwrap();
        let r = DVector::from_vec(r);
        let a = h.reply(&DVector::from_vec(u1), &r).v_c;
        let c = h.reply(&DVector::from_vec(u2), &r).v_c;
        let expect = lam.component_mul(&r) * (b / 2.0).sqrt();
        prop_assert!((&a - &expect).amax() < 1e-9 * (1.0 + expect.amax()));
        prop_assert!((&c - &expect).amax() < 1e-9 * (1.0 + expect.amax()));
    }

    /// `Gamma_d` (15)-(16): T_i in [T_min, T_max], on the Delta grid, and the recorded h_d is
    /// <= the threshold for every c <= n_i and above it at n_i + 1 when n_i < N_max.
    #[test]
    fn gamma_d_decision_is_consistent(
        m in 1usize..4,
        e in prop::collection::vec(-1.0f64..1.0, 4),
        s in prop::collection::vec(-10.0f64..10.0, 4),
        lam in prop::collection::vec(0.5f64..30.0, 4),
        frac in 0.05f64..0.95,
        literal in any::<bool>(),
        shared in any::<bool>(),
    ) {
        // `shared`: one Λ for every joint, as in the paper (`decide` evaluates its
        // exponentials once per run of equal values).
        let lam = DVector::from_fn(m, |j, _| if shared { lam[0] } else { lam[j] });
        let mut params = paper_params();
        params.rho = RhoSpec::FractionOfRho0(frac);
        if literal { params.comparison = Comparison::Literal; }
        let g = GammaD::new(DMatrix::identity(m, m) * 0.5, lam.clone(), params).unwrap();
        let (e, s) = (DVector::from_vec(e[..m].to_vec()), DVector::from_vec(s[..m].to_vec()));
        let d = g.evaluate(&e, &s);
        let t = g.next_interval(&e, &s);
        prop_assert_eq!(t, d.interval);
        prop_assert!(t >= params.t_min && t <= params.t_max);
        prop_assert_eq!(t.as_nanos() % MS.as_nanos(), 0);
        prop_assert_eq!(t, MS * d.n_i.max(10));
        prop_assert!(d.n_i <= g.n_max());
        for c in 0..=d.n_i as usize {
            prop_assert!(d.h_values[c] <= d.threshold);
        }
        if d.n_i < g.n_max() {
            prop_assert_eq!(d.h_values.len(), d.n_i as usize + 2);
            prop_assert!(d.h_values[d.n_i as usize + 1] > d.threshold);
        }
        // The recorded h_d agrees with an independent evaluation of (13) at every grid point.
        for (c, &h) in d.h_values.iter().enumerate() {
            let tau = c as f64 * 1e-3;
            let mut v = 0.0;
            let mut v0 = 0.0;
            for j in 0..m {
                let ej = s[j] / lam[j] + (e[j] - s[j] / lam[j]) * (-lam[j] * tau).exp();
                v += 0.5 * ej * ej;
                v0 += 0.5 * e[j] * e[j];
            }
            let h_ref = v - v0 * (-g.rho() * tau).exp();
            prop_assert!((h - h_ref).abs() <= 1e-12 * (1.0 + v0), "c = {}: {} vs {}", c, h, h_ref);
        }
    }

    /// rho_0 for diagonal Lambda and P = p I is 2 min(lambda).
    #[test]
    fn rho0_for_scaled_identity(p in 0.01f64..100.0, lam in prop::collection::vec(0.1f64..100.0, 1..6)) {
        let n = lam.len();
        let min = lam.iter().cloned().fold(f64::INFINITY, f64::min);
        let r = decay_rate(&(DMatrix::identity(n, n) * p), &DVector::from_vec(lam)).unwrap();
        prop_assert!((r - 2.0 * min).abs() < 1e-9 * min);
    }
}

/// The monitor detects an energy-creating sampler: the interval *mean* `1/T_{i-1} \int u_p`
/// weighted by a growing `T_i` violates (23).
#[test]
fn monitor_detects_energy_creating_sampler() {
    let ints = [10u64, 20, 30, 40, 50, 60];
    let coeffs = vec![vec![[1.0, 0.0, 0.0, 0.0]]; ints.len()];
    let held = vec![vec![0.0]; ints.len()];
    let mean = |i: &DVector<f64>, tp: SimDuration, _tn: SimDuration| i / tp.as_secs_f64();
    let r = run_sampler(&ints, &coeffs, &held, mean);
    // By hand: lhs = \int_0^{t_5} 1 = 0.15 s; rhs = \sum_{i=1}^{4} T_i * 1 = 0.02+0.03+0.04+0.05.
    assert!((r.lhs_23 - 0.15).abs() < 1e-12);
    assert!((r.rhs_23 - 0.14).abs() < 1e-12);
    assert!(r.holds_23, "with the horizon slack it still holds here");
    // Longer: the mean sampler's rhs grows by T_i, the lhs by T_{i-1}; with growing intervals
    // rhs - lhs = \sum (T_i - T_{i-1}) - T_0 - T_{N-1} ... take a steeper sequence.
    let ints = [1u64, 10, 100, 100];
    let coeffs = vec![vec![[1.0, 0.0, 0.0, 0.0]]; ints.len()];
    let held = vec![vec![0.0]; ints.len()];
    let r = run_sampler(&ints, &coeffs, &held, mean);
    // lhs = 0.001 + 0.010 + 0.100 = 0.111; rhs = T_1 + T_2 = 0.010 + 0.100 ... plus
    // sample 3 pending. rhs_23 = 0.11 <= 0.111 holds; the pending sample (0.1) breaks the
    // stronger VPS property lhs >= rhs + pending.
    assert!((r.rhs_23 + r.pending_sample_23 - 0.21).abs() < 1e-12);
    assert!(!EnergyTolerance::default().geq(r.lhs_23, r.rhs_23 + r.pending_sample_23));
    // And a scaling error (sample = \int / T_{i-1} * 2) breaks (23) outright.
    let double =
        |i: &DVector<f64>, tp: SimDuration, tn: SimDuration| vps::sample(i, tp, tn).unwrap() * 2.0;
    let ints = [10u64; 8];
    let coeffs = vec![vec![[1.0, 0.0, 0.0, 0.0]]; 8];
    let held = vec![vec![0.0]; 8];
    let r = run_sampler(&ints, &coeffs, &held, double);
    assert!(!r.holds_23 && !r.holds_22, "{} vs {}", r.lhs_23, r.rhs_23);
}

/// The monitor detects a hold whose quadrature does not match what was held (24).
#[test]
fn monitor_detects_hold_mismatch() {
    let mut mon = EnergyMonitor::new(1, EnergyTolerance::default());
    let t = SimDuration::from_millis(10);
    mon.on_sample(SimTime::ZERO, None, &v1(0.0), t);
    mon.hold_changed(SimTime::ZERO, &v1(1.0));
    // The ODE integrated v_cd = 1.5 instead of the held 1.
    mon.on_sample(
        SimTime::ZERO + t,
        Some(IntervalQuadrature {
            up_sq: 0.0,
            vcd_sq: 0.01 * 2.25,
        }),
        &v1(0.0),
        t,
    );
    let r = mon.report();
    assert!(!r.holds_24 && (r.lhs_24 - 0.01).abs() < 1e-15);
}

// ---------------------------------------------------------------------------------------------
// Gamma_d hand cases
// ---------------------------------------------------------------------------------------------

/// Scalar system, lambda = 10, P = 0.5, rho = rho_0 / 2 = 10. With e0 = 1 and
/// s = sigma lambda e0 the prediction is e(tau) = sigma + (1 - sigma) x, x = exp(-10 tau), and
/// h <= 0 iff |e(tau)| <= exp(-5 tau), i.e. with y = sqrt(x): (1 - sigma) y^2 - y + sigma <= 0,
/// whose roots are y = 1 and y = sigma / (1 - sigma). Choose sigma so that the crossing is at
/// tau* = 42.5 ms: then n_i = 42 and T_i = 42 ms.
#[test]
fn gamma_d_scalar_hand_case() {
    let mut params = paper_params();
    params.comparison = Comparison::Literal;
    let g = GammaD::new(DMatrix::from_element(1, 1, 0.5), v1(10.0), params).unwrap();
    assert!((g.rho() - 10.0).abs() < 1e-12);
    let ystar = (-5.0f64 * 0.0425).exp();
    let sigma = ystar / (1.0 + ystar);
    let d = g.evaluate(&v1(1.0), &v1(sigma * 10.0));
    assert_eq!(d.n_i, 42);
    assert_eq!(d.interval, SimDuration::from_millis(42));
    let h = |tau: f64| {
        let e = sigma + (1.0 - sigma) * (-10.0 * tau).exp();
        0.5 * e * e - 0.5 * (-10.0 * tau).exp()
    };
    assert!(h(0.042) < 0.0 && h(0.043) > 0.0);
    assert!((d.h_values[42] - h(0.042)).abs() < 1e-15 && (d.h_values[43] - h(0.043)).abs() < 1e-15);
    // Crossing below T_min (tau* = 4.5 ms): n_i = 4 but T_i = T_min.
    let ystar = (-5.0f64 * 0.0045).exp();
    let sigma = ystar / (1.0 + ystar);
    let d = g.evaluate(&v1(1.0), &v1(sigma * 10.0));
    assert_eq!((d.n_i, d.interval), (4, SimDuration::from_millis(10)));
    // sigma = 0.1: crossing at tau* = 0.2 ln 9 = 0.44 s > T_max: n_i = N_max.
    let d = g.evaluate(&v1(1.0), &v1(1.0));
    assert_eq!((d.n_i, d.interval), (100, SimDuration::from_millis(100)));
    // sigma >= 1/2: violated at once.
    assert_eq!(
        g.next_interval(&v1(1.0), &v1(5.0)),
        SimDuration::from_millis(10)
    );
    // Fsp is the baseline.
    let f = Fsp::new(SimDuration::from_millis(10)).unwrap();
    assert_eq!(
        f.next_interval(&v1(3.0), &v1(-2.0)),
        SimDuration::from_millis(10)
    );
    assert!(Fsp::new(SimDuration::ZERO).is_err());
}

/// e(t_i) = 0: with s = 0 every h_d is 0 (T_max); with s != 0 the literal rule gives T_min; at
/// the noise floor (s = 1e-9) the dead-band gives T_max while the literal rule still says T_min.
#[test]
fn gamma_d_at_zero_error() {
    let lit = GammaD::new(
        DMatrix::from_element(1, 1, 0.5),
        v1(10.0),
        GammaDParams {
            comparison: Comparison::Literal,
            ..paper_params()
        },
    )
    .unwrap();
    let db = GammaD::new(DMatrix::from_element(1, 1, 0.5), v1(10.0), paper_params()).unwrap();
    let (z, tmin, tmax) = (
        v1(0.0),
        SimDuration::from_millis(10),
        SimDuration::from_millis(100),
    );
    for g in [&lit, &db] {
        assert_eq!(g.next_interval(&z, &z), tmax);
        // The paper's start: at rest on y_d(0), s = -y_d'(0) = -0.5 * 2 pi / 5.
        assert_eq!(g.next_interval(&z, &v1(-0.2 * std::f64::consts::PI)), tmin);
    }
    assert_eq!(lit.next_interval(&z, &v1(1e-9)), tmin);
    assert_eq!(db.next_interval(&z, &v1(1e-9)), tmax);
    // V(e(Delta)) at the paper's start is far above the default dead-band abs = 1e-12.
    let d = db.evaluate(&z, &v1(-0.2 * std::f64::consts::PI));
    assert!(d.h_values[1] > 1e-8);
}

/// rho_0 for a non-diagonal P, by hand: P = [[1, .5], [.5, 1]], Lambda = diag(1, 2).
/// Lambda P + P Lambda = [[2, 1.5], [1.5, 4]]; det(A - mu P) = 0.75 mu^2 - 4.5 mu + 5.75,
/// so mu_min = 3 - sqrt(9 - 23/3).
#[test]
fn rho0_non_diagonal_hand_case() {
    let p = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.5, 1.0]);
    let lam = DVector::from_vec(vec![1.0, 2.0]);
    let r = decay_rate(&p, &lam).unwrap();
    let expect = 3.0 - (9.0f64 - 23.0 / 3.0).sqrt();
    assert!((r - expect).abs() < 1e-12, "{r} vs {expect}");
    // Not SPD / not symmetric: errors, not panics.
    assert!(decay_rate(&DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]), &lam).is_err());
    assert!(decay_rate(&DMatrix::from_row_slice(2, 2, &[1.0, 0.1, 0.0, 1.0]), &lam).is_err());
}

#[test]
fn gamma_d_rejects_bad_parameters() {
    let p = DMatrix::from_element(1, 1, 0.5);
    let bad = |params: GammaDParams| GammaD::new(p.clone(), v1(10.0), params).is_err();
    assert!(bad(GammaDParams {
        rho: RhoSpec::AbsolutePerS(20.0),
        ..paper_params()
    }));
    assert!(bad(GammaDParams {
        rho: RhoSpec::AbsolutePerS(0.0),
        ..paper_params()
    }));
    assert!(bad(GammaDParams {
        rho: RhoSpec::FractionOfRho0(1.0),
        ..paper_params()
    }));
    assert!(bad(GammaDParams {
        t_min: SimDuration::from_micros(10_500),
        ..paper_params()
    }));
    assert!(bad(GammaDParams {
        t_min: SimDuration::ZERO,
        ..paper_params()
    }));
    assert!(bad(GammaDParams {
        t_min: SimDuration::from_millis(200),
        ..paper_params()
    }));
    assert!(GammaD::new(p.clone(), v1(-1.0), paper_params()).is_err());
    let parsed: GammaDParams = toml::from_str(
        "t_min = \"10 ms\"\nt_max = \"0.1 s\"\ndelta = \"1 ms\"\nrho = { absolute_per_s = 5.0 }\n\
         comparison = { kind = \"dead_band\", abs = 1e-10, rel = 0.0 }\n",
    )
    .unwrap();
    assert_eq!(parsed.rho, RhoSpec::AbsolutePerS(5.0));
    assert!(
        toml::from_str::<GammaDParams>(
            "t_min = \"10 ms\"\nt_max = \"0.1 s\"\ndelta = \"1 ms\"\nn = 3\n"
        )
        .is_err()
    );
}

// ---------------------------------------------------------------------------------------------
// Scattering round trip in the continuous-sampling limit
// ---------------------------------------------------------------------------------------------

/// Ideal link, continuous sampling: the controller sees `u_pd = u_p`. If the plant holds the
/// controller's own reply, the plant's `z` equals the controller's `z_c` and `s_c = s`.
#[test]
fn continuous_limit_z_equals_zc() {
    for (b, k) in [(1.0, 1.0), (2.0, 0.5), (0.3, 4.0)] {
        let lam = DVector::from_vec(vec![10.0, 3.0]);
        let kc = DVector::from_element(2, k);
        let h = NetworkedController::new(b, kc.clone(), lam.clone()).unwrap();
        let w = Scattering::new(b).unwrap();
        let s = DVector::from_vec(vec![0.7, -1.3]);
        let r = DVector::from_vec(vec![0.2, 0.9]);
        // The consistent fixed point: z_c = K_c (s - Lambda r), v = (b s - z_c)/sqrt(2b).
        let zc = kc.component_mul(&(&s - lam.component_mul(&r)));
        let v = (&s * b - &zc) / (2.0 * b).sqrt();
        let (z, u_p) = w.plant(&s, &v);
        let rep = h.reply(&u_p, &r);
        assert!((&z - &zc).amax() < 1e-12 && (&rep.z_c - &zc).amax() < 1e-12);
        assert!((&rep.s_c - &s).amax() < 1e-12 && (&rep.v_c - &v).amax() < 1e-12);
    }
}

// ---------------------------------------------------------------------------------------------
// Closed form
// ---------------------------------------------------------------------------------------------

fn paper_steps() -> BiasSteps {
    BiasSteps::new(vec![(3.0, 0.9), (10.0, 0.0)]).unwrap()
}

/// The closed form satisfies its ODEs (central differences), is continuous at the switches,
/// and the equal-rate case (m = b / lambda) is the limit of nearby rates.
#[test]
fn closed_form_satisfies_its_odes() {
    let steps = paper_steps();
    for m in [0.02, 0.1, 0.5, 0.1 * (1.0 + 1e-7)] {
        let p = ScalarLoop::new(10.0, 1.0, m, 0.0, -0.2 * std::f64::consts::PI).unwrap();
        let h = 1e-6;
        for t in [0.013, 0.5, 2.9, 3.4, 7.77, 10.2, 15.0] {
            let (e, s) = closed_form::tracking_error(t, &p, &steps);
            let (ep, sp) = closed_form::tracking_error(t + h, &p, &steps);
            let (em, sm) = closed_form::tracking_error(t - h, &p, &steps);
            let r = steps.at(t);
            let de = (ep - em) / (2.0 * h);
            let ds = (sp - sm) / (2.0 * h);
            assert!(
                (de - (-10.0 * e + s)).abs() < 1e-6 * (1.0 + s.abs()),
                "e' at {t}, m {m}"
            );
            assert!(
                (m * ds - (-s + 10.0 * r)).abs() < 1e-5 * (1.0 + s.abs()),
                "s' at {t}, m {m}"
            );
        }
        for tk in [3.0, 10.0] {
            let (a, b) = (
                closed_form::tracking_error(tk - 1e-12, &p, &steps),
                closed_form::tracking_error(tk, &p, &steps),
            );
            assert!(
                (a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9,
                "jump at {tk}"
            );
        }
        // Settled on y_d + r_c before the bias ends, back on y_d at the end.
        let (e, s) = closed_form::tracking_error(9.999, &p, &steps);
        assert!((e - 0.9).abs() < 1e-6 && (s - 9.0).abs() < 1e-4);
        assert!(closed_form::tracking_error(20.0, &p, &steps).0.abs() < 1e-6);
    }
    let eq = ScalarLoop::new(10.0, 1.0, 0.1, 0.0, -0.6).unwrap();
    for dm in [1e-6, -1e-6] {
        let near = ScalarLoop::new(10.0, 1.0, 0.1 * (1.0 + dm), 0.0, -0.6).unwrap();
        for t in [0.05, 0.3, 3.2, 11.0] {
            let (a, b) = (
                closed_form::tracking_error(t, &eq, &steps),
                closed_form::tracking_error(t, &near, &steps),
            );
            assert!((a.0 - b.0).abs() < 1e-5 && (a.1 - b.1).abs() < 1e-5);
        }
    }
}

/// The closed form against an independent RK4 integration of m s' = -b s + b lambda r_h,
/// e' = -lambda e + s.
#[test]
fn closed_form_matches_rk4() {
    let steps = paper_steps();
    for m in [0.02, 0.1, 0.3] {
        let p = ScalarLoop::new(10.0, 1.0, m, 0.1, -0.6).unwrap();
        let f = |t: f64, e: f64, s: f64| (-10.0 * e + s, (-s + 10.0 * steps.at(t)) / m);
        let (mut e, mut s) = (0.1, -0.6);
        let h = 1e-4;
        for k in 0..120_000u64 {
            let t = k as f64 * h;
            // Midpoint stage evaluation never straddles a switch: switches lie on the step grid.
            let tm = t + 0.25 * h;
            let (k1e, k1s) = f(tm, e, s);
            let (k2e, k2s) = f(tm, e + 0.5 * h * k1e, s + 0.5 * h * k1s);
            let (k3e, k3s) = f(tm, e + 0.5 * h * k2e, s + 0.5 * h * k2s);
            let (k4e, k4s) = f(tm, e + h * k3e, s + h * k3s);
            e += h / 6.0 * (k1e + 2.0 * k2e + 2.0 * k3e + k4e);
            s += h / 6.0 * (k1s + 2.0 * k2s + 2.0 * k3s + k4s);
            if (k + 1) % 5000 == 0 {
                let (ce, cs) = closed_form::tracking_error((k + 1) as f64 * h, &p, &steps);
                assert!(
                    (ce - e).abs() < 1e-7 && (cs - s).abs() < 1e-6,
                    "m {m} t {}",
                    (k + 1) as f64 * h
                );
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The components composed: a 1-DOF sampled loop through local controller, scattering, VPS,
// packet handling, H_c, VPH and the monitors, against the closed form.
// ---------------------------------------------------------------------------------------------

struct LoopRun {
    samples: Vec<SimTime>,
    errors: Vec<(f64, f64, f64)>,
    report: kairos::control::energy::EnergyReport,
}

/// RK4 with a fixed step inside each sampling interval. Plant: m q'' + g0 cos q = tau (C = 0,
/// gravity compensated by g). State: q, qd, \int u_p, \int u_p^2, \int v_cd^2.
fn composed_loop(policy: &dyn SamplingPolicy, m: f64, end: SimTime, cfg: HoldConfig) -> LoopRun {
    let (b, lam) = (1.0, 10.0);
    let traj = JointTrajectories(vec![Trajectory::Sine {
        amplitude: 0.5,
        period: SimDuration::from_secs(5),
        offset: 0.17,
        phase_rad: 0.0,
    }]);
    let bias: BiasSchedule =
        serde_json::from_str(r#"[{"joint":0,"value":0.9,"from":"3 s","until":"10 s"}]"#).unwrap();
    let w = Scattering::new(b).unwrap();
    let hc = NetworkedController::new(b, v1(b), v1(lam)).unwrap();
    let mut lc = LocalController::new(v1(lam));
    let mut rx = PlantReceiver::new(1, cfg);
    let mut mon = EnergyMonitor::new(1, EnergyTolerance::default());
    let mass = DMatrix::from_element(1, 1, m);
    let cmat = DMatrix::zeros(1, 1);
    let g0 = 0.7;
    // RHS of [q, qd, Iu, Iu2, Iv2] with v_cd held.
    let mut ts = TrajectorySample::zeros(1);
    let mut rhs = |t: f64, x: &[f64; 5], v: f64, lc: &mut LocalController| -> [f64; 5] {
        traj.sample_into(t, &mut ts);
        let (q, qd) = (v1(x[0]), v1(x[1]));
        let (_, s) = kairos::control::local::tracking(&q, &qd, &ts, lc.lambda());
        let (mut f_p, mut u_p) = (v1(0.0), v1(0.0));
        w.plant_input_into(&s, &v1(v), None, &mut f_p);
        w.wave_out_into(&s, &v1(v), &mut u_p);
        let g = v1(g0 * x[0].cos());
        let mut tau = v1(0.0);
        lc.torque_into(&mass, &cmat, &g, &q, &qd, &ts, &f_p, &mut tau);
        [x[1], (tau[0] - g[0]) / m, u_p[0], u_p[0] * u_p[0], v * v]
    };
    let (p0, v0, _) = traj.0[0].eval(0.0);
    let mut x = [p0, 0.0, 0.0, 0.0, 0.0]; // at rest on y_d(0)
    let mut t = SimTime::ZERO;
    let mut prev_t: Option<SimDuration> = None;
    let mut seq = 0u64;
    let mut out = LoopRun {
        samples: vec![],
        errors: vec![],
        report: mon.report(),
    };
    let _ = v0;
    while t <= end {
        let ts_s = t.as_secs_f64();
        let y = traj.sample(ts_s);
        let (e, s) = kairos::control::local::tracking(&v1(x[0]), &v1(x[1]), &y, &v1(lam));
        out.samples.push(t);
        out.errors.push((ts_s, e[0], s[0]));
        let ti = policy.next_interval(&e, &s);
        // Close the previous interval: hold decision (A6), VPS (25), monitors.
        let u_pi = match prev_t {
            None => vps::first_sample(1),
            Some(tp) => {
                rx.at_sample(t);
                mon.hold_changed(t, rx.held());
                vps::sample(&v1(x[2]), tp, ti).unwrap()
            }
        };
        let quad = prev_t.map(|_| IntervalQuadrature {
            up_sq: x[3],
            vcd_sq: x[4],
        });
        mon.on_sample(t, quad, &u_pi, ti);
        x[2] = 0.0;
        x[3] = 0.0;
        x[4] = 0.0;
        // Ideal link: the controller answers at once; the reply arrives at t.
        let reply = hc.reply(&u_pi, &bias.at(t, 1));
        mon.controller_exchange(&u_pi, &reply, ti);
        if rx.on_reply(seq, &reply.v_c, t).applies_now() {
            mon.hold_changed(t, rx.held());
        }
        seq += 1;
        // Integrate [t, t + T_i] with v_cd held.
        let v = rx.held()[0];
        let n = 20 * (ti.as_nanos() / 1_000_000) as usize; // 50 us steps
        let h = ti.as_secs_f64() / n as f64;
        for k in 0..n {
            let tk = ts_s + k as f64 * h;
            let k1 = rhs(tk, &x, v, &mut lc);
            let x2: [f64; 5] = std::array::from_fn(|j| x[j] + 0.5 * h * k1[j]);
            let k2 = rhs(tk + 0.5 * h, &x2, v, &mut lc);
            let x3: [f64; 5] = std::array::from_fn(|j| x[j] + 0.5 * h * k2[j]);
            let k3 = rhs(tk + 0.5 * h, &x3, v, &mut lc);
            let x4: [f64; 5] = std::array::from_fn(|j| x[j] + h * k3[j]);
            let k4 = rhs(tk + h, &x4, v, &mut lc);
            for j in 0..5 {
                x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
            }
        }
        prev_t = Some(ti);
        t += ti;
    }
    out.report = mon.report();
    out
}

/// FSP at T_min on an ideal link (OnArrival, Zero): the composed components reproduce the
/// closed form (the held bias switches exactly at 3 s and 10 s), and (22)-(24) hold.
#[test]
fn composed_loop_matches_closed_form_fsp() {
    let m = 0.05;
    let fsp = Fsp::new(SimDuration::from_millis(10)).unwrap();
    let run = composed_loop(
        &fsp,
        m,
        SimTime::from_nanos(12_000_000_000),
        HoldConfig::default(),
    );
    let steps = closed_form::ideal_link_steps(
        &run.samples,
        |t| {
            if (3_000_000_000..10_000_000_000).contains(&t.as_nanos()) {
                0.9
            } else {
                0.0
            }
        },
        ReplyTiming::OnArrival,
    );
    assert_eq!(steps.steps(), &[(3.0, 0.9), (10.0, 0.0)]);
    let s0 = -0.5 * 2.0 * std::f64::consts::PI / 5.0;
    let p = ScalarLoop::new(10.0, 1.0, m, 0.0, s0).unwrap();
    let mut worst: f64 = 0.0;
    for &(t, e, s) in &run.errors {
        let (ce, cs) = closed_form::tracking_error(t, &p, &steps);
        worst = worst.max((ce - e).abs()).max(1e-2 * (cs - s).abs());
    }
    assert!(worst < 1e-8, "composed loop vs closed form: {worst}");
    let r = &run.report;
    assert!(
        r.holds_22 && r.holds_23 && r.holds_24 && r.channel_passive,
        "{r:?}"
    );
    // (19) at the controller: its port energy equals \sum T z_c^T s_c.
    assert!(
        (r.controller_port_energy - r.controller_power_sum).abs()
            < 1e-9 * (1.0 + r.controller_port_energy.abs())
    );
}

/// Gamma_d on the same loop: intervals adapt, the closed form built from the run's own
/// sampling instants still matches, and the exact event-by-event reference
/// (`closed_form::simulate_sampled`) takes the same decisions.
#[test]
fn composed_loop_matches_closed_form_gamma_d() {
    let m = 0.05;
    let g = GammaD::new(DMatrix::from_element(1, 1, 0.5), v1(10.0), paper_params()).unwrap();
    let end = SimTime::from_nanos(12_000_000_000);
    let run = composed_loop(&g, m, end, HoldConfig::default());
    let rc = |t: SimTime| {
        if (3_000_000_000..10_000_000_000).contains(&t.as_nanos()) {
            0.9
        } else {
            0.0
        }
    };
    let steps = closed_form::ideal_link_steps(&run.samples, rc, ReplyTiming::OnArrival);
    let s0 = -0.5 * 2.0 * std::f64::consts::PI / 5.0;
    let p = ScalarLoop::new(10.0, 1.0, m, 0.0, s0).unwrap();
    for &(t, e, _) in &run.errors {
        let (ce, _) = closed_form::tracking_error(t, &p, &steps);
        assert!((ce - e).abs() < 1e-8, "t {t}: {e} vs {ce}");
    }
    assert!(
        run.samples.len() < 1201,
        "adaptive sampling used {} updates",
        run.samples.len()
    );
    let (times, _) = closed_form::simulate_sampled(&p, &g, rc, ReplyTiming::OnArrival, end);
    assert_eq!(times, run.samples);
    let r = &run.report;
    assert!(
        r.holds_22 && r.holds_23 && r.holds_24 && r.channel_passive,
        "{r:?}"
    );
}

/// NextSample delays every reply by one interval: the closed form with the shifted steps
/// matches, and the bias now switches at 3.01 s.
#[test]
fn composed_loop_next_sample_timing() {
    let m = 0.05;
    let fsp = Fsp::new(SimDuration::from_millis(10)).unwrap();
    let cfg = HoldConfig {
        reply_timing: ReplyTiming::NextSample,
        missing_reply: MissingReply::Zero,
    };
    let run = composed_loop(&fsp, m, SimTime::from_nanos(11_000_000_000), cfg);
    let rc = |t: SimTime| {
        if (3_000_000_000..10_000_000_000).contains(&t.as_nanos()) {
            0.9
        } else {
            0.0
        }
    };
    let steps = closed_form::ideal_link_steps(&run.samples, rc, ReplyTiming::NextSample);
    assert_eq!(steps.steps(), &[(3.01, 0.9), (10.01, 0.0)]);
    let p = ScalarLoop::new(10.0, 1.0, m, 0.0, -0.2 * std::f64::consts::PI).unwrap();
    for &(t, e, _) in &run.errors {
        assert!((closed_form::tracking_error(t, &p, &steps).0 - e).abs() < 1e-8);
    }
    assert!(run.report.holds_24);
}

// ---------------------------------------------------------------------------------------------
// A5 / A6 timelines (ms):
//   OnArrival, Zero:
//   | t=0 s0 | 0.5 r0 | 10 s1 (r1 lost) | 20 s2 | 20.5 r2 | 21 r1 (late) | 30 s3 | 40 s4 |
//   held:  0 -> v0 ------------> v0 -----> 0 (null) -> v2 ---- v2 (stale) ---> v2 --> 0
// ---------------------------------------------------------------------------------------------

fn at(ms_x10: u64) -> SimTime {
    SimTime::from_nanos(ms_x10 * 100_000)
}

#[test]
fn a5_a6_on_arrival_zero() {
    let mut rx = PlantReceiver::new(1, HoldConfig::default());
    assert_eq!(rx.held()[0], 0.0, "starts with a null packet");
    assert_eq!(rx.on_reply(0, &v1(1.0), at(5)), ReplyOutcome::Applied);
    assert_eq!(rx.held()[0], 1.0);
    assert_eq!(rx.on_reply(0, &v1(1.0), at(6)), ReplyOutcome::DroppedStale);
    assert_eq!(
        rx.at_sample(at(100))[0],
        1.0,
        "received during [0, 10): keep"
    );
    assert_eq!(
        rx.at_sample(at(200))[0],
        0.0,
        "nothing during [10, 20): null packet"
    );
    assert_eq!(rx.on_reply(2, &v1(2.0), at(205)), ReplyOutcome::Applied);
    assert_eq!(
        rx.on_reply(1, &v1(9.0), at(210)),
        ReplyOutcome::DroppedStale
    );
    assert_eq!(rx.held()[0], 2.0);
    assert_eq!(rx.at_sample(at(300))[0], 2.0);
    assert_eq!(rx.at_sample(at(400))[0], 0.0);
    let c = rx.counters();
    assert_eq!(
        (
            c.applied,
            c.dropped_stale,
            c.null_packets,
            c.held_over,
            c.superseded
        ),
        (2, 2, 2, 0, 0)
    );
}

#[test]
fn a5_a6_next_sample() {
    let cfg = HoldConfig {
        reply_timing: ReplyTiming::NextSample,
        missing_reply: MissingReply::Zero,
    };
    let mut rx = PlantReceiver::new(1, cfg);
    assert_eq!(rx.on_reply(0, &v1(1.0), at(5)), ReplyOutcome::Deferred);
    assert_eq!(rx.held()[0], 0.0, "not before the next sample");
    assert_eq!(
        rx.on_reply(0, &v1(1.0), at(7)),
        ReplyOutcome::DroppedStale,
        "duplicate of a pending reply"
    );
    assert_eq!(rx.at_sample(at(100))[0], 1.0);
    assert_eq!(rx.at_sample(at(200))[0], 0.0, "null packet");
    // Two replies in one period: the newer wins, the older is superseded (never processed).
    assert_eq!(rx.on_reply(3, &v1(3.0), at(205)), ReplyOutcome::Deferred);
    assert_eq!(rx.on_reply(4, &v1(4.0), at(207)), ReplyOutcome::Deferred);
    assert_eq!(
        rx.on_reply(3, &v1(3.0), at(208)),
        ReplyOutcome::DroppedStale
    );
    assert_eq!(rx.at_sample(at(300))[0], 4.0);
    let c = rx.counters();
    assert_eq!(
        (c.applied, c.dropped_stale, c.null_packets, c.superseded),
        (2, 2, 1, 1)
    );
}

#[test]
fn hold_last_keeps_the_value_and_creates_channel_energy() {
    let cfg = HoldConfig {
        reply_timing: ReplyTiming::OnArrival,
        missing_reply: MissingReply::HoldLast,
    };
    let mut rx = PlantReceiver::new(1, cfg);
    rx.on_reply(0, &v1(1.0), at(0));
    assert_eq!(rx.at_sample(at(100))[0], 1.0);
    assert_eq!(rx.at_sample(at(200))[0], 1.0, "held over, not A6");
    assert_eq!(
        (rx.counters().held_over, rx.counters().null_packets),
        (1, 0)
    );
    // Energy: the reply carried weight T_0 = 10 ms but was held for 30 ms.
    let mut mon = EnergyMonitor::new(1, EnergyTolerance::default());
    let t10 = SimDuration::from_millis(10);
    let h = NetworkedController::new(1.0, v1(1.0), v1(10.0)).unwrap();
    mon.on_sample(SimTime::ZERO, None, &v1(0.0), t10);
    let rep = h.reply(&v1(0.0), &v1(0.9));
    mon.controller_exchange(&v1(0.0), &rep, t10);
    mon.hold_changed(SimTime::ZERO, &rep.v_c);
    let vsq = rep.v_c.norm_squared();
    for k in 1..=3u64 {
        // Replies 1 and 2 lost: HoldLast keeps v_c[0].
        mon.on_sample(
            SimTime::ZERO + t10 * k,
            Some(IntervalQuadrature {
                up_sq: 0.0,
                vcd_sq: 0.01 * vsq,
            }),
            &v1(0.0),
            t10,
        );
    }
    let r = mon.report();
    assert!(r.holds_24, "(24) is about the hold matching its quadrature");
    assert!(
        !r.channel_passive,
        "in {} out {}",
        r.channel_in, r.channel_out
    );
    assert!(
        (r.channel_out - 0.5 * 0.03 * vsq).abs() < 1e-12
            && (r.channel_in - 0.5 * 0.01 * vsq).abs() < 1e-12
    );
}

#[test]
fn controller_side_seq_filter() {
    let mut f = SeqFilter::new();
    assert!(f.accept(0) && f.accept(2));
    assert!(!f.accept(2) && !f.accept(1));
    assert!(f.accept(5));
    assert_eq!((f.dropped_stale(), f.last()), (2, Some(5)));
    let cfg: HoldConfig =
        toml::from_str("reply_timing = \"next_sample\"\nmissing_reply = \"hold_last\"\n").unwrap();
    assert_eq!(
        cfg,
        HoldConfig {
            reply_timing: ReplyTiming::NextSample,
            missing_reply: MissingReply::HoldLast
        }
    );
    assert_eq!(
        toml::from_str::<HoldConfig>("").unwrap(),
        HoldConfig::default()
    );
    assert!(toml::from_str::<HoldConfig>("timing = \"on_arrival\"\n").is_err());
}

// ---------------------------------------------------------------------------------------------
// How the update count depends on rho (the table in docs/pbasc.md): the exact sampled 1-DOF
// loop of the paper's experiment (decoupled, ideal link, OnArrival), 20 s.
// Run with `cargo test --release --test main rho_table -- --nocapture` to print it.
// ---------------------------------------------------------------------------------------------

#[test]
fn rho_table() {
    let end = SimTime::from_nanos(20_000_000_000);
    let rc = |t: SimTime| {
        if (3_000_000_000..10_000_000_000).contains(&t.as_nanos()) {
            0.9
        } else {
            0.0
        }
    };
    let s0 = -0.2 * std::f64::consts::PI;
    println!("| M22 (kg m^2) | rho/rho_0 | comparison | updates in 20 s | mean T_i (ms) |");
    println!("|---|---|---|---|---|");
    for m in [0.02, 0.1] {
        let p = ScalarLoop::new(10.0, 1.0, m, 0.0, s0).unwrap();
        for (label, cmp) in [
            ("dead-band", Comparison::default()),
            ("literal", Comparison::Literal),
        ] {
            for frac in [0.1, 0.25, 0.5, 0.75, 0.9] {
                let params = GammaDParams {
                    rho: RhoSpec::FractionOfRho0(frac),
                    comparison: cmp,
                    ..paper_params()
                };
                let g = GammaD::new(DMatrix::from_element(1, 1, 0.5), v1(10.0), params).unwrap();
                let (times, _) =
                    closed_form::simulate_sampled(&p, &g, rc, ReplyTiming::OnArrival, end);
                let n = times.len();
                // Bounds from (15): every interval in [T_min, T_max].
                assert!((201..=2001).contains(&n), "{n}");
                let mean_ms = times.last().unwrap().as_secs_f64() * 1e3 / (n - 1) as f64;
                println!("| {m} | {frac} | {label} | {n} | {mean_ms:.1} |");
            }
        }
    }
    let fsp = Fsp::new(SimDuration::from_millis(10)).unwrap();
    let p = ScalarLoop::new(10.0, 1.0, 0.02, 0.0, s0).unwrap();
    let (times, _) = closed_form::simulate_sampled(&p, &fsp, rc, ReplyTiming::OnArrival, end);
    assert_eq!(times.len(), 2001, "FSP at T_min: t = 0, 10 ms, ..., 20 s");
}

/// Central-difference Jacobian of an ODE's first `k` columns.
fn fd_jacobian(sys: &dyn kairos::ode::OdeSystem, t: f64, x: &DVector<f64>) -> DMatrix<f64> {
    let (n, k) = (sys.dim(), sys.coupled_dim());
    let mut j = DMatrix::zeros(n, k);
    for c in 0..k {
        let d = 1e-6 * x[c].abs().max(1.0);
        let (mut xp, mut xm) = (x.clone(), x.clone());
        xp[c] += d;
        xm[c] -= d;
        let (mut fp, mut fm) = (DVector::zeros(n), DVector::zeros(n));
        sys.rhs(t, &xp, &mut fp);
        sys.rhs(t, &xm, &mut fm);
        j.set_column(c, &((fp - fm) / (2.0 * d)));
    }
    j
}

/// The Jacobian the arm loop supplies to the Rosenbrock-W method drops the Coriolis product's
/// and M(q)'s derivatives (`docs/ode.md`). Both vanish where s = 0, q' = 0 and v_cd = 0 (the
/// arm resting on its trajectory, nothing received): there it must equal the true Jacobian
/// (central differences) for the paper's 4-DOF arm with damping. Moving, off the trajectory,
/// with a held wave, the position columns differ (∂M⁻¹/∂q is dropped) but the velocity columns,
/// which carry the stiff rates b / λ(M), stay within 2 %.
#[test]
fn the_supplied_arm_jacobian_is_exact_where_the_dropped_terms_vanish() {
    use kairos::component::control_loop::pbasc::ArmLoop;
    use kairos::dynamics::Chain;
    use kairos::ode::OdeSystem;
    let urdf = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenarios/robots/pbasc_arm.urdf"
    );
    let mut chain = Chain::from_urdf_file(std::path::Path::new(urdf)).unwrap();
    for i in 0..chain.dof() {
        chain.set_damping(i, 0.05 * (i + 1) as f64).unwrap();
    }
    let n = chain.dof();
    let rest = [0.3, -0.5, 0.7, 0.2];
    let traj = JointTrajectories(
        rest.iter()
            .map(|&v| Trajectory::Constant { value: v })
            .collect(),
    );
    let lambda = DVector::from_element(n, 10.0);
    let sys = ArmLoop::new(
        chain.clone(),
        traj,
        lambda.clone(),
        Scattering::new(1.0).unwrap(),
    );
    let mut x = DVector::zeros(3 * n + 3);
    for j in 0..n {
        x[j] = rest[j];
    }
    // Largest difference relative to the largest entry, over all columns or over the
    // velocity columns n..2n (∂/∂q', where the stiff rates b / λ(M) are).
    let compare = |sys: &ArmLoop, x: &DVector<f64>, cols: std::ops::Range<usize>| {
        let mut sup = DMatrix::zeros(sys.dim(), sys.coupled_dim());
        assert!(sys.jacobian(0.0, x, &mut sup), "a Jacobian is supplied");
        let fd = fd_jacobian(sys, 0.0, x);
        let w = cols.len();
        let d = (&sup - &fd).columns(cols.start, w).amax();
        d / fd.columns(cols.start, w).amax()
    };
    let at_rest = compare(&sys, &x, 0..2 * n);
    assert!(at_rest < 1e-7, "at rest: relative difference {at_rest}");
    // Moving, off the trajectory, with a held wave: the dropped terms are small, not zero.
    for j in 0..n {
        x[j] += 0.05 * (j as f64 + 1.0);
        x[n + j] = 0.3 - 0.2 * j as f64;
    }
    let mut moving = ArmLoop::new(
        chain,
        JointTrajectories(
            rest.iter()
                .map(|&v| Trajectory::Constant { value: v })
                .collect(),
        ),
        lambda,
        Scattering::new(1.0).unwrap(),
    );
    moving.v_cd = DVector::from_element(n, 0.2);
    let all = compare(&moving, &x, 0..2 * n);
    let stiff = compare(&moving, &x, n..2 * n);
    assert!(all > 1e-6, "moving: the dropped terms are not zero ({all})");
    eprintln!("supplied Jacobian, moving: all columns {all:.3e}, velocity columns {stiff:.3e}");
    assert!(
        stiff < 0.02,
        "moving: ∂/∂q' block off by {stiff} (relative)"
    );
}
