//! `report.html`: one self-contained page per run or sweep directory (`docs/outputs.md`,
//! "report.html").
//!
//! The page holds the scenario's description, the headline table of the kind (the metrics
//! [`super::plot_sweep::headline`] names; a sweep's with their means and 95 % confidence
//! intervals and its grid), every figure the directory holds (SVG text inlined, PNG as a base64
//! `data:` URI, each captioned with its file name) and the provenance of `manifest.json`
//! (version, seed, SHA-256 of every file). It loads nothing: no script, no stylesheet or font
//! link, no remote image; one inline `<style>` element. Every text taken from the scenario or
//! the files is HTML-escaped.
//!
//! It is written after the plots and after `manifest.json`, whose hashes it quotes, so it is not
//! itself listed in `files_sha256` (like the plots). Its bytes depend only on the directory's
//! other files: the same scenario and seed give the same report.

use std::fmt::Write as _;
use std::path::Path;

use serde_json::Value;

/// The file name.
pub const REPORT: &str = "report.html";

/// `s` with `&`, `<`, `>`, `"` and `'` replaced by character references.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// Standard base64 (RFC 4648, with padding).
pub fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

/// Flattens the numeric leaves of a JSON value into dotted names (array elements by their
/// 0-based index), as sweeps name their metrics.
fn leaves(prefix: &str, v: &Value, out: &mut Vec<(String, Value)>) {
    let join = |k: &str| {
        if prefix.is_empty() {
            k.to_string()
        } else {
            format!("{prefix}.{k}")
        }
    };
    match v {
        Value::Number(_) => out.push((prefix.to_string(), v.clone())),
        Value::Object(m) => m.iter().for_each(|(k, x)| leaves(&join(k), x, out)),
        Value::Array(a) => a
            .iter()
            .enumerate()
            .for_each(|(i, x)| leaves(&join(&i.to_string()), x, out)),
        _ => {}
    }
}

fn read_json(dir: &Path, name: &str) -> Value {
    super::chart::read_run_file(&dir.join(name), super::chart::MAX_JSON_READ_BACK)
        .ok()
        .flatten()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .unwrap_or(Value::Null)
}

/// A number as the table prints it: integers as such, other values with 6 significant digits.
fn num(v: &Value) -> String {
    match v {
        Value::Number(n) if n.is_u64() || n.is_i64() => n.to_string(),
        Value::Number(n) => {
            let x = n.as_f64().unwrap_or(f64::NAN);
            if x == 0.0 {
                "0".into()
            } else if x.abs() >= 1e6 || x.abs() < 1e-3 {
                format!("{x:.5e}")
            } else {
                let digits = (5 - x.abs().log10().floor() as i32).clamp(0, 9) as usize;
                let s = format!("{x:.digits$}");
                if s.contains('.') {
                    s.trim_end_matches('0').trim_end_matches('.').to_string()
                } else {
                    s
                }
            }
        }
        Value::Null => "—".into(),
        other => escape(&other.to_string()),
    }
}

const STYLE: &str = "body{font-family:sans-serif;max-width:1200px;margin:1.5em auto;padding:0 1em;\
color:#222;background:#fff}h1{font-size:1.6em}h2{margin-top:1.6em;border-bottom:1px solid #ccc}\
table{border-collapse:collapse;margin:.5em 0}th,td{border:1px solid #ccc;padding:3px 8px;\
text-align:left;vertical-align:top}td.n{text-align:right;font-family:monospace}\
td.h{font-family:monospace;font-size:.85em}figure{margin:1.2em 0;padding:.5em;border:1px solid #ddd}\
figure svg,figure img{max-width:100%;height:auto;display:block}figcaption{font-family:monospace;\
color:#555;margin-top:.3em}p.desc{font-size:1.15em}p.note{color:#555}";

