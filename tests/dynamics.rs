//! Integration tests: rigid-body dynamics (`kairos::dynamics`).
//!
//! References for the closed forms: M. W. Spong, S. Hutchinson, M. Vidyasagar, *Robot
//! Modeling and Control*, Wiley 2006, §7.4.2 (two-link planar arm, eqs. 7.82–7.87 there);
//! R. Featherstone, *Rigid Body Dynamics Algorithms*, 2008 (RBDA).

use std::path::PathBuf;

use kairos::dynamics::{Body, Chain, ChainBuilder, JointKind, UrdfError};
use kairos::rng::{Stream, StreamFactory};
use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Translation3, Unit, Vector3};
use rand::Rng;

const G: f64 = 9.81;

fn robot_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios/robots")
        .join(name)
}

fn bad_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/urdf")
        .join(name)
}

fn pbasc_urdf() -> Chain {
    Chain::from_urdf_file(&robot_path("pbasc_arm.urdf")).expect("pbasc_arm.urdf loads")
}

fn ur5_urdf() -> Chain {
    Chain::from_urdf_file(&robot_path("ur5_like.urdf")).expect("ur5_like.urdf loads")
}

fn rng(key: &str) -> Stream {
    StreamFactory::new(20_240_601, 0).stream(&format!("test.dynamics.{key}"))
}

fn random_vec(r: &mut Stream, n: usize, scale: f64) -> DVector<f64> {
    DVector::from_fn(n, |_, _| r.random_range(-scale..scale))
}

fn at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        nalgebra::UnitQuaternion::identity(),
    )
}

/// The paper's arm built by hand from the assumed geometry (docs/dynamics.md).
fn pbasc_by_hand() -> Chain {
    let i = Matrix3::identity() * 1e-5;
    let down_y = -Vector3::y_axis();
    ChainBuilder::new()
        .revolute(
            "joint1",
            at(0.0, 0.0, 0.0),
            Vector3::z_axis(),
            Body::new(0.362, Vector3::new(0.0, 0.0, 0.10), i),
        )
        .revolute(
            "joint2",
            at(0.0, 0.0, 0.10),
            down_y,
            Body::new(0.401, Vector3::new(0.15, 0.0, 0.0), i),
        )
        .revolute(
            "joint3",
            at(0.15, 0.0, 0.0),
            down_y,
            Body::new(0.059, Vector3::new(0.15, 0.0, 0.0), i),
        )
        .revolute(
            "joint4",
            at(0.15, 0.0, 0.0),
            down_y,
            Body::new(0.177, Vector3::new(0.10, 0.0, 0.0), i),
        )
        .build()
        .unwrap()
}

/// Planar two-link arm in the vertical x-y plane (gravity -y), joints about z.
struct TwoLink {
    m1: f64,
    m2: f64,
    l1: f64,
    lc1: f64,
    lc2: f64,
    i1: f64,
    i2: f64,
}

const TWO: TwoLink = TwoLink {
    m1: 1.3,
    m2: 0.8,
    l1: 0.7,
    lc1: 0.35,
    lc2: 0.25,
    i1: 0.05,
    i2: 0.02,
};

impl TwoLink {
    fn chain(&self) -> Chain {
        let inertia = |i: f64| Matrix3::new(i, 0.0, 0.0, 0.0, i, 0.0, 0.0, 0.0, i);
        ChainBuilder::new()
            .revolute(
                "q1",
                Isometry3::identity(),
                Vector3::z_axis(),
                Body::new(self.m1, Vector3::new(self.lc1, 0.0, 0.0), inertia(self.i1)),
            )
            .revolute(
                "q2",
                at(self.l1, 0.0, 0.0),
                Vector3::z_axis(),
                Body::new(self.m2, Vector3::new(self.lc2, 0.0, 0.0), inertia(self.i2)),
            )
            .gravity(Vector3::new(0.0, -G, 0.0))
            .build()
            .unwrap()
    }

    /// Spong-Hutchinson-Vidyasagar 2006 §7.4.2: M, C (Christoffel), g.
    fn closed_form(
        &self,
        q: &DVector<f64>,
        qd: &DVector<f64>,
    ) -> (DMatrix<f64>, DMatrix<f64>, DVector<f64>) {
        let (m1, m2, l1, lc1, lc2, i1, i2) = (
            self.m1, self.m2, self.l1, self.lc1, self.lc2, self.i1, self.i2,
        );
        let c2 = q[1].cos();
        let d11 = m1 * lc1 * lc1 + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * c2) + i1 + i2;
        let d12 = m2 * (lc2 * lc2 + l1 * lc2 * c2) + i2;
        let d22 = m2 * lc2 * lc2 + i2;
        let m = DMatrix::from_row_slice(2, 2, &[d11, d12, d12, d22]);
        let h = -m2 * l1 * lc2 * q[1].sin();
        let c = DMatrix::from_row_slice(2, 2, &[h * qd[1], h * qd[1] + h * qd[0], -h * qd[0], 0.0]);
        let g1 = (m1 * lc1 + m2 * l1) * G * q[0].cos() + m2 * lc2 * G * (q[0] + q[1]).cos();
        let g2 = m2 * lc2 * G * (q[0] + q[1]).cos();
        (m, c, DVector::from_vec(vec![g1, g2]))
    }
}

