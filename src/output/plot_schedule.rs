//! Schedule charts of node kernels, like TrueTime's schedule plots: one row per interrupt
//! handler and task of the node (handlers first, each in configuration order), execution
//! blocks coloured by task, a thin dim bar while a released or preempted job waits for the
//! CPU, a black triangle pointing up at each job release (row bottom), a dark red triangle
//! pointing down at each absolute deadline (release + the task's relative deadline: its
//! `deadline`, else its period, as [`crate::node::TaskConfig::relative_deadline`]; a task
//! without either gets no deadline mark), a dark grey diamond where a job is preempted and a
//! red cross at each deadline miss. A legend right of the chart names the colours and marks.
//!
//! Drawn from `schedule_<node>.csv` and, for the rows and deadlines, the node's kernel
//! configuration ([`NodeTasks`], built from the run's `scenario.resolved.toml` by
//! `experiment::draw_plots`), so `kairos plot DIR` redraws them. Without a configuration the
//! rows are the tasks and handlers the CSV names (order of first appearance) and no deadline is
//! drawn. A chart shows the window of `[outputs] schedule_window` (read back from the run's
//! `scenario.resolved.toml`), by default the first 100 ms of the run: blocks are clipped to
//! it, so a job running across an edge is drawn up to the edge. The CSV has every event.

use std::collections::BTreeMap;
use std::path::Path;

use plotters::style::RGBColor;

use super::chart::PlotError;
use super::chart::rows::{
    Block, Height, Mark, Place, RowChart, Shape, Swatch, window_label, window_of,
};
use super::chart::{Columns, Format, title_for};

/// Task colours, by row (tab10 without red, which marks misses).
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(188, 189, 34),
];
/// Release marks.
pub const RELEASE: RGBColor = RGBColor(0, 0, 0);
/// Deadline marks.
pub const DEADLINE: RGBColor = RGBColor(128, 0, 64);
/// Preemption marks.
pub const PREEMPT: RGBColor = RGBColor(40, 40, 40);
/// Deadline-miss marks.
pub const MISS: RGBColor = RGBColor(220, 0, 0);

/// The rows of one node's chart, from its kernel configuration: handlers, then tasks, each with
/// its relative deadline in ms (`None`: no deadline; handlers have none).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NodeTasks {
    /// Handler names in configuration order.
    pub handlers: Vec<String>,
    /// Task names with their relative deadline (ms), in configuration order.
    pub tasks: Vec<(String, Option<f64>)>,
}

impl NodeTasks {
    /// The rows of a node kernel configuration.
    pub fn of(cfg: &crate::node::NodeKernelConfig) -> NodeTasks {
        NodeTasks {
            handlers: cfg.interrupts.iter().map(|h| h.name.clone()).collect(),
            tasks: cfg
                .tasks
                .iter()
                .map(|t| {
                    let d = t.relative_deadline().map(|d| d.as_nanos() as f64 / 1e6);
                    (t.name.clone(), d)
                })
                .collect(),
        }
    }
}

/// What one schedule file says, reduced to rows of bars and marks (times in ms).
#[derive(Debug, Default, PartialEq)]
pub struct Gantt {
    /// Row names, top to bottom: handlers first, then tasks.
    pub rows: Vec<String>,
    /// How many of the rows are handlers.
    pub handlers: usize,
    /// Per row, the relative deadline (ms) when the configuration gives one (handlers: none).
    pub relative_ms: Vec<Option<f64>>,
    /// Execution intervals (row, from, to), in the order they end.
    pub bars: Vec<(usize, f64, f64)>,
    /// Intervals a released or preempted job waited for the CPU (row, from, to).
    pub waits: Vec<(usize, f64, f64)>,
    /// Releases (row, t).
    pub releases: Vec<(usize, f64)>,
    /// Absolute deadlines (row, t) of jobs released up to the window's end.
    pub deadlines: Vec<(usize, f64)>,
    /// Deadline misses (row, t).
    pub misses: Vec<(usize, f64)>,
    /// Preemptions (row, t).
    pub preemptions: Vec<(usize, f64)>,
    /// The window drawn (ms).
    pub window_ms: (f64, f64),
}

/// The columns of a schedule CSV a chart reads as text.
const SCHEDULE_TEXT: [&str; 3] = ["task", "job", "event"];

