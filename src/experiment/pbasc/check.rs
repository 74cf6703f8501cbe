//! The checks of a `kind = "pbasc"` scenario: the arm's parameters, limits, node schedules,
//! trajectories and the endpoints' places in `[[network.nodes]]`.

use super::*;

/// Parses and validates (including the URDF and every semantic check).
pub fn prepare(l: &Loaded) -> Result<Prepared, ScenarioError> {
    let s: PbascScenario = l
        .typed()
        .map_err(|e| locate_trajectory_error(l, e))
        .map_err(|e| crate::experiment::network_section::locate_network_error(l, e))?;
    let src = l.source();
    check_simulation(&src, &s.simulation)?;
    crate::experiment::common::check_analysis(l, &s.simulation)?;
    let chain = crate::experiment::common::load_robot(l, &s.plant.urdf, s.plant.gravity_m_per_s2)?;
    let n = chain.dof();
    require(&src, n > 0, "plant.urdf", "the robot has no movable joint")?;
    require(
        &src,
        s.trajectory.len() == n,
        "trajectory",
        format!(
            "{} trajectories given, the robot has {n} joints (one [[trajectory]] per joint, in order)",
            s.trajectory.len()
        ),
    )?;
    for (j, t) in s.trajectory.iter().enumerate() {
        t.validate()
            .map_err(|m| src.error_key(&format!("trajectory.{j}"), m.to_string()))?;
    }
    let (lambda, k_c) = check_arm(
        &src,
        n,
        &ArmKeys {
            q0: "plant.q0",
            qd0: "plant.qd0",
            lambda: "local_controller.lambda_per_s",
            b: "wave.b",
            k_c: "controller.k_c",
            bias: "controller.bias",
            energy: "energy",
        },
        ArmParams {
            q0: &s.plant.q0,
            qd0: &s.plant.qd0,
            lambda: &s.local_controller.lambda_per_s,
            b: s.wave.b,
            k_c: &s.controller.k_c,
            bias: &s.controller.bias,
            energy: &s.energy,
        },
    )?;
    crate::experiment::sampling::check(&src, "sampling", &s.sampling, n, &lambda)?;
    if let Some(ls) = &s.loops {
        for (i, sec) in ls.sampling.iter().enumerate() {
            crate::experiment::sampling::check(
                &src,
                &format!("loops.sampling.{i}"),
                sec,
                n,
                &lambda,
            )?;
        }
    }
    let layout = Layout::of(s.loops.as_ref());
    if let Some(ls) = &s.loops {
        crate::experiment::loops::check(l, ls, s.simulation.duration, &s.network)?;
    }
    endpoints_first(l, &s.network)?;
    expand_network(&s.network, &layout)
        .check(l, &layout.names, s.simulation.duration)
        .map_err(|mut e| {
            // A name of the classic layout (or of the other [loops] layout) in a traffic or
            // loss entry: say what the loop nodes are called here.
            if s.loops.is_some() && e.message.contains("unknown node") {
                let k = layout.plant_names.len();
                let ctrl = match layout.controllers.as_slice() {
                    [(only, _)] if only == "controller" => "controller".to_string(),
                    _ => format!("controller.1 ... controller.{k}"),
                };
                e.message.push_str(&format!(
                    " (with [loops] the loop nodes are plant.1 ... plant.{k} and {ctrl}; \
                     docs/multi-loop.md)"
                ));
            }
            e
        })?;
    crate::experiment::nodes::check(l, &s.nodes)?;
    check_limits(l, &s, &layout)?;
    Ok(Prepared {
        s,
        chain,
        lambda,
        k_c,
    })
}

/// The keys of a PBASC loop's parameters in a scenario, for error locations.
pub(crate) struct ArmKeys<'a> {
    /// q(0), q̇(0).
    pub q0: &'a str,
    /// q̇(0).
    pub qd0: &'a str,
    /// Λ.
    pub lambda: &'a str,
    /// The wave impedance.
    pub b: &'a str,
    /// K_c.
    pub k_c: &'a str,
    /// r_c(t).
    pub bias: &'a str,
    /// The energy tolerances.
    pub energy: &'a str,
}

/// A PBASC loop's parameters as written.
pub(crate) struct ArmParams<'a> {
    /// q(0).
    pub q0: &'a Option<Vec<f64>>,
    /// q̇(0).
    pub qd0: &'a Option<Vec<f64>>,
    /// Λ.
    pub lambda: &'a MatrixSpec,
    /// b.
    pub b: f64,
    /// K_c.
    pub k_c: &'a MatrixSpec,
    /// r_c(t).
    pub bias: &'a BiasSchedule,
    /// The energy tolerances.
    pub energy: &'a EnergyTolerance,
}