/// UR5 with damping, friction and armature, to exercise the non-rigid terms.
fn ur5_dissipative() -> Chain {
    let mut c = ur5_urdf();
    for i in 0..c.dof() {
        c.set_damping(i, 0.1 + 0.05 * i as f64).unwrap();
        c.set_friction(i, 0.3).unwrap();
        c.set_armature(i, 0.01 * (i + 1) as f64).unwrap();
    }
    c
}

fn test_chains() -> Vec<(&'static str, Chain)> {
    vec![
        ("pbasc", pbasc_urdf()),
        ("ur5", ur5_urdf()),
        ("ur5_dissipative", ur5_dissipative()),
        ("two_link", TWO.chain()),
        ("mixed", mixed_chain()),
    ]
}

/// Revolute and prismatic joints on skew axes with fixed offsets in between.
fn mixed_chain() -> Chain {
    let tilted = |x: f64, y: f64, z: f64| {
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            nalgebra::UnitQuaternion::from_euler_angles(0.3, -0.7, 1.1),
        )
    };
    let body = |m: f64, c: [f64; 3]| {
        Body::new(
            m,
            Vector3::from(c),
            Matrix3::new(
                0.02, 0.001, -0.002, 0.001, 0.03, 0.0005, -0.002, 0.0005, 0.025,
            ),
        )
    };
    ChainBuilder::new()
        .revolute(
            "a",
            tilted(0.0, 0.0, 0.2),
            Unit::new_normalize(Vector3::new(1.0, 2.0, 3.0)),
            body(1.0, [0.1, 0.0, 0.05]),
        )
        .fixed(
            "a_bracket",
            tilted(0.1, 0.05, 0.0),
            Body::point_mass(0.3, Vector3::new(0.02, 0.0, 0.0)),
        )
        .prismatic(
            "b",
            tilted(0.2, -0.1, 0.0),
            Unit::new_normalize(Vector3::new(0.0, 1.0, -1.0)),
            body(0.7, [0.0, 0.1, 0.0]),
        )
        .revolute(
            "c",
            tilted(0.0, 0.3, 0.1),
            Vector3::x_axis(),
            body(0.4, [0.05, 0.05, 0.1]),
        )
        .armature(0.02)
        .damping(0.05)
        .revolute(
            "d",
            tilted(0.15, 0.0, 0.0),
            Unit::new_normalize(Vector3::new(-1.0, 0.5, 0.2)),
            body(0.2, [0.1, 0.0, 0.0]),
        )
        .friction(0.1)
        .build()
        .unwrap()
}

fn max_abs(m: &DMatrix<f64>) -> f64 {
    m.iter().fold(0.0f64, |a, &b| a.max(b.abs()))
}

#[test]
fn mass_matrix_is_symmetric_positive_definite_at_random_states() {
    for (name, chain) in test_chains() {
        let mut r = rng(&format!("spd.{name}"));
        for _ in 0..50 {
            let q = random_vec(&mut r, chain.dof(), 3.0);
            let m = chain.mass_matrix(&q);
            assert!(
                max_abs(&(&m - m.transpose())) <= 1e-14 * max_abs(&m),
                "{name}: M not symmetric"
            );
            let eig = m.clone().symmetric_eigen().eigenvalues;
            assert!(
                eig.min() > 0.0,
                "{name}: M not positive definite, eigenvalues {eig}"
            );
            assert!(m.clone().cholesky().is_some(), "{name}");
        }
    }
}

#[test]
fn pbasc_mass_matrix_stays_positive_definite_pointing_straight_up() {
    let chain = pbasc_urdf();
    let q = DVector::from_vec(vec![0.4, std::f64::consts::FRAC_PI_2, 0.0, 0.0]);
    let eig = chain.mass_matrix(&q).symmetric_eigen().eigenvalues;
    // Only the 1e-5 kg m^2 link inertias resist yaw: M11 = 4e-5 kg m^2.
    assert!(eig.min() > 1e-6, "eigenvalues {eig}");
    assert!((chain.mass_matrix(&q)[(0, 0)] - 4e-5).abs() < 1e-12);
}

#[test]
fn rnea_equals_mass_matrix_times_qdd_plus_bias() {
    for (name, chain) in test_chains() {
        let n = chain.dof();
        let mut r = rng(&format!("rnea.{name}"));
        for _ in 0..50 {
            let (q, qd, qdd) = (
                random_vec(&mut r, n, 3.0),
                random_vec(&mut r, n, 2.0),
                random_vec(&mut r, n, 5.0),
            );
            let tau = chain.inverse_dynamics(&q, &qd, &qdd);
            let expect = chain.mass_matrix(&q) * &qdd
                + chain.bias_torque(&q, &qd)
                + chain.friction_torque(&qd);
            let err = (&tau - &expect).amax();
            assert!(
                err <= 1e-11 * (1.0 + tau.amax()),
                "{name}: |RNEA - (M qdd + h)| = {err:e}"
            );
            // h = RNEA at qdd = 0 (minus friction)
            let h =
                chain.inverse_dynamics(&q, &qd, &DVector::zeros(n)) - chain.friction_torque(&qd);
            assert!((h - chain.bias_torque(&q, &qd)).amax() < 1e-12 * (1.0 + tau.amax()));
        }
    }
}

