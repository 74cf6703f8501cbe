//! What a `kind = "control"` run reports in `summary.json`, as typed records (`docs/outputs.md`,
//! `docs/control-loops.md` "Outputs"); the run fills them and serialises them once.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::component::control_loop::LoopCounters;
use crate::component::cpu::CpuStats;
pub use crate::experiment::common::KernelFigures;
use crate::experiment::pbasc::SampledLoopFigures;

/// The whole `summary.json` of a control run (keys sorted on output, as every summary's).
#[derive(Debug, Serialize)]
pub struct ControlSummary {
    /// Always `"control"`.
    pub kind: &'static str,
    /// The run's seed.
    pub seed: u64,
    /// The simulated duration T.
    pub duration_s: f64,
    /// `[analysis] warmup`, when set: the costs count from it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub warmup_s: Option<f64>,
    /// Each loop, in scenario order.
    pub loops: Vec<LoopFigures>,
    /// The event kernel's counts.
    pub kernel: KernelFigures,
    /// The network's statistics (`output::network::summary_json`).
    pub network: serde_json::Value,
    /// The node CPUs by node name; absent without `[nodes]`.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub nodes: BTreeMap<String, CpuStats>,
}

/// One loop's figures.
#[derive(Debug, Serialize)]
pub struct LoopFigures {
    /// The loop's name.
    pub name: String,
    /// Its counts: checks, samples and controls sent, received, lost, applied, stale, zeroed.
    #[serde(flatten)]
    pub counters: LoopCounters,
    /// The quadratic cost over the window [warmup, T].
    pub cost: CostFigures,
    /// Per output: IAE and ISE over the window.
    pub outputs: Vec<OutputFigures>,
    /// Matrix exponentials the LTI plant computed (0 for an FMU plant); absent for a PBASC
    /// loop.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub matrix_exponentials: Option<u64>,
    /// An FMU plant's counts; absent for an LTI plant.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fmu: Option<crate::fmu::FmuFigures>,
    /// The figures of a loop of `urdf` plant and `pbasc` controller (`control/pbasc.rs`);
    /// absent for the other loops.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pbasc: Option<SampledLoopFigures>,
}

/// J = ∫ xᵀQ_x x + yᵀQ_y y + uᵀRu dt over the window (exact for an LTI plant, by Van Loan's
/// block exponential; `docs/control-loops.md`), and J divided by the window's length.
#[derive(Debug, Serialize)]
pub struct CostFigures {
    /// J.
    pub integral: f64,
    /// J / (T − warmup).
    pub mean: f64,
}

/// One output's error integrals.
#[derive(Debug, Serialize)]
pub struct OutputFigures {
    /// The output's number, from 1.
    pub output: usize,
    /// ∫ |e| dt, e = r − y (Simpson's rule per interval: the one approximate figure).
    pub iae: f64,
    /// ∫ e² dt (exact for an LTI plant, as J).
    pub ise: f64,
}
