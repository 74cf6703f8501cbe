//! Figures: what the plots show, checked against the data they come from (the SVG's text
//! against summary.json, the sweep figures' bands against the documented physical ranges).

use assert_cmd::Command;
use kairos::output::chart::{TickFormat, log_ticks};
use kairos::output::plot_sweep::{Context, figures, headline};
use serde_json::{Value, json};

fn kairos() -> Command {
    Command::cargo_bin("kairos").unwrap()
}

/// The text elements of an SVG written by plotters (`<text ...>\nlabel\n</text>`).
pub fn svg_texts(svg: &str) -> Vec<String> {
    svg.split("<text")
        .skip(1)
        .filter_map(|t| {
            let body = t.split_once('>')?.1;
            Some(body.split_once("</text>")?.0.trim().to_string())
        })
        .collect()
}

fn stats(mean: f64, lo: f64, hi: f64) -> Value {
    json!({"count": 3, "mean": mean, "ci95_low": lo, "ci95_high": hi, "min": 0.5, "max": 1.5})
}

/// A sweep over a numeric key and a categorical (table-valued) key, as `sweep_loss` has.
fn two_key_sweep() -> (Value, Value) {
    let policies = [
        json!({"policy": "gamma_d", "t_min": "10 ms"}),
        json!({"policy": "fsp"}),
    ];
    let meta = json!({
        "grid": [
            {"key": "network.loss.post_mac", "values": [0.0, 0.3]},
            {"key": "sampling", "values": policies},
        ]
    });
    let mut points = Vec::new();
    for (i, loss) in [0.0, 0.3].iter().enumerate() {
        for (j, p) in policies.iter().enumerate() {
            let m = 0.01 + 0.1 * (i + j) as f64;
            points.push(json!({
                "grid": {"network.loss.post_mac": loss, "sampling": p},
                "metrics": {
                    // An interval wider than its mean: the raw band goes below 0.
                    "joints.1.tracking_error_vs_yda_rad.mean": stats(m, m - 0.2, m + 0.2),
                    "joints.0.tracking_error_vs_yda_rad.mean": stats(m, m - 0.2, m + 0.2),
                    "samples_sent": stats(800.0, 700.0, 900.0),
                    "mean_sampling_interval_s": stats(0.02, 0.01, 0.03),
                    "network.total.collision_probability": stats(0.9, 0.7, 1.1),
                    "kernel.events": stats(5.0, 4.0, 6.0),
                }
            }));
        }
    }
    (meta, json!({ "points": points }))
}

#[test]
fn a_sweep_plots_the_headline_metrics_of_its_kind_by_default() {
    let (meta, agg) = two_key_sweep();
    let ctx = Context {
        kind: "pbasc".into(),
        ..Context::default()
    };
    let figs = figures(&meta, &agg, &ctx, None);
    let files: Vec<&str> = figs.iter().map(|f| f.file.as_str()).collect();
    // Three headline metrics x two grid keys; joint 2 is the focus joint.
    assert_eq!(figs.len(), 6, "{files:?}");
    assert!(files.contains(&"plots/joints_1_tracking_error_vs_yda_rad_mean-vs-sampling"));
    assert!(
        !files
            .iter()
            .any(|f| f.contains("kernel") || f.contains("joints_0"))
    );
    assert_eq!(
        headline("network", &["total.collision_probability", "x"]),
        ["total.collision_probability"]
    );
    // `[sweep] plots` chooses others.
    let mut meta = meta;
    meta["plots"] = json!(["kernel.events"]);
    let figs = figures(&meta, &agg, &ctx, None);
    assert_eq!(figs.len(), 2);
    assert!(figs[0].file.starts_with("plots/kernel_events-vs-"));
}

