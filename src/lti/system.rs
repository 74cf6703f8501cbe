//! The system (A, B, C, D, G) with its shape checks, and the weights of the quadratic cost
//! with Q̄, its form over z = [x; u; w; r] (the module doc of [`super`] derives it).

use nalgebra::{DMatrix, DVector};

use super::arith::affine_into;

/// Why a plant description was rejected (the scenario layer locates it at the key).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LtiError {
    /// A matrix has the wrong shape.
    #[error("`{name}` is {rows}x{cols}; expected {want}")]
    Shape {
        /// The matrix (`a`, `b`, `c`, `d`, `g`, `x0`, `q_x`, `q_y`, `r`).
        name: &'static str,
        /// Its rows.
        rows: usize,
        /// Its columns.
        cols: usize,
        /// What was expected, in words.
        want: String,
    },
    /// A weight is not symmetric positive semidefinite.
    #[error("`{name}` must be symmetric positive semidefinite: {why}")]
    NotPsd {
        /// The weight.
        name: &'static str,
        /// What fails.
        why: String,
    },
    /// A number is NaN or infinite.
    #[error("`{0}` has a NaN or infinite entry")]
    NotFinite(&'static str),
}

/// The matrices of a linear time-invariant system (see the module doc).
#[derive(Clone, Debug, PartialEq)]
pub struct Lti {
    /// n x n.
    pub a: DMatrix<f64>,
    /// n x m.
    pub b: DMatrix<f64>,
    /// n x p (p = 0 without a disturbance input).
    pub g: DMatrix<f64>,
    /// q x n.
    pub c: DMatrix<f64>,
    /// q x m.
    pub d: DMatrix<f64>,
}

fn shape(
    name: &'static str,
    m: &DMatrix<f64>,
    rows: usize,
    cols: usize,
    want: impl FnOnce() -> String,
) -> Result<(), LtiError> {
    if m.iter().any(|v| !v.is_finite()) {
        return Err(LtiError::NotFinite(name));
    }
    if m.nrows() != rows || m.ncols() != cols {
        return Err(LtiError::Shape {
            name,
            rows: m.nrows(),
            cols: m.ncols(),
            want: want(),
        });
    }
    Ok(())
}

impl Lti {
    /// Checks the shapes: `a` square (n x n), `b` n x m, `c` q x n; `d` (default 0) q x m and
    /// `g` (default none) n x p.
    pub fn new(
        a: DMatrix<f64>,
        b: DMatrix<f64>,
        c: DMatrix<f64>,
        d: Option<DMatrix<f64>>,
        g: Option<DMatrix<f64>>,
    ) -> Result<Lti, LtiError> {
        let n = a.nrows();
        shape("a", &a, n, n, || "a square matrix".into())?;
        if n == 0 {
            return Err(LtiError::Shape {
                name: "a",
                rows: 0,
                cols: 0,
                want: "at least one state".into(),
            });
        }
        let m = b.ncols();
        shape("b", &b, n, m, || format!("{n} rows, as `a` has"))?;
        let q = c.nrows();
        shape("c", &c, q, n, || {
            format!("{n} columns, as `a` has {n} states")
        })?;
        let d = d.unwrap_or_else(|| DMatrix::zeros(q, m));
        shape("d", &d, q, m, || {
            format!("{q}x{m} (outputs of `c` x inputs of `b`)")
        })?;
        let g = g.unwrap_or_else(|| DMatrix::zeros(n, 0));
        shape("g", &g, n, g.ncols(), || format!("{n} rows, as `a` has"))?;
        Ok(Lti { a, b, g, c, d })
    }
    /// States n.
    pub fn states(&self) -> usize {
        self.a.nrows()
    }
    /// Control inputs m.
    pub fn inputs(&self) -> usize {
        self.b.ncols()
    }
    /// Disturbance inputs p.
    pub fn disturbances(&self) -> usize {
        self.g.ncols()
    }
    /// Outputs q.
    pub fn outputs(&self) -> usize {
        self.c.nrows()
    }
    /// y = C x + D u.
    pub fn output(&self, x: &DVector<f64>, u: &DVector<f64>) -> DVector<f64> {
        &self.c * x + &self.d * u
    }
    /// y = C x + D u into `y` (q entries), with `du` (q entries) as scratch: no allocation,
    /// the same floating-point operations as [`Lti::output`].
    pub fn output_into(
        &self,
        x: &DVector<f64>,
        u: &DVector<f64>,
        y: &mut DVector<f64>,
        du: &mut DVector<f64>,
    ) {
        affine_into(
            y.as_mut_slice(),
            self.c.as_slice(),
            x.as_slice(),
            self.d.as_slice(),
            u.as_slice(),
            du.as_mut_slice(),
        );
    }
}

