//! `kind = "pbasc"`: the paper's architecture (Fig. 2) around a URDF robot, with Γ_d or FSP
//! sampling, over any network model (see [`crate::component::pbasc`] and `docs/pbasc.md`).

use std::path::PathBuf;

use nalgebra::DVector;

use super::network_section::NetworkSection;
use super::nodes::NodesSection;
use super::{RunError, RunOptions, RunResult, finish_files, to_toml};
use crate::component::pbasc::{
    ArmLoop, CONTROLLER_NODE, ControllerNode, PLANT_NODE, PbascWorld, PlantNode, Reference,
    TIMER_SAMPLE,
};
use crate::component::{Msg, NetDriver, NetHost};
use crate::control::controller::{BiasSchedule, NetworkedController};
use crate::control::energy::{EnergyMonitor, EnergyTolerance};
use crate::control::packet::{HoldConfig, PlantReceiver, SeqFilter};
use crate::control::scattering::Scattering;
use crate::control::trajectory::{JointTrajectories, Trajectory};
use crate::control::trigger::{
    Comparison, Fsp, GammaD, GammaDParams, RhoSpec, SamplingPolicy, decay_rate,
};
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

/// `[sampling]`: `policy = "gamma_d"` or `"fsp"`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(tag = "policy", rename_all = "snake_case", deny_unknown_fields)]
#[schemars(rename = "PbascSamplingSection")]
pub enum SamplingSection {
    /// The self-triggered policy Γ_d (11)-(16).
    GammaD {
        /// T_min (15).
        t_min: SimDuration,
        /// T_max (16).
        t_max: SimDuration,
        /// Δ (14).
        delta: SimDuration,
        /// P of the storage function V(e) = eᵀPe (11): positive definite.
        p: MatrixSpec,
        /// ρ of (12)-(13): `{ fraction_of_rho0 = 0.5 }` (default) or `{ absolute_per_s = 5.0 }`.
        #[serde(default)]
        rho: RhoSpec,
        /// How h_d <= 0 is decided: `{ kind = "dead_band", abs, rel }` (default) or
        /// `{ kind = "literal" }`.
        #[serde(default)]
        comparison: Comparison,
    },
    /// A fixed sampling period (the paper's baseline uses T_min = 10 ms).
    Fsp {
        /// The period.
        period: SimDuration,
    },
}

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

