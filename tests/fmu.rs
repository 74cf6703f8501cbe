//! FMU plants (`[loops.plant] kind = "fmu"`, docs/control-loops.md): the test FMUs of
//! `fmu_support` (a mass-spring-damper, FMI 2.0 and 3.0, Model Exchange and Co-Simulation)
//! against the native LTI plant of the same system, their events against the analytic
//! solution, and bad FMUs against `kairos check`.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use rand::{Rng, SeedableRng};

use crate::fmu_support::{self, C, K, M, Variant};
use crate::guard::expect_input_error;

/// A directory under the target directory for the test FMUs (built once per test binary).
fn work() -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join("fmu_tests")
}

/// The good FMU of FMI `version`, built once.
fn good(version: u8) -> PathBuf {
    static BUILT: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    let (a, b) = BUILT.get_or_init(|| {
        // Its own directory: the other tests' directories beside it stay.
        let w = work().join("fmus");
        let _ = std::fs::remove_dir_all(&w);
        let mut out = Vec::new();
        for v in [2u8, 3] {
            let fmu = w.join(format!("msd{v}.fmu"));
            fmu_support::build(&w.join(format!("build{v}")), &fmu, &Variant::good(v));
            out.push(fmu);
        }
        (out[0].clone(), out[1].clone())
    });
    if version == 2 { a.clone() } else { b.clone() }
}

/// A control scenario with one loop whose plant table is `plant`, run for `duration`.
fn scenario(plant: &str, duration: &str, controller: &str) -> String {
    format!(
        r#"[simulation]
kind = "control"
duration = "{duration}"
log_period = "10 ms"
[[loops]]
name = "msd"
[loops.plant]
{plant}
[loops.sampler]
kind = "periodic"
period = "10 ms"
[loops.controller]
{controller}
[loops.cost]
q_x = [[1.0, 0.0], [0.0, 0.5]]
r = [[0.1]]
"#
    )
}

/// The native LTI plant of the test model with x(0) = (1, 0).
fn lti_plant() -> String {
    format!(
        "kind = \"lti\"\na = [[0.0, 1.0], [{}, {}]]\nb = [[0.0], [{}]]\nc = [[1.0, 0.0], [0.0, 1.0]]\nx0 = [1.0, 0.0]",
        fmt(-K / M),
        fmt(-C / M),
        fmt(1.0 / M)
    )
}

fn fmt(v: f64) -> String {
    format!("{v:?}")
}

fn fmu_plant(fmu: &Path, mode: &str, outputs: &str) -> String {
    format!(
        "kind = \"fmu\"\npath = \"{}\"\nmode = \"{mode}\"\ninputs = [\"F\"]\noutputs = {outputs}\nstart = {{ x = 1.0 }}",
        fmu.display()
    )
}

const FEEDBACK: &str = "kind = \"state_feedback\"\nk = [[3.0, 1.5]]";

fn run(
    text: &str,
) -> (
    serde_json::Value,
    std::collections::BTreeMap<String, Vec<u8>>,
) {
    let path = work().join("scenario.toml");
    crate::scenarios::run_text(&path, text.to_string(), &[])
}

/// The column `name` of trace.csv.
fn trace(files: &std::collections::BTreeMap<String, Vec<u8>>, name: &str) -> Vec<f64> {
    let text = String::from_utf8(files["trace.csv"].clone()).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let i = header
        .iter()
        .position(|c| *c == name)
        .unwrap_or_else(|| panic!("trace.csv has no column {name}: {header:?}"));
    lines
        .map(|l| l.split(',').nth(i).unwrap().parse().unwrap())
        .collect()
}

fn cost(s: &serde_json::Value) -> f64 {
    s["loops"][0]["cost"]["integral"].as_f64().unwrap()
}

