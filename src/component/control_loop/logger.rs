//! The `log_period` grid: advances every loop and writes one trace row per instant.

use super::*;

/// Writes a trace row of every loop on the `log_period` grid.
pub struct Logger {
    /// The grid step.
    pub period: SimDuration,
    /// The last instant of the run (the last row is at the last grid point at or before it).
    pub end: SimTime,
    /// Index of the next row.
    pub k: u64,
}

/// Timer tag of the logger's warm-up instant (its log ticks are `Timer(0)`).
pub const WARMUP_TAG: u32 = 1;

impl Component<Msg, ControlWorld> for Logger {
    fn name(&self) -> &str {
        "trace"
    }
    fn handle(&mut self, msg: Msg, ctx: &mut Context<'_, Msg, ControlWorld>) -> HandlerResult {
        let now = ctx.now();
        let w = ctx.world();
        w.advance_all(now);
        if msg == Msg::Timer(WARMUP_TAG) {
            // The integrals so far, subtracted at the end: the costs count from now on.
            w.at_warmup = Some(
                w.loops
                    .iter()
                    .map(|lp| (lp.integrals.clone(), lp.iae.clone()))
                    .collect(),
            );
            return Ok(());
        }
        if w.trace.is_recording() {
            let mut row = std::mem::take(&mut w.row);
            row.clear();
            for lp in &w.loops {
                lp.trace_row(&mut row);
            }
            w.trace.push(now, &row);
            w.row = row;
        } else {
            w.trace.skip_row();
        }
        self.k += 1;
        if let Some(next) = self
            .period
            .checked_mul(self.k)
            .map(|d| SimTime::ZERO + d)
            .filter(|t| *t <= self.end)
        {
            ctx.schedule_at(next, ctx.me(), Msg::Timer(0))?;
        }
        Ok(())
    }
}
