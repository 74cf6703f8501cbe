//! Running the runs: one replication into its `runs.jsonl` row ([`run_one`], the summary's
//! numbers flattened into metrics by [`flatten_metrics`]), the runs still to do on a thread pool
//! with each row appended to `runs.jsonl` as it finishes ([`run_all`]), and the progress bar,
//! whose ETA comes from simulated time ([`SimProgress`]).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use serde_json::{Map, Value};

use super::SweepError;
use super::plan::Plan;
use super::store::{Rows, io_err, with_checksum};
use crate::experiment::{RunOptions, run};

/// Flattens the numeric leaves of a summary into dotted names (array elements by index:
/// `network.directions.0.delay_mean_s`). The top-level `seed` is not a metric; strings,
/// booleans and nulls are skipped. A multi-loop run (its summary has `per_loop`) contributes
/// its aggregates only: `per_loop`, `network.nodes` and `nodes` (one entry per loop or node,
/// thousands of metrics at K = 50, most absent at smaller K) are left out; the per-loop
/// figures are in each run's `loops.csv`.
pub fn flatten_metrics(summary: &Value) -> Map<String, Value> {
    let multi = summary.get("per_loop").is_some();
    let left_out = |path: &str| multi && matches!(path, "per_loop" | "network.nodes" | "nodes");
    fn walk(
        prefix: &str,
        v: &Value,
        out: &mut Map<String, Value>,
        left_out: &dyn Fn(&str) -> bool,
    ) {
        if left_out(prefix) {
            return;
        }
        let join = |k: &str| {
            if prefix.is_empty() {
                k.to_string()
            } else {
                format!("{prefix}.{k}")
            }
        };
        match v {
            Value::Number(_) => {
                out.insert(prefix.to_string(), v.clone());
            }
            Value::Object(m) => {
                for (k, x) in m {
                    if prefix.is_empty() && k == "seed" {
                        continue;
                    }
                    walk(&join(k), x, out, left_out);
                }
            }
            Value::Array(a) => {
                for (i, x) in a.iter().enumerate() {
                    walk(&join(&i.to_string()), x, out, left_out);
                }
            }
            _ => {}
        }
    }
    let mut out = Map::new();
    walk("", summary, &mut out, &left_out);
    out
}

/// Runs one replication and returns its `runs.jsonl` line (without the newline).
/// `sim_progress` receives the simulated time done as the run advances (the sweep's ETA).
fn run_one(
    plan: &Plan,
    g: u64,
    k: u64,
    sim_progress: Option<std::sync::Arc<std::sync::atomic::AtomicU64>>,
) -> String {
    let (resolved, seed) = &plan.points[g as usize];
    let r = plan.meta.run_index(g, k);
    let opts = RunOptions {
        seed: Some(*seed),
        shuffle_ties: None,
        run_index: r,
        progress: false,
        outputs: false,
        stream_dir: None,
        sim_progress,
        cancel: None,
        controllers: Default::default(),
    };
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(resolved, &opts)));
    let (status, error, metrics) = match outcome {
        Ok(Ok(res)) => ("ok", None, flatten_metrics(&res.summary)),
        Ok(Err(e)) => ("failed", Some(e.to_string()), Map::new()),
        Err(p) => {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown panic".into());
            ("failed", Some(format!("panicked: {msg}")), Map::new())
        }
    };
    let row = Row {
        point: g,
        replication: k,
        run_index: r,
        seed: *seed,
        grid: plan.meta.point_grid(g),
        status,
        error,
        metrics,
    };
    // Through a JSON value, so that the keys come out sorted as in every file.
    let body = serde_json::to_value(&row)
        .unwrap_or(Value::Null)
        .to_string();
    with_checksum(&body)
}

/// One `runs.jsonl` row, before its checksum ([`with_checksum`]).
#[derive(Debug, serde::Serialize)]
struct Row {
    /// The grid point.
    point: u64,
    /// The replication.
    replication: u64,
    /// Its run index ([`super::run_index`]).
    run_index: u64,
    /// Its master seed.
    seed: u64,
    /// The point's grid values by key.
    grid: Map<String, Value>,
    /// `ok` or `failed`.
    status: &'static str,
    /// Why it failed; absent for a run that did not.
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<String>,
    /// The summary's numbers by dotted name ([`flatten_metrics`]); empty for a failed run.
    metrics: Map<String, Value>,
}

