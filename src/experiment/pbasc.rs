//! `kind = "pbasc"`: the paper's architecture (Fig. 2) around a URDF robot, with Γ_d or FSP
//! sampling, over any network model (see [`crate::component::pbasc`] and `docs/pbasc.md`).

use crate::scenario::analysis::AnalysisSection;
use crate::scenario::outputs::OutputsSection;
use std::path::PathBuf;

use nalgebra::DVector;

use super::common::{Outcome, RunError, RunFiles, RunOptions};
use super::loops::{Layout, LoopsSection, TraceSelection, expand_network};
use super::network_section::NetworkSection;
use super::nodes::NodesSection;
use crate::component::pbasc::{
    ArmLoop, ControllerNode, LoopState, PbascWorld, PlantNode, Reference, TIMER_SAMPLE,
};
use crate::component::{Msg, NetDriver, NetHost};
use crate::control::controller::{BiasSchedule, NetworkedController};
use crate::control::energy::{EnergyMonitor, EnergyTolerance};
use crate::control::packet::{HoldConfig, PlantReceiver};
use crate::control::scattering::Scattering;
use crate::control::trajectory::{JointTrajectories, Trajectory};
use crate::dynamics::Chain;
use crate::kernel::{ComponentId, Kernel, TieOrder};
use crate::ode::Segmented;
use crate::output::{fmt_f64, fmt_time_s};
use crate::rng::StreamFactory;
use crate::scenario::{Loaded, MatrixSpec, ScenarioError, Simulation, check_simulation, require};
use crate::time::{SimDuration, SimTime};

/// The whole file of a PBASC scenario.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PbascScenario {
    /// `[simulation]`.
    pub simulation: Simulation,
    /// `[plant]`: the robot H_p (30).
    pub plant: RobotSection,
    /// `[local_controller]`: H_lc (31)-(32).
    pub local_controller: LocalSection,
    /// `[wave]`: the scattering transform (18), (20).
    #[serde(default)]
    pub wave: WaveSection,
    /// `[sampling]`: Γ_d (11)-(16) or FSP.
    pub sampling: SamplingSection,
    /// `[controller]`: H_c (27).
    pub controller: ControllerSection,
    /// `[[trajectory]]`: y_d per joint, in joint order (A4).
    pub trajectory: Vec<Trajectory>,
    /// `[packets]`: A5/A6 handling options.
    #[serde(default)]
    pub packets: HoldConfig,
    /// `[energy]`: tolerance of the passivity checks (22)-(24).
    #[serde(default)]
    pub energy: EnergyTolerance,
    /// `[network]` (default: ideal).
    #[serde(default)]
    pub network: NetworkSection,
    /// `[nodes.plant]`, `[nodes.controller]`: node kernels (CPUs); absent: instantaneous nodes.
    #[serde(default, skip_serializing_if = "NodesSection::is_empty")]
    pub nodes: NodesSection,
    /// `[loops]`: K copies of the loop on one network (`docs/multi-loop.md`); absent: one loop
    /// with nodes `plant` and `controller`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub loops: Option<LoopsSection>,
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

/// `[plant]`: a URDF robot and its initial state.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RobotSection {
    /// URDF file, relative to the scenario file.
    pub urdf: PathBuf,
    /// Initial joint positions (rad or m); default: the trajectory at t = 0.
    #[serde(default)]
    pub q0: Option<Vec<f64>>,
    /// Initial joint velocities; default zero (the paper's "start at rest on the trajectory":
    /// `q0 = y_d(0)`, `qd0 = 0`, hence `s(0) = -y_d'(0)`).
    #[serde(default)]
    pub qd0: Option<Vec<f64>>,
    /// Gravity vector in the base frame (m/s²); default (0, 0, -9.81).
    #[serde(default)]
    pub gravity_m_per_s2: Option<[f64; 3]>,
}

/// `[local_controller]`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LocalSection {
    /// Λ of (5), (32), in 1/s: a positive diagonal matrix (scalar or list).
    pub lambda_per_s: MatrixSpec,
}

/// `[wave]`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct WaveSection {
    /// Wave impedance b > 0 of (18), (20).
    pub b: f64,
}

impl Default for WaveSection {
    fn default() -> Self {
        WaveSection { b: 1.0 }
    }
}

pub use super::sampling::SamplingSection;

/// `[controller]`: H_c (27).
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(rename = "PbascControllerSection")]
pub struct ControllerSection {
    /// K_c: positive diagonal (scalar or list).
    pub k_c: MatrixSpec,
    /// The bias r_c(t): `[[controller.bias]] joint = 1, value = 0.9, from = "3 s", until =
    /// "10 s"` (0-based joint index).
    #[serde(default)]
    pub bias: BiasSchedule,
}

/// Node names of this kind on link models, in node-id order (without `[loops]`).
pub fn node_names() -> Vec<String> {
    Layout::single().names
}

/// A validated PBASC scenario with its robot loaded.
pub struct Prepared {
    /// The file, resolved.
    pub s: PbascScenario,
    /// The robot.
    pub chain: Chain,
    /// Λ diagonal.
    pub lambda: DVector<f64>,
    /// K_c diagonal.
    pub k_c: DVector<f64>,
}

