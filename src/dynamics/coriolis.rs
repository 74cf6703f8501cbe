//! A Coriolis matrix `C(q, q')` with `C q' = h(q, q') - g(q)` and `M' - 2C` skew-symmetric,
//! in O(n²), after S. Echeandia and P. M. Wensing, "Numerical methods to compute the Coriolis
//! matrix and Christoffel symbols for rigid-body systems", J. Comput. Nonlinear Dynam. 16(9),
//! 2021. The construction and the proof of skew-symmetry are in `docs/dynamics.md`.

use nalgebra::{DMatrix, DVector, Vector6};

use super::chain::{Chain, Workspace};
use super::compact::{Frame, SymInertia, add, cross, dot, madd, scale};
use super::rnea::check;
use super::spatial::{cross_force_bar_matrix, cross_motion, cross_motion_matrix};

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
    /// The fused kernel behind [`Chain::mass_matrix_and_coriolis_product_with`] and
    /// [`Chain::mass_matrix_with`]: one base-frame kinematics pass (`compact.rs`), then
    /// the CRBA (RBDA §6.2, Table 6.2, in base coordinates: composite inertias are plain sums,
    /// `M_ik = S_iᵀ (I^c_k S_k)` for `i <= k`) into `m` (full symmetric `n×n`, so row- and
    /// column-major alike, armature on the diagonal), and, with `COR`, the Christoffel product
    /// `C(q, a) b` into `cab`.
    ///
    /// The Christoffel product is the symmetric bilinear form of the velocity-product torque
    /// `Q(v) = h(q, v) - g(q)`, i.e. `½(Q(a + b) - Q(a) - Q(b))`, in one base-frame RNEA pass
    /// (RBDA §5.3) with each quadratic term polarised: with `vᵃᵢ = Σ_{k≤i} Sₖ aₖ`, `vᵇᵢ`
    /// likewise, `αᵢ = Σ_{k≤i} ½(vᵃₖ × Sₖ bₖ + vᵇₖ × Sₖ aₖ)` and
    /// `fᵢ = Iᵢ αᵢ + ½(vᵃᵢ ×* Iᵢ vᵇᵢ + vᵇᵢ ×* Iᵢ vᵃᵢ)`, `τᵢ = Sᵢᵀ Σ_{k≥i} fₖ`. The two
    /// motion products of `αᵢ` are one, `½(bₖ vᵃₖ₋₁ + aₖ vᵇₖ₋₁) × Sₖ`, since `×` is linear in
    /// its first argument and `Sₖ × Sₖ = 0`. With `a = b = q'` this is `C(q, q') q'`; the C
    /// is the Christoffel-consistent one of [`Chain::coriolis_matrix`] (symmetric in its
    /// velocity arguments, `docs/dynamics.md`).
    #[allow(clippy::needless_range_loop)] // several arrays indexed by joint
    #[inline]
    pub(crate) fn mass_and_coriolis_core<const COR: bool>(
        &self,
        ws: &mut Workspace,
        q: &[f64],
        a: &[f64],
        b: &[f64],
        m: &mut [f64],
        cab: &mut [f64],
    ) {
        let n = self.dof();
        assert!(m.len() == n * n && q.len() == n && ws.wb.len() == n);
        if COR {
            assert!(a.len() == n && b.len() == n && cab.len() == n);
        }
        let wb = &mut ws.wb[..n];
        let mut frame = Frame::IDENTITY;
        let (mut va_w, mut va_l, mut vb_w, mut vb_l) = ([0.0; 3], [0.0; 3], [0.0; 3], [0.0; 3]);
        let (mut acc_w, mut acc_l) = ([0.0; 3], [0.0; 3]);
        for i in 0..n {
            let (x0, sw, sl, iw) = self.joints[i].fast.step(&frame, q[i]);
            frame = x0;
            let body = &mut wb[i];
            if COR {
                let (ai, bi) = (a[i], b[i]);
                // αᵢ += x × Sᵢ with x = ½(bᵢ vᵃᵢ₋₁ + aᵢ vᵇᵢ₋₁) (RBDA eq. 2.31 for ×).
                let (hb, ha) = (0.5 * bi, 0.5 * ai);
                let x_w = madd(&scale(&va_w, hb), ha, &vb_w);
                let x_l = madd(&scale(&va_l, hb), ha, &vb_l);
                acc_w = add(&acc_w, &cross(&x_w, &sw));
                acc_l = add(&acc_l, &add(&cross(&x_w, &sl), &cross(&x_l, &sw)));
                va_w = madd(&va_w, ai, &sw);
                va_l = madd(&va_l, ai, &sl);
                vb_w = madd(&vb_w, bi, &sw);
                vb_l = madd(&vb_l, bi, &sl);
                // About the centre of mass c (docs/dynamics.md, "The one-pass Christoffel
                // product"): I v = [I_c ω + c × f; f] with f = m(v + ω × c), and
                // v ×* I v = [ω × I_c ω + c × (ω × f); ω × f], so that fᵢ = [I_c α + c × g
                // + ½(ωᵃ × I_c ωᵇ + ωᵇ × I_c ωᵃ); g] with
                // g = m(½(ωᵃ × uᵇ + ωᵇ × uᵃ) + α + α_ω × c) and uᵃ = vᵃ + ωᵃ × c.
                let c = &iw.c;
                let ua = add(&va_l, &cross(&va_w, c));
                let ub = add(&vb_l, &cross(&vb_w, c));
                let quad = add(&cross(&va_w, &ub), &cross(&vb_w, &ua));
                let g = scale(&madd(&add(&acc_l, &cross(&acc_w, c)), 0.5, &quad), iw.m);
                let mut n_c = add(&iw.ic_mul(&acc_w), &cross(c, &g));
                if !iw.iso {
                    let t = add(
                        &cross(&va_w, &iw.ic_mul(&vb_w)),
                        &cross(&vb_w, &iw.ic_mul(&va_w)),
                    );
                    n_c = madd(&n_c, 0.5, &t);
                }
                body.fn_ = n_c;
                body.ff = g;
            }
            body.sw = sw;
            body.sl = sl;
            body.inertia = iw.about_origin();
        }
        let mut ic = SymInertia::default();
        let (mut fs_n, mut fs_f) = ([0.0; 3], [0.0; 3]);
        for k in (0..n).rev() {
            let bk = &wb[k];
            ic.add_assign(&bk.inertia);
            let (f_n, f_f) = ic.mul_motion(&bk.sw, &bk.sl);
            m[k * n + k] = dot(&bk.sw, &f_n) + dot(&bk.sl, &f_f) + self.joints[k].armature;
            for i in 0..k {
                let bi = &wb[i];
                let mik = dot(&bi.sw, &f_n) + dot(&bi.sl, &f_f);
                m[i * n + k] = mik;
                m[k * n + i] = mik;
            }
            if COR {
                fs_n = add(&fs_n, &bk.fn_);
                fs_f = add(&fs_f, &bk.ff);
                cab[k] = dot(&bk.sw, &fs_n) + dot(&bk.sl, &fs_f);
            }
        }
    }

    /// The mass matrix `M(q)` (armature included) into `m` and the Christoffel product
    /// `C(q, a) b` into `cab`, sharing one kinematics pass: CRBA (RBDA §6.2) plus one
    /// polarised RNEA pass (see `mass_and_coriolis_core`). `C(q, a) b = C(q, b) a`.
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
        self.mass_and_coriolis_core::<true>(ws, q, a, b, m.as_mut_slice(), cab);
    }
}
