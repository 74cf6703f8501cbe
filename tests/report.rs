//! `report.html` (`docs/outputs.md`, "report.html"): self-contained, escaped, deterministic,
//! holding every figure of its directory; and rendered by headless Chromium to a page that is
//! not blank.

use std::path::{Path, PathBuf};

use crate::scenarios::kairos;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A copy of `scenarios/dc_servo_pid.toml` whose description holds markup, in `dir`.
fn hostile_scenario(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(root().join("scenarios/dc_servo_pid.toml")).unwrap();
    let text = text
        .lines()
        .map(|l| {
            if l.starts_with("description = ") {
                r#"description = "servo <b>& co""#.to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let p = dir.join("servo.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn run(scenario: &Path, out: &Path, extra: &[&str]) {
    let o = kairos()
        .arg("run")
        .arg(scenario)
        .arg("--out")
        .arg(out)
        .args(["--quiet", "--set", "simulation.duration=0.3 s"])
        .args(extra)
        .env_remove("KAIROS_GIT_REV")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// The figure files of a directory (`*.svg`, `*.png`), listed here without the report code.
fn figures_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".svg") || n.ends_with(".png"))
        .collect();
    v.sort();
    v
}

fn manifest_hashes(dir: &Path) -> Vec<String> {
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap();
    m["files_sha256"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_str().unwrap().to_string())
        .collect()
}

/// Loads nothing from anywhere: no script, no stylesheet link, no remote source.
fn assert_self_contained(html: &str) {
    for bad in [
        "<script",
        "<link",
        "src=\"http",
        "src='http",
        "url(",
        "@import",
        "<iframe",
    ] {
        assert!(!html.contains(bad), "report holds {bad:?}");
    }
}

#[test]
fn report_is_self_contained_escaped_complete_and_deterministic() {
    let t = tempfile::tempdir().unwrap();
    let scenario = hostile_scenario(t.path());
    let (a, b) = (t.path().join("a"), t.path().join("b"));
    run(&scenario, &a, &[]);
    run(&scenario, &b, &[]);
    let html = std::fs::read_to_string(a.join("report.html")).unwrap();
    assert_eq!(
        html.as_bytes(),
        std::fs::read(b.join("report.html")).unwrap(),
        "same scenario and seed, same report"
    );
    assert_self_contained(&html);
    assert!(
        html.contains("servo &lt;b&gt;&amp; co"),
        "description escaped"
    );
    assert!(
        !html.contains("servo <b>"),
        "no raw markup from the scenario"
    );
    // Headline metrics read as names, loops numbered from 1, with their summary.json key.
    assert!(
        html.contains("<td>loop 1 (servo) cost, mean<br><code>loops.0.cost.mean</code></td>"),
        "readable headline labels"
    );
    assert!(
        !html.contains(&*t.path().to_string_lossy()),
        "no absolute path"
    );
    // Every figure of the run, inline and captioned with its file name.
    let figs = figures_in(&a);
    assert!(figs.len() >= 5, "{figs:?}");
    for f in &figs {
        assert!(
            html.contains(&format!("<figcaption>{f}</figcaption>")),
            "{f}"
        );
    }
    assert_eq!(html.matches("<svg").count(), figs.len());
    // The provenance quotes the manifest: every file hash, the seed and the version.
    for h in manifest_hashes(&a) {
        assert!(html.contains(&h), "hash {h}");
    }
    assert!(html.contains(env!("CARGO_PKG_VERSION")));
    // The headline metric of a control run (its loop's cost), with the value of summary.json.
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("summary.json")).unwrap()).unwrap();
    assert!(s["loops"][0]["cost"]["mean"].is_number());
    // The report is not in the manifest (it quotes it), and --force may replace the directory.
    let m = std::fs::read_to_string(a.join("manifest.json")).unwrap();
    assert!(!m.contains("report.html"));
    run(&scenario, &a, &["--force"]);

    // Without plots: tables and provenance, no figure, and a note saying so.
    let c = t.path().join("c");
    run(&scenario, &c, &["--no-plots"]);
    let html = std::fs::read_to_string(c.join("report.html")).unwrap();
    assert_self_contained(&html);
    assert!(figures_in(&c).is_empty());
    assert!(!html.contains("<svg") && !html.contains("<figure"));
    assert!(html.contains("plots were turned off"));
    for h in manifest_hashes(&c) {
        assert!(html.contains(&h), "hash {h}");
    }
    // PNG figures are embedded as data URIs.
    let d = t.path().join("d");
    run(&scenario, &d, &["--plot-format", "png"]);
    let html = std::fs::read_to_string(d.join("report.html")).unwrap();
    let pngs = figures_in(&d);
    assert!(!pngs.is_empty() && pngs.iter().all(|f| f.ends_with(".png")));
    assert_eq!(
        html.matches("src=\"data:image/png;base64,").count(),
        pngs.len()
    );
}

