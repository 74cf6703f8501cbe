//! The chart toolkit every plot is drawn with (plotters; SVG by default, PNG as an option): the
//! image [`Format`], line, point and bar charts over a shared x axis with legends, bands and
//! explicit ticks ([`Chart`], [`write_chart_with`]), tick labels ([`TickFormat`], [`log_ticks`],
//! [`cdf_axes`]), the palette, titles with the run's description under them ([`title_for`],
//! `draw_titles`), CSV columns ([`Columns`]), and in [`rows`] the row charts over a time
//! window (schedules, the channel timeline). It knows no kind of run: the plot modules
//! (`plot_*.rs`) decide what to draw and import only this.
//!
//! Text uses the DejaVu Sans font bundled in the binary (`src/output/DejaVuSans.ttf`, Bitstream
//! Vera / DejaVu licence: free to redistribute), registered with plotters' `ab_glyph` backend,
//! so no system font or fontconfig is needed.

pub mod rows;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::prelude::*;

static FONT: &[u8] = include_bytes!("../DejaVuSans.ttf");
static REGISTER: Once = Once::new();

pub(crate) fn register_font() {
    REGISTER.call_once(|| {
        // Errors here only mean text is missing from plots; drawing goes on.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Image format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// Scalable vector graphics (default).
    Svg,
    /// Portable network graphics.
    Png,
}

impl Format {
    /// `"png"` or anything else (svg).
    pub fn parse(s: &str) -> Format {
        if s == "png" { Format::Png } else { Format::Svg }
    }
    fn ext(self) -> &'static str {
        match self {
            Format::Svg => "svg",
            Format::Png => "png",
        }
    }
}

/// One line of a chart.
pub struct Series {
    /// Legend label.
    pub label: String,
    /// Points (x, y).
    pub points: Vec<(f64, f64)>,
    /// Draw as a step function (value held until the next point).
    pub step: bool,
}

/// A chart with lines over a shared x axis.
pub struct Chart {
    /// Title.
    pub title: String,
    /// X axis label, with unit.
    pub x_label: String,
    /// Y axis label, with unit.
    pub y_label: String,
    /// The lines.
    pub series: Vec<Series>,
}

/// A shaded band around one series of a chart (e.g. a 95% confidence interval).
pub struct Band {
    /// Index of the series in [`Chart::series`] whose colour the band takes.
    pub series: usize,
    /// Points (x, lower, upper), in increasing x.
    pub points: Vec<(f64, f64, f64)>,
}

/// How the series of a chart are drawn.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Marks {
    /// Lines (or steps, per [`Series::step`]); bands shaded.
    #[default]
    Lines,
    /// A marker at each point; bands drawn as whiskers (error bars) at each point.
    Points,
    /// A bar from 0 to y at each point, 0.8 wide (x in category units).
    Bars,
}

/// Axis options beyond a plain linear chart.
#[derive(Clone, Debug, Default)]
pub struct Axes {
    /// Explicit x ticks `(position, label)`, replacing the automatic ones (categories, log
    /// decades). The x range then spans the ticks too.
    pub x_ticks: Option<Vec<(f64, String)>>,
    /// Fraction of the x range added on each side (0: the data touch the left and right edges).
    pub x_margin: f64,
    /// A fixed y range (e.g. `[-0.02, 1.02]` for a CDF).
    pub y_range: Option<(f64, f64)>,
    /// A fixed x range (e.g. `[-0.5, n - 0.5]` for n categories).
    pub x_range: Option<(f64, f64)>,
    /// How the series are drawn.
    pub marks: Marks,
}

/// Ten distinguishable colours (matplotlib's "tab10" order, blue, red, green first).
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
];

