//! Rigid-body dynamics of serial manipulators on a fixed base: the plant `H_p` of the paper,
//! `M(q) q'' + C(q, q') q' + g(q) = tau` (30).
//!
//! A [`Chain`] is a serial chain of rigid bodies joined by revolute and prismatic joints
//! (fixed joints are merged into their parent body), built by hand with [`ChainBuilder`] or
//! loaded from URDF ([`Chain::from_urdf_file`], see [`urdf`]). The algorithms follow
//! R. Featherstone, *Rigid Body Dynamics Algorithms*, Springer 2008 (RBDA):
//!
//! | quantity | method | cost | RBDA |
//! |---|---|---|---|
//! | `tau` (inverse dynamics) | [`Chain::inverse_dynamics`] — RNEA | O(n) | §5.3 |
//! | `M(q)` | [`Chain::mass_matrix`] — CRBA | O(n²) | §6.2 |
//! | `q''` (forward dynamics) | [`Chain::forward_dynamics`] — see below | O(n) / O(n³) | §7.3, §6.1 |
//! | `g(q)` | [`Chain::gravity_torque`] — RNEA with `q' = q'' = 0` | O(n) | §5.3 |
//! | `C(q, q')` | [`Chain::coriolis_matrix`] | O(n²) | Echeandia & Wensing 2021 |
//!
//! ## Equation of motion and guarantees
//! With `D = diag(damping)`, `F_c = diag(friction)` and the armature (rotor inertia) added to
//! the diagonal of `M`, the model is
//! `M(q) q'' + C(q, q') q' + g(q) + D q' + F_c sign(q') = tau`, with `sign(0) = 0`.
//! - [`Chain::inverse_dynamics`] returns the left-hand side; [`Chain::bias_torque`] is the
//!   rigid-body part `h = C q' + g`; [`Chain::friction_torque`] is `D q' + F_c sign(q')`.
//! - [`Chain::mass_matrix`] is symmetric and positive definite whenever every joint carries
//!   some mass or inertia off its axis (checked where it can be at build time; forward
//!   dynamics reports [`SingularMassMatrix`] otherwise).
//! - [`Chain::coriolis_matrix`] satisfies `C q' = h - g` and `M' - 2C` is skew-symmetric
//!   (the passivity property behind (33)).
//! - [`Chain::kinetic_energy`]` = ½ q'ᵀ M q'`; [`Chain::gravity_torque`]` = ∂V/∂q` with
//!   [`Chain::potential_energy`].
//!
//! Units: SI (m, kg, s, rad, N, N m). Spatial vectors are angular-first (RBDA chapter 2).
//! Every `foo(&DVector..)` method allocates; every `foo_with(&mut Workspace, &[f64]..)`
//! variant does not (for the ODE right-hand side). Slices whose length differs from
//! [`Chain::dof`] are programming errors and panic.
//!
//! ```
//! use kairos::dynamics::{Body, ChainBuilder};
//! use nalgebra::{DVector, Isometry3, Vector3};
//! let arm = ChainBuilder::new()
//!     .revolute("shoulder", Isometry3::identity(), -Vector3::y_axis(),
//!               Body::point_mass(1.0, Vector3::new(1.0, 0.0, 0.0)))
//!     .build()
//!     .unwrap();
//! // Horizontal pendulum of 1 kg at 1 m: holding torque m g l = 9.81 N m.
//! let g = arm.gravity_torque(&DVector::from_element(1, 0.0));
//! assert!((g[0] - 9.81).abs() < 1e-12);
//! ```

mod aba;
mod chain;
mod compact;
mod coriolis;
mod crba;
mod rnea;
pub mod spatial;
pub mod urdf;

pub use chain::{
    Body, BodyError, BuildError, Chain, ChainBuilder, JointKind, JointLimit, Workspace,
};
pub use crba::{
    SingularMassMatrix, cholesky_factor_in_place, cholesky_solve_factored, cholesky_solve_in_place,
};
pub(crate) use crba::{dense_cholesky_factor, dense_cholesky_solve, dense_cholesky_solve_in_place};
pub use urdf::{InertialError, UrdfError};

use nalgebra::DVector;

impl Chain {
    /// Forward dynamics `q''` into `qdd`, by the faster of the two methods for small arms
    /// (the ABA; see `docs/performance.md`, "Rigid-body dynamics").
    ///
    /// # Panics
    /// If a slice length or the workspace size differs from [`Chain::dof`].
    pub fn forward_dynamics_with(
        &self,
        ws: &mut Workspace,
        q: &[f64],
        qd: &[f64],
        tau: &[f64],
        qdd: &mut [f64],
    ) -> Result<(), SingularMassMatrix> {
        self.forward_dynamics_aba_with(ws, q, qd, tau, qdd)
    }

    /// Forward dynamics: `q''` solving
    /// `M q'' = tau - C q' - g - D q' - F_c sign(q')`; `Err` if `M` is singular here.
    pub fn try_forward_dynamics(
        &self,
        q: &DVector<f64>,
        qd: &DVector<f64>,
        tau: &DVector<f64>,
    ) -> Result<DVector<f64>, SingularMassMatrix> {
        let mut ws = self.workspace();
        let mut qdd = DVector::zeros(self.dof());
        self.forward_dynamics_with(
            &mut ws,
            q.as_slice(),
            qd.as_slice(),
            tau.as_slice(),
            qdd.as_mut_slice(),
        )?;
        Ok(qdd)
    }

    /// Forward dynamics as [`Chain::try_forward_dynamics`]; all entries are NaN if the mass
    /// matrix is singular at this state (impossible for chains whose every body has mass or
    /// inertia off the joint axes, such as `pbasc_arm.urdf` and `ur5_like.urdf`).
    pub fn forward_dynamics(
        &self,
        q: &DVector<f64>,
        qd: &DVector<f64>,
        tau: &DVector<f64>,
    ) -> DVector<f64> {
        self.try_forward_dynamics(q, qd, tau)
            .unwrap_or_else(|_| DVector::from_element(self.dof(), f64::NAN))
    }
}
