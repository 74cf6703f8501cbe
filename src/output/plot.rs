//! The plots of a finished run or sweep directory: [`draw_run`] decides from the files in it
//! (`summary.json`, `trace.csv`, `samples.csv`, `packets.csv`, ...) which plots apply and has the
//! plot modules draw them (`plot_kinds`, `plot_channel`, `plot_schedule`, `plot_sweep`), so
//! `kairos plot DIR` can redraw them at any time. The modules draw with the chart toolkit
//! ([`super::chart`]); none of them imports this dispatcher.

use std::collections::BTreeMap;
use std::path::Path;

use super::chart::PlotError;
use super::chart::{Chart, Columns, Series, write_chart};

pub use super::chart::Format;

/// Draws every plot that the files in `dir` allow; returns the files written. `nodes` gives the
/// task rows and deadlines of each node's schedule chart (node name -> its tasks;
/// `experiment::draw_plots` builds it from the run's `scenario.resolved.toml`).
pub fn draw_run(
    dir: &Path,
    fmt: Format,
    nodes: &BTreeMap<String, super::plot_schedule::NodeTasks>,
) -> Result<Vec<String>, PlotError> {
    if !dir.is_dir() {
        return Err(PlotError::NotARunDir(dir.to_path_buf()));
    }
    if dir.join("runs.jsonl").exists() {
        return super::plot_sweep::draw_sweep(dir, fmt);
    }
    let mut written = Vec::new();
    let summary: serde_json::Value = match super::chart::read_run_file(
        &dir.join("summary.json"),
        super::chart::MAX_JSON_READ_BACK,
    )? {
        Some(b) => serde_json::from_slice(&b).map_err(|source| PlotError::Json {
            path: "summary.json".into(),
            source,
        })?,
        None => serde_json::Value::Null,
    };
    let kind = summary.get("kind").and_then(|k| k.as_str()).unwrap_or("");
    if let Some(trace) = Columns::read(&dir.join("trace.csv"))? {
        match kind {
            "oscillator" => {
                if let Some(p) = trace.xy("t", "x_m") {
                    let chart = Chart {
                        title: "Plant position".into(),
                        x_label: "t (s)".into(),
                        y_label: "x (m)".into(),
                        series: vec![Series {
                            label: "x".into(),
                            points: p,
                            step: false,
                        }],
                    };
                    written.push(write_chart(dir, "position", fmt, &chart)?);
                }
            }
            _ => {
                written.extend(super::plot_kinds::draw_trace(
                    dir, fmt, kind, &trace, &summary,
                )?);
            }
        }
    }
    written.extend(super::plot_kinds::draw_loops(dir, fmt)?);
    written.extend(super::plot_kinds::draw_network(dir, fmt, &summary)?);
    written.extend(super::plot_channel::draw_channel(dir, fmt, &summary)?);
    written.extend(super::plot_schedule::draw_schedules(dir, fmt, nodes)?);
    Ok(written)
}