#[test]
fn fmu_derivatives_equal_lti_a_x_plus_b_u_exactly() {
    let a = nalgebra::DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -K / M, -C / M]);
    let b = nalgebra::DMatrix::from_row_slice(2, 1, &[0.0, 1.0 / M]);
    for v in [2u8, 3] {
        let fmu = good(v);
        let text = scenario(
            &fmu_plant(&fmu, "model_exchange", "[\"x\", \"v\"]"),
            "1 s",
            FEEDBACK,
        );
        let path = work().join("derivatives.toml");
        let l = kairos::scenario::load_str(&path, text, &[]).unwrap();
        let spec = kairos::fmu::FmuSpec {
            path: fmu.clone(),
            mode: Some(kairos::fmu::Mode::ModelExchange),
            inputs: vec!["F".into()],
            outputs: vec!["x".into(), "v".into()],
            start: Default::default(),
            tolerance: None,
            step: None,
        };
        let w = kairos::fmu::Weights {
            q_x: nalgebra::DMatrix::zeros(2, 2),
            q_y: nalgebra::DMatrix::zeros(2, 2),
            r: nalgebra::DMatrix::zeros(1, 1),
        };
        let mut p = kairos::fmu::FmuPlant::new(&l, "loops.0.plant", &spec, "msd", w).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        for _ in 0..1000 {
            let x = nalgebra::DVector::from_fn(2, |_, _| rng.random_range(-10.0..10.0));
            let u = nalgebra::DVector::from_fn(1, |_, _| rng.random_range(-10.0..10.0));
            let t = rng.random_range(0.0..5.0);
            let dx = p.derivatives(t, x.as_slice(), u.as_slice()).unwrap();
            let want = &a * &x + &b * &u;
            for i in 0..2 {
                assert_eq!(
                    dx[i].to_bits(),
                    want[i].to_bits(),
                    "FMI {v}: derivative {i} at x = {x:?}, u = {u:?}: {} vs {}",
                    dx[i],
                    want[i]
                );
            }
        }
    }
}

#[test]
fn fmu_loop_equals_the_lti_loop_me_and_cs_fmi2_and_fmi3() {
    let (lti, _) = run(&scenario(&lti_plant(), "5 s", FEEDBACK));
    let j_lti = cost(&lti);
    assert!(j_lti > 0.1, "the loop has a cost to compare: {j_lti}");
    for v in [2u8, 3] {
        for (mode, rel) in [("model_exchange", 1e-7), ("co_simulation", 1e-5)] {
            let (s, files) = run(&scenario(
                &fmu_plant(&good(v), mode, "[\"x\", \"v\"]"),
                "5 s",
                FEEDBACK,
            ));
            let j = cost(&s);
            assert!(
                ((j - j_lti) / j_lti).abs() <= rel,
                "FMI {v} {mode}: J = {j}, LTI J = {j_lti}, relative {:e} > {rel:e}",
                ((j - j_lti) / j_lti).abs()
            );
            let lp = &s["loops"][0];
            assert_eq!(lp["fmu"]["mode"], mode);
            // The keys docs/control-loops.md lists for the mode, and no other.
            let mut keys: Vec<&str> = lp["fmu"]
                .as_object()
                .expect("an fmu object")
                .keys()
                .map(String::as_str)
                .collect();
            keys.sort_unstable();
            let mut want = vec!["fmi_version", "mode"];
            want.extend(match mode {
                "model_exchange" => &[
                    "rhs_calls",
                    "steps",
                    "rejected_steps",
                    "state_events",
                    "time_events",
                    "step_events",
                ][..],
                _ => &["do_steps"][..],
            });
            want.sort_unstable();
            assert_eq!(keys, want, "FMI {v} {mode}");
            assert_eq!(lp["fmu"]["fmi_version"], if v == 2 { "2.0" } else { "3.0" });
            assert_eq!(lp["samples_sent"], lti["loops"][0]["samples_sent"]);
            // The trace follows the LTI trace to the same tolerance (scaled by the state's size).
            let x_fmu = trace(&files, "msd.x1");
            let (_, lti_files) = run(&scenario(&lti_plant(), "5 s", FEEDBACK));
            let x_lti = trace(&lti_files, "msd.x1");
            assert_eq!(x_fmu.len(), x_lti.len());
            for (a, b) in x_fmu.iter().zip(&x_lti) {
                assert!((a - b).abs() <= 10.0 * rel, "FMI {v} {mode}: x1 {a} vs {b}");
            }
        }
    }
}

