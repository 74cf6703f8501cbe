//! Hostile scenario, URDF and node input (`docs/limits.md`, "Scenario and model input"): each
//! must end in exit 2 with the file and the key, within seconds and under the memory limit of
//! [`crate::guard`], never in a panic, an abort, a hang or an unbounded output.

use std::path::{Path, PathBuf};

use crate::guard::{expect_input_error, kairos_bounded};

/// The crate root (bundled scenarios and robots).
fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A bundled scenario's text with `extra` appended.
fn bundled(name: &str, extra: &str) -> String {
    let mut t = std::fs::read_to_string(root().join("scenarios").join(name)).unwrap();
    t.push('\n');
    t.push_str(extra);
    t
}

/// A temporary project: `robots/` holds the bundled robots, then `files` (name, text).
fn project(files: &[(&str, &str)]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("robots")).unwrap();
    for r in ["pbasc_arm.urdf", "ur5_like.urdf"] {
        std::fs::copy(
            root().join("scenarios/robots").join(r),
            dir.path().join("robots").join(r),
        )
        .unwrap();
    }
    for (name, text) in files {
        std::fs::write(dir.path().join(name), text).unwrap();
    }
    dir
}

/// `kairos check FILE` and `kairos run FILE` (extra args appended to both) exit 2 with every
/// needle on stderr, and the run leaves no output directory.
fn check_and_run_refused(dir: &Path, file: &str, extra: &[&str], needles: &[&str]) {
    let mut args = vec!["check", file];
    args.extend_from_slice(extra);
    expect_input_error(dir, &args, needles);
    let mut args = vec!["run", file, "--out", "out", "--no-plots", "-q"];
    args.extend_from_slice(extra);
    expect_input_error(dir, &args, needles);
    assert!(!dir.join("out").exists(), "a refused run wrote its output");
}

/// A plant-kind scenario around `urdf`.
fn plant_scenario(urdf: &str) -> String {
    format!(
        "[simulation]\nkind = \"plant\"\nduration = \"1 s\"\nlog_period = \"10 ms\"\n\n\
         [plant]\nurdf = \"{urdf}\"\n"
    )
}

/// A one-joint URDF whose moving link has the given mass and diagonal inertia.
fn one_link_urdf(mass: &str, ixx: &str, iyy: &str, izz: &str) -> String {
    format!(
        r#"<robot name="r">
  <link name="base"/>
  <link name="arm"><inertial><origin xyz="0.1 0 0"/><mass value="{mass}"/>
    <inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>
"#
    )
}

/// A URDF with `depth` nested elements inside its `<robot>`.
fn deep_urdf(depth: usize) -> String {
    format!(
        "<robot name=\"r\">{}{}</robot>",
        "<a>".repeat(depth),
        "</a>".repeat(depth)
    )
}

// ---- input files -------------------------------------------------------------------------

#[test]
fn urdf_nested_20000_deep_is_refused_at_plant_urdf() {
    let dir = project(&[("p.toml", &plant_scenario("robots/deep.urdf"))]);
    std::fs::write(dir.path().join("robots/deep.urdf"), deep_urdf(20_000)).unwrap();
    check_and_run_refused(
        dir.path(),
        "p.toml",
        &[],
        &[
            "p.toml:7:1",
            "`plant.urdf`",
            "deep.urdf",
            "nesting depth",
            "256",
        ],
    );
}

#[test]
fn scenario_path_dev_zero_is_refused_as_not_a_regular_file() {
    let dir = tempfile::tempdir().unwrap();
    expect_input_error(
        dir.path(),
        &["check", "/dev/zero"],
        &["/dev/zero", "not a regular file"],
    );
    expect_input_error(
        dir.path(),
        &["run", "/dev/zero", "--out", "out", "--no-plots", "-q"],
        &["/dev/zero", "not a regular file"],
    );
    assert!(!dir.path().join("out").exists());
}

#[test]
fn scenario_fifo_is_refused_without_blocking() {
    let dir = tempfile::tempdir().unwrap();
    let st = std::process::Command::new("mkfifo")
        .arg(dir.path().join("s.toml"))
        .status()
        .unwrap();
    assert!(st.success());
    expect_input_error(
        dir.path(),
        &["check", "s.toml"],
        &["s.toml", "not a regular file"],
    );
}

