//! Loading a [`Chain`] from a URDF robot description (parsed by the `urdf-rs` crate).
//!
//! Supported: a kinematic tree whose movable joints (`revolute`, `continuous`, `prismatic`)
//! lie on one path from the root link; `fixed` joints anywhere (their child links are merged
//! into the parent body, side branches included); links without `<inertial>` (massless);
//! `<dynamics damping friction>`; `<limit>` (read and reported, not enforced). Visual and
//! collision geometry, materials, transmissions and Gazebo tags are ignored.
//!
//! Rejected, with an error that names the element: `floating`, `planar` and `spherical`
//! joints, `<mimic>`, two movable branches, a link with two parents (closed loop), cycles,
//! missing links, several or no root links, non-physical inertias (not positive definite, a
//! triangle inequality violated, inertia without mass), a zero axis, XML nested deeper than
//! [`MAX_URDF_DEPTH`] levels; files that are not regular files or exceed [`MAX_URDF_BYTES`].

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Translation3, Unit, UnitQuaternion, Vector3};
use thiserror::Error;

use super::chain::{Body, BodyError, BuildError, Chain, ChainBuilder, JointKind, JointLimit};
use super::spatial::{RigidInertia, Xform};
use crate::scenario::limits::{MAX_URDF_BYTES, MAX_URDF_DEPTH};

/// Why a link's `<inertial>` is not physical ([`UrdfError::InvalidInertial`]). The principal
/// moments `a <= b <= c` are in kg m².
#[derive(Debug, Error, Clone, PartialEq)]
pub enum InertialError {
    /// A non-finite `<origin>`.
    #[error("inertial origin is not finite")]
    OriginNotFinite,
    /// A non-finite mass or inertia entry.
    #[error("mass or inertia is not finite")]
    NotFinite,
    /// A non-zero inertia with a mass that is not positive.
    #[error(
        "mass {mass} kg with a non-zero inertia tensor: a rotational inertia needs a positive mass"
    )]
    InertiaWithoutMass {
        /// The mass (kg).
        mass: f64,
    },
    /// A principal moment that is not positive.
    #[error(
        "inertia tensor is not positive definite (principal moments {a:e}, {b:e}, {c:e} kg m^2)"
    )]
    NotPositiveDefinite {
        /// The smallest principal moment.
        a: f64,
        /// The middle one.
        b: f64,
        /// The largest.
        c: f64,
    },
    /// The two smaller principal moments sum to less than the largest.
    #[error(
        "inertia tensor violates the triangle inequality: principal moments {a:e} + {b:e} < {c:e} kg m^2 (ixx + iyy >= izz and cyclic must hold for any real body)"
    )]
    TriangleInequality {
        /// The smallest principal moment.
        a: f64,
        /// The middle one.
        b: f64,
        /// The largest.
        c: f64,
    },
    /// The body built from it is rejected ([`crate::dynamics::chain::Body`]).
    #[error("{0}")]
    Body(#[from] BodyError),
}