impl Gantt {
    /// Reduces the columns of a schedule CSV (`t_ns, task, job, event`) to the window
    /// `[from, to]` (ms). `tasks` gives the rows and deadlines; without it the rows are those
    /// the CSV names and no deadline is known.
    pub fn from_columns(
        c: &Columns,
        window_ms: (f64, f64),
        tasks: Option<&NodeTasks>,
    ) -> Option<Gantt> {
        let t = c.get("t_ns")?;
        let task = c.text.get("task")?;
        let job = c.text.get("job")?;
        let event = c.text.get("event")?;
        let (mut handlers, mut names, mut rel): (Vec<String>, Vec<String>, Vec<Option<f64>>) =
            match tasks {
                Some(nt) => (
                    nt.handlers.clone(),
                    nt.tasks.iter().map(|(n, _)| n.clone()).collect(),
                    nt.tasks.iter().map(|(_, d)| *d).collect(),
                ),
                None => Default::default(),
            };
        // Names the CSV has and the configuration lacks still get a row.
        for (name, ev) in task.iter().zip(event) {
            let list = if ev.starts_with("handler_") {
                &mut handlers
            } else {
                &mut names
            };
            if !list.contains(name) {
                list.push(name.clone());
                if !ev.starts_with("handler_") {
                    rel.push(None);
                }
            }
        }
        let mut g = Gantt {
            rows: handlers.iter().chain(&names).cloned().collect(),
            handlers: handlers.len(),
            relative_ms: vec![None; handlers.len()]
                .into_iter()
                .chain(rel.iter().copied())
                .collect(),
            ..Gantt::default()
        };
        let row = |name: &str, handler: bool| -> usize {
            if handler {
                handlers.iter().position(|h| h == name).unwrap_or(0)
            } else {
                handlers.len() + names.iter().position(|x| x == name).unwrap_or(0)
            }
        };
        let mut open: BTreeMap<(usize, String), f64> = BTreeMap::new();
        let mut waiting: BTreeMap<(usize, String), f64> = BTreeMap::new();
        let (w0, w1) = window_ms;
        g.window_ms = window_ms;
        let inside = |x: f64| (w0..=w1).contains(&x);
        let clip = |out: &mut Vec<(usize, f64, f64)>, r: usize, from: f64, to: f64| {
            let (a, b) = (from.max(w0), to.min(w1));
            if b > a {
                out.push((r, a, b));
            }
        };
        for k in 0..t.len() {
            let at = t[k] / 1e6;
            if at > w1 {
                break;
            }
            let ev = event[k].as_str();
            let handler = ev.starts_with("handler_");
            let r = row(&task[k], handler);
            let key = (r, job[k].clone());
            match ev {
                "start" | "resume" | "handler_start" => {
                    if let Some(from) = waiting.remove(&key) {
                        clip(&mut g.waits, r, from, at);
                    }
                    open.insert(key, at);
                }
                "preempt" | "finish" | "abort" | "handler_end" => {
                    if let Some(from) = open.remove(&key) {
                        clip(&mut g.bars, r, from, at);
                    }
                    if let Some(from) = waiting.remove(&key) {
                        clip(&mut g.waits, r, from, at);
                    }
                    if ev == "preempt" {
                        waiting.insert(key, at);
                        if inside(at) {
                            g.preemptions.push((r, at));
                        }
                    }
                }
                "release" => {
                    waiting.insert(key, at);
                    if inside(at) {
                        g.releases.push((r, at));
                    }
                    if let Some(d) = r
                        .checked_sub(handlers.len())
                        .and_then(|i| rel.get(i).copied().flatten())
                        && inside(at + d)
                    {
                        g.deadlines.push((r, at + d));
                    }
                }
                "deadline_miss" if inside(at) => g.misses.push((r, at)),
                _ => {}
            }
        }
        // Jobs still on the CPU, or still waiting, at the end of the window.
        for ((r, _), from) in open {
            clip(&mut g.bars, r, from, w1);
        }
        for ((r, _), from) in waiting {
            clip(&mut g.waits, r, from, w1);
        }
        g.deadlines
            .sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        Some(g)
    }

    /// The chart: blocks, marks and a legend naming every row's colour and every mark.
    pub fn chart(&self, title: String) -> RowChart {
        let color = |r: usize| PALETTE[r % PALETTE.len()];
        let mut blocks: Vec<Block> = self
            .waits
            .iter()
            .map(|&(row, from, to)| Block {
                row,
                from,
                to,
                fill: color(row),
                alpha: 0.45,
                outline: None,
                height: Height::Thin,
            })
            .collect();
        blocks.extend(self.bars.iter().map(|&(row, from, to)| Block {
            row,
            from,
            to,
            fill: color(row),
            alpha: 1.0,
            outline: None,
            height: Height::Full,
        }));
        let mark = |shape, color, place| {
            move |&(row, t): &(usize, f64)| Mark {
                row,
                t,
                shape,
                color,
                place,
            }
        };
        let mut marks: Vec<Mark> = Vec::new();
        marks.extend(
            self.releases
                .iter()
                .map(mark(Shape::Up, RELEASE, Place::Bottom)),
        );
        marks.extend(
            self.deadlines
                .iter()
                .map(mark(Shape::Down, DEADLINE, Place::Top)),
        );
        marks.extend(
            self.preemptions
                .iter()
                .map(mark(Shape::Diamond, PREEMPT, Place::Middle)),
        );
        marks.extend(
            self.misses
                .iter()
                .map(mark(Shape::Cross, MISS, Place::Middle)),
        );
        let mut legend: Vec<(Swatch, String)> = self
            .rows
            .iter()
            .enumerate()
            .map(|(r, name)| {
                let what = if r < self.handlers {
                    "handler"
                } else if self.relative_ms.get(r).copied().flatten().is_some() {
                    "task"
                } else {
                    "task, no deadline"
                };
                (
                    Swatch::Block(color(r), 1.0, Height::Full, None),
                    format!("{name} ({what}) running"),
                )
            })
            .collect();
        legend.push((
            Swatch::Block(RGBColor(120, 120, 120), 0.45, Height::Thin, None),
            "ready, waiting (thin, task colour)".into(),
        ));
        legend.push((Swatch::Mark(Shape::Up, RELEASE), "job released".into()));
        legend.push((
            Swatch::Mark(Shape::Down, DEADLINE),
            "deadline (release + D)".into(),
        ));
        legend.push((Swatch::Mark(Shape::Diamond, PREEMPT), "preempted".into()));
        legend.push((Swatch::Mark(Shape::Cross, MISS), "deadline missed".into()));
        RowChart {
            title,
            rows: self.rows.clone(),
            window_ms: self.window_ms,
            blocks,
            marks,
            legend,
        }
    }
}