#[test]
fn scenario_larger_than_16_mib_is_refused_with_size_and_limit() {
    let dir = tempfile::tempdir().unwrap();
    // A sparse file: the size comes from the metadata, nothing is read.
    let f = std::fs::File::create(dir.path().join("big.toml")).unwrap();
    f.set_len(17 * 1024 * 1024).unwrap();
    expect_input_error(
        dir.path(),
        &["check", "big.toml"],
        &["big.toml", "17825792 bytes", "16777216 bytes"],
    );
}

#[test]
fn urdf_dev_zero_is_refused_at_plant_urdf() {
    let dir = project(&[("p.toml", &plant_scenario("/dev/zero"))]);
    check_and_run_refused(
        dir.path(),
        "p.toml",
        &[],
        &[
            "p.toml:7:1",
            "`plant.urdf`",
            "/dev/zero",
            "not a regular file",
        ],
    );
}

#[test]
fn urdf_larger_than_64_mib_is_refused_with_size_and_limit() {
    let dir = project(&[("p.toml", &plant_scenario("robots/big.urdf"))]);
    let f = std::fs::File::create(dir.path().join("robots/big.urdf")).unwrap();
    f.set_len(65 * 1024 * 1024).unwrap();
    expect_input_error(
        dir.path(),
        &["check", "p.toml"],
        &[
            "`plant.urdf`",
            "big.urdf",
            "68157440 bytes",
            "67108864 bytes",
        ],
    );
}

// ---- URDF physics -------------------------------------------------------------------------

#[test]
fn urdf_inertia_violating_the_triangle_inequality_is_refused_naming_the_link() {
    let dir = project(&[("p.toml", &plant_scenario("robots/bad.urdf"))]);
    std::fs::write(
        dir.path().join("robots/bad.urdf"),
        one_link_urdf("1", "0.01", "0.01", "0.05"),
    )
    .unwrap();
    expect_input_error(
        dir.path(),
        &["check", "p.toml"],
        &[
            "`plant.urdf`",
            "bad.urdf",
            "link `arm`",
            "triangle inequality",
        ],
    );
}

// ---- NaN and infinities -------------------------------------------------------------------

#[test]
fn oscillator_nan_and_inf_are_refused_at_their_keys() {
    let base = bundled("oscillator.toml", "");
    for (from, to, key, line) in [
        ("x0_m = 1.0", "x0_m = nan", "plant.x0_m", 18),
        (
            "reference_m = 0.25",
            "reference_m = inf",
            "controller.reference_m",
            23,
        ),
        (
            "stiffness_n_per_m = 4.0",
            "stiffness_n_per_m = inf",
            "plant.stiffness_n_per_m",
            17,
        ),
    ] {
        assert!(base.contains(from));
        let dir = project(&[("o.toml", &base.replace(from, to))]);
        check_and_run_refused(
            dir.path(),
            "o.toml",
            &[],
            &[&format!("o.toml:{line}:1"), &format!("`{key}`"), "finite"],
        );
    }
}

#[test]
fn nan_inside_an_array_and_from_set_is_refused_with_the_index() {
    let dir = project(&[(
        "p.toml",
        &format!(
            "{}q0 = [0.0, -inf, 0.0, 0.0]\n",
            plant_scenario("robots/pbasc_arm.urdf")
        ),
    )]);
    expect_input_error(
        dir.path(),
        &["check", "p.toml"],
        &["p.toml:8:", "`plant.q0.1`", "finite"],
    );
    let dir = project(&[("o.toml", &bundled("oscillator.toml", ""))]);
    expect_input_error(
        dir.path(),
        &["check", "o.toml", "--set", "plant.mass_kg=nan"],
        &["`plant.mass_kg`", "finite"],
    );
}

// ---- integrator steps ----------------------------------------------------------------------