fn bounds(series: &[Series], bands: &[Band], axes: &Axes) -> ((f64, f64), (f64, f64)) {
    let mut x = (f64::INFINITY, f64::NEG_INFINITY);
    let mut y = (f64::INFINITY, f64::NEG_INFINITY);
    let band_pts = bands
        .iter()
        .flat_map(|b| b.points.iter().flat_map(|&(a, lo, hi)| [(a, lo), (a, hi)]));
    for (a, b) in series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .chain(band_pts)
    {
        if a.is_finite() && b.is_finite() {
            x = (x.0.min(a), x.1.max(a));
            y = (y.0.min(b), y.1.max(b));
        }
    }
    if let Some(t) = &axes.x_ticks {
        for &(a, _) in t {
            x = (x.0.min(a), x.1.max(a));
        }
    }
    if !x.0.is_finite() {
        x = (0.0, 1.0);
        y = (0.0, 1.0);
    }
    if axes.marks == Marks::Bars {
        // Bars start at 0, and are 0.8 wide around their x.
        y = (y.0.min(0.0), y.1.max(0.0));
        x = (x.0 - 0.5, x.1 + 0.5);
    }
    if x.1 <= x.0 {
        x = (x.0 - 0.5, x.1 + 0.5);
    }
    let xpad = (x.1 - x.0) * axes.x_margin;
    x = (x.0 - xpad, x.1 + xpad);
    if let Some(r) = axes.x_range {
        x = r;
    }
    if let Some(r) = axes.y_range {
        return (drawable(x), drawable(r));
    }
    let mag = y.0.abs().max(y.1.abs());
    let pad = if y.1 - y.0 <= mag * 1e-12 {
        // Constant to rounding (a periodic sampler's intervals): a flat line on a plain axis,
        // ±10 % around it, rather than its rounding noise blown up behind an offset.
        if mag > 0.0 { mag * 0.1 } else { 1.0 }
    } else {
        // Else 5 % margins, and never narrower than the values' own precision allows.
        ((y.1 - y.0) * 0.05).max(mag * 1e-9).max(1e-12)
    };
    let lo = if axes.marks == Marks::Bars && y.0 >= 0.0 {
        0.0
    } else {
        y.0 - pad
    };
    (drawable(x), drawable((lo, y.1 + pad)))
}

/// An axis range with a finite span, as plotters needs to lay out its ticks (on an infinite
/// span its search for a tick spacing never ends). A range is kept as it is unless its span
/// overflows: values near ±f64::MAX in one series (an unstable loop just before its state
/// overflows, or a crafted `trace.csv`), or a margin added to them. Such a range is cut to
/// ±f64::MAX / 2, and the points beyond it are clipped at the edge of the plot.
fn drawable((lo, hi): (f64, f64)) -> (f64, f64) {
    if (hi - lo).is_finite() {
        return (lo, hi);
    }
    const HALF: f64 = f64::MAX / 2.0;
    let (lo, hi) = (lo.max(-HALF), hi.min(HALF));
    if hi > lo && (hi - lo).is_finite() {
        (lo, hi)
    } else {
        (-HALF, HALF)
    }
}

/// How tick labels of an axis over `range` are printed: with `decimals` digits after the point
/// (trailing zeros removed), after subtracting `offset` when the range is tiny against the
/// values (a flat energy series near 1.03821 J): then the axis title names the offset.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TickFormat {
    /// Digits after the decimal point (before trimming zeros).
    pub decimals: usize,
    /// Subtracted from every value before printing (0: none).
    pub offset: f64,
}

impl TickFormat {
    /// The format for an axis over `[lo, hi]` with about 10 ticks: enough digits that adjacent
    /// ticks differ (a flat series near 1.038 J over a range of 2e-9 J gets ten decimals), and
    /// an offset when the labels would need more than 12 significant digits.
    pub fn for_range(lo: f64, hi: f64) -> TickFormat {
        let range = (hi - lo).abs();
        let mag = lo.abs().max(hi.abs());
        if range.is_nan() || range <= 0.0 || !range.is_finite() {
            return TickFormat {
                decimals: 3,
                offset: 0.0,
            };
        }
        let step = range / 10.0;
        let decimals = (-(step.log10().floor()) + 1.0).clamp(0.0, 17.0) as usize;
        let int_digits = if mag >= 1.0 {
            mag.log10().floor() as i64 + 1
        } else {
            0
        };
        let offset = if int_digits + decimals as i64 > 12 {
            // A round value near the middle: the digits that do not change.
            let unit = 10f64.powf(range.log10().ceil() + 1.0);
            ((lo + hi) / 2.0 / unit).round() * unit
        } else {
            0.0
        };
        TickFormat { decimals, offset }
    }

