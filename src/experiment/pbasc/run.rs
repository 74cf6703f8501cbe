//! One run of a `kind = "pbasc"` scenario: assembly, simulation and its report.

use super::summary::{
    AllHold, LoopsFigures, LoopsPart, OverLoops, PbascSummary, PerLoopFigures, SampledLoopFigures,
};
use super::*;
use crate::experiment::common::KernelFigures;
use crate::experiment::sampling::PolicyFigures;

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
    let sim = |e: crate::experiment::SimulationError| RunError::Simulation(e);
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
        nodes: Cpus::Pbasc(&s.nodes),
    };
    let (_, policy_info) =
        crate::experiment::sampling::policy(&s.sampling, n, &p.lambda).map_err(sim)?;
    let Simulated {
        world: mut w,
        stats: kstats,
        policies: loop_policy_info,
    } = simulate(l, &setup, net, &streams, opts, &traced, None)?;
    let names = p.chain.joint_names();
    let focus = if n >= 2 { 1 } else { 0 };
    let network = crate::output::network::summary_json(w.host.net.statistics(end).as_ref());
    let all_hold = w.pbasc.loops.iter().all(energy_holds);
    let (loops, headline) = match &s.loops {
        None => {
            let lp = &w.pbasc.loops[0];
            let headline = format!(
                "pbasc ({}): joint {} mean |y - y_da| = {:.4} rad, {} samples sent, energy checks {}",
                policy_info.name(),
                focus + 1,
                mean_err(lp, focus),
                lp.counters.samples_sent,
                if all_hold { "hold" } else { "FAILED" }
            );
            (LoopsPart::One(Box::new(loop_figures(lp, names))), headline)
        }
        Some(ls) => {
            let errs: Vec<f64> = w.pbasc.loops.iter().map(|lp| mean_err(lp, focus)).collect();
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
            let sum = |f: fn(&LoopState) -> u64| w.pbasc.loops.iter().map(f).sum::<u64>();
            let per_loop: Vec<PerLoopFigures> = w
                .pbasc
                .loops
                .iter()
                .enumerate()
                .map(|(i, lp)| {
                    let a = layout.loops[i];
                    PerLoopFigures {
                        number: i + 1,
                        plant: layout.names[a.plant as usize].clone(),
                        controller: layout.names[a.controller as usize].clone(),
                        plant_node_id: a.plant,
                        controller_node_id: a.controller,
                        sampled: SampledLoopFigures {
                            figures: loop_figures(lp, names),
                            sampling: loop_policy_info[i].clone(),
                        },
                    }
                })
                .collect();
            let holding = w.pbasc.loops.iter().filter(|lp| energy_holds(lp)).count();
            let aggregates = LoopsFigures {
                count: ls.count,
                controller: ls.controller,
                start_stagger_s: ls.start_stagger.as_secs_f64(),
                focus_joint: focus + 1,
                tracking_error_vs_yda_rad: OverLoops {
                    mean_over_loops: mean_over,
                    best_loop_mean: best,
                    worst_loop_mean: worst_err,
                    worst_loop: worst + 1,
                },
                samples_sent: sum(|l| l.counters.samples_sent),
                samples_received: sum(|l| l.counters.samples_received),
                samples_lost: sum(|l| l.counters.samples_lost),
                replies_sent: sum(|l| l.counters.replies_sent),
                replies_received: sum(|l| l.counters.replies_received),
                replies_lost: sum(|l| l.counters.replies_lost),
                null_packets: sum(|l| l.receiver.counters().null_packets),
                mean_sampling_interval_s: w.pbasc.loops.iter().map(mean_interval).sum::<f64>()
                    / w.pbasc.loops.len() as f64,
                energy_holding_loops: holding,
            };
            let busy = network["total"]["channel_busy_fraction"].as_f64();
            let headline = format!(
                "pbasc x {} loops ({}): joint {} mean |y - y_da| = {:.4} rad over loops (worst loop {}: {:.4}), {} samples sent{}, energy checks {}",
                ls.count,
                {
                    // The policies in order of first use: "gamma_d", or "fsp / gamma_d".
                    let mut names: Vec<&str> = Vec::new();
                    for p in loop_policy_info.iter().map(PolicyFigures::name) {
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
                aggregates.samples_sent,
                busy.map_or(String::new(), |b| format!(
                    ", channel busy {:.1} %",
                    100.0 * b
                )),
                if all_hold { "hold" } else { "FAILED" }
            );
            let many = LoopsPart::Many {
                loops: aggregates,
                per_loop,
                energy: AllHold { all_hold },
            };
            (many, headline)
        }
    };
    // The node CPUs; nothing is added for a run without `[nodes]` tables.
    let nodes = node_cpus(&w, &layout)
        .map(|c| (c.name().to_string(), c.statistics()))
        .collect();
    let summary = PbascSummary {
        kind: "pbasc",
        seed,
        duration_s: s.simulation.duration.as_secs_f64(),
        sampling: policy_info,
        kernel: KernelFigures::from(kstats),
        network,
        loops,
        nodes,
    };
    let summary = serde_json::to_value(summary).unwrap_or_default();
    let mut out = RunFiles::default();
    if opts.outputs {
        for (i, lp) in w.pbasc.loops.iter_mut().enumerate() {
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
            out.push("loops.csv", loops_csv(&w.pbasc, &layout, &loop_policy_info));
        }
        crate::experiment::common::network_files(
            l,
            w.host.net.logs(),
            opts.stream_dir.as_deref(),
            &mut out,
        )?;
        let cpu = |node: u32| {
            w.cpus
                .get(node as usize)
                .and_then(Option::as_ref)
                .map(|c| &c.cpu)
        };
        let plant_cpus = layout
            .loops
            .iter()
            .enumerate()
            .filter(|(i, _)| traced(*i))
            .filter_map(|(_, a)| cpu(a.plant));
        let ctrl_cpus = layout
            .controllers
            .iter()
            .filter(|(_, served)| served.iter().any(|&i| traced(i)))
            .filter_map(|(_, served)| cpu(layout.loops[served[0]].controller));
        for c in plant_cpus.chain(ctrl_cpus) {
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