#[test]
fn zero_h_max_and_h_init_and_h_init_above_h_max_are_refused() {
    let base = bundled("oscillator.toml", "");
    let old = "integrator = { method = \"dopri5\", rtol = 1e-10, atol = 1e-12 }";
    assert!(base.contains(old));
    for (new, key, says) in [
        (
            "integrator = { method = \"dopri5\", h_max = \"0 s\" }",
            "simulation.integrator.h_max",
            "positive",
        ),
        (
            "integrator = { method = \"rosenbrock\", h_init = \"0 s\" }",
            "simulation.integrator.h_init",
            "positive",
        ),
        (
            "integrator = { method = \"dopri5\", h_init = \"2 ms\", h_max = \"1 ms\" }",
            "simulation.integrator.h_init",
            "h_max",
        ),
    ] {
        let dir = project(&[("o.toml", &base.replace(old, new))]);
        check_and_run_refused(
            dir.path(),
            "o.toml",
            &[],
            &["o.toml:12:", &format!("`{key}`"), says],
        );
    }
}

// ---- clocks -------------------------------------------------------------------------------

#[test]
fn clock_drift_beyond_a_million_ppb_is_refused() {
    let text = bundled(
        "pbasc_ideal.toml",
        "[nodes.plant]\nclock = { drift_ppb = 9000000000000000000 }\n",
    );
    let dir = project(&[("n.toml", &text)]);
    check_and_run_refused(
        dir.path(),
        "n.toml",
        &[],
        &["`nodes.plant.clock.drift_ppb`", "1000000"],
    );
}

#[test]
fn clock_offset_beyond_100_days_is_refused() {
    let text = bundled(
        "pbasc_ideal.toml",
        "[nodes.controller]\nclock = { offset_ns = -9000000000000000000 }\n",
    );
    let dir = project(&[("n.toml", &text)]);
    expect_input_error(
        dir.path(),
        &["check", "n.toml"],
        &["`nodes.controller.clock.offset_ns`", "8640000000000000"],
    );
}

// ---- soft limits: rows and timer events ---------------------------------------------------

#[test]
fn log_period_of_one_ns_is_refused_with_the_row_estimate_and_the_limit() {
    let set = "simulation.log_period=\"1 ns\"";
    // oscillator: 10 s / 1 ns + 1 rows.
    let dir = project(&[("o.toml", &bundled("oscillator.toml", ""))]);
    check_and_run_refused(
        dir.path(),
        "o.toml",
        &["--set", set],
        &[
            "`simulation.log_period`",
            "10000000001 rows",
            "10000000 rows",
            "--allow-large",
        ],
    );
    // plant: 1 s / 1 ns + 1.
    let dir = project(&[("p.toml", &plant_scenario("robots/pbasc_arm.urdf"))]);
    check_and_run_refused(
        dir.path(),
        "p.toml",
        &["--set", set],
        &[
            "`simulation.log_period`",
            "1000000001 rows",
            "10000000 rows",
        ],
    );
    // pbasc: 20 s / 1 ns + 1.
    let dir = project(&[("b.toml", &bundled("pbasc_ideal.toml", ""))]);
    check_and_run_refused(
        dir.path(),
        "b.toml",
        &["--set", set],
        &[
            "`simulation.log_period`",
            "20000000001 rows",
            "10000000 rows",
        ],
    );
}

#[test]
fn sampling_periods_of_one_ns_are_refused_with_the_event_estimate() {
    let dir = project(&[
        ("o.toml", &bundled("oscillator.toml", "")),
        ("f.toml", &bundled("fsp_ideal.toml", "")),
        ("g.toml", &bundled("pbasc_ideal.toml", "")),
        ("n.toml", &bundled("pbasc_nodes.toml", "")),
    ]);
    let d = dir.path();
    // oscillator: 10 s / 1 ns + 1 sampler events.
    check_and_run_refused(
        d,
        "o.toml",
        &["--set", "sampling.period=\"1 ns\""],
        &[
            "`sampling.period`",
            "10000000001",
            "100000000",
            "--allow-large",
        ],
    );
    // FSP: 20 s / 1 ns + 1 samples (also the rows of samples.csv).
    expect_input_error(
        d,
        &["check", "f.toml", "--set", "sampling.period=\"1 ns\""],
        &["`sampling.period`", "20000000001"],
    );
    // Γ_d: at most one sample per T_min (T_max = 1 us keeps N_max = 1000 below its limit).
    expect_input_error(
        d,
        &[
            "check",
            "g.toml",
            "--set",
            "sampling.t_min=\"1 ns\"",
            "--set",
            "sampling.delta=\"1 ns\"",
            "--set",
            "sampling.t_max=\"1 us\"",
        ],
        &["`sampling.t_min`", "20000000001"],
    );
    // A background task every ns (the clock is 100 ppm fast: 20 s x 1.0001 / 1 ns + 1
    // releases, plus 2001 samples of T_min = 10 ms), each job at least 3 schedule rows.
    expect_input_error(
        d,
        &[
            "check",
            "n.toml",
            "--set",
            "nodes.plant.background.0.period=\"1 ns\"",
        ],
        &[
            "`nodes.plant.background.0.period`",
            "schedule_plant.csv",
            "60006006006 rows",
            "20002002002 jobs",
        ],
    );
}