/// Node names of this kind on link models, in node-id order.
pub fn node_names() -> Vec<String> {
    vec!["plant".into(), "controller".into()]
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
    let chain = super::load_robot(l, &s.plant.urdf, s.plant.gravity_m_per_s2)?;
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
            .map_err(|m| src.error_key(&format!("trajectory.{j}"), m))?;
    }
    for (key, v) in [("plant.q0", &s.plant.q0), ("plant.qd0", &s.plant.qd0)] {
        if let Some(v) = v {
            require(
                &src,
                v.len() == n,
                key,
                format!("expected {n} values, got {}", v.len()),
            )?;
            require(
                &src,
                v.iter().all(|x| x.is_finite()),
                key,
                "values must be finite",
            )?;
        }
    }
    let lambda = s
        .local_controller
        .lambda_per_s
        .diagonal(n)
        .map_err(|m| src.error_key("local_controller.lambda_per_s", m))?;
    require(
        &src,
        lambda.iter().all(|x| *x > 0.0 && x.is_finite()),
        "local_controller.lambda_per_s",
        "Λ must be positive definite (positive diagonal entries), by A3",
    )?;
    require(
        &src,
        s.wave.b > 0.0 && s.wave.b.is_finite(),
        "wave.b",
        "the wave impedance b must be > 0",
    )?;
    let k_c = s
        .controller
        .k_c
        .diagonal(n)
        .map_err(|m| src.error_key("controller.k_c", m))?;
    require(
        &src,
        k_c.iter().all(|x| *x > 0.0 && x.is_finite()),
        "controller.k_c",
        "K_c must be a positive diagonal matrix (27)",
    )?;
    for (k, en) in s.controller.bias.entries.iter().enumerate() {
        require(
            &src,
            en.joint < n,
            &format!("controller.bias.{k}.joint"),
            format!(
                "joint {} out of range (0-based, the robot has {n} joints)",
                en.joint
            ),
        )?;
        require(
            &src,
            en.value.is_finite(),
            &format!("controller.bias.{k}.value"),
            "must be finite",
        )?;
        require(
            &src,
            en.until.is_none_or(|u| u > en.from),
            &format!("controller.bias.{k}.until"),
            format!("must be later than from = {}", en.from),
        )?;
    }
    s.controller
        .bias
        .validate(n)
        .map_err(|e| src.error_key("controller.bias", e.to_string()))?;
    require(
        &src,
        s.energy.rel >= 0.0 && s.energy.abs >= 0.0,
        "energy",
        "tolerances must be >= 0",
    )?;
    match &s.sampling {
        SamplingSection::GammaD {
            t_min,
            t_max,
            delta,
            p,
            rho,
            ..
        } => {
            require(
                &src,
                !delta.is_zero(),
                "sampling.delta",
                "Δ must be a positive duration",
            )?;
            require(
                &src,
                !t_min.is_zero(),
                "sampling.t_min",
                "T_min must be a positive duration",
            )?;
            require(
                &src,
                t_min <= t_max,
                "sampling.t_min",
                format!("T_min = {t_min} must not exceed T_max = {t_max}"),
            )?;
            require(
                &src,
                delta <= t_min,
                "sampling.delta",
                format!("Δ = {delta} must not exceed T_min = {t_min}"),
            )?;
            require(
                &src,
                t_min.as_nanos() % delta.as_nanos() == 0
                    && t_max.as_nanos() % delta.as_nanos() == 0,
                "sampling.delta",
                "T_min and T_max must be whole multiples of Δ (every T_i lies on the Δ grid)",
            )?;
            let pm = p.to_matrix(n).map_err(|m| src.error_key("sampling.p", m))?;
            require(
                &src,
                p.is_positive_definite(n),
                "sampling.p",
                "P must be symmetric positive definite (11)",
            )?;
            let rho_0 =
                decay_rate(&pm, &lambda).map_err(|e| src.error_key("sampling.p", e.to_string()))?;
            match rho {
                RhoSpec::AbsolutePerS(r) => require(
                    &src,
                    *r > 0.0 && *r < rho_0,
                    "sampling.rho",
                    format!("ρ = {r} 1/s must satisfy 0 < ρ < ρ_0 = {rho_0} 1/s (13)"),
                )?,
                RhoSpec::FractionOfRho0(f) => require(
                    &src,
                    *f > 0.0 && *f < 1.0,
                    "sampling.rho",
                    format!("fraction_of_rho0 = {f} must be in (0, 1), so that 0 < ρ < ρ_0 (13)"),
                )?,
            }
        }
        SamplingSection::Fsp { period } => require(
            &src,
            !period.is_zero(),
            "sampling.period",
            "must be a positive duration",
        )?,
    }
    s.network.check(l, &node_names())?;
    super::nodes::check(l, &s.nodes)?;
    Ok(Prepared {
        s,
        chain,
        lambda,
        k_c,
    })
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

fn policy(p: &Prepared) -> Result<(Box<dyn SamplingPolicy>, serde_json::Value), String> {
    let n = p.chain.dof();
    match &p.s.sampling {
        SamplingSection::GammaD {
            t_min,
            t_max,
            delta,
            p: pm,
            rho,
            comparison,
        } => {
            let g = GammaD::new(
                pm.to_matrix(n)?,
                p.lambda.clone(),
                GammaDParams {
                    t_min: *t_min,
                    t_max: *t_max,
                    delta: *delta,
                    rho: *rho,
                    comparison: *comparison,
                },
            )
            .map_err(|e| e.to_string())?;
            let info = serde_json::json!({
                "policy": "gamma_d",
                "rho_0_per_s": g.rho_0(),
                "rho_per_s": g.rho(),
                "t_min_s": t_min.as_secs_f64(),
                "t_max_s": t_max.as_secs_f64(),
                "delta_s": delta.as_secs_f64(),
            });
            Ok((Box::new(g), info))
        }
        SamplingSection::Fsp { period } => Ok((
            Box::new(Fsp::new(*period).map_err(|e| e.to_string())?),
            serde_json::json!({ "policy": "fsp", "period_s": period.as_secs_f64() }),
        )),
    }
}

