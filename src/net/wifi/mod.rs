//! IEEE 802.11b: the HR/DSSS PHY (IEEE 802.11-2016 clause 16) and the DCF MAC (clause 10.3),
//! as one sans-IO channel object, [`WifiNetwork`], implementing [`crate::net::Network`].
//!
//! The MAC is decomposed by responsibility, as in ns-3 (see `docs/wifi.md`):
//! - [`phy`]: airtime per rate and preamble, IFS values, response rates;
//! - [`medium`]: geometry, propagation delay, connectivity, the reception rule;
//! - [`access`]: DCF channel access (deferral and backoff) as arithmetic over idle time;
//! - [`txop`]: queue, contention window, retry counters;
//! - [`exchange`]: DATA-SIFS-ACK, RTS/CTS, timeouts;
//! - [`traffic`]: traffic sources owned by the network;
//! - [`log`]: the packet log and the per-packet delay breakdown;
//! - [`stats`]: the summary; [`check`]: invariants of a run.
//!
//! Guarantees: time is integer nanoseconds throughout; the MAC's randomness is integer-only
//! (backoff draws `random_range(0..=cw)`), from streams keyed by node name; the same
//! configuration and seed give bit-identical frame and packet logs. Configuration errors are
//! returned as [`WifiConfigError`], never panics.
//!
//! ```
//! use kairos::net::wifi::{WifiConfig, run_network_only};
//! use kairos::rng::StreamFactory;
//! use kairos::time::SimDuration;
//! let cfg = WifiConfig::from_toml_str(r#"
//!     nodes = [{ name = "ap" }, { name = "sta" }]
//!     [[traffic]]
//!     name = "load"
//!     kind = "saturated"
//!     src = "sta"
//!     dst = "ap"
//!     bytes = 1500
//! "#).unwrap();
//! let net = run_network_only(&cfg, &StreamFactory::new(1, 0), SimDuration::from_millis(100)).unwrap();
//! assert!(net.packets().iter().any(|p| p.t_done.is_some()));
//! kairos::net::wifi::check::check_invariants(&net).unwrap();
//! ```

pub mod access;
pub mod check;
pub mod config;
pub mod exchange;
pub mod log;
pub mod medium;
pub mod network;
pub mod phy;
pub mod stations;
pub mod stats;
pub mod traffic;
pub mod txop;

pub use config::{WifiConfig, WifiConfigError};
pub use network::{WifiNetwork, run_network_only};
pub use phy::Rate;