#[test]
fn forward_dynamics_inverts_rnea_to_1e_10_with_both_methods() {
    for (name, chain) in test_chains() {
        let n = chain.dof();
        let mut ws = chain.workspace();
        let mut r = rng(&format!("fd.{name}"));
        for _ in 0..50 {
            let (q, qd, qdd) = (
                random_vec(&mut r, n, 3.0),
                random_vec(&mut r, n, 2.0),
                random_vec(&mut r, n, 5.0),
            );
            let tau = chain.inverse_dynamics(&q, &qd, &qdd);
            let default = chain.forward_dynamics(&q, &qd, &tau);
            let mut aba = DVector::zeros(n);
            let mut crba = DVector::zeros(n);
            chain
                .forward_dynamics_aba_with(
                    &mut ws,
                    q.as_slice(),
                    qd.as_slice(),
                    tau.as_slice(),
                    aba.as_mut_slice(),
                )
                .unwrap();
            chain
                .forward_dynamics_crba_with(
                    &mut ws,
                    q.as_slice(),
                    qd.as_slice(),
                    tau.as_slice(),
                    crba.as_mut_slice(),
                )
                .unwrap();
            for (method, got) in [("default", &default), ("aba", &aba), ("crba", &crba)] {
                let err = (got - &qdd).amax();
                assert!(
                    err < 1e-10 * (1.0 + qdd.amax()),
                    "{name}/{method}: |FD(RNEA(qdd)) - qdd| = {err:e}"
                );
            }
        }
    }
}

/// dM/dt along q' by central differences: (M(q + e q') - M(q - e q')) / 2e.
fn m_dot(chain: &Chain, q: &DVector<f64>, qd: &DVector<f64>) -> DMatrix<f64> {
    let e = 1e-6;
    (chain.mass_matrix(&(q + qd * e)) - chain.mass_matrix(&(q - qd * e))) / (2.0 * e)
}

#[test]
fn m_dot_minus_two_c_is_skew_symmetric() {
    for (name, chain) in [
        ("pbasc", pbasc_urdf()),
        ("ur5", ur5_urdf()),
        ("mixed", mixed_chain()),
    ] {
        let n = chain.dof();
        let mut r = rng(&format!("skew.{name}"));
        for _ in 0..30 {
            let (q, qd, x) = (
                random_vec(&mut r, n, 3.0),
                random_vec(&mut r, n, 2.0),
                random_vec(&mut r, n, 1.0),
            );
            let md = m_dot(&chain, &q, &qd);
            let c = chain.coriolis_matrix(&q, &qd);
            let n_mat = &md - &c * 2.0;
            let scale = max_abs(&md) + max_abs(&c) * 2.0;
            let quad = (x.transpose() * &n_mat * &x)[(0, 0)];
            assert!(
                quad.abs() < 1e-7 * scale * x.norm_squared(),
                "{name}: x^T (M' - 2C) x = {quad:e}"
            );
            let sym = max_abs(&(&n_mat + n_mat.transpose()));
            assert!(
                sym < 1e-7 * scale,
                "{name}: |N + N^T| = {sym:e} (scale {scale:e})"
            );
        }
    }
}

#[test]
fn coriolis_times_qd_equals_bias_minus_gravity() {
    for (name, chain) in test_chains() {
        let n = chain.dof();
        let mut ws = chain.workspace();
        let mut c_ws = DMatrix::zeros(n, n);
        let mut r = rng(&format!("cqd.{name}"));
        for _ in 0..30 {
            let (q, qd) = (random_vec(&mut r, n, 3.0), random_vec(&mut r, n, 2.0));
            let c = chain.coriolis_matrix(&q, &qd);
            chain.coriolis_matrix_with(&mut ws, q.as_slice(), qd.as_slice(), &mut c_ws);
            assert_eq!(c, c_ws, "{name}: allocating and workspace variants differ");
            let lhs = &c * &qd;
            let rhs = chain.bias_torque(&q, &qd) - chain.gravity_torque(&q);
            let err = (&lhs - &rhs).amax();
            assert!(
                err < 1e-11 * (1.0 + rhs.amax()),
                "{name}: |C qd - (h - g)| = {err:e}"
            );
        }
    }
}