/// The semantic checks of a PBASC loop's parameters for a robot of `n` joints (A3, (18),
/// (27)), located at `keys`; returns the diagonals of Λ and K_c.
pub(crate) fn check_arm(
    src: &crate::scenario::Source<'_>,
    n: usize,
    keys: &ArmKeys<'_>,
    p: ArmParams<'_>,
) -> Result<(DVector<f64>, DVector<f64>), ScenarioError> {
    for (key, v) in [(keys.q0, p.q0), (keys.qd0, p.qd0)] {
        if let Some(v) = v {
            require(
                src,
                v.len() == n,
                key,
                format!("expected {n} values, got {}", v.len()),
            )?;
            require(
                src,
                v.iter().all(|x| x.is_finite()),
                key,
                "values must be finite",
            )?;
        }
    }
    let lambda = p
        .lambda
        .diagonal(n)
        .map_err(|m| src.error_key(keys.lambda, m.to_string()))?;
    require(
        src,
        lambda.iter().all(|x| *x > 0.0 && x.is_finite()),
        keys.lambda,
        "Λ must be positive definite (positive diagonal entries), by A3",
    )?;
    require(
        src,
        p.b > 0.0 && p.b.is_finite(),
        keys.b,
        "the wave impedance b must be > 0",
    )?;
    let k_c = p
        .k_c
        .diagonal(n)
        .map_err(|m| src.error_key(keys.k_c, m.to_string()))?;
    require(
        src,
        k_c.iter().all(|x| *x > 0.0 && x.is_finite()),
        keys.k_c,
        "K_c must be a positive diagonal matrix (27)",
    )?;
    for (k, en) in p.bias.entries.iter().enumerate() {
        require(
            src,
            en.joint < n,
            &format!("{}.{k}.joint", keys.bias),
            format!(
                "joint {} out of range (0-based, the robot has {n} joints)",
                en.joint
            ),
        )?;
        require(
            src,
            en.value.is_finite(),
            &format!("{}.{k}.value", keys.bias),
            "must be finite",
        )?;
        require(
            src,
            en.until.is_none_or(|u| u > en.from),
            &format!("{}.{k}.until", keys.bias),
            format!("must be later than from = {}", en.from),
        )?;
    }
    p.bias
        .validate(n)
        .map_err(|e| src.error_key(keys.bias, e.to_string()))?;
    require(
        src,
        p.energy.rel >= 0.0 && p.energy.abs >= 0.0,
        keys.energy,
        "tolerances must be >= 0",
    )?;
    Ok((lambda, k_c))
}

/// The limits of a PBASC run (`docs/limits.md`), before any work: the log grid of the K loops;
/// every sampling section's durations and Γ_d search; the sampling instants of every loop (at
/// most one per T_min or FSP period of its plant's clock) and the rows of their `samples.csv`;
/// the releases of the background tasks on every node; the timer events of all of them.
pub(super) fn check_limits(
    l: &Loaded,
    s: &PbascScenario,
    layout: &Layout,
) -> Result<(), ScenarioError> {
    let src = l.source();
    let big = l.allow_large;
    let d = s.simulation.duration;
    let k = layout.loops.len();
    crate::experiment::common::limits_log_grid(l, &s.simulation, k as u64)?;
    crate::experiment::sampling::check_limits(&src, "sampling", &s.sampling, big)?;
    let overrides = s
        .loops
        .as_ref()
        .map_or(&[][..], |ls| ls.sampling.as_slice());
    for (i, sec) in overrides.iter().enumerate() {
        crate::experiment::sampling::check_limits(&src, &format!("loops.sampling.{i}"), sec, big)?;
    }
    let all_traced = s
        .loops
        .as_ref()
        .is_some_and(|ls| ls.traces == TraceSelection::All);
    let drift = s.nodes.plant.as_ref().map_or(0, |p| p.clock.drift_ppb);
    // Sampling instants by the key of the interval that bounds them.
    let mut by_key: std::collections::BTreeMap<String, u128> = Default::default();
    let mut samples: Vec<(String, u128)> = Vec::with_capacity(k);
    for i in 0..k {
        let (key, sec) = if overrides.is_empty() {
            ("sampling".to_string(), &s.sampling)
        } else {
            let j = i % overrides.len();
            (format!("loops.sampling.{j}"), &overrides[j])
        };
        let (key, t) = crate::experiment::sampling::min_interval(&key, sec);
        let n = crate::scenario::limits::ticks(d, t, drift);
        if i == 0 || all_traced {
            crate::scenario::limits::check_rows(
                &src,
                big,
                &key,
                &format!("samples{}.csv", loop_file_suffix(i)),
                n,
                &format!("at most one sample per {t} in {d}, plus the one at 0"),
            )?;
        }
        *by_key.entry(key.clone()).or_default() += n;
        samples.push((key, n));
    }
    check_schedule_rows(l, s, layout, &samples, all_traced)?;
    let mut budget = crate::scenario::limits::TimerBudget::default();
    for (key, n) in by_key {
        budget.add(key, n, "sampling instants");
    }
    crate::experiment::nodes::add_timers(
        &s.nodes,
        d,
        layout.plant_names.len(),
        layout.controllers.len(),
        &mut budget,
    );
    budget.check(&src, big)
}

