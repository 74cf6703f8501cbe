//! Running a prepared `kind = "control"` scenario of LTI and FMU loops on the generic loop
//! component ([`crate::component::control_loop`]), and its summary and files.

use nalgebra::DMatrix;

use crate::component::control_loop::{
    CPU_TAG, ControlWorld, CpuNode, Disturbance, Law, Logger, LoopAddr, LoopRt, MeasurementNoise,
    Node, OnMissing, RobotPlant, RobotWeights, WARMUP_TAG, check_tag, node_component,
};
use crate::component::cpu::NodeCpu;
use crate::component::{Msg, NetDriver, NetHost};
use crate::control::sampling_rule::Trigger;
use crate::experiment::common::{Outcome, RunError, RunFiles, RunOptions};
use crate::kernel::{ComponentId, Kernel, TieOrder};
use crate::lti::{LtiPlant, QuadraticCost};
use crate::node::NodeKernel;
use crate::output::{Trace, fmt_f64, fmt_time_s};
use crate::rng::StreamFactory;
use crate::scenario::Loaded;
use crate::time::SimTime;

use super::check::{Prepared, loop_nodes, matrix};
use super::law::{build_law, check_controllers, external_law};
use super::pbasc::run_pbasc;
use super::spec::{DisturbanceSpec, OnMissingSpec, PlantSpec, SamplerSpec};
use super::summary::{ControlSummary, CostFigures, KernelFigures, LoopFigures, OutputFigures};