/// The one-pass Christoffel product against the Coriolis matrix (independent construction,
/// Echeandia & Wensing 2021) and against the polarisation of RNEA bias torques:
/// C(q, a) b = C(q, b) a = ½(h(q, a + b) - h(q, a) - h(q, b) + g(q)); the mass matrix from the
/// shared kinematics pass equals the CRBA one.
#[test]
fn one_pass_coriolis_product_is_the_polarised_rnea_and_symmetric() {
    for (name, chain) in test_chains() {
        let n = chain.dof();
        let mut ws = chain.workspace();
        let mut m = DMatrix::zeros(n, n);
        let (mut cab, mut cba) = (vec![0.0; n], vec![0.0; n]);
        let mut r = rng(&format!("cab.{name}"));
        for _ in 0..30 {
            let q = random_vec(&mut r, n, 3.0);
            let (a, b) = (random_vec(&mut r, n, 2.0), random_vec(&mut r, n, 2.0));
            let (qs, as_, bs) = (q.as_slice(), a.as_slice(), b.as_slice());
            chain.mass_matrix_and_coriolis_product_with(&mut ws, qs, bs, as_, &mut m, &mut cba);
            chain.mass_matrix_and_coriolis_product_with(&mut ws, qs, as_, bs, &mut m, &mut cab);
            let scale = 1.0 + chain.bias_torque(&q, &(&a + &b)).amax();
            let by_matrix = chain.coriolis_matrix(&q, &a) * &b;
            let polar = (chain.bias_torque(&q, &(&a + &b))
                - chain.bias_torque(&q, &a)
                - chain.bias_torque(&q, &b)
                + chain.gravity_torque(&q))
                * 0.5;
            let cab = DVector::from_column_slice(&cab);
            let cba = DVector::from_column_slice(&cba);
            assert!(
                (&cab - &by_matrix).amax() < 1e-11 * scale,
                "{name}: C(q,a)b vs matrix"
            );
            assert!(
                (&cab - &polar).amax() < 1e-11 * scale,
                "{name}: C(q,a)b vs polarisation"
            );
            assert!(
                (&cab - &cba).amax() < 1e-12 * scale,
                "{name}: not symmetric in (a, b)"
            );
            assert!(
                (&m - chain.mass_matrix(&q)).amax() < 1e-12 * (1.0 + m.amax()),
                "{name}: mass matrix differs from the CRBA"
            );
            // Independently of the base-frame kernel both of the above share: column j of M
            // is tau(q, 0, e_j) - tau(q, 0, 0) by the local-frame RNEA (at q' = 0 neither
            // Coriolis, damping nor Coulomb friction contribute).
            let zero = DVector::zeros(n);
            let g = chain.inverse_dynamics(&q, &zero, &zero);
            for j in 0..n {
                let mut e = DVector::zeros(n);
                e[j] = 1.0;
                let col = chain.inverse_dynamics(&q, &zero, &e) - &g;
                assert!(
                    (m.column(j) - col).amax() < 1e-11 * (1.0 + m.amax()),
                    "{name}: mass matrix column {j} differs from the RNEA"
                );
            }
        }
    }
}

#[test]
fn gravity_torque_is_the_gradient_of_potential_energy() {
    for (name, chain) in test_chains() {
        let n = chain.dof();
        let mut r = rng(&format!("grad.{name}"));
        for _ in 0..20 {
            let q = random_vec(&mut r, n, 3.0);
            let g = chain.gravity_torque(&q);
            let e = 1e-6;
            for i in 0..n {
                let mut qp = q.clone();
                let mut qm = q.clone();
                qp[i] += e;
                qm[i] -= e;
                let fd = (chain.potential_energy(&qp) - chain.potential_energy(&qm)) / (2.0 * e);
                assert!(
                    (fd - g[i]).abs() < 1e-6 * (1.0 + g.amax()),
                    "{name}: dV/dq{i} = {fd}, g = {}",
                    g[i]
                );
            }
        }
    }
}

#[test]
fn kinetic_energy_is_half_qd_m_qd() {
    for (name, chain) in test_chains() {
        let n = chain.dof();
        let mut r = rng(&format!("ke.{name}"));
        let (q, qd) = (random_vec(&mut r, n, 3.0), random_vec(&mut r, n, 2.0));
        let ke = 0.5 * (qd.transpose() * chain.mass_matrix(&q) * &qd)[(0, 0)];
        assert!(
            (chain.kinetic_energy(&q, &qd) - ke).abs() < 1e-12 * (1.0 + ke),
            "{name}"
        );
    }
}

#[test]
fn planar_two_link_matches_spong_closed_form() {
    let chain = TWO.chain();
    let mut r = rng("two_link");
    for _ in 0..50 {
        let (q, qd) = (random_vec(&mut r, 2, 3.0), random_vec(&mut r, 2, 2.0));
        let (m, c, g) = TWO.closed_form(&q, &qd);
        assert!(max_abs(&(chain.mass_matrix(&q) - &m)) < 1e-13, "M");
        assert!(
            max_abs(&(chain.coriolis_matrix(&q, &qd) - &c)) < 1e-12,
            "C (Christoffel form)"
        );
        assert!((chain.gravity_torque(&q) - &g).amax() < 1e-12, "g");
        let qdd = random_vec(&mut r, 2, 5.0);
        let tau = &m * &qdd + &c * &qd + &g;
        assert!(
            (chain.inverse_dynamics(&q, &qd, &qdd) - tau).amax() < 1e-12,
            "tau"
        );
    }
}

