//! Aggregation: per grid point and metric, the statistics of the runs' values ([`Stats`]: mean,
//! standard deviation, Student-t 95 % interval, percentiles), as `aggregate.csv` and
//! `aggregate.json`.

use std::collections::BTreeMap;

use serde::Serialize;
use serde_json::{Map, Value};

use super::plan::Meta;
use super::stats::Stats;
use crate::output::{fmt_f64, record_bytes};

/// `aggregate.json`.
#[derive(Debug, Serialize)]
struct AggregateDoc<'a> {
    /// The sweep's id (`sweep.json`).
    sweep_id: &'a str,
    /// The grid keys, sorted.
    grid_keys: Vec<&'a str>,
    /// The intervals' confidence level (0.95).
    confidence_level: f64,
    /// How the intervals are computed.
    interval: &'static str,
    /// How the percentiles are computed.
    percentiles: &'static str,
    /// Each grid point that has runs, in point order.
    points: Vec<PointAggregate>,
}

/// One grid point of `aggregate.json`.
#[derive(Debug, Serialize)]
struct PointAggregate {
    /// The point's number.
    point: u64,
    /// Its grid values by key.
    grid: Map<String, Value>,
    /// Its runs.
    runs: u64,
    /// Its failed runs.
    failed: u64,
    /// The statistics of each metric of its successful runs, by name.
    metrics: BTreeMap<String, MetricAggregate>,
}

/// The statistics of one metric at one grid point ([`Stats`]; `null` where undefined).
#[derive(Debug, Serialize)]
struct MetricAggregate {
    count: usize,
    mean: f64,
    std: Option<f64>,
    ci95_low: Option<f64>,
    ci95_high: Option<f64>,
    ci95_half_width: Option<f64>,
    min: f64,
    p50: f64,
    p90: f64,
    max: f64,
}

/// Why the aggregates cannot be computed.
#[derive(Debug, thiserror::Error)]
pub enum AggregateError {
    /// A row is not JSON (bad input: the rows are checked when read, so it was altered).
    #[error("runs.jsonl row: {0}")]
    Row(serde_json::Error),
    /// `aggregate.csv` could not be formatted.
    #[error("aggregate.csv: {0}")]
    Csv(csv::Error),
}

impl AggregateError {
    /// True for a row that is not JSON (bad input, exit code 2); false for a failure to
    /// format `aggregate.csv` (exit code 1).
    pub fn is_input(&self) -> bool {
        matches!(self, AggregateError::Row(_))
    }
}

/// Per grid point and metric statistics, as `aggregate.csv` and `aggregate.json` bytes, from
/// the canonical rows (`runs.jsonl` lines by (point, replication), [`super::Rows`]).
pub fn aggregate(
    meta: &Meta,
    rows: &BTreeMap<(u64, u64), String>,
) -> Result<(Vec<u8>, Vec<u8>), AggregateError> {
    // point -> (runs, failed, metric -> values in replication order)
    type PointRuns = (u64, u64, BTreeMap<String, Vec<f64>>);
    let mut per: BTreeMap<u64, PointRuns> = BTreeMap::new();
    for ((g, _), line) in rows {
        let v: Value = serde_json::from_str(line).map_err(AggregateError::Row)?;
        let e = per.entry(*g).or_default();
        e.0 += 1;
        if v["status"] == "ok" {
            if let Some(m) = v["metrics"].as_object() {
                for (name, x) in m {
                    if let Some(x) = x.as_f64() {
                        e.2.entry(name.clone()).or_default().push(x);
                    }
                }
            }
        } else {
            e.1 += 1;
        }
    }
    let keys: Vec<&str> = meta.grid.iter().map(|a| a.key.as_str()).collect();
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header: Vec<&str> = vec!["point"];
    header.extend(&keys);
    header.extend([
        "runs",
        "failed",
        "metric",
        "count",
        "mean",
        "std",
        "ci95_low",
        "ci95_high",
        "min",
        "p50",
        "p90",
        "max",
    ]);
    let csv_err = AggregateError::Csv;
    w.write_record(&header).map_err(csv_err)?;
    let opt = |x: Option<f64>| x.map(fmt_f64).unwrap_or_default();
    let mut points = Vec::new();
    for (g, (n_runs, n_failed, metrics)) in &per {
        let grid = meta.point_grid(*g);
        let mut prefix = vec![g.to_string()];
        for k in &keys {
            prefix.push(match &grid[*k] {
                Value::String(s) => s.clone(),
                v => v.to_string(),
            });
        }
        prefix.push(n_runs.to_string());
        prefix.push(n_failed.to_string());
        let mut mj = BTreeMap::new();
        if metrics.is_empty() {
            let mut rec = prefix.clone();
            rec.extend(["".into(), "0".into()]);
            rec.extend(std::iter::repeat_n(String::new(), 8));
            w.write_record(&rec).map_err(csv_err)?;
        }
        for (name, xs) in metrics {
            let Some(s) = Stats::of(xs) else { continue };
            let mut rec = prefix.clone();
            rec.push(name.clone());
            rec.push(s.count.to_string());
            rec.push(fmt_f64(s.mean));
            rec.push(opt(s.std));
            rec.push(opt(s.ci95_low()));
            rec.push(opt(s.ci95_high()));
            rec.push(fmt_f64(s.min));
            rec.push(fmt_f64(s.p50));
            rec.push(fmt_f64(s.p90));
            rec.push(fmt_f64(s.max));
            w.write_record(&rec).map_err(csv_err)?;
            mj.insert(
                name.clone(),
                MetricAggregate {
                    count: s.count,
                    mean: s.mean,
                    std: s.std,
                    ci95_low: s.ci95_low(),
                    ci95_high: s.ci95_high(),
                    ci95_half_width: s.ci95_half_width,
                    min: s.min,
                    p50: s.p50,
                    p90: s.p90,
                    max: s.max,
                },
            );
        }
        points.push(PointAggregate {
            point: *g,
            grid,
            runs: *n_runs,
            failed: *n_failed,
            metrics: mj,
        });
    }
    let csv = w
        .into_inner()
        .map_err(|e| AggregateError::Csv(e.into_error().into()))?;
    let doc = AggregateDoc {
        sweep_id: &meta.sweep_id,
        grid_keys: keys,
        confidence_level: 0.95,
        interval: "Student t: mean ± t(0.975; n-1) std / sqrt(n), std with n-1",
        percentiles: "Hyndman & Fan (1996) definition 7 (linear interpolation, as R and NumPy)",
        points,
    };
    Ok((csv, record_bytes(&doc)))
}