/// The weights of J = ∫ (xᵀ Q_x x + eᵀ Q_y e + uᵀ R u) dt; each symmetric positive semidefinite.
#[derive(Clone, Debug, PartialEq)]
pub struct QuadraticCost {
    /// n x n.
    pub q_x: DMatrix<f64>,
    /// q x q (on e = r − y).
    pub q_y: DMatrix<f64>,
    /// m x m.
    pub r: DMatrix<f64>,
}

/// Symmetric (to 1e-12 relative) with no eigenvalue below −1e-12 of the largest magnitude.
pub fn check_psd(name: &'static str, m: &DMatrix<f64>) -> Result<(), LtiError> {
    let scale = m.iter().fold(0.0f64, |s, v| s.max(v.abs()));
    for i in 0..m.nrows() {
        for j in 0..i {
            if (m[(i, j)] - m[(j, i)]).abs() > 1e-12 * scale {
                return Err(LtiError::NotPsd {
                    name,
                    why: format!(
                        "entry ({}, {}) differs from ({}, {})",
                        i + 1,
                        j + 1,
                        j + 1,
                        i + 1
                    ),
                });
            }
        }
    }
    if m.nrows() > 0 && scale > 0.0 {
        let ev = m.clone().symmetric_eigen().eigenvalues;
        let min = ev.iter().cloned().fold(f64::INFINITY, f64::min);
        if min < -1e-12 * scale {
            return Err(LtiError::NotPsd {
                name,
                why: format!("it has the eigenvalue {min:e}"),
            });
        }
    }
    Ok(())
}

impl QuadraticCost {
    /// Checks shapes against `sys` (a missing weight is zero) and that each is symmetric
    /// positive semidefinite.
    pub fn new(
        sys: &Lti,
        q_x: Option<DMatrix<f64>>,
        q_y: Option<DMatrix<f64>>,
        r: Option<DMatrix<f64>>,
    ) -> Result<QuadraticCost, LtiError> {
        let (n, m, q) = (sys.states(), sys.inputs(), sys.outputs());
        let q_x = q_x.unwrap_or_else(|| DMatrix::zeros(n, n));
        let q_y = q_y.unwrap_or_else(|| DMatrix::zeros(q, q));
        let r = r.unwrap_or_else(|| DMatrix::zeros(m, m));
        shape("q_x", &q_x, n, n, || {
            format!("{n}x{n} (the plant's states)")
        })?;
        shape("q_y", &q_y, q, q, || {
            format!("{q}x{q} (the plant's outputs)")
        })?;
        shape("r", &r, m, m, || format!("{m}x{m} (the plant's inputs)"))?;
        check_psd("q_x", &q_x)?;
        check_psd("q_y", &q_y)?;
        check_psd("r", &r)?;
        Ok(QuadraticCost { q_x, q_y, r })
    }

    /// The squared error of output `j` alone (0-based): Q_y = e_j e_jᵀ, Q_x = 0, R = 0, so
    /// that its integral is the integral of (r_j − y_j)² (the ISE of that output).
    pub fn output_error(sys: &Lti, j: usize) -> QuadraticCost {
        let (n, m, q) = (sys.states(), sys.inputs(), sys.outputs());
        let mut q_y = DMatrix::zeros(q, q);
        q_y[(j, j)] = 1.0;
        QuadraticCost {
            q_x: DMatrix::zeros(n, n),
            q_y,
            r: DMatrix::zeros(m, m),
        }
    }

    /// Q̄ over z = [x; u; w; r] (see the module doc): the integrand is zᵀ Q̄ z.
    pub(super) fn augmented(&self, sys: &Lti) -> DMatrix<f64> {
        let (n, m, p, q) = (
            sys.states(),
            sys.inputs(),
            sys.disturbances(),
            sys.outputs(),
        );
        // e = r − C x − D u = E z with E = [−C, −D, 0, I].
        let mut e = DMatrix::zeros(q, n + m + p + q);
        e.view_mut((0, 0), (q, n)).copy_from(&(-&sys.c));
        e.view_mut((0, n), (q, m)).copy_from(&(-&sys.d));
        e.view_mut((0, n + m + p), (q, q))
            .copy_from(&DMatrix::identity(q, q));
        let mut qbar = e.transpose() * &self.q_y * &e;
        let mut xx = qbar.view_mut((0, 0), (n, n));
        xx += &self.q_x;
        let mut uu = qbar.view_mut((n, n), (m, m));
        uu += &self.r;
        qbar
    }
}
