//! PBASC loops on the loop engine of [`crate::component::control_loop`]: builds the loops of a
//! setup on a network and runs them to the end (used by `kind = "pbasc"` and by PBASC loops of
//! `kind = "control"`).

use nalgebra::DVector;

use super::run::components;
use crate::component::control_loop::pbasc::{
    ArmLoop, LoopState, PbascLoops, Reference, reply_bytes, sample_bytes,
};
use crate::component::control_loop::{
    ControlWorld, CpuNode, LoopAddr, TaskRole, check_tag, node_component,
};
use crate::component::{Msg, NetHost};
use crate::control::controller::{BiasSchedule, NetworkedController};
use crate::control::energy::{EnergyMonitor, EnergyTolerance};
use crate::control::packet::{HoldConfig, PlantReceiver};
use crate::control::scattering::Scattering;
use crate::control::trajectory::{JointTrajectories, Trajectory};
use crate::dynamics::Chain;
use crate::experiment::common::{RunError, RunOptions};
use crate::experiment::loops::Layout;
use crate::experiment::nodes::NodesSection;
use crate::experiment::pbasc::trace_file_name;
use crate::experiment::sampling::SamplingSection;
use crate::kernel::ComponentId;
use crate::ode::Segmented;
use crate::output::Trace;
use crate::rng::StreamFactory;
use crate::scenario::{Loaded, Simulation};
use crate::time::{SimDuration, SimTime};

/// One PBASC loop's parts as [`simulate`] runs them (every loop of a run has the same).
pub(crate) struct ArmSetup<'a> {
    /// The robot H_p.
    pub chain: &'a Chain,
    /// Λ diagonal (H_lc, (32)).
    pub lambda: &'a DVector<f64>,
    /// K_c diagonal (27).
    pub k_c: &'a DVector<f64>,
    /// The wave impedance b (18), (20).
    pub b: f64,
    /// y_d per joint.
    pub trajectory: &'a [Trajectory],
    /// q(0) (default y_d(0)) and q̇(0) (default 0).
    pub q0: Option<&'a [f64]>,
    /// q̇(0).
    pub qd0: Option<&'a [f64]>,
    /// r_c(t) (27).
    pub bias: &'a BiasSchedule,
    /// A5/A6 options.
    pub packets: HoldConfig,
    /// Tolerance of the energy checks.
    pub energy: EnergyTolerance,
    /// Duration, integrator, log grid.
    pub simulation: &'a Simulation,
    /// The sampling section of each loop, by loop index.
    pub sampling: Vec<&'a SamplingSection>,
    /// Loop k (0-based) takes its first sample at k × `stagger`.
    pub stagger: SimDuration,
    /// Node names, addresses and controller nodes.
    pub layout: &'a Layout,
    /// Node CPUs.
    pub nodes: Cpus<'a>,
}

/// Where the node CPUs of a PBASC run come from.
#[derive(Clone, Copy)]
pub(crate) enum Cpus<'a> {
    /// `kind = "pbasc"`: `[nodes.plant]` for every plant node, `[nodes.controller]` for every
    /// controller node.
    Pbasc(&'a NodesSection),
    /// `kind = "control"`: the kernel configuration of each node that has a table, by name
    /// (task 0 the loop task, handler 0 `net_rx`, as the PBASC nodes expect).
    Configs(&'a std::collections::BTreeMap<String, crate::node::NodeKernelConfig>),
}

impl Cpus<'_> {
    fn plant(
        self,
        node: &str,
        streams: &StreamFactory,
    ) -> Result<Option<crate::component::cpu::NodeCpu>, crate::experiment::SimulationError> {
        match self {
            Cpus::Pbasc(n) => crate::experiment::nodes::build_plant(n, node, streams),
            Cpus::Configs(c) => crate::experiment::nodes::build_from(c.get(node).cloned(), streams),
        }
    }

    fn controller(
        self,
        node: &str,
        streams: &StreamFactory,
    ) -> Result<Option<crate::component::cpu::NodeCpu>, crate::experiment::SimulationError> {
        match self {
            Cpus::Pbasc(n) => crate::experiment::nodes::build_controller(n, node, streams),
            Cpus::Configs(c) => crate::experiment::nodes::build_from(c.get(node).cloned(), streams),
        }
    }
}

/// A finished PBASC simulation: the world closed at the end instant.
pub(crate) struct Simulated {
    /// Loops ([`ControlWorld::pbasc`]), network, CPUs.
    pub world: ControlWorld,
    /// The kernel's counters.
    pub stats: crate::kernel::RunStats,
    /// The sampling policy of each loop as `summary.json` shows it.
    pub policies: Vec<crate::experiment::sampling::PolicyFigures>,
}

