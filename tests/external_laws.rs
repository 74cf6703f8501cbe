//! Laws supplied by the caller of a run: `controller = { kind = "python" }` loops get their law
//! from `RunOptions::controllers` (the Python module's `controllers=`; `docs/python.md`). Here the
//! laws are written in Rust, so the hook is tested without Python: an external law wrapping a
//! built-in one gives the built-in run byte for byte, it is called at the instants the timing
//! rules give (computed here from the period and the CPU segment), its failure stops the run
//! with the loop and the time, and every misuse is a clear error.

use crate::scenarios::kairos;
use kairos::control::law::{ControlLaw, ExternalLaw, ExternalLawError, StateFeedback};
use kairos::control::pid::{Pid, PidParams};
use kairos::experiment::{self, ExternalLaws, LawFactory, RunError, RunOptions};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

fn bundled(name: &str) -> (PathBuf, String) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios")
        .join(format!("{name}.toml"));
    let text = std::fs::read_to_string(&path).unwrap();
    (path, text)
}

/// `text` with every `[loops.controller]` table's body replaced by `kind = "python"`.
fn pythonised(text: &str) -> String {
    let mut out = String::new();
    let mut skipping = false;
    for line in text.lines() {
        if skipping && line.starts_with('[') {
            skipping = false;
        }
        if !skipping {
            out.push_str(line);
            out.push('\n');
        }
        if line == "[loops.controller]" {
            out.push_str("kind = \"python\"\n");
            skipping = true;
        }
    }
    out
}

fn run_with(
    path: &Path,
    text: String,
    controllers: ExternalLaws,
) -> Result<(serde_json::Value, BTreeMap<String, Vec<u8>>), RunError> {
    let l = kairos::scenario::load_str(path, text, &[]).unwrap_or_else(|e| panic!("{e}"));
    let prepared =
        experiment::prepare(&l).unwrap_or_else(|e| panic!("a python loop is valid: {e}"));
    let r = experiment::run(
        &prepared,
        &RunOptions {
            outputs: true,
            controllers,
            ..Default::default()
        },
    )?;
    Ok((r.summary, r.files.into_iter().collect()))
}

/// A built-in law behind the external hook, recording the simulated time of every call.
struct Wrapped {
    law: Box<dyn ControlLaw>,
    calls: Arc<Mutex<Vec<f64>>>,
}

impl ExternalLaw for Wrapped {
    fn compute(
        &mut self,
        t_s: f64,
        y: &[f64],
        r: &[f64],
        h_s: f64,
        u: &mut [f64],
    ) -> Result<(), ExternalLawError> {
        self.calls.lock().unwrap().push(t_s);
        self.law.compute(y, r, h_s, u);
        Ok(())
    }
}

fn servo_pid() -> Pid {
    // The parameters of scenarios/dc_servo_pid.toml.
    Pid::new(PidParams {
        k: 0.96,
        ti_s: Some(0.12),
        td_s: 0.049,
        n: 10.0,
        b: 0.5,
        u_min: f64::NEG_INFINITY,
        u_max: f64::INFINITY,
        tt_s: None,
    })
    .unwrap()
}

fn one(name: &str, f: LawFactory) -> ExternalLaws {
    let mut c = ExternalLaws::default();
    c.insert(name, f);
    c
}

#[test]
fn an_external_pid_gives_the_builtin_run_byte_for_byte_at_the_cpu_instants() {
    let (path, text) = bundled("dc_servo_pid");
    let (want, want_files) = run_with(&path, text.clone(), ExternalLaws::default()).unwrap();
    let calls = Arc::new(Mutex::new(Vec::new()));
    let c = calls.clone();
    let factory: LawFactory = Arc::new(move || {
        Box::new(Wrapped {
            law: Box::new(servo_pid()),
            calls: c.clone(),
        })
    });
    let (got, files) = run_with(&path, pythonised(&text), one("servo", factory)).unwrap();
    assert_eq!(got, want);
    for name in ["trace.csv", "samples.csv", "schedule_servo.controller.csv"] {
        assert!(files[name] == want_files[name], "{name} differs");
    }
    // Samples at k * 6 ms; the 2 ms `compute` segment ends 2 ms later, while t <= 2 s.
    let calls = calls.lock().unwrap();
    let expected: Vec<f64> = (0..)
        .map(|k| k as f64 * 0.006 + 0.002)
        .take_while(|t| *t <= 2.0 + 1e-12)
        .collect();
    assert_eq!(calls.len(), expected.len());
    assert_eq!(calls.len() as u64, got["loops"][0]["samples_received"]);
    for (t, e) in calls.iter().zip(&expected) {
        assert!((t - e).abs() < 1e-12, "{t} {e}");
    }
}

#[test]
fn external_state_feedback_gives_the_builtin_periodic_and_event_triggered_loops() {
    let (path, text) = bundled("pendulum_etc");
    let (want, want_files) = run_with(&path, text.clone(), ExternalLaws::default()).unwrap();
    let k = nalgebra::DMatrix::from_row_slice(
        1,
        4,
        &[
            -9.14630395329533,
            -10.678214741038664,
            -67.45392423597734,
            -13.821336053431578,
        ],
    );
    let mut c = ExternalLaws::default();
    let calls: Vec<Arc<Mutex<Vec<f64>>>> = (0..2).map(|_| Arc::default()).collect();
    for (name, log) in ["periodic", "etc"].into_iter().zip(&calls) {
        let (k, log) = (k.clone(), log.clone());
        c.insert(
            name,
            Arc::new(move || {
                Box::new(Wrapped {
                    law: Box::new(StateFeedback::new(k.clone(), None).unwrap()),
                    calls: log.clone(),
                })
            }),
        );
    }
    let (got, files) = run_with(&path, pythonised(&text), c).unwrap();
    assert_eq!(got, want);
    assert!(files["trace.csv"] == want_files["trace.csv"]);
    assert!(files["samples.csv"] == want_files["samples.csv"]);
    for (i, log) in calls.iter().enumerate() {
        assert_eq!(
            log.lock().unwrap().len() as u64,
            got["loops"][i]["samples_received"]
        );
    }
    // The event-triggered loop computes far less often than the periodic one.
    assert!(calls[1].lock().unwrap().len() * 3 < calls[0].lock().unwrap().len());
}

