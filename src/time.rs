//! Simulation time in integer nanoseconds.
//!
//! Every instant in kairos is a [`SimTime`] (nanoseconds since the start of the run) and every
//! interval a [`SimDuration`]. Both wrap a `u64`, so 2^64 ns ≈ 584 years of simulated time can be
//! represented and no error accumulates when events are scheduled at `now + period` again and
//! again. Floating-point seconds exist only at the boundary with the ODE solver:
//! [`SimTime::as_secs_f64`] is exact for every instant below 2^53 ns (≈ 104 days), and
//! [`SimDuration::from_secs_f64`] rounds to the nearest nanosecond.
//!
//! Human-readable durations (`"10 ms"`, `"0.05 s"`, `"192 us"`, `"20 s"`) are parsed by
//! [`SimDuration::parse`] with exact decimal arithmetic: `"0.1 s"` is exactly 100 000 000 ns, not
//! the nearest binary fraction.
//!
//! ```
//! use kairos::time::{SimDuration, SimTime};
//! let slot = SimDuration::parse("20 us").unwrap();
//! assert_eq!(slot.as_nanos(), 20_000);
//! let t = SimTime::ZERO + slot * 3;
//! assert_eq!(t.as_nanos(), 60_000);
//! assert_eq!(SimDuration::parse("0.05 s").unwrap(), SimDuration::from_millis(50));
//! ```

use std::fmt;
use std::ops::{Add, AddAssign, Mul, Sub};

/// Nanoseconds per second.
pub const NANOS_PER_SEC: u64 = 1_000_000_000;

/// An instant of simulated time, in nanoseconds since the start of the run.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct SimTime(pub u64);

/// A non-negative interval of simulated time, in nanoseconds.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct SimDuration(pub u64);

impl SimTime {
    /// The start of every run.
    pub const ZERO: SimTime = SimTime(0);
    /// The largest representable instant; used as "never".
    pub const MAX: SimTime = SimTime(u64::MAX);

    /// The instant `ns` nanoseconds after the start.
    pub const fn from_nanos(ns: u64) -> Self {
        SimTime(ns)
    }
    /// Nanoseconds since the start.
    pub const fn as_nanos(self) -> u64 {
        self.0
    }
    /// Seconds since the start (exact below 2^53 ns).
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 / NANOS_PER_SEC as f64
    }
    /// The instant nearest to `secs` seconds (negative values and NaN clamp to zero).
    pub fn from_secs_f64(secs: f64) -> Self {
        SimTime(SimDuration::from_secs_f64(secs).0)
    }
    /// The interval from `earlier` to `self`, or `None` if `earlier` is later.
    pub fn checked_since(self, earlier: SimTime) -> Option<SimDuration> {
        self.0.checked_sub(earlier.0).map(SimDuration)
    }
    /// The interval from `earlier` to `self`, saturating at zero.
    pub fn saturating_since(self, earlier: SimTime) -> SimDuration {
        SimDuration(self.0.saturating_sub(earlier.0))
    }
    /// `self + d`, or `None` on overflow.
    pub fn checked_add(self, d: SimDuration) -> Option<SimTime> {
        self.0.checked_add(d.0).map(SimTime)
    }
}

impl SimDuration {
    /// The empty interval.
    pub const ZERO: SimDuration = SimDuration(0);

