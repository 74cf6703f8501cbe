//! The serial-chain model: bodies, joints, the hand builder, and the per-call workspace.

use nalgebra::{DMatrix, Isometry3, Matrix3, Matrix6, Unit, Vector3, Vector6};
use thiserror::Error;

use super::compact::{JointConsts, WorldBody};
use super::spatial::{RigidInertia, Xform};

/// Mass properties of one rigid body, in the body's own frame (the frame of the joint that
/// carries it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Body {
    /// Mass (kg), `>= 0`.
    pub mass: f64,
    /// Centre of mass in the body frame (m).
    pub com: Vector3<f64>,
    /// Rotational inertia about the centre of mass, body-frame axes (kg m²); symmetric
    /// positive semi-definite. Zero for a point mass.
    pub inertia: Matrix3<f64>,
}

impl Body {
    /// A body with the given mass, centre of mass and inertia about the centre of mass.
    pub fn new(mass: f64, com: Vector3<f64>, inertia: Matrix3<f64>) -> Self {
        Self { mass, com, inertia }
    }

    /// A point mass (zero rotational inertia about its own centre).
    pub fn point_mass(mass: f64, com: Vector3<f64>) -> Self {
        Self::new(mass, com, Matrix3::zeros())
    }

    /// A massless body (a URDF link without `<inertial>`).
    pub fn massless() -> Self {
        Self::new(0.0, Vector3::zeros(), Matrix3::zeros())
    }

    pub(crate) fn validate(&self) -> Result<(), BodyError> {
        if !(self.mass.is_finite() && self.mass >= 0.0) {
            return Err(BodyError::Mass { mass: self.mass });
        }
        if !self.com.iter().all(|c| c.is_finite()) {
            return Err(BodyError::ComNotFinite);
        }
        let i = &self.inertia;
        if !i.iter().all(|c| c.is_finite()) {
            return Err(BodyError::InertiaNotFinite);
        }
        let scale = i.abs().max().max(f64::MIN_POSITIVE);
        if (i - i.transpose()).abs().max() > 1e-9 * scale {
            return Err(BodyError::NotSymmetric);
        }
        let eig = i.symmetric_eigenvalues();
        if eig.min() < -1e-9 * scale {
            return Err(BodyError::NotPsd {
                eigenvalue: eig.min(),
            });
        }
        Ok(())
    }
}

/// Why a body's mass properties are not physical ([`BuildError::InvalidBody`]).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum BodyError {
    /// A negative or non-finite mass.
    #[error("mass {mass} kg is not finite and non-negative")]
    Mass {
        /// The mass (kg).
        mass: f64,
    },
    /// A non-finite centre of mass.
    #[error("centre of mass is not finite")]
    ComNotFinite,
    /// A non-finite inertia tensor.
    #[error("inertia tensor is not finite")]
    InertiaNotFinite,
    /// An inertia tensor that is not symmetric (relative tolerance 1e-9).
    #[error("inertia tensor is not symmetric")]
    NotSymmetric,
    /// An inertia tensor with a negative eigenvalue (relative tolerance 1e-9).
    #[error("inertia tensor is not positive semi-definite (eigenvalue {eigenvalue:e} kg m^2)")]
    NotPsd {
        /// The smallest eigenvalue (kg m²).
        eigenvalue: f64,
    },
}

/// The type of a movable joint. Fixed joints are merged away when the chain is built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the joint axis; `q` in rad.
    Revolute,
    /// Translation along the joint axis; `q` in m.
    Prismatic,
}

/// Joint limits as read from a URDF `<limit>` element. Reported, never enforced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimit {
    /// Lower position limit (rad or m); `-inf` if none.
    pub lower: f64,
    /// Upper position limit (rad or m); `+inf` if none.
    pub upper: f64,
    /// Maximum effort (N m or N); `+inf` if none.
    pub effort: f64,
    /// Maximum speed (rad/s or m/s); `+inf` if none.
    pub velocity: f64,
}

