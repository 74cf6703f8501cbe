//! What a PBASC run reports: the figures of a loop in `summary.json` (filled into the records of
//! `summary.rs`), `samples.csv`, `loops.csv` and the trace file names.

use super::summary::{
    EnergyFigures, ErrFigures, Inequality, JointFigures, OdeFigures, PbascLoopFigures,
    ToleranceFigures, Vps23Figures,
};
use super::*;

/// The figures of one loop of `summary.json` (the top level of a single-loop run; one element
/// of `per_loop` with `[loops]`).
pub(crate) fn loop_figures(w: &LoopState, joint_names: &[String]) -> PbascLoopFigures {
    let energy = w.energy.report();
    let rx = w.receiver.counters();
    let c = w.counters;
    let joints = (0..w.err_yda.len())
        .map(|j| JointFigures {
            joint: j + 1,
            name: joint_names.get(j).cloned().unwrap_or_default(),
            tracking_error_vs_yda_rad: ErrFigures::of(&w.err_yda[j]),
            tracking_error_vs_yd_rad: ErrFigures::of(&w.err_yd[j]),
        })
        .collect();
    let ode = w.plant.stats();
    PbascLoopFigures {
        joints,
        samples_sent: c.samples_sent,
        samples_received: c.samples_received,
        samples_lost: c.samples_lost,
        samples_dropped_stale: c.samples_dropped_stale,
        replies_sent: c.replies_sent,
        replies_received: c.replies_received,
        replies_lost: c.replies_lost,
        replies_applied: rx.applied,
        replies_dropped_stale: rx.dropped_stale,
        replies_superseded: rx.superseded,
        null_packets: rx.null_packets,
        held_over: rx.held_over,
        mean_sampling_interval_s: mean_interval(w),
        energy: EnergyFigures {
            horizon_s: energy.horizon.as_secs_f64(),
            intervals: energy.intervals,
            vps_23: Vps23Figures {
                lhs: energy.lhs_23,
                rhs: energy.rhs_23,
                holds: energy.holds_23,
                pending_sample: energy.pending_sample_23,
            },
            vph_24: Inequality {
                lhs: energy.lhs_24,
                rhs: energy.rhs_24,
                holds: energy.holds_24,
            },
            sample_hold_22: Inequality {
                lhs: energy.lhs_22,
                rhs: energy.rhs_22,
                holds: energy.holds_22,
            },
            plant_port_energy: energy.plant_port_energy,
            controller_port_energy: energy.controller_port_energy,
            controller_power_sum: energy.controller_power_sum,
            channel_in: energy.channel_in,
            channel_out: energy.channel_out,
            channel_passive: energy.channel_passive,
            all_hold: energy.holds_22 && energy.holds_23 && energy.holds_24,
            tolerance: ToleranceFigures {
                rel: energy.tolerance.rel,
                abs: energy.tolerance.abs,
            },
        },
        ode: OdeFigures::from(ode),
    }
}

/// Mean spacing of the sampling instants actually used inside the run (the first interval
/// chosen if there was one sample).
pub(super) fn mean_interval(w: &LoopState) -> f64 {
    match (w.samples.first(), w.samples.last()) {
        (Some(first), Some(last)) if w.samples.len() > 1 => {
            (last.t - first.t).as_secs_f64() / (w.samples.len() - 1) as f64
        }
        (Some(first), _) => first.interval.as_secs_f64(),
        _ => 0.0,
    }
}

pub(super) fn energy_holds(w: &LoopState) -> bool {
    let e = w.energy.report();
    e.holds_22 && e.holds_23 && e.holds_24
}

/// Mean |y - y_da| of joint `j` over the log grid.
pub(super) fn mean_err(w: &LoopState, j: usize) -> f64 {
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
pub(super) fn loops_csv(
    w: &PbascLoops,
    layout: &Layout,
    policies: &[crate::experiment::sampling::PolicyFigures],
) -> Vec<u8> {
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
            policies.get(i).map_or("", |p| p.name())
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

/// The node CPUs of a PBASC run, in the order its summary and files list them: the plant
/// nodes' in loop order, then the controller nodes'.
pub(crate) fn node_cpus<'a>(
    w: &'a ControlWorld,
    layout: &Layout,
) -> impl Iterator<Item = &'a crate::component::cpu::NodeCpu> {
    let plants = layout.loops.iter().map(|a| a.plant);
    let controllers = layout
        .controllers
        .iter()
        .map(|(_, served)| layout.loops[served[0]].controller);
    let ids: Vec<u32> = plants.chain(controllers).collect();
    ids.into_iter()
        .filter_map(|id| w.cpus.get(id as usize).and_then(Option::as_ref))
        .map(|c| &c.cpu)
}

/// `""` for loop 1, `_loop<k>` for loop k > 1 (`trace_loop3.csv`, `samples_loop3.csv`).
pub(super) fn loop_file_suffix(i: usize) -> String {
    if i == 0 {
        String::new()
    } else {
        format!("_loop{}", i + 1)
    }
}

/// `trace.csv` of loop 1, `trace_loop<k>.csv` of loop k.
pub(crate) fn trace_file_name(i: usize) -> String {
    format!("trace{}.csv", loop_file_suffix(i))
}
