//! Linear time-invariant plants, advanced exactly between events, with their quadratic cost.
//!
//! The plant is
//!
//! ```text
//! x' = A x + B u + G w,     y = C x + D u,
//! ```
//!
//! with n states, m inputs u, p disturbance inputs w and q outputs y. Between two events the
//! inputs are held (the hold at the plant changes u only when a control arrives; a
//! piecewise-constant disturbance changes w only at its own instants), so over an interval of
//! length h the state moves by the zero-order-hold discretisation (Åström & Wittenmark,
//! *Computer-Controlled Systems*, 3rd ed., eq. (2.4)-(2.5)):
//!
//! ```text
//! x(t + h) = Φ(h) x(t) + Γ(h) v,   v = [u; w],   Φ(h) = e^{A h},   Γ(h) = ∫_0^h e^{A s} ds [B G],
//! ```
//!
//! both read off one block exponential, `exp([[A, [B G]], [0, 0]] h) = [[Φ, Γ], [0, I]]`
//! (Van Loan 1978, *Computing integrals involving the matrix exponential*, Theorem 1). No
//! step-size integrator is involved: the only errors are those of the matrix exponential
//! (nalgebra's scaling-and-squaring Padé approximant, Higham 2005) and of rounding.
//!
//! The running cost of a loop is
//!
//! ```text
//! J = ∫ (xᵀ Q_x x + eᵀ Q_y e + uᵀ R u) dt,   e = r − y = r − C x − D u,
//! ```
//!
//! with the reference r held over the interval as well. With z = [x; v; r] the integrand is
//! zᵀ Q̄ z and z' = F z, F = [[A, [B G], 0], [0, 0, 0], [0, 0, 0]], so the cost of an interval is
//! z(t)ᵀ W(h) z(t) with `W(h) = ∫_0^h e^{Fᵀ s} Q̄ e^{F s} ds`. Van Loan's Theorem 1 gives it from
//! one more block exponential: `exp([[−Fᵀ, Q̄], [0, F]] h) = [[·, M12], [0, M22]]` and
//! `W(h) = M22ᵀ M12`.
//!
//! Interval lengths repeat (a periodic sampler, a constant network delay, the trace grid), so
//! the matrices of each length are computed once and kept, keyed by the length in integer
//! nanoseconds, in a bounded cache ([`CACHE_ENTRIES`]).
//!
//! Everything here is sans-IO: [`LtiPlant::advance`] takes the interval and the held values and
//! adds the integrals of its quadratic forms (the loop cost, each output's squared error) over
//! the interval to the caller's accumulators.

mod arith;
mod kernels;
mod plant;
mod system;

pub use plant::{LtiPlant, StepMemo};
pub use system::{Lti, LtiError, QuadraticCost, check_psd};

#[cfg(test)]
use crate::time::SimDuration;
#[cfg(test)]
use arith::{dot, mat_vec};
#[cfg(test)]
use nalgebra::{DMatrix, DVector};

/// How many interval lengths an [`LtiPlant`] keeps the matrices of. Past it the cache is
/// emptied and refilled (bounded memory whatever the timing; each entry is O((n+m+p+q)²)).
pub const CACHE_ENTRIES: usize = 4096;

/// The largest 1-norm of a matrix `M` whose exponential [`LtiPlant`] computes. nalgebra's
/// scaling and squaring forms `M⁴`, `M⁶`, `M¹⁰` and `|M|²⁷` of the scaled matrix before it
/// chooses the scaling; past about 1e11 these can overflow, and then its scaling count is
/// taken from an infinite or NaN estimate (an entry of 1e308 made it panic on a singular Padé
/// denominator). Below the bound every intermediate stays finite and there are at most about 40
/// squarings. A larger `M = F h` (entries of 1e308, or an 1e12 1/s
/// pole over 10 ms) gets NaN in place of its exponential, which the run's finiteness check
/// reports as an LTI loop no longer finite (exit 1, naming the loop).
pub const MAX_EXP_NORM: f64 = 1e10;

/// How many interval lengths met once an [`LtiPlant`] remembers (so that a length met again
/// gets its own cached step); past it the set is emptied.
pub const SEEN_ENTRIES: usize = 65_536;

#[cfg(test)]
mod tests;
