//! Checking a `kind = "control"` scenario: every `[[loops]]` part read as its `kind` names
//! and located at its key, the nodes, network and limits; the result is the [`Prepared`]
//! scenario that every run of it starts from.

use crate::scenario::analysis::AnalysisSection;
use crate::scenario::outputs::OutputsSection;
use std::collections::BTreeMap;

use nalgebra::{DMatrix, DVector};

use crate::component::control_loop::TaskRole;
use crate::control::packet::HoldConfig;
use crate::control::sampling_rule::Trigger;
use crate::control::trajectory::Trajectory;
use crate::dynamics::Chain;
use crate::experiment::network_section::NetworkSection;
use crate::experiment::sampling::SamplingSection;
use crate::lti::{Lti, LtiError, LtiPlant, QuadraticCost};
use crate::node::NodeKernel;
use crate::rng::StreamFactory;
use crate::scenario::limits;
use crate::scenario::{Loaded, ScenarioError, Simulation, check_simulation, require};

use super::law::build_law;
use super::pbasc::prepare_pbasc;
use super::spec::{
    ControlNodeSection, ControlScenario, ControllerSpec, CostSpec, DisturbanceSpec, HoldSpec,
    PlantSpec, SamplerSpec,
};
use super::spec::{MAX_LOOPS, Rows};

/// One loop, every part read and every default filled in (what `kairos explain` prints).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ResolvedLoop {
    /// Name.
    pub name: String,
    /// Plant node.
    pub plant_node: String,
    /// Controller node.
    pub controller_node: String,
    /// Plant.
    pub plant: PlantSpec,
    /// Sampler.
    pub sampler: SamplerSpec,
    /// Controller.
    pub controller: ControllerSpec,
    /// One reference per output.
    pub reference: Vec<Trajectory>,
    /// Cost weights.
    pub cost: CostSpec,
    /// Hold.
    pub hold: HoldSpec,
}

/// The resolved scenario.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ResolvedScenario {
    /// `[simulation]`.
    pub simulation: Simulation,
    /// `[network]`.
    pub network: NetworkSection,
    /// `[[loops]]`.
    pub loops: Vec<ResolvedLoop>,
    /// `[nodes.<node>]`.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub nodes: BTreeMap<String, ControlNodeSection>,
    /// `[outputs]`.
    #[serde(skip_serializing_if = "OutputsSection::is_all")]
    pub outputs: OutputsSection,
    /// `[analysis]`.
    #[serde(skip_serializing_if = "AnalysisSection::is_default")]
    pub analysis: AnalysisSection,
}

/// A checked scenario with its built parts' matrices.
pub struct Prepared {
    /// The resolved scenario.
    pub s: ResolvedScenario,
    /// Per loop: the plant system, x0 and the cost weights.
    pub plants: Vec<(Lti, DVector<f64>, QuadraticCost)>,
    /// Network node names in node-id order (the loop endpoints).
    pub nodes: Vec<String>,
    /// The PBASC loop of a scenario whose loop is one (then `plants` is empty).
    pub pbasc: Option<PbascLoop>,
    /// Per entry of `plants`: the robot of a `urdf` plant (its model loaded once here).
    pub robots: Vec<Option<RobotParts>>,
}

/// A `urdf` plant under a law other than `pbasc`, as checked: the robot and x(0) = [q0; q̇0].
pub struct RobotParts {
    /// The robot.
    pub chain: Chain,
    /// q(0) (default: the references at t = 0).
    pub q0: Vec<f64>,
    /// q̇(0) (default 0).
    pub qd0: Vec<f64>,
}

/// A PBASC loop's checked parts: what `pbasc_loops::simulate` runs.
pub struct PbascLoop {
    /// The robot.
    pub chain: Chain,
    /// Λ diagonal.
    pub lambda: DVector<f64>,
    /// K_c diagonal.
    pub k_c: DVector<f64>,
    /// Γ_d or FSP.
    pub section: SamplingSection,
    /// A5/A6 at the plant.
    pub packets: HoldConfig,
    /// Q_y (n x n) of the cost on the log grid.
    pub q_y: DMatrix<f64>,
}