/// The zero crossings of the free response x(t) = e^{−σt}(cos ω t + (σ/ω) sin ω t) on (0, T]:
/// ω t = π − atan(ω/σ) + jπ.
fn analytic_crossings(t_end: f64) -> u64 {
    let sigma = C / (2.0 * M);
    let w = (K / M - sigma * sigma).sqrt();
    let first = std::f64::consts::PI - (w / sigma).atan();
    let mut n = 0;
    while (first + n as f64 * std::f64::consts::PI) / w <= t_end {
        n += 1;
    }
    n
}

#[test]
fn fmu_state_events_count_the_analytic_crossings_and_the_time_event_lands_exactly() {
    let t_end = 10.0;
    let n = analytic_crossings(t_end);
    assert!(n >= 5, "the free response crosses zero several times: {n}");
    for v in [2u8, 3] {
        let (s, files) = run(&scenario(
            &fmu_plant(
                &good(v),
                "model_exchange",
                "[\"x\", \"v\", \"crossings\", \"t_event\"]",
            ),
            "10 s",
            "kind = \"state_feedback\"\nk = [[0.0, 0.0, 0.0, 0.0]]",
        ));
        let f = &s["loops"][0]["fmu"];
        assert_eq!(f["state_events"].as_u64().unwrap(), n, "FMI {v}: {f}");
        assert_eq!(f["time_events"].as_u64().unwrap(), 1, "FMI {v}: {f}");
        let crossings = trace(&files, "msd.y3");
        assert_eq!(
            *crossings.last().unwrap(),
            n as f64,
            "FMI {v}: counted by the FMU"
        );
        let t_event = trace(&files, "msd.y4");
        assert_eq!(
            t_event.last().unwrap().to_bits(),
            1.234f64.to_bits(),
            "FMI {v}"
        );
        // Each crossing is counted when x has changed sign: before the first analytic
        // crossing the count is 0, after it 1.
        let sigma = C / (2.0 * M);
        let w = (K / M - sigma * sigma).sqrt();
        let t1 = (std::f64::consts::PI - (w / sigma).atan()) / w;
        let k = (t1 / 0.01).floor() as usize;
        assert_eq!(crossings[k], 0.0, "FMI {v}: at row {k}");
        assert_eq!(crossings[k + 1], 1.0, "FMI {v}: at row {}", k + 1);
    }
}

#[test]
fn fmu_runs_are_deterministic() {
    let text = scenario(
        &fmu_plant(&good(3), "model_exchange", "[\"x\", \"v\"]"),
        "2 s",
        FEEDBACK,
    );
    let (a, fa) = run(&text);
    let (b, fb) = run(&text);
    assert_eq!(a, b);
    assert_eq!(fa, fb);
}

/// A scenario around the FMU at `fmu` named in `dir`, as `kairos check` reads it.
fn check_bad(dir: &Path, plant: &str, needles: &[&str]) {
    let body = scenario(plant, "1 s", FEEDBACK);
    std::fs::write(dir.join("bad.toml"), body).unwrap();
    expect_input_error(dir, &["check", "bad.toml"], needles);
}