/// Runs once.
pub fn run(l: &Loaded, p: &Prepared, opts: &RunOptions) -> Result<Outcome, RunError> {
    check_controllers(&p.s, opts)?;
    if let Some(pb) = &p.pbasc {
        return run_pbasc(l, p, pb, opts);
    }
    let s = &p.s;
    let seed = opts.seed.unwrap_or(s.simulation.seed);
    let streams = StreamFactory::new(seed, opts.run_index);
    let net = s.network.build(l, &p.nodes, &streams)?;
    let node_id = |nm: &str| p.nodes.iter().position(|n| n == nm).unwrap_or(0) as u32;
    let mut loops = Vec::with_capacity(s.loops.len());
    let mut columns = Vec::new();
    let mut memos: std::collections::HashMap<Vec<u64>, std::sync::Arc<crate::lti::StepMemo>> =
        Default::default();
    for (i, (lp, (sys, x0, cost))) in s.loops.iter().zip(&p.plants).enumerate() {
        let q = sys.outputs();
        let mut forms = vec![cost.clone()];
        forms.extend((0..q).map(|j| QuadraticCost::output_error(sys, j)));
        let mut plant = LtiPlant::new(sys.clone(), x0.clone(), &forms)
            .map_err(|e| RunError::Simulation(e.into()))?;
        // Loops of the same plant and forms compute each interval's matrices once.
        let key = crate::lti::StepMemo::key(sys, &forms);
        plant.share(memos.entry(key).or_default().clone());
        let law = match build_law(
            l,
            &format!("loops.{i}.controller"),
            &lp.controller,
            sys.states(),
            sys.inputs(),
            q,
        )? {
            Some(law) => Law::Builtin(law),
            None => external_law(l, i, &lp.name, opts)?,
        };
        let trigger =
            Trigger::new(lp.sampler.rule()).map_err(|e| RunError::Simulation(e.into()))?;
        columns.extend(LoopRt::trace_columns(
            &lp.name,
            sys.states(),
            q,
            sys.inputs(),
        ));
        let addr = LoopAddr {
            plant: node_id(&lp.plant_node),
            controller: node_id(&lp.controller_node),
            samples: (2 * i) as u32,
            controls: (2 * i + 1) as u32,
            sample_bytes: 8 * q as u32 + 8,
            control_bytes: 8 * sys.inputs() as u32 + 8,
        };
        let on_missing = match lp.hold.on_missing {
            OnMissingSpec::Hold => OnMissing::Hold,
            OnMissingSpec::Zero => OnMissing::Zero,
        };
        let mut rt = LoopRt::new(
            lp.name.clone(),
            addr,
            plant,
            lp.reference.clone(),
            trigger,
            lp.sampler.period(),
            law,
            !matches!(lp.sampler, SamplerSpec::Periodic { .. }),
            on_missing,
            forms.len(),
        );
        // At most one sample per check: room for the run's checks up front, so the record of
        // a short run is not copied as it grows (capped at 4 096 records, 192 KiB, so that a
        // loop that rarely sends reserves little; a longer record grows as before).
        let checks = s.simulation.duration.as_nanos() / lp.sampler.period().as_nanos().max(1) + 1;
        rt.samples.reserve(checks.min(1 << 12) as usize);
        if let PlantSpec::Fmu(f) = &lp.plant {
            let weights = crate::fmu::Weights {
                q_x: cost.q_x.clone(),
                q_y: cost.q_y.clone(),
                r: cost.r.clone(),
            };
            let key = format!("loops.{i}.plant");
            rt = rt.with_fmu(crate::fmu::FmuPlant::new(l, &key, f, &lp.name, weights)?);
        }
        if let Some(Some(rb)) = p.robots.get(i) {
            let weights = RobotWeights {
                q_x: cost.q_x.clone(),
                q_y: cost.q_y.clone(),
                r: cost.r.clone(),
            };
            rt = rt.with_robot(RobotPlant::new(
                rb.chain.clone(),
                &rb.q0,
                &rb.qd0,
                weights,
                s.simulation.integrator.clone(),
            ));
        }
        if let PlantSpec::Lti {
            disturbance: Some(DisturbanceSpec::PiecewiseConstantGaussian { period, covariance }),
            ..
        } = &lp.plant
        {
            let cov = matrix(covariance).map_err(|e| RunError::Simulation(e.into()))?;
            rt = rt.with_disturbance(Disturbance::new(
                *period,
                psd_sqrt(&cov),
                streams.stream(&format!("loop.{}.disturbance", lp.name)),
            ));
        }
        if let Some(nz) = lp.sampler.noise() {
            rt = rt.with_noise(MeasurementNoise {
                std: nz.std.clone(),
                stream: streams.stream(&format!("loop.{}.measurement", lp.name)),
            });
        }
        loops.push(rt);
    }
    let mut trace = Trace::new(columns);
    trace.set_recording(crate::experiment::common::trace_on(l, opts));
    crate::experiment::common::stream_trace(l, &mut trace, opts, "trace.csv")?;
    let n_endpoints = p.nodes.len();
    // Nodes after the endpoints (a disturbance station) have no component: the driver finds
    // no entry for them and their outcomes are only counted by the model.
    let endpoints: Vec<Option<ComponentId>> = (0..n_endpoints as u32)
        .map(|i| Some(node_component(i)))
        .collect();
    let host = NetHost::new(net, ComponentId(0), endpoints);
    let mut cpus: Vec<Option<CpuNode>> = Vec::with_capacity(p.nodes.len());
    let loop_nodes = loop_nodes(&s.loops);
    for nm in &p.nodes {
        cpus.push(match s.nodes.get(nm) {
            Some(sec) => {
                let (cfg, roles) = sec.kernel_config(nm, &loop_nodes);
                let kernel = NodeKernel::new(&cfg, &streams).map_err(|e| {
                    RunError::Simulation(crate::experiment::SimulationError::Node {
                        node: nm.clone(),
                        source: e,
                    })
                })?;
                Some(CpuNode::new(NodeCpu::new(kernel), roles))
            }
            None => None,
        });
    }
    let world = ControlWorld::new(host, loops, trace, cpus);
    let end = SimTime::ZERO + s.simulation.duration;
    let (mut k, logger) = components(world, &p.nodes, s.simulation.log_period, end, opts);
    let sim = |e: crate::kernel::ScheduleError| RunError::Simulation(e.into());
    k.schedule_at(SimTime::ZERO, logger, Msg::Timer(0))
        .map_err(sim)?;
    if !s.analysis.warmup.is_zero() {
        k.schedule_at(
            SimTime::ZERO + s.analysis.warmup,
            logger,
            Msg::Timer(WARMUP_TAG),
        )
        .map_err(sim)?;
    }
    for (i, lp) in s.loops.iter().enumerate() {
        k.schedule_at(
            SimTime::ZERO,
            node_component(node_id(&lp.plant_node)),
            Msg::Timer(check_tag(i)),
        )
        .map_err(sim)?;
    }
    // Each CPU polls once at t = 0 (its periodic background releases arm its timer).
    for (i, nm) in p.nodes.iter().enumerate() {
        if s.nodes.contains_key(nm) {
            k.schedule_at(SimTime::ZERO, node_component(i as u32), Msg::Timer(CPU_TAG))
                .map_err(sim)?;
        }
    }
    crate::experiment::common::drive_with(&mut k, end, opts)?;
    let stats = k.stats();
    let mut w = k.into_world();
    w.advance_all(end);
    if let Some((loop_name, failure)) = w.loops.iter().find_map(|lp| lp.fmu_failure()) {
        return Err(RunError::Simulation(
            crate::experiment::SimulationError::FmuFailed { loop_name, failure },
        ));
    }
    if let Some((loop_name, source)) = w.loops.iter().find_map(|lp| lp.robot_failure()) {
        return Err(RunError::Simulation(
            crate::experiment::SimulationError::RobotFailed { loop_name, source },
        ));
    }
    if let Some((i, time)) = w.not_finite {
        return Err(RunError::Simulation(
            crate::experiment::SimulationError::LtiNotFinite {
                loop_name: w.loops[i].name.clone(),
                time,
            },
        ));
    }
    let t_s = s.simulation.duration.as_secs_f64();
    // The window of the costs: [warmup, T].
    let window_s = (s.simulation.duration - s.analysis.warmup).as_secs_f64();
    let loops: Vec<LoopFigures> = w
        .loops
        .iter()
        .enumerate()
        .map(|(i, lp)| {
            let c = lp.counters;
            let (j0, iae0) = match &w.at_warmup {
                Some(v) => (v[i].0.clone(), v[i].1.clone()),
                None => (vec![0.0; lp.integrals.len()], vec![0.0; lp.iae.len()]),
            };
            let integral = lp.integrals[0] - j0[0];
            LoopFigures {
                name: lp.name.clone(),
                counters: c,
                cost: CostFigures {
                    integral,
                    mean: integral / window_s,
                },
                outputs: (0..lp.iae.len())
                    .map(|j| OutputFigures {
                        output: j + 1,
                        iae: lp.iae[j] - iae0[j],
                        ise: lp.integrals[1 + j] - j0[1 + j],
                    })
                    .collect(),
                matrix_exponentials: Some(lp.plant.exponentials()),
                fmu: lp.fmu().map(crate::fmu::FmuFigures::of),
                pbasc: None,
            }
        })
        .collect();
    let summary = ControlSummary {
        kind: "control",
        seed,
        duration_s: t_s,
        warmup_s: (!s.analysis.warmup.is_zero()).then(|| s.analysis.warmup.as_secs_f64()),
        loops,
        kernel: KernelFigures::from(stats),
        network: crate::output::network::summary_json(w.host.net.statistics(end).as_ref()),
        nodes: w
            .cpus
            .iter()
            .flatten()
            .map(|c| (c.cpu.name().to_string(), c.cpu.statistics()))
            .collect(),
    };
    let summary = serde_json::to_value(summary).unwrap_or_default();
    let headline = {
        let parts: Vec<String> = w
            .loops
            .iter()
            .enumerate()
            .map(|(i, lp)| {
                format!(
                    "{}: J = {} ({} samples, {} controls applied)",
                    lp.name,
                    fmt_f64(lp.integrals[0] - w.at_warmup.as_ref().map_or(0.0, |v| v[i].0[0])),
                    lp.counters.samples_sent,
                    lp.counters.controls_applied
                )
            })
            .collect();
        let shown = parts.iter().take(3).cloned().collect::<Vec<_>>().join("; ");
        let more = parts.len().saturating_sub(3);
        if more > 0 {
            format!("control: {shown}; and {more} more loops (summary.json)")
        } else {
            format!("control: {shown}")
        }
    };
    let mut out = RunFiles::default();
    if opts.outputs {
        out.push_trace("trace.csv".to_string(), &mut w.trace)?;
        if l.outputs.samples {
            out.push("samples.csv", samples_csv(&w));
        }
        for c in w.cpus.iter().flatten() {
            out.push_schedule(&c.cpu);
        }
        crate::experiment::common::network_files(
            l,
            w.host.net.logs(),
            opts.stream_dir.as_deref(),
            &mut out,
        )?;
    }
    Ok(Outcome {
        summary,
        headline,
        seed,
        files: out,
    })
}

