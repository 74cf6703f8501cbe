//! `kind = "oscillator"`: a damped mass-spring plant, a periodic sampler and a proportional
//! controller over a network (see [`crate::component::oscillator`]).

use crate::scenario::analysis::AnalysisSection;
use crate::scenario::outputs::OutputsSection;
use std::collections::BTreeMap;

use nalgebra::DVector;

use super::common::{KernelFigures, OdeFigures, Outcome, RunError, RunFiles, RunOptions};
use super::network_section::NetworkSection;
use crate::component::oscillator::{Controller, MassSpring, OscWorld, Sensor};
use crate::component::{Msg, NetDriver, NetHost};
use crate::kernel::{Kernel, TieOrder};
use crate::output::Trace;
use crate::rng::StreamFactory;
use crate::scenario::{Loaded, ScenarioError, Simulation, check_simulation, require};
use crate::time::{SimDuration, SimTime};

/// The whole file of an oscillator scenario.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct OscillatorScenario {
    /// `[simulation]`.
    pub simulation: Simulation,
    /// `[plant]`.
    pub plant: PlantSection,
    /// `[controller]`.
    pub controller: ControllerSection,
    /// `[sampling]`.
    pub sampling: SamplingSection,
    /// `[network]` (default: ideal).
    #[serde(default)]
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

/// `[plant]`: `m x'' + c x' + k x = u`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlantSection {
    /// Mass m (kg), > 0.
    pub mass_kg: f64,
    /// Damping c (N s/m), >= 0.
    #[serde(default)]
    pub damping_n_s_per_m: f64,
    /// Stiffness k (N/m), >= 0.
    pub stiffness_n_per_m: f64,
    /// Initial position (m).
    #[serde(default)]
    pub x0_m: f64,
    /// Initial velocity (m/s).
    #[serde(default)]
    pub v0_m_per_s: f64,
}

/// `[controller]`: `u = K (r - x)`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(rename = "OscillatorControllerSection")]
pub struct ControllerSection {
    /// Gain K (N/m).
    pub gain_n_per_m: f64,
    /// Reference r (m).
    #[serde(default)]
    pub reference_m: f64,
}

/// `[sampling]`: a fixed period.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(rename = "OscillatorSamplingSection")]
pub struct SamplingSection {
    /// Sampling period (> 0).
    pub period: SimDuration,
}

/// Node names of this kind, in node-id order.
pub fn node_names() -> Vec<String> {
    vec!["plant".into(), "controller".into()]
}

impl OscillatorScenario {
    /// The resolved scenario as TOML.
    pub fn resolved_toml(&self) -> Result<String, ScenarioError> {
        toml::to_string(self).map_err(|e| ScenarioError {
            file: "resolved".into(),
            location: None,
            key: None,
            message: e.to_string(),
            source_line: None,
        })
    }
}

/// Parses and validates.
pub fn prepare(l: &Loaded) -> Result<OscillatorScenario, ScenarioError> {
    let s: OscillatorScenario = l
        .typed()
        .map_err(|e| super::network_section::locate_network_error(l, e))?;
    let src = l.source();
    check_simulation(&src, &s.simulation)?;
    super::common::check_analysis(l, &s.simulation)?;
    let p = &s.plant;
    require(
        &src,
        p.mass_kg > 0.0 && p.mass_kg.is_finite(),
        "plant.mass_kg",
        "must be a positive mass in kg",
    )?;
    require(
        &src,
        p.damping_n_s_per_m >= 0.0,
        "plant.damping_n_s_per_m",
        "must be >= 0",
    )?;
    require(
        &src,
        p.stiffness_n_per_m >= 0.0,
        "plant.stiffness_n_per_m",
        "must be >= 0",
    )?;
    require(
        &src,
        s.controller.gain_n_per_m.is_finite(),
        "controller.gain_n_per_m",
        "must be a finite number",
    )?;
    require(
        &src,
        !s.sampling.period.is_zero(),
        "sampling.period",
        "must be a positive duration",
    )?;
    super::common::limits_log_grid(l, &s.simulation, 1)?;
    crate::scenario::limits::check_timer_duration(&src, "sampling.period", s.sampling.period)?;
    let mut budget = crate::scenario::limits::TimerBudget::default();
    budget.add(
        "sampling.period",
        crate::scenario::limits::ticks(s.simulation.duration, s.sampling.period, 0),
        "sampling instants",
    );
    budget.check(&src, l.allow_large)?;
    s.network.check(l, &node_names(), s.simulation.duration)?;
    Ok(s)
}

