//! `[outputs]`: which of a run's files are written (`docs/outputs.md`, "Choosing the files").
//! Summaries (`summary.json`, `scenario.resolved.toml`, `manifest.json`) are always written.

/// `[outputs]`: each switch defaults to `true`.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize, schemars::JsonSchema,
)]
#[serde(deny_unknown_fields, default)]
pub struct OutputsSection {
    /// `trace.csv` (and `trace_loop<k>.csv`): the signals on the log grid.
    pub trace: bool,
    /// `samples.csv` (and `samples_loop<k>.csv`): one row per sample.
    pub samples: bool,
    /// `packets.csv`: one row per packet of a network with a packet log.
    pub packets: bool,
    /// `frames.pcap`: every frame on the 802.11b channel.
    pub pcap: bool,
    /// The plots `kairos run` and `kairos sweep` draw (`--no-plots` also turns them off).
    pub plots: bool,
    /// The window `[start, end]` of the schedule charts (`schedule_<node>.svg`), e.g.
    /// `["2.9 s", "3.1 s"]`; start < end <= the run's duration. Default: the first 100 ms
    /// (or the whole run if shorter). Only the charts depend on it; the CSV has every event.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub schedule_window: Option<[SimDuration; 2]>,
}

use crate::time::SimDuration;

/// The default schedule-chart window: the first 100 ms.
pub const DEFAULT_SCHEDULE_WINDOW: SimDuration = SimDuration::from_nanos(100_000_000);

impl Default for OutputsSection {
    fn default() -> Self {
        OutputsSection {
            trace: true,
            samples: true,
            packets: true,
            pcap: true,
            plots: true,
            schedule_window: None,
        }
    }
}

impl OutputsSection {
    /// Every switch on (the table is then left out of the resolved scenario).
    pub fn is_all(&self) -> bool {
        *self == OutputsSection::default()
    }

    /// Whether the file `name` of a run is written: the summaries always; the others by their
    /// switch.
    pub fn keeps(&self, name: &str) -> bool {
        if name.starts_with("trace") && name.ends_with(".csv") {
            self.trace
        } else if name.starts_with("samples") && name.ends_with(".csv") {
            self.samples
        } else if name == "packets.csv" {
            self.packets
        } else if name == "frames.pcap" {
            self.pcap
        } else {
            true
        }
    }
}
