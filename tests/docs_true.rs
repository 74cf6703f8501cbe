//! The documentation says what the binary does: each test reads a claim from `docs/` or the
//! README and checks it against a run or the schema, so an edit to either side that breaks the
//! agreement fails here. (Located error messages of single keys are in `tests/bad_scenarios/`.)

use crate::scenarios::{kairos, run_bundled_with};
use std::collections::BTreeSet;

fn doc(path: &str) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// Every `const` of a `method` property anywhere in the schema (the integrator variants).
fn methods(v: &serde_json::Value, out: &mut BTreeSet<String>) {
    match v {
        serde_json::Value::Object(m) => {
            if let Some(c) = m
                .get("properties")
                .and_then(|p| p.get("method"))
                .and_then(|p| p.get("const"))
                .and_then(|c| c.as_str())
            {
                out.insert(c.to_string());
            }
            m.values().for_each(|x| methods(x, out));
        }
        serde_json::Value::Array(a) => a.iter().for_each(|x| methods(x, out)),
        _ => {}
    }
}

#[test]
fn the_format_doc_lists_every_integrator_method_the_schema_accepts() {
    let out = kairos().arg("schema").output().unwrap();
    assert!(out.status.success());
    let schema: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let mut found = BTreeSet::new();
    methods(&schema, &mut found);
    // The three methods of `ode::Method`, named independently of the schema's wording.
    for m in ["dopri5", "rk4", "rosenbrock"] {
        assert!(found.contains(m), "schema lacks method {m}: {found:?}");
    }
    let text = doc("docs/scenario-format.md");
    for m in &found {
        assert!(
            text.contains(&format!("`method = \"{m}\"`")),
            "docs/scenario-format.md does not list method = \"{m}\""
        );
    }
}

#[test]
fn the_format_doc_cites_the_paper_by_title_not_by_a_path_outside_the_repository() {
    let text = doc("docs/scenario-format.md");
    assert!(!text.contains("/work/"), "a path outside the repository");
    assert!(text.contains("Passivity-Based Trajectory Tracking Control with Adaptive Sampling"));
}

