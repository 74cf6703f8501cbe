//! A loop of `urdf` plant, `gamma_d` or `periodic` sampler and `pbasc` controller: checked
//! here, assembled by [`super::simulate`] on the loop engine.

use nalgebra::DMatrix;

use super::pbasc_loops::{ArmSetup, Cpus, Simulated};
use crate::component::control_loop::LoopCounters;
use crate::component::control_loop::pbasc::{LoopAddress, LoopState};
use crate::control::packet::{HoldConfig, MissingReply};
use crate::control::trajectory::Trajectory;
use crate::experiment::common::{Outcome, RunError, RunFiles, RunOptions};
use crate::experiment::loops::Layout;
use crate::rng::StreamFactory;
use crate::scenario::{Loaded, ScenarioError, require};
use crate::time::{SimDuration, SimTime};

use super::check::{PbascLoop, Prepared, matrix, part};
use super::spec::{
    ControllerSpec, CostSpec, HoldSpec, LoopEntry, OnMissingSpec, PlantSpec, SamplerSpec,
};
use super::summary::{ControlSummary, CostFigures, KernelFigures, LoopFigures, OutputFigures};

/// A loop's references, cost weights and hold, as resolved.
type LoopRest = (Vec<Trajectory>, CostSpec, HoldSpec);

/// Checks a loop of urdf plant, `gamma_d` or `periodic` sampler and `pbasc` controller (any
/// other combination with one of these parts is an error at the part that does not fit);
/// returns its parts and the loop's references, cost and hold.
pub(super) fn prepare_pbasc(
    l: &Loaded,
    base: &str,
    e: &LoopEntry,
    plant: &PlantSpec,
    sampler: &SamplerSpec,
    controller: &ControllerSpec,
) -> Result<(PbascLoop, LoopRest), ScenarioError> {
    let src = l.source();
    let (pk, sk, ck) = (
        format!("{base}.plant"),
        format!("{base}.sampler"),
        format!("{base}.controller"),
    );
    let ControllerSpec::Pbasc {
        k_c,
        lambda_per_s,
        b,
        bias,
        reply_timing,
        energy,
    } = controller
    else {
        return Err(src.error_key(
            &format!("{ck}.kind"),
            "the gamma_d sampler runs with the pbasc controller (Γ_d acts on the wave channel's \
             sliding variable, (11)-(16)); sample a loop with another controller `periodic`, \
             `event_triggered` or `send_on_delta` (docs/control-loops.md)",
        ));
    };
    let PlantSpec::Urdf {
        urdf,
        q0,
        qd0,
        gravity_m_per_s2,
    } = plant
    else {
        return Err(src.error_key(
            &ck,
            "the pbasc controller needs a plant that Γ_d and the wave channel can act on: a \
             `urdf` plant (torque input, y = q); this plant is `lti`",
        ));
    };
    let Some(section) = sampler.pbasc_section() else {
        return Err(src.error_key(
            &format!("{sk}.kind"),
            "the pbasc controller samples with `gamma_d` (Γ_d, (11)-(16)) or `periodic` (the \
             paper's FSP)",
        ));
    };
    if sampler.noise().is_some() {
        return Err(src.error_key(
            &format!("{sk}.noise"),
            "measurement noise is not available on a pbasc loop yet",
        ));
    }
    let chain = super::check::load_urdf_plant(l, &pk, urdf, *gravity_m_per_s2)?;
    let n = chain.dof();
    require(
        &src,
        e.reference.is_empty() || e.reference.len() == n,
        &format!("{base}.reference"),
        format!(
            "{} references given; the robot has {n} joints (one [[loops.reference]] per joint, in \
             order, or none for 0)",
            e.reference.len()
        ),
    )?;
    let mut reference = Vec::with_capacity(n);
    for (j, t) in e.reference.iter().enumerate() {
        let key = format!("{base}.reference.{j}");
        let tr = part::<Trajectory>(l, &key, t)?;
        tr.validate()
            .map_err(|m| src.error_key(&key, m.to_string()))?;
        reference.push(tr);
    }
    if reference.is_empty() {
        reference = vec![Trajectory::Constant { value: 0.0 }; n];
    }
    let keys = [
        format!("{pk}.q0"),
        format!("{pk}.qd0"),
        format!("{ck}.lambda_per_s"),
        format!("{ck}.b"),
        format!("{ck}.k_c"),
        format!("{ck}.bias"),
        format!("{ck}.energy"),
    ];
    let (lambda, k_c) = crate::experiment::pbasc::check_arm(
        &src,
        n,
        &crate::experiment::pbasc::ArmKeys {
            q0: &keys[0],
            qd0: &keys[1],
            lambda: &keys[2],
            b: &keys[3],
            k_c: &keys[4],
            bias: &keys[5],
            energy: &keys[6],
        },
        crate::experiment::pbasc::ArmParams {
            q0,
            qd0,
            lambda: lambda_per_s,
            b: *b,
            k_c,
            bias,
            energy,
        },
    )?;
    crate::experiment::sampling::check(&src, &sk, &section, n, &lambda)?;
    crate::experiment::sampling::check_limits(&src, &sk, &section, l.allow_large)?;
    // The cost: only Q_y (e = r − y) on a PBASC loop for now.
    let ok = format!("{base}.cost");
    let cost: CostSpec = match &e.cost {
        Some(t) => part(l, &ok, t)?,
        None => CostSpec::default(),
    };
    for (key, given) in [("q_x", cost.q_x.is_some()), ("r", cost.r.is_some())] {
        require(
            &src,
            !given,
            &format!("{ok}.{key}"),
            "not available on a PBASC loop yet: its cost weighs the tracking error only (q_y; a urdf plant under another law takes q_x and r)",
        )?;
    }
    let q_y = match &cost.q_y {
        Some(rows) => {
            let m =
                matrix(rows).map_err(|msg| src.error_key(&format!("{ok}.q_y"), msg.to_string()))?;
            require(
                &src,
                m.nrows() == n && m.ncols() == n,
                &format!("{ok}.q_y"),
                format!(
                    "is {}x{}; expected {n}x{n} (one row per joint)",
                    m.nrows(),
                    m.ncols()
                ),
            )?;
            crate::lti::check_psd("q_y", &m)
                .map_err(|e| src.error_key(&format!("{ok}.q_y"), e.to_string()))?;
            m
        }
        None => DMatrix::zeros(n, n),
    };
    // The hold: PBASC's VPH (24); `on_missing` is A6 (default "zero": a null packet).
    let hk = format!("{base}.hold");
    let given = e.hold.as_ref();
    let hold_kind = match given.and_then(|t| t.get("kind")) {
        Some(v) => v.as_str().unwrap_or_default().to_string(),
        None => "vph".to_string(),
    };
    require(
        &src,
        hold_kind == "vph",
        &format!("{hk}.kind"),
        format!(
            "`{hold_kind}`: a pbasc loop holds with `vph`, the passive hold of (24) (its default)"
        ),
    )?;
    let on_missing = match given {
        Some(t) if t.contains_key("on_missing") => {
            let mut t = t.clone();
            t.remove("kind");
            part::<HoldSpec>(l, &hk, &t)?.on_missing
        }
        _ => OnMissingSpec::Zero,
    };
    let packets = HoldConfig {
        reply_timing: *reply_timing,
        missing_reply: match on_missing {
            OnMissingSpec::Zero => MissingReply::Zero,
            OnMissingSpec::Hold => MissingReply::HoldLast,
        },
    };
    let hold = HoldSpec {
        kind: hold_kind,
        on_missing,
    };
    Ok((
        PbascLoop {
            chain,
            lambda,
            k_c,
            section,
            packets,
            q_y,
        },
        (reference, cost, hold),
    ))
}