/// Why a URDF robot description could not be turned into a [`Chain`]. Every variant names
/// the file (or `<string>`) and, where there is one, the offending joint or link. In every
/// case no chain is produced.
#[derive(Debug, Error)]
pub enum UrdfError {
    /// The file could not be read.
    #[error("cannot read URDF file `{file}`: {source}; no robot was loaded")]
    Io {
        /// File path.
        file: String,
        /// Underlying I/O error.
        source: std::io::Error,
    },
    /// The XML is not a well-formed URDF document.
    #[error("`{file}` is not valid URDF ({message}); no robot was loaded")]
    Parse {
        /// File path.
        file: String,
        /// Parser message.
        message: String,
    },
    /// A joint type that a fixed-base serial chain cannot represent.
    #[error(
        "joint `{joint}` in `{file}` has type `{kind}`, which is not supported (only revolute, \
         continuous, prismatic and fixed joints on a fixed base); no robot was loaded"
    )]
    UnsupportedJoint {
        /// File path.
        file: String,
        /// Joint name.
        joint: String,
        /// URDF joint type.
        kind: String,
    },
    /// A `<mimic>` joint (a kinematic constraint between joints).
    #[error(
        "joint `{joint}` in `{file}` mimics joint `{mimicked}`; mimic joints are not \
         supported, no robot was loaded"
    )]
    MimicJoint {
        /// File path.
        file: String,
        /// Joint name.
        joint: String,
        /// The joint it follows.
        mimicked: String,
    },
    /// A joint refers to a link that is not defined.
    #[error(
        "joint `{joint}` in `{file}` names {role} link `{link}`, which is not defined; no \
         robot was loaded"
    )]
    MissingLink {
        /// File path.
        file: String,
        /// Joint name.
        joint: String,
        /// `parent` or `child`.
        role: &'static str,
        /// The undefined link.
        link: String,
    },
    /// Two links, or two joints, share a name.
    #[error("`{file}` defines {what} `{name}` twice; names must be unique, no robot was loaded")]
    Duplicate {
        /// File path.
        file: String,
        /// `link` or `joint`.
        what: &'static str,
        /// The repeated name.
        name: String,
    },
    /// A link is the child of two joints: the description has a closed kinematic loop.
    #[error(
        "link `{link}` in `{file}` is the child of both joint `{first}` and joint `{second}` \
         (a closed kinematic loop); only trees are supported, no robot was loaded"
    )]
    ClosedLoop {
        /// File path.
        file: String,
        /// The link with two parents.
        link: String,
        /// First parent joint.
        first: String,
        /// Second parent joint.
        second: String,
    },
    /// Some links are only reachable around a cycle of joints.
    #[error(
        "links {links:?} in `{file}` form a cycle not connected to the root link; only trees \
         are supported, no robot was loaded"
    )]
    Cycle {
        /// File path.
        file: String,
        /// Links on or behind the cycle.
        links: Vec<String>,
    },
    /// Every link is the child of some joint.
    #[error("`{file}` has no root link (every link has a parent joint); no robot was loaded")]
    NoRoot {
        /// File path.
        file: String,
    },
    /// More than one link has no parent.
    #[error(
        "`{file}` has several root links {roots:?} (disconnected parts); a single tree is \
         required, no robot was loaded"
    )]
    MultipleRoots {
        /// File path.
        file: String,
        /// The parentless links.
        roots: Vec<String>,
    },
    /// Movable joints on more than one branch below a link.
    #[error(
        "link `{link}` in `{file}` has movable joints on several branches ({joints:?}); only \
         serial chains are supported (fixed side branches are fine), no robot was loaded"
    )]
    Branching {
        /// File path.
        file: String,
        /// The branching link.
        link: String,
        /// The child joints leading to movable joints.
        joints: Vec<String>,
    },
    /// A movable joint with a zero or non-finite axis.
    #[error(
        "joint `{joint}` in `{file}` has axis {axis:?}, which cannot be normalised; no robot was loaded"
    )]
    InvalidAxis {
        /// File path.
        file: String,
        /// Joint name.
        joint: String,
        /// The axis as written.
        axis: [f64; 3],
    },
    /// XML elements nested deeper than [`MAX_URDF_DEPTH`] (checked on the text before parsing:
    /// the parser recurses once per level, so a deep file would overflow the stack).
    #[error(
        "`{file}`: XML elements are nested deeper than {limit} levels (line {line}); the \
         nesting depth limit is {limit} (a hard limit, docs/limits.md), no robot was loaded"
    )]
    TooDeep {
        /// File path.
        file: String,
        /// 1-based line of the first element beyond the limit.
        line: usize,
        /// The limit.
        limit: usize,
    },
    /// Non-physical mass properties.
    #[error("link `{link}` in `{file}`: {reason}; no robot was loaded")]
    InvalidInertial {
        /// File path.
        file: String,
        /// Link name.
        link: String,
        /// What is wrong.
        reason: InertialError,
    },
    /// A non-finite or negative `<dynamics>` value, or a non-finite origin.
    #[error("joint `{joint}` in `{file}`: {what}; no robot was loaded")]
    InvalidJoint {
        /// File path.
        file: String,
        /// Joint name.
        joint: String,
        /// What is wrong.
        what: String,
    },
    /// The body a joint carries has non-physical mass properties.
    #[error("joint `{joint}` in `{file}`: {reason}; no robot was loaded")]
    InvalidBody {
        /// File path.
        file: String,
        /// Joint name.
        joint: String,
        /// What is wrong.
        reason: BodyError,
    },
    /// The description has no movable joint.
    #[error(
        "`{file}` has no revolute, continuous or prismatic joint; there is nothing to simulate"
    )]
    NoMovableJoint {
        /// File path.
        file: String,
    },
    /// Everything carried by a joint is massless.
    #[error(
        "everything carried by joint `{joint}` in `{file}` is massless and without inertia, so \
         the mass matrix would be singular; add an <inertial> to its child links; no robot was \
         loaded"
    )]
    MasslessSubtree {
        /// File path.
        file: String,
        /// Joint name.
        joint: String,
    },
}