/// The figure files of `dir` (`*.svg`, `*.png`, and those under `plots/`), in name order.
pub fn figure_files(dir: &Path) -> Vec<String> {
    let list = |sub: &str| -> Vec<String> {
        let d = if sub.is_empty() {
            dir.to_path_buf()
        } else {
            dir.join(sub)
        };
        let mut v: Vec<String> = std::fs::read_dir(&d)
            .into_iter()
            .flatten()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| !n.starts_with('.') && (n.ends_with(".svg") || n.ends_with(".png")))
            .map(|n| {
                if sub.is_empty() {
                    n
                } else {
                    format!("{sub}/{n}")
                }
            })
            .collect();
        v.sort();
        v
    };
    let mut all = list("");
    all.extend(list("plots"));
    all
}

fn figures(dir: &Path, plots_drawn: bool, h: &mut String) {
    h.push_str("<h2>Figures</h2>\n");
    let files = figure_files(dir);
    if !plots_drawn {
        h.push_str(
            "<p class=\"note\">No figures: plots were turned off for this run (<code>[outputs] \
             plots = false</code> or <code>--no-plots</code>); <code>kairos plot DIR</code> \
             draws them and writes this report again.</p>\n",
        );
        return;
    }
    if files.is_empty() {
        h.push_str("<p class=\"note\">The run's files allow no figure.</p>\n");
        return;
    }
    for f in files {
        let Ok(Some(bytes)) = super::chart::read_run_file(&dir.join(&f), u64::MAX) else {
            continue;
        };
        h.push_str("<figure>\n");
        if f.ends_with(".svg") {
            let text = String::from_utf8_lossy(&bytes);
            // The SVG element itself, without any XML prolog.
            let body = text.find("<svg").map_or(&*text, |i| &text[i..]);
            h.push_str(body.trim_end());
            h.push('\n');
        } else {
            let _ = writeln!(
                h,
                "<img alt=\"{}\" src=\"data:image/png;base64,{}\">",
                escape(&f),
                base64(&bytes)
            );
        }
        let _ = writeln!(h, "<figcaption>{}</figcaption>\n</figure>", escape(&f));
    }
}

fn provenance(manifest: &Value, h: &mut String) {
    h.push_str("<h2>Provenance</h2>\n<table>\n");
    let s = |k: &str| manifest.get(k).filter(|v| !v.is_null());
    for (label, key) in [
        ("kairos version", "kairos_version"),
        ("git revision", "git_revision"),
        ("scenario file", "scenario_file"),
        ("seed", "seed"),
        ("scenario.resolved.toml SHA-256", "scenario_sha256"),
        ("sweep id", "sweep_id"),
    ] {
        if let Some(v) = s(key) {
            let text = v.as_str().map_or_else(|| v.to_string(), str::to_string);
            let _ = writeln!(
                h,
                "<tr><th>{label}</th><td class=\"h\">{}</td></tr>",
                escape(&text)
            );
        }
    }
    h.push_str("</table>\n");
    if let Some(files) = manifest.get("files_sha256").and_then(Value::as_object) {
        h.push_str(
            "<p>SHA-256 of every file <code>manifest.json</code> lists (figures and this \
             report are drawn after it and are not listed):</p>\n<table>\n\
             <tr><th>file</th><th>SHA-256</th></tr>\n",
        );
        for (name, sha) in files {
            let _ = writeln!(
                h,
                "<tr><td class=\"h\">{}</td><td class=\"h\">{}</td></tr>",
                escape(name),
                escape(sha.as_str().unwrap_or(""))
            );
        }
        h.push_str("</table>\n");
    }
    if let Some(note) = s("note").and_then(Value::as_str) {
        let _ = writeln!(h, "<p class=\"note\">{}</p>", escape(note));
    }
}

fn head(title: &str, h: &mut String) {
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>{}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n",
        escape(title)
    );
}

