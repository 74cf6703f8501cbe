//! Plots of a sweep directory: each chosen metric against each grid key, the mean with its 95%
//! confidence interval (from `aggregate.json`), one series per combination of the other grid
//! keys' values (`docs/sweeps.md`, "Plots").
//!
//! - **Which metrics.** `[sweep] plots` when the scenario gives it (kept in `sweep.json` as
//!   `plots`), else the headline metrics of the kind ([`headline`]).
//! - **The x axis.** A grid key whose values are all numbers, or all durations (`"10 ms"`, in
//!   seconds), is numeric: a line with a shaded band. Any other key is categorical (strings,
//!   tables such as `sampling = [{ policy = "gamma_d", ... }, { policy = "fsp", ... }]`): one
//!   tick per value, a point with whiskers per series, the series side by side.
//! - **Physical ranges.** Bands and whiskers are clipped to the metric's range ([`range_of`]):
//!   probabilities, fractions and rates to [0, 1]; errors, costs, delays, intervals,
//!   throughputs and counts to [0, ∞).
//! - **Labels.** Joints and loops are numbered from 1 (`joints.1` is joint 2), nodes and
//!   control loops named; legends use short key names (`loss 0.3`) and sit right of the plot.
//!
//! Files go to `plots/<metric>-vs-<key>.{svg,png}` (non-alphanumeric characters of the dotted
//! names replaced by `_`).

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::Value;

use super::chart::PlotError;
use super::chart::{Axes, Band, Chart, Format, Marks, Series, description, write_chart_with};
use crate::time::SimDuration;

fn sanitize(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// A short name for a grid key in legends and axis titles: its last segment (`network.delay.max`
/// → `delay max`, `network.loss.post_mac` → `loss`, `network.traffic.0.d` → `traffic d`).
/// Qualifiers (`max`, `min`, `mean`, `count`, `value`, `period`) and one-letter names keep the
/// segment before them; `post_mac` / `pre_mac` are dropped; list indices are skipped.
pub fn short_key(key: &str) -> String {
    let segs: Vec<&str> = key
        .split('.')
        .filter(|s| !s.bytes().all(|b| b.is_ascii_digit()))
        .filter(|s| *s != "post_mac" && *s != "pre_mac")
        .collect();
    let Some(&last) = segs.last() else {
        return key.to_string();
    };
    let qualifier = ["max", "min", "mean", "count", "value", "period"].contains(&last);
    if (qualifier || last.len() == 1) && segs.len() >= 2 {
        format!("{} {last}", segs[segs.len() - 2])
    } else {
        last.to_string()
    }
}

/// How a grid value is shown: strings as they are; a table by its `policy`, `kind`, `model` or
/// `method` when it has one; anything else as compact JSON.
pub fn show_value(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Object(m) => ["policy", "kind", "model", "method", "name"]
            .iter()
            .find_map(|k| m.get(*k).and_then(Value::as_str).map(str::to_string))
            .unwrap_or_else(|| v.to_string()),
        v => v.to_string(),
    }
}

/// The x coordinates of a grid key's values and the axis title, or `None` for a categorical
/// key (neither all numbers nor all durations).
fn numeric_axis(key: &str, values: &[Value]) -> Option<(Vec<f64>, String)> {
    if let Some(xs) = values.iter().map(Value::as_f64).collect::<Option<Vec<_>>>() {
        return Some((xs, short_key(key)));
    }
    let durations: Option<Vec<f64>> = values
        .iter()
        .map(|v| {
            serde_json::from_value::<SimDuration>(v.clone())
                .ok()
                .map(|d| d.as_secs_f64())
        })
        .collect();
    durations.map(|xs| (xs, format!("{} (s)", short_key(key))))
}

/// What a sweep plot needs to know about the scenario: its kind and the names of its nodes and
/// `kind = "control"` loops (from the sweep's `scenario.resolved.toml`).
#[derive(Clone, Debug, Default)]
pub struct Context {
    /// `simulation.kind`.
    pub kind: String,
    /// `[[network.nodes]]` names, in order (node ids).
    pub nodes: Vec<String>,
    /// `[[loops]]` names of a control run, in order.
    pub loops: Vec<String>,
}

