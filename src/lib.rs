//! # kairos
//!
//! A deterministic discrete-event co-simulator for networked control systems: robot plants
//! integrated as ODEs, control components that sample and act at events, and networks (ideal,
//! delayed, lossy, 802.11b DCF) that carry their packets, all driven by one event kernel in
//! integer nanoseconds.
//!
//! ## Layers (arrows point down only; see `docs/architecture.md`)
//! - [`time`], [`rng`]: integer-nanosecond time; seeded per-component random streams.
//! - [`kernel`]: the event set, handlers, tie-breaking and tracing. Knows no domain.
//! - [`ode`]: ODE trait, RK4 and Dormand-Prince 5(4) with dense output; segment integration.
//! - [`dynamics`]: rigid-body serial chains (RNEA, CRBA, forward dynamics), URDF loading.
//! - [`lti`]: linear time-invariant plants advanced exactly (matrix exponential) with their
//!   quadratic cost (Van Loan).
//! - [`control`]: the PBASC maths: scattering, VPS/VPH, trigger policies, controllers.
//! - [`net`]: sans-IO network models: links and the 802.11b PHY/MAC, pcap output.
//! - [`node`]: sans-IO real-time node kernels: tasks, schedulers, interrupts, local clocks.
//! - [`component`]: the only glue between the kernel and the domain modules.
//! - [`scenario`]: the TOML format, validation and assembly of a run.
//! - [`experiment`]: single runs, metrics, Monte Carlo sweeps.
//! - [`output`]: CSV, JSON, plots; atomic output directories.
//! - [`cli`]: the `kairos` command.
//!
//! ## Determinism contract
//! Same scenario + seed gives byte-identical outputs on any machine and thread count. Time is
//! integer nanoseconds; events at the same instant fire in the order they were scheduled (a
//! stable sequence number); every random stream is derived from (master seed, component key,
//! run). See `docs/determinism.md`.

pub mod cli;
pub mod component;
pub mod control;
pub mod dynamics;
pub mod experiment;
pub mod fmu;
pub mod hash;
pub mod kernel;
pub mod lti;
pub mod net;
pub mod node;
pub mod ode;
pub mod output;
pub mod rng;
pub mod scenario;
pub mod time;
