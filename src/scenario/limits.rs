//! Resource and range limits of scenario and model input (`docs/limits.md`, section "Scenario
//! and model input").
//!
//! Hard limits protect correctness (a file that is not a file, clock drift that would stop
//! simulated time, instants past 64-bit nanoseconds); nothing lifts them. Soft limits bound
//! the work and the output a scenario asks for (rows of per-sample files, timer events, the
//! Γ_d search); `--allow-large` ([`super::Loaded::allow_large`]) lifts them. Every estimate is
//! computed before any work, in `u128`, so that it cannot overflow itself.

use super::{ScenarioError, Source, require};
use crate::time::SimDuration;

pub use crate::node::{MAX_CLOCK_OFFSET_NS, MAX_DRIFT_PPB};

/// Largest scenario file read (hard).
pub const MAX_SCENARIO_BYTES: u64 = 16 * 1024 * 1024;
/// Largest URDF file read (hard).
pub const MAX_URDF_BYTES: u64 = 64 * 1024 * 1024;
/// Deepest XML element nesting of a URDF (hard): the XML parser and the URDF deserialiser
/// recurse once per level, and a real robot description needs fewer than ten.
pub const MAX_URDF_DEPTH: usize = 256;
/// Longest simulated duration, and longest duration a timer may add to the clock (hard): 100
/// days. Below 2^53 ns float seconds are exact; an instant of the run plus such a duration
/// stays far below `u64::MAX` ns.
pub const MAX_DURATION: SimDuration = SimDuration::from_secs(100 * 86_400);
/// Rows of one per-sample output file: `trace.csv`, `trace_loop<k>.csv`, `samples*.csv` (soft).
pub const MAX_ROWS_PER_FILE: u128 = 10_000_000;
/// Points of the log grid over all loops of a run (soft): every loop evaluates the grid for
/// its error statistics, written or not.
pub const MAX_LOG_POINTS: u128 = 100_000_000;
/// Timer events of a run: sampling instants, periodic task releases (soft).
pub const MAX_TIMER_EVENTS: u128 = 100_000_000;
/// Predictions Γ_d evaluates per sampling decision, N_max = T_max / Δ (soft).
pub const MAX_GAMMA_D_STEPS: u128 = 1_000_000;

/// The sentence every soft-limit error ends with.
pub const LIFT: &str = "pass --allow-large to lift this soft limit (docs/limits.md)";

/// `Ok` if `cond` or the soft limits are lifted, else an error at `key` ending with [`LIFT`].
pub fn soft(
    src: &Source<'_>,
    allow_large: bool,
    cond: bool,
    key: &str,
    msg: impl Into<String>,
) -> Result<(), ScenarioError> {
    require(
        src,
        cond || allow_large,
        key,
        format!("{}; {LIFT}", msg.into()),
    )
}

/// A duration a timer adds to the clock must not exceed [`MAX_DURATION`] (hard).
pub fn check_timer_duration(
    src: &Source<'_>,
    key: &str,
    d: SimDuration,
) -> Result<(), ScenarioError> {
    require(
        src,
        d <= MAX_DURATION,
        key,
        format!(
            "{d} exceeds 100 days ({} s), the longest duration a timer may add to the clock \
             (a hard limit: later instants would overflow)",
            MAX_DURATION.as_nanos() / 1_000_000_000
        ),
    )
}

/// Instants `0, p, 2p, ...` in `[0, duration]` by a clock `drift_ppb` fast: at most
/// `floor(duration (1e9 + drift) / (1e9 p)) + 1` (a local period p lasts p 1e9 / (1e9 + drift)
/// of simulated time). `p` must be positive and `1e9 + drift > 0`.
pub fn ticks(duration: SimDuration, p: SimDuration, drift_ppb: i64) -> u128 {
    let num = duration.as_nanos() as u128 * (1_000_000_000i128 + drift_ppb as i128).max(0) as u128;
    num / (1_000_000_000u128 * p.as_nanos().max(1) as u128) + 1
}

/// The rows of a per-sample file (`what`, e.g. `trace.csv`) against [`MAX_ROWS_PER_FILE`], at
/// `key`; `how` says where the estimate comes from.
pub fn check_rows(
    src: &Source<'_>,
    allow_large: bool,
    key: &str,
    what: &str,
    rows: u128,
    how: &str,
) -> Result<(), ScenarioError> {
    soft(
        src,
        allow_large,
        rows <= MAX_ROWS_PER_FILE,
        key,
        format!(
            "{what} would have {rows} rows ({how}), above the limit of {MAX_ROWS_PER_FILE} \
             rows per file"
        ),
    )
}

/// The log grid (`simulation.log_period`): rows of each trace file, and points over `loops`
/// loops that evaluate it.
pub fn check_log_grid(
    src: &Source<'_>,
    allow_large: bool,
    duration: SimDuration,
    log_period: SimDuration,
    loops: u64,
) -> Result<(), ScenarioError> {
    let rows = ticks(duration, log_period, 0);
    let key = "simulation.log_period";
    check_rows(
        src,
        allow_large,
        key,
        "trace.csv",
        rows,
        &format!("duration {duration} / log_period {log_period} + 1"),
    )?;
    let points = rows * loops as u128;
    soft(
        src,
        allow_large,
        points <= MAX_LOG_POINTS,
        key,
        format!(
            "the {loops} loops would evaluate {points} log points ({rows} each), above the \
             limit of {MAX_LOG_POINTS} per run"
        ),
    )
}

/// The timer events of a run, by the key that asks for them.
#[derive(Debug, Default)]
pub struct TimerBudget {
    items: Vec<(String, u128, &'static str)>,
}

impl TimerBudget {
    /// `events` timer events (`what`: "sampling instants", "releases") asked for at `key`.
    pub fn add(&mut self, key: impl Into<String>, events: u128, what: &'static str) {
        self.items.push((key.into(), events, what));
    }

    /// The total against [`MAX_TIMER_EVENTS`]; the error is at the largest contributor.
    pub fn check(&self, src: &Source<'_>, allow_large: bool) -> Result<(), ScenarioError> {
        let total: u128 = self.items.iter().map(|i| i.1).sum();
        let Some((key, n, what)) = self.items.iter().max_by_key(|i| i.1) else {
            return Ok(());
        };
        soft(
            src,
            allow_large,
            total <= MAX_TIMER_EVENTS,
            key,
            format!(
                "the run would fire about {total} timer events ({n} {what} from this key), \
                 above the limit of {MAX_TIMER_EVENTS} per run"
            ),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_counts_instants_in_the_closed_interval() {
        let ms = SimDuration::from_millis;
        // 0, 10, ..., 100 ms: 11 instants.
        assert_eq!(ticks(ms(100), ms(10), 0), 11);
        assert_eq!(ticks(ms(99), ms(10), 0), 10);
        // 100 ppm fast: 20 s x 1.0001 / 4 ms = 5000.5 -> 5000 + 1.
        assert_eq!(ticks(SimDuration::from_secs(20), ms(4), 100_000), 5001);
        // No overflow at the extremes.
        let max = SimDuration::from_nanos(u64::MAX);
        assert_eq!(
            ticks(max, SimDuration::from_nanos(1), MAX_DRIFT_PPB),
            u64::MAX as u128 * 1_001_000_000 / 1_000_000_000 + 1
        );
    }
}