/// Reads `table` as `T`, locating an error at `key.<field>` when the message names a field
/// of the table, else at `key`.
pub(super) fn part<T: serde::de::DeserializeOwned>(
    l: &Loaded,
    key: &str,
    table: &toml::Table,
) -> Result<T, ScenarioError> {
    T::deserialize(toml::Value::Table(table.clone())).map_err(|e| {
        let msg = e.message().to_string();
        let field = table.keys().filter(|k| k.as_str() != "kind").find(|k| {
            msg.split(|c: char| !c.is_alphanumeric() && c != '_')
                .any(|w| w == k.as_str())
        });
        let at = match field {
            Some(f) => format!("{key}.{f}"),
            None if msg.starts_with("unknown variant") && table.contains_key("kind") => {
                format!("{key}.kind")
            }
            None => key.to_string(),
        };
        l.source().error_key(&at, msg)
    })
}

/// Rows of a matrix that are not all of one length (`matrix`).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "row {row} has {len} entries but row 1 has {cols}: every row of a matrix has the same length"
)]
pub struct RaggedRows {
    /// The first row (from 1) whose length differs from the first row's.
    pub row: usize,
    /// Its length.
    pub len: usize,
    /// The first row's length.
    pub cols: usize,
}

/// A row-major matrix from rows of equal length; the error says which row differs.
pub(super) fn matrix(rows: &Rows) -> Result<DMatrix<f64>, RaggedRows> {
    let cols = rows.first().map_or(0, Vec::len);
    if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != cols) {
        return Err(RaggedRows {
            row: i + 1,
            len: r.len(),
            cols,
        });
    }
    Ok(DMatrix::from_fn(rows.len(), cols, |i, j| rows[i][j]))
}

pub(super) fn lti_error(l: &Loaded, base: &str, e: LtiError) -> ScenarioError {
    let name = match &e {
        LtiError::Shape { name, .. } | LtiError::NotPsd { name, .. } => *name,
        LtiError::NotFinite(name) => name,
    };
    l.source()
        .error_key(&format!("{base}.{name}"), e.to_string())
}

/// A loop name: 1 to 64 letters, digits, `_` or `-`.
pub(super) fn valid_name(n: &str) -> bool {
    name_of(n, &['_', '-'])
}

/// A node name: a loop name's characters and `.` (`servo.plant`), at most 64; it becomes part
/// of file names (`schedule_<node>.csv`), so no `/` and no other character can reach a path.
pub(super) fn valid_node_name(n: &str) -> bool {
    name_of(n, &['_', '-', '.'])
}

/// 1 to 64 characters, each an ASCII letter or digit or one of `extra`.
pub(super) fn name_of(n: &str, extra: &[char]) -> bool {
    !n.is_empty()
        && n.len() <= 64
        && n.chars()
            .all(|c| c.is_ascii_alphanumeric() || extra.contains(&c))
}

