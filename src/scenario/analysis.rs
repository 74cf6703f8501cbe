//! `[analysis]`: how a run's statistics are taken (`docs/outputs.md`, "Measurement window").

use crate::time::SimDuration;

/// `[analysis]`.
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    Eq,
    serde::Deserialize,
    serde::Serialize,
    schemars::JsonSchema,
)]
#[serde(deny_unknown_fields, default)]
pub struct AnalysisSection {
    /// Statistics count from this instant on (default 0 s): network figures only packets
    /// enqueued (sent) at or after it, control costs and tracking errors only the signal from
    /// it on. The files (`packets.csv`, `trace.csv`) keep every row.
    pub warmup: SimDuration,
}

impl AnalysisSection {
    /// No warm-up (the table is then left out of the resolved scenario).
    pub fn is_default(&self) -> bool {
        self.warmup.is_zero()
    }
}