    /// The width in characters of the longest label over `[lo, hi]`.
    pub fn width(&self, lo: f64, hi: f64) -> usize {
        self.label(lo).len().max(self.label(hi).len())
    }

    /// The label of tick value `v`.
    pub fn label(&self, v: f64) -> String {
        let x = v - self.offset;
        if x.abs() >= 1e6 {
            // 1.4e8, not 140000000.
            let mut m = format!("{x:.3e}");
            if let Some((mant, exp)) = m.clone().split_once('e') {
                let mant = mant.trim_end_matches('0').trim_end_matches('.');
                m = format!("{mant}e{exp}");
            }
            return m;
        }
        let mut s = format!("{:.*}", self.decimals, x);
        if s.contains('.') {
            while s.ends_with('0') {
                s.pop();
            }
            if s.ends_with('.') {
                s.pop();
            }
        }
        if s == "-0" {
            s = "0".into();
        }
        s
    }

    /// The axis title `desc` with the offset, if any: `E (J), offset 1.038`.
    pub fn title(&self, desc: &str) -> String {
        if self.offset == 0.0 {
            desc.to_string()
        } else {
            let o = TickFormat {
                decimals: self.decimals.saturating_sub(2),
                offset: 0.0,
            }
            .label(self.offset);
            format!("{desc}, minus {o}")
        }
    }
}

/// Ticks for a log10 axis over `[lo, hi]` (values in log10 units): at 1, 2 and 5 times each
/// power of ten inside the range (only the powers of ten when the range spans more than three
/// decades), labelled with the value itself.
pub fn log_ticks(lo: f64, hi: f64) -> Vec<(f64, String)> {
    let mut out = Vec::new();
    if !(lo.is_finite() && hi.is_finite()) || hi < lo {
        return out;
    }
    let mults: &[f64] = if hi - lo > 3.0 {
        &[1.0]
    } else {
        &[1.0, 2.0, 5.0]
    };
    let (a, b) = (lo.floor() as i32, hi.ceil() as i32);
    for e in a..=b {
        for &m in mults {
            let v = m * 10f64.powi(e);
            let l = v.log10();
            if l >= lo - 1e-9 && l <= hi + 1e-9 {
                let text = if e >= 0 {
                    format!("{v:.0}")
                } else {
                    format!("{:.*}", (-e) as usize, v)
                };
                out.push((l, text));
            }
        }
    }
    out
}

/// Log-axis ticks and margins for CDF series whose x values are log10 of the quantity.
pub fn cdf_axes(series: Vec<Series>) -> Option<(Vec<Series>, Axes)> {
    let xs = series.iter().flat_map(|s| s.points.iter().map(|p| p.0));
    let (lo, hi) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |a, x| {
        (a.0.min(x), a.1.max(x))
    });
    if !lo.is_finite() {
        return None;
    }
    // At least one decade wide, so that the axis has ticks to read.
    let (lo, hi) = if hi - lo < 1.0 {
        let m = (lo + hi) / 2.0;
        (m - 0.5, m + 0.5)
    } else {
        (lo, hi)
    };
    let axes = Axes {
        x_ticks: Some(log_ticks(lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))),
        x_margin: 0.05,
        y_range: Some((-0.03, 1.03)),
        ..Axes::default()
    };
    Some((series, axes))
}

/// A point (x, y) in data coordinates.
type Point = (f64, f64);