impl Context {
    /// Reads `scenario.resolved.toml` of `dir` (empty context if absent).
    pub fn read(dir: &Path) -> Context {
        let Some(text) = super::chart::resolved_toml(dir) else {
            return Context::default();
        };
        let Ok(t) = toml::from_str::<toml::Table>(&text) else {
            return Context::default();
        };
        let names = |v: Option<&toml::Value>| -> Vec<String> {
            v.and_then(|v| v.as_array())
                .map(|a| {
                    a.iter()
                        .map(|n| {
                            n.get("name")
                                .and_then(|x| x.as_str())
                                .unwrap_or("?")
                                .to_string()
                        })
                        .collect()
                })
                .unwrap_or_default()
        };
        Context {
            kind: t
                .get("simulation")
                .and_then(|s| s.get("kind"))
                .and_then(|k| k.as_str())
                .unwrap_or("")
                .to_string(),
            nodes: names(t.get("network").and_then(|n| n.get("nodes"))),
            loops: names(t.get("loops").filter(|l| l.is_array())),
        }
    }
}

/// The headline metrics of a sweep of `kind`, among the metric names present (`docs/sweeps.md`,
/// "Plots"):
///
/// - `pbasc`: the mean tracking error |y - y_da| of the focus joint (joint 2, or joint 1 of a
///   1-DOF arm: `joints.1.tracking_error_vs_yda_rad.mean`), `samples_sent`,
///   `mean_sampling_interval_s`; with `[loops]` their `loops.` aggregates
///   (`loops.tracking_error_vs_yda_rad.mean_over_loops`, ...);
/// - `network`: `total.throughput_bit_per_s`, `total.collision_probability`,
///   `total.access_delay_us.mean`;
/// - `control`: each loop's `loops.<i>.cost.mean`;
/// - `oscillator`: `x_rms_at_samples_m`, `samples_sent`;
/// - `plant`: `max_abs_energy_drift_j`, `relative_energy_drift`.
pub fn headline(kind: &str, present: &[&str]) -> Vec<String> {
    let has = |m: &str| present.contains(&m);
    let mut want: Vec<String> = match kind {
        "pbasc" => {
            if has("loops.tracking_error_vs_yda_rad.mean_over_loops") {
                vec![
                    "loops.tracking_error_vs_yda_rad.mean_over_loops".into(),
                    "loops.samples_sent".into(),
                    "loops.mean_sampling_interval_s".into(),
                ]
            } else {
                let focus = if has("joints.1.tracking_error_vs_yda_rad.mean") {
                    "joints.1.tracking_error_vs_yda_rad.mean"
                } else {
                    "joints.0.tracking_error_vs_yda_rad.mean"
                };
                vec![
                    focus.into(),
                    "samples_sent".into(),
                    "mean_sampling_interval_s".into(),
                ]
            }
        }
        "network" => vec![
            "total.throughput_bit_per_s".into(),
            "total.collision_probability".into(),
            "total.access_delay_us.mean".into(),
        ],
        "control" => (0..)
            .map(|i| format!("loops.{i}.cost.mean"))
            .take_while(|m| has(m))
            .collect(),
        "oscillator" => vec!["x_rms_at_samples_m".into(), "samples_sent".into()],
        "plant" => vec![
            "max_abs_energy_drift_j".into(),
            "relative_energy_drift".into(),
        ],
        _ => Vec::new(),
    };
    want.retain(|m| has(m));
    want
}

/// The physical range of a metric, by name (`docs/sweeps.md`, "Plots"): `(0, 1)` for a name
/// with `probability`, `fraction`, `fairness` or ending in `rate` (a loss rate); `(0, ∞)` for
/// one with `error`, `rms`, `iae`, `ise`, `cost`, `delay`, `latency`, `interval`, `throughput`,
/// `airtime` or `response_time`, and for a count (every point's minimum and maximum are
/// non-negative integers); else none.
pub fn range_of(name: &str, stats: &[&Value]) -> (Option<f64>, Option<f64>) {
    let n = name.to_ascii_lowercase();
    let last = n.rsplit('.').next().unwrap_or("");
    if ["probability", "fraction", "fairness"]
        .iter()
        .any(|w| n.contains(w))
        || last.ends_with("rate")
    {
        return (Some(0.0), Some(1.0));
    }
    let nonneg_word = [
        "error",
        "rms",
        "iae",
        "ise",
        "cost",
        "delay",
        "latency",
        "interval",
        "throughput",
        "airtime",
        "response_time",
    ]
    .iter()
    .any(|w| n.contains(w));
    let count = !stats.is_empty()
        && stats.iter().all(|s| {
            ["min", "max"]
                .iter()
                .all(|k| s[*k].as_f64().is_some_and(|v| v >= 0.0 && v.fract() == 0.0))
        });
    if nonneg_word || count {
        (Some(0.0), None)
    } else {
        (None, None)
    }
}

