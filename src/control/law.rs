//! Discrete control laws of `kind = "control"` loops: computed when a sample arrives at the
//! controller, returning the control to send back.
//!
//! - [`StateFeedback`]: u = −K y + L r (y is whatever the plant's `c` measures: the full state
//!   when `c = I`).
//! - [`DiscreteLti`]: a controller in state-space form on the error e = r − y,
//!   x_c⁺ = A_c x_c + B_c e, u = C_c x_c + D_c e (observers, LQG, any designed controller);
//!   the output uses the state before the update, as in Åström & Wittenmark's
//!   *Computer-Controlled Systems* (3rd ed.), sec. 8.2, so a strictly proper controller
//!   (D_c = 0) adds one sample of delay.
//! - [`Pid`](super::pid::Pid): Åström & Wittenmark's listing 8.1.
//! - [`ExternalLaw`]: a law supplied by the caller of a run (`controller = { kind = "python" }`,
//!   the Python module's `controllers=`). Unlike the built-in laws it can fail: its
//!   [`ExternalLaw::compute`] returns a `Result`, and the loop engine stops the run with the
//!   loop's name and the simulated time when it does.
//!
//! Each law is a small state machine: no clock, no kernel; the caller passes the measurement,
//! the reference and the time since the previous sample.

use nalgebra::{DMatrix, DVector};

use super::ControlError;

/// A discrete control law (see the module doc).
pub trait ControlLaw: std::fmt::Debug + Send {
    /// Writes into `u` the control for measurement `y` and reference `r`; `h_s` is the time
    /// since the previous sample in seconds (the sampler's nominal period at the first one).
    fn compute(&mut self, y: &[f64], r: &[f64], h_s: f64, u: &mut [f64]);
    /// Entries of `y` (and of `r`) the law expects.
    fn measurements(&self) -> usize;
    /// Entries of `u` it writes.
    fn controls(&self) -> usize;
}

/// The error of an [`ExternalLaw`]: whatever the supplier returns (the Python module returns
/// the Python exception, so that it can chain it to the error it raises).
pub type ExternalLawError = Box<dyn std::error::Error + Send + Sync>;

/// A control law supplied from outside kairos for one loop of one run: the engine calls it
/// exactly where and when it would call a built-in law's [`ControlLaw::compute`] (when a
/// sample arrives at the controller node, or at the end of the controller task's `compute`
/// segment on a node CPU).
///
/// Its dimensions are the plant's: `y` and `r` have one entry per plant output, `u` one per
/// plant input. An `Err` stops the run (`RunError::Controller` in `experiment`, naming the loop
/// and the simulated time); so does a non-finite entry left in `u`, which the engine checks.
pub trait ExternalLaw: Send {
    /// Writes into `u` the control for measurement `y` and reference `r` at simulated time
    /// `t_s` (seconds); `h_s` is as in [`ControlLaw::compute`].
    fn compute(
        &mut self,
        t_s: f64,
        y: &[f64],
        r: &[f64],
        h_s: f64,
        u: &mut [f64],
    ) -> Result<(), ExternalLawError>;
}

fn finite(what: &'static str, m: &DMatrix<f64>) -> Result<(), ControlError> {
    match m.iter().find(|v| !v.is_finite()) {
        Some(&value) => Err(ControlError::NotFinite { what, value }),
        None => Ok(()),
    }
}

fn dims(what: &'static str, got: usize, expected: usize) -> Result<(), ControlError> {
    if got == expected {
        Ok(())
    } else {
        Err(ControlError::Dimension {
            what,
            got,
            expected,
        })
    }
}

/// u = −K y + L r.
#[derive(Clone, Debug, PartialEq)]
pub struct StateFeedback {
    k: DMatrix<f64>,
    l: DMatrix<f64>,
}

impl StateFeedback {
    /// `k` is m x q (controls x measurements); `l` (default 0) is m x q.
    pub fn new(k: DMatrix<f64>, l: Option<DMatrix<f64>>) -> Result<StateFeedback, ControlError> {
        finite("k", &k)?;
        let l = l.unwrap_or_else(|| DMatrix::zeros(k.nrows(), k.ncols()));
        finite("l", &l)?;
        dims("rows of l", l.nrows(), k.nrows())?;
        dims("columns of l", l.ncols(), k.ncols())?;
        Ok(StateFeedback { k, l })
    }
}

