//! Schedule charts of node kernels, like TrueTime's schedule plots: one row per task (and per
//! interrupt handler), execution blocks coloured by row, a thin black tick at each job release,
//! an orange tick where a job is preempted and a red tick at each deadline miss (ticks in the
//! top part of the row). Drawn from `schedule_<node>.csv` alone (`docs/outputs.md`), so
//! `kairos plot DIR` redraws them.
//!
//! A chart shows the window of `[outputs] schedule_window` (read back from the run's
//! `scenario.resolved.toml`), by default the first 100 ms of the run: blocks are clipped to
//! it, so a job running across an edge is drawn up to the edge. The CSV has every event.

use std::collections::BTreeMap;
use std::path::Path;

use plotters::coord::ranged1d::{IntoSegmentedCoord, SegmentValue};
use plotters::prelude::*;

use super::plot::{Columns, Format};

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
    RGBColor(140, 86, 75),
];

/// What one schedule file says, reduced to rows of bars and ticks (times in ms).
#[derive(Debug, Default, PartialEq)]
pub struct Gantt {
    /// Row names, top to bottom: handlers first, then tasks in order of first appearance.
    pub rows: Vec<String>,
    /// Execution intervals (row, from, to), in the order they end.
    pub bars: Vec<(usize, f64, f64)>,
    /// Releases (row, t).
    pub releases: Vec<(usize, f64)>,
    /// Deadline misses (row, t).
    pub misses: Vec<(usize, f64)>,
    /// Preemptions (row, t).
    pub preemptions: Vec<(usize, f64)>,
    /// The window drawn (ms).
    pub window_ms: (f64, f64),
}

impl Gantt {
    /// Reduces the columns of a schedule CSV (`t_ns, task, job, event`) to the window
    /// `[from, to]` (ms).
    pub fn from_columns(c: &Columns, window_ms: (f64, f64)) -> Option<Gantt> {
        let t = c.get("t_ns")?;
        let task = c.text.get("task")?;
        let job = c.text.get("job")?;
        let event = c.text.get("event")?;
        let mut handlers: Vec<String> = Vec::new();
        let mut tasks: Vec<String> = Vec::new();
        for (name, ev) in task.iter().zip(event) {
            let list = if ev.starts_with("handler_") {
                &mut handlers
            } else {
                &mut tasks
            };
            if !list.contains(name) {
                list.push(name.clone());
            }
        }
        let mut g = Gantt {
            rows: handlers.iter().chain(&tasks).cloned().collect(),
            ..Gantt::default()
        };
        let row = |name: &str, handler: bool| -> usize {
            if handler {
                handlers.iter().position(|h| h == name).unwrap_or(0)
            } else {
                handlers.len() + tasks.iter().position(|x| x == name).unwrap_or(0)
            }
        };
        let mut open: BTreeMap<(usize, String), f64> = BTreeMap::new();
        let (w0, w1) = window_ms;
        g.window_ms = window_ms;
        let inside = |x: f64| (w0..=w1).contains(&x);
        for k in 0..t.len() {
            let at = t[k] / 1e6;
            if at > w1 {
                break;
            }
            let ev = event[k].as_str();
            let r = row(&task[k], ev.starts_with("handler_"));
            let key = (r, job[k].clone());
            match ev {
                "start" | "resume" | "handler_start" => {
                    open.insert(key, at);
                }
                "preempt" | "finish" | "abort" | "handler_end" => {
                    if let Some(from) = open.remove(&key)
                        && at > from
                        && at > w0
                    {
                        g.bars.push((r, from.max(w0), at));
                    }
                    if ev == "preempt" && inside(at) {
                        g.preemptions.push((r, at));
                    }
                }
                "release" if inside(at) => g.releases.push((r, at)),
                "deadline_miss" if inside(at) => g.misses.push((r, at)),
                _ => {}
            }
        }
        // Jobs still on the CPU at the end of the window.
        for ((r, _), from) in open {
            if w1 > from {
                g.bars.push((r, from.max(w0), w1));
            }
        }
        Some(g)
    }
}

/// The chart window of the run in `dir` (ms): `[outputs] schedule_window` of its
/// `scenario.resolved.toml`, else the first 100 ms, cut to the run's duration.
pub fn window_of(dir: &Path) -> (f64, f64) {
    let toml: Option<toml::Table> = std::fs::read_to_string(dir.join("scenario.resolved.toml"))
        .ok()
        .and_then(|t| toml::from_str(&t).ok());
    let dur = |v: &toml::Value| {
        v.as_str()
            .and_then(|s| crate::time::SimDuration::parse(s).ok())
            .map(|d| d.as_nanos() as f64 / 1e6)
    };
    if let Some(w) = toml.as_ref().and_then(|t| {
        t.get("outputs")?
            .get("schedule_window")?
            .as_array()
            .cloned()
    }) && let [a, b] = w.as_slice()
        && let (Some(a), Some(b)) = (dur(a), dur(b))
    {
        return (a, b);
    }
    let default = crate::scenario::outputs::DEFAULT_SCHEDULE_WINDOW.as_nanos() as f64 / 1e6;
    let end = toml
        .as_ref()
        .and_then(|t| dur(t.get("simulation")?.get("duration")?))
        .unwrap_or(default);
    (0.0, default.min(end))
}