/// One movable joint and the body it carries (after merging fixed joints).
#[derive(Clone, Debug)]
pub(crate) struct Joint {
    pub kind: JointKind,
    /// Parent body frame -> joint frame at q = 0.
    pub x_tree: Xform,
    /// Unit axis in the joint (= body) frame.
    pub axis: Vector3<f64>,
    /// Motion subspace `S` in body coordinates: `[a; 0]` or `[0; a]`.
    pub s: Vector6<f64>,
    /// Spatial inertia of the body (all merged fixed bodies included), body frame.
    pub inertia: RigidInertia,
    /// Viscous damping (N m s/rad or N s/m).
    pub damping: f64,
    /// Coulomb friction (N m or N).
    pub friction: f64,
    /// Rotor inertia reflected to the joint (kg m² or kg).
    pub armature: f64,
    /// `Some((k, sign))` if the axis is exactly `sign * e_k` (a fast path in [`Joint::xform`]).
    pub principal: Option<(usize, f64)>,
    /// The same, prepared for the plain-array kinematics step (`compact.rs`).
    pub fast: JointConsts,
}

impl Joint {
    /// The parent -> body transform `X_J(q) X_T` at joint position `q`. Axes along a
    /// coordinate axis (most URDFs) take a fast path that touches two rows of `E`.
    #[inline(always)]
    pub fn xform(&self, q: f64) -> Xform {
        match (self.kind, self.principal) {
            (JointKind::Revolute, Some((k, sign))) => {
                let (s, c) = q.sin_cos();
                let s = s * sign;
                let t = &self.x_tree.rot;
                let mut rot = *t;
                // E = E_J E_T with E_J the transposed rotation about e_k: rows i, j mix.
                let (i, j) = match k {
                    0 => (1, 2),
                    1 => (2, 0),
                    _ => (0, 1),
                };
                for col in 0..3 {
                    let (ti, tj) = (t[(i, col)], t[(j, col)]);
                    rot[(i, col)] = c * ti + s * tj;
                    rot[(j, col)] = c * tj - s * ti;
                }
                Xform {
                    rot,
                    trans: self.x_tree.trans,
                }
            }
            _ => self.joint_xform(q).compose(&self.x_tree),
        }
    }

    /// The joint transform `X_J(q)` from the joint's pre-motion frame to the body frame.
    #[inline(always)]
    pub fn joint_xform(&self, q: f64) -> Xform {
        match self.kind {
            JointKind::Revolute => {
                // Rodrigues: R = 1 + s a× + (1 - c) a× a×; E = Rᵀ.
                let (s, c) = q.sin_cos();
                let a = &self.axis;
                let t = 1.0 - c;
                let rot = Matrix3::new(
                    t * a.x * a.x + c,
                    t * a.x * a.y + s * a.z,
                    t * a.x * a.z - s * a.y,
                    t * a.x * a.y - s * a.z,
                    t * a.y * a.y + c,
                    t * a.y * a.z + s * a.x,
                    t * a.x * a.z + s * a.y,
                    t * a.y * a.z - s * a.x,
                    t * a.z * a.z + c,
                );
                Xform {
                    rot,
                    trans: Vector3::zeros(),
                }
            }
            JointKind::Prismatic => Xform {
                rot: Matrix3::identity(),
                trans: self.axis * q,
            },
        }
    }
}

/// Why a hand-built chain was rejected by [`ChainBuilder::build`].
#[derive(Debug, Error, Clone, PartialEq)]
pub enum BuildError {
    /// A joint modifier (`damping`, `friction`, `armature`, `limit`) came before any joint.
    #[error("`{0}` was called before any movable joint was added; the chain was not built")]
    ModifierBeforeJoint(&'static str),
    /// A body's mass properties are not physical.
    #[error("body of `{joint}`: {reason}; the chain was not built")]
    InvalidBody {
        /// Joint (or fixed attachment) carrying the body.
        joint: String,
        /// What is wrong.
        reason: BodyError,
    },
    /// A joint parameter is not finite or negative.
    #[error("joint `{joint}`: {what}; the chain was not built")]
    InvalidParameter {
        /// Joint name.
        joint: String,
        /// What is wrong.
        what: String,
    },
    /// Two joints share a name.
    #[error("two joints are named `{0}`; names must be unique, the chain was not built")]
    DuplicateName(String),
    /// The chain has no movable joint.
    #[error("the chain has no movable joint; there is nothing to simulate")]
    NoJoints,
    /// Everything beyond this joint is massless, so its mass matrix row is zero.
    #[error(
        "everything carried by joint `{0}` is massless and without inertia, so the mass \
         matrix would be singular; give the body mass or inertia, or an armature"
    )]
    MasslessSubtree(String),
}