impl Chain {
    /// Loads a serial chain from a URDF file (see the `kairos::dynamics::urdf` module docs for
    /// what is supported).
    ///
    /// The file must be a regular file of at most [`MAX_URDF_BYTES`] (anything else, such as
    /// `/dev/zero` or a FIFO, is refused before it is read).
    pub fn from_urdf_file(path: &Path) -> Result<Chain, UrdfError> {
        let file = path.display().to_string();
        let xml = crate::scenario::read_input_file(path, MAX_URDF_BYTES, "URDF").map_err(|m| {
            UrdfError::Io {
                file: file.clone(),
                source: std::io::Error::other(m),
            }
        })?;
        load(&xml, &file)
    }

    /// Loads a serial chain from URDF text; errors name the file as `<string>`.
    pub fn from_urdf_str(xml: &str) -> Result<Chain, UrdfError> {
        load(xml, "<string>")
    }
}

/// The byte offset of the first element that lies more than `limit` levels deep, if any.
///
/// A linear scan of the text that counts start and end tags; comments, CDATA sections,
/// processing instructions and declarations (`<!DOCTYPE ...>`, with its internal subset) are
/// skipped, and a `>` inside a quoted attribute value does not end a tag. It only has to be
/// right for text the XML parser accepts; on anything else the parser reports the error.
pub fn xml_depth_beyond(xml: &str, limit: usize) -> Option<usize> {
    let b = xml.as_bytes();
    let find = |from: usize, pat: &[u8]| -> usize {
        b.get(from..)
            .and_then(|r| r.windows(pat.len()).position(|w| w == pat))
            .map_or(b.len(), |p| from + p + pat.len())
    };
    let mut depth = 0usize;
    let mut i = 0;
    while i < b.len() {
        let Some(p) = b[i..].iter().position(|&c| c == b'<').map(|p| p + i) else {
            break;
        };
        let rest = &b[p..];
        if rest.starts_with(b"<!--") {
            i = find(p + 4, b"-->");
        } else if rest.starts_with(b"<![CDATA[") {
            i = find(p + 9, b"]]>");
        } else if rest.starts_with(b"<?") {
            i = find(p + 2, b"?>");
        } else if rest.starts_with(b"<!") {
            // A declaration: up to the `>` outside brackets and quotes.
            let (mut j, mut brackets, mut quote) = (p + 2, 0usize, None);
            while j < b.len() {
                let c = b[j];
                match quote {
                    Some(q) if c == q => quote = None,
                    Some(_) => {}
                    None if c == b'"' || c == b'\'' => quote = Some(c),
                    None if c == b'[' => brackets += 1,
                    None if c == b']' => brackets = brackets.saturating_sub(1),
                    None if c == b'>' && brackets == 0 => break,
                    None => {}
                }
                j += 1;
            }
            i = j + 1;
        } else {
            // A start, end or empty-element tag: up to the `>` outside quotes.
            let (mut j, mut quote) = (p + 1, None);
            while j < b.len() {
                let c = b[j];
                match quote {
                    Some(q) if c == q => quote = None,
                    Some(_) => {}
                    None if c == b'"' || c == b'\'' => quote = Some(c),
                    None if c == b'>' => break,
                    None => {}
                }
                j += 1;
            }
            if rest.starts_with(b"</") {
                depth = depth.saturating_sub(1);
            } else if !(j < b.len() && b[j - 1] == b'/') {
                depth += 1;
                if depth > limit {
                    return Some(p);
                }
            }
            i = j + 1;
        }
    }
    None
}

fn pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    // URDF rpy: fixed-axis roll about x, then pitch about y, then yaw about z: Rz Ry Rx.
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, pi, ya),
    )
}

fn finite_pose(p: &urdf_rs::Pose) -> bool {
    p.xyz.0.iter().chain(p.rpy.0.iter()).all(|v| v.is_finite())
}