#[test]
fn single_joint_closed_forms() {
    // Point mass on a revolute joint with a skew axis through the origin: M = m |a × p|².
    let a = Unit::new_normalize(Vector3::new(1.0, 1.0, 0.0));
    let p = Vector3::new(0.3, -0.1, 0.4);
    let m = 2.0;
    let c = ChainBuilder::new()
        .revolute("r", Isometry3::identity(), a, Body::point_mass(m, p))
        .build()
        .unwrap();
    let q0 = DVector::from_element(1, 0.0);
    assert!((c.mass_matrix(&q0)[(0, 0)] - m * a.cross(&p).norm_squared()).abs() < 1e-14);
    // Torque of gravity about the axis: g = -a · (p × m g_vec) at q = 0.
    let gvec = Vector3::new(0.0, 0.0, -G);
    let expect = -a.dot(&p.cross(&(gvec * m)));
    assert!((c.gravity_torque(&q0)[0] - expect).abs() < 1e-13);
    // Vertical prismatic joint: M = m + armature, g = m g, damping and friction add.
    let c = ChainBuilder::new()
        .prismatic(
            "lift",
            Isometry3::identity(),
            Vector3::z_axis(),
            Body::point_mass(m, p),
        )
        .armature(0.5)
        .damping(3.0)
        .friction(0.7)
        .build()
        .unwrap();
    assert_eq!(c.joint_kinds(), vec![JointKind::Prismatic]);
    let q = DVector::from_element(1, 0.2);
    assert!((c.mass_matrix(&q)[(0, 0)] - (m + 0.5)).abs() < 1e-14);
    assert!((c.gravity_torque(&q)[0] - m * G).abs() < 1e-12);
    let tau = c.inverse_dynamics(
        &q,
        &DVector::from_element(1, -2.0),
        &DVector::from_element(1, 1.5),
    );
    assert!((tau[0] - ((m + 0.5) * 1.5 + m * G + 3.0 * -2.0 - 0.7)).abs() < 1e-12);
    assert!((c.potential_energy(&q) - m * G * (p.z + 0.2)).abs() < 1e-12);
}

#[test]
fn fixed_joints_merge_into_the_parent_body() {
    // Two point masses on one link, once as one body with the combined inertia, once as a
    // body plus a fixed attachment, and once with a fixed offset before the next joint.
    let i = Matrix3::identity() * 1e-3;
    let merged = ChainBuilder::new()
        .revolute(
            "a",
            Isometry3::identity(),
            Vector3::z_axis(),
            Body::point_mass(1.0, Vector3::new(0.5, 0.0, 0.0)),
        )
        .fixed(
            "bracket",
            at(0.5, 0.0, 0.0),
            Body::new(2.0, Vector3::new(0.5, 0.0, 0.0), i),
        )
        .revolute(
            "b",
            at(0.5, 0.0, 0.0),
            Vector3::y_axis(),
            Body::point_mass(0.5, Vector3::new(0.2, 0.0, 0.0)),
        )
        .build()
        .unwrap();
    // By hand: both masses of link a in a's frame; joint b placed at 0.5 + 0.5 = 1.0.
    let com = Vector3::new((0.5 * 1.0 + 1.0 * 2.0) / 3.0, 0.0, 0.0);
    // Inertia of the two point masses + i about the combined COM.
    let d1 = 0.5 - com.x;
    let d2 = 1.0 - com.x;
    let pt = 1.0 * d1 * d1 + 2.0 * d2 * d2;
    let ic = i + Matrix3::new(0.0, 0.0, 0.0, 0.0, pt, 0.0, 0.0, 0.0, pt);
    let by_hand = ChainBuilder::new()
        .revolute(
            "a",
            Isometry3::identity(),
            Vector3::z_axis(),
            Body::new(3.0, com, ic),
        )
        .revolute(
            "b",
            at(1.0, 0.0, 0.0),
            Vector3::y_axis(),
            Body::point_mass(0.5, Vector3::new(0.2, 0.0, 0.0)),
        )
        .build()
        .unwrap();
    assert_eq!(merged.dof(), 2);
    let mut r = rng("merge");
    for _ in 0..20 {
        let q = random_vec(&mut r, 2, 3.0);
        let qd = random_vec(&mut r, 2, 2.0);
        assert!(max_abs(&(merged.mass_matrix(&q) - by_hand.mass_matrix(&q))) < 1e-13);
        assert!((merged.bias_torque(&q, &qd) - by_hand.bias_torque(&q, &qd)).amax() < 1e-12);
    }
}

/// `M q'' + C q' + g = 0` as an ODE for `kairos::ode`.
struct Swing<'a> {
    chain: &'a Chain,
    ws: std::cell::RefCell<kairos::dynamics::Workspace>,
}

impl kairos::ode::OdeSystem for Swing<'_> {
    fn dim(&self) -> usize {
        2 * self.chain.dof()
    }
    fn rhs(&self, _t: f64, x: &DVector<f64>, dx: &mut DVector<f64>) {
        let n = self.chain.dof();
        let zero = vec![0.0; n];
        let mut qdd = vec![0.0; n];
        self.chain
            .forward_dynamics_with(
                &mut self.ws.borrow_mut(),
                &x.as_slice()[..n],
                &x.as_slice()[n..],
                &zero,
                &mut qdd,
            )
            .unwrap();
        for j in 0..n {
            dx[j] = x[n + j];
            dx[n + j] = qdd[j];
        }
    }
}

