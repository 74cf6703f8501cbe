//! `[loops]`: K PBASC or FSP loops on one network (the paper's future work, "several remote
//! systems"; `docs/multi-loop.md`).
//!
//! Every loop is a copy of the scenario's loop (robot, H_lc, sampling policy, H_c, packets,
//! node CPUs); they differ only in their node names, hence their network addresses and random
//! streams, and in the instant of their first sample (`start_stagger`). Node names and ids:
//!
//! - `controller = "per_loop"` (default): `plant.1, controller.1, plant.2, controller.2, ...`
//!   are node ids `0, 1, 2, 3, ...`;
//! - `controller = "shared"`: `plant.1 ... plant.K` are ids `0 ... K-1` and the one `controller`
//!   serving them all is id `K`.
//!
//! Then come the scenario's other nodes (the disturbance node), in their order. On the 802.11b
//! model a `[[network.nodes]]` entry named `plant` (or `controller`) is a template: it stands for
//! every plant (controller) node, which all get its position. Loop `k` (0-based) sends its
//! samples on flow `2k` and its replies on flow `2k + 1`.

use crate::component::control_loop::pbasc::LoopAddress;
use crate::net::wifi::WifiConfig;
use crate::net::wifi::config::NodeConfig;
use crate::scenario::{Loaded, ScenarioError, Source, require};
use crate::time::SimDuration;

use super::network_section::NetworkSection;
use super::sampling::SamplingSection;

/// The largest K accepted (flows `0 .. 2K` stay below the default traffic flows, 1000 + i).
pub const MAX_LOOPS: u32 = 500;

/// `[loops]`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LoopsSection {
    /// K, the number of loops (1 to 500).
    pub count: u32,
    /// `"per_loop"` (default: a controller node per plant) or `"shared"` (one controller node
    /// serves every plant, on one CPU when `[nodes.controller]` is given).
    #[serde(default)]
    pub controller: ControllerLayout,
    /// Loop k (1-based) takes its first sample at (k - 1) × `start_stagger` (default 0 s: all
    /// at t = 0).
    #[serde(default)]
    pub start_stagger: SimDuration,
    /// Which loops write `trace`/`samples` files and node schedules: `"first"` (default: loop
    /// 1, as `trace.csv` and `samples.csv`) or `"all"` (also `trace_loop<k>.csv`, ...).
    #[serde(default)]
    pub traces: TraceSelection,
    /// Sampling policies by loop: loop k (1-based) uses entry (k − 1) mod len, so
    /// `[gamma_d, fsp]` alternates PBASC and FSP loops; empty (default): `[sampling]` for every
    /// loop. Each entry has the keys of `[sampling]`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sampling: Vec<SamplingSection>,
}

impl LoopsSection {
    /// The sampling section of loop `i` (0-based), `default` when there is no override.
    pub fn sampling_of<'a>(
        &'a self,
        i: usize,
        default: &'a SamplingSection,
    ) -> &'a SamplingSection {
        if self.sampling.is_empty() {
            default
        } else {
            &self.sampling[i % self.sampling.len()]
        }
    }
}

/// Who serves the plants.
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
#[serde(rename_all = "snake_case")]
pub enum ControllerLayout {
    /// One controller node per plant.
    #[default]
    PerLoop,
    /// One controller node for every plant.
    Shared,
}

/// Which loops write their per-loop files.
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
#[serde(rename_all = "snake_case")]
pub enum TraceSelection {
    /// Loop 1 only.
    #[default]
    First,
    /// Every loop.
    All,
}

/// The node layout of a run: names of the loop endpoints (node ids `0 ..` in this order), the
/// addresses of every loop, and which loops each controller node serves.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// Endpoint names, in node-id order.
    pub names: Vec<String>,
    /// Per loop.
    pub loops: Vec<LoopAddress>,
    /// Per controller node: its name and the loops it serves.
    pub controllers: Vec<(String, Vec<usize>)>,
    /// The plant node's name of each loop.
    pub plant_names: Vec<String>,
}

impl Layout {
    /// The classic single loop: `plant` (node 0) and `controller` (node 1).
    pub fn single() -> Layout {
        Layout {
            names: vec!["plant".into(), "controller".into()],
            loops: vec![LoopAddress::SINGLE],
            controllers: vec![("controller".into(), vec![0])],
            plant_names: vec!["plant".into()],
        }
    }