/// Parses and validates (including the URDF and every semantic check).
pub fn prepare(l: &Loaded) -> Result<Prepared, ScenarioError> {
    let s: PbascScenario = l
        .typed()
        .map_err(|e| locate_trajectory_error(l, e))
        .map_err(|e| super::network_section::locate_network_error(l, e))?;
    let src = l.source();
    check_simulation(&src, &s.simulation)?;
    super::common::check_analysis(l, &s.simulation)?;
    let chain = super::common::load_robot(l, &s.plant.urdf, s.plant.gravity_m_per_s2)?;
    let n = chain.dof();
    require(&src, n > 0, "plant.urdf", "the robot has no movable joint")?;
    require(
        &src,
        s.trajectory.len() == n,
        "trajectory",
        format!(
            "{} trajectories given, the robot has {n} joints (one [[trajectory]] per joint, in order)",
            s.trajectory.len()
        ),
    )?;
    for (j, t) in s.trajectory.iter().enumerate() {
        t.validate()
            .map_err(|m| src.error_key(&format!("trajectory.{j}"), m.to_string()))?;
    }
    let (lambda, k_c) = check_arm(
        &src,
        n,
        &ArmKeys {
            q0: "plant.q0",
            qd0: "plant.qd0",
            lambda: "local_controller.lambda_per_s",
            b: "wave.b",
            k_c: "controller.k_c",
            bias: "controller.bias",
            energy: "energy",
        },
        ArmParams {
            q0: &s.plant.q0,
            qd0: &s.plant.qd0,
            lambda: &s.local_controller.lambda_per_s,
            b: s.wave.b,
            k_c: &s.controller.k_c,
            bias: &s.controller.bias,
            energy: &s.energy,
        },
    )?;
    super::sampling::check(&src, "sampling", &s.sampling, n, &lambda)?;
    if let Some(ls) = &s.loops {
        for (i, sec) in ls.sampling.iter().enumerate() {
            super::sampling::check(&src, &format!("loops.sampling.{i}"), sec, n, &lambda)?;
        }
    }
    let layout = Layout::of(s.loops.as_ref());
    if let Some(ls) = &s.loops {
        super::loops::check(l, ls, s.simulation.duration, &s.network)?;
    }
    endpoints_first(l, &s.network)?;
    expand_network(&s.network, &layout)
        .check(l, &layout.names, s.simulation.duration)
        .map_err(|mut e| {
            // A name of the classic layout (or of the other [loops] layout) in a traffic or
            // loss entry: say what the loop nodes are called here.
            if s.loops.is_some() && e.message.contains("unknown node") {
                let k = layout.plant_names.len();
                let ctrl = match layout.controllers.as_slice() {
                    [(only, _)] if only == "controller" => "controller".to_string(),
                    _ => format!("controller.1 ... controller.{k}"),
                };
                e.message.push_str(&format!(
                    " (with [loops] the loop nodes are plant.1 ... plant.{k} and {ctrl}; \
                     docs/multi-loop.md)"
                ));
            }
            e
        })?;
    super::nodes::check(l, &s.nodes)?;
    check_limits(l, &s, &layout)?;
    Ok(Prepared {
        s,
        chain,
        lambda,
        k_c,
    })
}

/// The keys of a PBASC loop's parameters in a scenario, for error locations.
pub(crate) struct ArmKeys<'a> {
    /// q(0), q̇(0).
    pub q0: &'a str,
    /// q̇(0).
    pub qd0: &'a str,
    /// Λ.
    pub lambda: &'a str,
    /// The wave impedance.
    pub b: &'a str,
    /// K_c.
    pub k_c: &'a str,
    /// r_c(t).
    pub bias: &'a str,
    /// The energy tolerances.
    pub energy: &'a str,
}

/// A PBASC loop's parameters as written.
pub(crate) struct ArmParams<'a> {
    /// q(0).
    pub q0: &'a Option<Vec<f64>>,
    /// q̇(0).
    pub qd0: &'a Option<Vec<f64>>,
    /// Λ.
    pub lambda: &'a MatrixSpec,
    /// b.
    pub b: f64,
    /// K_c.
    pub k_c: &'a MatrixSpec,
    /// r_c(t).
    pub bias: &'a BiasSchedule,
    /// The energy tolerances.
    pub energy: &'a EnergyTolerance,
}

