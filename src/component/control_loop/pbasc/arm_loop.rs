//! The continuous part of a PBASC loop: the arm, its local controller and the quadratures in one
//! ODE (the state layout is in the parent module's doc).

use super::*;

pub(super) struct Scratch {
    pub(super) ws: Workspace,
    pub(super) m: DMatrix<f64>,
    pub(super) q: Vec<f64>,
    pub(super) qd: Vec<f64>,
    /// s (34).
    pub(super) sv: Vec<f64>,
    /// C(q, q') s.
    pub(super) c_s: Vec<f64>,
    pub(super) fr: Vec<f64>,
    /// Right-hand side, then the solution, of M x = f_p - C s - friction.
    pub(super) rhs: Vec<f64>,
    pub(super) traj: TrajectorySample,
}

/// The continuous part of the remote system: robot + H_lc + plant-side scattering.
pub struct ArmLoop {
    pub(super) chain: Chain,
    pub(super) n: usize,
    pub(super) traj: JointTrajectories,
    pub(super) lambda: DVector<f64>,
    pub(super) scat: Scattering,
    /// The VPH output `v_cd(t)` (26), held between events.
    pub v_cd: DVector<f64>,
    /// The plant-side disturbance input `r_p` (zero in the paper's experiments).
    pub r_p: DVector<f64>,
    pub(super) scratch: RefCell<Scratch>,
}

impl ArmLoop {
    /// A loop for `chain` tracking `traj` with `Lambda = diag(lambda)` and wave impedance `b`.
    pub fn new(
        chain: Chain,
        traj: JointTrajectories,
        lambda: DVector<f64>,
        scat: Scattering,
    ) -> Self {
        let n = chain.dof();
        let scratch = Scratch {
            ws: chain.workspace(),
            m: DMatrix::zeros(n, n),
            q: vec![0.0; n],
            qd: vec![0.0; n],
            sv: vec![0.0; n],
            c_s: vec![0.0; n],
            fr: vec![0.0; n],
            rhs: vec![0.0; n],
            traj: TrajectorySample::zeros(n),
        };
        ArmLoop {
            chain,
            n,
            traj,
            lambda,
            scat,
            v_cd: DVector::zeros(n),
            r_p: DVector::zeros(n),
            scratch: RefCell::new(scratch),
        }
    }
    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.n
    }
    /// Index of the first VPS quadrature state.
    pub fn i_up(&self) -> usize {
        2 * self.n
    }
    /// Index of ∫|u_p|².
    pub fn i_up_sq(&self) -> usize {
        3 * self.n
    }
    /// Index of ∫|v_cd|².
    pub fn i_vcd_sq(&self) -> usize {
        3 * self.n + 1
    }
    /// Index of ∫ sᵀz (17).
    pub fn i_port(&self) -> usize {
        3 * self.n + 2
    }
}

impl OdeSystem for ArmLoop {
    fn dim(&self) -> usize {
        3 * self.n + 3
    }

    /// `rhs` reads only q and q'; the VPS and energy quadratures never feed back.
    fn coupled_dim(&self) -> usize {
        2 * self.n
    }

    fn rhs(&self, t: f64, x: &DVector<f64>, dx: &mut DVector<f64>) {
        let n = self.n;
        let mut sc = self.scratch.borrow_mut();
        let Scratch {
            ws,
            m,
            q,
            qd,
            sv,
            c_s,
            fr,
            rhs,
            traj,
        } = &mut *sc;
        let (x, dx) = (x.as_slice(), dx.as_mut_slice());
        assert!(x.len() == 3 * n + 3 && dx.len() == 3 * n + 3);
        q.copy_from_slice(&x[..n]);
        qd.copy_from_slice(&x[n..2 * n]);
        self.traj.sample_into(t, traj);
        let (yd, yd_vel, yd_acc) = (
            traj.pos.as_slice(),
            traj.vel.as_slice(),
            traj.acc.as_slice(),
        );
        let (lambda, v_cd, r_p) = (
            self.lambda.as_slice(),
            self.v_cd.as_slice(),
            self.r_p.as_slice(),
        );
        let sqrt_2b = self.scat.sqrt_2b();
        let b = self.scat.b();
        let (mut up_sq, mut vcd_sq, mut port) = (0.0, 0.0, 0.0);
        for j in 0..n {
            let e = q[j] - yd[j];
            let s = (qd[j] - yd_vel[j]) + lambda[j] * e; // (34)
            let z = b * s - sqrt_2b * v_cd[j]; // (18)
            let up = (b * s + z) / sqrt_2b; // (18)
            rhs[j] = r_p[j] - z; // f_p: negative feedback, Fig. 2
            sv[j] = s;
            dx[2 * n + j] = up; // VPS integral (25)
            up_sq += up * up;
            vcd_sq += v_cd[j] * v_cd[j];
            port += s * z; // (17)
        }
        // H_lc (31)-(32) in the plant (30): tau = M y_r'' + C y_r' + g + f_p and
        // M q'' = tau - C q' - g - friction give M q'' = M y_r'' - C s + f_p - friction, since
        // s = q' - y_r' (34). M and the Christoffel product C(q, q') s come from one kinematics
        // pass (CRBA + one polarised RNEA pass, `docs/dynamics.md`); gravity cancels.
        self.chain
            .mass_matrix_and_coriolis_product_with(ws, q, qd, sv, m, c_s);
        self.chain.friction_torque_with(qd, fr);
        for j in 0..n {
            rhs[j] += -c_s[j] - fr[j];
        }
        // M is symmetric, so its column-major storage is also row-major.
        let ok = crate::dynamics::dense_cholesky_solve_in_place(m.as_mut_slice(), rhs).is_ok();
        for j in 0..n {
            // y_r'' = y_d'' - Lambda e' (32).
            let yr_acc = yd_acc[j] - lambda[j] * (qd[j] - yd_vel[j]);
            dx[j] = qd[j];
            dx[n + j] = if ok { yr_acc + rhs[j] } else { f64::NAN };
        }
        dx[3 * n] = up_sq;
        dx[3 * n + 1] = vcd_sq;
        dx[3 * n + 2] = port;
    }