#[derive(Debug)]
struct Boom(f64);
impl std::fmt::Display for Boom {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "boom at {}", self.0)
    }
}
impl std::error::Error for Boom {}

/// Fails at its first call after `after` seconds; returns `value` before.
struct FailsAfter {
    after: f64,
    value: f64,
}

impl ExternalLaw for FailsAfter {
    fn compute(
        &mut self,
        t_s: f64,
        _y: &[f64],
        _r: &[f64],
        _h_s: f64,
        u: &mut [f64],
    ) -> Result<(), ExternalLawError> {
        if t_s > self.after {
            return Err(Box::new(Boom(t_s)));
        }
        u[0] = self.value;
        Ok(())
    }
}

#[test]
fn a_failing_law_stops_the_run_with_the_loop_the_time_and_its_error() {
    let (path, text) = bundled("dc_servo_pid");
    let f: LawFactory = Arc::new(|| {
        Box::new(FailsAfter {
            after: 0.5,
            value: 0.0,
        })
    });
    let e = run_with(&path, pythonised(&text), one("servo", f)).unwrap_err();
    // Computations at k * 6 ms + 2 ms: the first after 0.5 s is k = 84, 506 ms.
    let RunError::Controller {
        loop_name,
        time,
        source,
    } = &e
    else {
        panic!("{e:?}");
    };
    assert_eq!(loop_name, "servo");
    assert_eq!(time.as_nanos(), 506_000_000);
    let boom = source.downcast_ref::<Boom>().expect("the law's own error");
    assert_eq!(boom.0, 0.506);
    let msg = e.to_string();
    assert!(
        msg.contains("loop 'servo'") && msg.contains("t = 0.506000000 s") && msg.contains("boom"),
        "{msg}"
    );
}

#[test]
fn a_non_finite_control_stops_the_run_at_the_first_call() {
    let (path, text) = bundled("dc_servo_pid");
    let f: LawFactory = Arc::new(|| {
        Box::new(FailsAfter {
            after: f64::INFINITY,
            value: f64::NAN,
        })
    });
    let e = run_with(&path, pythonised(&text), one("servo", f)).unwrap_err();
    let RunError::Controller { time, source, .. } = &e else {
        panic!("{e:?}");
    };
    assert_eq!(time.as_nanos(), 2_000_000);
    assert!(source.to_string().contains("not finite: u1 = NaN"), "{e}");
}

#[test]
fn a_python_loop_without_a_law_and_laws_without_their_loop_are_errors() {
    let (path, text) = bundled("dc_servo_pid");
    let py = pythonised(&text);
    let line = py.lines().position(|l| l == "kind = \"python\"").unwrap() + 1;
    let e = run_with(&path, py.clone(), ExternalLaws::default()).unwrap_err();
    let RunError::Scenario(s) = &e else {
        panic!("{e:?}")
    };
    assert_eq!(s.key.as_deref(), Some("loops.0.controller.kind"));
    assert_eq!(s.location.map(|(l, _)| l), Some(line));
    assert!(s.message.contains("controllers={\"servo\": fn}"), "{e}");
    let law: LawFactory = Arc::new(|| {
        Box::new(FailsAfter {
            after: 0.0,
            value: 0.0,
        })
    });
    // A name that is no loop.
    let e = run_with(&path, py, one("sevro", law.clone())).unwrap_err();
    assert!(
        matches!(&e, RunError::Controllers(c) if c.to_string().contains("`sevro` names no loop") && c.to_string().contains("servo")),
        "{e:?}"
    );
    // A loop whose controller is built in.
    let e = run_with(&path, text, one("servo", law.clone())).unwrap_err();
    assert!(
        matches!(&e, RunError::Controllers(c) if c.to_string().contains("kind = \"pid\", not \"python\"")),
        "{e:?}"
    );
    // Another kind of scenario.
    let (path, text) = bundled("oscillator");
    let e = run_with(&path, text, one("servo", law)).unwrap_err();
    assert!(
        matches!(&e, RunError::Controllers(c) if c.to_string().contains("kind = \"oscillator\"")),
        "{e:?}"
    );
}

#[test]
fn the_cli_checks_a_python_loop_and_refuses_to_run_or_sweep_it_at_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let (_, text) = bundled("dc_servo_pid");
    let py = pythonised(&text);
    let line = py.lines().position(|l| l == "kind = \"python\"").unwrap() + 1;
    let file = dir.path().join("servo_python.toml");
    std::fs::write(&file, &py).unwrap();
    kairos().arg("check").arg(&file).assert().success();
    let out = dir.path().join("out");
    let r = kairos()
        .args(["run", "--quiet", "--out"])
        .arg(&out)
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains(&format!("servo_python.toml:{line}:"))
            && err.contains("loops.0.controller.kind")
            && err.contains("kairos.run(..., controllers={\"servo\": fn})"),
        "{err}"
    );
    assert!(!out.exists());
    let r = kairos()
        .args(["sweep", "--quiet", "--runs", "1", "--out"])
        .arg(&out)
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains(&format!("servo_python.toml:{line}:"))
            && err.contains("loops.0.controller.kind")
            && err.contains("sweep"),
        "{err}"
    );
    assert!(!out.exists());
}