#[test]
fn gamma_d_decision_work_is_bounded() {
    // N_max = T_max / Δ evaluations of h_d per sample at most.
    let dir = project(&[("g.toml", &bundled("pbasc_ideal.toml", ""))]);
    expect_input_error(
        dir.path(),
        &[
            "check",
            "g.toml",
            "--set",
            "sampling.t_max=\"100000 s\"",
            "--set",
            "sampling.delta=\"1 ms\"",
        ],
        &["`sampling.t_max`", "100000000", "1000000", "--allow-large"],
    );
}

#[test]
fn sampling_durations_beyond_100_days_are_refused() {
    let dir = project(&[
        ("f.toml", &bundled("fsp_ideal.toml", "")),
        ("o.toml", &bundled("oscillator.toml", "")),
    ]);
    expect_input_error(
        dir.path(),
        &["check", "f.toml", "--set", "sampling.period=\"5124095 h\""],
        &["`sampling.period`", "100 days"],
    );
    expect_input_error(
        dir.path(),
        &["check", "o.toml", "--set", "sampling.period=\"5124095 h\""],
        &["`sampling.period`", "100 days"],
    );
}

/// `--allow-large` lifts the soft limits (rows, timer events, Γ_d work) for `check`, never a
/// hard one (clock drift).
#[test]
fn allow_large_lifts_soft_limits_only() {
    use kairos::scenario::load_str;
    let osc = root().join("scenarios/oscillator.toml");
    let text = std::fs::read_to_string(&osc).unwrap();
    for set in ["simulation.log_period=\"1 ns\"", "sampling.period=\"1 ns\""] {
        let mut l = load_str(&osc, text.clone(), &[set.to_string()]).unwrap();
        assert!(
            kairos::experiment::prepare(&l).is_err(),
            "{set}: refused by default"
        );
        l.allow_large = true;
        kairos::experiment::prepare(&l).unwrap_or_else(|e| panic!("{set} with allow_large: {e}"));
    }
    let g = root().join("scenarios/pbasc_ideal.toml");
    let text = std::fs::read_to_string(&g).unwrap();
    let set = ["sampling.t_max=\"100000 s\"".to_string()];
    let mut l = load_str(&g, text.clone(), &set).unwrap();
    assert!(kairos::experiment::prepare(&l).is_err());
    l.allow_large = true;
    kairos::experiment::prepare(&l).unwrap_or_else(|e| panic!("{e}"));
    // Hard limits stay.
    let drift = format!("{text}\n[nodes.plant]\nclock = {{ drift_ppb = 2000000 }}\n");
    let mut l = load_str(&g, drift, &[]).unwrap();
    l.allow_large = true;
    let e = kairos::experiment::prepare(&l).unwrap_err();
    assert_eq!(e.key.as_deref(), Some("nodes.plant.clock.drift_ppb"), "{e}");
}

/// The bundled robots pass the inertia checks (physical, positive definite, triangle).
#[test]
fn bundled_robots_pass_the_inertia_checks() {
    for r in ["pbasc_arm.urdf", "ur5_like.urdf"] {
        kairos::dynamics::Chain::from_urdf_file(&root().join("scenarios/robots").join(r))
            .unwrap_or_else(|e| panic!("{r}: {e}"));
    }
}

/// The guarded binary itself works on a good scenario (the guard is not what refuses).
#[test]
fn guarded_check_of_a_good_scenario_succeeds() {
    let dir = project(&[("o.toml", &bundled("oscillator.toml", ""))]);
    kairos_bounded(dir.path())
        .args(["check", "o.toml"])
        .assert()
        .success();
}