/// Trace columns of a PBASC loop named `name` with `n` joints: PBASC's trace
/// (`docs/pbasc.md`) with y_d as the reference r: per joint `y`, `r`, `y_da`, `e` (y − r),
/// `s`, then `t_i`, `T_i`.
pub(super) fn pbasc_columns(name: &str, n: usize) -> Vec<String> {
    let mut c = Vec::with_capacity(5 * n + 2);
    for j in 1..=n {
        for v in ["y", "r", "y_da", "e", "s"] {
            c.push(format!("{name}.{v}{j}"));
        }
    }
    c.push(format!("{name}.t_i"));
    c.push(format!("{name}.T_i"));
    c
}

/// Runs the scenario's PBASC loop ([`super::simulate`]): the same loop as `kind = "pbasc"` with the same
/// nodes and network gives the same run.
pub(super) fn run_pbasc(
    l: &Loaded,
    p: &Prepared,
    pb: &PbascLoop,
    opts: &RunOptions,
) -> Result<Outcome, RunError> {
    let s = &p.s;
    let lp = &s.loops[0];
    let (
        PlantSpec::Urdf { q0, qd0, .. },
        ControllerSpec::Pbasc {
            b, bias, energy, ..
        },
    ) = (&lp.plant, &lp.controller)
    else {
        return Err(RunError::Simulation(
            crate::experiment::SimulationError::PbascLoop,
        ));
    };
    let seed = opts.seed.unwrap_or(s.simulation.seed);
    let streams = StreamFactory::new(seed, opts.run_index);
    let net = s.network.build(l, &p.nodes, &streams)?;
    let node_id = |nm: &str| p.nodes.iter().position(|n| n == nm).unwrap_or(0) as u32;
    let layout = Layout {
        names: p.nodes.clone(),
        loops: vec![LoopAddress {
            index: 0,
            plant: node_id(&lp.plant_node),
            controller: node_id(&lp.controller_node),
            samples_flow: 0,
            replies_flow: 1,
        }],
        controllers: vec![(lp.controller_node.clone(), vec![0])],
        plant_names: vec![lp.plant_node.clone()],
    };
    let n = pb.chain.dof();
    // The node CPUs as this kind configures them (`<loop>.sampler`, `<loop>.controller`):
    // with one loop, task 0 of each is its loop task and handler 0 its `net_rx`, as the PBASC
    // nodes expect.
    let loop_nodes = super::check::loop_nodes(&s.loops);
    let cpus: std::collections::BTreeMap<String, crate::node::NodeKernelConfig> = s
        .nodes
        .iter()
        .map(|(nm, sec)| (nm.clone(), sec.kernel_config(nm, &loop_nodes).0))
        .collect();
    let setup = ArmSetup {
        chain: &pb.chain,
        lambda: &pb.lambda,
        k_c: &pb.k_c,
        b: *b,
        trajectory: &lp.reference,
        q0: q0.as_deref(),
        qd0: qd0.as_deref(),
        bias,
        packets: pb.packets,
        energy: *energy,
        simulation: &s.simulation,
        sampling: vec![&pb.section],
        stagger: SimDuration::ZERO,
        layout: &layout,
        nodes: Cpus::Configs(&cpus),
    };
    let Simulated {
        world: mut w,
        stats,
        policies,
    } = super::pbasc_loops::simulate(
        l,
        &setup,
        net,
        &streams,
        opts,
        &|_| true,
        Some(pbasc_columns(&lp.name, n)),
    )?;
    let end = SimTime::ZERO + s.simulation.duration;
    let t_s = s.simulation.duration.as_secs_f64();
    let st: &LoopState = &w.pbasc.loops[0];
    let rx = st.receiver.counters();
    let c = st.counters;
    // J = ∫ eᵀ Q_y e dt = Σ_jk Q_y[j, k] ∫ e_j e_k dt, on the log grid.
    let cost: f64 = (0..n)
        .flat_map(|j| (0..n).map(move |k| (j, k)))
        .map(|(j, k)| pb.q_y[(j, k)] * st.grid_eet[j * n + k])
        .sum();
    let outputs = (0..n)
        .map(|j| OutputFigures {
            output: j + 1,
            iae: st.grid_iae[j],
            ise: st.grid_eet[j * n + j],
        })
        .collect();
    let detail = crate::experiment::pbasc::SampledLoopFigures {
        figures: crate::experiment::pbasc::loop_figures(st, pb.chain.joint_names()),
        sampling: policies[0].clone(),
    };
    // The PBASC loop's counters under the control kind's names: a check is a sample sent,
    // a control a reply.
    let counters = LoopCounters {
        checks: c.samples_sent,
        samples_sent: c.samples_sent,
        samples_received: c.samples_received,
        samples_lost: c.samples_lost,
        controls_sent: c.replies_sent,
        controls_received: c.replies_received,
        controls_applied: rx.applied,
        controls_stale: rx.dropped_stale,
        controls_lost: c.replies_lost,
        zeroed: rx.null_packets,
    };
    let figures = LoopFigures {
        name: lp.name.clone(),
        counters,
        cost: CostFigures {
            integral: cost,
            mean: cost / (s.simulation.duration - s.analysis.warmup).as_secs_f64(),
        },
        outputs,
        matrix_exponentials: None,
        fmu: None,
        pbasc: Some(detail),
    };
    let summary = ControlSummary {
        kind: "control",
        seed,
        duration_s: t_s,
        warmup_s: None,
        loops: vec![figures],
        kernel: KernelFigures::from(stats),
        network: crate::output::network::summary_json(w.host.net.statistics(end).as_ref()),
        nodes: crate::experiment::pbasc::node_cpus(&w, &layout)
            .map(|c| (c.name().to_string(), c.statistics()))
            .collect(),
    };
    let summary = serde_json::to_value(summary).unwrap_or_default();
    let (worst, worst_err) = (0..n)
        .map(|j| (j, st.err_yda[j].mean()))
        .fold((0, f64::NEG_INFINITY), |b, x| if x.1 > b.1 { x } else { b });
    let e = st.energy.report();
    let headline = format!(
        "control: {} (pbasc, {}): joint {} mean |y - y_da| = {:.4} rad, {} samples sent, energy checks {}",
        lp.name,
        policies.first().map_or("?", |p| p.name()),
        worst + 1,
        worst_err,
        c.samples_sent,
        if e.holds_22 && e.holds_23 && e.holds_24 {
            "hold"
        } else {
            "FAILED"
        }
    );
    let mut out = RunFiles::default();
    if opts.outputs {
        let name = lp.name.clone();
        let st = &mut w.pbasc.loops[0];
        out.push_trace("trace.csv".to_string(), &mut st.trace)?;
        if l.outputs.samples {
            out.push(
                "samples.csv",
                crate::experiment::pbasc::samples_csv(st, Some(&name)),
            );
        }
        crate::experiment::common::network_files(
            l,
            w.host.net.logs(),
            opts.stream_dir.as_deref(),
            &mut out,
        )?;
        for c in crate::experiment::pbasc::node_cpus(&w, &layout) {
            out.push_schedule(c);
        }
    }
    Ok(Outcome {
        summary,
        headline,
        seed,
        files: out,
    })
}