#[test]
fn bad_fmus_exit_2_at_the_key_with_the_reason() {
    let dir = work().join("bad");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let plant = |file: &str| {
        format!("kind = \"fmu\"\npath = \"{file}\"\ninputs = [\"F\"]\noutputs = [\"x\", \"v\"]")
    };
    // The good one passes.
    std::fs::copy(good(2), dir.join("good.fmu")).unwrap();
    std::fs::write(
        dir.join("ok.toml"),
        scenario(&plant("good.fmu"), "1 s", FEEDBACK),
    )
    .unwrap();
    crate::guard::kairos_bounded(&dir)
        .args(["check", "ok.toml"])
        .assert()
        .success();
    // Not a zip.
    std::fs::write(dir.join("junk.fmu"), b"this is not a zip archive").unwrap();
    check_bad(
        &dir,
        &plant("junk.fmu"),
        &["loops.0.plant.path", "junk.fmu", "not a zip"],
    );
    // A missing file.
    check_bad(
        &dir,
        &plant("none.fmu"),
        &["loops.0.plant.path", "none.fmu", "cannot be opened"],
    );
    // A directory, and a FIFO (opening it would block until something writes to it).
    std::fs::create_dir_all(dir.join("dir.fmu")).unwrap();
    check_bad(
        &dir,
        &plant("dir.fmu"),
        &["loops.0.plant.path", "dir.fmu", "not a regular file"],
    );
    #[cfg(unix)]
    {
        let fifo = dir.join("fifo.fmu");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        assert!(made.unwrap().success(), "mkfifo {}", fifo.display());
        check_bad(
            &dir,
            &plant("fifo.fmu"),
            &["loops.0.plant.path", "fifo.fmu", "not a regular file"],
        );
    }
    let variant = |name: &str, v: Variant| {
        fmu_support::build(&dir.join(format!("build_{name}")), &dir.join(name), &v);
    };
    variant(
        "no_md.fmu",
        Variant {
            no_model_description: true,
            ..Variant::good(2)
        },
    );
    check_bad(
        &dir,
        &plant("no_md.fmu"),
        &["loops.0.plant.path", "no modelDescription.xml"],
    );
    variant(
        "fmi1.fmu",
        Variant {
            fmi_version_text: Some("1.0".into()),
            ..Variant::good(2)
        },
    );
    check_bad(
        &dir,
        &plant("fmi1.fmu"),
        &[
            "loops.0.plant.path",
            "fmiVersion = `1.0`",
            "FMI 2.0 and 3.0",
        ],
    );
    variant(
        "no_bin.fmu",
        Variant {
            no_binary: true,
            ..Variant::good(3)
        },
    );
    check_bad(
        &dir,
        &plant("no_bin.fmu"),
        &[
            "loops.0.plant.path",
            "binaries/x86_64-linux/msd.so",
            "no binary for this platform",
        ],
    );
    variant(
        "no_sym.fmu",
        Variant {
            omit: vec!["fmi2GetDerivatives"],
            ..Variant::good(2)
        },
    );
    check_bad(
        &dir,
        &plant("no_sym.fmu"),
        &[
            "loops.0.plant.path",
            "fmi2GetDerivatives",
            "does not export",
        ],
    );
    // The same FMU serves Co-Simulation, which does not need the missing function.
    std::fs::write(
        dir.join("cs.toml"),
        scenario(
            &format!("{}\nmode = \"co_simulation\"", plant("no_sym.fmu")),
            "1 s",
            FEEDBACK,
        ),
    )
    .unwrap();
    crate::guard::kairos_bounded(&dir)
        .args(["check", "cs.toml"])
        .assert()
        .success();
    check_bad(
        &dir,
        &format!(
            "{}\nmode = \"co_simulation\"\nstep = \"0 s\"",
            plant("good.fmu")
        ),
        &["loops.0.plant.step", "positive"],
    );
    variant(
        "no_dostep.fmu",
        Variant {
            omit: vec!["fmi3DoStep"],
            ..Variant::good(3)
        },
    );
    check_bad(
        &dir,
        &format!("{}\nmode = \"co_simulation\"", plant("no_dostep.fmu")),
        &["loops.0.plant.path", "fmi3DoStep", "co_simulation"],
    );
    variant(
        "escape.fmu",
        Variant {
            extra: Some(("../escape.txt".into(), b"out".to_vec())),
            ..Variant::good(2)
        },
    );
    check_bad(
        &dir,
        &plant("escape.fmu"),
        &["loops.0.plant.path", "../escape.txt", "leaves the archive"],
    );
    assert!(!dir.join("escape.txt").exists() && !work().join("escape.txt").exists());
    // Variables.
    let with = |inputs: &str, outputs: &str, extra: &str| {
        format!(
            "kind = \"fmu\"\npath = \"good.fmu\"\ninputs = {inputs}\noutputs = {outputs}\n{extra}"
        )
    };
    check_bad(
        &dir,
        &with("[\"Q\"]", "[\"x\", \"v\"]", ""),
        &["loops.0.plant.inputs.0", "unknown variable `Q`"],
    );
    check_bad(
        &dir,
        &with("[\"F\"]", "[\"x\", \"w\"]", ""),
        &["loops.0.plant.outputs.1", "unknown variable `w`"],
    );
    check_bad(
        &dir,
        &with("[\"F\"]", "[\"x\", \"F\"]", ""),
        &[
            "loops.0.plant.outputs.1",
            "`F`",
            "causality `input`",
            "input of the FMU",
        ],
    );
    check_bad(
        &dir,
        &with("[\"x\"]", "[\"x\", \"v\"]", ""),
        &["loops.0.plant.inputs.0", "`x`", "not `input`"],
    );
    check_bad(
        &dir,
        &with("[\"F\"]", "[\"x\", \"v\"]", "start = { k = 4.0, q = 1.0 }"),
        &["loops.0.plant.start.q", "unknown variable `q`"],
    );
    check_bad(
        &dir,
        &with("[\"F\"]", "[\"x\", \"v\"]", "start = { label = 1.0 }"),
        &["loops.0.plant.start.label", "String"],
    );
    check_bad(
        &dir,
        &with("[\"F\"]", "[\"x\", \"v\"]", "tolerance = 0.0"),
        &["loops.0.plant.tolerance", "(0, 1)"],
    );
    // The controller is checked against the FMU's shape: 2 outputs, 1 input.
    std::fs::write(
        dir.join("bad.toml"),
        scenario(
            &plant("good.fmu"),
            "1 s",
            "kind = \"state_feedback\"\nk = [[1.0, 2.0, 3.0]]",
        ),
    )
    .unwrap();
    expect_input_error(&dir, &["check", "bad.toml"], &["loops.0.controller.k"]);
    // Nothing extracted is left behind: a check with its own temporary directory leaves it
    // empty.
    let tmp = dir.join("tmp");
    std::fs::create_dir_all(&tmp).unwrap();
    crate::guard::kairos_bounded(&dir)
        .env("TMPDIR", &tmp)
        .args(["check", "ok.toml"])
        .assert()
        .success();
    assert_eq!(
        std::fs::read_dir(&tmp).unwrap().count(),
        0,
        "the extracted FMU is removed"
    );
}

