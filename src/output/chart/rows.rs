//! A chart of rows over a time window: the common renderer of the schedule charts
//! (`schedule_<node>.svg`, rows are tasks and handlers) and of the 802.11b channel timeline
//! (`channel_timeline.svg`, rows are stations).
//!
//! Each row holds blocks (an interval, drawn full height, thin, or as a band over the whole
//! row behind the others) and marks (small shapes at an instant, at the bottom, middle or top
//! of the row). A legend right of the plot area names every colour and shape used, so a chart
//! reads without the docs. Times are in ms; blocks are clipped to the window by the caller and
//! drawn at least one pixel wide, so a 30 µs handler over a 100 ms window stays visible. The
//! window of a run is its `[outputs] schedule_window` ([`window_of`]).

use std::path::Path;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::{Format, PlotError, TickFormat};

/// How tall a block is drawn within its row.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Height {
    /// The main bar (the middle half of the row).
    Full,
    /// A thin bar through the middle (15 % of the row).
    Thin,
    /// The whole row, drawn before every other block (a background band).
    Band,
}

/// One interval on a row.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Block {
    /// Row index, 0 at the top.
    pub row: usize,
    /// Start (ms).
    pub from: f64,
    /// End (ms).
    pub to: f64,
    /// Fill colour.
    pub fill: RGBColor,
    /// Fill opacity (1: opaque).
    pub alpha: f64,
    /// An outline (2 px) around the block, if any.
    pub outline: Option<RGBColor>,
    /// Height within the row.
    pub height: Height,
}

/// The shape of a mark.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shape {
    /// A triangle pointing up, its base centred on the anchor (releases: on the row's bottom).
    Up,
    /// A triangle pointing down, its base centred on the anchor (deadlines: on the row's top).
    Down,
    /// A small diamond (preemptions).
    Diamond,
    /// A cross (deadline misses).
    Cross,
}

/// Where in its row a mark sits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Place {
    /// Bottom edge of the row.
    Bottom,
    /// Middle.
    Middle,
    /// Top edge of the row.
    Top,
}

/// A mark at an instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mark {
    /// Row index, 0 at the top.
    pub row: usize,
    /// Instant (ms).
    pub t: f64,
    /// Shape.
    pub shape: Shape,
    /// Colour.
    pub color: RGBColor,
    /// Where in the row.
    pub place: Place,
}

/// What a legend entry shows beside its label.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Swatch {
    /// A block of this colour and height (with an outline if given).
    Block(RGBColor, f64, Height, Option<RGBColor>),
    /// A mark.
    Mark(Shape, RGBColor),
}

/// A whole chart.
#[derive(Clone, Debug, PartialEq)]
pub struct RowChart {
    /// Title; a second line after `\n` (the run's description) is drawn smaller.
    pub title: String,
    /// Row names, top to bottom.
    pub rows: Vec<String>,
    /// The window drawn (ms).
    pub window_ms: (f64, f64),
    /// Blocks, drawn in order (bands first).
    pub blocks: Vec<Block>,
    /// Marks, drawn over the blocks in order.
    pub marks: Vec<Mark>,
    /// Legend entries, top to bottom.
    pub legend: Vec<(Swatch, String)>,
}

const ROW_PX: u32 = 56;

/// Writes `chart` as `<stem>.svg` or `<stem>.png` in `dir`; returns the file name.
pub fn write(dir: &Path, stem: &str, fmt: Format, chart: &RowChart) -> Result<String, PlotError> {
    let (file, png) = match fmt {
        Format::Svg => (format!("{stem}.svg"), false),
        Format::Png => (format!("{stem}.png"), true),
    };
    let path = dir.join(&file);
    let label_chars = chart
        .rows
        .iter()
        .map(|r| r.chars().count())
        .max()
        .unwrap_or(0);
    let legend_chars = chart
        .legend
        .iter()
        .map(|(_, l)| l.chars().count())
        .max()
        .unwrap_or(0);
    let label_w = (label_chars as f64 * 7.5 + 24.0).max(60.0) as u32;
    let legend_w = (legend_chars as f64 * 7.2 + 56.0).max(120.0) as u32;
    let rows = chart.rows.len().max(1) as u32;
    let head = if chart.title.contains('\n') { 56 } else { 38 };
    let body = (ROW_PX * rows + 60).max(24 * chart.legend.len() as u32 + 40);
    let size = (720 + label_w + legend_w, head + body);
    let layout = Layout {
        label_w,
        legend_w,
        head,
    };
    if png {
        draw(
            BitMapBackend::new(&path, size).into_drawing_area(),
            chart,
            &layout,
        )?;
    } else {
        draw(
            SVGBackend::new(&path, size).into_drawing_area(),
            chart,
            &layout,
        )?;
    }
    Ok(file)
}

