//! Plots specific to each kind of run: for PBASC runs the joint trajectories with y_d and y_da,
//! the tracking error per joint and the sampling intervals T_i over time; joint angles and
//! energy for plant runs; outputs with references, tracking errors, controls and sampling
//! intervals per loop for control runs; the MAC delay CDF and per-node throughput for runs over
//! 802.11b. Titles are what the figure shows, with the scenario's `simulation.description`
//! under them when it has one.

use std::path::Path;

use super::chart::PlotError;
use super::chart::{
    Axes, Chart, Columns, Format, Marks, Series, cdf_axes, title_for, write_chart, write_chart_with,
};

fn moving_joints(trace: &Columns, n: usize) -> Vec<usize> {
    // Joints whose desired trajectory or bias moves (y_da not constant); at least joint 1.
    let mut v: Vec<usize> = (1..=n)
        .filter(|j| {
            trace.get(&format!("y_da{j}")).is_some_and(|c| {
                let (lo, hi) = c.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, &x| {
                    (a.0.min(x), a.1.max(x))
                });
                hi - lo > 1e-9
            })
        })
        .collect();
    if v.is_empty() {
        v.push(1);
    }
    v
}

/// Trace plots for `plant`, `pbasc` and `control` runs.
pub fn draw_trace(
    dir: &Path,
    fmt: Format,
    kind: &str,
    trace: &Columns,
    summary: &serde_json::Value,
) -> Result<Vec<String>, PlotError> {
    let mut out = Vec::new();
    match kind {
        "pbasc" => {
            let n = (1..)
                .take_while(|j| trace.get(&format!("y{j}")).is_some())
                .count();
            for j in moving_joints(trace, n) {
                let s = |name: &str, label: &str| Series {
                    label: label.into(),
                    points: trace.xy("t", &format!("{name}{j}")).unwrap_or_default(),
                    step: false,
                };
                let chart = Chart {
                    title: title_for(
                        dir,
                        &format!("Joint {j}: plant output y, desired y_d, biased y_da"),
                    ),
                    x_label: "t (s)".into(),
                    y_label: format!("joint {j} (rad)"),
                    series: vec![
                        s("y", "y (plant)"),
                        s("y_d", "y_d (desired)"),
                        s("y_da", "y_da = y_d + r_c"),
                    ],
                };
                out.push(write_chart(
                    dir,
                    &format!("joint{j}_trajectory"),
                    fmt,
                    &chart,
                )?);
            }
            // e_j = y_j - y_d,j of every joint whose error is not zero throughout.
            let errors: Vec<Series> = (1..=n)
                .filter_map(|j| {
                    let pts = trace.xy("t", &format!("e{j}"))?;
                    pts.iter().any(|p| p.1.abs() > 1e-9).then(|| Series {
                        label: format!("joint {j}"),
                        points: pts,
                        step: false,
                    })
                })
                .collect();
            if !errors.is_empty() {
                let chart = Chart {
                    title: title_for(dir, "Tracking error e = y - y_d per joint"),
                    x_label: "t (s)".into(),
                    y_label: "e (rad)".into(),
                    series: errors,
                };
                out.push(write_chart(dir, "tracking_error", fmt, &chart)?);
            }
            if let Some(samples) = Columns::read(&dir.join("samples.csv"))? {
                if let Some(p) = samples.xy("t_s", "interval_s") {
                    let chart = Chart {
                        title: title_for(
                            dir,
                            "Sampling intervals T_i at the sampling instants t_i",
                        ),
                        x_label: "t_i (s)".into(),
                        y_label: "T_i (s)".into(),
                        series: vec![Series {
                            label: "T_i".into(),
                            points: p,
                            step: true,
                        }],
                    };
                    out.push(write_chart(dir, "sampling_intervals", fmt, &chart)?);
                }
            }
        }
        "plant" => {
            let n = (1..)
                .take_while(|j| trace.get(&format!("q{j}")).is_some())
                .count();
            let series = (1..=n)
                .map(|j| Series {
                    label: format!("q{j}"),
                    points: trace.xy("t", &format!("q{j}")).unwrap_or_default(),
                    step: false,
                })
                .collect();
            let chart = Chart {
                title: title_for(dir, "Joint positions"),
                x_label: "t (s)".into(),
                y_label: "q (rad or m)".into(),
                series,
            };
            out.push(write_chart(dir, "joint_positions", fmt, &chart)?);
            if let Some(p) = trace.xy("t", "total_energy_j") {
                let chart = Chart {
                    title: title_for(dir, "Total energy T + V"),
                    x_label: "t (s)".into(),
                    y_label: "E (J)".into(),
                    series: vec![Series {
                        label: "T + V".into(),
                        points: p,
                        step: false,
                    }],
                };
                out.push(write_chart(dir, "energy", fmt, &chart)?);
            }
        }
        "control" => out.extend(draw_control(dir, fmt, trace, summary)?),
        _ => {}
    }
    Ok(out)
}