/// A metric's name for titles and axes: joints and loops numbered from 1, nodes and control
/// loops named, the unit in parentheses (`joints.1.tracking_error_vs_yda_rad.mean` → `joint 2
/// tracking error vs yda, mean (rad)`).
pub fn metric_label(name: &str, ctx: &Context) -> String {
    let segs: Vec<&str> = name.split('.').collect();
    let mut words: Vec<String> = Vec::new();
    let mut unit = None;
    let mut i = 0;
    while i < segs.len() {
        let s = segs[i];
        let index = segs.get(i + 1).and_then(|n| n.parse::<usize>().ok());
        match (s, index) {
            ("joints", Some(j)) => {
                words.push(format!("joint {}", j + 1));
                i += 2;
                continue;
            }
            ("loops", Some(j)) => {
                words.push(match ctx.loops.get(j) {
                    Some(n) => format!("loop {} ({n})", j + 1),
                    None => format!("loop {}", j + 1),
                });
                i += 2;
                continue;
            }
            ("nodes", Some(j)) => {
                words.push(match ctx.nodes.get(j) {
                    Some(n) => format!("node {n}"),
                    None => format!("node id {j}"),
                });
                i += 2;
                continue;
            }
            ("directions", Some(j)) | ("traffic_sources", Some(j)) => {
                words.push(format!("{} {}", s.trim_end_matches('s'), j + 1));
                i += 2;
                continue;
            }
            _ => {}
        }
        let mut w = s.to_string();
        for (suffix, u) in [
            ("_bit_per_s", "bit/s"),
            ("_per_s", "1/s"),
            ("_rad", "rad"),
            ("_us", "µs"),
            ("_ns", "ns"),
            ("_s", "s"),
            ("_j", "J"),
            ("_m", "m"),
        ] {
            if let Some(stem) = w.strip_suffix(suffix) {
                unit = Some(u);
                w = stem.to_string();
                break;
            }
        }
        let w = w
            .replace('_', " ")
            .replace(" yda", " y_da")
            .replace(" yd", " y_d");
        if i > 0 && ["mean", "max", "min", "rms", "p50", "p90", "p99"].contains(&w.as_str()) {
            words.push(format!(", {w}"));
        } else {
            words.push(w);
        }
        i += 1;
    }
    let mut out = String::new();
    for w in words {
        if !out.is_empty() && !w.starts_with(',') {
            out.push(' ');
        }
        out.push_str(&w);
    }
    match unit {
        Some(u) => format!("{out} ({u})"),
        None => out,
    }
}

/// One sweep plot, ready to draw.
pub struct Figure {
    /// File stem under the sweep directory (`plots/<metric>-vs-<key>`).
    pub file: String,
    /// The chart.
    pub chart: Chart,
    /// Confidence intervals, clipped to the metric's range.
    pub bands: Vec<Band>,
    /// Axes (categorical ticks, marks).
    pub axes: Axes,
}

