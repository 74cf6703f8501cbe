//! One integration-test binary (links once). Each module tests one area.
mod bad_scenarios;
mod control_timing;
mod dynamics;
pub mod guard;
mod kernel;
mod multi_loop;
mod mutation;
mod net_links;
mod node_kernels;
mod ode;
mod paper;
mod pbasc;
mod pbasc_loop;
mod pbasc_nodes;
pub mod scenarios;
mod schema;
mod sweeps;
mod wifi;