/// Runs `todo` (point, replication pairs) on `plan.jobs` threads and returns their rows. Each
/// row is appended to `runs_path` as its run finishes (one `write` per line, then a flush), so
/// an interrupted sweep resumes from what finished. After a failed append no further run
/// starts, and the error is returned once the running ones are done. `skipped` (runs found
/// done) is shown next to the progress bar.
pub(super) fn run_all(
    plan: &Plan,
    todo: &[(u64, u64)],
    runs_path: &Path,
    show_progress: bool,
    skipped: u64,
) -> Result<Rows, SweepError> {
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(runs_path)
        .map_err(|e| io_err(runs_path, e))?;
    let pb = progress_bar(show_progress, todo.len() as u64, skipped);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(plan.jobs)
        .build()
        .map_err(|source| SweepError::Threads {
            jobs: plan.jobs,
            source,
        })?;
    let state = Mutex::new((
        file,
        Vec::<((u64, u64), String)>::new(),
        None::<std::io::Error>,
    ));
    let stop = AtomicBool::new(false);
    let progress = SimProgress::new(
        todo.iter()
            .map(|&(g, _)| plan.durations_ns.get(g as usize).copied().unwrap_or(1))
            .sum(),
    );
    let finished_all = AtomicBool::new(false);
    std::thread::scope(|scope| {
        if show_progress {
            scope.spawn(|| {
                while !finished_all.load(Ordering::Relaxed) {
                    pb.set_message(progress.message(pb.position(), skipped));
                    std::thread::sleep(std::time::Duration::from_millis(250));
                }
            });
        }
        pool.install(|| {
            use rayon::prelude::*;
            todo.par_iter().for_each(|&(g, k)| {
                if stop.load(Ordering::Relaxed) {
                    return;
                }
                let counter = progress.start((g, k));
                let mut line = run_one(plan, g, k, Some(counter));
                progress.finish(
                    (g, k),
                    plan.durations_ns.get(g as usize).copied().unwrap_or(1),
                );
                line.push('\n');
                let mut st = state.lock().unwrap_or_else(|e| e.into_inner());
                if st.2.is_none() {
                    let res = st.0.write_all(line.as_bytes()).and_then(|_| st.0.flush());
                    if let Err(e) = res {
                        st.2 = Some(e);
                        stop.store(true, Ordering::Relaxed);
                    }
                }
                line.pop();
                st.1.push(((g, k), line));
                pb.inc(1);
                pb.set_message(progress.message(pb.position(), skipped));
            });
        });
        finished_all.store(true, Ordering::Relaxed);
    });
    pb.finish_and_clear();
    let (file, new_rows, err) = state.into_inner().unwrap_or_else(|e| e.into_inner());
    drop(file);
    if let Some(e) = err {
        return Err(io_err(runs_path, e));
    }
    Ok(new_rows.into_iter().collect())
}

/// The simulated time done by a sweep's runs: that of finished runs plus that of the running
/// ones so far (each run adds to its own counter as it advances, [`RunOptions::sim_progress`]).
/// The ETA is the wall time so far scaled by the simulated time left over the simulated time
/// done, so it moves while long runs are in flight, not only when one finishes.
struct SimProgress {
    total_ns: u64,
    finished_ns: std::sync::atomic::AtomicU64,
    running: Mutex<BTreeMap<(u64, u64), std::sync::Arc<std::sync::atomic::AtomicU64>>>,
    start: std::time::Instant,
}

impl SimProgress {
    fn new(total_ns: u64) -> SimProgress {
        SimProgress {
            total_ns: total_ns.max(1),
            finished_ns: Default::default(),
            running: Mutex::new(BTreeMap::new()),
            start: std::time::Instant::now(),
        }
    }

    fn start(&self, run: (u64, u64)) -> std::sync::Arc<std::sync::atomic::AtomicU64> {
        let c = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        self.running
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(run, c.clone());
        c
    }

    /// A run is done: its whole duration counts (also when it stopped early or did not report).
    fn finish(&self, run: (u64, u64), duration_ns: u64) {
        self.running
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .remove(&run);
        self.finished_ns.fetch_add(duration_ns, Ordering::Relaxed);
    }

    fn done_ns(&self) -> u64 {
        let running: u64 = self
            .running
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .values()
            .map(|c| c.load(Ordering::Relaxed))
            .sum();
        (self.finished_ns.load(Ordering::Relaxed) + running).min(self.total_ns)
    }