/// Draws `schedule_<node>.{svg,png}` for every `schedule_<node>.csv` in `dir` (in name order);
/// returns the files written.
pub fn draw_schedules(dir: &Path, fmt: Format) -> Result<Vec<String>, String> {
    let mut csvs: Vec<String> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("schedule_") && n.ends_with(".csv"))
        .collect();
    csvs.sort();
    let window = window_of(dir);
    let mut out = Vec::new();
    for name in csvs {
        let Some(cols) = Columns::read(&dir.join(&name))? else {
            continue;
        };
        let Some(g) = Gantt::from_columns(&cols, window) else {
            continue;
        };
        if g.rows.is_empty() {
            continue;
        }
        let stem = name.trim_end_matches(".csv");
        let node = stem.trim_start_matches("schedule_");
        let title = format!(
            "Schedule of node {node}, t = {} to {} ms",
            super::plot::TickFormat::for_range(g.window_ms.0, g.window_ms.1).label(g.window_ms.0),
            super::plot::TickFormat::for_range(g.window_ms.0, g.window_ms.1).label(g.window_ms.1),
        );
        let ext = match fmt {
            Format::Svg => "svg",
            Format::Png => "png",
        };
        let file = format!("{stem}.{ext}");
        let path = dir.join(&file);
        let size = (900, 140 + 50 * g.rows.len() as u32);
        match fmt {
            Format::Svg => draw(SVGBackend::new(&path, size).into_drawing_area(), &g, &title)?,
            Format::Png => draw(
                BitMapBackend::new(&path, size).into_drawing_area(),
                &g,
                &title,
            )?,
        }
        out.push(file);
    }
    Ok(out)
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    g: &Gantt,
    title: &str,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    super::plot::register_font();
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    // At least two rows: a segmented axis over 0..0 (one row) is empty, and plotters then
    // draws the blocks outside the plot area; a lone row gets an empty one under it.
    let n = g.rows.len().max(2);
    let (x0, x1) = g.window_ms;
    let x1 = if x1 > x0 { x1 } else { x0 + 1.0 };
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(110)
        .build_cartesian_2d(x0..x1, (0..n - 1).into_segmented())
        .map_err(e)?;
    let mut names = g.rows.clone();
    names.resize(n, String::new());
    // Row 0 at the top: the segmented axis counts upwards, so row r is drawn at n - 1 - r.
    let at = move |r: usize| n - 1 - r;
    chart
        .configure_mesh()
        .disable_y_mesh()
        .x_desc("t (ms)")
        .y_labels(n)
        .y_label_formatter(&|v| match v {
            SegmentValue::CenterOf(i) if *i < n => names[n - 1 - *i].clone(),
            _ => String::new(),
        })
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(e)?;
    chart
        .draw_series(g.bars.iter().map(|&(r, a, b)| {
            let c = PALETTE[r % PALETTE.len()];
            let mut rect = Rectangle::new(
                [
                    (a, SegmentValue::Exact(at(r))),
                    (b, SegmentValue::Exact(at(r) + 1)),
                ],
                c.filled(),
            );
            rect.set_margin(12, 12, 0, 0);
            rect
        }))
        .map_err(e)?;
    // A tick in the top part of the row (above the bars' margin), as a zero-width rectangle.
    let tick = |r: usize, t: f64, color: RGBColor| {
        let mut rect = Rectangle::new(
            [
                (t, SegmentValue::Exact(at(r))),
                (t, SegmentValue::Exact(at(r) + 1)),
            ],
            color.stroke_width(1),
        );
        rect.set_margin(2, 36, 0, 0);
        rect
    };
    chart
        .draw_series(g.releases.iter().map(|&(r, t)| tick(r, t, BLACK)))
        .map_err(e)?;
    chart
        .draw_series(
            g.preemptions
                .iter()
                .map(|&(r, t)| tick(r, t, RGBColor(255, 127, 14))),
        )
        .map_err(e)?;
    chart
        .draw_series(g.misses.iter().map(|&(r, t)| tick(r, t, RED)))
        .map_err(e)?;
    root.present().map_err(e)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cols(csv: &str) -> Columns {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("schedule_n.csv");
        std::fs::write(&p, csv).unwrap();
        Columns::read(&p).unwrap().unwrap()
    }

    #[test]
    fn bars_follow_start_preempt_resume_finish() {
        let c = cols(
            "t_ns,t_s,node,task,job,event\n\
             0,0.000000000,n,lo,0,release\n\
             0,0.000000000,n,lo,0,start\n\
             1000000,0.001000000,n,net_rx,,handler_start\n\
             1000000,0.001000000,n,lo,0,preempt\n\
             1500000,0.001500000,n,net_rx,,handler_end\n\
             1500000,0.001500000,n,lo,0,resume\n\
             3000000,0.003000000,n,lo,0,deadline_miss\n\
             4000000,0.004000000,n,lo,0,segment_end\n\
             4000000,0.004000000,n,lo,0,finish\n",
        );
        let g = Gantt::from_columns(&c, (0.0, 100.0)).unwrap();
        assert_eq!(g.rows, ["net_rx", "lo"]);
        assert_eq!(g.bars, [(1, 0.0, 1.0), (0, 1.0, 1.5), (1, 1.5, 4.0)]);
        assert_eq!(g.releases, [(1, 0.0)]);
        assert_eq!(g.preemptions, [(1, 1.0)]);
        assert_eq!(g.misses, [(1, 3.0)]);
        // A window [1.2, 2] ms: the handler clipped at its start, the resumed job at the end.
        let g = Gantt::from_columns(&c, (1.2, 2.0)).unwrap();
        assert_eq!(g.bars, [(0, 1.2, 1.5), (1, 1.5, 2.0)]);
        assert!(g.releases.is_empty() && g.preemptions.is_empty() && g.misses.is_empty());
    }
}