/// The semantic checks of a PBASC loop's parameters for a robot of `n` joints (A3, (18),
/// (27)), located at `keys`; returns the diagonals of Λ and K_c.
pub(crate) fn check_arm(
    src: &crate::scenario::Source<'_>,
    n: usize,
    keys: &ArmKeys<'_>,
    p: ArmParams<'_>,
) -> Result<(DVector<f64>, DVector<f64>), ScenarioError> {
    for (key, v) in [(keys.q0, p.q0), (keys.qd0, p.qd0)] {
        if let Some(v) = v {
            require(
                src,
                v.len() == n,
                key,
                format!("expected {n} values, got {}", v.len()),
            )?;
            require(
                src,
                v.iter().all(|x| x.is_finite()),
                key,
                "values must be finite",
            )?;
        }
    }
    let lambda = p
        .lambda
        .diagonal(n)
        .map_err(|m| src.error_key(keys.lambda, m.to_string()))?;
    require(
        src,
        lambda.iter().all(|x| *x > 0.0 && x.is_finite()),
        keys.lambda,
        "Λ must be positive definite (positive diagonal entries), by A3",
    )?;
    require(
        src,
        p.b > 0.0 && p.b.is_finite(),
        keys.b,
        "the wave impedance b must be > 0",
    )?;
    let k_c = p
        .k_c
        .diagonal(n)
        .map_err(|m| src.error_key(keys.k_c, m.to_string()))?;
    require(
        src,
        k_c.iter().all(|x| *x > 0.0 && x.is_finite()),
        keys.k_c,
        "K_c must be a positive diagonal matrix (27)",
    )?;
    for (k, en) in p.bias.entries.iter().enumerate() {
        require(
            src,
            en.joint < n,
            &format!("{}.{k}.joint", keys.bias),
            format!(
                "joint {} out of range (0-based, the robot has {n} joints)",
                en.joint
            ),
        )?;
        require(
            src,
            en.value.is_finite(),
            &format!("{}.{k}.value", keys.bias),
            "must be finite",
        )?;
        require(
            src,
            en.until.is_none_or(|u| u > en.from),
            &format!("{}.{k}.until", keys.bias),
            format!("must be later than from = {}", en.from),
        )?;
    }
    p.bias
        .validate(n)
        .map_err(|e| src.error_key(keys.bias, e.to_string()))?;
    require(
        src,
        p.energy.rel >= 0.0 && p.energy.abs >= 0.0,
        keys.energy,
        "tolerances must be >= 0",
    )?;
    Ok((lambda, k_c))
}

/// The limits of a PBASC run (`docs/limits.md`), before any work: the log grid of the K loops;
/// every sampling section's durations and Γ_d search; the sampling instants of every loop (at
/// most one per T_min or FSP period of its plant's clock) and the rows of their `samples.csv`;
/// the releases of the background tasks on every node; the timer events of all of them.
fn check_limits(l: &Loaded, s: &PbascScenario, layout: &Layout) -> Result<(), ScenarioError> {
    let src = l.source();
    let big = l.allow_large;
    let d = s.simulation.duration;
    let k = layout.loops.len();
    super::common::limits_log_grid(l, &s.simulation, k as u64)?;
    super::sampling::check_limits(&src, "sampling", &s.sampling, big)?;
    let overrides = s
        .loops
        .as_ref()
        .map_or(&[][..], |ls| ls.sampling.as_slice());
    for (i, sec) in overrides.iter().enumerate() {
        super::sampling::check_limits(&src, &format!("loops.sampling.{i}"), sec, big)?;
    }
    let all_traced = s
        .loops
        .as_ref()
        .is_some_and(|ls| ls.traces == TraceSelection::All);
    let drift = s.nodes.plant.as_ref().map_or(0, |p| p.clock.drift_ppb);
    // Sampling instants by the key of the interval that bounds them.
    let mut by_key: std::collections::BTreeMap<String, u128> = Default::default();
    let mut samples: Vec<(String, u128)> = Vec::with_capacity(k);
    for i in 0..k {
        let (key, sec) = if overrides.is_empty() {
            ("sampling".to_string(), &s.sampling)
        } else {
            let j = i % overrides.len();
            (format!("loops.sampling.{j}"), &overrides[j])
        };
        let (key, t) = super::sampling::min_interval(&key, sec);
        let n = crate::scenario::limits::ticks(d, t, drift);
        if i == 0 || all_traced {
            crate::scenario::limits::check_rows(
                &src,
                big,
                &key,
                &format!("samples{}.csv", loop_file_suffix(i)),
                n,
                &format!("at most one sample per {t} in {d}, plus the one at 0"),
            )?;
        }
        *by_key.entry(key.clone()).or_default() += n;
        samples.push((key, n));
    }
    check_schedule_rows(l, s, layout, &samples, all_traced)?;
    let mut budget = crate::scenario::limits::TimerBudget::default();
    for (key, n) in by_key {
        budget.add(key, n, "sampling instants");
    }
    super::nodes::add_timers(
        &s.nodes,
        d,
        layout.plant_names.len(),
        layout.controllers.len(),
        &mut budget,
    );
    budget.check(&src, big)
}

/// Rows of each `schedule_<node>.csv` (soft, [`crate::scenario::limits::MAX_ROWS_PER_FILE`]):
/// at least three (release, start, finish) per job, one job per sample of each loop the node
/// serves (`samples`: the loop's sampling instants and the key bounding them) and one per
/// release of its background tasks. The error is at the key contributing most.
fn check_schedule_rows(
    l: &Loaded,
    s: &PbascScenario,
    layout: &Layout,
    samples: &[(String, u128)],
    all_traced: bool,
) -> Result<(), ScenarioError> {
    const ROWS_PER_JOB: u128 = 3;
    let traced = |i: usize| i == 0 || all_traced;
    let d = s.simulation.duration;
    let mut files: Vec<(String, Vec<(String, u128)>)> = Vec::new();
    if s.nodes.plant.is_some() {
        let bg = super::nodes::background_releases(&s.nodes, "plant", d);
        for (i, name) in layout
            .plant_names
            .iter()
            .enumerate()
            .filter(|(i, _)| traced(*i))
        {
            let mut jobs = bg.clone();
            jobs.push(samples[i].clone());
            files.push((name.clone(), jobs));
        }
    }
    if s.nodes.controller.is_some() {
        let bg = super::nodes::background_releases(&s.nodes, "controller", d);
        for (name, served) in &layout.controllers {
            if !served.iter().any(|&i| traced(i)) {
                continue;
            }
            let mut jobs = bg.clone();
            jobs.extend(served.iter().map(|&i| samples[i].clone()));
            files.push((name.clone(), jobs));
        }
    }
    for (node, jobs) in files {
        let total: u128 = jobs.iter().map(|j| j.1).sum();
        let Some((key, _)) = jobs.iter().max_by_key(|j| j.1) else {
            continue;
        };
        crate::scenario::limits::check_rows(
            &l.source(),
            l.allow_large,
            key,
            &format!("schedule_{node}.csv"),
            ROWS_PER_JOB * total,
            &format!("at least {ROWS_PER_JOB} rows for each of about {total} jobs"),
        )?;
    }
    Ok(())
}