/// The figures of a sweep from `sweep.json` (`meta`), `aggregate.json` (`agg`) and the
/// scenario `ctx`: for each chosen metric ([`chosen_metrics`]) and each grid key.
pub fn figures(meta: &Value, agg: &Value, ctx: &Context, desc: Option<&str>) -> Vec<Figure> {
    let axes: Vec<(String, Vec<Value>)> = meta["grid"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|x| {
                    (
                        x["key"].as_str().unwrap_or_default().to_string(),
                        x["values"].as_array().cloned().unwrap_or_default(),
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    let points = agg["points"].as_array().cloned().unwrap_or_default();
    let mut out = Vec::new();
    if axes.is_empty() || points.is_empty() {
        return out;
    }
    // Metric -> (point index in `points`, stats).
    let mut metrics: BTreeMap<String, Vec<(usize, &Value)>> = BTreeMap::new();
    for (i, p) in points.iter().enumerate() {
        if let Some(m) = p["metrics"].as_object() {
            for (name, s) in m {
                metrics.entry(name.clone()).or_default().push((i, s));
            }
        }
    }
    let names: Vec<&str> = metrics.keys().map(String::as_str).collect();
    for name in chosen_metrics(meta, &ctx.kind, &names) {
        let Some(at) = metrics.get(&name) else {
            continue;
        };
        let stats: Vec<&Value> = at.iter().map(|(_, s)| *s).collect();
        let (lo_clip, hi_clip) = range_of(&name, &stats);
        let clip = |v: f64| {
            let v = lo_clip.map_or(v, |l| v.max(l));
            hi_clip.map_or(v, |h| v.min(h))
        };
        let label = metric_label(&name, ctx);
        for (ai, (key, values)) in axes.iter().enumerate() {
            let numeric = numeric_axis(key, values);
            let categories = numeric.is_none();
            // Series: one per combination of the other keys' values, in grid order.
            let mut groups: Vec<(String, Vec<(usize, &Value)>)> = Vec::new();
            for &(i, s) in at {
                let grid = &points[i]["grid"];
                let Some(pos) = values.iter().position(|v| *v == grid[key.as_str()]) else {
                    continue;
                };
                let legend: Vec<String> = axes
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != ai)
                    .map(|(_, (k, _))| {
                        let v = &grid[k.as_str()];
                        // A table value (a sampling policy) is named by itself: `fsp`.
                        if v.is_object() {
                            show_value(v)
                        } else {
                            format!("{} {}", short_key(k), show_value(v))
                        }
                    })
                    .collect();
                let legend = legend.join(", ");
                match groups.iter_mut().find(|(l, _)| *l == legend) {
                    Some((_, v)) => v.push((pos, s)),
                    None => groups.push((legend, vec![(pos, s)])),
                }
            }
            let n_series = groups.len().max(1);
            let mut series = Vec::new();
            let mut bands = Vec::new();
            for (si, (legend, mut pts)) in groups.into_iter().enumerate() {
                let x_of = |pos: usize| -> f64 {
                    match &numeric {
                        Some((xs, _)) => xs[pos],
                        None => {
                            // Side by side within the category.
                            let w = 0.5 / n_series as f64;
                            pos as f64 + (si as f64 - (n_series as f64 - 1.0) / 2.0) * w
                        }
                    }
                };
                pts.sort_by(|a, b| x_of(a.0).total_cmp(&x_of(b.0)));
                let line: Vec<(f64, f64)> = pts
                    .iter()
                    .filter_map(|(p, s)| Some((x_of(*p), s["mean"].as_f64()?)))
                    .collect();
                let band: Vec<(f64, f64, f64)> = pts
                    .iter()
                    .filter_map(|(p, s)| {
                        let lo = s["ci95_low"].as_f64()?;
                        let hi = s["ci95_high"].as_f64()?;
                        Some((x_of(*p), clip(lo), clip(hi)))
                    })
                    .collect();
                if band.len() >= if categories { 1 } else { 2 } {
                    bands.push(Band {
                        series: series.len(),
                        points: band,
                    });
                }
                series.push(Series {
                    label: if legend.is_empty() {
                        "mean".into()
                    } else {
                        legend
                    },
                    points: line,
                    step: false,
                });
            }
            let (x_label, plot_axes) = match &numeric {
                Some((_, t)) => (
                    t.clone(),
                    Axes {
                        x_margin: 0.02,
                        ..Axes::default()
                    },
                ),
                None => (
                    short_key(key),
                    Axes {
                        x_ticks: Some(
                            values
                                .iter()
                                .enumerate()
                                .map(|(i, v)| (i as f64, show_value(v)))
                                .collect(),
                        ),
                        x_range: Some((-0.5, values.len() as f64 - 0.5)),
                        marks: Marks::Points,
                        ..Axes::default()
                    },
                ),
            };
            let what = format!("{label} vs {} (mean, 95% CI)", short_key(key));
            let chart = Chart {
                title: match desc {
                    Some(d) => format!("{what}\n{d}"),
                    None => what,
                },
                x_label,
                y_label: label.clone(),
                series,
            };
            out.push(Figure {
                file: format!("plots/{}-vs-{}", sanitize(&name), sanitize(key)),
                chart,
                bands,
                axes: plot_axes,
            });
        }
    }
    out
}

/// The metrics to draw: `plots` of `sweep.json` (`[sweep] plots`) if present, else the
/// [`headline`] metrics of the kind.
pub fn chosen_metrics(meta: &Value, kind: &str, present: &[&str]) -> Vec<String> {
    match meta["plots"].as_array() {
        Some(a) => a
            .iter()
            .filter_map(|v| v.as_str().map(str::to_string))
            .collect(),
        None => headline(kind, present),
    }
}

/// Draws the sweep plots of `dir` (which holds `runs.jsonl`); returns the files written.
pub fn draw_sweep(dir: &Path, fmt: Format) -> Result<Vec<String>, PlotError> {
    let read = |name: &str| -> Result<Value, PlotError> {
        let p = dir.join(name);
        let b = match super::chart::read_run_file(&p, super::chart::MAX_JSON_READ_BACK) {
            Ok(Some(b)) => b,
            Ok(None) => {
                return Err(PlotError::NoAggregates {
                    path: p,
                    source: std::io::ErrorKind::NotFound.into(),
                });
            }
            Err(PlotError::Io { source, .. }) => {
                return Err(PlotError::NoAggregates { path: p, source });
            }
            Err(e) => return Err(e),
        };
        serde_json::from_slice(&b).map_err(|source| PlotError::Json { path: p, source })
    };
    let meta = read("sweep.json")?;
    let agg = read("aggregate.json")?;
    let ctx = Context::read(dir);
    let desc = description(dir);
    let figs = figures(&meta, &agg, &ctx, desc.as_deref());
    if figs.is_empty() {
        return Ok(Vec::new());
    }
    std::fs::create_dir_all(dir.join("plots")).map_err(|source| PlotError::Io {
        path: "plots/".into(),
        source,
    })?;
    let mut written = Vec::new();
    for f in figs {
        written.push(write_chart_with(
            dir, &f.file, fmt, &f.chart, &f.bands, &f.axes,
        )?);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_keys_and_labels_read() {
        assert_eq!(short_key("network.loss.post_mac"), "loss");
        assert_eq!(short_key("network.delay.max"), "delay max");
        assert_eq!(short_key("network.traffic.0.d"), "traffic d");
        assert_eq!(short_key("loops.count"), "loops count");
        let ctx = Context::default();
        assert_eq!(
            metric_label("joints.1.tracking_error_vs_yda_rad.mean", &ctx),
            "joint 2 tracking error vs y_da, mean (rad)"
        );
        assert_eq!(
            metric_label("total.throughput_bit_per_s", &ctx),
            "total throughput (bit/s)"
        );
        let ctx = Context {
            loops: vec!["servo".into()],
            ..Context::default()
        };
        assert_eq!(
            metric_label("loops.0.cost.mean", &ctx),
            "loop 1 (servo) cost, mean"
        );
    }

    #[test]
    fn ranges_follow_the_documented_rule() {
        let s = serde_json::json!({"min": 2.0, "max": 7.0});
        let f = serde_json::json!({"min": -0.5, "max": 7.0});
        assert_eq!(
            range_of("total.collision_probability", &[&f]),
            (Some(0.0), Some(1.0))
        );
        assert_eq!(
            range_of("network.total.delivery_loss_rate", &[&f]),
            (Some(0.0), Some(1.0))
        );
        assert_eq!(
            range_of("joints.1.tracking_error_vs_yda_rad.mean", &[&f]),
            (Some(0.0), None)
        );
        assert_eq!(range_of("samples_sent", &[&s]), (Some(0.0), None));
        assert_eq!(range_of("x_final_m", &[&f]), (None, None));
    }
}