struct Layout {
    label_w: u32,
    legend_w: u32,
    head: u32,
}

fn shape_points(shape: Shape) -> Vec<(i32, i32)> {
    match shape {
        Shape::Up => vec![(0, -10), (-5, 0), (5, 0)],
        Shape::Down => vec![(0, 10), (-5, 0), (5, 0)],
        Shape::Diamond => vec![(0, -5), (4, 0), (0, 5), (-4, 0)],
        Shape::Cross => Vec::new(),
    }
}

/// Draws `shape` with its anchor at pixel `(x, y)`.
fn draw_shape<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    shape: Shape,
    color: RGBColor,
    (x, y): (i32, i32),
) -> Result<(), PlotError>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| PlotError::from(e);
    if shape == Shape::Cross {
        for (a, b) in [((-5, -5), (5, 5)), ((-5, 5), (5, -5))] {
            area.draw(&PathElement::new(
                vec![(x + a.0, y + a.1), (x + b.0, y + b.1)],
                color.stroke_width(2),
            ))
            .map_err(e)?;
        }
        return Ok(());
    }
    let pts: Vec<(i32, i32)> = shape_points(shape)
        .into_iter()
        .map(|(dx, dy)| (x + dx, y + dy))
        .collect();
    area.draw(&Polygon::new(pts, color.filled())).map_err(e)
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    c: &RowChart,
    layout: &Layout,
) -> Result<(), PlotError>
where
    DB::ErrorType: 'static,
{
    super::register_font();
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| PlotError::from(e);
    root.fill(&WHITE).map_err(e)?;
    let (w, _) = root.dim_in_pixel();
    let (title, subtitle) = match c.title.split_once('\n') {
        Some((a, b)) => (a, Some(b)),
        None => (c.title.as_str(), None),
    };
    super::draw_titles(&root, title, subtitle)?;
    let (_, body) = root.split_vertically(layout.head);
    let (area, legend_area) = body.split_horizontally(w.saturating_sub(layout.legend_w));
    let n = c.rows.len().max(1);
    let nf = n as f64;
    let (x0, x1) = c.window_ms;
    let x1 = if x1 > x0 { x1 } else { x0 + 1.0 };
    let xf = TickFormat::for_range(x0, x1);
    let xfmt = |v: &f64| xf.label(*v);
    let mut chart = ChartBuilder::on(&area)
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(layout.label_w)
        .build_cartesian_2d(x0..x1, 0.0..nf)
        .map_err(e)?;
    chart
        .configure_mesh()
        .disable_y_mesh()
        .y_labels(0)
        .x_desc(xf.title("t (ms)"))
        .x_label_formatter(&xfmt)
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(e)?;
    // Row r spans y in [n - 1 - r, n - r]; a thin grey line separates rows.
    let bottom = |r: usize| nf - 1.0 - r as f64;
    let grey = RGBColor(210, 210, 210);
    for r in 1..n {
        let y = nf - r as f64;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(x0, y), (x1, y)],
                grey.stroke_width(1),
            )))
            .map_err(e)?;
    }
    // Row names, right-aligned left of the plot area.
    let right = Pos::new(HPos::Right, VPos::Center);
    for (r, name) in c.rows.iter().enumerate() {
        let (px, py) = chart.backend_coord(&(x0, bottom(r) + 0.5));
        root.draw(&Text::new(
            name.clone(),
            (px - 8, py),
            TextStyle::from(("sans-serif", 13).into_font())
                .color(&BLACK)
                .pos(right),
        ))
        .map_err(e)?;
    }
    // One pixel in data units: the narrowest block drawn.
    let (p0, _) = chart.backend_coord(&(x0, 0.0));
    let (p1, _) = chart.backend_coord(&(x1, 0.0));
    let px_ms = (x1 - x0) / f64::from((p1 - p0).max(1));
    let span = |h: Height| match h {
        Height::Full => (0.25, 0.75),
        Height::Thin => (0.425, 0.575),
        Height::Band => (0.0, 1.0),
    };
    let ordered = c
        .blocks
        .iter()
        .filter(|b| b.height == Height::Band)
        .chain(c.blocks.iter().filter(|b| b.height != Height::Band));
    for b in ordered {
        if b.row >= n {
            continue;
        }
        let (lo, hi) = span(b.height);
        let y = bottom(b.row);
        let to = b.to.max(b.from + px_ms);
        let corners = [(b.from, y + lo), (to, y + hi)];
        chart
            .draw_series(std::iter::once(Rectangle::new(
                corners,
                b.fill.mix(b.alpha).filled(),
            )))
            .map_err(e)?;
        if let Some(o) = b.outline {
            chart
                .draw_series(std::iter::once(Rectangle::new(corners, o.stroke_width(2))))
                .map_err(e)?;
        }
    }
    for m in &c.marks {
        if m.row >= n || m.t < x0 || m.t > x1 {
            continue;
        }
        let y = bottom(m.row)
            + match m.place {
                Place::Bottom => 0.0,
                Place::Middle => 0.5,
                Place::Top => 1.0,
            };
        let p = chart.backend_coord(&(m.t, y));
        draw_shape(&root, m.shape, m.color, p)?;
    }
    // The legend: a swatch and a label per entry.
    let left = Pos::new(HPos::Left, VPos::Center);
    for (i, (swatch, label)) in c.legend.iter().enumerate() {
        let y = 24 + 24 * i as i32;
        match *swatch {
            Swatch::Block(color, alpha, h, outline) => {
                let (dy0, dy1) = match h {
                    Height::Full => (-7, 7),
                    Height::Thin => (-2, 2),
                    Height::Band => (-10, 10),
                };
                legend_area
                    .draw(&Rectangle::new(
                        [(8, y + dy0), (34, y + dy1)],
                        color.mix(alpha).filled(),
                    ))
                    .map_err(e)?;
                if let Some(o) = outline {
                    legend_area
                        .draw(&Rectangle::new(
                            [(8, y + dy0), (34, y + dy1)],
                            o.stroke_width(2),
                        ))
                        .map_err(e)?;
                }
            }
            Swatch::Mark(shape, color) => {
                let anchor = match shape {
                    Shape::Up => (21, y + 5),
                    Shape::Down => (21, y - 5),
                    _ => (21, y),
                };
                draw_shape(&legend_area, shape, color, anchor)?;
            }
        }
        legend_area
            .draw(&Text::new(
                label.clone(),
                (42, y),
                TextStyle::from(("sans-serif", 13).into_font())
                    .color(&BLACK)
                    .pos(left),
            ))
            .map_err(e)?;
    }
    root.present().map_err(e)?;
    Ok(())
}

/// The chart window of the run in `dir` (ms): `[outputs] schedule_window` of its
/// `scenario.resolved.toml`, else the first 100 ms, cut to the run's duration.
pub fn window_of(dir: &Path) -> (f64, f64) {
    let toml: Option<toml::Table> = super::resolved_toml(dir).and_then(|t| toml::from_str(&t).ok());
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

/// The window as the charts' titles print it: `t = 0 to 100 ms`.
pub fn window_label((a, b): (f64, f64)) -> String {
    let f = TickFormat::for_range(a, b);
    format!("t = {} to {} ms", f.label(a), f.label(b))
}