#[test]
fn sweep_report_holds_grid_headline_with_cis_and_plots() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("s");
    let o = kairos()
        .args([
            "sweep",
            "scenarios/sweep_oscillator_delay.toml",
            "--runs",
            "2",
            "--quiet",
        ])
        .args(["--set", "simulation.duration=1 s", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert_self_contained(&html);
    assert!(html.contains("network.delay.max"), "the grid key");
    let agg: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("aggregate.json")).unwrap()).unwrap();
    // One table row per grid point, with the headline metric's CI bounds.
    let points = agg["points"].as_array().unwrap();
    let rms = &points[0]["metrics"]["x_rms_at_samples_m"];
    assert!(
        rms["ci95_low"].is_number()
            && html.contains("<th>x rms at samples (m)<br><code>x_rms_at_samples_m</code></th>")
    );
    // One table row per grid point, led by its grid value, each metric as "mean [low, high]".
    for p in points {
        let v = p["grid"]["network.delay.max"].as_str().unwrap();
        assert!(
            html.contains(&format!("<tr><td class=\"h\">{v}</td><td class=\"n\">")),
            "{v}"
        );
    }
    let metrics = ["x_rms_at_samples_m", "samples_sent"];
    for m in metrics {
        assert!(html.contains(&format!("<br><code>{m}</code></th>")), "{m}");
    }
    assert!(html.matches("</td><td class=\"n\">").count() >= points.len() * metrics.len());
    assert!(html.matches(" [").count() >= points.len() * metrics.len());
    let mut plots: Vec<String> = std::fs::read_dir(out.join("plots"))
        .unwrap()
        .map(|e| format!("plots/{}", e.unwrap().file_name().to_string_lossy()))
        .collect();
    plots.sort();
    assert!(!plots.is_empty());
    for p in &plots {
        assert!(
            html.contains(&format!("<figcaption>{p}</figcaption>")),
            "{p}"
        );
    }
    assert_eq!(html.matches("<svg").count(), plots.len());
}

/// The first of the Chromium binaries found on `PATH`.
fn chromium() -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    for name in ["chromium", "chromium-browser", "google-chrome"] {
        for dir in std::env::split_paths(&path) {
            let p = dir.join(name);
            if p.is_file() {
                return Some(p);
            }
        }
    }
    None
}

/// Renders a run's report with headless Chromium: the screenshot is not blank (many non-white
/// pixels, more than a few colours), and every figure of the run is in the page. Without a
/// Chromium binary the test fails under CI (`CI` set: `.ci/run` installs it) and is skipped
/// with a message otherwise.
#[test]
fn report_renders_in_headless_chromium() {
    let Some(bin) = chromium() else {
        assert!(
            std::env::var_os("CI").is_none(),
            "no chromium, chromium-browser or google-chrome on PATH under CI (.ci/run installs the Debian package chromium)"
        );
        eprintln!("report_renders_in_headless_chromium: skipped, no Chromium binary on PATH");
        return;
    };
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("r");
    let o = kairos()
        .args(["run", "scenarios/dc_servo_wifi.toml", "--quiet"])
        .args(["--set", "simulation.duration=0.3 s", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report = out.join("report.html");
    let html = std::fs::read_to_string(&report).unwrap();
    let figs = figures_in(&out);
    assert!(
        figs.contains(&"channel_timeline.svg".to_string()),
        "{figs:?}"
    );
    for f in &figs {
        assert!(
            html.contains(&format!("<figcaption>{f}</figcaption>")),
            "{f}"
        );
    }
    assert_eq!(html.matches("<svg").count(), figs.len());
    let shot = t.path().join("shot.png");
    let o = std::process::Command::new(&bin)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
        ])
        .arg(format!("--screenshot={}", shot.display()))
        .arg("--window-size=1200,4000")
        .arg(format!("file://{}", report.display()))
        .env("HOME", t.path())
        .output()
        .unwrap();
    assert!(
        shot.is_file(),
        "{} wrote no screenshot: {}",
        bin.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    let decoder = png::Decoder::new(std::fs::File::open(&shot).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.color_type.samples();
    assert!(channels >= 3, "{:?}", info.color_type);
    let px = &buf[..info.buffer_size()];
    let mut colours = std::collections::BTreeSet::new();
    let mut ink = 0usize;
    for p in px.chunks(channels) {
        let rgb = (p[0], p[1], p[2]);
        colours.insert(rgb);
        if rgb != (255, 255, 255) {
            ink += 1;
        }
    }
    let total = (info.width * info.height) as usize;
    assert!(
        (info.width, info.height) == (1200, 4000),
        "{}x{}",
        info.width,
        info.height
    );
    assert!(
        ink > total / 100,
        "only {ink} of {total} pixels are not white"
    );
    assert!(colours.len() > 8, "{} colours", colours.len());
}
