//! Base-frame kinematics shared by the ABA, the CRBA and the Coriolis matrix, and the
//! articulated-body algorithm (ABA, RBDA §7.3, Table 7.1) for forward dynamics in O(n).
//!
//! All quantities here are expressed in base coordinates (the formulation Pinocchio uses):
//! the articulated inertias of a child and its parent are then in the same frame and are
//! added without a 6×6 congruence transform (RBDA §7.3 notes the choice of frame is free).

use nalgebra::Vector6;

use super::chain::{Chain, Workspace};
use super::compact::Frame;
use super::crba::SingularMassMatrix;
use super::rnea::check;
use super::spatial::{ArticulatedInertia, cross_force, cross_motion};

impl Chain {
    /// Fills, for every body i at `q`: `ws.x0[i]` (base -> i),
    /// `ws.sw[i]` (joint axis as a base-frame motion vector) and `ws.iw[i]` (body inertia in
    /// base coordinates), by the plain-array step of `compact.rs`.
    #[inline]
    pub(crate) fn world_kinematics(&self, ws: &mut Workspace, q: &[f64]) {
        let mut frame = Frame::IDENTITY;
        for (i, j) in self.joints.iter().enumerate() {
            let (x0, sw, sl, iw) = j.fast.step(&frame, q[i]);
            ws.sw[i] = Vector6::new(sw[0], sw[1], sw[2], sl[0], sl[1], sl[2]);
            ws.iw[i] = iw.about_origin().to_rigid();
            ws.x0[i] = x0.to_xform();
            frame = x0;
        }
    }

    /// Forward dynamics by the ABA: solves `M q'' = tau - h(q, q') - D q' - F_c sign(q')`
    /// into `qdd`. The armature enters as a joint-space inertia added to `Dᵢ = Sᵢᵀ Uᵢ`
    /// (equivalent to adding it to the diagonal of M).
    ///
    /// # Panics
    /// If a slice length or the workspace size differs from [`Chain::dof`].
    #[allow(clippy::needless_range_loop)] // several arrays indexed by joint
    pub fn forward_dynamics_aba_with(
        &self,
        ws: &mut Workspace,
        q: &[f64],
        qd: &[f64],
        tau: &[f64],
        qdd: &mut [f64],
    ) -> Result<(), SingularMassMatrix> {
        let n = self.dof();
        check(ws, n, &[q.len(), qd.len(), tau.len(), qdd.len()]);
        self.friction_torque_with(qd, qdd);
        self.world_kinematics(ws, q);
        // Pass 1: velocities, velocity-product accelerations `c`, bias forces `pA` (kept in
        // `ws.f`).
        let mut v = Vector6::zeros();
        for i in 0..n {
            let vj = ws.sw[i] * qd[i];
            v += vj;
            ws.c[i] = cross_motion(&v, &vj);
            ws.f[i] = cross_force(&v, &ws.iw[i].mul_motion(&v));
        }
        // Pass 2: articulated inertias, tip to base. In one frame the parent's articulated
        // inertia is its own plus the child's seen through the joint: a running sum.
        let mut ia_child = ArticulatedInertia::default();
        let mut pa_child = Vector6::zeros();
        for i in (0..n).rev() {
            let mut ia = ArticulatedInertia::from(&ws.iw[i]);
            ia.add_assign(&ia_child);
            let pa_i = ws.f[i] + pa_child;
            let s = &ws.sw[i];
            let u6 = ia.mul_motion(s);
            let d = s.dot(&u6) + self.joints[i].armature;
            if !d.is_finite() || d <= 0.0 {
                return Err(SingularMassMatrix { joint: i });
            }
            let u = tau[i] - qdd[i] - s.dot(&pa_i);
            ws.u6[i] = u6;
            ws.d[i] = d;
            ws.u[i] = u;
            if i > 0 {
                ia.sub_outer(&u6, d);
                pa_child = pa_i + ia.mul_motion(&ws.c[i]) + u6 * (u / d);
                ia_child = ia;
            }
        }
        // Pass 3: accelerations, base to tip.
        let mut a = self.base_acceleration();
        for i in 0..n {
            a += ws.c[i];
            let qi = (ws.u[i] - ws.u6[i].dot(&a)) / ws.d[i];
            qdd[i] = qi;
            a += ws.sw[i] * qi;
        }
        Ok(())
    }
}