/// Builds the loops of `setup` on `net` and runs them to the end. Loop `i` records its trace
/// when `traced(i)` and files are written; `columns` renames the trace's columns (same
/// count, same order) for a kind that names them its own way.
pub(crate) fn simulate(
    l: &Loaded,
    setup: &ArmSetup<'_>,
    net: Box<dyn crate::net::Network>,
    streams: &StreamFactory,
    opts: &RunOptions,
    traced: &dyn Fn(usize) -> bool,
    columns: Option<Vec<String>>,
) -> Result<Simulated, RunError> {
    let sim = |e: crate::experiment::SimulationError| RunError::Simulation(e);
    let layout = setup.layout;
    let n = setup.chain.dof();
    let simulation = setup.simulation;
    let end = SimTime::ZERO + simulation.duration;
    let traj = JointTrajectories(setup.trajectory.to_vec());
    let y0 = traj.sample(0.0);
    let q0 = setup.q0.map_or(y0.pos.clone(), DVector::from_column_slice);
    let qd0 = setup
        .qd0
        .map_or(DVector::zeros(n), DVector::from_column_slice);
    let scat = Scattering::new(setup.b).map_err(|e| RunError::Simulation(e.into()))?;
    let mut x0 = DVector::zeros(3 * n + 3);
    x0.rows_mut(0, n).copy_from(&q0);
    x0.rows_mut(n, n).copy_from(&qd0);
    let rows = simulation.duration.as_nanos() / simulation.log_period.as_nanos().max(1) + 1;
    let mut loops = Vec::with_capacity(layout.loops.len());
    let mut policies = Vec::with_capacity(layout.loops.len());
    let mut cpus: Vec<Option<CpuNode>> = (0..layout.names.len()).map(|_| None).collect();
    for (i, plant_name) in layout.plant_names.iter().enumerate() {
        let sys = ArmLoop::new(
            setup.chain.clone(),
            traj.clone(),
            setup.lambda.clone(),
            scat,
        );
        let plant = Segmented::new(
            sys,
            x0.clone(),
            simulation.integrator.clone(),
            Some(simulation.log_period),
        );
        let reference = Reference {
            traj: traj.clone(),
            bias: setup.bias.clone(),
            lambda: setup.lambda.clone(),
        };
        let a = layout.loops[i];
        let addr = LoopAddr {
            plant: a.plant,
            controller: a.controller,
            samples: a.samples_flow,
            controls: a.replies_flow,
            sample_bytes: sample_bytes(n),
            control_bytes: reply_bytes(n),
        };
        let (policy, info) =
            crate::experiment::sampling::policy(setup.sampling[i], n, setup.lambda).map_err(sim)?;
        policies.push(info);
        let ctrl = NetworkedController::new(setup.b, setup.k_c.clone(), setup.lambda.clone())
            .map_err(|e| sim(e.into()))?;
        let mut lp = LoopState::new(
            addr,
            plant,
            reference,
            (policy, ctrl),
            PlantReceiver::new(n, setup.packets),
            EnergyMonitor::new(n, setup.energy),
        );
        if let Some(c) = &columns {
            lp.trace = crate::output::Trace::new(c.clone());
        }
        lp.warmup_s = l.analysis.warmup.as_secs_f64();
        // The error statistics come from the log grid either way; its text only if written.
        let record = crate::experiment::common::trace_on(l, opts) && traced(i);
        lp.trace.set_recording(record);
        if record {
            crate::experiment::common::stream_trace(l, &mut lp.trace, opts, &trace_file_name(i))?;
            lp.trace.reserve_rows(usize::try_from(rows).unwrap_or(0));
        }
        // Task 0 of a PBASC plant's CPU is its loop's sampler.
        cpus[layout.loops[i].plant as usize] = setup
            .nodes
            .plant(plant_name, streams)
            .map_err(sim)?
            .map(|c| CpuNode::new(c, vec![TaskRole::Sampler(i)]));
        loops.push(lp);
    }
    for (name, served) in &layout.controllers {
        let node = layout.loops[served[0]].controller as usize;
        // Task 0 of a PBASC controller's CPU serves every loop of the node.
        cpus[node] = setup
            .nodes
            .controller(name, streams)
            .map_err(sim)?
            .map(|c| CpuNode::new(c, vec![TaskRole::Controllers]));
    }
    // Component ids as in every control run: 0 the network driver, 1 the logger (never
    // scheduled here: a PBASC loop logs from its ODE), then one node component per node id.
    // Only the loop endpoints receive the network's outcomes.
    let mut endpoints = vec![None; layout.names.len()];
    for a in &layout.loops {
        endpoints[a.plant as usize] = Some(node_component(a.plant));
    }
    for (_, served) in &layout.controllers {
        let node = layout.loops[served[0]].controller;
        endpoints[node as usize] = Some(node_component(node));
    }
    let host = NetHost::new(net, ComponentId(0), endpoints);
    let mut world = ControlWorld::new(host, Vec::new(), Trace::new(Vec::new()), cpus);
    world.pbasc = PbascLoops::new(loops);
    let (mut k, _) = components(world, &layout.names, simulation.log_period, end, opts);
    for (i, a) in layout.loops.iter().enumerate() {
        let first = SimDuration::from_nanos(setup.stagger.as_nanos() * i as u64);
        k.schedule_at(
            SimTime::ZERO + first,
            node_component(a.plant),
            Msg::Timer(check_tag(i)),
        )
        .map_err(|e| sim(e.into()))?;
    }
    crate::experiment::common::drive_with(&mut k, end, opts)?;
    let stats = k.stats();
    let mut world = k.into_world();
    world
        .pbasc
        .finish(end)
        .map_err(|e| RunError::Simulation(crate::experiment::SimulationError::Plant(e)))?;
    Ok(Simulated {
        world,
        stats,
        policies,
    })
}