/// The points of a series as drawn: a step series gets its vertical risers (the value is held
/// until the next point, then jumps), and consecutive points that fall on the same pixel are
/// merged (they draw nothing, and a run of them breaks the PNG rasteriser's wide strokes).
fn drawn_points(s: &Series, px: &dyn Fn(&Point) -> (i32, i32)) -> Vec<Point> {
    let pts: Vec<(f64, f64)> = if s.step {
        let mut v = Vec::with_capacity(s.points.len() * 2);
        for w in s.points.windows(2) {
            v.push(w[0]);
            v.push((w[1].0, w[0].1));
        }
        if let Some(&last) = s.points.last() {
            v.push(last);
        }
        v
    } else {
        s.points.clone()
    };
    let mut out: Vec<(f64, f64)> = Vec::with_capacity(pts.len());
    let mut last_px = None;
    for p in pts {
        if !(p.0.is_finite() && p.1.is_finite()) {
            continue;
        }
        let q = px(&p);
        if Some(q) != last_px {
            out.push(p);
            last_px = Some(q);
        }
    }
    out
}

/// Why a figure could not be drawn, or an input it is drawn from could not be read.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The drawing backend failed. Kept as the backend's message: the drawing functions are
    /// generic over the backend, and each backend has its own error type (SVG: an I/O error,
    /// PNG: the bitmap encoder's).
    #[error("{0}")]
    Draw(String),
    /// A CSV input could not be opened or a record of it read.
    #[error("{}: {source}", .path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// Why.
        source: csv::Error,
    },
    /// The header line of a CSV input could not be read.
    #[error("{}: {source}", .path.display())]
    CsvHeader {
        /// The file.
        path: PathBuf,
        /// Why.
        source: csv::Error,
    },
    /// A file of the directory is there but is not a regular file (a directory, device, FIFO
    /// or socket): a FIFO would block the read, a device such as `/dev/zero` never ends.
    #[error(
        "{}: not a regular file (a directory, device, FIFO or socket); kairos reads back only the regular files it wrote",
        .0.display()
    )]
    NotRegular(PathBuf),
    /// A file of the directory is larger than kairos would read back for it.
    #[error(
        "{}: {size} bytes, more than the {limit} bytes kairos reads back for this file (docs/limits.md)",
        .path.display()
    )]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its size (or the bytes read before stopping).
        size: u64,
        /// The limit.
        limit: u64,
    },
    /// A JSON input is not valid JSON.
    #[error("{}: {source}", .path.display())]
    Json {
        /// The file (as named in the message: relative to the run directory, or in full).
        path: PathBuf,
        /// Why.
        source: serde_json::Error,
    },
    /// A file or directory could not be read or created.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A sweep's aggregate file is missing or unreadable (a shard holds none).
    #[error(
        "{}: {source} (a shard directory has no aggregates: run `kairos merge` first)",
        .path.display()
    )]
    NoAggregates {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The directory to draw is not a directory.
    #[error("{} is not a run directory", .0.display())]
    NotARunDir(PathBuf),
}

impl PlotError {
    /// Whether the error is in the directory's files (unreadable, malformed, not a regular
    /// file, too large), so bad input, rather than a failure to draw or write.
    pub fn is_input(&self) -> bool {
        matches!(
            self,
            PlotError::Csv { .. }
                | PlotError::CsvHeader { .. }
                | PlotError::Json { .. }
                | PlotError::NotRegular(_)
                | PlotError::TooLarge { .. }
                | PlotError::NoAggregates { .. }
                | PlotError::NotARunDir(_)
        )
    }
}

/// Opens `path`, a file of a run or sweep directory read back to draw figures or the report,
/// with its length: `None` if nothing is there; anything but a regular file is refused
/// ([`crate::scenario::open_regular_file`]).
pub(crate) fn open_run_file(path: &Path) -> Result<Option<(std::fs::File, u64)>, PlotError> {
    use crate::scenario::{OpenError, open_regular_file};
    match open_regular_file(path) {
        Ok(f) => Ok(Some(f)),
        Err(OpenError::Io(e)) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(OpenError::Io(source)) => Err(PlotError::Io {
            path: path.to_path_buf(),
            source,
        }),
        Err(OpenError::NotRegular) => Err(PlotError::NotRegular(path.to_path_buf())),
    }
}

/// The most `kairos plot` reads back of a run's `summary.json` or a sweep's `sweep.json` /
/// `aggregate.json` (1 GiB: a sweep of 100 000 grid points writes about 500 MB of
/// aggregates).
pub const MAX_JSON_READ_BACK: u64 = 1 << 30;

