//! PBASC control components: the pure maths of the passivity-based adaptive sampling control
//! architecture of Eyisi, Koutsoukos and Kottenstette (the paper in
//! `/work/shared/paper/pbasc-paper.txt`; equation numbers below are the paper's).
//!
//! Nothing here knows the event kernel, the ODE solver or the robot model: every function takes
//! matrices and vectors (nalgebra [`DVector`](nalgebra::DVector) / [`DMatrix`](nalgebra::DMatrix))
//! and returns values; state machines take `now` and return what to do (sans-IO). The caller
//! wires them into event handlers and the ODE right-hand side.
//!
//! | module | paper | role | where the caller uses it |
//! |---|---|---|---|
//! | [`trajectory`] | A4, (31) | desired `y_d`, `y_d'`, `y_d''` | ODE right-hand side |
//! | [`local`] | (31)-(34) | local controller `H_lc`, `e`, `s` | ODE right-hand side |
//! | [`scattering`] | (17)-(20) | plant-side wave transform `z`, `u_p`, `f_p` | ODE right-hand side |
//! | [`vps`] | (25), (26) | variable passive sampler / hold | sampling event |
//! | [`trigger`] | (11)-(16) | `Gamma_d` self-triggered policy, FSP | sampling event |
//! | [`controller`] | (20), (27) | networked controller `H_c`, bias `r_c` | controller event |
//! | [`packet`] | A5, A6 | sequence filtering, null packets, hold timing | packet events |
//! | [`energy`] | (22)-(24), (17), (19) | passivity monitors | all events, end of run |
//! | [`closed_form`] | (27)+(20)+(33) with `K_c = b` | exact 1-DOF reference solution | tests |
//!
//! The parts of `kind = "control"` loops (`docs/control-loops.md`) live beside them:
//!
//! | module | source | role |
//! |---|---|---|
//! | [`law`] | Åström & Wittenmark sec. 8.2 | the [`law::ControlLaw`] trait; state feedback, discrete state space |
//! | [`pid`] | Åström & Wittenmark listing 8.1 | PID with set-point weighting, filtered derivative, anti-windup |
//! | [`sampling_rule`] | Heemels et al. 2013; Miskowicz 2006 | periodic, event-triggered and send-on-delta sampling decisions |
//!
//! Every reading of the paper that had to be chosen is listed in `docs/pbasc.md`.
//!
//! ## Guarantees
//! - No function panics on user input: constructors validate dimensions and signs and return
//!   [`ControlError`]; per-step functions (`*_into`) assume the dimensions fixed at construction
//!   and check them only with `debug_assert!`.
//! - `*_into` variants write into caller-owned buffers and do not allocate.
//! - Everything is deterministic: no randomness, no clocks, no hash-map iteration.

pub mod closed_form;
pub mod controller;
pub mod energy;
pub mod law;
pub mod local;
pub mod packet;
pub mod pid;
pub mod sampling_rule;
pub mod scattering;
pub mod trajectory;
pub mod trigger;
pub mod vps;

/// Why a control component could not be built from the given parameters.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// Two vectors or matrices that must agree in size do not.
    #[error("dimension mismatch: {what} has size {got}, expected {expected}")]
    Dimension {
        /// Which argument.
        what: &'static str,
        /// Its size.
        got: usize,
        /// The size it must have.
        expected: usize,
    },
    /// A parameter that must be positive (and finite) is not.
    #[error("{what} must be positive and finite, got {value}")]
    NotPositive {
        /// Which parameter.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// A parameter is NaN or infinite.
    #[error("{what} must be finite, got {value}")]
    NotFinite {
        /// Which parameter.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// Any other invalid parameter; the message says which and why.
    #[error("invalid parameter: {0}")]
    Invalid(String),
}

/// Checks that every entry of `v` is positive and finite.
pub(crate) fn check_positive(
    what: &'static str,
    v: &nalgebra::DVector<f64>,
) -> Result<(), ControlError> {
    for &x in v.iter() {
        if !(x > 0.0 && x.is_finite()) {
            return Err(ControlError::NotPositive { what, value: x });
        }
    }
    Ok(())
}

/// Checks that `v` has `expected` entries.
pub(crate) fn check_len(
    what: &'static str,
    v: &nalgebra::DVector<f64>,
    expected: usize,
) -> Result<(), ControlError> {
    if v.len() != expected {
        return Err(ControlError::Dimension {
            what,
            got: v.len(),
            expected,
        });
    }
    Ok(())
}