#[test]
fn a_categorical_key_has_one_tick_per_category_and_bands_keep_to_the_physical_range() {
    let (mut meta, agg) = two_key_sweep();
    meta["plots"] = json!([
        "joints.1.tracking_error_vs_yda_rad.mean",
        "network.total.collision_probability"
    ]);
    let figs = figures(&meta, &agg, &Context::default(), None);
    let cat = figs
        .iter()
        .find(|f| f.file == "plots/joints_1_tracking_error_vs_yda_rad_mean-vs-sampling")
        .unwrap();
    let ticks = cat.axes.x_ticks.as_ref().expect("categorical ticks");
    let labels: Vec<&str> = ticks.iter().map(|t| t.1.as_str()).collect();
    assert_eq!(labels, ["gamma_d", "fsp"]);
    // Series per loss value, short legends, joint numbered from 1.
    let legends: Vec<&str> = cat.chart.series.iter().map(|s| s.label.as_str()).collect();
    assert_eq!(legends, ["loss 0.0", "loss 0.3"]);
    assert!(
        cat.chart.y_label.starts_with("joint 2 "),
        "{}",
        cat.chart.y_label
    );
    // The two series sit side by side, each within its category.
    for s in &cat.chart.series {
        for (k, p) in s.points.iter().enumerate() {
            assert!((p.0 - k as f64).abs() < 0.5 && (p.0 - k as f64).abs() > 0.0);
        }
    }
    for f in &figs {
        for b in &f.bands {
            for &(_, lo, hi) in &b.points {
                assert!(lo >= 0.0, "{}: band below 0", f.file);
                if f.file.contains("probability") {
                    assert!(hi <= 1.0, "{}: probability band above 1", f.file);
                }
            }
        }
    }
    // The numeric key is a line over the values themselves.
    let num = figs
        .iter()
        .find(|f| f.file.ends_with("-vs-network_loss_post_mac"))
        .unwrap();
    assert!(num.axes.x_ticks.is_none());
    let xs: Vec<f64> = num.chart.series[0].points.iter().map(|p| p.0).collect();
    assert_eq!(xs, [0.0, 0.3]);
    assert_eq!(num.chart.series[0].label, "gamma_d");
}

#[test]
fn a_drawn_categorical_sweep_plot_labels_each_category_once() {
    let t = tempfile::tempdir().unwrap();
    let (meta, agg) = two_key_sweep();
    std::fs::write(t.path().join("sweep.json"), meta.to_string()).unwrap();
    std::fs::write(t.path().join("aggregate.json"), agg.to_string()).unwrap();
    std::fs::write(t.path().join("runs.jsonl"), "").unwrap();
    std::fs::write(
        t.path().join("scenario.resolved.toml"),
        "[simulation]\nkind = \"pbasc\"\n",
    )
    .unwrap();
    let files = kairos::output::plot_sweep::draw_sweep(t.path(), kairos::output::plot::Format::Svg)
        .unwrap();
    assert_eq!(files.len(), 6);
    let svg = std::fs::read_to_string(
        t.path()
            .join("plots/joints_1_tracking_error_vs_yda_rad_mean-vs-sampling.svg"),
    )
    .unwrap();
    let texts = svg_texts(&svg);
    for c in ["gamma_d", "fsp"] {
        assert_eq!(
            texts.iter().filter(|x| *x == c).count(),
            1,
            "{c}: {texts:?}"
        );
    }
    assert!(texts.iter().any(|x| x == "loss 0.3"), "{texts:?}");
}

#[test]
fn throughput_bars_are_labelled_with_the_node_names_of_the_summary() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("w");
    kairos()
        .args(["run", "scenarios/wifi_saturation.toml", "--quiet", "--set"])
        .arg("simulation.duration=\"200 ms\"")
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let summary: Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    let names: Vec<String> = summary["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["name"].as_str().unwrap().to_string())
        .collect();
    assert!(names.len() >= 3);
    let texts = svg_texts(&std::fs::read_to_string(out.join("throughput_per_node.svg")).unwrap());
    for n in &names {
        assert_eq!(
            texts.iter().filter(|x| *x == n).count(),
            1,
            "{n}: {texts:?}"
        );
    }
    // The delay CDF has a log time axis: ticks at powers of ten, 1-2-5 in between.
    let cdf = svg_texts(&std::fs::read_to_string(out.join("mac_delay_cdf.svg")).unwrap());
    assert!(
        cdf.iter().any(|x| x == "1") && cdf.iter().any(|x| x == "10"),
        "{cdf:?}"
    );
}