/// The most read back of a `scenario.resolved.toml` (64 MiB; the scenario file itself is at
/// most 16 MiB, and its templates expanded stay well below this).
pub const MAX_TOML_READ_BACK: u64 = 64 << 20;

/// `scenario.resolved.toml` of `dir` as text, if it is there, a regular file of at most
/// [`MAX_TOML_READ_BACK`] bytes and UTF-8; `None` otherwise (what is read from it only
/// labels or sizes a figure, and a figure is drawn without it).
pub(crate) fn resolved_toml(dir: &Path) -> Option<String> {
    read_run_file(&dir.join("scenario.resolved.toml"), MAX_TOML_READ_BACK)
        .ok()
        .flatten()
        .and_then(|b| String::from_utf8(b).ok())
}

/// Reads `path` whole as [`open_run_file`] opens it, at most `limit` bytes: `None` if
/// nothing is there.
pub(crate) fn read_run_file(path: &Path, limit: u64) -> Result<Option<Vec<u8>>, PlotError> {
    use std::io::Read;
    let Some((file, len)) = open_run_file(path)? else {
        return Ok(None);
    };
    let too_large = |size| PlotError::TooLarge {
        path: path.to_path_buf(),
        size,
        limit,
    };
    if len > limit {
        return Err(too_large(len));
    }
    let mut bytes = Vec::with_capacity(usize::try_from(len).unwrap_or(0));
    file.take(limit.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(|source| PlotError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    if bytes.len() as u64 > limit {
        return Err(too_large(bytes.len() as u64));
    }
    Ok(Some(bytes))
}

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for PlotError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        PlotError::Draw(e.to_string())
    }
}

/// Width in pixels of the legend column for `labels` (DejaVu Sans 13 px: about 7.5 px a
/// character, plus the colour sample).
fn legend_width(labels: &[&str]) -> u32 {
    let chars = labels.iter().map(|l| l.chars().count()).max().unwrap_or(0);
    (chars as f64 * 7.5 + 48.0).clamp(80.0, 420.0) as u32
}

/// Draws a chart's title (20 px) centred at the top of `area` and, under it, its subtitle
/// (14 px, grey; the run's description) if any. Shared by every chart kind.
pub(crate) fn draw_titles<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    subtitle: Option<&str>,
) -> Result<(), PlotError>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| PlotError::from(e);
    let (w, _) = area.dim_in_pixel();
    let centre = plotters::style::text_anchor::Pos::new(
        plotters::style::text_anchor::HPos::Center,
        plotters::style::text_anchor::VPos::Top,
    );
    let tx = (w / 2) as i32;
    area.draw(&Text::new(
        title.to_string(),
        (tx, 8),
        TextStyle::from(("sans-serif", 20).into_font())
            .color(&BLACK)
            .pos(centre),
    ))
    .map_err(e)?;
    if let Some(sub) = subtitle {
        area.draw(&Text::new(
            sub.to_string(),
            (tx, 32),
            TextStyle::from(("sans-serif", 14).into_font())
                .color(&RGBColor(90, 90, 90))
                .pos(centre),
        ))
        .map_err(e)?;
    }
    Ok(())
}

