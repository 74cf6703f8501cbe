//! `kind = "network"`: an 802.11b channel alone (nodes, positions, traffic sources, no plant),
//! for MAC timing studies. Outputs `packets.csv`, `frames.pcap` and the channel statistics.

use super::common::{Outcome, RunError, RunFiles, RunOptions};
use super::network_section::NetworkSection;
use crate::net::Network;
use crate::net::wifi::run_network_only;
use crate::rng::StreamFactory;
use crate::scenario::analysis::AnalysisSection;
use crate::scenario::outputs::OutputsSection;
use crate::scenario::{Loaded, ScenarioError, Simulation, check_simulation};
use crate::time::SimTime;

/// The whole file of a network-only scenario.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct NetworkScenario {
    /// `[simulation]`.
    pub simulation: Simulation,
    /// `[network]`: must be `model = "wifi80211b"` (link models have no traffic sources).
    pub network: NetworkSection,
    /// `[analysis]`: the measurement window (`docs/outputs.md`).
    #[serde(default, skip_serializing_if = "AnalysisSection::is_default")]
    pub analysis: AnalysisSection,
    /// `[outputs]`: which files the run writes (default all; `docs/outputs.md`).
    #[serde(default, skip_serializing_if = "OutputsSection::is_all")]
    pub outputs: OutputsSection,
    /// `[sweep]`: read by `kairos sweep`, ignored by a single run.
    #[serde(default, skip_serializing)]
    #[schemars(with = "Option<serde_json::Map<String, serde_json::Value>>")]
    pub sweep: Option<toml::Table>,
}

/// Parses and validates.
pub fn prepare(l: &Loaded) -> Result<NetworkScenario, ScenarioError> {
    let s: NetworkScenario = l
        .typed()
        .map_err(|e| super::network_section::locate_network_error(l, e))?;
    check_simulation(&l.source(), &s.simulation)?;
    super::common::check_analysis(l, &s.simulation)?;
    match &s.network {
        NetworkSection::Wifi80211b(c) => {
            let located = |e| super::network_section::wifi_error(l, c, &e);
            // Names, ranges and hard limits first, then the traffic estimate (soft limits),
            // then the channel itself: nothing is built for a refused scenario.
            c.validate().map_err(located)?;
            c.check_load(s.simulation.duration, l.allow_large)
                .map_err(located)?;
            crate::net::wifi::WifiNetwork::new(c, &StreamFactory::new(0, 0)).map_err(located)?;
        }
        _ => {
            return Err(l.source().error_key(
                "network.model",
                "a network-only scenario needs model = \"wifi80211b\" (link models carry no traffic of their own)",
            ));
        }
    }
    Ok(s)
}

/// Runs once.
pub fn run(l: &Loaded, s: &NetworkScenario, opts: &RunOptions) -> Result<Outcome, RunError> {
    let NetworkSection::Wifi80211b(cfg) = &s.network else {
        unreachable!("checked above")
    };
    let seed = opts.seed.unwrap_or(s.simulation.seed);
    let streams = StreamFactory::new(seed, opts.run_index);
    let mut net = run_network_only(cfg, &streams, s.simulation.duration)
        .map_err(|e| RunError::Simulation(e.into()))?;
    net.set_warmup(SimTime::ZERO + s.analysis.warmup);
    let end = SimTime::ZERO + s.simulation.duration;
    let mut summary = crate::output::network::summary_json(net.statistics(end).as_ref());
    if let Some(o) = summary.as_object_mut() {
        o.insert("kind".into(), "network".into());
        o.insert("seed".into(), seed.into());
        o.insert(
            "duration_s".into(),
            s.simulation.duration.as_secs_f64().into(),
        );
    }
    let headline = network_headline(&summary, net.logs().frames.map_or(0, |f| f.len()));
    let mut files = RunFiles::default();
    if opts.outputs {
        super::common::network_files(l, net.logs(), opts.stream_dir.as_deref(), &mut files)?;
    }
    Ok(Outcome {
        summary,
        headline,
        seed,
        files,
    })
}

/// The console line of a network run: stations, throughput, collision probability, mean and
/// p99 MAC access delay, busy fraction, frames on air (and the window with a warm-up).
fn network_headline(summary: &serde_json::Value, frames: usize) -> String {
    let t = &summary["total"];
    let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    let stations = summary["nodes"].as_array().map_or(0, Vec::len);
    let delay = &t["access_delay_us"];
    let ms = |v: &serde_json::Value| match v.as_f64() {
        Some(us) => format!("{:.3} ms", us / 1000.0),
        None => "-".to_string(),
    };
    let window = match summary["warmup_s"].as_f64() {
        Some(w) => format!(" from {w} s"),
        None => String::new(),
    };
    format!(
        "network: {stations} stations, throughput {:.3} Mbit/s, collision probability {:.4}, MAC access delay mean {} p99 {}, channel busy {:.1} %, {frames} frames on air over {} s{window}",
        f(&t["throughput_bit_per_s"]) / 1e6,
        f(&t["collision_probability"]),
        ms(&delay["mean"]),
        ms(&delay["p99"]),
        100.0 * f(&t["channel_busy_fraction"]),
        f(&summary["duration_s"]),
    )
}