/// A trajectory rejected by its own checks (`try_from`) is reported by toml at the whole
/// `[[trajectory]]` array: find the element (and, from the message, the field) it is about.
fn locate_trajectory_error(l: &Loaded, e: ScenarioError) -> ScenarioError {
    use serde::Deserialize;
    let whole = e.key.as_deref().is_some_and(|k| {
        k == "trajectory"
            || k.strip_prefix("trajectory.")
                .is_some_and(|i| i.parse::<usize>().is_ok())
    });
    if !whole {
        return e;
    }
    let Ok(doc) = toml::from_str::<toml::Table>(&l.text) else {
        return e;
    };
    let Some(toml::Value::Array(items)) = doc.get("trajectory") else {
        return e;
    };
    for (j, item) in items.iter().enumerate() {
        if let Err(bad) = Trajectory::deserialize(item.clone()) {
            let msg = bad.message().to_string();
            let field = item.as_table().and_then(|t| {
                t.keys()
                    .filter(|k| k.as_str() != "kind")
                    .find(|k| {
                        msg.split(|c: char| !c.is_alphanumeric() && c != '_')
                            .any(|w| w == k.as_str())
                    })
                    .cloned()
            });
            let key = match field {
                Some(f) => format!("trajectory.{j}.{f}"),
                None => format!("trajectory.{j}"),
            };
            return l.source().error_key(&key, msg);
        }
    }
    e
}

/// The per-loop part of `summary.json` (the top level of a single-loop run; one element of
/// `per_loop` with `[loops]`).
pub(crate) fn loop_json(
    w: &LoopState,
    joint_names: &[String],
) -> serde_json::Map<String, serde_json::Value> {
    let n = w.err_yda.len();
    let energy = w.energy.report();
    let rx = w.receiver.counters();
    let c = w.counters;
    let joints: Vec<serde_json::Value> = (0..n)
        .map(|j| {
            serde_json::json!({
                "joint": j + 1,
                "name": joint_names.get(j).cloned().unwrap_or_default(),
                "tracking_error_vs_yda_rad": w.err_yda[j].json(),
                "tracking_error_vs_yd_rad": w.err_yd[j].json(),
            })
        })
        .collect();
    let ode = w.plant.stats();
    let v = serde_json::json!({
        "joints": joints,
        "samples_sent": c.samples_sent,
        "samples_received": c.samples_received,
        "samples_lost": c.samples_lost,
        "samples_dropped_stale": c.samples_dropped_stale,
        "replies_sent": c.replies_sent,
        "replies_received": c.replies_received,
        "replies_lost": c.replies_lost,
        "replies_applied": rx.applied,
        "replies_dropped_stale": rx.dropped_stale,
        "replies_superseded": rx.superseded,
        "null_packets": rx.null_packets,
        "held_over": rx.held_over,
        "mean_sampling_interval_s": mean_interval(w),
        "energy": {
            "horizon_s": energy.horizon.as_secs_f64(),
            "intervals": energy.intervals,
            "vps_23": { "lhs": energy.lhs_23, "rhs": energy.rhs_23, "holds": energy.holds_23, "pending_sample": energy.pending_sample_23 },
            "vph_24": { "lhs": energy.lhs_24, "rhs": energy.rhs_24, "holds": energy.holds_24 },
            "sample_hold_22": { "lhs": energy.lhs_22, "rhs": energy.rhs_22, "holds": energy.holds_22 },
            "plant_port_energy": energy.plant_port_energy,
            "controller_port_energy": energy.controller_port_energy,
            "controller_power_sum": energy.controller_power_sum,
            "channel_in": energy.channel_in,
            "channel_out": energy.channel_out,
            "channel_passive": energy.channel_passive,
            "all_hold": energy.holds_22 && energy.holds_23 && energy.holds_24,
            "tolerance": { "rel": energy.tolerance.rel, "abs": energy.tolerance.abs },
        },
        "ode": { "steps": ode.steps, "rejected_steps": ode.rejected, "rhs_evals": ode.rhs_evals, "jacobians": ode.jacobians },
    });
    match v {
        serde_json::Value::Object(m) => m,
        _ => serde_json::Map::new(),
    }
}

