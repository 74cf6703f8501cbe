//! Station templates (`[[network.stations]]`, `docs/wifi.md`): a template is exactly the list
//! it stands for (byte-identical outputs), the station count can be set and swept, and bad
//! templates exit 2 at their key.

use std::path::Path;

use crate::guard::expect_input_error;

const HEAD: &str = r#"
[simulation]
kind = "network"
duration = "1 s"
seed = 3
[network]
model = "wifi80211b"
[[network.nodes]]
name = "ap"
position_m = [0.0, 0.0, 0.0]
"#;

const TEMPLATE: &str = r#"
[[network.stations]]
name = "sta"
count = 4
placement = { kind = "line", start_m = [1.0, 0.0, 0.0], spacing_m = 1.5 }
[network.stations.traffic]
kind = "saturated"
dst = "ap"
bytes = 1000
"#;

fn run(
    text: &str,
    sets: &[&str],
) -> (
    serde_json::Value,
    std::collections::BTreeMap<String, Vec<u8>>,
) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/stations_test.toml");
    crate::scenarios::run_text(&path, text.to_string(), sets)
}

#[test]
fn a_template_gives_exactly_the_run_of_the_stations_listed_by_hand() {
    let (ts, tf) = run(&format!("{HEAD}{TEMPLATE}"), &[]);
    let mut listed = String::from(HEAD);
    for k in 0..4 {
        listed.push_str(&format!(
            "[[network.nodes]]\nname = \"sta{k}\"\nposition_m = [{}, 0.0, 0.0]\n",
            1.0 + 1.5 * k as f64
        ));
    }
    for k in 0..4 {
        listed.push_str(&format!(
            "[[network.traffic]]\nname = \"sta{k}\"\nkind = \"saturated\"\nsrc = \"sta{k}\"\ndst = \"ap\"\nbytes = 1000\n"
        ));
    }
    let (ls, lf) = run(&listed, &[]);
    assert_eq!(ts, ls);
    for f in [
        "summary.json",
        "packets.csv",
        "frames.pcap",
        "scenario.resolved.toml",
    ] {
        assert!(tf[f] == lf[f], "{f} differs");
    }
    // Five stations and four saturated sources that all delivered.
    let nodes = ts["nodes"].as_array().expect("per-node entries");
    assert_eq!(nodes.len(), 5);
    let delivered = ts["conservation"]["delivered"].as_u64().unwrap();
    assert!(delivered > 100, "{delivered}");
}

#[test]
fn the_station_count_is_a_key_like_any_other() {
    let text = format!("{HEAD}{TEMPLATE}");
    for n in [1usize, 2, 7] {
        let (s, _) = run(&text, &[&format!("network.stations.0.count={n}")]);
        assert_eq!(s["nodes"].as_array().unwrap().len(), n + 1, "count {n}");
    }
    // A sweep over it: one aggregate point per count.
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), &text).unwrap();
    crate::guard::kairos_bounded(d)
        .args([
            "sweep",
            "t.toml",
            "--grid",
            "network.stations.0.count=2,5",
            "--runs",
            "1",
            "--no-plots",
            "--quiet",
            "--out",
            "sw",
        ])
        .assert()
        .success();
    let agg = std::fs::read_to_string(d.join("sw/aggregate.csv")).unwrap();
    let head: Vec<&str> = agg.lines().next().unwrap().split(',').collect();
    let col = head
        .iter()
        .position(|c| *c == "network.stations.0.count")
        .expect("the grid key is a column");
    let mut counts: Vec<&str> = agg
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(col).unwrap())
        .collect();
    counts.dedup();
    assert_eq!(counts, ["2", "5"]);
}

#[test]
fn bad_templates_exit_2_at_their_key() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let bad = |body: String, needles: &[&str]| {
        std::fs::write(d.join("bad.toml"), body).unwrap();
        expect_input_error(d, &["check", "bad.toml"], needles);
    };
    let good = format!("{HEAD}{TEMPLATE}");
    bad(
        good.replace("count = 4", "count = 0"),
        &["network.stations.0.count", "at least 1"],
    );
    bad(
        good.replace("count = 4", "count = 20000"),
        &["network.stations.0.count", "10000"],
    );
    bad(
        good.replace(
            "kind = \"line\", start_m = [1.0, 0.0, 0.0], spacing_m = 1.5",
            "kind = \"spiral\"",
        ),
        &["spiral"],
    );
    // `ap` stations would be ap0, ap1, ...: a listed `ap1` collides.
    bad(
        good.replace("name = \"sta\"", "name = \"ap\"")
            .replace("name = \"ap\"\nposition_m", "name = \"ap1\"\nposition_m"),
        &["network.stations.0.name", "ap1"],
    );
    bad(
        good.replace(
            "kind = \"line\", start_m = [1.0, 0.0, 0.0], spacing_m = 1.5",
            "kind = \"circle\", radius_m = 0.0",
        ),
        &["network.stations.0.placement.radius_m"],
    );
    // A missing field is named at the template (line 12), not at `[network]`.
    bad(
        good.replace(
            "placement = { kind = \"line\", start_m = [1.0, 0.0, 0.0], spacing_m = 1.5 }\n",
            "",
        ),
        &[
            "bad.toml:12:",
            "network.stations.0.placement",
            "missing field `placement`",
        ],
    );
    bad(
        good.replace("dst = \"ap\"\n", ""),
        &["network.stations.0.traffic.dst", "missing field `dst`"],
    );
}

#[test]
fn in_a_loop_kind_templates_add_background_stations_as_a_listing_would() {
    let tmpl = r#"
[[network.stations]]
name = "bg"
count = 2
placement = { kind = "line", start_m = [0.0, 5.0, 0.0], spacing_m = 1.0 }
[network.stations.traffic]
kind = "periodic"
period = "20 ms"
dst = "broadcast"
bytes = 200
"#;
    let listed = r#"
[[network.nodes]]
name = "bg0"
position_m = [0.0, 5.0, 0.0]
[[network.nodes]]
name = "bg1"
position_m = [1.0, 5.0, 0.0]
[[network.traffic]]
name = "bg0"
kind = "periodic"
src = "bg0"
period = "20 ms"
dst = "broadcast"
bytes = 200
[[network.traffic]]
name = "bg1"
kind = "periodic"
src = "bg1"
period = "20 ms"
dst = "broadcast"
bytes = 200
"#;
    let dur = "simulation.duration=\"2 s\"";
    let (a, af) = crate::scenarios::run_bundled_with("pendulum_etc", tmpl, &[dur]);
    let (b, bf) = crate::scenarios::run_bundled_with("pendulum_etc", listed, &[dur]);
    assert_eq!(a, b);
    assert!(af["packets.csv"] == bf["packets.csv"]);
    let names: Vec<&str> = a["network"]["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["name"].as_str().unwrap())
        .collect();
    assert!(names.ends_with(&["bg0", "bg1"]), "{names:?}");
}