/// Rows of each `schedule_<node>.csv` (soft, [`crate::scenario::limits::MAX_ROWS_PER_FILE`]):
/// at least three (release, start, finish) per job, one job per sample of each loop the node
/// serves (`samples`: the loop's sampling instants and the key bounding them) and one per
/// release of its background tasks. The error is at the key contributing most.
pub(super) fn check_schedule_rows(
    l: &Loaded,
    s: &PbascScenario,
    layout: &Layout,
    samples: &[(String, u128)],
    all_traced: bool,
) -> Result<(), ScenarioError> {
    const ROWS_PER_JOB: u128 = 3;
    let traced = |i: usize| i == 0 || all_traced;
    let d = s.simulation.duration;
    let mut files: Vec<(String, Vec<(String, u128)>)> = Vec::new();
    if s.nodes.plant.is_some() {
        let bg = crate::experiment::nodes::background_releases(&s.nodes, "plant", d);
        for (i, name) in layout
            .plant_names
            .iter()
            .enumerate()
            .filter(|(i, _)| traced(*i))
        {
            let mut jobs = bg.clone();
            jobs.push(samples[i].clone());
            files.push((name.clone(), jobs));
        }
    }
    if s.nodes.controller.is_some() {
        let bg = crate::experiment::nodes::background_releases(&s.nodes, "controller", d);
        for (name, served) in &layout.controllers {
            if !served.iter().any(|&i| traced(i)) {
                continue;
            }
            let mut jobs = bg.clone();
            jobs.extend(served.iter().map(|&i| samples[i].clone()));
            files.push((name.clone(), jobs));
        }
    }
    for (node, jobs) in files {
        let total: u128 = jobs.iter().map(|j| j.1).sum();
        let Some((key, _)) = jobs.iter().max_by_key(|j| j.1) else {
            continue;
        };
        crate::scenario::limits::check_rows(
            &l.source(),
            l.allow_large,
            key,
            &format!("schedule_{node}.csv"),
            ROWS_PER_JOB * total,
            &format!("at least {ROWS_PER_JOB} rows for each of about {total} jobs"),
        )?;
    }
    Ok(())
}

/// A trajectory rejected by its own checks (`try_from`) is reported by toml at the whole
/// `[[trajectory]]` array: find the element (and, from the message, the field) it is about.
pub(super) fn locate_trajectory_error(l: &Loaded, e: ScenarioError) -> ScenarioError {
    use serde::Deserialize;
    let whole = e.key.as_deref().is_some_and(|k| {
        k == "trajectory"
            || k.strip_prefix("trajectory.")
                .is_some_and(|i| i.parse::<usize>().is_ok())
    });
    if !whole {
        return e;
    }
    let Ok(doc) = toml::from_str::<toml::Table>(&l.text) else {
        return e;
    };
    let Some(toml::Value::Array(items)) = doc.get("trajectory") else {
        return e;
    };
    for (j, item) in items.iter().enumerate() {
        if let Err(bad) = Trajectory::deserialize(item.clone()) {
            let msg = bad.message().to_string();
            let field = item.as_table().and_then(|t| {
                t.keys()
                    .filter(|k| k.as_str() != "kind")
                    .find(|k| {
                        msg.split(|c: char| !c.is_alphanumeric() && c != '_')
                            .any(|w| w == k.as_str())
                    })
                    .cloned()
            });
            let key = match field {
                Some(f) => format!("trajectory.{j}.{f}"),
                None => format!("trajectory.{j}"),
            };
            return l.source().error_key(&key, msg);
        }
    }
    e
}

/// On 802.11b, the entries `plant` and `controller` (the loop endpoints, or with `[loops]` their
/// templates) must be the first two of `[[network.nodes]]`, in that order: node ids are the
/// positions in that list (`packets.csv` `src`, `dst`; `summary.json` `network.nodes[]`), and
/// the endpoints are nodes 0 and 1. Another order is an error at the misplaced entry, not
/// reordered silently: reordering would make the ids disagree with the list the user wrote.
pub(super) fn endpoints_first(l: &Loaded, network: &NetworkSection) -> Result<(), ScenarioError> {
    let NetworkSection::Wifi80211b(c) = network else {
        return Ok(());
    };
    for (want, name) in ["plant", "controller"].into_iter().enumerate() {
        if let Some(at) = c.nodes.iter().position(|n| n.name == name)
            && at != want
        {
            return Err(l.source().error_key(
                &format!("network.nodes.{at}.name"),
                format!(
                    "`{name}` must be entry {} of [[network.nodes]] (the loop endpoints come \
                     first, `plant` then `controller`: node ids follow the list)",
                    want + 1
                ),
            ));
        }
    }
    Ok(())
}
