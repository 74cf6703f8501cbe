//! The control laws of a loop: a built-in law built from its `[loops.controller]`, or the
//! law a caller supplies for a `kind = "python"` controller ([`RunOptions::controllers`]).

use nalgebra::DMatrix;

use crate::component::control_loop::Law;
use crate::control::law::{ControlLaw, DiscreteLti, StateFeedback};
use crate::control::pid::{Pid, PidParams};
use crate::experiment::common::{ControllersError, RunOptions};
use crate::scenario::{Loaded, ScenarioError, require};

use super::Rows;
use super::check::{ResolvedScenario, matrix};
use super::spec::ControllerSpec;

/// Builds the control law of `spec` for a plant with n states, m inputs, q outputs; `None` for
/// a `python` controller, whose law the caller of the run supplies.
pub(super) fn build_law(
    l: &Loaded,
    key: &str,
    spec: &ControllerSpec,
    _n: usize,
    m: usize,
    q: usize,
) -> Result<Option<Box<dyn ControlLaw>>, ScenarioError> {
    let src = l.source();
    let mat = |k: &str, rows: &Rows| {
        matrix(rows).map_err(|msg| src.error_key(&format!("{key}.{k}"), msg.to_string()))
    };
    let shape = |k: &str, mm: &DMatrix<f64>, r: usize, c: usize, what: &str| {
        require(
            &src,
            mm.nrows() == r && mm.ncols() == c,
            &format!("{key}.{k}"),
            format!(
                "is {}x{}; expected {r}x{c} ({what})",
                mm.nrows(),
                mm.ncols()
            ),
        )
    };
    let ctl = |e: crate::control::ControlError, k: &str| {
        src.error_key(&format!("{key}.{k}"), e.to_string())
    };
    Ok(Some(match spec {
        ControllerSpec::StateFeedback { k, l: lm } => {
            let km = mat("k", k)?;
            shape("k", &km, m, q, "plant inputs x plant outputs")?;
            let lm = lm.as_ref().map(|r| mat("l", r)).transpose()?;
            if let Some(lm) = &lm {
                shape("l", lm, m, q, "plant inputs x plant outputs")?;
            }
            Box::new(StateFeedback::new(km, lm).map_err(|e| ctl(e, "k"))?)
        }
        ControllerSpec::Pid {
            k,
            ti,
            td,
            n,
            b,
            u_min,
            u_max,
            tt,
        } => {
            require(
                &src,
                m == 1 && q == 1,
                key,
                format!(
                    "a PID has one input and one output; the plant has {m} inputs and {q} outputs (use state_feedback or discrete_lti)"
                ),
            )?;
            let p = PidParams {
                k: *k,
                ti_s: ti.map(|t| t.as_secs_f64()),
                td_s: td.as_secs_f64(),
                n: *n,
                b: *b,
                u_min: u_min.unwrap_or(f64::NEG_INFINITY),
                u_max: u_max.unwrap_or(f64::INFINITY),
                tt_s: tt.map(|t| t.as_secs_f64()),
            };
            require(
                &src,
                ti.is_none_or(|t| !t.is_zero()),
                &format!("{key}.ti"),
                "must be a positive duration (omit it for no integral action)",
            )?;
            require(
                &src,
                tt.is_none_or(|t| !t.is_zero()),
                &format!("{key}.tt"),
                "must be a positive duration (omit it for no tracking)",
            )?;
            let which = |e: &crate::control::ControlError| match e {
                crate::control::ControlError::NotPositive { what, .. }
                | crate::control::ControlError::NotFinite { what, .. } => what.to_string(),
                crate::control::ControlError::Invalid(m) if m.starts_with("td") => "td".into(),
                crate::control::ControlError::Invalid(_) => "u_max".into(),
                _ => "k".into(),
            };
            Box::new(Pid::new(p).map_err(|e| {
                let w = which(&e);
                ctl(e, &w)
            })?)
        }
        ControllerSpec::DiscreteLti { a, b, c, d } => {
            let (am, bm, cm, dm) = (mat("a", a)?, mat("b", b)?, mat("c", c)?, mat("d", d)?);
            let nc = am.nrows();
            shape("a", &am, nc, nc, "square")?;
            shape("b", &bm, nc, q, "controller states x plant outputs")?;
            shape("c", &cm, m, nc, "plant inputs x controller states")?;
            shape("d", &dm, m, q, "plant inputs x plant outputs")?;
            Box::new(DiscreteLti::new(am, bm, cm, dm).map_err(|e| ctl(e, "a"))?)
        }
        ControllerSpec::Pbasc { .. } => {
            return Err(src.error_key(
                key,
                "the pbasc controller needs a urdf plant and runs on the PBASC loop",
            ));
        }
        ControllerSpec::Python {} => return Ok(None),
    }))
}

/// Every name in [`RunOptions::controllers`] is a loop of the scenario whose controller is
/// `kind = "python"`.
pub(super) fn check_controllers(
    s: &ResolvedScenario,
    opts: &RunOptions,
) -> Result<(), ControllersError> {
    for name in opts.controllers.names() {
        match s.loops.iter().find(|lp| lp.name == name) {
            None => {
                let loops = s.loops.iter().map(|lp| lp.name.clone()).collect();
                return Err(ControllersError::NoSuchLoop {
                    name: name.to_string(),
                    loops,
                });
            }
            Some(lp) if !matches!(lp.controller, ControllerSpec::Python {}) => {
                return Err(ControllersError::NotPython {
                    name: name.to_string(),
                    kind: lp.controller.kind(),
                });
            }
            Some(_) => {}
        }
    }
    Ok(())
}

/// The law of loop `i` (named `name`) whose controller is `kind = "python"`: a fresh one from
/// [`RunOptions::controllers`], or the located error that says it needs one.
pub(super) fn external_law(
    l: &Loaded,
    i: usize,
    name: &str,
    opts: &RunOptions,
) -> Result<Law, ScenarioError> {
    match opts.controllers.get(name) {
        Some(make) => Ok(Law::External(make())),
        None => Err(l.source().error_key(
            &format!("loops.{i}.controller.kind"),
            format!(
                "loop `{name}` has controller kind = \"python\": it needs a Python function, \
                 given as kairos.run(..., controllers={{\"{name}\": fn}}) from the kairos Python \
                 module (docs/python.md); `kairos check` accepts the scenario, `kairos run` \
                 cannot run it"
            ),
        )),
    }
}
