//! `kind = "control"`: loops composed of parts in TOML (`docs/control-loops.md`), run by
//! [`crate::component::control_loop`]. PBASC loops are assembled on that engine by
//! `pbasc_loops::simulate`, for this kind's `pbasc` loops and for `kind = "pbasc"`.
//!
//! Each `[[loops]]` entry names its parts by `kind`; the parts are read in two stages so that
//! every error is located at its key: the tables are first taken as TOML, then each is read as
//! the part its `kind` names, and an error in a part is placed at `loops.<i>.<part>.<field>`.

mod check;
mod law;
mod pbasc;
mod pbasc_loops;
mod run;
mod spec;
mod summary;

pub use check::{PbascLoop, Prepared, RaggedRows, ResolvedLoop, ResolvedScenario, prepare};
pub(crate) use pbasc_loops::{ArmSetup, Cpus, Simulated, simulate};
pub use run::run;
pub use spec::*;
pub use summary::{ControlSummary, CostFigures, KernelFigures, LoopFigures, OutputFigures};