#[test]
fn a_sweep_runs_fmu_plants_in_parallel_replications() {
    let dir = work().join("sweep");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(good(3), dir.join("msd.fmu")).unwrap();
    let text = format!(
        "{}[sweep]\nruns = 3\n[sweep.grid]\n\"loops.0.plant.mode\" = [\"model_exchange\", \"co_simulation\"]\n",
        scenario(
            &fmu_plant(Path::new("msd.fmu"), "model_exchange", "[\"x\", \"v\"]"),
            "2 s",
            FEEDBACK
        )
    );
    std::fs::write(dir.join("sweep.toml"), text).unwrap();
    crate::guard::kairos_bounded(&dir)
        .args(["sweep", "sweep.toml", "--out", "out"])
        .assert()
        .success();
    // Every replication of a point gives the same cost (the model has no randomness), and
    // the two modes agree to the Co-Simulation tolerance.
    let csv = std::fs::read_to_string(dir.join("out/aggregate.csv")).unwrap();
    let costs: Vec<(f64, f64, f64)> = csv
        .lines()
        .filter(|l| l.contains(",loops.0.cost.integral,"))
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!((f[2], f[3]), ("3", "0"), "three runs, none failed: {l}");
            (
                f[6].parse().unwrap(),
                f[10].parse().unwrap(),
                f[13].parse().unwrap(),
            )
        })
        .collect();
    assert_eq!(costs.len(), 2, "{csv}");
    for (mean, min, max) in &costs {
        assert_eq!(min, max, "replications agree");
        assert!(((mean - costs[0].0) / costs[0].0).abs() < 1e-5);
    }
}