/// Node-kernel timers at the edges of the accepted ranges (periods, offsets, execution times,
/// deadlines and context switches near `u64::MAX` ns; drift and offset at their limits) use
/// checked arithmetic: the run ends normally instead of panicking on an instant overflow.
#[test]
fn node_timers_at_the_range_edges_run_without_overflow() {
    let dir = project(&[("n.toml", &bundled("pbasc_nodes.toml", ""))]);
    let huge = "\"5124095 h\"";
    let sets = [
        "simulation.duration=\"200 ms\"".to_string(),
        format!("nodes.plant.background.0.period={huge}"),
        format!("nodes.plant.background.0.offset={huge}"),
        format!("nodes.plant.background.0.segments.0.exec.constant={huge}"),
        format!("nodes.plant.sampler.deadline={huge}"),
        format!("nodes.controller.context_switch={huge}"),
        "nodes.plant.clock.drift_ppb=-1000000".to_string(),
        "nodes.controller.clock.drift_ppb=1000000".to_string(),
        "nodes.controller.clock.offset_ns=8640000000000000".to_string(),
    ];
    let mut cmd = kairos_bounded(dir.path());
    cmd.args(["run", "n.toml", "--out", "out", "--no-plots", "-q"]);
    for s in &sets {
        cmd.args(["--set", s]);
    }
    cmd.assert().success();
    assert!(dir.path().join("out/schedule_plant.csv").is_file());
}

// ---- values that pass the checks and fail while running -----------------------------------

/// An LTI plant whose `b` holds the largest double: its block exponential is beyond the range
/// nalgebra's scaling and squaring computes in (it panicked on a singular Padé denominator).
/// The run must stop with exit 1 naming the loop, write nothing, and not panic.
#[test]
fn lti_matrix_of_1e308_stops_the_run_with_exit_1_not_a_panic() {
    let text = bundled("pendulum_etc.toml", "");
    let old = "b = [[0.0], [1.0], [0.0], [-2.0]]";
    assert!(text.contains(old));
    for b in ["1.7976931348623157e308", "1e300", "-1e40"] {
        let dir = project(&[(
            "p.toml",
            &text.replacen(old, &format!("b = [[{b}], [1.0], [0.0], [-2.0]]"), 1),
        )]);
        let out = kairos_bounded(dir.path())
            .args(["run", "p.toml", "--out", "out", "--no-plots", "-q"])
            .args(["--set", "simulation.duration=\"50 ms\""])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "b = {b}: {stderr}");
        assert!(
            stderr.contains("loop 'periodic'") && stderr.contains("no longer finite"),
            "b = {b}: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "b = {b}: {stderr}");
        assert!(
            !dir.path().join("out").exists(),
            "b = {b}: a failed run wrote its output"
        );
    }
}

/// An LTI plant whose `a` holds -1e300: nalgebra's exponential did not return (the run
/// never ended). It must stop with exit 1 naming the loop, within the guard's time limit.
#[test]
fn lti_matrix_of_minus_1e300_stops_the_run_instead_of_hanging() {
    let text = bundled("dc_servo_wifi.toml", "");
    let old = "a = [[0.0, 1.0], [0.0, -1.0]]";
    assert!(text.contains(old));
    let dir = project(&[(
        "d.toml",
        &text.replacen(old, "a = [[0.0, 1.0], [-1e300, -1.0]]", 1),
    )]);
    let out = kairos_bounded(dir.path())
        .args(["run", "d.toml", "--out", "out", "--no-plots", "-q"])
        .args(["--set", "simulation.duration=\"50 ms\""])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("loop 's1'") && stderr.contains("no longer finite"),
        "{stderr}"
    );
    assert!(!dir.path().join("out").exists());
}

