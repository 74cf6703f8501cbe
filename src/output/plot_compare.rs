//! `kairos plot --compare DIR1 DIR2 ... --out DIR`: overlays of finished runs of one kind, each
//! run a line named by its `simulation.description` (else its directory name).
//!
//! Figures (each only when every run has the data; `compare_` prefix, `.svg` or `.png`):
//!
//! | file | kinds | what |
//! | --- | --- | --- |
//! | `compare_trajectory` | pbasc | the focus joint's y (joint 2, or 1 for a 1-DOF arm), under them the first run's y_da |
//! | `compare_tracking_error` | pbasc | y − y_da of the focus joint |
//! | `compare_sampling_intervals` | pbasc | T_i against t_i (a step profile) |
//! | `compare_mac_delay_cdf` | runs over 802.11b | CDF of `delay_us` of the delivered packets: the loop's (flows 0, 1) in pbasc runs, every packet otherwise |
//! | `compare_loop_<name>_outputs` | control | each y_j of loop `<name>` |
//! | `compare_position` | oscillator | x(t) |
//!
//! `pbasc_nominal` against `fsp_nominal` is the paper's Fig. 3 (trajectories and intervals).
//!
//! The output directory is written like a run's ([`super::OutputDir`]: atomically, `--force`
//! only over a directory kairos wrote, never over `/`, `$HOME`, the current directory), and the
//! inputs are protected too: `--out` may be neither an input directory, nor an ancestor of
//! one, nor inside one. Its `manifest.json` lists every figure, so `--force` can replace it.

use std::path::{Path, PathBuf};

use super::chart::PlotError;
use super::chart::{
    Chart, Columns, Format, MAX_JSON_READ_BACK, Series, cdf_axes, description, read_run_file,
    write_chart, write_chart_with,
};
use super::safety::Guard;
use super::{OutputDir, json_bytes, sha256_hex};

/// Why a comparison failed. [`CompareError::is_input`] tells bad input (nothing was written)
/// from a failure while drawing or writing.
#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    /// Fewer than two directories.
    #[error("--compare needs at least two run directories")]
    TooFew,
    /// An input is not a directory.
    #[error("{}: not a directory", .0.display())]
    NotADirectory(PathBuf),
    /// An input is a sweep directory.
    #[error("{}: a sweep directory; --compare overlays run directories (kairos run)", .0.display())]
    SweepDirectory(PathBuf),
    /// An input has no `summary.json`.
    #[error("{}: not a kairos run directory (no summary.json)", .0.display())]
    NoSummary(PathBuf),
    /// An input's `summary.json` is not valid JSON.
    #[error("{}: {source}", .path.display())]
    BadSummary {
        /// The file.
        path: PathBuf,
        /// Why.
        source: serde_json::Error,
    },
    /// An input's `summary.json` has no `kind`.
    #[error("{}: summary.json has no `kind`", .0.display())]
    NoKind(PathBuf),
    /// An input's `trace.csv` or `samples.csv` cannot be read.
    #[error("{0}")]
    Unreadable(PlotError),
    /// The inputs are runs of different kinds.
    #[error(
        "--compare overlays runs of one kind: {} is kind = \"{first_kind}\", {} is kind = \"{other_kind}\"",
        .first.display(),
        .other.display()
    )]
    MixedKinds {
        /// The first input.
        first: PathBuf,
        /// Its kind.
        first_kind: String,
        /// The first input of another kind.
        other: PathBuf,
        /// That kind.
        other_kind: String,
    },
    /// `--out` is an input directory or an ancestor of one.
    #[error("{0}")]
    Refused(#[from] super::safety::Refused),
    /// `--out` is inside an input directory.
    #[error(
        "refusing to write {} inside {}: it is an input directory of --compare, which kairos never writes into (nothing was touched)",
        .out.display(),
        .input.display()
    )]
    InsideInput {
        /// `--out`.
        out: PathBuf,
        /// The input it is inside.
        input: PathBuf,
    },
    /// The runs share none of the files compared.
    #[error(
        "nothing to compare: the {kind} runs have no trace.csv, samples.csv or packets.csv in common"
    )]
    NothingInCommon {
        /// Their kind.
        kind: String,
    },
    /// The output directory could not be created, written or committed.
    #[error("{0}")]
    Output(#[from] super::OutputError),
    /// A figure could not be drawn.
    #[error("{0}")]
    Draw(PlotError),
    /// A figure just written could not be read back for the manifest.
    #[error("{file}: {source}")]
    ReadBack {
        /// The figure's file name.
        file: String,
        /// Why.
        source: std::io::Error,
    },
}