/// Mean spacing of the sampling instants actually used inside the run (the first interval
/// chosen if there was one sample).
fn mean_interval(w: &LoopState) -> f64 {
    match (w.samples.first(), w.samples.last()) {
        (Some(first), Some(last)) if w.samples.len() > 1 => {
            (last.t - first.t).as_secs_f64() / (w.samples.len() - 1) as f64
        }
        (Some(first), _) => first.interval.as_secs_f64(),
        _ => 0.0,
    }
}

fn energy_holds(w: &LoopState) -> bool {
    let e = w.energy.report();
    e.holds_22 && e.holds_23 && e.holds_24
}

/// Mean |y - y_da| of joint `j` over the log grid.
fn mean_err(w: &LoopState, j: usize) -> f64 {
    w.err_yda[j].mean()
}

/// `samples.csv` of one loop. Under `kind = "control"` (`in_loop`: the loop's name) each row
/// starts with the loop's name and the instant's column is `t_sampled_s`, as that kind names
/// it.
pub(crate) fn samples_csv(w: &LoopState, in_loop: Option<&str>) -> Vec<u8> {
    let (lead, t) = match in_loop {
        Some(_) => ("loop,", "t_sampled_s"),
        None => ("", "t_s"),
    };
    let mut sm = format!("{lead}seq,{t},interval_s,e_norm_rad,s_norm_rad_per_s,up_norm,vcd_norm\n");
    for r in &w.samples {
        if let Some(name) = in_loop {
            sm.push_str(name);
            sm.push(',');
        }
        sm.push_str(&format!(
            "{},{},{},{},{},{},{}\n",
            r.seq,
            fmt_time_s(r.t),
            fmt_f64(r.interval.as_secs_f64()),
            fmt_f64(r.e_norm),
            fmt_f64(r.s_norm),
            fmt_f64(r.up_norm),
            fmt_f64(r.vcd_norm)
        ));
    }
    sm.into_bytes()
}

/// `loops.csv`: one row per loop (`docs/outputs.md`).
fn loops_csv(w: &PbascWorld, layout: &Layout, policies: &[serde_json::Value]) -> Vec<u8> {
    let n = w.loops.first().map_or(0, |l| l.err_yda.len());
    let mut out = String::from("loop,plant,controller,policy");
    for j in 1..=n {
        out.push_str(&format!(
            ",err_yda_mean_j{j}_rad,err_yda_rms_j{j}_rad,err_yda_max_j{j}_rad"
        ));
    }
    out.push_str(
        ",samples_sent,samples_received,samples_lost,replies_sent,replies_received,\
         replies_lost,null_packets,mean_sampling_interval_s,energy_all_hold\n",
    );
    for (i, lp) in w.loops.iter().enumerate() {
        let a = layout.loops[i];
        out.push_str(&format!(
            "{},{},{},{}",
            i + 1,
            layout.names[a.plant as usize],
            layout.names[a.controller as usize],
            policies
                .get(i)
                .and_then(|p| p["policy"].as_str())
                .unwrap_or("")
        ));
        for e in &lp.err_yda {
            out.push_str(&format!(
                ",{},{},{}",
                fmt_f64(e.mean()),
                fmt_f64(e.rms()),
                fmt_f64(e.max_abs)
            ));
        }
        let c = lp.counters;
        out.push_str(&format!(
            ",{},{},{},{},{},{},{},{},{}\n",
            c.samples_sent,
            c.samples_received,
            c.samples_lost,
            c.replies_sent,
            c.replies_received,
            c.replies_lost,
            lp.receiver.counters().null_packets,
            fmt_f64(mean_interval(lp)),
            energy_holds(lp)
        ));
    }
    out.into_bytes()
}

/// One PBASC loop's parts as [`simulate`] runs them (every loop of a run has the same).
pub(crate) struct ArmSetup<'a> {
    /// The robot H_p.
    pub chain: &'a Chain,
    /// Λ diagonal (H_lc, (32)).
    pub lambda: &'a DVector<f64>,
    /// K_c diagonal (27).
    pub k_c: &'a DVector<f64>,
    /// The wave impedance b (18), (20).
    pub b: f64,
    /// y_d per joint.
    pub trajectory: &'a [Trajectory],
    /// q(0) (default y_d(0)) and q̇(0) (default 0).
    pub q0: Option<&'a [f64]>,
    /// q̇(0).
    pub qd0: Option<&'a [f64]>,
    /// r_c(t) (27).
    pub bias: &'a BiasSchedule,
    /// A5/A6 options.
    pub packets: HoldConfig,
    /// Tolerance of the energy checks.
    pub energy: EnergyTolerance,
    /// Duration, integrator, log grid.
    pub simulation: &'a Simulation,
    /// The sampling section of each loop, by loop index.
    pub sampling: Vec<&'a SamplingSection>,
    /// Loop k (0-based) takes its first sample at k × `stagger`.
    pub stagger: SimDuration,
    /// Node names, addresses and controller nodes.
    pub layout: &'a Layout,
    /// Node CPUs.
    pub nodes: &'a NodesSection,
}

/// A finished PBASC simulation: the world closed at the end instant.
pub(crate) struct Simulated {
    /// Loops, network, CPUs.
    pub world: PbascWorld,
    /// The kernel's counters.
    pub stats: crate::kernel::RunStats,
    /// The sampling policy of each loop as `summary.json` shows it.
    pub policies: Vec<serde_json::Value>,
}