fn draw_chart<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    c: &Chart,
    bands: &[Band],
    axes: &Axes,
    png: bool,
) -> Result<(), PlotError>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| PlotError::from(e);
    root.fill(&WHITE).map_err(e)?;
    let ((x0, x1), (y0, y1)) = bounds(&c.series, bands, axes);
    let legend = c.series.len() > 1;
    let (w, _) = root.dim_in_pixel();
    let labels: Vec<&str> = c.series.iter().map(|s| s.label.as_str()).collect();
    let lw = if legend { legend_width(&labels) } else { 0 };
    // The title, and under it the second line of `c.title` if any (the run's description).
    let (title, subtitle) = match c.title.split_once('\n') {
        Some((a, b)) => (a, Some(b)),
        None => (c.title.as_str(), None),
    };
    let head = if subtitle.is_some() { 52 } else { 34 };
    let (top, body) = root.split_vertically(head);
    draw_titles(&top, title, subtitle)?;
    let (area, legend_area) = body.split_horizontally(w.saturating_sub(lw));
    let yf = TickFormat::for_range(y0, y1);
    let xf = TickFormat::for_range(x0, x1);
    let y_title = yf.title(&c.y_label);
    let x_title = if axes.x_ticks.is_some() {
        c.x_label.clone()
    } else {
        xf.title(&c.x_label)
    };
    let mut chart = ChartBuilder::on(&area)
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size((yf.width(y0, y1) as f64 * 7.5 + 34.0).max(56.0) as u32)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(e)?;
    let yfmt = |v: &f64| yf.label(*v);
    let xfmt = |v: &f64| xf.label(*v);
    {
        let mut mesh = chart.configure_mesh();
        mesh.x_desc(&x_title)
            .y_desc(&y_title)
            .label_style(("sans-serif", 13))
            .y_label_formatter(&yfmt)
            .x_label_formatter(&xfmt);
        if axes.x_ticks.is_some() {
            mesh.x_labels(0).disable_x_mesh();
        }
        mesh.draw().map_err(e)?;
    }
    if let Some(ticks) = &axes.x_ticks {
        // Grid line, tick mark and label at each given position.
        let grid = RGBColor(220, 220, 220);
        for (x, _) in ticks {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(*x, y0), (*x, y1)],
                    grid.stroke_width(1),
                )))
                .map_err(e)?;
        }
        let style = TextStyle::from(("sans-serif", 13).into_font())
            .color(&BLACK)
            .pos(plotters::style::text_anchor::Pos::new(
                plotters::style::text_anchor::HPos::Center,
                plotters::style::text_anchor::VPos::Top,
            ));
        for (x, label) in ticks {
            // Backend coordinates are those of the whole image, whose origin `root` shares.
            let (px, py) = chart.backend_coord(&(*x, y0));
            root.draw(&PathElement::new(
                vec![(px, py), (px, py + 5)],
                BLACK.stroke_width(1),
            ))
            .map_err(e)?;
            root.draw(&Text::new(label.clone(), (px, py + 7), style.clone()))
                .map_err(e)?;
        }
    }
    let n = c.series.len().max(1);
    match axes.marks {
        Marks::Lines => {
            for b in bands {
                let color = PALETTE[b.series % PALETTE.len()];
                let mut poly: Vec<(f64, f64)> =
                    b.points.iter().map(|&(x, _, hi)| (x, hi)).collect();
                poly.extend(b.points.iter().rev().map(|&(x, lo, _)| (x, lo)));
                chart
                    .draw_series(std::iter::once(Polygon::new(poly, color.mix(0.2).filled())))
                    .map_err(e)?;
            }
            for (i, s) in c.series.iter().enumerate() {
                let color = PALETTE[i % PALETTE.len()];
                let pts = drawn_points(s, &|p| chart.backend_coord(p));
                if png {
                    // The bitmap backend fills a wide stroke as one polygon, which loses
                    // steep and doubling-back parts of a long path; segments one by one
                    // draw every part.
                    chart
                        .draw_series(
                            pts.windows(2)
                                .map(|w| PathElement::new(vec![w[0], w[1]], color.stroke_width(2))),
                        )
                        .map_err(e)?;
                } else {
                    chart
                        .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                        .map_err(e)?;
                }
            }
        }
        Marks::Points => {
            for b in bands {
                let color = PALETTE[b.series % PALETTE.len()];
                let dx = (x1 - x0) * 0.006;
                for &(x, lo, hi) in &b.points {
                    let whisker = vec![
                        PathElement::new(vec![(x, lo), (x, hi)], color.stroke_width(2)),
                        PathElement::new(vec![(x - dx, lo), (x + dx, lo)], color.stroke_width(2)),
                        PathElement::new(vec![(x - dx, hi), (x + dx, hi)], color.stroke_width(2)),
                    ];
                    chart.draw_series(whisker).map_err(e)?;
                }
            }
            for (i, s) in c.series.iter().enumerate() {
                let color = PALETTE[i % PALETTE.len()];
                chart
                    .draw_series(
                        s.points
                            .iter()
                            .filter(|p| p.0.is_finite() && p.1.is_finite())
                            .map(|&p| Circle::new(p, 4, color.filled())),
                    )
                    .map_err(e)?;
            }
        }
        Marks::Bars => {
            for (i, s) in c.series.iter().enumerate() {
                let color = PALETTE[i % PALETTE.len()];
                let bw = 0.8 / n as f64;
                let off = (i as f64 - (n as f64 - 1.0) / 2.0) * bw;
                chart
                    .draw_series(s.points.iter().filter(|p| p.1.is_finite()).map(|&(x, y)| {
                        Rectangle::new(
                            [(x + off - bw / 2.0, 0.0), (x + off + bw / 2.0, y)],
                            color.filled(),
                        )
                    }))
                    .map_err(e)?;
            }
        }
    }
    if legend {
        // One row per series to the right of the plot, where it covers no data.
        let style = TextStyle::from(("sans-serif", 13).into_font()).color(&BLACK);
        for (i, s) in c.series.iter().enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            let y = 20 + 20 * i as i32;
            if y > 430 {
                break;
            }
            match axes.marks {
                Marks::Lines => legend_area
                    .draw(&PathElement::new(
                        vec![(6, y), (30, y)],
                        color.stroke_width(2),
                    ))
                    .map_err(e)?,
                Marks::Points => legend_area
                    .draw(&Circle::new((18, y), 4, color.filled()))
                    .map_err(e)?,
                Marks::Bars => legend_area
                    .draw(&Rectangle::new([(8, y - 5), (28, y + 5)], color.filled()))
                    .map_err(e)?,
            }
            legend_area
                .draw(&Text::new(s.label.clone(), (36, y - 7), style.clone()))
                .map_err(e)?;
        }
    }
    root.present().map_err(e)?;
    Ok(())
}