/// Free swing from rest at `q0` for `t_end_s`, with the project's adaptive Dormand-Prince 5(4)
/// at tight tolerance (rtol 1e-12, atol 1e-14).
fn free_swing(chain: &Chain, q0: &DVector<f64>, t_end_s: f64) -> (DVector<f64>, DVector<f64>) {
    use kairos::ode::{Method, Workspace, integrate_segment};
    let n = chain.dof();
    let sys = Swing {
        chain,
        ws: std::cell::RefCell::new(chain.workspace()),
    };
    let mut x = DVector::zeros(2 * n);
    x.rows_mut(0, n).copy_from(q0);
    let method = Method::Dopri5 {
        rtol: 1e-12,
        atol: 1e-14,
        h_max: None,
        h_init: None,
    };
    integrate_segment(
        &sys,
        &method,
        &mut Workspace::new(),
        0.0,
        t_end_s,
        &mut x,
        &[],
        &mut |_, _| {},
    )
    .unwrap();
    (x.rows(0, n).into_owned(), x.rows(n, n).into_owned())
}

#[test]
fn free_swing_without_damping_conserves_energy() {
    for (name, chain, q0) in [
        (
            "pbasc",
            pbasc_urdf(),
            DVector::from_vec(vec![0.3, 0.17, -0.4, 0.8]),
        ),
        ("two_link", TWO.chain(), DVector::from_vec(vec![0.5, 1.0])),
    ] {
        let e0 = chain.potential_energy(&q0);
        let (q, qd) = free_swing(&chain, &q0, 2.0);
        let e1 = chain.kinetic_energy(&q, &qd) + chain.potential_energy(&q);
        // Energy scale: the potential drop the arm can swing through (V is zero at the base).
        let scale = e0.abs().max(chain.kinetic_energy(&q, &qd));
        assert!(
            chain.kinetic_energy(&q, &qd) > 1e-3 * scale,
            "{name}: the arm did not move"
        );
        let drift = (e1 - e0).abs() / scale;
        assert!(drift < 1e-8, "{name}: relative energy drift {drift:e}");
    }
}

#[test]
fn damping_dissipates_energy() {
    let mut chain = pbasc_urdf();
    for i in 0..4 {
        chain.set_damping(i, 0.01).unwrap();
    }
    let q0 = DVector::from_vec(vec![0.3, 0.17, -0.4, 0.8]);
    let e0 = chain.potential_energy(&q0);
    let (q, qd) = free_swing(&chain, &q0, 1.0);
    assert!(chain.kinetic_energy(&q, &qd) + chain.potential_energy(&q) < e0 - 1e-6);
}

#[test]
#[allow(clippy::approx_constant)] // 1.5708 is the file's limit value
fn pbasc_urdf_matches_the_hand_built_model() {
    let (file, hand) = (pbasc_urdf(), pbasc_by_hand());
    assert_eq!(file.dof(), 4);
    assert_eq!(file.joint_names(), ["joint1", "joint2", "joint3", "joint4"]);
    assert!((file.total_mass() - (0.362 + 0.401 + 0.059 + 0.177)).abs() < 1e-12);
    let mut r = rng("pbasc_vs_hand");
    for _ in 0..30 {
        let q = random_vec(&mut r, 4, 3.0);
        assert!(max_abs(&(file.mass_matrix(&q) - hand.mass_matrix(&q))) < 1e-15);
        assert!((file.gravity_torque(&q) - hand.gravity_torque(&q)).amax() < 1e-14);
    }
    // Convention: positive q2 raises the arm. Lifting it raises the hand tip (z).
    let tip_z = |q2: f64| {
        let q = DVector::from_vec(vec![0.0, q2, 0.0, 0.0]);
        (file.body_poses(&q)[3] * nalgebra::Point3::new(0.10, 0.0, 0.0)).z
    };
    assert!((tip_z(0.0) - 0.10).abs() < 1e-15);
    assert!((tip_z(std::f64::consts::FRAC_PI_2) - (0.10 + 0.40)).abs() < 1e-12);
    // At q = 0 (horizontal) gravity pulls the arm down: the holding torque on joint 2 is
    // + g (m2 0.15 + m3 0.30 + m4 0.40).
    let g = file.gravity_torque(&DVector::zeros(4));
    assert!((g[1] - G * (0.401 * 0.15 + 0.059 * 0.30 + 0.177 * 0.40)).abs() < 1e-12);
    assert!(g[0].abs() < 1e-15);
    let lim = file.joint_limits()[1].unwrap();
    assert_eq!(
        (lim.lower, lim.upper, lim.effort, lim.velocity),
        (-1.5708, 1.5708, 10.0, 3.0)
    );
}