/// Parses and validates; builds nothing that runs.
pub fn prepare(l: &Loaded) -> Result<Prepared, ScenarioError> {
    let s: ControlScenario = l
        .typed()
        .map_err(|e| crate::experiment::network_section::locate_network_error(l, e))?;
    let src = l.source();
    check_simulation(&src, &s.simulation)?;
    crate::experiment::common::check_analysis(l, &s.simulation)?;
    require(
        &src,
        !s.loops.is_empty(),
        "loops",
        "a control scenario needs at least one [[loops]] entry",
    )?;
    require(
        &src,
        s.loops.len() <= MAX_LOOPS,
        "loops",
        format!(
            "{} loops; at most {MAX_LOOPS} (their flows must stay below the traffic sources')",
            s.loops.len()
        ),
    )?;
    let mut loops = Vec::with_capacity(s.loops.len());
    let mut plants = Vec::with_capacity(s.loops.len());
    let mut pbasc: Option<PbascLoop> = None;
    let mut robots: Vec<Option<RobotParts>> = Vec::with_capacity(s.loops.len());
    let mut nodes: Vec<String> = Vec::new();
    // Where each node was named: `Some(key)` when a loop gave it explicitly.
    let mut origin: Vec<Option<String>> = Vec::new();
    // Sampler checks (timer events) and the rows of samples.csv (at most one per check).
    let mut checks = limits::TimerBudget::default();
    let mut samples_rows: u128 = 0;
    for (i, e) in s.loops.iter().enumerate() {
        let base = format!("loops.{i}");
        require(
            &src,
            valid_name(&e.name),
            &format!("{base}.name"),
            format!(
                "`{}`: a loop name is 1 to 64 letters, digits, `_` or `-`",
                e.name
            ),
        )?;
        if let Some(j) = s.loops[..i].iter().position(|o| o.name == e.name) {
            return Err(src.error_key(
                &format!("{base}.name"),
                format!("loop name `{}` is already used by loop {}", e.name, j + 1),
            ));
        }
        let plant: PlantSpec = part(l, &format!("{base}.plant"), &e.plant)?;
        let sampler: SamplerSpec = part(l, &format!("{base}.sampler"), &e.sampler)?;
        let controller: ControllerSpec = part(l, &format!("{base}.controller"), &e.controller)?;
        let on_pbasc = matches!(controller, ControllerSpec::Pbasc { .. })
            || matches!(sampler, SamplerSpec::GammaD { .. });
        let (reference, cost, hold) = if on_pbasc {
            require(
                &src,
                s.loops.len() == 1,
                "loops",
                format!(
                    "a pbasc loop (urdf plant, pbasc controller) writes its own trace and must be \
                     the scenario's only loop for now; this scenario has {} loops (several PBASC \
                     loops on one network: kind = \"pbasc\" with [loops], docs/multi-loop.md)",
                    s.loops.len()
                ),
            )?;
            let (pb, parts) = prepare_pbasc(l, &base, e, &plant, &sampler, &controller)?;
            let (_, n_max) =
                crate::experiment::sampling::min_interval(&format!("{base}.sampler"), &pb.section);
            let n_samples = limits::ticks(s.simulation.duration, n_max, 0);
            checks.add(format!("{base}.sampler"), n_samples, "sampling instants");
            samples_rows += n_samples;
            pbasc = Some(pb);
            parts
        } else {
            let cost: CostSpec = match &e.cost {
                Some(t) => part(l, &format!("{base}.cost"), t)?,
                None => CostSpec::default(),
            };
            let hold: HoldSpec = match &e.hold {
                Some(t) => part(l, &format!("{base}.hold"), t)?,
                None => HoldSpec::default(),
            };
            require(
                &src,
                hold.kind == "zoh",
                &format!("{base}.hold.kind"),
                format!("unknown hold `{}`: expected `zoh`", hold.kind),
            )?;
            // The plant.
            let pk = format!("{base}.plant");
            // An FMU plant is checked against its FMU, a robot against its URDF; the rest of
            // the loop is checked against an LTI plant of its shape (zero matrices, never run).
            let robot = match &plant {
                PlantSpec::Urdf {
                    urdf,
                    q0,
                    qd0,
                    gravity_m_per_s2,
                } => Some(check_robot(l, &pk, urdf, q0, qd0, *gravity_m_per_s2)?),
                _ => None,
            };
            let shape = match &plant {
                PlantSpec::Fmu(f) => Some(crate::fmu::check(l, &pk, f)?.shape()),
                PlantSpec::Urdf { .. } => robot.as_ref().map(|r| robot_shape(r.chain.dof())),
                _ => None,
            };
            let PlantSpec::Lti {
                a,
                b,
                c,
                d,
                g,
                x0,
                disturbance,
            } = shape.as_ref().unwrap_or(&plant)
            else {
                return Err(src.error_key(&pk, "expected an lti plant"));
            };
            let m = |key: &str, rows: &Rows| {
                matrix(rows).map_err(|msg| src.error_key(&format!("{pk}.{key}"), msg.to_string()))
            };
            let am = m("a", a)?;
            let bm = m("b", b)?;
            let cm = m("c", c)?;
            let dm = d.as_ref().map(|d| m("d", d)).transpose()?;
            let gm = g.as_ref().map(|g| m("g", g)).transpose()?;
            let sys = Lti::new(am, bm, cm, dm, gm).map_err(|e| lti_error(l, &pk, e))?;
            let (n, mi, q) = (sys.states(), sys.inputs(), sys.outputs());
            require(
                &src,
                mi > 0,
                &format!("{pk}.b"),
                "the plant needs at least one input (a column of b)",
            )?;
            require(
                &src,
                q > 0,
                &format!("{pk}.c"),
                "the plant needs at least one output (a row of c)",
            )?;
            let x0 = match x0 {
                Some(v) => {
                    require(
                        &src,
                        v.len() == n,
                        &format!("{pk}.x0"),
                        format!("{} entries; the plant has {n} states", v.len()),
                    )?;
                    DVector::from_column_slice(v)
                }
                None => DVector::zeros(n),
            };
            LtiPlant::new(sys.clone(), x0.clone(), &[]).map_err(|e| lti_error(l, &pk, e))?;
            if let Some(DisturbanceSpec::PiecewiseConstantGaussian { period, covariance }) =
                disturbance
            {
                let dk = format!("{pk}.disturbance");
                let p = sys.disturbances();
                require(
                    &src,
                    p > 0,
                    &dk,
                    "a disturbance enters through `g`, which this plant does not have",
                )?;
                require(
                    &src,
                    !period.is_zero(),
                    &format!("{dk}.period"),
                    "must be a positive duration",
                )?;
                limits::check_timer_duration(&src, &format!("{dk}.period"), *period)?;
                checks.add(
                    format!("{dk}.period"),
                    limits::ticks(s.simulation.duration, *period, 0),
                    "disturbance changes",
                );
                let cov = matrix(covariance)
                    .map_err(|msg| src.error_key(&format!("{dk}.covariance"), msg.to_string()))?;
                require(
                    &src,
                    cov.nrows() == p && cov.ncols() == p,
                    &format!("{dk}.covariance"),
                    format!(
                        "`covariance` is {}x{}; expected {p}x{p}, as `g` has {p} columns",
                        cov.nrows(),
                        cov.ncols()
                    ),
                )?;
                crate::lti::check_psd("covariance", &cov)
                    .map_err(|e| src.error_key(&format!("{dk}.covariance"), e.to_string()))?;
            }
            // The sampler.
            let sk = format!("{base}.sampler");
            let period = sampler.period();
            if let Some(nz) = sampler.noise() {
                require(
                    &src,
                    nz.std.len() == q,
                    &format!("{sk}.noise.std"),
                    format!("{} entries; the plant has {q} outputs", nz.std.len()),
                )?;
                require(
                    &src,
                    nz.std.iter().all(|v| *v >= 0.0),
                    &format!("{sk}.noise.std"),
                    "every standard deviation must be ≥ 0",
                )?;
            }
            require(
                &src,
                !period.is_zero(),
                &format!("{sk}.period"),
                "must be a positive duration",
            )?;
            Trigger::new(sampler.rule()).map_err(|e| {
                let key = match sampler {
                    SamplerSpec::EventTriggered { .. } => "sigma",
                    _ => "delta",
                };
                src.error_key(&format!("{sk}.{key}"), e.to_string())
            })?;
            limits::check_timer_duration(&src, &format!("{sk}.period"), period)?;
            let n_checks = limits::ticks(s.simulation.duration, period, 0);
            checks.add(format!("{sk}.period"), n_checks, "sampler checks");
            samples_rows += n_checks;
            // The controller.
            let ck = format!("{base}.controller");
            build_law(l, &ck, &controller, n, mi, q)?;
            // References.
            require(
                &src,
                e.reference.is_empty() || e.reference.len() == q,
                &format!("{base}.reference"),
                format!(
                    "{} references given; the plant has {q} outputs (one [[loops.reference]] per output, or none for 0)",
                    e.reference.len()
                ),
            )?;
            let mut reference = Vec::with_capacity(q);
            for (j, t) in e.reference.iter().enumerate() {
                reference.push(part::<Trajectory>(l, &format!("{base}.reference.{j}"), t)?);
            }
            if reference.is_empty() {
                reference = vec![Trajectory::Constant { value: 0.0 }; q];
            }
            // The cost.
            let ok = format!("{base}.cost");
            let w = |key: &str, rows: &Option<Rows>| {
                rows.as_ref()
                    .map(|r| {
                        matrix(r)
                            .map_err(|msg| src.error_key(&format!("{ok}.{key}"), msg.to_string()))
                    })
                    .transpose()
            };
            let qc = QuadraticCost::new(
                &sys,
                w("q_x", &cost.q_x)?,
                w("q_y", &cost.q_y)?,
                w("r", &cost.r)?,
            )
            .map_err(|e| lti_error(l, &ok, e))?;
            plants.push((sys, x0, qc));
            robots.push(robot.map(|mut r| {
                if r.q0.is_empty() {
                    r.q0 = reference.iter().map(|t| t.value_at_ns(0)).collect();
                }
                r
            }));
            (reference, cost, hold)
        };
        // Nodes.
        let (plant_node, controller_node) = e.node_names();
        require(
            &src,
            plant_node != controller_node,
            &format!("{base}.controller_node"),
            format!(
                "`{controller_node}` is also the loop's plant node: a loop's two ends are two nodes"
            ),
        )?;
        for (nm, field) in [
            (&e.plant_node, "plant_node"),
            (&e.controller_node, "controller_node"),
        ] {
            if let Some(nm) = nm {
                require(
                    &src,
                    valid_node_name(nm),
                    &format!("{base}.{field}"),
                    format!("`{nm}`: a node name is 1 to 64 letters, digits, `_`, `-` or `.`"),
                )?;
            }
        }
        for (nm, field, given) in [
            (&plant_node, "plant_node", e.plant_node.is_some()),
            (
                &controller_node,
                "controller_node",
                e.controller_node.is_some(),
            ),
        ] {
            if !nodes.contains(nm) {
                nodes.push(nm.clone());
                origin.push(given.then(|| format!("{base}.{field}")));
            }
        }
        loops.push(ResolvedLoop {
            name: e.name.clone(),
            plant_node,
            controller_node,
            plant,
            sampler,
            controller,
            reference,
            cost,
            hold,
        });
    }
    checks.check(&src, l.allow_large)?;
    limits::check_rows(
        &src,
        l.allow_large,
        "loops",
        "samples.csv",
        samples_rows,
        "one row per sampler check, summed over the loops",
    )?;
    crate::experiment::common::limits_log_grid(l, &s.simulation, s.loops.len() as u64)?;
    let network = order_network(&s.network, &nodes);
    if let NetworkSection::Wifi80211b(c) = &network {
        for (i, nm) in nodes.iter().enumerate() {
            if c.nodes.get(i).is_none_or(|n| &n.name != nm) {
                // A name the user wrote in a loop is reported there; a default name
                // (`<loop>.plant`) at the node list that lacks it.
                let key = origin[i].as_deref().unwrap_or("network.nodes");
                return Err(src.error_key(
                    key,
                    format!(
                        "no [[network.nodes]] entry named `{nm}`: on the 802.11b model every loop endpoint ({}) needs one, with its position",
                        nodes.join(", ")
                    ),
                ));
            }
        }
    }
    network.check(l, &nodes, s.simulation.duration)?;
    check_nodes(l, &s, &loops, &nodes)?;
    Ok(Prepared {
        s: ResolvedScenario {
            simulation: s.simulation,
            network,
            loops,
            nodes: s.nodes.clone(),
            outputs: s.outputs,
            analysis: s.analysis,
        },
        plants,
        nodes,
        pbasc,
        robots,
    })
}