impl ControlLaw for StateFeedback {
    fn compute(&mut self, y: &[f64], r: &[f64], _h_s: f64, u: &mut [f64]) {
        for (i, ui) in u.iter_mut().enumerate() {
            let mut s = 0.0;
            for j in 0..self.k.ncols() {
                s += self.l[(i, j)] * r[j] - self.k[(i, j)] * y[j];
            }
            *ui = s;
        }
    }
    fn measurements(&self) -> usize {
        self.k.ncols()
    }
    fn controls(&self) -> usize {
        self.k.nrows()
    }
}

/// x_c⁺ = A_c x_c + B_c e, u = C_c x_c + D_c e, e = r − y; x_c starts at zero.
#[derive(Clone, Debug, PartialEq)]
pub struct DiscreteLti {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    c: DMatrix<f64>,
    d: DMatrix<f64>,
    x: DVector<f64>,
    e: DVector<f64>,
}

impl DiscreteLti {
    /// `a` n_c x n_c, `b` n_c x q, `c` m x n_c, `d` m x q.
    pub fn new(
        a: DMatrix<f64>,
        b: DMatrix<f64>,
        c: DMatrix<f64>,
        d: DMatrix<f64>,
    ) -> Result<DiscreteLti, ControlError> {
        for (w, m) in [("a", &a), ("b", &b), ("c", &c), ("d", &d)] {
            finite(w, m)?;
        }
        let n = a.nrows();
        dims("columns of a", a.ncols(), n)?;
        dims("rows of b", b.nrows(), n)?;
        dims("columns of c", c.ncols(), n)?;
        dims("rows of d", d.nrows(), c.nrows())?;
        dims("columns of d", d.ncols(), b.ncols())?;
        let q = b.ncols();
        Ok(DiscreteLti {
            x: DVector::zeros(n),
            e: DVector::zeros(q),
            a,
            b,
            c,
            d,
        })
    }
    /// The controller state now.
    pub fn state(&self) -> &DVector<f64> {
        &self.x
    }
}

impl ControlLaw for DiscreteLti {
    fn compute(&mut self, y: &[f64], r: &[f64], _h_s: f64, u: &mut [f64]) {
        for j in 0..self.e.len() {
            self.e[j] = r[j] - y[j];
        }
        let out = &self.c * &self.x + &self.d * &self.e;
        u.copy_from_slice(out.as_slice());
        self.x = &self.a * &self.x + &self.b * &self.e;
    }
    fn measurements(&self) -> usize {
        self.b.ncols()
    }
    fn controls(&self) -> usize {
        self.c.nrows()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_feedback_is_minus_k_y_plus_l_r() {
        let k = DMatrix::from_row_slice(2, 2, &[0.5, 0.02, -1.0, 3.0]);
        let l = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 2.0]);
        let mut sf = StateFeedback::new(k, Some(l)).unwrap();
        let mut u = [0.0; 2];
        sf.compute(&[2.0, -1.0], &[0.5, 0.25], 0.01, &mut u);
        assert_eq!(u, [0.5 - (1.0 - 0.02), 0.5 - (-2.0 - 3.0)]);
    }

    #[test]
    fn a_discrete_integrator_sums_the_errors_of_earlier_samples() {
        // x⁺ = x + h e, u = x: u_k = h Σ_{i<k} e_i (strictly proper: one sample of delay).
        let h = 0.1;
        let mut c = DiscreteLti::new(
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::from_element(1, 1, h),
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::zeros(1, 1),
        )
        .unwrap();
        let ys = [0.0, 0.5, 0.8, 1.1, 0.9];
        let mut sum = 0.0;
        for y in ys {
            let mut u = [0.0];
            c.compute(&[y], &[1.0], h, &mut u);
            assert!((u[0] - h * sum).abs() < 1e-15);
            sum += 1.0 - y;
        }
    }

    #[test]
    fn shapes_are_checked() {
        let e = StateFeedback::new(DMatrix::zeros(1, 2), Some(DMatrix::zeros(1, 3))).unwrap_err();
        assert!(
            matches!(
                e,
                ControlError::Dimension {
                    got: 3,
                    expected: 2,
                    ..
                }
            ),
            "{e}"
        );
        let e = DiscreteLti::new(
            DMatrix::zeros(2, 2),
            DMatrix::zeros(3, 1),
            DMatrix::zeros(1, 2),
            DMatrix::zeros(1, 1),
        )
        .unwrap_err();
        assert!(
            matches!(
                e,
                ControlError::Dimension {
                    what: "rows of b",
                    ..
                }
            ),
            "{e}"
        );
    }
}