/// Writes `chart` to `dir/name.{svg,png}`; returns the file name.
pub fn write_chart(
    dir: &Path,
    name: &str,
    fmt: Format,
    chart: &Chart,
) -> Result<String, PlotError> {
    write_chart_with(dir, name, fmt, chart, &[], &Axes::default())
}

/// Writes `chart` with shaded `bands` drawn under its lines; returns the file name.
pub fn write_chart_with_bands(
    dir: &Path,
    name: &str,
    fmt: Format,
    chart: &Chart,
    bands: &[Band],
) -> Result<String, PlotError> {
    write_chart_with(dir, name, fmt, chart, bands, &Axes::default())
}

/// Writes `chart` with `bands` and the axis options `axes`; returns the file name.
pub fn write_chart_with(
    dir: &Path,
    name: &str,
    fmt: Format,
    chart: &Chart,
    bands: &[Band],
    axes: &Axes,
) -> Result<String, PlotError> {
    register_font();
    let file = format!("{name}.{}", fmt.ext());
    let path = dir.join(&file);
    let labels: Vec<&str> = chart.series.iter().map(|s| s.label.as_str()).collect();
    let lw = if chart.series.len() > 1 {
        legend_width(&labels)
    } else {
        0
    };
    let size = (900 + lw, 500);
    match fmt {
        Format::Svg => draw_chart(
            SVGBackend::new(&path, size).into_drawing_area(),
            chart,
            bands,
            axes,
            false,
        )?,
        Format::Png => draw_chart(
            BitMapBackend::new(&path, size).into_drawing_area(),
            chart,
            bands,
            axes,
            true,
        )?,
    }
    Ok(file)
}

/// A chart title: `what`, and under it the scenario's description when the run has one
/// (`simulation.description` of `scenario.resolved.toml` in `dir`).
pub fn title_for(dir: &Path, what: &str) -> String {
    match description(dir) {
        Some(d) => format!("{what}\n{d}"),
        None => what.to_string(),
    }
}