/// Loads the robot of the `urdf` plant at `pk` (any law); an error at `<pk>.urdf` if it does
/// not load or has no movable joint.
pub(super) fn load_urdf_plant(
    l: &Loaded,
    pk: &str,
    urdf: &std::path::Path,
    gravity_m_per_s2: Option<[f64; 3]>,
) -> Result<crate::dynamics::Chain, ScenarioError> {
    let chain =
        crate::experiment::common::load_robot_at(l, &format!("{pk}.urdf"), urdf, gravity_m_per_s2)?;
    require(
        &l.source(),
        chain.dof() > 0,
        &format!("{pk}.urdf"),
        "the robot has no movable joint",
    )?;
    Ok(chain)
}

/// Loads and checks the robot of a `urdf` plant at `pk` run under a law other than `pbasc`;
/// `q0` is left empty when not given (the references at t = 0, known later).
fn check_robot(
    l: &Loaded,
    pk: &str,
    urdf: &std::path::Path,
    q0: &Option<Vec<f64>>,
    qd0: &Option<Vec<f64>>,
    gravity_m_per_s2: Option<[f64; 3]>,
) -> Result<RobotParts, ScenarioError> {
    let src = l.source();
    let chain = load_urdf_plant(l, pk, urdf, gravity_m_per_s2)?;
    let n = chain.dof();
    for (key, v) in [("q0", q0), ("qd0", qd0)] {
        if let Some(v) = v {
            require(
                &src,
                v.len() == n,
                &format!("{pk}.{key}"),
                format!("{} entries; the robot has {n} joints", v.len()),
            )?;
            require(
                &src,
                v.iter().all(|x| x.is_finite()),
                &format!("{pk}.{key}"),
                "every entry must be finite",
            )?;
        }
    }
    Ok(RobotParts {
        chain,
        q0: q0.clone().unwrap_or_default(),
        qd0: qd0.clone().unwrap_or_else(|| vec![0.0; n]),
    })
}

