//! The composite-rigid-body algorithm (CRBA, RBDA §6.2, Table 6.2) for the joint-space mass
//! matrix, and forward dynamics by its Cholesky factorisation (RBDA §6.1).

use nalgebra::{DMatrix, DVector, Vector6};

use super::chain::{Chain, Workspace};
use super::rnea::check;
use super::spatial::{RigidInertia, cross_force, cross_motion};

/// The joint-space mass matrix is not positive definite at this state (a massless or
/// inertia-free subtree sits on a joint axis), so the accelerations are undefined.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "the mass matrix is singular at joint {joint} (index, base = 0) at this state; no \
     acceleration was computed"
)]
pub struct SingularMassMatrix {
    /// Index of the first joint with a zero pivot.
    pub joint: usize,
}

impl Chain {
    /// CRBA in base coordinates with [`Chain::world_kinematics`] done; writes M (armature
    /// included) into `m`. Composite inertias are plain sums in one frame;
    /// `M_ik = S_iᵀ (I^c_k S_k)` for `i <= k` (RBDA §6.2 for a serial chain).
    pub(crate) fn crba_core(&self, ws: &mut Workspace, m: &mut DMatrix<f64>) {
        let n = self.dof();
        let mut ic = RigidInertia::zero();
        for k in (0..n).rev() {
            ic = ic.add(&ws.iw[k]);
            let f = ic.mul_motion(&ws.sw[k]);
            m[(k, k)] = ws.sw[k].dot(&f) + self.joints[k].armature;
            for i in 0..k {
                let mik = ws.sw[i].dot(&f);
                m[(i, k)] = mik;
                m[(k, i)] = mik;
            }
        }
    }

    /// RNEA in base coordinates with [`Chain::world_kinematics`] done: rigid-body
    /// `C q' + g` into `ws.tau`.
    #[allow(clippy::needless_range_loop)] // several arrays indexed by joint
    pub(crate) fn bias_world(&self, ws: &mut Workspace, qd: &[f64]) {
        let n = self.dof();
        let mut v = Vector6::zeros();
        let mut a = self.base_acceleration();
        for i in 0..n {
            let vj = ws.sw[i] * qd[i];
            v += vj;
            a += cross_motion(&v, &vj);
            let iw = &ws.iw[i];
            ws.f[i] = iw.mul_motion(&a) + cross_force(&v, &iw.mul_motion(&v));
        }
        let mut f = Vector6::zeros();
        for i in (0..n).rev() {
            f += ws.f[i];
            ws.tau[i] = ws.sw[i].dot(&f);
        }
    }

    /// Joint-space mass matrix `M(q)` (armature on the diagonal) into `m` (CRBA, O(n²)).
    ///
    /// # Panics
    /// If `q`, `m` or the workspace size differs from [`Chain::dof`].
    pub fn mass_matrix_with(&self, ws: &mut Workspace, q: &[f64], m: &mut DMatrix<f64>) {
        check(ws, self.dof(), &[q.len(), m.nrows(), m.ncols()]);
        self.mass_and_coriolis_core::<false>(ws, q, &[], &[], m.as_mut_slice(), &mut []);
    }

    /// Joint-space mass matrix `M(q)`, symmetric positive definite, armature included.
    pub fn mass_matrix(&self, q: &DVector<f64>) -> DMatrix<f64> {
        let mut ws = self.workspace();
        let mut m = DMatrix::zeros(self.dof(), self.dof());
        self.mass_matrix_with(&mut ws, q.as_slice(), &mut m);
        m
    }

    /// Forward dynamics by CRBA + RNEA + Cholesky: solves
    /// `M q'' = tau - h(q, q') - D q' - F_c sign(q')` into `qdd`.
    ///
    /// # Panics
    /// If a slice length or the workspace size differs from [`Chain::dof`].
    pub fn forward_dynamics_crba_with(
        &self,
        ws: &mut Workspace,
        q: &[f64],
        qd: &[f64],
        tau: &[f64],
        qdd: &mut [f64],
    ) -> Result<(), SingularMassMatrix> {
        let n = self.dof();
        check(ws, n, &[q.len(), qd.len(), tau.len(), qdd.len()]);
        self.world_kinematics(ws, q);
        self.bias_world(ws, qd);
        self.friction_torque_with(qd, qdd);
        for i in 0..n {
            qdd[i] = tau[i] - ws.tau[i] - qdd[i];
        }
        let mut m = std::mem::replace(&mut ws.m, DMatrix::zeros(0, 0));
        self.crba_core(ws, &mut m);
        let r = cholesky_solve_in_place(&mut m, qdd);
        ws.m = m;
        r
    }
}

/// In-place Cholesky `M = L Lᵀ` (lower triangle of `m` overwritten by L), then solves
/// `M x = b` with `b` overwritten by `x` (RBDA §6.1; `m` is read only on and below the
/// diagonal). Allocation-free, for the small dense mass matrices of this module.
///
/// # Errors
/// [`SingularMassMatrix`] naming the first non-positive (or non-finite) pivot.
pub fn cholesky_solve_in_place(
    m: &mut DMatrix<f64>,
    b: &mut [f64],
) -> Result<(), SingularMassMatrix> {
    assert!(
        m.nrows() == b.len() && m.ncols() == b.len(),
        "matrix and vector sizes differ"
    );
    cholesky_factor_in_place(m)?;
    cholesky_solve_factored(m, b);
    Ok(())
}

/// In-place Cholesky `M = L Lᵀ`: the lower triangle of `m` is overwritten by L (the strict
/// upper triangle is left as it was). Solve with [`cholesky_solve_factored`].
///
/// # Errors
/// [`SingularMassMatrix`] naming the first non-positive (or non-finite) pivot.
pub fn cholesky_factor_in_place(m: &mut DMatrix<f64>) -> Result<(), SingularMassMatrix> {
    let n = m.nrows();
    assert!(m.ncols() == n, "the matrix is not square");
    // Column-major storage: entry (i, j) is a[i + j n]. Row j of L is read along a stride, so
    // the factor is kept in the lower triangle and accessed as L[(i, k)] = a[i + k n].
    let a = m.as_mut_slice();
    for j in 0..n {
        let mut d = a[j + j * n];
        for k in 0..j {
            let ljk = a[j + k * n];
            d -= ljk * ljk;
        }
        if !d.is_finite() || d <= 0.0 {
            return Err(SingularMassMatrix { joint: j });
        }
        let ljj = d.sqrt();
        a[j + j * n] = ljj;
        for i in (j + 1)..n {
            let mut s = a[i + j * n];
            for k in 0..j {
                s -= a[i + k * n] * a[j + k * n];
            }
            a[i + j * n] = s / ljj;
        }
    }
    Ok(())
}

/// Solves `L Lᵀ x = b` in place, with L in the lower triangle of `l` (from
/// [`cholesky_factor_in_place`]).
pub fn cholesky_solve_factored(l: &DMatrix<f64>, b: &mut [f64]) {
    let n = b.len();
    assert!(
        l.nrows() == n && l.ncols() == n,
        "matrix and vector sizes differ"
    );
    let a = l.as_slice();
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i + k * n] * b[k];
        }
        b[i] = s / a[i + i * n];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in (i + 1)..n {
            s -= a[k + i * n] * b[k];
        }
        b[i] = s / a[i + i * n];
    }
}