    /// `4.4 runs/s  ETA 12s`, from `runs_done` runs finished by this process.
    fn message(&self, runs_done: u64, done_before: u64) -> String {
        let secs = self.start.elapsed().as_secs_f64();
        let done = self.done_ns();
        let eta = if done == 0 {
            "ETA -".to_string()
        } else {
            let left = secs * (self.total_ns - done) as f64 / done as f64;
            format!("ETA {}", fmt_eta(left))
        };
        let before = if done_before > 0 {
            format!("  ({done_before} already done)")
        } else {
            String::new()
        };
        format!("{}  {eta}{before}", fmt_rate(runs_done as f64, secs))
    }
}

/// A run rate with two significant digits: `4.4 runs/s`, `12 runs/s`, `0.21 runs/s`.
pub fn fmt_rate(runs: f64, secs: f64) -> String {
    if secs <= 0.0 || runs <= 0.0 {
        return "- runs/s".into();
    }
    let r = runs / secs;
    if r >= 10.0 {
        format!("{r:.0} runs/s")
    } else if r >= 1.0 {
        format!("{r:.1} runs/s")
    } else {
        let digits = (-(r.log10().floor()) as usize + 1).min(6);
        format!("{r:.digits$} runs/s")
    }
}

/// Seconds as `42s`, `3m 05s`, `2h 07m`.
pub fn fmt_eta(secs: f64) -> String {
    let s = secs.max(0.0).round() as u64;
    if s < 60 {
        format!("{s}s")
    } else if s < 3600 {
        format!("{}m {:02}s", s / 60, s % 60)
    } else {
        format!("{}h {:02}m", s / 3600, (s % 3600) / 60)
    }
}

fn progress_bar(show: bool, len: u64, done_before: u64) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::with_draw_target(
        Some(len),
        indicatif::ProgressDrawTarget::stderr(),
    );
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{wide_bar}] {pos}/{len} runs  {msg}",
    ) {
        pb.set_style(style.progress_chars("=> "));
    }
    if done_before > 0 {
        pb.set_message(format!("({done_before} already done)"));
    }
    pb
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn metrics_are_the_numeric_leaves_with_dotted_names() {
        let s = json!({
            "seed": 4, "kind": "oscillator", "x": 1.5,
            "network": { "total": { "delay_mean_s": 0.01, "delay_max_s": null },
                         "directions": [ { "from": "a", "sent": 3 } ] },
            "flag": true,
        });
        let m = flatten_metrics(&s);
        let names: Vec<&str> = m.keys().map(String::as_str).collect();
        assert_eq!(
            names,
            [
                "network.directions.0.sent",
                "network.total.delay_mean_s",
                "x"
            ]
        );
    }

    #[test]
    fn a_multi_loop_run_contributes_its_aggregates_only() {
        let s = json!({
            "loops": { "count": 2, "samples_sent": 10 },
            "per_loop": [ { "samples_sent": 4 }, { "samples_sent": 6 } ],
            "network": { "nodes": [ { "attempts": 3 } ], "total": { "attempts": 3 } },
            "nodes": { "plant.1": { "tasks": { "sampler": { "jobs": 4 } } } },
        });
        let m = flatten_metrics(&s);
        let names: Vec<&str> = m.keys().map(String::as_str).collect();
        assert_eq!(
            names,
            [
                "loops.count",
                "loops.samples_sent",
                "network.total.attempts"
            ]
        );
        // Without `per_loop` (a single-loop run), per-node entries are metrics.
        let single = json!({ "network": { "nodes": [ { "attempts": 3 } ] } });
        assert_eq!(
            flatten_metrics(&single).keys().collect::<Vec<_>>(),
            ["network.nodes.0.attempts"]
        );
    }

    #[test]
    fn progress_prints_rates_with_two_digits_and_the_eta_from_simulated_time() {
        assert_eq!(fmt_rate(100.0, 22.77), "4.4 runs/s");
        assert_eq!(fmt_rate(12.0, 1.0), "12 runs/s");
        assert_eq!(fmt_rate(1.0, 4.7), "0.21 runs/s");
        assert_eq!(fmt_eta(185.0), "3m 05s");
        // Two runs of 10 s each, one half done and still running: 25% of the simulated time.
        let p = SimProgress::new(40);
        let a = p.start((0, 0));
        a.store(5, Ordering::Relaxed);
        p.start((0, 1));
        assert_eq!(p.done_ns(), 5);
        p.finish((0, 1), 10);
        assert_eq!(p.done_ns(), 15);
        p.finish((0, 0), 10);
        assert_eq!(p.done_ns(), 20);
    }
}