/// A reference of the largest double: the run is valid and succeeds, and its plots are drawn
/// (plotters' tick search looped forever on the infinite axis width the padding made).
#[test]
fn plots_of_values_near_the_largest_double_are_drawn_without_hanging() {
    let text = bundled("pbasc_control.toml", "");
    let old = "kind = \"constant\"\nvalue = 0.0";
    assert!(text.contains(old));
    let dir = project(&[(
        "p.toml",
        &text.replacen(
            old,
            "kind = \"constant\"\nvalue = 1.7976931348623157e308",
            1,
        ),
    )]);
    kairos_bounded(dir.path())
        .args(["run", "p.toml", "--out", "out", "-q"])
        .args(["--set", "simulation.duration=\"50 ms\""])
        .assert()
        .success();
    for f in ["loop_arm_outputs.svg", "loop_arm_error.svg", "report.html"] {
        assert!(dir.path().join("out").join(f).is_file(), "{f} missing");
    }
}

/// A stiff oscillator (damping 1e15 N s/m under dopri5) exhausts the step attempts of a
/// segment: exit 1, and the message names the scenario keys to change, not an internal field.
#[test]
fn too_many_integration_steps_names_the_integrator_keys() {
    let text = bundled("oscillator.toml", "");
    let old = "damping_n_s_per_m = 0.4";
    assert!(text.contains(old));
    let dir = project(&[("o.toml", &text.replacen(old, "damping_n_s_per_m = 1e15", 1))]);
    let out = kairos_bounded(dir.path())
        .args(["run", "o.toml", "--out", "out", "--no-plots", "-q"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("too many integration steps"), "{stderr}");
    assert!(stderr.contains("`simulation.integrator.rtol`"), "{stderr}");
    assert!(!stderr.contains("Workspace"), "{stderr}");
    assert!(!dir.path().join("out").exists());
}

/// A controller task released every 1 us with a 2 ms execution (dc_servo_pid's sampler at
/// 1 us): the jobs queue up by the thousand. The node kernel scanned every queued job at
/// every event (100 ms took over a minute, quadratic in the run); it must finish in seconds.
#[test]
fn an_overloaded_node_cpu_runs_in_time_linear_in_its_backlog() {
    let text = bundled("dc_servo_pid.toml", "");
    let old = "period = \"6 ms\"";
    assert!(text.contains(old));
    let dir = project(&[("s.toml", &text.replacen(old, "period = \"1 us\"", 1))]);
    kairos_bounded(dir.path())
        .args(["run", "s.toml", "--out", "out", "--no-plots", "-q"])
        .args(["--set", "simulation.duration=\"100 ms\""])
        .assert()
        .success();
    assert!(dir.path().join("out/summary.json").is_file());
}

// ---- errors under --set ------------------------------------------------------------------

/// Whether stderr carries a `o.toml:LINE:COL` location.
fn located(err: &str) -> bool {
    err.match_indices("o.toml:")
        .any(|(i, m)| err[i + m.len()..].starts_with(|c: char| c.is_ascii_digit()))
}

#[test]
fn an_error_at_an_overridden_key_names_the_set_and_no_line_of_the_rewritten_text() {
    let dir = project(&[("o.toml", &bundled("oscillator.toml", ""))]);
    let err = expect_input_error(
        dir.path(),
        &["check", "o.toml", "--set", "plant.mass_kg=-1"],
        &["`plant.mass_kg`", "comes from --set plant.mass_kg=-1"],
    );
    // The file's first line that is not a comment is far from where the rewritten text put
    // the key; no `o.toml:L:C` may be printed for a value the file does not hold.
    assert!(!located(&err), "{err}");
    // A second override, of a duration.
    let err = expect_input_error(
        dir.path(),
        &["check", "o.toml", "--set", "sampling.period=\"0 s\""],
        &["`sampling.period`", "comes from --set"],
    );
    assert!(!located(&err), "{err}");
}

#[test]
fn an_error_elsewhere_under_set_is_located_in_the_file_as_written() {
    let text = bundled("oscillator.toml", "")
        .replace("stiffness_n_per_m = 4.0", "stiffness_n_per_m = -4.0");
    let line = text
        .lines()
        .position(|l| l.starts_with("stiffness_n_per_m"))
        .unwrap()
        + 1;
    let dir = project(&[("o.toml", &text)]);
    expect_input_error(
        dir.path(),
        &["check", "o.toml", "--set", "sampling.period=\"200 ms\""],
        &[&format!("o.toml:{line}:1"), "`plant.stiffness_n_per_m`"],
    );
}