fn link_inertia(link: &urdf_rs::Link, file: &str) -> Result<RigidInertia, UrdfError> {
    let i = &link.inertial;
    let err = |reason: InertialError| UrdfError::InvalidInertial {
        file: file.to_string(),
        link: link.name.clone(),
        reason,
    };
    if !finite_pose(&i.origin) {
        return Err(err(InertialError::OriginNotFinite));
    }
    let t = &i.inertia;
    let local = Matrix3::new(
        t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz,
    );
    physical_inertia(i.mass.value, &local).map_err(err)?;
    let frame = pose(&i.origin);
    let r = frame.rotation.to_rotation_matrix().into_inner();
    let body = Body::new(
        i.mass.value,
        frame.translation.vector,
        r * local * r.transpose(),
    );
    body.validate().map_err(|e| err(e.into()))?;
    Ok(RigidInertia::from_com(body.mass, &body.com, &body.inertia))
}

/// The rotational inertia about the centre of mass of a body of `mass` kg must be that of
/// some mass distribution: zero (a massless link, or a point mass), or positive definite with
/// principal moments that satisfy the triangle inequality (each at most the sum of the other
/// two: `I_zz = ∫(x² + y²) dm <= I_xx + I_yy = ∫(x² + y² + 2z²) dm`, and cyclic; checked on the
/// principal moments, which implies it in every frame). A non-zero inertia needs a positive mass.
/// Tolerances are relative, 1e-9 of the largest moment, for values rounded in the file.
fn physical_inertia(mass: f64, i: &Matrix3<f64>) -> Result<(), InertialError> {
    if !(mass.is_finite() && i.iter().all(|v| v.is_finite())) {
        return Err(InertialError::NotFinite);
    }
    if i.iter().all(|&v| v == 0.0) {
        return Ok(());
    }
    if mass <= 0.0 {
        return Err(InertialError::InertiaWithoutMass { mass });
    }
    let mut eig: Vec<f64> = i.symmetric_eigenvalues().iter().copied().collect();
    eig.sort_by(f64::total_cmp);
    let (a, b, c) = (eig[0], eig[1], eig[2]);
    let tol = 1e-9 * c.abs();
    if a <= tol {
        return Err(InertialError::NotPositiveDefinite { a, b, c });
    }
    if a + b < c - tol {
        return Err(InertialError::TriangleInequality { a, b, c });
    }
    Ok(())
}

fn type_name(t: &urdf_rs::JointType) -> &'static str {
    use urdf_rs::JointType as T;
    match t {
        T::Revolute => "revolute",
        T::Continuous => "continuous",
        T::Prismatic => "prismatic",
        T::Fixed => "fixed",
        T::Floating => "floating",
        T::Planar => "planar",
        T::Spherical => "spherical",
    }
}

fn limit_of(j: &urdf_rs::Joint) -> Option<JointLimit> {
    let l = &j.limit;
    if *l == urdf_rs::JointLimit::default() {
        return None; // no <limit> element (URDF 1.0 defaults)
    }
    let continuous = j.joint_type == urdf_rs::JointType::Continuous;
    Some(JointLimit {
        lower: if continuous {
            f64::NEG_INFINITY
        } else {
            l.lower
        },
        upper: if continuous { f64::INFINITY } else { l.upper },
        effort: l.effort,
        velocity: l.velocity,
    })
}

struct Tree<'a> {
    robot: &'a urdf_rs::Robot,
    links: BTreeMap<&'a str, usize>,
    children: BTreeMap<&'a str, Vec<usize>>,
    file: &'a str,
}