/// The LTI shape a robot of `n` joints is checked against: 2n states x = [q; q̇], n torque
/// inputs, y = q (C = [I 0]), so that the laws' and the cost's dimensions are those of the
/// robot.
fn robot_shape(n: usize) -> PlantSpec {
    let z = |r: usize, c: usize| vec![vec![0.0; c]; r];
    let mut c = z(n, 2 * n);
    for (j, row) in c.iter_mut().enumerate() {
        row[j] = 1.0;
    }
    PlantSpec::Lti {
        a: z(2 * n, 2 * n),
        b: z(2 * n, n),
        c,
        d: None,
        g: None,
        x0: None,
        disturbance: None,
    }
}

/// Each loop's (name, plant node, controller node), as [`ControlNodeSection::kernel_config`]
/// takes them.
pub(super) fn loop_nodes(loops: &[ResolvedLoop]) -> Vec<(&str, &str, &str)> {
    loops
        .iter()
        .map(|lp| (&*lp.name, &*lp.plant_node, &*lp.controller_node))
        .collect()
}

/// `[nodes.<node>]`: each names a loop endpoint and builds a valid node kernel; its schedule
/// trace and its background releases are within the limits. Errors at `nodes.<node>.<key>`.
pub(super) fn check_nodes(
    l: &Loaded,
    s: &ControlScenario,
    loops: &[ResolvedLoop],
    endpoints: &[String],
) -> Result<(), ScenarioError> {
    let src = l.source();
    let duration = s.simulation.duration;
    let mut budget = limits::TimerBudget::default();
    let loop_nodes = loop_nodes(loops);
    for (name, sec) in &s.nodes {
        let key = format!("nodes.{name}");
        require(
            &src,
            endpoints.contains(name),
            &key,
            format!(
                "`{name}` is not a loop endpoint node; the nodes of this scenario are {}",
                endpoints.join(", ")
            ),
        )?;
        let (cfg, roles) = sec.kernel_config(name, &loop_nodes);
        if let Err(e) = NodeKernel::new(&cfg, &StreamFactory::new(0, 0)) {
            let at = match &e {
                crate::node::NodeConfigError::DuplicateName(n)
                | crate::node::NodeConfigError::Task { task: n, .. } => {
                    match cfg.tasks.iter().position(|t| &t.name == n) {
                        Some(i) if i < roles.len() => match roles[i] {
                            TaskRole::Sampler(_) => format!("{key}.sampler"),
                            TaskRole::Controller(_) | TaskRole::Controllers => {
                                format!("{key}.controller")
                            }
                        },
                        Some(i) => format!("{key}.background.{}", i - roles.len()),
                        None => key.clone(),
                    }
                }
                _ => key.clone(),
            };
            return Err(src.error_key(&at, e.to_string()));
        }
        // Jobs: one per sampler check (sampler tasks) or per sample (controller tasks, at
        // most one per check of the loop), and the periodic releases of the background tasks.
        let mut jobs: u128 = 0;
        for r in &roles {
            // This kind gives every loop task its own loop (never `Controllers`).
            if let TaskRole::Sampler(i) | TaskRole::Controller(i) = *r {
                jobs += limits::ticks(duration, loops[i].sampler.period(), 0);
            }
        }
        for (b, t) in sec.background.iter().enumerate() {
            if let Some(p) = t.period.filter(|p| !p.is_zero()) {
                limits::check_timer_duration(&src, &format!("{key}.background.{b}.period"), p)?;
                let n = limits::ticks(duration, p, 0);
                budget.add(format!("{key}.background.{b}.period"), n, "releases");
                jobs += n;
            }
        }
        limits::check_rows(
            &src,
            l.allow_large,
            &key,
            &format!("schedule_{name}.csv"),
            3 * jobs,
            "3 rows (release, start, finish) per job of its tasks",
        )?;
    }
    budget.check(&src, l.allow_large)
}

/// The 802.11b node list with the loop endpoints first, in node-id order, then the other
/// nodes (a disturbance station) in their order; other models unchanged.
pub(super) fn order_network(net: &NetworkSection, endpoints: &[String]) -> NetworkSection {
    let NetworkSection::Wifi80211b(c) = net else {
        return net.clone();
    };
    let mut c = c.as_ref().clone();
    let mut nodes = Vec::with_capacity(c.nodes.len());
    for nm in endpoints {
        if let Some(n) = c.nodes.iter().find(|n| &n.name == nm) {
            nodes.push(n.clone());
        }
    }
    nodes.extend(
        c.nodes
            .iter()
            .filter(|n| !endpoints.contains(&n.name))
            .cloned(),
    );
    c.nodes = nodes;
    NetworkSection::Wifi80211b(Box::new(c))
}
