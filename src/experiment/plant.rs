//! `kind = "plant"`: a URDF robot alone, with no controller or a constant joint torque,
//! integrated for a duration and logged at a fixed period (free swing, energy studies).

use crate::scenario::analysis::AnalysisSection;
use crate::scenario::outputs::OutputsSection;
use std::path::PathBuf;

use nalgebra::DVector;

use super::common::{OdeFigures, Outcome, RunError, RunFiles, RunOptions};
use crate::dynamics::Chain;
use crate::ode::{OdeSystem, Segmented};
use crate::output::Trace;
use crate::scenario::{Loaded, ScenarioError, Simulation, check_simulation, require};
use crate::time::SimTime;

/// The whole file of a plant-only scenario.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlantScenario {
    /// `[simulation]`.
    pub simulation: Simulation,
    /// `[plant]`.
    pub plant: FreePlant,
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

/// `[plant]` of a plant-only run.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FreePlant {
    /// URDF file, relative to the scenario file.
    pub urdf: PathBuf,
    /// Initial joint positions (rad or m); default zero.
    #[serde(default)]
    pub q0: Option<Vec<f64>>,
    /// Initial joint velocities; default zero.
    #[serde(default)]
    pub qd0: Option<Vec<f64>>,
    /// Constant joint torque/force (N m or N); default zero (free swing).
    #[serde(default)]
    pub torque: Option<Vec<f64>>,
    /// Gravity vector (m/s²); default (0, 0, -9.81).
    #[serde(default)]
    pub gravity_m_per_s2: Option<[f64; 3]>,
}

/// `M q'' + C q' + g = tau` (30) with constant `tau`; state (q, q').
pub struct FreeChain {
    chain: Chain,
    tau: DVector<f64>,
    ws: std::cell::RefCell<crate::dynamics::Workspace>,
    qdd: std::cell::RefCell<Vec<f64>>,
}

impl OdeSystem for FreeChain {
    fn dim(&self) -> usize {
        2 * self.chain.dof()
    }
    fn rhs(&self, _t: f64, x: &DVector<f64>, dx: &mut DVector<f64>) {
        let n = self.chain.dof();
        let mut ws = self.ws.borrow_mut();
        let mut qdd = self.qdd.borrow_mut();
        let ok = self
            .chain
            .forward_dynamics_with(
                &mut ws,
                &x.as_slice()[..n],
                &x.as_slice()[n..],
                self.tau.as_slice(),
                &mut qdd,
            )
            .is_ok();
        for j in 0..n {
            dx[j] = x[n + j];
            dx[n + j] = if ok { qdd[j] } else { f64::NAN };
        }
    }
}

fn vec_or_zero(v: &Option<Vec<f64>>, n: usize) -> DVector<f64> {
    v.clone().map_or(DVector::zeros(n), DVector::from_vec)
}

/// A validated plant-only scenario with its robot loaded.
pub struct Prepared {
    /// The file, resolved.
    pub s: PlantScenario,
    /// The robot.
    pub chain: Chain,
}

/// Parses and validates; returns the scenario and its robot.
pub fn prepare(l: &Loaded) -> Result<Prepared, ScenarioError> {
    let s: PlantScenario = l.typed()?;
    let src = l.source();
    check_simulation(&src, &s.simulation)?;
    super::common::check_analysis(l, &s.simulation)?;
    super::common::limits_log_grid(l, &s.simulation, 1)?;
    let chain = super::common::load_robot(l, &s.plant.urdf, s.plant.gravity_m_per_s2)?;
    let n = chain.dof();
    for (key, v) in [
        ("plant.q0", &s.plant.q0),
        ("plant.qd0", &s.plant.qd0),
        ("plant.torque", &s.plant.torque),
    ] {
        if let Some(v) = v {
            require(
                &src,
                v.len() == n,
                key,
                format!("expected {n} values (one per joint), got {}", v.len()),
            )?;
            require(
                &src,
                v.iter().all(|x| x.is_finite()),
                key,
                "values must be finite",
            )?;
        }
    }
    Ok(Prepared { s, chain })
}