impl Tree<'_> {
    fn is_movable(&self, j: usize) -> bool {
        self.robot.joints[j].joint_type != urdf_rs::JointType::Fixed
    }

    /// Does the subtree through joint `j` contain a movable joint?
    fn leads_to_movable(&self, j: usize) -> bool {
        if self.is_movable(j) {
            return true;
        }
        let child = self.robot.joints[j].child.link.as_str();
        self.children
            .get(child)
            .is_some_and(|cs| cs.iter().any(|&c| self.leads_to_movable(c)))
    }

    fn inertia(&self, link: &str) -> Result<RigidInertia, UrdfError> {
        link_inertia(&self.robot.links[self.links[link]], self.file)
    }

    /// Adds the inertia of `link` (at pose `at` in the body frame) and of every fixed
    /// descendant not on the movable path.
    fn merge_fixed_subtree(
        &self,
        link: &str,
        at: &Isometry3<f64>,
        acc: &mut RigidInertia,
    ) -> Result<(), UrdfError> {
        *acc = acc.add(
            &self
                .inertia(link)?
                .transform_to_parent(&Xform::from_pose(at)),
        );
        for &c in self.children.get(link).into_iter().flatten() {
            let j = &self.robot.joints[c];
            self.merge_fixed_subtree(&j.child.link, &(at * pose(&j.origin)), acc)?;
        }
        Ok(())
    }
}

