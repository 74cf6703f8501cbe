//! Plain-array forms of the base-frame kinematics step (shared by the ABA, the CRBA, the
//! Coriolis matrix and the fused CRBA + polarised RNEA kernel of `coriolis.rs`).
//!
//! Same algebra and conventions as `spatial.rs` (RBDA chapter 2, §2.8 and Table 2.5: compact
//! transforms `(E, r)`, rigid-body inertias `(m, h, Ī)`), written out on `[f64; 3]` so that
//! the hot loops run over joints only. Per joint, what does not depend on `q` is prepared
//! once at build time ([`JointConsts`]): whether the tree rotation `E_T` is the identity
//! (the common URDF case, `rpy="0 0 0"`), the principal-axis fast path, and the body inertia
//! about its centre of mass, so that the base-frame inertia needs one rotation congruence
//! (none for a rotationally isotropic body) plus a parallel-axis shift (RBDA eq. 2.63).

use nalgebra::Matrix3;

use super::spatial::{RigidInertia, Xform};

pub(crate) type V3 = [f64; 3];

#[inline(always)]
pub(crate) fn cross(a: &V3, b: &V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[inline(always)]
pub(crate) fn dot(a: &V3, b: &V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline(always)]
pub(crate) fn add(a: &V3, b: &V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[inline(always)]
pub(crate) fn scale(a: &V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// `a + s b`.
#[inline(always)]
pub(crate) fn madd(a: &V3, s: f64, b: &V3) -> V3 {
    [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]]
}

/// `Σ_k x_k rows[k]`, i.e. `Rᵀ x` for the matrix with rows `rows`.
#[inline(always)]
fn combine(rows: &[V3; 3], x: &V3) -> V3 {
    [
        x[0] * rows[0][0] + x[1] * rows[1][0] + x[2] * rows[2][0],
        x[0] * rows[0][1] + x[1] * rows[1][1] + x[2] * rows[2][1],
        x[0] * rows[0][2] + x[1] * rows[1][2] + x[2] * rows[2][2],
    ]
}

/// `A B` for 3×3 matrices given by rows.
#[inline(always)]
fn mul_rows(a: &[V3; 3], b: &[V3; 3]) -> [V3; 3] {
    [combine(b, &a[0]), combine(b, &a[1]), combine(b, &a[2])]
}

/// A base -> body transform in compact form (RBDA Table 2.5): `e[r]` is row `r` of `E`
/// (base coordinates into body coordinates), `r` the body origin in base coordinates.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Frame {
    pub e: [V3; 3],
    pub r: V3,
}

impl Frame {
    pub const IDENTITY: Frame = Frame {
        e: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        r: [0.0; 3],
    };

    pub fn to_xform(self) -> Xform {
        let e = &self.e;
        Xform {
            rot: Matrix3::new(
                e[0][0], e[0][1], e[0][2], e[1][0], e[1][1], e[1][2], e[2][0], e[2][1], e[2][2],
            ),
            trans: self.r.into(),
        }
    }
}

/// A rigid-body inertia `(m, h, Ī)` about the base origin (RBDA §2.13), `Ī` symmetric as
/// `[xx, yy, zz, xy, xz, yz]`.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct SymInertia {
    pub m: f64,
    pub h: V3,
    pub i: [f64; 6],
}

impl SymInertia {
    #[inline(always)]
    pub fn add_assign(&mut self, o: &SymInertia) {
        self.m += o.m;
        for k in 0..3 {
            self.h[k] += o.h[k];
        }
        for k in 0..6 {
            self.i[k] += o.i[k];
        }
    }

    /// `I v = [Ī ω + h × v; m v - h × ω]` for the motion vector `[ω; v]` (as
    /// [`RigidInertia::mul_motion`]).
    #[inline(always)]
    pub fn mul_motion(&self, w: &V3, v: &V3) -> (V3, V3) {
        let (i, h, m) = (&self.i, &self.h, self.m);
        let hv = cross(h, v);
        let hw = cross(h, w);
        (
            [
                i[0] * w[0] + i[3] * w[1] + i[4] * w[2] + hv[0],
                i[3] * w[0] + i[1] * w[1] + i[5] * w[2] + hv[1],
                i[4] * w[0] + i[5] * w[1] + i[2] * w[2] + hv[2],
            ],
            [m * v[0] - hw[0], m * v[1] - hw[1], m * v[2] - hw[2]],
        )
    }

    pub fn to_rigid(self) -> RigidInertia {
        let i = &self.i;
        RigidInertia {
            mass: self.m,
            h: self.h.into(),
            ibar: Matrix3::new(i[0], i[3], i[4], i[3], i[1], i[5], i[4], i[5], i[2]),
        }
    }
}

/// How the joint moves its body.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Motion {
    /// Revolute about `sign * e_k`: the joint rotation mixes two rows of `E`.
    RevolutePrincipal { k: usize, sign: f64 },
    /// Revolute about a general unit axis (Rodrigues).
    Revolute,
    /// Prismatic along the axis.
    Prismatic,
}