impl CompareError {
    /// Bad input or an output that may not be written, found before anything was drawn
    /// (the CLI's exit code 2); false for a failure while drawing or writing.
    pub fn is_input(&self) -> bool {
        match self {
            CompareError::Output(e) => e.is_input(),
            CompareError::Draw(_) | CompareError::ReadBack { .. } => false,
            _ => true,
        }
    }
}

/// One input run.
struct Run {
    dir: PathBuf,
    name: String,
    kind: String,
    summary: serde_json::Value,
    trace: Option<Columns>,
    samples: Option<Columns>,
}

impl Run {
    fn read(dir: &Path) -> Result<Run, CompareError> {
        if !dir.is_dir() {
            return Err(CompareError::NotADirectory(dir.to_path_buf()));
        }
        if dir.join("runs.jsonl").exists() {
            return Err(CompareError::SweepDirectory(dir.to_path_buf()));
        }
        let bytes = match read_run_file(&dir.join("summary.json"), MAX_JSON_READ_BACK) {
            Ok(Some(b)) => b,
            Ok(None) | Err(PlotError::Io { .. }) => {
                return Err(CompareError::NoSummary(dir.to_path_buf()));
            }
            Err(e) => return Err(CompareError::Unreadable(e)),
        };
        let summary: serde_json::Value =
            serde_json::from_slice(&bytes).map_err(|source| CompareError::BadSummary {
                path: dir.join("summary.json"),
                source,
            })?;
        let kind = summary["kind"].as_str().unwrap_or("").to_string();
        if kind.is_empty() {
            return Err(CompareError::NoKind(dir.to_path_buf()));
        }
        let name = description(dir).unwrap_or_else(|| dir_name(dir));
        let trace = Columns::read(&dir.join("trace.csv")).map_err(CompareError::Unreadable)?;
        let samples = Columns::read(&dir.join("samples.csv")).map_err(CompareError::Unreadable)?;
        Ok(Run {
            dir: dir.to_path_buf(),
            name,
            kind,
            summary,
            trace,
            samples,
        })
    }
}

/// The last component of `dir` (of its canonical form for `.` and `..`).
fn dir_name(dir: &Path) -> String {
    let canon = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf());
    canon
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| dir.display().to_string())
}

/// Refuses an `--out` that is an input directory, an ancestor of one (the guard) or inside one.
fn check_out(out: &Path, inputs: &[PathBuf]) -> Result<Guard, CompareError> {
    let mut guard = Guard::base();
    for d in inputs {
        guard.add(d, "an input directory of --compare");
    }
    guard.check(out)?;
    // The nearest existing ancestor of `out`, canonical: `out` would be created under it.
    let mut probe = out.to_path_buf();
    let anchor = loop {
        if let Ok(c) = std::fs::canonicalize(&probe) {
            break Some(c);
        }
        match probe.parent() {
            Some(p) if !p.as_os_str().is_empty() => probe = p.to_path_buf(),
            _ => break std::env::current_dir().ok(),
        }
    };
    if let Some(anchor) = anchor {
        for d in inputs {
            if let Ok(c) = std::fs::canonicalize(d)
                && anchor.starts_with(&c)
            {
                return Err(CompareError::InsideInput {
                    out: out.to_path_buf(),
                    input: d.to_path_buf(),
                });
            }
        }
    }
    Ok(guard)
}