/// Builds the loops of `setup` on `net` and runs them to the end. Loop `i` records its trace
/// when `traced(i)` and files are written; `columns` renames the trace's columns (same
/// count, same order) for a kind that names them its own way.
pub(crate) fn simulate(
    l: &Loaded,
    setup: &ArmSetup<'_>,
    net: Box<dyn crate::net::Network>,
    streams: &StreamFactory,
    opts: &RunOptions,
    traced: &dyn Fn(usize) -> bool,
    columns: Option<Vec<String>>,
) -> Result<Simulated, RunError> {
    let sim = |e: super::SimulationError| RunError::Simulation(e);
    let layout = setup.layout;
    let n = setup.chain.dof();
    let simulation = setup.simulation;
    let end = SimTime::ZERO + simulation.duration;
    let traj = JointTrajectories(setup.trajectory.to_vec());
    let y0 = traj.sample(0.0);
    let q0 = setup.q0.map_or(y0.pos.clone(), DVector::from_column_slice);
    let qd0 = setup
        .qd0
        .map_or(DVector::zeros(n), DVector::from_column_slice);
    let scat = Scattering::new(setup.b).map_err(|e| RunError::Simulation(e.into()))?;
    let mut x0 = DVector::zeros(3 * n + 3);
    x0.rows_mut(0, n).copy_from(&q0);
    x0.rows_mut(n, n).copy_from(&qd0);
    let rows = simulation.duration.as_nanos() / simulation.log_period.as_nanos().max(1) + 1;
    let mut loops = Vec::with_capacity(layout.loops.len());
    for (i, plant_name) in layout.plant_names.iter().enumerate() {
        let sys = ArmLoop::new(
            setup.chain.clone(),
            traj.clone(),
            setup.lambda.clone(),
            scat,
        );
        let plant = Segmented::new(
            sys,
            x0.clone(),
            simulation.integrator.clone(),
            Some(simulation.log_period),
        );
        let reference = Reference {
            traj: traj.clone(),
            bias: setup.bias.clone(),
            lambda: setup.lambda.clone(),
        };
        let mut lp = LoopState::new(
            plant,
            reference,
            PlantReceiver::new(n, setup.packets),
            EnergyMonitor::new(n, setup.energy),
        );
        if let Some(c) = &columns {
            lp.trace = crate::output::Trace::new(c.clone());
        }
        lp.warmup_s = l.analysis.warmup.as_secs_f64();
        // The error statistics come from the log grid either way; its text only if written.
        let record = super::common::trace_on(l, opts) && traced(i);
        lp.trace.set_recording(record);
        if record {
            super::common::stream_trace(l, &mut lp.trace, opts, &trace_file_name(i))?;
            lp.trace.reserve_rows(usize::try_from(rows).unwrap_or(0));
        }
        lp.plant_cpu = super::nodes::build_plant(setup.nodes, plant_name, streams).map_err(sim)?;
        loops.push(lp);
    }
    // Component ids: 0 network driver, 1..=K the plant nodes, then the controller nodes.
    let k_loops = layout.loops.len();
    let mut endpoints = vec![None; layout.names.len()];
    for (i, a) in layout.loops.iter().enumerate() {
        endpoints[a.plant as usize] = Some(ComponentId((1 + i) as u32));
    }
    for (c, (_, served)) in layout.controllers.iter().enumerate() {
        let node = layout.loops[served[0]].controller;
        endpoints[node as usize] = Some(ComponentId((1 + k_loops + c) as u32));
    }
    let host = NetHost::new(net, ComponentId(0), endpoints);
    let mut world = PbascWorld::new(loops, host, layout.controllers.len());
    for (c, (name, _)) in layout.controllers.iter().enumerate() {
        world.controller_cpus[c] =
            super::nodes::build_controller(setup.nodes, name, streams).map_err(sim)?;
    }
    let order = opts.shuffle_ties.map_or(TieOrder::Fifo, TieOrder::Shuffled);
    let mut k: Kernel<Msg, PbascWorld> = Kernel::new(world, order);
    k.add(Box::new(NetDriver));
    let mut policies = Vec::with_capacity(k_loops);
    let mut plant_ids = Vec::with_capacity(k_loops);
    for (i, a) in layout.loops.iter().enumerate() {
        let (pol, info) =
            super::sampling::policy(setup.sampling[i], n, setup.lambda).map_err(sim)?;
        policies.push(info);
        plant_ids.push(k.add(Box::new(PlantNode::new(
            *a,
            layout.plant_names[i].clone(),
            pol,
            end,
        ))));
    }
    for (c, (name, served)) in layout.controllers.iter().enumerate() {
        let mut ctrls = Vec::with_capacity(served.len());
        for &i in served {
            let ctrl = NetworkedController::new(setup.b, setup.k_c.clone(), setup.lambda.clone())
                .map_err(|e| sim(e.into()))?;
            ctrls.push((layout.loops[i], ctrl));
        }
        k.add(Box::new(ControllerNode::new(
            name.clone(),
            c,
            ctrls,
            setup.bias.clone(),
        )));
    }
    for (i, id) in plant_ids.iter().enumerate() {
        let first = SimDuration::from_nanos(setup.stagger.as_nanos() * i as u64);
        k.schedule_at(SimTime::ZERO + first, *id, Msg::Timer(TIMER_SAMPLE))
            .map_err(|e| sim(e.into()))?;
    }
    super::common::drive_with(&mut k, end, opts)?;
    let stats = k.stats();
    let mut world = k.into_world();
    world
        .finish(end)
        .map_err(|e| RunError::Simulation(super::SimulationError::Plant(e)))?;
    Ok(Simulated {
        world,
        stats,
        policies,
    })
}