/// The kernel of a control run with its components, in component-id order: 0 the network
/// driver, 1 the logger (returned), then one [`Node`] per node name (node id order). Nothing
/// is scheduled yet.
pub(super) fn components(
    world: ControlWorld,
    names: &[String],
    log_period: crate::time::SimDuration,
    end: SimTime,
    opts: &RunOptions,
) -> (Kernel<Msg, ControlWorld>, ComponentId) {
    let order = opts.shuffle_ties.map_or(TieOrder::Fifo, TieOrder::Shuffled);
    let mut k: Kernel<Msg, ControlWorld> = Kernel::new(world, order);
    k.add(Box::new(NetDriver));
    let logger = k.add(Box::new(Logger {
        period: log_period,
        end,
        k: 0,
    }));
    for (i, name) in names.iter().enumerate() {
        let id = k.add(Box::new(Node {
            name: name.clone(),
            id: i as u32,
            end,
        }));
        debug_assert_eq!(id, node_component(i as u32));
    }
    (k, logger)
}

/// S with S Sᵀ = C for a symmetric positive semidefinite C: the Cholesky factor (lower
/// triangular, positive diagonal: unique) when C is positive definite, else V diag(√max(λ, 0))
/// from the symmetric eigendecomposition C = V diag(λ) Vᵀ (a singular C has no Cholesky
/// factor).
pub(super) fn psd_sqrt(c: &DMatrix<f64>) -> DMatrix<f64> {
    if let Some(ch) = c.clone().cholesky() {
        return ch.l();
    }
    let e = c.clone().symmetric_eigen();
    let mut v = e.eigenvectors;
    for (j, l) in e.eigenvalues.iter().enumerate() {
        let s = l.max(0.0).sqrt();
        v.column_mut(j).scale_mut(s);
    }
    v
}

/// `samples.csv`: one row per sample sent, every loop.
pub(super) fn samples_csv(w: &ControlWorld) -> Vec<u8> {
    let mut s = String::from("loop,seq,t_sampled_s,t_received_s,t_applied_s\n");
    let opt = |t: Option<SimTime>| t.map(fmt_time_s).unwrap_or_default();
    for lp in &w.loops {
        for r in &lp.samples {
            s.push_str(&format!(
                "{},{},{},{},{}\n",
                lp.name,
                r.seq,
                fmt_time_s(r.sampled),
                opt(r.received),
                opt(r.applied)
            ));
        }
    }
    s.into_bytes()
}