/// The page of the run directory `dir`.
fn run_report(dir: &Path, plots_drawn: bool) -> String {
    let manifest = read_json(dir, "manifest.json");
    let summary = read_json(dir, "summary.json");
    let desc = super::chart::description(dir);
    let kind = summary["kind"].as_str().unwrap_or("");
    let scenario = manifest["scenario_file"].as_str().unwrap_or("run");
    let mut h = String::new();
    head(
        &format!("kairos run: {}", desc.as_deref().unwrap_or(scenario)),
        &mut h,
    );
    let _ = writeln!(h, "<h1>kairos run: {}</h1>", escape(scenario));
    match &desc {
        Some(d) => {
            let _ = writeln!(h, "<p class=\"desc\">{}</p>", escape(d));
        }
        None => h.push_str("<p class=\"note\">The scenario has no description.</p>\n"),
    }
    h.push_str("<h2>Headline</h2>\n<table>\n<tr><th>metric</th><th>value</th></tr>\n");
    let mut rows: Vec<(String, Value)> = Vec::new();
    for key in ["kind", "seed", "duration_s"] {
        if let Some(v) = summary.get(key) {
            rows.push((key.to_string(), v.clone()));
        }
    }
    let mut all = Vec::new();
    leaves("", &summary, &mut all);
    let present: Vec<&str> = all.iter().map(|(k, _)| k.as_str()).collect();
    for m in super::plot_sweep::headline(kind, &present) {
        if let Some((_, v)) = all.iter().find(|(k, _)| *k == m) {
            rows.push((m, v.clone()));
        }
    }
    let ctx = super::plot_sweep::Context::read(dir);
    for (k, v) in rows {
        let shown = match &v {
            Value::String(s) => escape(s),
            v => num(v),
        };
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td class=\"n\">{shown}</td></tr>",
            metric_cell(&k, &ctx)
        );
    }
    h.push_str(
        "</table>\n<p class=\"note\">Every number of the run is in <code>summary.json</code> \
         (its fields in <code>docs/outputs.md</code>).</p>\n",
    );
    figures(dir, plots_drawn, &mut h);
    provenance(&manifest, &mut h);
    h.push_str("</body>\n</html>\n");
    h
}

/// A metric as a reader names it (joints and loops from 1, the unit in parentheses) above its
/// key in `summary.json`.
fn metric_cell(key: &str, ctx: &super::plot_sweep::Context) -> String {
    let label = super::plot_sweep::metric_label(key, ctx);
    if label == key {
        escape(key)
    } else {
        format!("{}<br><code>{}</code>", escape(&label), escape(key))
    }
}

