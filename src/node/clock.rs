//! Local clocks with offset and drift, in exact integer arithmetic.
//!
//! A node's clock reads `L(t) = offset + t (1 + drift_ppb * 1e-9)` at simulated instant `t`
//! (all in ns). A timer set for local instant `λ` fires at the first simulated nanosecond at
//! which the clock has reached `λ`:
//!
//! ```text
//! t(λ) = ceil( (λ - offset) * 1e9 / (1e9 + drift_ppb) )
//! ```
//!
//! computed in `i128`, so it is exact for any instant of the run (no float). With 100 ppm fast
//! (`drift_ppb = 100_000`), the 10 000th 1 ms tick fires at `ceil(1e10 / 1.0001) =
//! 9 999 000 100 ns`, 999 900 ns early.
//!
//! ```
//! use kairos::node::LocalClock;
//! let c = LocalClock::new(0, 100_000).unwrap();
//! assert_eq!(c.sim_at(10_000_000_000).unwrap().as_nanos(), 9_999_000_100);
//! assert!(c.local_at(kairos::time::SimTime::from_nanos(9_999_000_100)) >= 10_000_000_000);
//! ```

use crate::time::SimTime;

/// Parts per billion in one (the drift denominator).
pub const PPB: i128 = 1_000_000_000;

/// The largest clock drift accepted, in either direction: 10^6 ppb (0.1 %, ten times a cheap
/// crystal's worst case). A clock much faster than simulated time would fire its timers ever
/// closer together (at 9e18 ppb every local millisecond is below a simulated nanosecond and
/// simulated time stops); one near -1e9 ppb would almost stand still.
pub const MAX_DRIFT_PPB: i64 = 1_000_000;

/// The largest clock offset accepted, in either direction: 100 days in ns (the longest
/// simulated duration), so that every local instant of a run and its conversions stay far
/// inside the 64-bit range.
pub const MAX_CLOCK_OFFSET_NS: i64 = 100 * 86_400 * 1_000_000_000;

/// A local clock (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LocalClock {
    offset_ns: i64,
    drift_ppb: i64,
}

impl LocalClock {
    /// An ideal clock: `L(t) = t`.
    pub const IDEAL: LocalClock = LocalClock {
        offset_ns: 0,
        drift_ppb: 0,
    };

    /// A clock with `offset_ns` and `drift_ppb`; `None` unless `|drift_ppb| <=`
    /// [`MAX_DRIFT_PPB`] and `|offset_ns| <=` [`MAX_CLOCK_OFFSET_NS`].
    pub fn new(offset_ns: i64, drift_ppb: i64) -> Option<LocalClock> {
        (drift_ppb.unsigned_abs() <= MAX_DRIFT_PPB as u64
            && offset_ns.unsigned_abs() <= MAX_CLOCK_OFFSET_NS as u64)
            .then_some(LocalClock {
                offset_ns,
                drift_ppb,
            })
    }
    /// Offset in ns.
    pub fn offset_ns(&self) -> i64 {
        self.offset_ns
    }
    /// Drift in parts per billion.
    pub fn drift_ppb(&self) -> i64 {
        self.drift_ppb
    }
    /// The local reading at `t`, rounded down to a nanosecond.
    pub fn local_at(&self, t: SimTime) -> i128 {
        let num = t.as_nanos() as i128 * (PPB + self.drift_ppb as i128);
        self.offset_ns as i128 + num.div_euclid(PPB)
    }
    /// The first simulated instant at which the clock reads at least `local` (ceil rounding),
    /// or `None` if that is before the run start or beyond `SimTime::MAX`.
    pub fn sim_at(&self, local: i128) -> Option<SimTime> {
        if local < self.offset_ns as i128 {
            return None;
        }
        // Checked: `local` comes from callers (a local instant plus a user interval).
        let num = (local - self.offset_ns as i128).checked_mul(PPB)?;
        let den = PPB + self.drift_ppb as i128;
        let q = num.div_euclid(den);
        let t = if num.rem_euclid(den) == 0 { q } else { q + 1 };
        if t < 0 || t > u64::MAX as i128 {
            None
        } else {
            Some(SimTime::from_nanos(t as u64))
        }
    }
}