/// Per loop of a `kind = "control"` run (`docs/control-loops.md`): `loop_<name>_outputs` (each
/// y_j with its reference r_j), `loop_<name>_control` (u_k as applied, a step profile) and
/// `loop_<name>_samples` (the interval since the previous sample sent, at each sampling
/// instant: the sampler's decisions at a glance).
fn draw_control(
    dir: &Path,
    fmt: Format,
    trace: &Columns,
    summary: &serde_json::Value,
) -> Result<Vec<String>, PlotError> {
    let mut out = Vec::new();
    let names: Vec<String> = summary["loops"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|l| l["name"].as_str().map(str::to_string))
                .collect()
        })
        .unwrap_or_default();
    let samples = Columns::read_with_text(&dir.join("samples.csv"), &["loop"])?;
    for name in &names {
        let count = |prefix: &str| {
            (1..)
                .take_while(|j| trace.get(&format!("{name}.{prefix}{j}")).is_some())
                .count()
        };
        let line = |col: String, label: String, step: bool| Series {
            label,
            points: trace.xy("t", &col).unwrap_or_default(),
            step,
        };
        let mut ys = Vec::new();
        for j in 1..=count("y") {
            ys.push(line(format!("{name}.y{j}"), format!("y{j}"), false));
            ys.push(line(format!("{name}.r{j}"), format!("r{j}"), true));
        }
        let chart = Chart {
            title: title_for(dir, &format!("Loop {name}: outputs and references")),
            x_label: "t (s)".into(),
            y_label: "y, r (plant units)".into(),
            series: ys,
        };
        out.push(write_chart(
            dir,
            &format!("loop_{name}_outputs"),
            fmt,
            &chart,
        )?);
        // r_j - y_j on the log grid (r is held between its changes, like the trace holds it).
        let errs: Vec<Series> = (1..=count("y"))
            .filter_map(|j| {
                let y = trace.get(&format!("{name}.y{j}"))?;
                let r = trace.get(&format!("{name}.r{j}"))?;
                let t = trace.get("t")?;
                Some(Series {
                    label: format!("e{j} = r{j} - y{j}"),
                    points: t
                        .iter()
                        .zip(r.iter().zip(y))
                        .map(|(&t, (&r, &y))| (t, r - y))
                        .collect(),
                    step: false,
                })
            })
            .collect();
        if !errs.is_empty() {
            let chart = Chart {
                title: title_for(dir, &format!("Loop {name}: tracking error r - y")),
                x_label: "t (s)".into(),
                y_label: "e (plant units)".into(),
                series: errs,
            };
            out.push(write_chart(
                dir,
                &format!("loop_{name}_error"),
                fmt,
                &chart,
            )?);
        }
        let us: Vec<Series> = (1..=count("u"))
            .map(|k| line(format!("{name}.u{k}"), format!("u{k}"), true))
            .collect();
        // A PBASC loop does not trace u (its torque is computed inside the arm's ODE).
        if !us.is_empty() {
            let chart = Chart {
                title: title_for(
                    dir,
                    &format!("Loop {name}: control applied at the plant (zero-order hold)"),
                ),
                x_label: "t (s)".into(),
                y_label: "u (plant units)".into(),
                series: us,
            };
            out.push(write_chart(
                dir,
                &format!("loop_{name}_control"),
                fmt,
                &chart,
            )?);
        }
        if let Some(s) = &samples {
            let (Some(loops), Some(t)) = (s.text.get("loop"), s.get("t_sampled_s")) else {
                continue;
            };
            let mine: Vec<f64> = loops
                .iter()
                .zip(t)
                .filter(|(l, _)| *l == name)
                .map(|(_, t)| *t)
                .collect();
            let points: Vec<(f64, f64)> = mine.windows(2).map(|w| (w[1], w[1] - w[0])).collect();
            let chart = Chart {
                title: title_for(
                    dir,
                    &format!(
                        "Loop {name}: interval since the previous sample, at each sample sent"
                    ),
                ),
                x_label: "t (s)".into(),
                y_label: "interval (s)".into(),
                series: vec![Series {
                    label: "interval".into(),
                    points,
                    step: true,
                }],
            };
            out.push(write_chart(
                dir,
                &format!("loop_{name}_samples"),
                fmt,
                &chart,
            )?);
        }
    }
    Ok(out)
}

