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

/// In-place Cholesky `M = L Lᵀ` of a symmetric `n×n` matrix stored densely in `a`
/// (row-major, `n = √len`): L overwrites the lower triangle in row-major order (the strict
/// upper part is left as it was), rows of L contiguous. For the hot paths of the crate
/// (the mass matrix of the ODE right-hand side); the arithmetic is that of
/// [`cholesky_factor_in_place`] (RBDA §6.1). Sizes up to 8 are unrolled.
///
/// # Errors
/// [`SingularMassMatrix`] naming the first non-positive (or non-finite) pivot.
pub(crate) fn dense_cholesky_factor(a: &mut [f64], n: usize) -> Result<(), SingularMassMatrix> {
    assert_eq!(a.len(), n * n, "the matrix is not n×n");
    match n {
        1 => factor_fixed::<1>(a),
        2 => factor_fixed::<2>(a),
        3 => factor_fixed::<3>(a),
        4 => factor_fixed::<4>(a),
        5 => factor_fixed::<5>(a),
        6 => factor_fixed::<6>(a),
        7 => factor_fixed::<7>(a),
        8 => factor_fixed::<8>(a),
        _ => factor_rows(a, n),
    }
}

/// Solves `L Lᵀ x = b` in place with L from [`dense_cholesky_factor`].
pub(crate) fn dense_cholesky_solve(l: &[f64], b: &mut [f64]) {
    let n = b.len();
    assert_eq!(l.len(), n * n, "matrix and vector sizes differ");
    match n {
        1 => solve_fixed::<1>(l, b),
        2 => solve_fixed::<2>(l, b),
        3 => solve_fixed::<3>(l, b),
        4 => solve_fixed::<4>(l, b),
        5 => solve_fixed::<5>(l, b),
        6 => solve_fixed::<6>(l, b),
        7 => solve_fixed::<7>(l, b),
        8 => solve_fixed::<8>(l, b),
        _ => solve_rows(l, n, b),
    }
}

/// [`dense_cholesky_factor`] then [`dense_cholesky_solve`].
pub(crate) fn dense_cholesky_solve_in_place(
    a: &mut [f64],
    b: &mut [f64],
) -> Result<(), SingularMassMatrix> {
    dense_cholesky_factor(a, b.len())?;
    dense_cholesky_solve(a, b);
    Ok(())
}

/// `a` is `N×N` row-major; with `N` a constant the loops unroll and the index checks fold.
fn factor_fixed<const N: usize>(a: &mut [f64]) -> Result<(), SingularMassMatrix> {
    assert_eq!(a.len(), N * N, "the matrix is not n×n");
    factor_rows(a, N)
}

#[inline(always)]
fn factor_rows(a: &mut [f64], n: usize) -> Result<(), SingularMassMatrix> {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if !d.is_finite() || d <= 0.0 {
            return Err(SingularMassMatrix { joint: j });
        }
        let ljj = d.sqrt();
        a[j * n + j] = ljj;
        for i in (j + 1)..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / ljj;
        }
    }
    Ok(())
}

fn solve_fixed<const N: usize>(l: &[f64], b: &mut [f64]) {
    assert!(
        l.len() == N * N && b.len() == N,
        "matrix and vector sizes differ"
    );
    solve_rows(l, N, b)
}

#[inline(always)]
fn solve_rows(l: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * n + k] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in (i + 1)..n {
            s -= l[k * n + i] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dense_cholesky_equals_the_dmatrix_one() {
        for n in [1usize, 3, 4, 6, 9] {
            // A symmetric positive definite matrix: B Bᵀ + n 1.
            let b = DMatrix::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 5) as f64 - 1.5);
            let m = &b * b.transpose() + DMatrix::identity(n, n) * n as f64;
            let rhs: Vec<f64> = (0..n).map(|i| i as f64 - 0.5).collect();
            let (mut m1, mut x1) = (m.clone(), rhs.clone());
            cholesky_solve_in_place(&mut m1, &mut x1).unwrap();
            let (mut a, mut x2) = (m.as_slice().to_vec(), rhs.clone());
            dense_cholesky_solve_in_place(&mut a, &mut x2).unwrap();
            assert_eq!(x1, x2, "n = {n}");
            for i in 0..n {
                for j in 0..=i {
                    assert_eq!(a[i * n + j], m1[(i, j)], "n = {n}");
                }
            }
            let mut bad = m.as_slice().to_vec();
            bad[n * n - 1] = -1.0;
            assert_eq!(
                dense_cholesky_factor(&mut bad, n),
                Err(SingularMassMatrix { joint: n - 1 })
            );
        }
    }
}