#[derive(Clone, Debug)]
struct PendingJoint {
    name: String,
    kind: JointKind,
    parent_to_joint: Isometry3<f64>,
    axis: Unit<Vector3<f64>>,
    body: RigidInertia,
    damping: f64,
    friction: f64,
    armature: f64,
    limit: Option<JointLimit>,
}

/// Builds a [`Chain`] by hand, joint by joint from the fixed base.
///
/// Frames: each movable joint has a frame, placed by `parent_to_joint` (the pose of the joint
/// frame in the previous body's frame at `q = 0`, or in the base frame for the first joint);
/// the joint axis and the body are given in that frame. `fixed` attaches a body rigidly to the
/// previous body (or to the base, where it is ignored) and offsets the next joint.
///
/// ```
/// use kairos::dynamics::{Body, ChainBuilder};
/// use nalgebra::{Isometry3, Vector3};
/// // A 1-DOF pendulum: 1 kg at 0.5 m along x, rotating about y.
/// let pendulum = ChainBuilder::new()
///     .revolute("hinge", Isometry3::identity(), Vector3::y_axis(),
///               Body::point_mass(1.0, Vector3::new(0.5, 0.0, 0.0)))
///     .build()
///     .unwrap();
/// assert_eq!(pendulum.dof(), 1);
/// ```
#[derive(Clone, Debug, Default)]
pub struct ChainBuilder {
    joints: Vec<PendingJoint>,
    /// Pose of the current attachment frame in the last movable body's frame (or the base).
    offset: Isometry3<f64>,
    error: Option<BuildError>,
    gravity: Option<Vector3<f64>>,
}

impl ChainBuilder {
    /// An empty chain on a fixed base.
    pub fn new() -> Self {
        Self {
            offset: Isometry3::identity(),
            ..Default::default()
        }
    }

    fn push(
        mut self,
        name: &str,
        kind: JointKind,
        parent_to_joint: Isometry3<f64>,
        axis: Unit<Vector3<f64>>,
        body: Body,
    ) -> Self {
        if self.error.is_none()
            && let Err(reason) = body.validate()
        {
            self.error = Some(BuildError::InvalidBody {
                joint: name.to_string(),
                reason,
            });
        }
        let pose = self.offset * parent_to_joint;
        self.offset = Isometry3::identity();
        self.joints.push(PendingJoint {
            name: name.to_string(),
            kind,
            parent_to_joint: pose,
            axis,
            body: RigidInertia::from_com(body.mass, &body.com, &body.inertia),
            damping: 0.0,
            friction: 0.0,
            armature: 0.0,
            limit: None,
        });
        self
    }

    /// Adds a revolute joint about `axis` (joint frame) carrying `body` (joint frame).
    pub fn revolute(
        self,
        name: &str,
        parent_to_joint: Isometry3<f64>,
        axis: Unit<Vector3<f64>>,
        body: Body,
    ) -> Self {
        self.push(name, JointKind::Revolute, parent_to_joint, axis, body)
    }

    /// Adds a prismatic joint along `axis` (joint frame) carrying `body` (joint frame).
    pub fn prismatic(
        self,
        name: &str,
        parent_to_joint: Isometry3<f64>,
        axis: Unit<Vector3<f64>>,
        body: Body,
    ) -> Self {
        self.push(name, JointKind::Prismatic, parent_to_joint, axis, body)
    }