/// A periodic sampler's intervals are one value (6 ms, up to rounding): the plot is a flat
/// line on a plain axis around it, not ±6e-12 s of rounding noise behind a "minus 0.006".
#[test]
fn a_constant_series_is_drawn_on_a_plain_axis_around_its_value() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("s");
    kairos()
        .args(["run", "scenarios/dc_servo_pid.toml", "--quiet", "--out"])
        .arg(&out)
        .assert()
        .success();
    let texts = svg_texts(&std::fs::read_to_string(out.join("loop_servo_samples.svg")).unwrap());
    assert!(!texts.iter().any(|x| x.contains("minus")), "{texts:?}");
    let ticks: Vec<f64> = texts.iter().filter_map(|x| x.parse().ok()).collect();
    assert!(ticks.contains(&0.006), "{ticks:?}");
    assert!(
        ticks.iter().all(|v| v.abs() < 1e-15 || v.abs() > 1e-4),
        "no tick of rounding size: {ticks:?}"
    );
}

#[test]
fn tick_labels_of_a_flat_series_differ() {
    // A flat energy near 1.0382142611 J that varies by 2e-9 J.
    let (lo, hi) = (1.038_214_260_1, 1.038_214_262_1);
    let f = TickFormat::for_range(lo, hi);
    let labels: Vec<String> = (0..=10)
        .map(|i| f.label(lo + (hi - lo) * i as f64 / 10.0))
        .collect();
    let mut distinct = labels.clone();
    distinct.dedup();
    assert_eq!(distinct.len(), labels.len(), "{labels:?}");
    // Zero is printed 0, not -0.
    assert_eq!(TickFormat::for_range(-1.0, 1.0).label(-1e-17), "0");
    // A huge range against its values gets an offset named in the axis title.
    let g = TickFormat::for_range(1e6, 1e6 + 1e-7);
    assert!(g.offset != 0.0 && g.title("t (s)").contains("minus"));
    // Log ticks: each inside the range, increasing.
    let t = log_ticks(-1.0, 2.0);
    let v: Vec<&str> = t.iter().map(|x| x.1.as_str()).collect();
    assert_eq!(
        v,
        ["0.1", "0.2", "0.5", "1", "2", "5", "10", "20", "50", "100"]
    );
}

#[test]
fn run_plots_take_their_title_from_the_description_and_claim_no_figure() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("n");
    kairos()
        .args(["run", "scenarios/pbasc_ideal.toml", "--quiet", "--set"])
        .arg("simulation.duration=\"1 s\"")
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let desc = {
        let text = std::fs::read_to_string(out.join("scenario.resolved.toml")).unwrap();
        let t: toml::Table = toml::from_str(&text).unwrap();
        t["simulation"]["description"].as_str().unwrap().to_string()
    };
    for f in [
        "joint2_trajectory.svg",
        "tracking_error.svg",
        "sampling_intervals.svg",
    ] {
        let svg = std::fs::read_to_string(out.join(f)).unwrap();
        let texts = svg_texts(&svg);
        assert!(texts.contains(&desc), "{f}: {texts:?}");
        assert!(!svg.contains("cf. paper"), "{f}");
    }
    // e(t) has one line per joint whose error is not zero throughout, named from 1.
    let texts = svg_texts(&std::fs::read_to_string(out.join("tracking_error.svg")).unwrap());
    assert!(texts.iter().any(|x| x == "joint 2"), "{texts:?}");
    assert!(!texts.iter().any(|x| x == "joint 0"));
}