/// Runs once.
pub fn run(l: &Loaded, s: &OscillatorScenario, opts: &RunOptions) -> Result<Outcome, RunError> {
    let seed = opts.seed.unwrap_or(s.simulation.seed);
    let streams = StreamFactory::new(seed, opts.run_index);
    let net = s.network.build(l, &node_names(), &streams)?;
    let sys = MassSpring {
        mass_kg: s.plant.mass_kg,
        damping_n_s_per_m: s.plant.damping_n_s_per_m,
        stiffness_n_per_m: s.plant.stiffness_n_per_m,
        u_n: 0.0,
    };
    let plant = crate::ode::Segmented::new(
        sys,
        DVector::from_vec(vec![s.plant.x0_m, s.plant.v0_m_per_s]),
        s.simulation.integrator.clone(),
        Some(s.simulation.log_period),
    );
    let order = opts.shuffle_ties.map_or(TieOrder::Fifo, TieOrder::Shuffled);
    let mut trace = Trace::new(vec!["x_m".into(), "v_m_per_s".into(), "u_n".into()]);
    super::common::stream_trace(l, &mut trace, opts, "trace.csv")?;
    // Component ids are assigned in order: 0 network driver, 1 plant, 2 controller.
    let world = OscWorld {
        plant,
        trace,
        host: NetHost::new(
            net,
            crate::kernel::ComponentId(0),
            vec![
                Some(crate::kernel::ComponentId(1)),
                Some(crate::kernel::ComponentId(2)),
            ],
        ),
        payloads: BTreeMap::new(),
        samples: Vec::new(),
        applied: Vec::new(),
    };
    let mut k: Kernel<Msg, OscWorld> = Kernel::new(world, order);
    k.add(Box::new(NetDriver));
    let sensor = k.add(Box::new(Sensor {
        period: s.sampling.period,
        k: 0,
    }));
    k.add(Box::new(Controller {
        gain_n_per_m: s.controller.gain_n_per_m,
        reference_m: s.controller.reference_m,
    }));
    k.schedule_at(SimTime::ZERO, sensor, Msg::Timer(0))
        .map_err(|e| RunError::Simulation(e.into()))?;
    let end = SimTime::ZERO + s.simulation.duration;
    super::common::drive_with(&mut k, end, opts)?;
    let stats = k.stats();
    let mut w = k.into_world();
    w.advance(end)
        .map_err(|e| RunError::Simulation(super::SimulationError::Plant(e)))?;
    let x_final = w.plant.state()[0];
    let rms = (w.samples.iter().map(|r| r.x_m * r.x_m).sum::<f64>()
        / w.samples.len().max(1) as f64)
        .sqrt();
    let ode = w.plant.stats();
    let summary = OscillatorSummary {
        kind: "oscillator",
        seed,
        duration_s: s.simulation.duration.as_secs_f64(),
        samples_sent: w.samples.len(),
        commands_applied: w.applied.len(),
        x_final_m: x_final,
        x_rms_at_samples_m: rms,
        kernel: KernelFigures::from(stats),
        ode: OdeFigures::from(ode),
        network: crate::output::network::summary_json(w.host.net.statistics(end).as_ref()),
    };
    let summary = serde_json::to_value(summary).unwrap_or_default();
    let headline = format!(
        "oscillator: {} samples, x(end) = {:.6} m, RMS x at samples = {:.6} m",
        w.samples.len(),
        x_final,
        rms
    );
    let mut files = RunFiles::default();
    if opts.outputs {
        files.push_trace("trace.csv".to_string(), &mut w.trace)?;
    }
    Ok(Outcome {
        summary,
        headline,
        seed,
        files,
    })
}

/// The whole `summary.json` of an oscillator run (`docs/outputs.md`; keys sorted on output).
#[derive(Debug, serde::Serialize)]
struct OscillatorSummary {
    /// Always `"oscillator"`.
    kind: &'static str,
    /// The run's seed.
    seed: u64,
    /// The simulated duration.
    duration_s: f64,
    /// Samples the sensor sent.
    samples_sent: usize,
    /// Commands the actuator applied.
    commands_applied: usize,
    /// The mass's position at the end.
    x_final_m: f64,
    /// RMS of the position at the sampling instants.
    x_rms_at_samples_m: f64,
    /// The event kernel's counts.
    kernel: KernelFigures,
    /// The plant integrator's counts.
    ode: OdeFigures,
    /// The network's statistics (`output::network::summary_json`).
    network: serde_json::Value,
}