    /// The layout of `[loops]` (see the module doc); the classic one without the table.
    pub fn of(loops: Option<&LoopsSection>) -> Layout {
        let Some(ls) = loops else {
            return Layout::single();
        };
        let k = ls.count as usize;
        let flows = |i: usize| ((2 * i) as u32, (2 * i + 1) as u32);
        let plant_names: Vec<String> = (1..=k).map(|i| format!("plant.{i}")).collect();
        match ls.controller {
            ControllerLayout::PerLoop => {
                let mut names = Vec::with_capacity(2 * k);
                let mut addrs = Vec::with_capacity(k);
                let mut controllers = Vec::with_capacity(k);
                for (i, plant) in plant_names.iter().enumerate() {
                    names.push(plant.clone());
                    names.push(format!("controller.{}", i + 1));
                    let (samples_flow, replies_flow) = flows(i);
                    addrs.push(LoopAddress {
                        index: i,
                        plant: (2 * i) as u32,
                        controller: (2 * i + 1) as u32,
                        samples_flow,
                        replies_flow,
                    });
                    controllers.push((format!("controller.{}", i + 1), vec![i]));
                }
                Layout {
                    names,
                    loops: addrs,
                    controllers,
                    plant_names,
                }
            }
            ControllerLayout::Shared => {
                let mut names = plant_names.clone();
                names.push("controller".into());
                let addrs = (0..k)
                    .map(|i| {
                        let (samples_flow, replies_flow) = flows(i);
                        LoopAddress {
                            index: i,
                            plant: i as u32,
                            controller: k as u32,
                            samples_flow,
                            replies_flow,
                        }
                    })
                    .collect();
                Layout {
                    names,
                    loops: addrs,
                    controllers: vec![("controller".into(), (0..k).collect())],
                    plant_names,
                }
            }
        }
    }
}

/// Checks `[loops]` against the run's duration and network.
pub fn check(
    l: &Loaded,
    loops: &LoopsSection,
    duration: SimDuration,
    network: &NetworkSection,
) -> Result<(), ScenarioError> {
    let src = l.source();
    require(
        &src,
        (1..=MAX_LOOPS).contains(&loops.count),
        "loops.count",
        format!("K = {} must be between 1 and {MAX_LOOPS}", loops.count),
    )?;
    let last_start = loops
        .start_stagger
        .as_nanos()
        .checked_mul(u64::from(loops.count - 1));
    require(
        &src,
        last_start.is_some_and(|s| s < duration.as_nanos()),
        "loops.start_stagger",
        format!(
            "the last loop would start at {} x {} = {}, after the end of the run ({duration})",
            loops.count - 1,
            loops.start_stagger,
            last_start.map_or("overflow".to_string(), |s| SimDuration::from_nanos(s)
                .to_string())
        ),
    )?;
    if let NetworkSection::Wifi80211b(c) = network {
        check_flows(&src, c, loops.count)?;
    }
    Ok(())
}

/// The loops use flows `0 .. 2K`: a traffic source on one of them would be counted as a loop's.
fn check_flows(src: &Source<'_>, c: &WifiConfig, k: u32) -> Result<(), ScenarioError> {
    for (i, t) in c.traffic.iter().enumerate() {
        if let Some(f) = t.flow {
            require(
                src,
                f >= 2 * k,
                &format!("network.traffic.{i}.flow"),
                format!(
                    "flow {f} is used by loop {} ({}); with [loops] count = {k} the loops use \
                     flows 0 to {}: give this source a flow >= {}",
                    f / 2 + 1,
                    if f % 2 == 0 {
                        "its samples"
                    } else {
                        "its replies"
                    },
                    2 * k - 1,
                    2 * k
                ),
            )?;
        }
    }
    Ok(())
}

/// The network of a multi-loop run: on the 802.11b model, the `plant` and `controller` template
/// nodes are replaced by the loop endpoints (at the template's position), which come first in
/// node-id order; an endpoint listed by its own name (`plant.3`) keeps its entry. Link models
/// take the names as they are.
pub fn expand_network(network: &NetworkSection, layout: &Layout) -> NetworkSection {
    let NetworkSection::Wifi80211b(c) = network else {
        return network.clone();
    };
    let find = |name: &str| c.nodes.iter().find(|n| n.name == name);
    let template = |name: &str| -> Option<&NodeConfig> {
        let base = name.split('.').next().unwrap_or(name);
        find(base)
    };
    let mut nodes = Vec::with_capacity(c.nodes.len() + layout.names.len());
    for name in &layout.names {
        if let Some(own) = find(name) {
            nodes.push(own.clone());
        } else if let Some(t) = template(name) {
            nodes.push(NodeConfig {
                name: name.clone(),
                position_m: t.position_m,
            });
        }
    }
    let is_template = |n: &str| n == "plant" || n == "controller";
    for n in &c.nodes {
        if !layout.names.contains(&n.name) && !is_template(&n.name) {
            nodes.push(n.clone());
        }
    }
    let mut c = c.as_ref().clone();
    c.nodes = nodes;
    NetworkSection::Wifi80211b(Box::new(c))
}