/// What the kinematics step needs of one joint, prepared at build time.
#[derive(Clone, Debug)]
pub(crate) struct JointConsts {
    /// Rows of the tree rotation `E_T`; `None` if it is exactly the identity.
    tree_rot: Option<[V3; 3]>,
    /// Origin of the joint frame in the parent body's frame.
    tree_trans: V3,
    /// Unit axis in the joint frame.
    axis: V3,
    motion: Motion,
    mass: f64,
    /// Centre of mass in the body frame (zero for a massless body).
    com: V3,
    /// Rotational inertia about the centre of mass, body axes, `[xx, yy, zz, xy, xz, yz]`.
    ic: [f64; 6],
    /// `Some(λ)` if `ic` is `λ 1` to rounding, so that no rotation changes it.
    ic_iso: Option<f64>,
}

impl JointConsts {
    pub fn new(
        x_tree: &Xform,
        axis: V3,
        principal: Option<(usize, f64)>,
        revolute: bool,
        inertia: &RigidInertia,
    ) -> Self {
        let t = &x_tree.rot;
        let tree_rot = (*t != Matrix3::identity()).then(|| {
            [
                [t[(0, 0)], t[(0, 1)], t[(0, 2)]],
                [t[(1, 0)], t[(1, 1)], t[(1, 2)]],
                [t[(2, 0)], t[(2, 1)], t[(2, 2)]],
            ]
        });
        let motion = match (revolute, principal) {
            (true, Some((k, sign))) => Motion::RevolutePrincipal { k, sign },
            (true, None) => Motion::Revolute,
            (false, _) => Motion::Prismatic,
        };
        let m = inertia.mass;
        let b = &inertia.ibar;
        let sym = |r: usize, c: usize| 0.5 * (b[(r, c)] + b[(c, r)]);
        let mut ic = [
            b[(0, 0)],
            b[(1, 1)],
            b[(2, 2)],
            sym(0, 1),
            sym(0, 2),
            sym(1, 2),
        ];
        // Ī = I_c - m c× c× = I_c + m(|c|² 1 - c cᵀ) (RBDA eq. 2.63), so I_c = Ī - m(...).
        // A massless body has h = 0 and Ī = I_c.
        let com: V3 = if m > 0.0 {
            let c = scale(&inertia.h.into(), 1.0 / m);
            ic[0] -= m * (c[1] * c[1] + c[2] * c[2]);
            ic[1] -= m * (c[0] * c[0] + c[2] * c[2]);
            ic[2] -= m * (c[0] * c[0] + c[1] * c[1]);
            ic[3] += m * c[0] * c[1];
            ic[4] += m * c[0] * c[2];
            ic[5] += m * c[1] * c[2];
            c
        } else {
            [0.0; 3]
        };
        let lambda = (ic[0] + ic[1] + ic[2]) / 3.0;
        let tol = 16.0 * f64::EPSILON * b.abs().max();
        let iso = (0..3).all(|k| (ic[k] - lambda).abs() <= tol && ic[3 + k].abs() <= tol);
        JointConsts {
            tree_rot,
            tree_trans: x_tree.trans.into(),
            axis,
            motion,
            mass: m,
            com,
            ic,
            ic_iso: iso.then_some(lambda),
        }
    }

