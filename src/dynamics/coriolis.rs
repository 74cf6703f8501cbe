//! A Coriolis matrix `C(q, q')` with `C q' = h(q, q') - g(q)` and `M' - 2C` skew-symmetric,
//! in O(n²), after S. Echeandia and P. M. Wensing, "Numerical methods to compute the Coriolis
//! matrix and Christoffel symbols for rigid-body systems", J. Comput. Nonlinear Dynam. 16(9),
//! 2021. The construction and the proof of skew-symmetry are in `docs/dynamics.md`.

use nalgebra::{DMatrix, DVector, Vector6};

use super::chain::{Chain, Workspace};
use super::rnea::check;
use super::spatial::{cross_force, cross_force_bar_matrix, cross_motion, cross_motion_matrix};

impl Chain {
    /// Coriolis matrix `C(q, q')` into `c` (see the module docs for its properties).
    ///
    /// Built in base coordinates: with `Jᵢ` the body Jacobians, `Iᵢ` the body inertias and
    /// `Bᵢ = ½(vᵢ×* Iᵢ - Iᵢ vᵢ× + (Iᵢvᵢ)×̄*)`, `C = Σᵢ Jᵢᵀ(Iᵢ J̇ᵢ + Bᵢ Jᵢ)`.
    ///
    /// # Panics
    /// If a slice length, `c`'s shape or the workspace size differs from [`Chain::dof`].
    #[allow(clippy::needless_range_loop)] // several arrays indexed by joint
    pub fn coriolis_matrix_with(
        &self,
        ws: &mut Workspace,
        q: &[f64],
        qd: &[f64],
        c: &mut DMatrix<f64>,
    ) {
        let n = self.dof();
        check(ws, n, &[q.len(), qd.len(), c.nrows(), c.ncols()]);
        self.world_kinematics(ws, q);
        let mut vw = Vector6::zeros();
        for i in 0..n {
            let sw = ws.sw[i];
            vw += sw * qd[i];
            ws.sdot[i] = cross_motion(&vw, &sw);
            let iw = ws.iw[i];
            // v×* I = -(I v×)ᵀ because I is symmetric and v×* = -(v×)ᵀ: one 6×6 product.
            let p = iw.to_matrix() * cross_motion_matrix(&vw);
            ws.b6[i] = (cross_force_bar_matrix(&iw.mul_motion(&vw)) - p - p.transpose()) * 0.5;
            ws.ic[i] = iw;
        }
        // Composites over the subtree (serial chain: bodies i..n).
        for i in (0..n.saturating_sub(1)).rev() {
            ws.ic[i] = ws.ic[i].add(&ws.ic[i + 1]);
            let next = ws.b6[i + 1];
            ws.b6[i] += next;
        }
        for k in 0..n {
            ws.a[k] = ws.ic[k].mul_motion(&ws.sdot[k]) + ws.b6[k] * ws.sw[k];
            ws.u6[k] = ws.ic[k].mul_motion(&ws.sw[k]);
            ws.c[k] = ws.b6[k].tr_mul(&ws.sw[k]);
        }
        for k in 0..n {
            for j in 0..n {
                c[(j, k)] = if j <= k {
                    ws.sw[j].dot(&ws.a[k])
                } else {
                    ws.u6[j].dot(&ws.sdot[k]) + ws.c[j].dot(&ws.sw[k])
                };
            }
        }
    }

    /// Coriolis matrix `C(q, q')`: `C q' = h(q, q') - g(q)` and `M'(q) - 2C(q, q')` is
    /// skew-symmetric (the passivity property used by (33)).
    pub fn coriolis_matrix(&self, q: &DVector<f64>, qd: &DVector<f64>) -> DMatrix<f64> {
        let mut ws = self.workspace();
        let mut c = DMatrix::zeros(self.dof(), self.dof());
        self.coriolis_matrix_with(&mut ws, q.as_slice(), qd.as_slice(), &mut c);
        c
    }
}

impl Chain {
    /// The Christoffel product `C(q, a) b` with [`Chain::world_kinematics`] done, into
    /// `ws.tau`: the symmetric bilinear form of the velocity-product torque
    /// `Q(v) = h(q, v) - g(q)`, i.e. `½(Q(a + b) - Q(a) - Q(b))`, in one base-frame RNEA pass.
    ///
    /// Polarising each quadratic term of the RNEA (the same recursion as `bias_world`, without
    /// gravity): with `vᵃᵢ = Σ_{k≤i} Sₖ aₖ`, `vᵇᵢ` likewise,
    /// `αᵢ = Σ_{k≤i} ½(vᵃₖ × Sₖ bₖ + vᵇₖ × Sₖ aₖ)` and
    /// `fᵢ = Iᵢ αᵢ + ½(vᵃᵢ ×* Iᵢ vᵇᵢ + vᵇᵢ ×* Iᵢ vᵃᵢ)`, `τᵢ = Sᵢᵀ Σ_{k≥i} fₖ`.
    /// With `a = b = q'` this is `C(q, q') q'`; the C is the Christoffel-consistent one of
    /// [`Chain::coriolis_matrix`] (symmetric in its velocity arguments, `docs/dynamics.md`).
    #[allow(clippy::needless_range_loop)] // several arrays indexed by joint
    pub(crate) fn coriolis_product_world(&self, ws: &mut Workspace, a: &[f64], b: &[f64]) {
        let n = self.dof();
        let mut va = Vector6::zeros();
        let mut vb = Vector6::zeros();
        let mut acc = Vector6::zeros();
        for i in 0..n {
            let ja = ws.sw[i] * a[i];
            let jb = ws.sw[i] * b[i];
            va += ja;
            vb += jb;
            acc += (cross_motion(&va, &jb) + cross_motion(&vb, &ja)) * 0.5;
            let iw = &ws.iw[i];
            ws.f[i] = iw.mul_motion(&acc)
                + (cross_force(&va, &iw.mul_motion(&vb)) + cross_force(&vb, &iw.mul_motion(&va)))
                    * 0.5;
        }
        let mut f = Vector6::zeros();
        for i in (0..n).rev() {
            f += ws.f[i];
            ws.tau[i] = ws.sw[i].dot(&f);
        }
    }

    /// The mass matrix `M(q)` (armature included) into `m` and the Christoffel product
    /// `C(q, a) b` into `cab`, sharing one kinematics pass: CRBA (RBDA §6.2) plus one
    /// polarised RNEA pass (see `coriolis_product_world`). `C(q, a) b = C(q, b) a`.
    ///
    /// # Panics
    /// If a slice length, `m`'s shape or the workspace size differs from [`Chain::dof`].
    pub fn mass_matrix_and_coriolis_product_with(
        &self,
        ws: &mut Workspace,
        q: &[f64],
        a: &[f64],
        b: &[f64],
        m: &mut DMatrix<f64>,
        cab: &mut [f64],
    ) {
        check(
            ws,
            self.dof(),
            &[q.len(), a.len(), b.len(), cab.len(), m.nrows(), m.ncols()],
        );
        self.world_kinematics(ws, q);
        self.crba_core(ws, m);
        self.coriolis_product_world(ws, a, b);
        cab.copy_from_slice(&ws.tau);
    }
}