/// The page of the sweep directory `dir`.
fn sweep_report(dir: &Path, plots_drawn: bool) -> String {
    let manifest = read_json(dir, "manifest.json");
    let meta = read_json(dir, "sweep.json");
    let agg = read_json(dir, "aggregate.json");
    let desc = super::chart::description(dir);
    let ctx = super::plot_sweep::Context::read(dir);
    let scenario = meta["scenario_file"].as_str().unwrap_or("sweep");
    let mut h = String::new();
    head(
        &format!("kairos sweep: {}", desc.as_deref().unwrap_or(scenario)),
        &mut h,
    );
    let _ = writeln!(h, "<h1>kairos sweep: {}</h1>", escape(scenario));
    match &desc {
        Some(d) => {
            let _ = writeln!(h, "<p class=\"desc\">{}</p>", escape(d));
        }
        None => h.push_str("<p class=\"note\">The scenario has no description.</p>\n"),
    }
    let _ = writeln!(
        h,
        "<p>{} grid points × {} runs = {} runs ({} ok, {} failed).</p>",
        num(&meta["points"]),
        num(&meta["runs_per_point"]),
        num(&meta["total_runs"]),
        num(&manifest["runs"]["ok"]),
        num(&manifest["runs"]["failed"]),
    );
    h.push_str("<h2>Grid</h2>\n<table>\n<tr><th>key</th><th>values</th></tr>\n");
    for g in meta["grid"].as_array().into_iter().flatten() {
        let values: Vec<String> = g["values"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|v| v.as_str().map_or_else(|| v.to_string(), str::to_string))
            .collect();
        let _ = writeln!(
            h,
            "<tr><td class=\"h\">{}</td><td class=\"h\">{}</td></tr>",
            escape(g["key"].as_str().unwrap_or("")),
            escape(&values.join(", "))
        );
    }
    h.push_str("</table>\n");
    let points = agg["points"].as_array().cloned().unwrap_or_default();
    let present: Vec<String> = points
        .first()
        .and_then(|p| p["metrics"].as_object())
        .map(|m| m.keys().cloned().collect())
        .unwrap_or_default();
    let present: Vec<&str> = present.iter().map(String::as_str).collect();
    let metrics = super::plot_sweep::chosen_metrics(&meta, &ctx.kind, &present);
    let keys: Vec<String> = agg["grid_keys"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|k| k.as_str().map(str::to_string))
        .collect();
    h.push_str(
        "<h2>Headline</h2>\n<p>Per grid point: mean and 95 % confidence interval (Student t) \
         over the runs.</p>\n<table>\n<tr>",
    );
    for k in &keys {
        let _ = write!(h, "<th>{}</th>", escape(k));
    }
    for m in &metrics {
        let _ = write!(h, "<th>{}</th>", metric_cell(m, &ctx));
    }
    h.push_str("<th>runs</th></tr>\n");
    for p in &points {
        h.push_str("<tr>");
        for k in &keys {
            let v = &p["grid"][k];
            let text = v.as_str().map_or_else(|| v.to_string(), str::to_string);
            let _ = write!(h, "<td class=\"h\">{}</td>", escape(&text));
        }
        for m in &metrics {
            let s = &p["metrics"][m];
            if s.is_null() {
                h.push_str("<td class=\"n\">—</td>");
            } else {
                let _ = write!(
                    h,
                    "<td class=\"n\">{} [{}, {}]</td>",
                    num(&s["mean"]),
                    num(&s["ci95_low"]),
                    num(&s["ci95_high"])
                );
            }
        }
        let runs = p["metrics"]
            .as_object()
            .and_then(|m| m.values().next())
            .map_or(Value::Null, |s| s["count"].clone());
        let _ = writeln!(h, "<td class=\"n\">{}</td></tr>", num(&runs));
    }
    h.push_str(
        "</table>\n<p class=\"note\">Every metric is in <code>aggregate.csv</code> and \
         <code>aggregate.json</code> (<code>docs/sweeps.md</code>).</p>\n",
    );
    figures(dir, plots_drawn, &mut h);
    provenance(&manifest, &mut h);
    h.push_str("</body>\n</html>\n");
    h
}

/// The report of the run or sweep directory `dir` (a sweep when it holds `runs.jsonl`), with
/// its figures if `plots_drawn` (else a note that plots were off).
pub fn report(dir: &Path, plots_drawn: bool) -> String {
    if dir.join("runs.jsonl").exists() {
        sweep_report(dir, plots_drawn)
    } else {
        run_report(dir, plots_drawn)
    }
}

/// Why `report.html` could not be written ([`write_report`]).
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// Renaming the finished file into place failed: reported by the file's name.
    #[error("{}: {}", REPORT, .0.source)]
    Rename(super::safety::WriteError),
    /// Writing the temporary file failed: reported by its path.
    #[error("{0}")]
    Write(super::safety::WriteError),
}

/// Writes `report.html` into `dir` ([`report`]), atomically ([`super::safety::write_atomic`]);
/// returns the file name.
pub fn write_report(dir: &Path, plots_drawn: bool) -> Result<String, ReportError> {
    let html = report(dir, plots_drawn);
    super::safety::write_atomic(dir, REPORT, html.as_bytes()).map_err(|e| {
        if e.path == dir.join(REPORT) {
            ReportError::Rename(e)
        } else {
            ReportError::Write(e)
        }
    })?;
    Ok(REPORT.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc4648_vectors() {
        for (i, o) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(i.as_bytes()), o, "{i:?}");
        }
    }

    #[test]
    fn escape_replaces_markup() {
        assert_eq!(escape("<b>&\"'"), "&lt;b&gt;&amp;&quot;&#39;");
    }
}