    /// One step of the base-frame kinematics at joint position `q`, from the parent body's
    /// transform: the body's base -> body transform `X⁰ᵢ = X_J(q) X_T X⁰ₚ`, its joint axis in
    /// base coordinates `S⁰ᵢ = (X⁰ᵢ)⁻¹ S` as `(angular, linear)`, and its inertia in base
    /// coordinates `(X⁰ᵢ)ᵀ Iᵢ X⁰ᵢ` (RBDA Table 2.5), about the centre of mass:
    /// `c⁰ = r + Eᵀ c`, `I_c⁰ = Eᵀ I_c E` ([`ComInertia::about_origin`] gives `(m, h⁰, Ī⁰)`).
    #[inline(always)]
    pub fn step(&self, parent: &Frame, q: f64) -> (Frame, V3, V3, ComInertia) {
        // P = E_T E⁰ₚ; r = r⁰ₚ + (E⁰ₚ)ᵀ t_T (the joint frame's origin; X_J adds none for a
        // revolute joint).
        let p = match &self.tree_rot {
            None => parent.e,
            Some(t) => mul_rows(t, &parent.e),
        };
        let mut r = add(&parent.r, &combine(&parent.e, &self.tree_trans));
        let e = match self.motion {
            Motion::RevolutePrincipal { k, sign } => {
                // E_J is the transposed rotation about e_k: rows i, j of P mix.
                let (s, c) = q.sin_cos();
                let s = s * sign;
                let (i, j) = match k {
                    0 => (1, 2),
                    1 => (2, 0),
                    _ => (0, 1),
                };
                let mut e = p;
                e[i] = [
                    c * p[i][0] + s * p[j][0],
                    c * p[i][1] + s * p[j][1],
                    c * p[i][2] + s * p[j][2],
                ];
                e[j] = [
                    c * p[j][0] - s * p[i][0],
                    c * p[j][1] - s * p[i][1],
                    c * p[j][2] - s * p[i][2],
                ];
                e
            }
            Motion::Revolute => {
                // Rodrigues: R = 1 + s a× + (1 - c) a× a×; E_J = Rᵀ.
                let (s, c) = q.sin_cos();
                let a = &self.axis;
                let t = 1.0 - c;
                let ej = [
                    [
                        t * a[0] * a[0] + c,
                        t * a[0] * a[1] + s * a[2],
                        t * a[0] * a[2] - s * a[1],
                    ],
                    [
                        t * a[0] * a[1] - s * a[2],
                        t * a[1] * a[1] + c,
                        t * a[1] * a[2] + s * a[0],
                    ],
                    [
                        t * a[0] * a[2] + s * a[1],
                        t * a[1] * a[2] - s * a[0],
                        t * a[2] * a[2] + c,
                    ],
                ];
                mul_rows(&ej, &p)
            }
            Motion::Prismatic => {
                // X_J = (1, a q): the origin moves by Pᵀ a q.
                r = madd(&r, q, &combine(&p, &self.axis));
                p
            }
        };
        let frame = Frame { e, r };
        // Eᵀ a: for a = sign e_k, row k of E.
        let (sw, sl) = match self.motion {
            Motion::RevolutePrincipal { k, sign } => {
                let a = scale(&e[k], sign);
                (a, cross(&r, &a))
            }
            Motion::Revolute => {
                let a = combine(&e, &self.axis);
                (a, cross(&r, &a))
            }
            Motion::Prismatic => ([0.0; 3], combine(&e, &self.axis)),
        };
        let c = add(&r, &combine(&e, &self.com));
        let icw = match self.ic_iso {
            Some(l) => [l, l, l, 0.0, 0.0, 0.0],
            None => {
                // Eᵀ I_c E: T = I_c E (rows), then the upper triangle of Eᵀ T.
                let ic = &self.ic;
                let t = [
                    combine(&e, &[ic[0], ic[3], ic[4]]),
                    combine(&e, &[ic[3], ic[1], ic[5]]),
                    combine(&e, &[ic[4], ic[5], ic[2]]),
                ];
                let w =
                    |a: usize, b: usize| e[0][a] * t[0][b] + e[1][a] * t[1][b] + e[2][a] * t[2][b];
                [w(0, 0), w(1, 1), w(2, 2), w(0, 1), w(0, 2), w(1, 2)]
            }
        };
        let body = ComInertia {
            m: self.mass,
            c,
            ic: icw,
            iso: self.ic_iso.is_some(),
        };
        (frame, sw, sl, body)
    }
}

/// A rigid-body inertia in base coordinates about its centre of mass: mass `m`, centre of
/// mass `c`, rotational inertia `I_c` about it as `[xx, yy, zz, xy, xz, yz]` (`iso`: it is
/// `λ 1`).
#[derive(Clone, Copy, Debug)]
pub(crate) struct ComInertia {
    pub m: f64,
    pub c: V3,
    pub ic: [f64; 6],
    pub iso: bool,
}

impl ComInertia {
    /// The same inertia about the base origin, `(m, m c, I_c + m(|c|² 1 - c cᵀ))`
    /// (RBDA eq. 2.63).
    #[inline(always)]
    pub fn about_origin(&self) -> SymInertia {
        let (c, ic) = (&self.c, &self.ic);
        let h = scale(c, self.m);
        SymInertia {
            m: self.m,
            h,
            i: [
                ic[0] + h[1] * c[1] + h[2] * c[2],
                ic[1] + h[0] * c[0] + h[2] * c[2],
                ic[2] + h[0] * c[0] + h[1] * c[1],
                ic[3] - h[0] * c[1],
                ic[4] - h[0] * c[2],
                ic[5] - h[1] * c[2],
            ],
        }
    }

    /// `I_c ω`.
    #[inline(always)]
    pub fn ic_mul(&self, w: &V3) -> V3 {
        let i = &self.ic;
        if self.iso {
            scale(w, i[0])
        } else {
            [
                i[0] * w[0] + i[3] * w[1] + i[4] * w[2],
                i[3] * w[0] + i[1] * w[1] + i[5] * w[2],
                i[4] * w[0] + i[5] * w[1] + i[2] * w[2],
            ]
        }
    }
}

/// Per-body scratch of the fused kernel (base coordinates).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct WorldBody {
    /// `S⁰ᵢ` angular and linear parts.
    pub sw: V3,
    pub sl: V3,
    /// `I⁰ᵢ`.
    pub inertia: SymInertia,
    /// Body force of the polarised RNEA, moment and force parts.
    pub fn_: V3,
    pub ff: V3,
}