/// Runs once.
pub fn run(l: &Loaded, p: &Prepared, opts: &RunOptions) -> Result<Outcome, RunError> {
    let s = &p.s;
    let n = p.chain.dof();
    let seed = opts.seed.unwrap_or(s.simulation.seed);
    let streams = StreamFactory::new(seed, opts.run_index);
    let layout = Layout::of(s.loops.as_ref());
    let net = expand_network(&s.network, &layout).build(l, &layout.names, &streams)?;
    let all_traced = s
        .loops
        .as_ref()
        .is_some_and(|ls| ls.traces == TraceSelection::All);
    let traced = |i: usize| i == 0 || all_traced;
    let stagger = s
        .loops
        .as_ref()
        .map_or(SimDuration::ZERO, |ls| ls.start_stagger);
    let end = SimTime::ZERO + s.simulation.duration;
    let sim = |e: super::SimulationError| RunError::Simulation(e);
    let setup = ArmSetup {
        chain: &p.chain,
        lambda: &p.lambda,
        k_c: &p.k_c,
        b: s.wave.b,
        trajectory: &s.trajectory,
        q0: s.plant.q0.as_deref(),
        qd0: s.plant.qd0.as_deref(),
        bias: &s.controller.bias,
        packets: s.packets,
        energy: s.energy,
        simulation: &s.simulation,
        sampling: (0..layout.loops.len())
            .map(|i| {
                s.loops
                    .as_ref()
                    .map_or(&s.sampling, |ls| ls.sampling_of(i, &s.sampling))
            })
            .collect(),
        stagger,
        layout: &layout,
        nodes: &s.nodes,
    };
    let (_, policy_info) = super::sampling::policy(&s.sampling, n, &p.lambda).map_err(sim)?;
    let Simulated {
        world: mut w,
        stats: kstats,
        policies: loop_policy_info,
    } = simulate(l, &setup, net, &streams, opts, &traced, None)?;
    let names = p.chain.joint_names();
    let focus = if n >= 2 { 1 } else { 0 };
    let network = crate::output::network::summary_json(w.host.net.statistics(end).as_ref());
    let mut summary = serde_json::json!({
        "kind": "pbasc",
        "seed": seed,
        "duration_s": s.simulation.duration.as_secs_f64(),
        "sampling": policy_info,
        "kernel": { "events": kstats.events, "same_time_ties": kstats.same_time_ties },
        "network": network,
    });
    let all_hold = w.loops.iter().all(energy_holds);
    let headline = match &s.loops {
        None => {
            let lp = &w.loops[0];
            if let serde_json::Value::Object(m) = &mut summary {
                m.extend(loop_json(lp, names));
            }
            format!(
                "pbasc ({}): joint {} mean |y - y_da| = {:.4} rad, {} samples sent, energy checks {}",
                summary["sampling"]["policy"].as_str().unwrap_or("?"),
                focus + 1,
                mean_err(lp, focus),
                lp.counters.samples_sent,
                if all_hold { "hold" } else { "FAILED" }
            )
        }
        Some(ls) => {
            let errs: Vec<f64> = w.loops.iter().map(|lp| mean_err(lp, focus)).collect();
            let (worst, worst_err) =
                errs.iter()
                    .copied()
                    .enumerate()
                    .fold(
                        (0, f64::NEG_INFINITY),
                        |b, (i, e)| if e > b.1 { (i, e) } else { b },
                    );
            let mean_over = errs.iter().sum::<f64>() / errs.len() as f64;
            let best = errs.iter().copied().fold(f64::INFINITY, f64::min);
            let sum = |f: fn(&LoopState) -> u64| w.loops.iter().map(f).sum::<u64>();
            let per_loop: Vec<serde_json::Value> = w
                .loops
                .iter()
                .enumerate()
                .map(|(i, lp)| {
                    let a = layout.loops[i];
                    let mut m = loop_json(lp, names);
                    m.insert("loop".into(), (i + 1).into());
                    m.insert(
                        "plant".into(),
                        layout.names[a.plant as usize].clone().into(),
                    );
                    m.insert(
                        "controller".into(),
                        layout.names[a.controller as usize].clone().into(),
                    );
                    m.insert("sampling".into(), loop_policy_info[i].clone());
                    m.insert("plant_node_id".into(), a.plant.into());
                    m.insert("controller_node_id".into(), a.controller.into());
                    serde_json::Value::Object(m)
                })
                .collect();
            let holding = w.loops.iter().filter(|lp| energy_holds(lp)).count();
            summary["loops"] = serde_json::json!({
                "count": ls.count,
                "controller": ls.controller,
                "start_stagger_s": ls.start_stagger.as_secs_f64(),
                "focus_joint": focus + 1,
                "tracking_error_vs_yda_rad": {
                    "mean_over_loops": mean_over,
                    "best_loop_mean": best,
                    "worst_loop_mean": worst_err,
                    "worst_loop": worst + 1,
                },
                "samples_sent": sum(|l| l.counters.samples_sent),
                "samples_received": sum(|l| l.counters.samples_received),
                "samples_lost": sum(|l| l.counters.samples_lost),
                "replies_sent": sum(|l| l.counters.replies_sent),
                "replies_received": sum(|l| l.counters.replies_received),
                "replies_lost": sum(|l| l.counters.replies_lost),
                "null_packets": sum(|l| l.receiver.counters().null_packets),
                "mean_sampling_interval_s":
                    w.loops.iter().map(mean_interval).sum::<f64>() / w.loops.len() as f64,
                "energy_holding_loops": holding,
            });
            summary["per_loop"] = serde_json::Value::Array(per_loop);
            summary["energy"] = serde_json::json!({ "all_hold": all_hold });
            let busy = summary["network"]["total"]["channel_busy_fraction"].as_f64();
            format!(
                "pbasc x {} loops ({}): joint {} mean |y - y_da| = {:.4} rad over loops (worst loop {}: {:.4}), {} samples sent{}, energy checks {}",
                ls.count,
                {
                    // The policies in order of first use: "gamma_d", or "fsp / gamma_d".
                    let mut names: Vec<&str> = Vec::new();
                    for p in loop_policy_info.iter().filter_map(|p| p["policy"].as_str()) {
                        if !names.contains(&p) {
                            names.push(p);
                        }
                    }
                    names.join(" / ")
                },
                focus + 1,
                mean_over,
                worst + 1,
                worst_err,
                summary["loops"]["samples_sent"],
                busy.map_or(String::new(), |b| format!(
                    ", channel busy {:.1} %",
                    100.0 * b
                )),
                if all_hold { "hold" } else { "FAILED" }
            )
        }
    };
    // The node CPUs; nothing is added for a run without `[nodes]` tables.
    let cpus: Vec<&crate::component::cpu::NodeCpu> = w
        .loops
        .iter()
        .map(|lp| &lp.plant_cpu)
        .chain(w.controller_cpus.iter())
        .flatten()
        .collect();
    if !cpus.is_empty() {
        let nodes: serde_json::Map<String, serde_json::Value> = cpus
            .iter()
            .map(|c| (c.name().to_string(), c.summary_json()))
            .collect();
        summary["nodes"] = serde_json::Value::Object(nodes);
    }
    let mut out = RunFiles::default();
    if opts.outputs {
        for (i, lp) in w.loops.iter_mut().enumerate() {
            if !traced(i) {
                continue;
            }
            out.push_trace(trace_file_name(i), &mut lp.trace)?;
            if l.outputs.samples {
                out.push(
                    format!("samples{}.csv", loop_file_suffix(i)),
                    samples_csv(lp, None),
                );
            }
        }
        if s.loops.is_some() {
            out.push("loops.csv", loops_csv(&w, &layout, &loop_policy_info));
        }
        super::common::network_files(l, w.host.net.logs(), opts.stream_dir.as_deref(), &mut out)?;
        let plant_cpus = w
            .loops
            .iter()
            .enumerate()
            .filter(|(i, _)| traced(*i))
            .filter_map(|(_, lp)| lp.plant_cpu.as_ref());
        let ctrl_cpus = w
            .controller_cpus
            .iter()
            .zip(&layout.controllers)
            .filter(|(_, (_, served))| served.iter().any(|&i| traced(i)))
            .filter_map(|(c, _)| c.as_ref());
        for c in plant_cpus.chain(ctrl_cpus) {
            out.push(
                format!("schedule_{}.csv", c.name()),
                c.schedule_csv().into_bytes(),
            );
        }
    }
    Ok(Outcome {
        summary,
        headline,
        seed,
        files: out,
    })
}