    /// Attaches `body` rigidly at `parent_to_child` (pose in the previous body's frame); the
    /// body is merged into the previous body (RBDA §4.1: a fixed joint makes one rigid body)
    /// and the next joint is placed relative to `parent_to_child`. Bodies fixed to the base
    /// are ignored (they never move).
    pub fn fixed(mut self, name: &str, parent_to_child: Isometry3<f64>, body: Body) -> Self {
        if self.error.is_none()
            && let Err(reason) = body.validate()
        {
            self.error = Some(BuildError::InvalidBody {
                joint: name.to_string(),
                reason,
            });
        }
        let pose = self.offset * parent_to_child;
        if let Some(last) = self.joints.last_mut() {
            let child = RigidInertia::from_com(body.mass, &body.com, &body.inertia);
            last.body = last
                .body
                .add(&child.transform_to_parent(&Xform::from_pose(&pose)));
        }
        self.offset = pose;
        self
    }

    /// Adds a movable joint with a precomputed body inertia (used by the URDF loader).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn push_raw(
        mut self,
        name: &str,
        kind: JointKind,
        parent_to_joint: Isometry3<f64>,
        axis: Unit<Vector3<f64>>,
        body: RigidInertia,
        damping: f64,
        friction: f64,
        limit: Option<JointLimit>,
    ) -> Self {
        self.joints.push(PendingJoint {
            name: name.to_string(),
            kind,
            parent_to_joint,
            axis,
            body,
            damping,
            friction,
            armature: 0.0,
            limit,
        });
        self
    }

    fn modify(mut self, what: &'static str, f: impl FnOnce(&mut PendingJoint)) -> Self {
        match self.joints.last_mut() {
            Some(j) => f(j),
            None => {
                self.error
                    .get_or_insert(BuildError::ModifierBeforeJoint(what));
            }
        }
        self
    }

    /// Viscous damping of the last joint (N m s/rad or N s/m): torque `-d q'`.
    pub fn damping(self, d: f64) -> Self {
        self.modify("damping", |j| j.damping = d)
    }

    /// Coulomb friction of the last joint (N m or N): torque `-f sign(q')`.
    pub fn friction(self, f: f64) -> Self {
        self.modify("friction", |j| j.friction = f)
    }

    /// Rotor inertia reflected to the last joint (kg m² or kg), added to the diagonal of M.
    pub fn armature(self, a: f64) -> Self {
        self.modify("armature", |j| j.armature = a)
    }

    /// Limits of the last joint (reported by [`Chain::joint_limits`], not enforced).
    pub fn limit(self, limit: JointLimit) -> Self {
        self.modify("limit", |j| j.limit = Some(limit))
    }

    /// Gravity acceleration in the base frame (m/s²); default `(0, 0, -9.81)`.
    pub fn gravity(mut self, g: Vector3<f64>) -> Self {
        self.gravity = Some(g);
        self
    }

    /// Checks the chain and builds it.
    pub fn build(self) -> Result<Chain, BuildError> {
        if let Some(e) = self.error {
            return Err(e);
        }
        if self.joints.is_empty() {
            return Err(BuildError::NoJoints);
        }
        let mut names: Vec<&str> = self.joints.iter().map(|j| j.name.as_str()).collect();
        names.sort_unstable();
        if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
            return Err(BuildError::DuplicateName(w[0].to_string()));
        }
        for j in &self.joints {
            for (what, v) in [
                ("damping", j.damping),
                ("friction", j.friction),
                ("armature", j.armature),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(BuildError::InvalidParameter {
                        joint: j.name.clone(),
                        what: format!("{what} {v} is not finite and non-negative"),
                    });
                }
            }
            let p = &j.parent_to_joint;
            if !(p.translation.vector.iter().all(|x| x.is_finite())
                && p.rotation.coords.iter().all(|x| x.is_finite())
                && j.axis.iter().all(|x| x.is_finite()))
            {
                return Err(BuildError::InvalidParameter {
                    joint: j.name.clone(),
                    what: "origin or axis is not finite".into(),
                });
            }
        }
        let joints: Vec<Joint> = self
            .joints
            .iter()
            .map(|j| {
                let a = j.axis.into_inner();
                let s = match j.kind {
                    JointKind::Revolute => Vector6::new(a.x, a.y, a.z, 0.0, 0.0, 0.0),
                    JointKind::Prismatic => Vector6::new(0.0, 0.0, 0.0, a.x, a.y, a.z),
                };
                let principal = (0..3).find_map(|k| {
                    let mut e = Vector3::zeros();
                    e[k] = 1.0;
                    if a == e {
                        Some((k, 1.0))
                    } else if a == -e {
                        Some((k, -1.0))
                    } else {
                        None
                    }
                });
                let x_tree = Xform::from_pose(&j.parent_to_joint);
                let fast = JointConsts::new(
                    &x_tree,
                    a.into(),
                    principal,
                    j.kind == JointKind::Revolute,
                    &j.body,
                );
                Joint {
                    kind: j.kind,
                    principal,
                    fast,
                    x_tree,
                    axis: a,
                    s,
                    inertia: j.body,
                    damping: j.damping,
                    friction: j.friction,
                    armature: j.armature,
                }
            })
            .collect();
        // A joint whose whole subtree is massless and inertia-free has a zero row in M.
        let mut carried = 0.0f64;
        for (j, p) in joints.iter().zip(&self.joints).rev() {
            carried += j.inertia.mass + j.inertia.ibar.abs().max();
            if carried == 0.0 && j.armature == 0.0 {
                return Err(BuildError::MasslessSubtree(p.name.clone()));
            }
        }
        Ok(Chain {
            joint_names: self.joints.iter().map(|j| j.name.clone()).collect(),
            joint_limits: self.joints.iter().map(|j| j.limit).collect(),
            joints,
            gravity: self.gravity.unwrap_or(Vector3::new(0.0, 0.0, -9.81)),
        })
    }
}