/// `simulation.description` of the run or sweep in `dir` (`scenario.resolved.toml`), if set
/// and not empty.
pub fn description(dir: &Path) -> Option<String> {
    let text = resolved_toml(dir)?;
    let t: toml::Table = toml::from_str(&text).ok()?;
    let d = t.get("simulation")?.get("description")?.as_str()?.trim();
    (!d.is_empty()).then(|| d.replace('\n', " "))
}

/// A CSV file read as named numeric columns (non-numeric cells become NaN), and the text of
/// the columns asked for as text.
pub struct Columns {
    /// Column name -> values.
    pub cols: BTreeMap<String, Vec<f64>>,
    /// Raw text cells of the columns read as text ([`Columns::read_with_text`]).
    pub text: BTreeMap<String, Vec<String>>,
}

impl Columns {
    /// Reads `path` as numbers; `None` if it does not exist.
    pub fn read(path: &Path) -> Result<Option<Columns>, PlotError> {
        Self::read_with_text(path, &[])
    }

    /// Reads `path`, keeping the text of the columns named in `text` as well (the others only
    /// as numbers: a cell's text would take several times the memory of its f64, and a
    /// trace of 10 million rows is plotted too); `None` if it does not exist.
    pub fn read_with_text(path: &Path, text: &[&str]) -> Result<Option<Columns>, PlotError> {
        let Some((file, _)) = open_run_file(path)? else {
            return Ok(None);
        };
        let mut rdr = csv::Reader::from_reader(file);
        let headers: Vec<String> = rdr
            .headers()
            .map_err(|source| PlotError::CsvHeader {
                path: path.to_path_buf(),
                source,
            })?
            .iter()
            .map(str::to_string)
            .collect();
        let mut cols: BTreeMap<String, Vec<f64>> =
            headers.iter().map(|h| (h.clone(), Vec::new())).collect();
        let mut text: BTreeMap<String, Vec<String>> = headers
            .iter()
            .filter(|h| text.contains(&h.as_str()))
            .map(|h| (h.clone(), Vec::new()))
            .collect();
        for rec in rdr.records() {
            let rec = rec.map_err(|source| PlotError::Csv {
                path: path.to_path_buf(),
                source,
            })?;
            for (h, v) in headers.iter().zip(rec.iter()) {
                cols.get_mut(h)
                    .expect("header")
                    .push(v.parse().unwrap_or(f64::NAN));
                if let Some(t) = text.get_mut(h) {
                    t.push(v.to_string());
                }
            }
        }
        Ok(Some(Columns { cols, text }))
    }
    /// A column by name.
    pub fn get(&self, name: &str) -> Option<&[f64]> {
        self.cols.get(name).map(Vec::as_slice)
    }
    /// Pairs of two columns.
    pub fn xy(&self, x: &str, y: &str) -> Option<Vec<(f64, f64)>> {
        let (a, b) = (self.get(x)?, self.get(y)?);
        Some(a.iter().copied().zip(b.iter().copied()).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Axis ranges with a finite span are left as they are; one whose span overflows (values
    /// of ±1e308 with their margins) becomes the widest finite axis.
    #[test]
    fn an_axis_keeps_its_range_unless_its_span_overflows() {
        for r in [
            (0.0, 1.0),
            (-3.5, 2e300),
            (1e300, 1e300),
            (-f64::MAX / 2.0, f64::MAX / 2.0),
        ] {
            assert_eq!(drawable(r), r);
        }
        let half = f64::MAX / 2.0;
        assert_eq!(drawable((-1e308, 1e308)), (-half, half));
        assert_eq!(drawable((f64::NEG_INFINITY, 1.0)), (-half, 1.0));
        assert_eq!(drawable((1.0, f64::INFINITY)), (1.0, half));
        let series = vec![Series {
            label: "y".into(),
            points: vec![(0.0, 1e308), (1.0, -1e308), (2.0, f64::MAX)],
            step: false,
        }];
        let ((x0, x1), (y0, y1)) = bounds(&series, &[], &Axes::default());
        assert!((x1 - x0).is_finite() && x1 > x0, "{x0} {x1}");
        assert!((y1 - y0).is_finite() && y1 > y0, "{y0} {y1}");
    }
}