/// Draws the overlays of `dirs` into `out` (see the module doc); returns the files written.
pub fn compare(
    dirs: &[PathBuf],
    out: &Path,
    force: bool,
    fmt: Format,
) -> Result<Vec<String>, CompareError> {
    if dirs.len() < 2 {
        return Err(CompareError::TooFew);
    }
    let mut runs = Vec::with_capacity(dirs.len());
    for d in dirs {
        runs.push(Run::read(d)?);
    }
    if let Some(other) = runs.iter().find(|r| r.kind != runs[0].kind) {
        return Err(CompareError::MixedKinds {
            first: runs[0].dir.clone(),
            first_kind: runs[0].kind.clone(),
            other: other.dir.clone(),
            other_kind: other.kind.clone(),
        });
    }
    // Two runs with the same description are told apart by their directory.
    let names: Vec<String> = runs.iter().map(|r| r.name.clone()).collect();
    for (i, r) in runs.iter_mut().enumerate() {
        if names.iter().filter(|n| **n == names[i]).count() > 1 {
            r.name = format!("{} ({})", r.name, r.dir.display());
        }
    }
    let guard = check_out(out, dirs)?;
    let mut od = OutputDir::create(out, force, &guard)?;
    let files = draw(&runs, od.tmp_path(), fmt).map_err(CompareError::Draw)?;
    if files.is_empty() {
        return Err(CompareError::NothingInCommon {
            kind: runs[0].kind.clone(),
        });
    }
    let mut hashes = serde_json::Map::new();
    for f in &files {
        let bytes =
            std::fs::read(od.tmp_path().join(f)).map_err(|source| CompareError::ReadBack {
                file: f.clone(),
                source,
            })?;
        hashes.insert(f.clone(), sha256_hex(&bytes).into());
        od.adopt(f);
    }
    let inputs: Vec<serde_json::Value> = runs
        .iter()
        .map(|r| serde_json::json!({ "dir": r.dir.display().to_string(), "name": r.name }))
        .collect();
    let manifest = serde_json::json!({
        "generator": super::safety::GENERATOR,
        "kairos_version": env!("CARGO_PKG_VERSION"),
        "git_revision": option_env!("KAIROS_GIT_REV").unwrap_or("unknown"),
        "compare": { "kind": runs[0].kind, "runs": inputs },
        "files_sha256": hashes,
    });
    od.write("manifest.json", &json_bytes(&manifest))?;
    od.commit()?;
    Ok(files)
}

/// One series per run, when every run has it.
fn per_run(
    runs: &[Run],
    f: impl Fn(&Run) -> Option<Vec<(f64, f64)>>,
    step: bool,
) -> Option<Vec<Series>> {
    runs.iter()
        .map(|r| {
            f(r).map(|points| Series {
                label: r.name.clone(),
                points,
                step,
            })
        })
        .collect()
}

fn title(what: &str) -> String {
    format!("{what}\ncomparison of runs")
}