#[test]
#[allow(clippy::approx_constant)] // 1.570796325 is the file's value, not pi/2
fn ur5_like_urdf_loads_with_fixed_links_merged() {
    let c = ur5_urdf();
    assert_eq!(c.dof(), 6);
    assert_eq!(
        c.joint_names(),
        [
            "shoulder_pan_joint",
            "shoulder_lift_joint",
            "elbow_joint",
            "wrist_1_joint",
            "wrist_2_joint",
            "wrist_3_joint",
        ]
    );
    // Moving mass: all but the base (UR article masses).
    assert!((c.total_mass() - (3.7 + 8.393 + 2.275 + 1.219 + 1.219 + 0.1879)).abs() < 1e-12);
    assert!(c.joint_limits().iter().all(|l| l.is_some()));
    assert_eq!(c.joint_limits()[3].unwrap().effort, 28.0);
    // Forward kinematics at q = 0: the ur_description zero pose has the upper arm and
    // forearm stretched horizontally along +x, wrist 3 at x = -(a2 + a3), y = d4, z = d1 - d5
    // (to 1e-8 m: the file writes pi/2 as 1.570796325).
    let poses = c.body_poses(&DVector::zeros(6));
    let w3 = poses[5].translation.vector;
    assert!((w3.x - (0.425 + 0.39225)).abs() < 1e-8, "{w3}");
    assert!((w3.y - 0.10915).abs() < 1e-8, "{w3}");
    assert!((w3.z - (0.089159 - 0.09465)).abs() < 1e-8, "{w3}");
    // Upright pose (q2 = q4 = -pi/2): every centre of mass lies above its joints' axes, so
    // gravity produces no torque.
    let h = 1.570796325; // the file's rpy pitch (pi/2 to 9 digits, as in ur_description)
    let upright = DVector::from_vec(vec![0.7, -h, 0.0, -h, 0.3, -1.1]);
    let g = c.gravity_torque(&upright);
    assert!(g.amax() < 1e-9, "{g}");
    // Horizontal pose: the shoulder lift holds every mass beyond it (lever arms along x).
    let g0 = c.gravity_torque(&DVector::zeros(6));
    let lever = 8.393 * 0.28 + 2.275 * (0.425 + 0.25) + (1.219 * 2.0 + 0.1879) * (0.425 + 0.39225);
    assert!((g0[1].abs() - G * lever).abs() < 1e-6, "{g0}");
}

#[test]
fn urdf_from_string_handles_continuous_massless_and_side_branches() {
    let xml = r#"<robot name="t">
      <link name="base"/>
      <link name="l1"><inertial><origin xyz="0.2 0 0"/><mass value="1"/>
        <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
      <link name="sensor"><inertial><origin xyz="0 0 0"/><mass value="0.5"/>
        <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
        <visual><geometry><sphere radius="0.01"/></geometry></visual></link>
      <link name="flange"/>
      <link name="l2"><inertial><origin xyz="0.1 0 0"/><mass value="2"/>
        <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
      <joint name="j1" type="continuous"><parent link="base"/><child link="l1"/>
        <axis xyz="0 0 2"/><dynamics damping="0.3" friction="0.1"/></joint>
      <joint name="s" type="fixed"><parent link="l1"/><child link="sensor"/><origin xyz="0.4 0 0"/></joint>
      <joint name="f" type="fixed"><parent link="l1"/><child link="flange"/><origin xyz="0.5 0 0"/></joint>
      <joint name="j2" type="continuous"><parent link="flange"/><child link="l2"/><axis xyz="0 0 1"/></joint>
    </robot>"#;
    let c = Chain::from_urdf_str(xml).unwrap();
    assert_eq!(c.dof(), 2);
    assert_eq!(c.joint_limits(), [None, None]);
    assert_eq!(c.damping(), [0.3, 0.0]);
    assert_eq!(c.friction(), [0.1, 0.0]);
    // Horizontal arm about z: M11 at q = 0 = 1*0.2^2 + 0.5*0.4^2 + 2*0.6^2.
    let m = c.mass_matrix(&DVector::zeros(2));
    assert!((m[(0, 0)] - (0.04 + 0.08 + 0.72)).abs() < 1e-12);
    assert!((m[(1, 1)] - 0.02).abs() < 1e-12);
}

fn load_err(name: &str) -> (UrdfError, String) {
    let err = Chain::from_urdf_file(&bad_path(name)).expect_err(name);
    let msg = err.to_string();
    assert!(msg.contains(name), "message does not name the file: {msg}");
    (err, msg)
}

#[test]
fn unsupported_urdf_files_give_errors_naming_the_element() {
    let (e, m) = load_err("branching.urdf");
    assert!(
        matches!(e, UrdfError::Branching { ref link, .. } if link == "torso"),
        "{m}"
    );
    assert!(m.contains("left_arm") && m.contains("right_arm"), "{m}");

    let (e, m) = load_err("mimic.urdf");
    assert!(
        matches!(e, UrdfError::MimicJoint { ref joint, ref mimicked, .. } if joint == "finger_2" && mimicked == "finger_1"),
        "{m}"
    );

    let (e, m) = load_err("floating.urdf");
    assert!(
        matches!(e, UrdfError::UnsupportedJoint { ref joint, ref kind, .. } if joint == "free_flyer" && kind == "floating"),
        "{m}"
    );

    let (e, m) = load_err("planar.urdf");
    assert!(
        matches!(e, UrdfError::UnsupportedJoint { ref joint, ref kind, .. } if joint == "slider_plane" && kind == "planar"),
        "{m}"
    );

    let (e, m) = load_err("two_parents.urdf");
    assert!(
        matches!(e, UrdfError::ClosedLoop { ref link, ref first, ref second, .. }
        if link == "coupler" && first == "crank" && second == "rocker"),
        "{m}"
    );

    let (e, m) = load_err("missing_parent.urdf");
    assert!(
        matches!(e, UrdfError::MissingLink { ref joint, ref link, role: "parent", .. }
        if joint == "elbow" && link == "upper_arm"),
        "{m}"
    );

    let (e, m) = load_err("no_root.urdf");
    assert!(matches!(e, UrdfError::NoRoot { .. }), "{m}");
}