/// A serial kinematic chain of rigid bodies on a fixed base, with revolute and prismatic
/// joints (fixed joints merged). See the [module docs](super) for conventions.
#[derive(Clone, Debug)]
pub struct Chain {
    pub(crate) joints: Vec<Joint>,
    pub(crate) joint_names: Vec<String>,
    pub(crate) joint_limits: Vec<Option<JointLimit>>,
    pub(crate) gravity: Vector3<f64>,
}

impl Chain {
    /// Number of degrees of freedom (movable joints).
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// Viscous damping of joint `j` (0-based; N m s/rad or N s/m), the `D` of `D q'`.
    ///
    /// # Panics
    /// If `j >= dof()`.
    pub fn joint_damping(&self, j: usize) -> f64 {
        self.joints[j].damping
    }

    /// Names of the movable joints, base to tip.
    pub fn joint_names(&self) -> &[String] {
        &self.joint_names
    }

    /// Limits of the movable joints (`None` where none were given). Not enforced.
    pub fn joint_limits(&self) -> &[Option<JointLimit>] {
        &self.joint_limits
    }

    /// Joint types, base to tip.
    pub fn joint_kinds(&self) -> Vec<JointKind> {
        self.joints.iter().map(|j| j.kind).collect()
    }

    /// Gravity acceleration in the base frame (m/s²).
    pub fn gravity(&self) -> Vector3<f64> {
        self.gravity
    }

    /// Sets gravity acceleration in the base frame (m/s²); default `(0, 0, -9.81)`.
    pub fn set_gravity(&mut self, g: Vector3<f64>) {
        self.gravity = g;
    }