/// Runs once.
pub fn run(l: &Loaded, p: &Prepared, opts: &RunOptions) -> Result<Outcome, RunError> {
    let (s, chain) = (&p.s, &p.chain);
    let n = chain.dof();
    let q0 = vec_or_zero(&s.plant.q0, n);
    let qd0 = vec_or_zero(&s.plant.qd0, n);
    let tau = vec_or_zero(&s.plant.torque, n);
    let energy = |q: &DVector<f64>, qd: &DVector<f64>| {
        let t = chain.kinetic_energy(q, qd);
        let v = chain.potential_energy(q);
        (t, v)
    };
    let (t0, v0) = energy(&q0, &qd0);
    let mut x0 = DVector::zeros(2 * n);
    x0.rows_mut(0, n).copy_from(&q0);
    x0.rows_mut(n, n).copy_from(&qd0);
    let sys = FreeChain {
        chain: chain.clone(),
        tau: tau.clone(),
        ws: std::cell::RefCell::new(chain.workspace()),
        qdd: std::cell::RefCell::new(vec![0.0; n]),
    };
    let mut cols: Vec<String> = (1..=n).map(|j| format!("q{j}")).collect();
    cols.extend((1..=n).map(|j| format!("qd{j}")));
    cols.extend([
        "kinetic_energy_j".into(),
        "potential_energy_j".into(),
        "total_energy_j".into(),
    ]);
    let mut trace = Trace::new(cols);
    super::common::stream_trace(l, &mut trace, opts, "trace.csv")?;
    let mut seg = Segmented::new(
        sys,
        x0,
        s.simulation.integrator.clone(),
        Some(s.simulation.log_period),
    );
    let end = SimTime::ZERO + s.simulation.duration;
    let mut max_drift: f64 = 0.0;
    let e_ref = t0 + v0;
    let mut row = vec![0.0; 2 * n + 3];
    seg.advance_to(end, &mut |ts, x| {
        let q = DVector::from_column_slice(&x.as_slice()[..n]);
        let qd = DVector::from_column_slice(&x.as_slice()[n..]);
        let (t, v) = energy(&q, &qd);
        row[..2 * n].copy_from_slice(x.as_slice());
        row[2 * n] = t;
        row[2 * n + 1] = v;
        row[2 * n + 2] = t + v;
        max_drift = max_drift.max((t + v - e_ref).abs());
        trace.push(SimTime::from_secs_f64(ts), &row);
    })
    .map_err(|e| RunError::Simulation(super::SimulationError::Plant(e)))?;
    let ode = seg.stats();
    let summary = PlantSummary {
        kind: "plant",
        duration_s: s.simulation.duration.as_secs_f64(),
        dof: n,
        joint_names: chain.joint_names().to_vec(),
        initial_total_energy_j: e_ref,
        max_abs_energy_drift_j: max_drift,
        relative_energy_drift: if e_ref.abs() > 0.0 {
            max_drift / e_ref.abs()
        } else {
            max_drift
        },
        constant_torque: tau.as_slice().to_vec(),
        ode: OdeFigures::from(ode),
    };
    let summary = serde_json::to_value(summary).unwrap_or_default();
    let headline = format!(
        "plant: {n} joints, {} s, max |energy drift| = {max_drift:.3e} J",
        s.simulation.duration.as_secs_f64()
    );
    let mut files = RunFiles::default();
    if opts.outputs {
        files.push_trace("trace.csv".to_string(), &mut trace)?;
    }
    Ok(Outcome {
        summary,
        headline,
        seed: opts.seed.unwrap_or(s.simulation.seed),
        files,
    })
}

/// The whole `summary.json` of a plant run (`docs/outputs.md`; keys sorted on output).
#[derive(Debug, serde::Serialize)]
struct PlantSummary {
    /// Always `"plant"`.
    kind: &'static str,
    /// The simulated duration.
    duration_s: f64,
    /// Degrees of freedom of the chain.
    dof: usize,
    /// The joints, base to tip.
    joint_names: Vec<String>,
    /// Kinetic plus potential energy at t = 0.
    initial_total_energy_j: f64,
    /// The largest |E(t) − E(0)| at the log instants.
    max_abs_energy_drift_j: f64,
    /// That drift over |E(0)| (the drift itself when E(0) = 0).
    relative_energy_drift: f64,
    /// The constant joint torques applied.
    constant_torque: Vec<f64>,
    /// The integrator's counts.
    ode: OdeFigures,
}