#[test]
fn urdf_string_errors() {
    let missing = Chain::from_urdf_file(&bad_path("does_not_exist.urdf")).unwrap_err();
    assert!(
        matches!(missing, UrdfError::Io { .. })
            && missing.to_string().contains("does_not_exist.urdf")
    );
    assert!(matches!(
        Chain::from_urdf_str("<robot"),
        Err(UrdfError::Parse { .. })
    ));
    let only_fixed = r#"<robot name="x"><link name="a"/><link name="b"/>
        <joint name="j" type="fixed"><parent link="a"/><child link="b"/></joint></robot>"#;
    assert!(matches!(
        Chain::from_urdf_str(only_fixed),
        Err(UrdfError::NoMovableJoint { .. })
    ));
    let massless = r#"<robot name="x"><link name="a"/><link name="b"/>
        <joint name="j" type="continuous"><parent link="a"/><child link="b"/></joint></robot>"#;
    let e = Chain::from_urdf_str(massless).unwrap_err();
    assert!(
        matches!(e, UrdfError::MasslessSubtree { ref joint, .. } if joint == "j"),
        "{e}"
    );
    let neg_mass = r#"<robot name="x"><link name="a"/><link name="b"><inertial><mass value="-1"/>
        <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
        <joint name="j" type="continuous"><parent link="a"/><child link="b"/></joint></robot>"#;
    let e = Chain::from_urdf_str(neg_mass).unwrap_err();
    assert!(
        matches!(e, UrdfError::InvalidInertial { ref link, .. } if link == "b"),
        "{e}"
    );
    let zero_axis = r#"<robot name="x"><link name="a"/><link name="b"><inertial><mass value="1"/>
        <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
        <joint name="j" type="continuous"><parent link="a"/><child link="b"/><axis xyz="0 0 0"/></joint></robot>"#;
    let e = Chain::from_urdf_str(zero_axis).unwrap_err();
    assert!(
        matches!(e, UrdfError::InvalidAxis { ref joint, .. } if joint == "j"),
        "{e}"
    );
    assert!(e.to_string().contains("<string>"));
}

#[test]
fn workspace_variants_match_allocating_ones() {
    let chain = ur5_dissipative();
    let n = chain.dof();
    let mut ws = chain.workspace();
    let mut r = rng("ws");
    let (q, qd, qdd) = (
        random_vec(&mut r, n, 3.0),
        random_vec(&mut r, n, 2.0),
        random_vec(&mut r, n, 5.0),
    );
    let mut m = DMatrix::zeros(n, n);
    chain.mass_matrix_with(&mut ws, q.as_slice(), &mut m);
    assert_eq!(m, chain.mass_matrix(&q));
    let mut out = vec![0.0; n];
    chain.inverse_dynamics_with(
        &mut ws,
        q.as_slice(),
        qd.as_slice(),
        qdd.as_slice(),
        &mut out,
    );
    assert_eq!(out, chain.inverse_dynamics(&q, &qd, &qdd).as_slice());
    chain.gravity_torque_with(&mut ws, q.as_slice(), &mut out);
    assert_eq!(out, chain.gravity_torque(&q).as_slice());
    chain.bias_torque_with(&mut ws, q.as_slice(), qd.as_slice(), &mut out);
    assert_eq!(out, chain.bias_torque(&q, &qd).as_slice());
}

#[test]
fn builder_rejects_bad_bodies_and_parameters() {
    use kairos::dynamics::BuildError;
    let bad = ChainBuilder::new()
        .revolute(
            "r",
            Isometry3::identity(),
            Vector3::z_axis(),
            Body::point_mass(-1.0, Vector3::zeros()),
        )
        .build();
    assert!(matches!(bad, Err(BuildError::InvalidBody { ref joint, .. }) if joint == "r"));
    let bad = ChainBuilder::new().damping(1.0).build();
    assert!(matches!(
        bad,
        Err(BuildError::ModifierBeforeJoint("damping"))
    ));
    let bad = ChainBuilder::new()
        .revolute(
            "r",
            Isometry3::identity(),
            Vector3::z_axis(),
            Body::point_mass(1.0, Vector3::x()),
        )
        .damping(-1.0)
        .build();
    assert!(matches!(bad, Err(BuildError::InvalidParameter { .. })));
    let bad = ChainBuilder::new()
        .revolute(
            "r",
            Isometry3::identity(),
            Vector3::z_axis(),
            Body::point_mass(1.0, Vector3::x()),
        )
        .revolute(
            "r",
            Isometry3::identity(),
            Vector3::z_axis(),
            Body::point_mass(1.0, Vector3::x()),
        )
        .build();
    assert!(matches!(bad, Err(BuildError::DuplicateName(ref n)) if n == "r"));
    // A point mass on the axis of the only joint: M = 0 at every q.
    let on_axis = ChainBuilder::new()
        .revolute(
            "r",
            Isometry3::identity(),
            Vector3::z_axis(),
            Body::point_mass(1.0, Vector3::z()),
        )
        .build()
        .unwrap();
    let z = DVector::zeros(1);
    assert!(on_axis.try_forward_dynamics(&z, &z, &z).is_err());
    assert!(on_axis.forward_dynamics(&z, &z, &z)[0].is_nan());
}