/// Network plots when the run has a packet log: the CDF of the end-to-end delay of delivered
/// packets per source node (`packets.csv`: `delay_us`) on a log time axis, and the delivered
/// payload throughput per node (`summary.json`: `nodes[].throughput_bit_per_s`) as one bar per
/// node, labelled with the node's name.
pub fn draw_network(
    dir: &Path,
    fmt: Format,
    summary: &serde_json::Value,
) -> Result<Vec<String>, PlotError> {
    let mut out = Vec::new();
    let Some(pk) = Columns::read_with_text(&dir.join("packets.csv"), &["outcome"])? else {
        return Ok(out);
    };
    let net = summary.get("network").unwrap_or(summary);
    let names: Vec<String> = net["nodes"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|n| n["name"].as_str().unwrap_or("?").to_string())
                .collect()
        })
        .unwrap_or_default();
    if let Some(s) = delay_cdf(&pk, &names, "") {
        let (series, axes) = s;
        let chart = Chart {
            title: title_for(dir, "End-to-end MAC delay of delivered packets (CDF)"),
            x_label: "delay (ms, log scale)".into(),
            y_label: "fraction of packets".into(),
            series,
        };
        out.push(write_chart_with(
            dir,
            "mac_delay_cdf",
            fmt,
            &chart,
            &[],
            &axes,
        )?);
    }
    if let Some(nodes) = net["nodes"].as_array() {
        let pts: Vec<(f64, f64)> = nodes
            .iter()
            .enumerate()
            .map(|(i, n)| {
                (
                    i as f64,
                    n["throughput_bit_per_s"].as_f64().unwrap_or(0.0) / 1e6,
                )
            })
            .collect();
        let axes = Axes {
            x_ticks: Some(
                names
                    .iter()
                    .enumerate()
                    .map(|(i, n)| (i as f64, n.clone()))
                    .collect(),
            ),
            marks: Marks::Bars,
            ..Axes::default()
        };
        let chart = Chart {
            title: title_for(dir, "Delivered payload throughput per node"),
            x_label: "node".into(),
            y_label: "throughput (Mbit/s)".into(),
            series: vec![Series {
                label: "throughput".into(),
                points: pts,
                step: false,
            }],
        };
        out.push(write_chart_with(
            dir,
            "throughput_per_node",
            fmt,
            &chart,
            &[],
            &axes,
        )?);
    }
    Ok(out)
}

/// The delay CDF series of `packets.csv` (one per source node, delays in ms on a log10 axis,
/// labelled `<prefix>from <node> (<n> packets)`) and the axes to draw them on; `None` without
/// delivered packets.
pub fn delay_cdf(pk: &Columns, names: &[String], prefix: &str) -> Option<(Vec<Series>, Axes)> {
    let (src, delay) = (pk.get("src")?, pk.get("delay_us")?);
    let outcome = pk.text.get("outcome").cloned().unwrap_or_default();
    let mut per_src: std::collections::BTreeMap<i64, Vec<f64>> = Default::default();
    for (k, (&s, &d)) in src.iter().zip(delay).enumerate() {
        // log10 needs d > 0; a zero delay (an ideal link) is not drawn.
        if outcome.get(k).is_none_or(|o| o == "delivered") && d.is_finite() && d > 0.0 {
            per_src.entry(s as i64).or_default().push(d / 1000.0);
        }
    }
    let series: Vec<Series> = per_src
        .into_iter()
        .map(|(s, mut v)| {
            v.sort_by(f64::total_cmp);
            let n = v.len() as f64;
            let label = names
                .get(s as usize)
                .cloned()
                .unwrap_or_else(|| format!("node {s}"));
            Series {
                label: format!("{prefix}from {label} ({} packets)", v.len()),
                points: v
                    .iter()
                    .enumerate()
                    .map(|(i, &x)| (x.log10(), (i + 1) as f64 / n))
                    .collect(),
                step: true,
            }
        })
        .collect();
    cdf_axes(series)
}

/// `loops.svg` for multi-loop PBASC runs (`loops.csv`): each loop's mean and maximum
/// |y - y_da| of every joint whose reference moves, against the loop number.
pub fn draw_loops(dir: &Path, fmt: Format) -> Result<Vec<String>, PlotError> {
    let Some(lc) = Columns::read(&dir.join("loops.csv"))? else {
        return Ok(Vec::new());
    };
    let Some(idx) = lc.get("loop") else {
        return Ok(Vec::new());
    };
    let mut series = Vec::new();
    for j in 1.. {
        let Some(mean) = lc.get(&format!("err_yda_mean_j{j}_rad")) else {
            break;
        };
        let max = lc.get(&format!("err_yda_max_j{j}_rad")).unwrap_or(&[]);
        // Joints that hold still with no bias in every loop add nothing to read.
        if mean.iter().chain(max).all(|v| v.abs() < 1e-3) {
            continue;
        }
        for (what, col) in [("mean", mean), ("max", max)] {
            series.push(Series {
                label: format!("joint {j}: {what} |y - y_da|"),
                points: idx.iter().copied().zip(col.iter().copied()).collect(),
                step: false,
            });
        }
    }
    if series.is_empty() {
        return Ok(Vec::new());
    }
    let chart = Chart {
        title: title_for(dir, "Tracking error per loop"),
        x_label: "loop".into(),
        y_label: "|y - y_da| (rad)".into(),
        series,
    };
    Ok(vec![write_chart(dir, "loops", fmt, &chart)?])
}