    /// An interval of `ns` nanoseconds.
    pub const fn from_nanos(ns: u64) -> Self {
        SimDuration(ns)
    }
    /// An interval of `us` microseconds.
    pub const fn from_micros(us: u64) -> Self {
        SimDuration(us * 1_000)
    }
    /// An interval of `ms` milliseconds.
    pub const fn from_millis(ms: u64) -> Self {
        SimDuration(ms * 1_000_000)
    }
    /// An interval of `s` whole seconds.
    pub const fn from_secs(s: u64) -> Self {
        SimDuration(s * NANOS_PER_SEC)
    }
    /// Nanoseconds in the interval.
    pub const fn as_nanos(self) -> u64 {
        self.0
    }
    /// The interval in seconds (exact below 2^53 ns).
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 / NANOS_PER_SEC as f64
    }
    /// The interval nearest to `secs` seconds, rounded half away from zero to a nanosecond.
    /// Negative values and NaN clamp to zero; values beyond the range saturate.
    pub fn from_secs_f64(secs: f64) -> Self {
        if secs.is_nan() || secs <= 0.0 {
            return SimDuration(0);
        }
        let ns = (secs * NANOS_PER_SEC as f64).round();
        if ns >= u64::MAX as f64 {
            SimDuration(u64::MAX)
        } else {
            SimDuration(ns as u64)
        }
    }
    /// `true` for the empty interval.
    pub const fn is_zero(self) -> bool {
        self.0 == 0
    }
    /// `self + d`, or `None` on overflow (for sums of user-given durations).
    pub const fn checked_add(self, d: SimDuration) -> Option<SimDuration> {
        match self.0.checked_add(d.0) {
            Some(n) => Some(SimDuration(n)),
            None => None,
        }
    }
    /// `self - d`, or `None` if `d` is longer.
    pub const fn checked_sub(self, d: SimDuration) -> Option<SimDuration> {
        match self.0.checked_sub(d.0) {
            Some(n) => Some(SimDuration(n)),
            None => None,
        }
    }
    /// `self * k`, or `None` on overflow (for products such as backoff slots x slot time).
    pub const fn checked_mul(self, k: u64) -> Option<SimDuration> {
        match self.0.checked_mul(k) {
            Some(n) => Some(SimDuration(n)),
            None => None,
        }
    }
    /// The interval nearest to `secs` seconds, or `None` if `secs` is NaN, infinite, negative
    /// or beyond `u64::MAX` ns (for durations computed from user input, e.g. a propagation
    /// delay from positions: [`SimDuration::from_secs_f64`] would clamp or saturate silently).
    pub fn checked_from_secs_f64(secs: f64) -> Option<SimDuration> {
        if !secs.is_finite() || secs < 0.0 {
            return None;
        }
        let ns = (secs * NANOS_PER_SEC as f64).round();
        // u64::MAX as f64 rounds up to 2^64, so `<` excludes every value that does not fit.
        (ns < u64::MAX as f64).then_some(SimDuration(ns as u64))
    }

    /// Parses a duration with a unit: a decimal number (no exponent), optional white space, and
    /// one of `ns`, `us` (or `µs`), `ms`, `s`, `min`, `h`. The value must be a whole number of
    /// nanoseconds (`"0.5 ns"` is rejected, not rounded).
    pub fn parse(text: &str) -> Result<SimDuration, DurationParseError> {
        let t = text.trim();
        let split = t
            .find(|c: char| !(c.is_ascii_digit() || c == '.'))
            .unwrap_or(t.len());
        let (num, unit) = t.split_at(split);
        let unit = unit.trim();
        if num.is_empty() && t.starts_with('-') {
            return Err(DurationParseError::new(
                text,
                "durations cannot be negative",
            ));
        }
        if num.is_empty() {
            return Err(DurationParseError::new(
                text,
                "expected a number before the unit",
            ));
        }
        let scale: u64 = match unit {
            "ns" => 1,
            "us" | "µs" | "μs" => 1_000,
            "ms" => 1_000_000,
            "s" => NANOS_PER_SEC,
            "min" => 60 * NANOS_PER_SEC,
            "h" => 3600 * NANOS_PER_SEC,
            "" => {
                return Err(DurationParseError::new(
                    text,
                    "missing unit: write e.g. \"10 ms\", \"0.05 s\", \"192 us\"",
                ));
            }
            _ => {
                return Err(DurationParseError::new(
                    text,
                    "unknown unit: expected one of ns, us, ms, s, min, h",
                ));
            }
        };
        let (int_part, frac_part) = match num.split_once('.') {
            Some((i, f)) => (i, f),
            None => (num, ""),
        };
        if frac_part.contains('.') || (int_part.is_empty() && frac_part.is_empty()) {
            return Err(DurationParseError::new(text, "malformed number"));
        }
        let overflow = || DurationParseError::new(text, "duration too long");
        let int: u64 = if int_part.is_empty() {
            0
        } else {
            int_part.parse().map_err(|_| overflow())?
        };
        let mut ns = int.checked_mul(scale).ok_or_else(overflow)?;
        // Fractional digits: exact decimal scaling; digits below 1 ns must be zero.
        let mut place = scale;
        for ch in frac_part.chars() {
            let digit = ch as u64 - '0' as u64;
            if place % 10 != 0 {
                if digit != 0 {
                    return Err(DurationParseError::new(
                        text,
                        "finer than one nanosecond: kairos time is integer nanoseconds",
                    ));
                }
                continue;
            }
            place /= 10;
            ns = ns.checked_add(digit * place).ok_or_else(overflow)?;
        }
        Ok(SimDuration(ns))
    }
}