/// A Python with FMPy (`KAIROS_FMPY_PYTHON`; `.ci/run` sets it to its venv's), or `None`
/// outside CI; under CI (`CI` set) a missing one fails the test.
fn fmpy_python() -> Option<PathBuf> {
    let p = std::env::var_os("KAIROS_FMPY_PYTHON").map(PathBuf::from);
    let ok = p.as_ref().is_some_and(|p| {
        std::process::Command::new(p)
            .args(["-c", "import fmpy"])
            .status()
            .is_ok_and(|s| s.success())
    });
    if !ok {
        assert!(
            std::env::var_os("CI").is_none(),
            "KAIROS_FMPY_PYTHON must name a Python with fmpy under CI (.ci/run installs it)"
        );
        eprintln!("skipped: no KAIROS_FMPY_PYTHON with fmpy");
        return None;
    }
    p
}

/// An outside check: FMPy (its own FMI loader and, for Model Exchange, SUNDIALS CVode) runs the
/// same FMU's free response, and kairos's plant-only run (u = 0, `k = 0`) gives the same x(t)
/// on the 10 ms grid: to 1e-7 for Model Exchange (both integrate to tight tolerances), to 1e-12
/// for Co-Simulation (the FMU's own RK4 in both).
#[test]
fn fmu_free_response_agrees_with_fmpy() {
    let Some(py) = fmpy_python() else { return };
    let out = work().join("fmpy");
    std::fs::create_dir_all(&out).unwrap();
    for v in [2u8, 3] {
        for (mode, fmi_type, tol) in [
            // kairos integrates at its default rtol 1e-8 and FMPy's CVode at 1e-10, so x
            // (amplitude 1) agrees to about ten times kairos's tolerance.
            ("model_exchange", "ModelExchange", 1e-7),
            // Both drive the FMU's own fixed-step RK4 (0.1 ms substeps) over the same 10 ms
            // grid: only rounding may differ.
            ("co_simulation", "CoSimulation", 1e-12),
        ] {
            let (_, files) = run(&scenario(
                &fmu_plant(&good(v), mode, "[\"x\", \"v\"]"),
                "5 s",
                "kind = \"state_feedback\"\nk = [[0.0, 0.0]]",
            ));
            let ours = trace(&files, "msd.x1");
            let csv = out.join(format!("fmpy_{v}_{mode}.csv"));
            let script = format!(
                "import fmpy, numpy\n\
                 r = fmpy.simulate_fmu({fmu:?}, fmi_type={fmi_type:?}, start_values={{'x': 1.0}}, \
                 stop_time=5.0, output_interval=0.01, relative_tolerance=1e-10, output=['x'])\n\
                 numpy.savetxt({csv:?}, numpy.column_stack([r['time'], r['x']]), delimiter=',', fmt='%.17g')\n",
                fmu = good(v).display().to_string(),
                csv = csv.display().to_string(),
            );
            let st = std::process::Command::new(&py)
                .args(["-c", &script])
                .output()
                .unwrap();
            assert!(
                st.status.success(),
                "fmpy on FMI {v} {mode}: {}",
                String::from_utf8_lossy(&st.stderr)
            );
            // FMPy adds rows at the events (the zero crossings, t = 1.234 s, before and after
            // each); keep the first row at each 10 ms grid instant.
            let mut theirs: Vec<Option<f64>> = vec![None; ours.len()];
            for l in std::fs::read_to_string(&csv).unwrap().lines() {
                let (t, x) = l.split_once(',').unwrap();
                let (t, x): (f64, f64) = (t.parse().unwrap(), x.parse().unwrap());
                let k = (t / 0.01).round();
                if (t - k * 0.01).abs() < 1e-9 && (k as usize) < theirs.len() {
                    theirs[k as usize].get_or_insert(x);
                }
            }
            let mut worst = 0.0f64;
            for (k, (x, y)) in theirs.iter().zip(&ours).enumerate() {
                let x =
                    x.unwrap_or_else(|| panic!("FMI {v} {mode}: fmpy has no row at {k} x 10 ms"));
                worst = worst.max((x - y).abs());
            }
            eprintln!("FMI {v} {mode}: max |x_fmpy - x_kairos| = {worst:e}");
            assert!(
                worst <= tol,
                "FMI {v} {mode}: max |x_fmpy − x_kairos| = {worst:e}"
            );
            // The response is not trivially zero: it starts at 1 and oscillates.
            assert!(ours.iter().any(|x| *x < -0.1), "FMI {v} {mode}");
        }
    }
}