/// `[outputs] schedule_window` is checked at its key and read back by the chart: a window
/// [2.9 s, 3.1 s] titles the chart with it, and a reversed one exits 2 at the key.
#[test]
fn schedule_window_is_checked_and_drawn() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("o");
    let run = |w: &str, out: &std::path::Path| {
        crate::scenarios::kairos()
            .args(["run", "scenarios/pbasc_nodes.toml", "--quiet", "--out"])
            .arg(out)
            .args(["--set", "simulation.duration=3.2 s"])
            .args(["--set", &format!("outputs.schedule_window={w}")])
            .output()
            .unwrap()
    };
    let o = run(r#"["3.1 s","2.9 s"]"#, &out);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("`outputs.schedule_window`"), "{err}");
    let o = run(r#"["2.9 s","4 s"]"#, &out);
    assert_eq!(o.status.code(), Some(2), "beyond the run's end");
    let o = run(r#"["2.9 s","3.1 s"]"#, &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let svg = std::fs::read_to_string(out.join("schedule_controller.svg")).unwrap();
    assert!(
        svg.contains("2900") && svg.contains("3100"),
        "title names the window"
    );
    // The controller's 2 ms computation after the samples of ~2.94 s and ~3.04 s: every block
    // drawn lies in the window (x from 2900 ms), none before it.
    let csv = std::fs::read_to_string(out.join("schedule_controller.csv")).unwrap();
    let starts = csv
        .lines()
        .filter(|l| l.ends_with(",start"))
        .filter_map(|l| l.split(',').next()?.parse::<u64>().ok())
        .filter(|&ns| (2_900_000_000..=3_100_000_000).contains(&ns))
        .count();
    assert!(starts >= 1, "the window holds controller jobs");
}

/// The `<rect>` elements of an SVG written by plotters whose attributes hold `attr`.
fn rects_with(svg: &str, attr: &str) -> usize {
    svg.split("<rect")
        .skip(1)
        .filter(|r| r.split_once("/>").is_some_and(|(a, _)| a.contains(attr)))
        .count()
}

/// `channel_timeline.svg` of saturated 802.11b stations: one row per station, one DATA block
/// per DATA frame on air in the window, a red outline per frame that overlaps another and a red
/// band per maximal overlap interval of each station, all counted here from `frames.pcap` with
/// the clause 16 TXTIME (not from the plot code).
#[test]
fn channel_timeline_shows_every_frame_and_every_overlap() {
    use kairos::net::FrameKind;
    use kairos::net::pcap::{node_of_default_mac, radiotap::FLAG_SHORT_PREAMBLE, read_pcap};
    use kairos::net::wifi::phy::{Preamble, Rate, txtime_with};
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("o");
    let o = kairos()
        .args(["run", "scenarios/wifi_saturation.toml", "--quiet", "--out"])
        .arg(&out)
        .args(["--set", "simulation.duration=0.1 s"])
        .args(["--set", r#"outputs.schedule_window=["10 ms","40 ms"]"#])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let svg = std::fs::read_to_string(out.join("channel_timeline.svg")).unwrap();
    let texts = svg_texts(&svg);
    let mut names = vec!["ap".to_string()];
    names.extend((0..10).map(|i| format!("sta{i}")));
    for n in &names {
        assert_eq!(texts.iter().filter(|x| *x == n).count(), 1, "row {n}");
    }
    // The frames on air, from the pcap: (transmitter, start, end, kind), ns.
    let recs = read_pcap(&std::fs::read(out.join("frames.pcap")).unwrap()).unwrap();
    let mut frames: Vec<(u32, u64, u64, FrameKind)> = Vec::new();
    let mut last_data_to: std::collections::BTreeMap<u32, u32> = Default::default();
    for r in &recs {
        let rate = Rate::from_kbps(u32::from(r.radiotap.rate_500kbps.unwrap()) * 500).unwrap();
        let pre = if r.radiotap.flags.unwrap() & FLAG_SHORT_PREAMBLE != 0 {
            Preamble::Short
        } else {
            Preamble::Long
        };
        let end = r.ts_ns + txtime_with(pre, r.mpdu_bytes, rate).as_nanos();
        let tx = match r.mac.kind {
            FrameKind::Data => {
                let tx = node_of_default_mac(r.mac.ta.unwrap()).unwrap();
                last_data_to.insert(tx, node_of_default_mac(r.mac.ra).unwrap());
                tx
            }
            // The ACK comes from the station the acknowledged DATA went to.
            _ => last_data_to[&node_of_default_mac(r.mac.ra).unwrap()],
        };
        frames.push((tx, r.ts_ns, end, r.mac.kind));
    }
    let (w0, w1) = (10_000_000u64, 40_000_000u64);
    let shown = |f: &(u32, u64, u64, FrameKind)| f.1 < w1 && f.2 > w0;
    let data = frames
        .iter()
        .filter(|f| f.3 == FrameKind::Data && shown(f))
        .count();
    assert!(data > 20, "{data} data frames in the window");
    // Legend swatches are one rect each.
    assert_eq!(rects_with(&svg, r##"fill="#1F77B4""##) - 1, data);
    let acks = frames
        .iter()
        .filter(|f| f.3 == FrameKind::Ack && shown(f))
        .count();
    assert_eq!(rects_with(&svg, r##"fill="#2CA02C""##) - 1, acks);
    // Overlaps: every pair of frames on air at once.
    let mut overlapping = vec![false; frames.len()];
    let mut bands: std::collections::BTreeMap<u32, Vec<(u64, u64)>> = Default::default();
    for i in 0..frames.len() {
        for j in 0..frames.len() {
            let (a, b) = (frames[i], frames[j]);
            let (from, to) = (a.1.max(b.1), a.2.min(b.2));
            if i != j && to > from {
                overlapping[i] = true;
                bands.entry(a.0).or_default().push((from, to));
            }
        }
    }
    let outlined = (0..frames.len())
        .filter(|&i| overlapping[i] && shown(&frames[i]))
        .count();
    assert!(outlined >= 2, "the window holds a collision");
    assert_eq!(rects_with(&svg, r##"stroke="#DC0000""##) - 1, outlined);
    // Per station, the union of its overlaps as disjoint intervals; those in the window.
    let mut merged = 0;
    for v in bands.values_mut() {
        v.sort();
        let mut runs: Vec<(u64, u64)> = Vec::new();
        for &(a, b) in v.iter() {
            match runs.last_mut() {
                Some(last) if a <= last.1 => last.1 = last.1.max(b),
                _ => runs.push((a, b)),
            }
        }
        merged += runs.iter().filter(|&&(a, b)| a < w1 && b > w0).count();
    }
    assert_eq!(rects_with(&svg, r##"fill="#DC0000""##) - 1, merged);
}

/// The schedule chart of `pbasc_nodes`' plant: a row per handler and task of `[nodes.plant]`
/// (`net_rx`, `sampler`, `load`), one deadline mark per job whose deadline falls in the window
/// (sampler: release + its `deadline` of 5 ms; `load`: release + its 4 ms period, it has no
/// `deadline`), counted from the CSV; the controller task (event-released, no deadline) none.
#[test]
fn schedule_chart_has_every_row_and_deadline() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("o");
    let o = kairos()
        .args(["run", "scenarios/pbasc_nodes.toml", "--quiet", "--out"])
        .arg(&out)
        .args(["--set", "simulation.duration=0.3 s"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let svg = std::fs::read_to_string(out.join("schedule_plant.svg")).unwrap();
    let texts = svg_texts(&svg);
    for row in ["net_rx", "sampler", "load"] {
        assert!(texts.iter().any(|x| x == row), "row {row}: {texts:?}");
    }
    let csv = std::fs::read_to_string(out.join("schedule_plant.csv")).unwrap();
    let window_ns = 100_000_000u64;
    let mut expect = 0;
    let mut releases = 0;
    for l in csv.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        let at: u64 = f[0].parse().unwrap();
        if f[5] != "release" || at > window_ns {
            continue;
        }
        releases += 1;
        let d = match f[3] {
            "sampler" => 5_000_000,
            "load" => 4_000_000,
            other => panic!("unexpected task {other}"),
        };
        if at + d <= window_ns {
            expect += 1;
        }
    }
    let polys = |fill: &str| {
        svg.split("<polygon")
            .skip(1)
            .filter(|p| {
                p.split_once("/>")
                    .is_some_and(|(a, _)| a.contains(&format!("fill=\"{fill}\"")))
            })
            .count()
    };
    // One legend entry each.
    assert_eq!(polys("#800040") - 1, expect, "deadline marks");
    assert_eq!(polys("#000000") - 1, releases, "release marks");
    let svg = std::fs::read_to_string(out.join("schedule_controller.svg")).unwrap();
    assert_eq!(
        svg.matches("fill=\"#800040\"").count(),
        1,
        "only the legend's"
    );
    assert!(
        svg_texts(&svg)
            .iter()
            .any(|x| x == "controller (task, no deadline) running")
    );
}