#[test]
fn a_diverging_run_says_so_once_with_one_time_and_a_hint() {
    let dir = tempfile::tempdir().unwrap();
    // Positive feedback of 1e7 N/m on a 1 kg mass: x grows like e^(3162 t) until it overflows.
    let out = kairos()
        .args(["run", "scenarios/oscillator.toml", "--quiet", "--out"])
        .arg(dir.path().join("o"))
        .args(["--set", "controller.gain_n_per_m=-1e7"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert_eq!(err.matches("simulation failed").count(), 1, "{err}");
    assert_eq!(err.matches("t = ").count(), 1, "{err}");
    assert!(err.contains("h_max") && err.contains("rosenbrock"), "{err}");
    assert!(!dir.path().join("o").exists());
}

/// The number in the cell of `row` (a row whose first cell contains it) and column `col`
/// (0-based) of the markdown table in `text`.
fn cell(text: &str, row: &str, col: usize) -> f64 {
    let line = text
        .lines()
        .find(|l| l.starts_with('|') && l.split('|').nth(1).is_some_and(|c| c.contains(row)))
        .unwrap_or_else(|| panic!("no table row {row}"));
    let c = line.split('|').nth(col + 1).unwrap().trim();
    c.parse().unwrap_or_else(|_| panic!("{row}: cell {c:?}"))
}

#[test]
fn paper_reproduction_figures_are_those_of_a_run() {
    let text = doc("docs/paper-reproduction.md");
    for name in ["fsp_ideal", "pbasc_ideal", "fsp_nominal"] {
        let (s, _) = run_bundled_with(name, "", &[]);
        let j2 = &s["joints"][1];
        let row = format!("(`{name}`)");
        let yda = j2["tracking_error_vs_yda_rad"]["mean"].as_f64().unwrap();
        let yd = j2["tracking_error_vs_yd_rad"]["mean"].as_f64().unwrap();
        // The table prints four decimals.
        assert!((cell(&text, &row, 2) - yda).abs() <= 5e-5, "{name}: {yda}");
        assert!((cell(&text, &row, 3) - yd).abs() <= 5e-5, "{name}: {yd}");
        assert_eq!(cell(&text, &row, 4), s["samples_sent"].as_f64().unwrap());
    }
    // "With the literal rule ... the ideal-link run (`pbasc_ideal`) sends N updates".
    let (s, _) = run_bundled_with(
        "pbasc_ideal",
        "",
        &["sampling.comparison={kind=\"literal\"}"],
    );
    let n = s["samples_sent"].as_u64().unwrap();
    let said = text
        .split("(`pbasc_ideal`) sends ")
        .nth(1)
        .expect("the literal-comparison sentence")
        .split(" updates")
        .next()
        .unwrap()
        .replace(' ', "");
    assert_eq!(said, n.to_string());
}

#[test]
fn outputs_doc_lists_every_packet_outcome_a_run_writes() {
    let (_, files) = run_bundled_with("wifi_saturation", "", &[]);
    let csv = String::from_utf8(files["packets.csv"].clone()).unwrap();
    let outcomes: BTreeSet<&str> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(5).unwrap())
        .collect();
    // Saturated sources always have a frame in the MAC when the run ends.
    assert!(outcomes.contains("pending"), "{outcomes:?}");
    let text = doc("docs/outputs.md");
    let row = text
        .lines()
        .find(|l| l.starts_with("| `outcome`"))
        .expect("the outcome row of packets.csv");
    for o in outcomes {
        assert!(
            row.contains(&format!("`{o}`")),
            "docs/outputs.md: outcome {o} missing"
        );
    }
}

#[test]
fn swapped_loop_endpoints_are_refused_at_the_misplaced_entry() {
    let text = doc("scenarios/pbasc_nominal.toml");
    let plant = "[[network.nodes]]\nname = \"plant\"";
    let at = text.find(plant).expect("plant entry");
    let next = text[at + 1..].find("[[network.nodes]]").unwrap() + at + 1;
    let after = text[next + 1..].find("[[network.nodes]]").unwrap() + next + 1;
    // controller's entry, then plant's, then the rest.
    let swapped = format!(
        "{}{}{}{}",
        &text[..at],
        &text[next..after],
        &text[at..next],
        &text[after..]
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("swapped.toml");
    let swapped = swapped.replace(
        "\"robots/",
        &format!("\"{}/scenarios/robots/", env!("CARGO_MANIFEST_DIR")),
    );
    std::fs::write(&path, swapped).unwrap();
    let out = kairos().arg("check").arg(&path).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("`network.nodes.1.name`"), "{err}");
}

/// The long flags (`--x`) in `text`, `--help` and `--version` left out.
fn long_flags(text: &str) -> BTreeSet<String> {
    text.split(|c: char| !(c.is_ascii_alphanumeric() || c == '-' || c == '_'))
        .filter(|w| w.starts_with("--") && w.len() > 2)
        .filter(|w| *w != "--help" && *w != "--version")
        .map(str::to_string)
        .collect()
}

#[test]
fn readme_plot_line_and_plot_help_agree() {
    let readme = doc("README.md");
    let rows: Vec<&str> = readme
        .lines()
        .filter(|l| l.starts_with("| `kairos plot"))
        .collect();
    assert!(!rows.is_empty(), "README has a kairos plot row");
    let line = rows[0];
    let usage: String = rows.iter().map(|r| r.split('|').nth(1).unwrap()).collect();
    let out = kairos().args(["plot", "--help"]).output().unwrap();
    let help = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        long_flags(&usage),
        long_flags(&help),
        "README: {usage}\nhelp: {help}"
    );
    // Both say that a sweep directory is accepted.
    let top = kairos().arg("--help").output().unwrap();
    let top = String::from_utf8_lossy(&top.stdout);
    let plot = top
        .lines()
        .find(|l| l.trim_start().starts_with("plot "))
        .unwrap();
    assert!(
        plot.contains("sweep") && line.contains("sweep"),
        "{plot}\n{line}"
    );
}