/// Why a duration string was rejected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid duration {text:?}: {reason}")]
pub struct DurationParseError {
    /// The text that was parsed.
    pub text: String,
    /// What was expected.
    pub reason: &'static str,
}

impl DurationParseError {
    fn new(text: &str, reason: &'static str) -> Self {
        DurationParseError {
            text: text.to_string(),
            reason,
        }
    }
}

impl std::str::FromStr for SimDuration {
    type Err = DurationParseError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        SimDuration::parse(s)
    }
}

impl Add<SimDuration> for SimTime {
    type Output = SimTime;
    /// Panics on overflow (an instant beyond 584 years is a bug, not a value).
    fn add(self, d: SimDuration) -> SimTime {
        SimTime(self.0.checked_add(d.0).expect("SimTime overflow"))
    }
}
impl AddAssign<SimDuration> for SimTime {
    fn add_assign(&mut self, d: SimDuration) {
        *self = *self + d;
    }
}
impl Sub<SimTime> for SimTime {
    type Output = SimDuration;
    /// Panics if `rhs` is later than `self`; use [`SimTime::checked_since`] when unsure.
    fn sub(self, rhs: SimTime) -> SimDuration {
        SimDuration(self.0.checked_sub(rhs.0).expect("negative SimDuration"))
    }
}
impl Add for SimDuration {
    type Output = SimDuration;
    fn add(self, d: SimDuration) -> SimDuration {
        SimDuration(self.0.checked_add(d.0).expect("SimDuration overflow"))
    }
}
impl AddAssign for SimDuration {
    fn add_assign(&mut self, d: SimDuration) {
        *self = *self + d;
    }
}
impl Sub for SimDuration {
    type Output = SimDuration;
    fn sub(self, d: SimDuration) -> SimDuration {
        SimDuration(self.0.checked_sub(d.0).expect("negative SimDuration"))
    }
}
impl Mul<u64> for SimDuration {
    type Output = SimDuration;
    fn mul(self, k: u64) -> SimDuration {
        SimDuration(self.0.checked_mul(k).expect("SimDuration overflow"))
    }
}

impl fmt::Display for SimDuration {
    /// Prints in the largest unit that represents the value exactly (`"20 us"`, `"1.5 ms"`).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt_ns(self.0, f)
    }
}
impl fmt::Display for SimTime {
    /// Prints seconds with nanosecond precision, e.g. `"0.050000000 s"`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}.{:09} s",
            self.0 / NANOS_PER_SEC,
            self.0 % NANOS_PER_SEC
        )
    }
}