fn draw(runs: &[Run], dir: &Path, fmt: Format) -> Result<Vec<String>, PlotError> {
    let mut out = Vec::new();
    let kind = runs[0].kind.as_str();
    match kind {
        "pbasc" => {
            let focus = |r: &Run| {
                if r.trace.as_ref().is_some_and(|t| t.get("y2").is_some()) {
                    2
                } else {
                    1
                }
            };
            let j = focus(&runs[0]);
            if let Some(mut series) =
                per_run(runs, |r| r.trace.as_ref()?.xy("t", &format!("y{j}")), false)
            {
                // The reference first, so that the runs' lines are drawn over it.
                if let Some(yda) = runs[0]
                    .trace
                    .as_ref()
                    .and_then(|t| t.xy("t", &format!("y_da{j}")))
                {
                    series.insert(
                        0,
                        Series {
                            label: format!("y_da{j} = y_d{j} + r_c{j} (first run)"),
                            points: yda,
                            step: false,
                        },
                    );
                }
                let chart = Chart {
                    title: title(&format!("Joint {j}: plant output y{j}")),
                    x_label: "t (s)".into(),
                    y_label: format!("y{j} (rad)"),
                    series,
                };
                out.push(write_chart(dir, "compare_trajectory", fmt, &chart)?);
            }
            if let Some(series) = per_run(
                runs,
                |r| {
                    let t = r.trace.as_ref()?;
                    let (tt, y, yda) = (
                        t.get("t")?,
                        t.get(&format!("y{j}"))?,
                        t.get(&format!("y_da{j}"))?,
                    );
                    Some(
                        tt.iter()
                            .zip(y.iter().zip(yda))
                            .map(|(&t, (&y, &a))| (t, y - a))
                            .collect(),
                    )
                },
                false,
            ) {
                let chart = Chart {
                    title: title(&format!("Joint {j}: tracking error y{j} - y_da{j}")),
                    x_label: "t (s)".into(),
                    y_label: format!("y{j} - y_da{j} (rad)"),
                    series,
                };
                out.push(write_chart(dir, "compare_tracking_error", fmt, &chart)?);
            }
            if let Some(series) =
                per_run(runs, |r| r.samples.as_ref()?.xy("t_s", "interval_s"), true)
            {
                let chart = Chart {
                    title: title("Sampling intervals T_i at the sampling instants t_i"),
                    x_label: "t_i (s)".into(),
                    y_label: "T_i (s)".into(),
                    series,
                };
                out.push(write_chart(dir, "compare_sampling_intervals", fmt, &chart)?);
            }
        }
        "oscillator" => {
            if let Some(series) = per_run(runs, |r| r.trace.as_ref()?.xy("t", "x_m"), false) {
                let chart = Chart {
                    title: title("Plant position x"),
                    x_label: "t (s)".into(),
                    y_label: "x (m)".into(),
                    series,
                };
                out.push(write_chart(dir, "compare_position", fmt, &chart)?);
            }
        }
        "control" => {
            let loops = |r: &Run| -> Vec<String> {
                r.summary["loops"]
                    .as_array()
                    .map(|a| {
                        a.iter()
                            .filter_map(|l| l["name"].as_str().map(str::to_string))
                            .collect()
                    })
                    .unwrap_or_default()
            };
            for name in loops(&runs[0]) {
                let mut series = Vec::new();
                let mut complete = true;
                for r in runs {
                    let Some(t) = r.trace.as_ref() else {
                        complete = false;
                        break;
                    };
                    let ys: Vec<usize> = (1..)
                        .take_while(|j| t.get(&format!("{name}.y{j}")).is_some())
                        .collect();
                    if ys.is_empty() {
                        complete = false;
                        break;
                    }
                    for j in &ys {
                        let label = if ys.len() == 1 {
                            r.name.clone()
                        } else {
                            format!("y{j}: {}", r.name)
                        };
                        series.push(Series {
                            label,
                            points: t.xy("t", &format!("{name}.y{j}")).unwrap_or_default(),
                            step: false,
                        });
                    }
                }
                if complete {
                    let chart = Chart {
                        title: title(&format!("Loop {name}: outputs y")),
                        x_label: "t (s)".into(),
                        y_label: "y (plant units)".into(),
                        series,
                    };
                    out.push(write_chart(
                        dir,
                        &format!("compare_loop_{name}_outputs"),
                        fmt,
                        &chart,
                    )?);
                }
            }
        }
        _ => {}
    }
    // Delay CDFs of the runs that carry packets.csv (802.11b).
    let mut cdfs = Vec::new();
    for r in runs {
        let Some(pk) = Columns::read_with_text(&r.dir.join("packets.csv"), &["outcome"])? else {
            cdfs.clear();
            break;
        };
        let (Some(delay), Some(flow)) = (pk.get("delay_us"), pk.get("flow")) else {
            cdfs.clear();
            break;
        };
        let outcome = pk.text.get("outcome").cloned().unwrap_or_default();
        let mut v: Vec<f64> = delay
            .iter()
            .zip(flow)
            .enumerate()
            .filter(|(k, (d, f))| {
                outcome.get(*k).is_none_or(|o| o == "delivered")
                    && d.is_finite()
                    && **d > 0.0
                    && (kind != "pbasc" || **f < 2.0)
            })
            .map(|(_, (d, _))| d / 1000.0)
            .collect();
        if v.is_empty() {
            cdfs.clear();
            break;
        }
        v.sort_by(f64::total_cmp);
        let n = v.len() as f64;
        cdfs.push(Series {
            label: format!("{} ({} packets)", r.name, v.len()),
            points: v
                .iter()
                .enumerate()
                .map(|(i, &x)| (x.log10(), (i + 1) as f64 / n))
                .collect(),
            step: true,
        });
    }
    if cdfs.len() == runs.len()
        && let Some((series, axes)) = cdf_axes(cdfs)
    {
        let what = if kind == "pbasc" {
            "MAC delay of the loop's delivered packets (CDF)"
        } else {
            "MAC delay of delivered packets (CDF)"
        };
        let chart = Chart {
            title: title(what),
            x_label: "delay (ms, log scale)".into(),
            y_label: "fraction of packets".into(),
            series,
        };
        out.push(write_chart_with(
            dir,
            "compare_mac_delay_cdf",
            fmt,
            &chart,
            &[],
            &axes,
        )?);
    }
    Ok(out)
}