    /// Viscous damping coefficients per joint (N m s/rad or N s/m).
    pub fn damping(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.damping).collect()
    }

    /// Coulomb friction per joint (N m or N).
    pub fn friction(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.friction).collect()
    }

    /// Rotor inertias per joint (kg m² or kg).
    pub fn armature(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.armature).collect()
    }

    /// Sets the viscous damping of joint `i` (`d >= 0`); `None` if out of range or invalid.
    pub fn set_damping(&mut self, i: usize, d: f64) -> Option<()> {
        (d.is_finite() && d >= 0.0).then_some(())?;
        self.joints.get_mut(i)?.damping = d;
        Some(())
    }

    /// Sets the Coulomb friction of joint `i` (`f >= 0`); `None` if out of range or invalid.
    pub fn set_friction(&mut self, i: usize, f: f64) -> Option<()> {
        (f.is_finite() && f >= 0.0).then_some(())?;
        self.joints.get_mut(i)?.friction = f;
        Some(())
    }

    /// Sets the armature (rotor inertia) of joint `i` (`a >= 0`); `None` if out of range or
    /// invalid.
    pub fn set_armature(&mut self, i: usize, a: f64) -> Option<()> {
        (a.is_finite() && a >= 0.0).then_some(())?;
        self.joints.get_mut(i)?.armature = a;
        Some(())
    }

    /// Total moving mass (kg): everything not fixed to the base.
    pub fn total_mass(&self) -> f64 {
        self.joints.iter().map(|j| j.inertia.mass).sum()
    }

    /// Preallocated scratch memory for the `*_with` methods of this chain.
    pub fn workspace(&self) -> Workspace {
        Workspace::new(self.dof())
    }
}

/// Scratch memory for the allocation-free `*_with` methods (one per chain size; reuse it
/// across calls). Contents between calls are unspecified.
#[derive(Clone, Debug)]
pub struct Workspace {
    pub(crate) n: usize,
    pub(crate) x: Vec<Xform>,
    pub(crate) x0: Vec<Xform>,
    pub(crate) v: Vec<Vector6<f64>>,
    pub(crate) a: Vec<Vector6<f64>>,
    pub(crate) f: Vec<Vector6<f64>>,
    pub(crate) c: Vec<Vector6<f64>>,
    pub(crate) u6: Vec<Vector6<f64>>,
    pub(crate) d: Vec<f64>,
    pub(crate) u: Vec<f64>,
    pub(crate) ic: Vec<RigidInertia>,
    pub(crate) iw: Vec<RigidInertia>,
    pub(crate) b6: Vec<Matrix6<f64>>,
    pub(crate) sw: Vec<Vector6<f64>>,
    pub(crate) sdot: Vec<Vector6<f64>>,
    pub(crate) tau: Vec<f64>,
    pub(crate) m: DMatrix<f64>,
    pub(crate) wb: Vec<WorldBody>,
}

impl Workspace {
    /// Scratch memory for a chain with `n` degrees of freedom.
    pub fn new(n: usize) -> Self {
        let z6 = Vector6::zeros();
        Self {
            n,
            x: vec![Xform::identity(); n],
            x0: vec![Xform::identity(); n],
            v: vec![z6; n],
            a: vec![z6; n],
            f: vec![z6; n],
            c: vec![z6; n],
            u6: vec![z6; n],
            d: vec![0.0; n],
            u: vec![0.0; n],
            ic: vec![RigidInertia::zero(); n],
            iw: vec![RigidInertia::zero(); n],
            b6: vec![Matrix6::zeros(); n],
            sw: vec![z6; n],
            sdot: vec![z6; n],
            tau: vec![0.0; n],
            m: DMatrix::zeros(n, n),
            wb: vec![WorldBody::default(); n],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn principal_axis_fast_path_equals_general_transform() {
        let tree = Isometry3::from_parts(
            Translation3::new(0.1, 0.2, -0.3),
            UnitQuaternion::from_euler_angles(0.4, -1.2, 2.0),
        );
        for k in 0..3 {
            for sign in [1.0, -1.0] {
                let mut axis = Vector3::zeros();
                axis[k] = sign;
                let chain = ChainBuilder::new()
                    .revolute(
                        "j",
                        tree,
                        Unit::new_normalize(axis),
                        Body::point_mass(1.0, Vector3::x()),
                    )
                    .build()
                    .unwrap();
                let j = &chain.joints[0];
                assert_eq!(j.principal, Some((k, sign)));
                for q in [-2.0, 0.3, 1.7] {
                    let fast = j.xform(q);
                    let slow = j.joint_xform(q).compose(&j.x_tree);
                    assert!((fast.rot - slow.rot).abs().max() < 1e-15);
                    assert_eq!(fast.trans, slow.trans);
                }
            }
        }
    }
}