fn fmt_ns(ns: u64, f: &mut fmt::Formatter<'_>) -> fmt::Result {
    if ns == 0 {
        return write!(f, "0 s");
    }
    for (scale, unit) in [(NANOS_PER_SEC, "s"), (1_000_000, "ms"), (1_000, "us")] {
        if ns >= scale {
            let whole = ns / scale;
            let rem = ns % scale;
            if rem == 0 {
                return write!(f, "{whole} {unit}");
            }
            let width = match scale {
                NANOS_PER_SEC => 9,
                1_000_000 => 6,
                _ => 3,
            };
            let frac = format!("{rem:0width$}");
            return write!(f, "{whole}.{} {unit}", frac.trim_end_matches('0'));
        }
    }
    write!(f, "{ns} ns")
}

impl serde::Serialize for SimDuration {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for SimDuration {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = SimDuration;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(
                    f,
                    "a duration with a unit, e.g. \"10 ms\", \"0.05 s\", \"192 us\""
                )
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<SimDuration, E> {
                SimDuration::parse(v).map_err(E::custom)
            }
        }
        d.deserialize_str(V)
    }
}

/// Scenario files write durations as strings with a unit; the schema says so with a pattern
/// that accepts exactly what [`SimDuration::parse`] reads (digits below 1 ns aside).
impl schemars::JsonSchema for SimDuration {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "Duration".into()
    }
    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({
            "type": "string",
            "pattern": DURATION_PATTERN,
            "description": "A non-negative duration with a unit: ns, us (or µs), ms, s, min or h, e.g. \"10 ms\", \"0.05 s\", \"192 us\". Stored as integer nanoseconds; a bare number is an error.",
            "examples": ["10 ms", "0.05 s", "192 us", "20 s"]
        })
    }
}

/// The regular expression of a duration string in the JSON Schema (`kairos schema`).
pub const DURATION_PATTERN: &str =
    r"^\s*([0-9]+(\.[0-9]*)?|\.[0-9]+)\s*(ns|us|µs|μs|ms|s|min|h)\s*$";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_units_scenarios_use() {
        assert_eq!(SimDuration::parse("10 ms").unwrap().as_nanos(), 10_000_000);
        assert_eq!(SimDuration::parse("0.05 s").unwrap().as_nanos(), 50_000_000);
        assert_eq!(SimDuration::parse("192 us").unwrap().as_nanos(), 192_000);
        assert_eq!(
            SimDuration::parse("20 s").unwrap().as_nanos(),
            20 * NANOS_PER_SEC
        );
        assert_eq!(SimDuration::parse("0.1s").unwrap().as_nanos(), 100_000_000);
        assert_eq!(SimDuration::parse("1.5 us").unwrap().as_nanos(), 1_500);
        assert_eq!(SimDuration::parse(".5 ms").unwrap().as_nanos(), 500_000);
        assert_eq!(
            SimDuration::parse("2 min").unwrap().as_nanos(),
            120 * NANOS_PER_SEC
        );
    }

    #[test]
    fn rejects_bad_durations() {
        for bad in [
            "",
            "10",
            "ms",
            "1.2.3 s",
            "10 parsecs",
            "0.5 ns",
            "-1 s",
            "1e3 s",
        ] {
            assert!(SimDuration::parse(bad).is_err(), "{bad:?} accepted");
        }
        assert!(SimDuration::parse("99999999999999999999 s").is_err());
    }

    #[test]
    fn display_round_trips() {
        for ns in [
            0u64,
            1,
            20_000,
            1_500,
            50_000_000,
            1_500_000,
            20 * NANOS_PER_SEC,
            123_456_789,
        ] {
            let d = SimDuration(ns);
            let text = d.to_string();
            assert_eq!(SimDuration::parse(&text).unwrap(), d, "{text}");
        }
    }

    #[test]
    fn float_conversion_is_exact_on_the_nanosecond_grid() {
        for ns in [0u64, 1, 999_999_999, 20 * NANOS_PER_SEC + 7] {
            let t = SimTime(ns);
            assert_eq!(SimTime::from_secs_f64(t.as_secs_f64()), t);
        }
        assert_eq!(SimDuration::from_secs_f64(-1.0), SimDuration::ZERO);
        assert_eq!(SimDuration::from_secs_f64(f64::NAN), SimDuration::ZERO);
    }
}