fn load(xml: &str, file: &str) -> Result<Chain, UrdfError> {
    let f = || file.to_string();
    if let Some(at) = xml_depth_beyond(xml, MAX_URDF_DEPTH) {
        return Err(UrdfError::TooDeep {
            file: f(),
            line: xml[..at].matches('\n').count() + 1,
            limit: MAX_URDF_DEPTH,
        });
    }
    let robot = urdf_rs::read_from_string(xml).map_err(|e| UrdfError::Parse {
        file: f(),
        message: e.to_string(),
    })?;
    let mut links = BTreeMap::new();
    for (i, l) in robot.links.iter().enumerate() {
        if links.insert(l.name.as_str(), i).is_some() {
            return Err(UrdfError::Duplicate {
                file: f(),
                what: "link",
                name: l.name.clone(),
            });
        }
    }
    let mut joint_names = BTreeMap::new();
    let mut parent_of: BTreeMap<&str, usize> = BTreeMap::new();
    let mut children: BTreeMap<&str, Vec<usize>> = BTreeMap::new();
    for (ji, j) in robot.joints.iter().enumerate() {
        if joint_names.insert(j.name.as_str(), ji).is_some() {
            return Err(UrdfError::Duplicate {
                file: f(),
                what: "joint",
                name: j.name.clone(),
            });
        }
        use urdf_rs::JointType as T;
        if matches!(j.joint_type, T::Floating | T::Planar | T::Spherical) {
            return Err(UrdfError::UnsupportedJoint {
                file: f(),
                joint: j.name.clone(),
                kind: type_name(&j.joint_type).into(),
            });
        }
        if let Some(m) = &j.mimic {
            return Err(UrdfError::MimicJoint {
                file: f(),
                joint: j.name.clone(),
                mimicked: m.joint.clone(),
            });
        }
        for (role, link) in [("parent", &j.parent.link), ("child", &j.child.link)] {
            if !links.contains_key(link.as_str()) {
                return Err(UrdfError::MissingLink {
                    file: f(),
                    joint: j.name.clone(),
                    role,
                    link: link.clone(),
                });
            }
        }
        if let Some(&first) = parent_of.get(j.child.link.as_str()) {
            return Err(UrdfError::ClosedLoop {
                file: f(),
                link: j.child.link.clone(),
                first: robot.joints[first].name.clone(),
                second: j.name.clone(),
            });
        }
        parent_of.insert(j.child.link.as_str(), ji);
        children.entry(j.parent.link.as_str()).or_default().push(ji);
        if !finite_pose(&j.origin) {
            return Err(UrdfError::InvalidJoint {
                file: f(),
                joint: j.name.clone(),
                what: "origin is not finite".into(),
            });
        }
        if let Some(d) = &j.dynamics {
            for (what, v) in [("damping", d.damping), ("friction", d.friction)] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(UrdfError::InvalidJoint {
                        file: f(),
                        joint: j.name.clone(),
                        what: format!("{what} {v} is not finite and non-negative"),
                    });
                }
            }
        }
    }
    let roots: Vec<&str> = robot
        .links
        .iter()
        .map(|l| l.name.as_str())
        .filter(|l| !parent_of.contains_key(l))
        .collect();
    let root = match roots.as_slice() {
        [] => return Err(UrdfError::NoRoot { file: f() }),
        [r] => *r,
        _ => {
            return Err(UrdfError::MultipleRoots {
                file: f(),
                roots: roots.iter().map(|s| s.to_string()).collect(),
            });
        }
    };
    // Every link has one parent and there is one root: unreachable links sit on cycles.
    let mut seen = BTreeMap::new();
    let mut stack = vec![root];
    while let Some(l) = stack.pop() {
        seen.insert(l, ());
        for &c in children.get(l).into_iter().flatten() {
            stack.push(robot.joints[c].child.link.as_str());
        }
    }
    if seen.len() != robot.links.len() {
        return Err(UrdfError::Cycle {
            file: f(),
            links: robot
                .links
                .iter()
                .map(|l| l.name.clone())
                .filter(|l| !seen.contains_key(l.as_str()))
                .collect(),
        });
    }
    let tree = Tree {
        robot: &robot,
        links,
        children,
        file,
    };

    // Walk the movable path from the root, merging everything fixed into the current body.
    struct Pending {
        joint: usize,
        pose: Isometry3<f64>,
        axis: Unit<Vector3<f64>>,
    }
    let mut done: Vec<(Pending, RigidInertia)> = Vec::new();
    let mut current: Option<Pending> = None;
    let mut body = RigidInertia::zero();
    let mut link = root;
    let mut at = Isometry3::identity(); // pose of `link` in the current body frame
    loop {
        body = body.add(
            &tree
                .inertia(link)?
                .transform_to_parent(&Xform::from_pose(&at)),
        );
        let kids: &[usize] = tree.children.get(link).map_or(&[], |v| v.as_slice());
        let (path, side): (Vec<usize>, Vec<usize>) =
            kids.iter().partition(|&&c| tree.leads_to_movable(c));
        for &c in &side {
            let j = &robot.joints[c];
            tree.merge_fixed_subtree(&j.child.link, &(at * pose(&j.origin)), &mut body)?;
        }
        let next = match path.as_slice() {
            [] => break,
            [c] => *c,
            _ => {
                return Err(UrdfError::Branching {
                    file: f(),
                    link: link.to_string(),
                    joints: path.iter().map(|&c| robot.joints[c].name.clone()).collect(),
                });
            }
        };
        let j = &robot.joints[next];
        let jpose = at * pose(&j.origin);
        if tree.is_movable(next) {
            let axis = Unit::try_new(Vector3::from(j.axis.xyz.0), 1e-12)
                .filter(|a| a.iter().all(|v| v.is_finite()))
                .ok_or_else(|| UrdfError::InvalidAxis {
                    file: f(),
                    joint: j.name.clone(),
                    axis: j.axis.xyz.0,
                })?;
            if let Some(p) = current.take() {
                done.push((p, body));
            }
            body = RigidInertia::zero(); // the base's own inertia is dropped: it never moves
            current = Some(Pending {
                joint: next,
                pose: jpose,
                axis,
            });
            at = Isometry3::identity();
        } else {
            at = jpose;
        }
        link = j.child.link.as_str();
    }
    if let Some(p) = current.take() {
        done.push((p, body));
    }
    let mut builder = ChainBuilder::new();
    for (p, inertia) in done {
        let j = &robot.joints[p.joint];
        let kind = if j.joint_type == urdf_rs::JointType::Prismatic {
            JointKind::Prismatic
        } else {
            JointKind::Revolute
        };
        let (damping, friction) = j
            .dynamics
            .as_ref()
            .map_or((0.0, 0.0), |d| (d.damping, d.friction));
        builder = builder.push_raw(
            &j.name,
            kind,
            p.pose,
            p.axis,
            inertia,
            damping,
            friction,
            limit_of(j),
        );
    }
    builder.build().map_err(|e| match e {
        BuildError::NoJoints => UrdfError::NoMovableJoint { file: f() },
        BuildError::MasslessSubtree(joint) => UrdfError::MasslessSubtree { file: f(), joint },
        BuildError::InvalidParameter { joint, what } => UrdfError::InvalidJoint {
            file: f(),
            joint,
            what,
        },
        BuildError::InvalidBody { joint, reason } => UrdfError::InvalidBody {
            file: f(),
            joint,
            reason,
        },
        BuildError::DuplicateName(name) => UrdfError::Duplicate {
            file: f(),
            what: "joint",
            name,
        },
        BuildError::ModifierBeforeJoint(what) => UrdfError::InvalidJoint {
            file: f(),
            joint: String::new(),
            what: what.to_string(),
        },
    })
}

#[cfg(test)]
mod tests;