/// Draws `schedule_<node>.{svg,png}` for every `schedule_<node>.csv` in `dir` (in name order),
/// with the rows and deadlines of `nodes` (node name -> its tasks; a node missing there is
/// drawn from its CSV alone); returns the files written.
pub fn draw_schedules(
    dir: &Path,
    fmt: Format,
    nodes: &BTreeMap<String, NodeTasks>,
) -> Result<Vec<String>, PlotError> {
    let mut csvs: Vec<String> = std::fs::read_dir(dir)
        .map_err(|source| PlotError::Io {
            path: dir.to_path_buf(),
            source,
        })?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("schedule_") && n.ends_with(".csv"))
        .collect();
    csvs.sort();
    let window = window_of(dir);
    let mut out = Vec::new();
    for name in csvs {
        let Some(cols) = Columns::read_with_text(&dir.join(&name), &SCHEDULE_TEXT)? else {
            continue;
        };
        let stem = name.trim_end_matches(".csv");
        let node = stem.trim_start_matches("schedule_");
        let Some(g) = Gantt::from_columns(&cols, window, nodes.get(node)) else {
            continue;
        };
        if g.rows.is_empty() {
            continue;
        }
        let title = title_for(
            dir,
            &format!("Schedule of node {node}, {}", window_label(g.window_ms)),
        );
        out.push(super::chart::rows::write(dir, stem, fmt, &g.chart(title))?);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cols(csv: &str) -> Columns {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("schedule_n.csv");
        std::fs::write(&p, csv).unwrap();
        Columns::read_with_text(&p, &SCHEDULE_TEXT)
            .unwrap()
            .unwrap()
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
        let g = Gantt::from_columns(&c, (0.0, 100.0), None).unwrap();
        assert_eq!(g.rows, ["net_rx", "lo"]);
        assert_eq!(g.bars, [(1, 0.0, 1.0), (0, 1.0, 1.5), (1, 1.5, 4.0)]);
        assert_eq!(g.releases, [(1, 0.0)]);
        assert_eq!(g.preemptions, [(1, 1.0)]);
        assert_eq!(g.misses, [(1, 3.0)]);
        // Preempted at 1 ms, resumed at 1.5 ms: a wait in between; released and started at 0:
        // no wait. Without a configuration no deadline is known.
        assert_eq!(g.waits, [(1, 1.0, 1.5)]);
        assert!(g.deadlines.is_empty());
        // With the configuration: its rows in its order (an idle task too) and the deadline
        // release + D of the task that has one.
        let nt = NodeTasks {
            handlers: vec!["net_rx".into()],
            tasks: vec![("idle".into(), None), ("lo".into(), Some(3.0))],
        };
        let g = Gantt::from_columns(&c, (0.0, 100.0), Some(&nt)).unwrap();
        assert_eq!(g.rows, ["net_rx", "idle", "lo"]);
        assert_eq!(g.deadlines, [(2, 3.0)]);
        assert_eq!(g.misses, [(2, 3.0)]);
        assert_eq!(g.relative_ms, [None, None, Some(3.0)]);
        // A deadline inside the window of a job released before it is drawn.
        let g = Gantt::from_columns(&c, (2.0, 4.0), Some(&nt)).unwrap();
        assert_eq!(g.deadlines, [(2, 3.0)]);
        assert!(g.releases.is_empty());
        // A window [1.2, 2] ms: the handler clipped at its start, the resumed job at the end.
        let g = Gantt::from_columns(&c, (1.2, 2.0), None).unwrap();
        assert_eq!(g.bars, [(0, 1.2, 1.5), (1, 1.5, 2.0)]);
        assert!(g.releases.is_empty() && g.preemptions.is_empty() && g.misses.is_empty());
    }
}