    /// The Jacobian of the right-hand side without the terms of the Coriolis product and of
    /// M(q)'s dependence on q (`docs/ode.md`, "Supplied Jacobian"): with
    /// `q'' = y_r'' + M⁻¹(r_p − z − C(q, q') s − D q' − F_c sign q')`, `z = b s − √(2b) v_cd`,
    /// `s = q' − y_d' + Λ(q − y_d)` and `y_r'' = y_d'' − Λ(q' − y_d')`,
    ///
    /// - ∂q''/∂q ≈ −b M⁻¹ Λ and ∂q''/∂q' ≈ −Λ − M⁻¹(b I + D): exact for the scattering (18),
    ///   the sliding variable (34), H_lc's reference (32) and viscous friction — the part that
    ///   makes the system stiff (rates b / λ(M), up to 6 000 1/s for the paper's arm);
    /// - the quadrature rows exactly: ∂u_p/∂q' = √(2b) I (and Λ times it for q),
    ///   ∂|u_p|²/∂q'_j = 2 √(2b) u_pj, ∂(sᵀz)/∂q'_j = z_j + b s_j.
    ///
    /// It costs one CRBA and one Cholesky factorisation instead of 2n + 1 right-hand sides.
    fn jacobian(&self, t: f64, x: &DVector<f64>, jac: &mut DMatrix<f64>) -> bool {
        let n = self.n;
        let mut sc = self.scratch.borrow_mut();
        let Scratch {
            ws,
            m,
            q,
            rhs,
            traj,
            ..
        } = &mut *sc;
        q.copy_from_slice(&x.as_slice()[..n]);
        self.chain.mass_matrix_with(ws, q, m);
        // M is symmetric, so its column-major storage is also row-major.
        let m = m.as_mut_slice();
        if crate::dynamics::dense_cholesky_factor(m, n).is_err() {
            return false;
        }
        self.traj.sample_into(t, traj);
        let b = self.scat.b();
        let sqrt_2b = self.scat.sqrt_2b();
        for j in 0..n {
            // Column j of M⁻¹.
            rhs.fill(0.0);
            rhs[j] = 1.0;
            crate::dynamics::dense_cholesky_solve(m, rhs);
            let lam = self.lambda[j];
            let b_d = b + self.chain.joint_damping(j);
            jac[(j, n + j)] = 1.0;
            for i in 0..n {
                jac[(n + i, j)] = -b * lam * rhs[i];
                jac[(n + i, n + j)] = -b_d * rhs[i];
            }
            jac[(n + j, n + j)] -= lam;
            let e = x[j] - traj.pos[j];
            let sj = (x[n + j] - traj.vel[j]) + lam * e;
            let z = b * sj - sqrt_2b * self.v_cd[j];
            let up = (b * sj + z) / sqrt_2b;
            // Quadratures: ∂/∂q_j = Λ_j ∂/∂q'_j, since s_j is their only dependence.
            for (row, d) in [
                (2 * n + j, sqrt_2b),
                (3 * n, 2.0 * up * sqrt_2b),
                (3 * n + 2, z + b * sj),
            ] {
                jac[(row, n + j)] = d;
                jac[(row, j)] = lam * d;
            }
        }
        x.iter().all(|v| v.is_finite()) && jac.iter().all(|v| v.is_finite())
    }
}