/// Runs once.
pub fn run(l: &Loaded, opts: &RunOptions) -> Result<RunResult, RunError> {
    let p = prepare(l)?;
    let s = &p.s;
    let n = p.chain.dof();
    let seed = opts.seed.unwrap_or(s.simulation.seed);
    let streams = StreamFactory::new(seed, opts.run_index);
    let net = s.network.build(l, &node_names(), &streams)?;
    let traj = JointTrajectories(s.trajectory.clone());
    let y0 = traj.sample(0.0);
    let q0 = s.plant.q0.clone().map_or(y0.pos.clone(), DVector::from_vec);
    let qd0 = s
        .plant
        .qd0
        .clone()
        .map_or(DVector::zeros(n), DVector::from_vec);
    let scat = Scattering::new(s.wave.b).map_err(|e| RunError::Simulation(e.to_string()))?;
    let sys = ArmLoop::new(p.chain.clone(), traj.clone(), p.lambda.clone(), scat);
    let mut x0 = DVector::zeros(3 * n + 3);
    x0.rows_mut(0, n).copy_from(&q0);
    x0.rows_mut(n, n).copy_from(&qd0);
    let plant = Segmented::new(
        sys,
        x0,
        s.simulation.integrator.clone(),
        Some(s.simulation.log_period),
    );
    let reference = Reference {
        traj,
        bias: s.controller.bias.clone(),
        lambda: p.lambda.clone(),
    };
    // Component ids: 0 network driver, 1 plant node, 2 controller node.
    let mut endpoints = vec![None; 2];
    endpoints[PLANT_NODE as usize] = Some(ComponentId(1));
    endpoints[CONTROLLER_NODE as usize] = Some(ComponentId(2));
    let host = NetHost::new(net, ComponentId(0), endpoints);
    let mut world = PbascWorld::new(
        plant,
        reference,
        host,
        PlantReceiver::new(n, s.packets),
        EnergyMonitor::new(n, s.energy),
    );
    // The error statistics come from the log grid either way; its text only if it is written.
    world.trace.set_recording(opts.outputs);
    let rows = s.simulation.duration.as_nanos() / s.simulation.log_period.as_nanos().max(1) + 1;
    world.trace.reserve_rows(usize::try_from(rows).unwrap_or(0));
    let order = opts.shuffle_ties.map_or(TieOrder::Fifo, TieOrder::Shuffled);
    let mut k: Kernel<Msg, PbascWorld> = Kernel::new(world, order);
    k.add(Box::new(NetDriver));
    let (pol, policy_info) = policy(&p).map_err(RunError::Simulation)?;
    let plant_id = k.add(Box::new(PlantNode::new(
        pol,
        SimTime::ZERO + s.simulation.duration,
    )));
    let ctrl = NetworkedController::new(s.wave.b, p.k_c.clone(), p.lambda.clone())
        .map_err(|e| RunError::Simulation(e.to_string()))?;
    k.add(Box::new(ControllerNode::new(
        ctrl,
        s.controller.bias.clone(),
        SeqFilter::new(),
    )));
    let (plant_cpu, ctrl_cpu) =
        super::nodes::build(&s.nodes, &streams).map_err(RunError::Simulation)?;
    k.world_mut().plant_cpu = plant_cpu;
    k.world_mut().controller_cpu = ctrl_cpu;
    k.schedule_at(SimTime::ZERO, plant_id, Msg::Timer(TIMER_SAMPLE))
        .map_err(|e| RunError::Simulation(e.to_string()))?;
    let end = SimTime::ZERO + s.simulation.duration;
    super::drive(&mut k, end, opts.progress)?;
    let kstats = k.stats();
    let mut w = k.into_world();
    w.finish(end)
        .map_err(|e| RunError::Simulation(format!("plant: {e}")))?;

    let energy = w.energy.report();
    let rx = w.receiver.counters();
    let c = w.counters;
    let names = p.chain.joint_names();
    let joints: Vec<serde_json::Value> = (0..n)
        .map(|j| {
            serde_json::json!({
                "joint": j + 1,
                "name": names.get(j).cloned().unwrap_or_default(),
                "tracking_error_vs_yda_rad": w.err_yda[j].json(),
                "tracking_error_vs_yd_rad": w.err_yd[j].json(),
            })
        })
        .collect();
    let intervals: Vec<f64> = w.samples.iter().map(|r| r.interval.as_secs_f64()).collect();
    let mean_interval = if w.samples.len() > 1 {
        // Mean spacing of the sampling instants actually used inside the run.
        let first = w.samples.first().map(|r| r.t).unwrap_or_default();
        let last = w.samples.last().map(|r| r.t).unwrap_or_default();
        (last - first).as_secs_f64() / (w.samples.len() - 1) as f64
    } else {
        intervals.first().copied().unwrap_or(0.0)
    };
    let ode = w.plant.stats();
    let summary = serde_json::json!({
        "kind": "pbasc",
        "seed": seed,
        "duration_s": s.simulation.duration.as_secs_f64(),
        "sampling": policy_info,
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
        "mean_sampling_interval_s": mean_interval,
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
        "kernel": { "events": kstats.events, "same_time_ties": kstats.same_time_ties },
        "ode": { "steps": ode.steps, "rejected_steps": ode.rejected, "rhs_evals": ode.rhs_evals },
        "network": w.host.net.summary(end),
    });
    // The node CPUs, in node order; nothing is added for a run without `[nodes]` tables.
    let cpus: Vec<&crate::component::cpu::NodeCpu> = [&w.plant_cpu, &w.controller_cpu]
        .into_iter()
        .flatten()
        .collect();
    let mut summary = summary;
    if !cpus.is_empty() {
        let nodes: serde_json::Map<String, serde_json::Value> = cpus
            .iter()
            .map(|c| (c.name().to_string(), c.summary_json()))
            .collect();
        summary["nodes"] = serde_json::Value::Object(nodes);
    }
    let focus = if n >= 2 { 1 } else { 0 };
    let headline = format!(
        "pbasc ({}): joint {} mean |y - y_da| = {:.4} rad, {} samples sent, energy checks {}",
        summary["sampling"]["policy"].as_str().unwrap_or("?"),
        focus + 1,
        w.err_yda[focus].sum_abs / w.err_yda[focus].count.max(1) as f64,
        c.samples_sent,
        if summary["energy"]["all_hold"].as_bool() == Some(true) {
            "hold"
        } else {
            "FAILED"
        }
    );
    let resolved = to_toml(l, s)?;
    let mut files = Vec::new();
    if opts.outputs {
        files.push((
            "trace.csv".to_string(),
            std::mem::take(&mut w.trace).into_bytes(),
        ));
        let mut sm =
            String::from("seq,t_s,interval_s,e_norm_rad,s_norm_rad_per_s,up_norm,vcd_norm\n");
        for r in &w.samples {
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
        files.push(("samples.csv".to_string(), sm.into_bytes()));
        files.extend(super::network_files(w.host.net.as_ref())?);
        for c in &cpus {
            files.push((
                format!("schedule_{}.csv", c.name()),
                c.schedule_csv().into_bytes(),
            ));
        }
    }
    let files = finish_files(l, &resolved, seed, &summary, files);
    Ok(RunResult {
        summary,
        files,
        headline,
    })
}