/// `""` for loop 1, `_loop<k>` for loop k > 1 (`trace_loop3.csv`, `samples_loop3.csv`).
fn loop_file_suffix(i: usize) -> String {
    if i == 0 {
        String::new()
    } else {
        format!("_loop{}", i + 1)
    }
}

/// `trace.csv` of loop 1, `trace_loop<k>.csv` of loop k.
fn trace_file_name(i: usize) -> String {
    format!("trace{}.csv", loop_file_suffix(i))
}

/// On 802.11b, the entries `plant` and `controller` (the loop endpoints, or with `[loops]` their
/// templates) must be the first two of `[[network.nodes]]`, in that order: node ids are the
/// positions in that list (`packets.csv` `src`, `dst`; `summary.json` `network.nodes[]`), and
/// the endpoints are nodes 0 and 1. Another order is an error at the misplaced entry, not
/// reordered silently: reordering would make the ids disagree with the list the user wrote.
fn endpoints_first(l: &Loaded, network: &NetworkSection) -> Result<(), ScenarioError> {
    let NetworkSection::Wifi80211b(c) = network else {
        return Ok(());
    };
    for (want, name) in ["plant", "controller"].into_iter().enumerate() {
        if let Some(at) = c.nodes.iter().position(|n| n.name == name)
            && at != want
        {
            return Err(l.source().error_key(
                &format!("network.nodes.{at}.name"),
                format!(
                    "`{name}` must be entry {} of [[network.nodes]] (the loop endpoints come \
                     first, `plant` then `controller`: node ids follow the list)",
                    want + 1
                ),
            ));
        }
    }
    Ok(())
}
