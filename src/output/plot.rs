//! Plots of a finished run directory (plotters; SVG by default, PNG as an option).
//!
//! Text uses the DejaVu Sans font bundled in the binary (`src/output/DejaVuSans.ttf`, Bitstream
//! Vera / DejaVu licence: free to redistribute), registered with plotters' `ab_glyph` backend,
//! so no system font or fontconfig is needed. Plots are drawn from the files of the run
//! directory only (`summary.json`, `trace.csv`, `samples.csv`, `packets.csv`), so
//! `kairos plot DIR` can redraw them at any time.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

static FONT: &[u8] = include_bytes!("DejaVuSans.ttf");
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

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
];

fn bounds(series: &[Series], bands: &[Band]) -> ((f64, f64), (f64, f64)) {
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
    if !x.0.is_finite() {
        x = (0.0, 1.0);
        y = (0.0, 1.0);
    }
    if x.1 <= x.0 {
        x.1 = x.0 + 1.0;
    }
    let pad = ((y.1 - y.0) * 0.05).max(1e-9);
    ((x.0, x.1), (y.0 - pad, y.1 + pad))
}

fn draw_chart<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    c: &Chart,
    bands: &[Band],
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let ((x0, x1), (y0, y1)) = bounds(&c.series, bands);
    let mut chart = ChartBuilder::on(&root)
        .caption(&c.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(&c.x_label)
        .y_desc(&c.y_label)
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(e)?;
    for b in bands {
        let color = PALETTE[b.series % PALETTE.len()];
        let mut poly: Vec<(f64, f64)> = b.points.iter().map(|&(x, _, hi)| (x, hi)).collect();
        poly.extend(b.points.iter().rev().map(|&(x, lo, _)| (x, lo)));
        chart
            .draw_series(std::iter::once(Polygon::new(poly, color.mix(0.2).filled())))
            .map_err(e)?;
    }
    for (i, s) in c.series.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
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
        chart
            .draw_series(LineSeries::new(pts, color.stroke_width(2)))
            .map_err(e)?
            .label(s.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
    }
    if c.series.len() > 1 {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(e)?;
    }
    root.present().map_err(e)?;
    Ok(())
}

/// Writes `chart` to `dir/name.{svg,png}`; returns the file name.
pub fn write_chart(dir: &Path, name: &str, fmt: Format, chart: &Chart) -> Result<String, String> {
    write_chart_with_bands(dir, name, fmt, chart, &[])
}

/// Writes `chart` with shaded `bands` drawn under its lines; returns the file name.
pub fn write_chart_with_bands(
    dir: &Path,
    name: &str,
    fmt: Format,
    chart: &Chart,
    bands: &[Band],
) -> Result<String, String> {
    register_font();
    let file = format!("{name}.{}", fmt.ext());
    let path = dir.join(&file);
    let size = (900, 500);
    match fmt {
        Format::Svg => draw_chart(
            SVGBackend::new(&path, size).into_drawing_area(),
            chart,
            bands,
        )?,
        Format::Png => draw_chart(
            BitMapBackend::new(&path, size).into_drawing_area(),
            chart,
            bands,
        )?,
    }
    Ok(file)
}

/// A CSV file read as named numeric columns (non-numeric cells become NaN).
pub struct Columns {
    /// Column name -> values.
    pub cols: BTreeMap<String, Vec<f64>>,
    /// Raw text cells for non-numeric columns.
    pub text: BTreeMap<String, Vec<String>>,
}

impl Columns {
    /// Reads `path`; `None` if it does not exist.
    pub fn read(path: &Path) -> Result<Option<Columns>, String> {
        if !path.exists() {
            return Ok(None);
        }
        let mut rdr =
            csv::Reader::from_path(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let headers: Vec<String> = rdr
            .headers()
            .map_err(|e| e.to_string())?
            .iter()
            .map(str::to_string)
            .collect();
        let mut cols: BTreeMap<String, Vec<f64>> =
            headers.iter().map(|h| (h.clone(), Vec::new())).collect();
        let mut text: BTreeMap<String, Vec<String>> =
            headers.iter().map(|h| (h.clone(), Vec::new())).collect();
        for rec in rdr.records() {
            let rec = rec.map_err(|e| format!("{}: {e}", path.display()))?;
            for (h, v) in headers.iter().zip(rec.iter()) {
                cols.get_mut(h)
                    .expect("header")
                    .push(v.parse().unwrap_or(f64::NAN));
                text.get_mut(h).expect("header").push(v.to_string());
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

/// Draws every plot that the files in `dir` allow; returns the files written.
pub fn draw_run(dir: &Path, fmt: Format) -> Result<Vec<String>, String> {
    if !dir.is_dir() {
        return Err(format!("{} is not a run directory", dir.display()));
    }
    if dir.join("runs.jsonl").exists() {
        return super::plot_sweep::draw_sweep(dir, fmt);
    }
    let mut written = Vec::new();
    let summary: serde_json::Value = match std::fs::read(dir.join("summary.json")) {
        Ok(b) => serde_json::from_slice(&b).map_err(|e| format!("summary.json: {e}"))?,
        Err(_) => serde_json::Value::Null,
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
    written.extend(super::plot_schedule::draw_schedules(dir, fmt)?);
    Ok(written)
}
