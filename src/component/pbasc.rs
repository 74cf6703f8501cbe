//! The paper's PBASC architecture (Fig. 2) as event handlers around a continuous plant.
//!
//! Continuous part ([`ArmLoop`], one ODE): the robot (30) under the local sliding-mode
//! controller H_lc (31)-(32) with the plant-side scattering (18) in the loop, the VPH value
//! `v_cd` held (26), and quadrature states for the VPS integral (25) and the energy monitors
//! (23)-(24), (17).
//!
//! State layout, for `n` joints: `[q (n), q' (n), ∫u_p dt (n), ∫|u_p|² dt, ∫|v_cd|² dt,
//! ∫ sᵀz dt]`. The three quadratures restart from zero at every sampling instant.
//!
//! Discrete part: the plant node (node 0, `plant`) samples at the instants chosen by the
//! policy (Γ_d (15)-(16) or FSP), forms `u_p[i]` by the VPS (25) and sends it with its sequence
//! number `i` and its weight `T_i`; the controller node (node 1, `controller`) drops stale
//! packets (A5), solves (20)+(27) and replies `v_c[i]`; the plant node takes replies through
//! the A5/A6 receiver and sets the held `v_cd`.
//!
//! A world holds one or more loops ([`LoopState`], addressed by [`LoopAddress`]) on one
//! network (`[loops]`, `docs/multi-loop.md`): each plant node belongs to one loop; a controller
//! node serves one loop or, shared, several. Loops interact only through the network and a
//! shared controller's CPU.
//!
//! Packet encodings (their sizes are what the network carries): sample = sequence number
//! (u32) + timestamp (u64 ns) + weight `T_i` (u64 ns) + `n` f64 = `20 + 8n` bytes; reply =
//! sequence number (u32) + timestamp (u64 ns) + `n` f64 = `12 + 8n` bytes.

use std::cell::RefCell;
use std::collections::{BTreeMap, VecDeque};

use nalgebra::{DMatrix, DVector};

use super::cpu::NodeCpu;
use super::{HasNet, Msg, NetHost, arm};
use crate::control::controller::{BiasSchedule, NetworkedController};
use crate::control::energy::{EnergyMonitor, IntervalQuadrature};
use crate::control::local::tracking;
use crate::control::packet::{PlantReceiver, SeqFilter};
use crate::control::scattering::Scattering;
use crate::control::trajectory::{JointTrajectories, TrajectorySample};
use crate::control::trigger::SamplingPolicy;
use crate::control::vps;
use crate::dynamics::{Chain, Workspace};
use crate::kernel::{Component, Context, HandlerResult};
use crate::net::{Destination, FlowId, NetEvent, NodeId, PacketId, SendRequest};
use crate::node::{HandlerId, JobId, NodeEvent, TaskId};
use crate::ode::{OdeSystem, Segmented};
use crate::output::Trace;
use crate::time::{SimDuration, SimTime};

/// Node id of the plant in a single-loop run (see [`LoopAddress::SINGLE`]).
pub const PLANT_NODE: u32 = 0;
/// Node id of the networked controller.
pub const CONTROLLER_NODE: u32 = 1;
/// Flow of samples (plant -> controller).
pub const FLOW_SAMPLES: u32 = 0;
/// Flow of replies (controller -> plant).
pub const FLOW_REPLIES: u32 = 1;

/// Size in bytes of a sample packet for `n` joints (see the module doc).
pub fn sample_bytes(n: usize) -> u32 {
    (20 + 8 * n) as u32
}
/// Size in bytes of a reply packet for `n` joints.
pub fn reply_bytes(n: usize) -> u32 {
    (12 + 8 * n) as u32
}

struct Scratch {
    ws: Workspace,
    m: DMatrix<f64>,
    q: Vec<f64>,
    qd: Vec<f64>,
    /// s (34).
    sv: Vec<f64>,
    /// C(q, q') s.
    c_s: Vec<f64>,
    fr: Vec<f64>,
    /// Right-hand side, then the solution, of M x = f_p - C s - friction.
    rhs: Vec<f64>,
    traj: TrajectorySample,
}

/// The continuous part of the remote system: robot + H_lc + plant-side scattering.
pub struct ArmLoop {
    chain: Chain,
    n: usize,
    traj: JointTrajectories,
    lambda: DVector<f64>,
    scat: Scattering,
    /// The VPH output `v_cd(t)` (26), held between events.
    pub v_cd: DVector<f64>,
    /// The plant-side disturbance input `r_p` (zero in the paper's experiments).
    pub r_p: DVector<f64>,
    scratch: RefCell<Scratch>,
}

impl ArmLoop {
    /// A loop for `chain` tracking `traj` with `Lambda = diag(lambda)` and wave impedance `b`.
    pub fn new(
        chain: Chain,
        traj: JointTrajectories,
        lambda: DVector<f64>,
        scat: Scattering,
    ) -> Self {
        let n = chain.dof();
        let scratch = Scratch {
            ws: chain.workspace(),
            m: DMatrix::zeros(n, n),
            q: vec![0.0; n],
            qd: vec![0.0; n],
            sv: vec![0.0; n],
            c_s: vec![0.0; n],
            fr: vec![0.0; n],
            rhs: vec![0.0; n],
            traj: TrajectorySample::zeros(n),
        };
        ArmLoop {
            chain,
            n,
            traj,
            lambda,
            scat,
            v_cd: DVector::zeros(n),
            r_p: DVector::zeros(n),
            scratch: RefCell::new(scratch),
        }
    }
    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.n
    }
    /// Index of the first VPS quadrature state.
    pub fn i_up(&self) -> usize {
        2 * self.n
    }
    /// Index of ∫|u_p|².
    pub fn i_up_sq(&self) -> usize {
        3 * self.n
    }
    /// Index of ∫|v_cd|².
    pub fn i_vcd_sq(&self) -> usize {
        3 * self.n + 1
    }
    /// Index of ∫ sᵀz (17).
    pub fn i_port(&self) -> usize {
        3 * self.n + 2
    }
}

impl OdeSystem for ArmLoop {
    fn dim(&self) -> usize {
        3 * self.n + 3
    }

    /// `rhs` reads only q and q'; the VPS and energy quadratures never feed back.
    fn coupled_dim(&self) -> usize {
        2 * self.n
    }

    fn rhs(&self, t: f64, x: &DVector<f64>, dx: &mut DVector<f64>) {
        let n = self.n;
        let mut sc = self.scratch.borrow_mut();
        let Scratch {
            ws,
            m,
            q,
            qd,
            sv,
            c_s,
            fr,
            rhs,
            traj,
        } = &mut *sc;
        let (x, dx) = (x.as_slice(), dx.as_mut_slice());
        assert!(x.len() == 3 * n + 3 && dx.len() == 3 * n + 3);
        q.copy_from_slice(&x[..n]);
        qd.copy_from_slice(&x[n..2 * n]);
        self.traj.sample_into(t, traj);
        let (yd, yd_vel, yd_acc) = (
            traj.pos.as_slice(),
            traj.vel.as_slice(),
            traj.acc.as_slice(),
        );
        let (lambda, v_cd, r_p) = (
            self.lambda.as_slice(),
            self.v_cd.as_slice(),
            self.r_p.as_slice(),
        );
        let sqrt_2b = self.scat.sqrt_2b();
        let b = self.scat.b();
        let (mut up_sq, mut vcd_sq, mut port) = (0.0, 0.0, 0.0);
        for j in 0..n {
            let e = q[j] - yd[j];
            let s = (qd[j] - yd_vel[j]) + lambda[j] * e; // (34)
            let z = b * s - sqrt_2b * v_cd[j]; // (18)
            let up = (b * s + z) / sqrt_2b; // (18)
            rhs[j] = r_p[j] - z; // f_p: negative feedback, Fig. 2
            sv[j] = s;
            dx[2 * n + j] = up; // VPS integral (25)
            up_sq += up * up;
            vcd_sq += v_cd[j] * v_cd[j];
            port += s * z; // (17)
        }
        // H_lc (31)-(32) in the plant (30): tau = M y_r'' + C y_r' + g + f_p and
        // M q'' = tau - C q' - g - friction give M q'' = M y_r'' - C s + f_p - friction, since
        // s = q' - y_r' (34). M and the Christoffel product C(q, q') s come from one kinematics
        // pass (CRBA + one polarised RNEA pass, `docs/dynamics.md`); gravity cancels.
        self.chain
            .mass_matrix_and_coriolis_product_with(ws, q, qd, sv, m, c_s);
        self.chain.friction_torque_with(qd, fr);
        for j in 0..n {
            rhs[j] += -c_s[j] - fr[j];
        }
        // M is symmetric, so its column-major storage is also row-major.
        let ok = crate::dynamics::dense_cholesky_solve_in_place(m.as_mut_slice(), rhs).is_ok();
        for j in 0..n {
            // y_r'' = y_d'' - Lambda e' (32).
            let yr_acc = yd_acc[j] - lambda[j] * (qd[j] - yd_vel[j]);
            dx[j] = qd[j];
            dx[n + j] = if ok { yr_acc + rhs[j] } else { f64::NAN };
        }
        dx[3 * n] = up_sq;
        dx[3 * n + 1] = vcd_sq;
        dx[3 * n + 2] = port;
    }

    /// The Jacobian of the right-hand side without the terms of the Coriolis product and of
    /// M(q)'s dependence on q (`docs/ode.md`, "Supplied Jacobian"): with
    /// `q'' = y_r'' + M⁻¹(r_p − z − C(q, q') s − D q' − F_c sign q')`, `z = b s − √(2b) v_cd`,
    /// `s = q' − y_d' + Λ(q − y_d)` and `y_r'' = y_d'' − Λ(q' − y_d')`,
    ///
    /// - ∂q''/∂q ≈ −b M⁻¹ Λ and ∂q''/∂q' ≈ −Λ − M⁻¹(b I + D): exact for the scattering (18),
    ///   the sliding variable (34), H_lc's reference (32) and viscous friction — the part that
    ///   makes the system stiff (rates b / λ(M), up to 6 000 1/s for the paper's arm);
    /// - the quadrature rows exactly: ∂u_p/∂q' = √(2b) I (and Λ times it for q),
    ///   ∂|u_p|²/∂q'_j = 2 √(2b) u_pj, ∂(sᵀz)/∂q'_j = z_j + b s_j.
    ///
    /// It costs one CRBA and one Cholesky factorisation instead of 2n + 1 right-hand sides.
    fn jacobian(&self, t: f64, x: &DVector<f64>, jac: &mut DMatrix<f64>) -> bool {
        let n = self.n;
        let mut sc = self.scratch.borrow_mut();
        let Scratch {
            ws,
            m,
            q,
            rhs,
            traj,
            ..
        } = &mut *sc;
        q.copy_from_slice(&x.as_slice()[..n]);
        self.chain.mass_matrix_with(ws, q, m);
        // M is symmetric, so its column-major storage is also row-major.
        let m = m.as_mut_slice();
        if crate::dynamics::dense_cholesky_factor(m, n).is_err() {
            return false;
        }
        self.traj.sample_into(t, traj);
        let b = self.scat.b();
        let sqrt_2b = self.scat.sqrt_2b();
        for j in 0..n {
            // Column j of M⁻¹.
            rhs.fill(0.0);
            rhs[j] = 1.0;
            crate::dynamics::dense_cholesky_solve(m, rhs);
            let lam = self.lambda[j];
            let b_d = b + self.chain.joint_damping(j);
            jac[(j, n + j)] = 1.0;
            for i in 0..n {
                jac[(n + i, j)] = -b * lam * rhs[i];
                jac[(n + i, n + j)] = -b_d * rhs[i];
            }
            jac[(n + j, n + j)] -= lam;
            let e = x[j] - traj.pos[j];
            let sj = (x[n + j] - traj.vel[j]) + lam * e;
            let z = b * sj - sqrt_2b * self.v_cd[j];
            let up = (b * sj + z) / sqrt_2b;
            // Quadratures: ∂/∂q_j = Λ_j ∂/∂q'_j, since s_j is their only dependence.
            for (row, d) in [
                (2 * n + j, sqrt_2b),
                (3 * n, 2.0 * up * sqrt_2b),
                (3 * n + 2, z + b * sj),
            ] {
                jac[(row, n + j)] = d;
                jac[(row, j)] = lam * d;
            }
        }
        x.iter().all(|v| v.is_finite()) && jac.iter().all(|v| v.is_finite())
    }
}

/// The references the outputs compare against (kept apart from the ODE for logging).
#[derive(Clone, Debug)]
pub struct Reference {
    /// `y_d` per joint.
    pub traj: JointTrajectories,
    /// `r_c(t)` (the obstacle bias), so that `y_da = y_d + r_c` (8).
    pub bias: BiasSchedule,
    /// `Lambda` diagonal.
    pub lambda: DVector<f64>,
}

/// Running |error| statistics of one joint over the log grid.
#[derive(Clone, Copy, Debug, Default)]
pub struct ErrStats {
    /// Σ|err|.
    pub sum_abs: f64,
    /// Σ err².
    pub sum_sq: f64,
    /// max |err|.
    pub max_abs: f64,
    /// Samples.
    pub count: u64,
}

impl ErrStats {
    fn push(&mut self, e: f64) {
        self.sum_abs += e.abs();
        self.sum_sq += e * e;
        self.max_abs = self.max_abs.max(e.abs());
        self.count += 1;
    }
    /// Mean |err| (0 without samples).
    pub fn mean(&self) -> f64 {
        self.sum_abs / self.count.max(1) as f64
    }
    /// RMS of err (0 without samples).
    pub fn rms(&self) -> f64 {
        (self.sum_sq / self.count.max(1) as f64).sqrt()
    }
    /// `{mean, rms, max}` as JSON (radians for revolute joints).
    pub fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "mean": self.mean(),
            "rms": self.rms(),
            "max": self.max_abs,
        })
    }
}

/// One sampling instant `t_i`.
#[derive(Clone, Debug, PartialEq)]
pub struct SampleRow {
    /// Index i.
    pub seq: u64,
    /// `t_i`.
    pub t: SimTime,
    /// `T_i` chosen at `t_i`.
    pub interval: SimDuration,
    /// `|e(t_i)|`.
    pub e_norm: f64,
    /// `|s(t_i)|`.
    pub s_norm: f64,
    /// `|u_p[i]|`.
    pub up_norm: f64,
    /// `|v_cd|` held from `t_i` on (after the A6 decision).
    pub vcd_norm: f64,
}

/// Counters of the two endpoints.
#[derive(Clone, Copy, Debug, Default)]
pub struct LoopCounters {
    /// Samples the plant sent.
    pub samples_sent: u64,
    /// Samples the controller received (before A5).
    pub samples_received: u64,
    /// Samples the controller dropped as stale (A5).
    pub samples_dropped_stale: u64,
    /// Samples the network dropped.
    pub samples_lost: u64,
    /// Replies the controller sent.
    pub replies_sent: u64,
    /// Replies the plant received (before A5).
    pub replies_received: u64,
    /// Replies the network dropped.
    pub replies_lost: u64,
}

struct SamplePacket {
    /// The loop it belongs to.
    lp: usize,
    seq: u64,
    u_p: DVector<f64>,
    weight: SimDuration,
}

struct ReplyPacket {
    lp: usize,
    seq: u64,
    v_c: DVector<f64>,
}

/// The state of one control loop (one remote system and what its two ends know of it).
pub struct LoopState {
    /// The continuous part.
    pub plant: Segmented<ArmLoop>,
    /// References for the outputs.
    pub reference: Reference,
    /// `trace.csv` of this loop.
    pub trace: Trace,
    /// A5/A6 at the plant.
    pub receiver: PlantReceiver,
    /// Energy monitors (22)-(24).
    pub energy: EnergyMonitor,
    /// Every sampling instant.
    pub samples: Vec<SampleRow>,
    /// Counters.
    pub counters: LoopCounters,
    /// Per joint: |y - y_da| and |y - y_d| on the log grid.
    pub err_yda: Vec<ErrStats>,
    /// Per joint |y - y_d|.
    pub err_yd: Vec<ErrStats>,
    /// The interval in force (for the trace).
    pub current_interval: SimDuration,
    /// The last sampling instant (for the trace).
    pub last_sample: SimTime,
    /// The plant node's CPU (`None`: the paper's instantaneous node).
    pub plant_cpu: Option<NodeCpu>,
    /// Integrals over the log grid by the trapezoid rule, e = y − y_d: ∫ e eᵀ dt (n x n,
    /// row-major; its diagonal is each joint's ISE).
    pub grid_eet: Vec<f64>,
    /// ∫ |e_j| dt per joint (IAE), the same rule.
    pub grid_iae: Vec<f64>,
    /// The last log point: its time (s) and e.
    grid_last: Option<(f64, Vec<f64>)>,
    /// The error statistics and the grid integrals count log points at or after it (s;
    /// `[analysis] warmup`, default 0).
    pub warmup_s: f64,
}

/// The shared state of a PBASC run: one or more loops ([`LoopState`]) on one network.
pub struct PbascWorld {
    /// The loops, by loop index (0-based).
    pub loops: Vec<LoopState>,
    /// The network.
    pub host: NetHost,
    /// The controller nodes' CPUs, by controller index (`None`: the paper's instantaneous
    /// node). A controller serving several plants has one CPU for all of them.
    pub controller_cpus: Vec<Option<NodeCpu>>,
    sample_payloads: BTreeMap<PacketId, SamplePacket>,
    reply_payloads: BTreeMap<PacketId, ReplyPacket>,
}

impl HasNet for PbascWorld {
    fn net_host(&mut self) -> &mut NetHost {
        &mut self.host
    }
}

/// Trace column names for `n` joints: `y{j}, y_d{j}, y_da{j}, e{j}` (rad), `s{j}` (rad/s),
/// then `t_i` (last sampling instant, s) and `T_i` (interval in force, s).
pub fn trace_columns(n: usize) -> Vec<String> {
    let mut c = Vec::new();
    for j in 1..=n {
        for name in ["y", "y_d", "y_da", "e", "s"] {
            c.push(format!("{name}{j}"));
        }
    }
    c.push("t_i".into());
    c.push("T_i".into());
    c
}

impl LoopState {
    /// A loop; `plant` starts at t = 0.
    pub fn new(
        plant: Segmented<ArmLoop>,
        reference: Reference,
        receiver: PlantReceiver,
        energy: EnergyMonitor,
    ) -> Self {
        let n = plant.system().dof();
        LoopState {
            plant,
            reference,
            trace: Trace::new(trace_columns(n)),
            receiver,
            energy,
            samples: Vec::new(),
            counters: LoopCounters::default(),
            err_yda: vec![ErrStats::default(); n],
            err_yd: vec![ErrStats::default(); n],
            current_interval: SimDuration::ZERO,
            last_sample: SimTime::ZERO,
            plant_cpu: None,
            grid_eet: vec![0.0; n * n],
            grid_iae: vec![0.0; n],
            grid_last: None,
            warmup_s: 0.0,
        }
    }

    /// Advances the plant to `t`, logging the trace and the error statistics on the way.
    pub fn advance(&mut self, t: SimTime) -> Result<(), crate::ode::OdeError> {
        let n = self.plant.system().dof();
        let interval = self.current_interval.as_secs_f64();
        let t_i = self.last_sample.as_secs_f64();
        let LoopState {
            plant,
            reference,
            trace,
            err_yda,
            err_yd,
            grid_eet,
            grid_iae,
            grid_last,
            warmup_s,
            ..
        } = self;
        let warmup_s = *warmup_s;
        let mut row = vec![0.0; 5 * n + 2];
        let mut r_c = DVector::zeros(n);
        let mut e_now = vec![0.0; n];
        plant.advance_to(t, &mut |ts, x| {
            let at = SimTime::from_secs_f64(ts);
            reference.bias.at_into(at, &mut r_c);
            for j in 0..n {
                let (yd, yd_dot, _) = reference.traj.0[j].eval(ts);
                let y = x[j];
                let e = y - yd;
                let s = (x[n + j] - yd_dot) + reference.lambda[j] * e;
                let yda = yd + r_c[j];
                row[5 * j] = y;
                row[5 * j + 1] = yd;
                row[5 * j + 2] = yda;
                row[5 * j + 3] = e;
                row[5 * j + 4] = s;
                if ts >= warmup_s {
                    err_yda[j].push(y - yda);
                    err_yd[j].push(e);
                }
                e_now[j] = e;
            }
            if ts < warmup_s {
                // Before the window: the trace only.
            } else if let Some((t0, e0)) = grid_last.as_mut() {
                let half = 0.5 * (ts - *t0);
                for j in 0..n {
                    grid_iae[j] += half * (e0[j].abs() + e_now[j].abs());
                    for k in 0..n {
                        grid_eet[j * n + k] += half * (e0[j] * e0[k] + e_now[j] * e_now[k]);
                    }
                }
                *t0 = ts;
                e0.copy_from_slice(&e_now);
            } else {
                *grid_last = Some((ts, e_now.clone()));
            }
            row[5 * n] = t_i;
            row[5 * n + 1] = interval;
            trace.push(at, &row);
        })
    }

    fn quadratures(&self) -> IntervalQuadrature {
        let sys = self.plant.system();
        let x = self.plant.state();
        IntervalQuadrature {
            up_sq: x[sys.i_up_sq()],
            vcd_sq: x[sys.i_vcd_sq()],
        }
    }

    /// Closes the loop's run at `end`: final advance and energy tail.
    pub fn finish(&mut self, end: SimTime) -> Result<(), crate::ode::OdeError> {
        self.advance(end)?;
        let q = self.quadratures();
        self.energy.finish(end, q);
        Ok(())
    }
}

impl PbascWorld {
    /// A world of `loops` on `host`, with `controllers` controller nodes (CPUs set later).
    pub fn new(loops: Vec<LoopState>, host: NetHost, controllers: usize) -> Self {
        PbascWorld {
            loops,
            host,
            controller_cpus: (0..controllers).map(|_| None).collect(),
            sample_payloads: BTreeMap::new(),
            reply_payloads: BTreeMap::new(),
        }
    }

    /// Closes every loop at `end`.
    pub fn finish(&mut self, end: SimTime) -> Result<(), crate::ode::OdeError> {
        self.loops.iter_mut().try_for_each(|l| l.finish(end))
    }
}

/// Where a node's CPU lives in the world.
#[derive(Clone, Copy, Debug)]
enum CpuSlot {
    /// The plant node of loop `k`.
    Plant(usize),
    /// Controller node `c`.
    Controller(usize),
}

impl CpuSlot {
    fn of(self, w: &mut PbascWorld) -> &mut Option<NodeCpu> {
        match self {
            CpuSlot::Plant(k) => &mut w.loops[k].plant_cpu,
            CpuSlot::Controller(c) => &mut w.controller_cpus[c],
        }
    }
}

/// The network addresses of one loop: its two nodes and its two flows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LoopAddress {
    /// Loop index (0-based).
    pub index: usize,
    /// Node id of the plant (remote system).
    pub plant: NodeId,
    /// Node id of the controller that serves it.
    pub controller: NodeId,
    /// Flow of samples (plant -> controller).
    pub samples_flow: FlowId,
    /// Flow of replies (controller -> plant).
    pub replies_flow: FlowId,
}

impl LoopAddress {
    /// The single loop of a classic scenario: nodes 0 and 1, flows 0 and 1.
    pub const SINGLE: LoopAddress = LoopAddress {
        index: 0,
        plant: PLANT_NODE,
        controller: CONTROLLER_NODE,
        samples_flow: FLOW_SAMPLES,
        replies_flow: FLOW_REPLIES,
    };
}

/// Timer tag of the plant's sampling instants.
pub const TIMER_SAMPLE: u32 = 0;
/// Timer tag of a node's CPU ([`NodeCpu`]), on either node.
pub const TIMER_CPU: u32 = 1;
/// Segment action: read the sensor and form `u_p[i]` by the VPS (25) (plant, `sampler`).
pub const ACTION_READ: u32 = 1;
/// Segment action: compute (20) + (27) for the sample (controller, `controller`).
pub const ACTION_COMPUTE: u32 = 2;
/// Segment action: hand the packet to the network (both loop tasks).
pub const ACTION_SEND: u32 = 3;
/// Task index of the loop task on a node CPU (`sampler` on the plant, `controller` on the
/// controller); other tasks are background load.
pub const LOOP_TASK: TaskId = 0;
/// Handler index of the network receive interrupt on a node CPU, when it has one.
pub const NET_RX: HandlerId = 0;

/// A sampler job between its release and its end.
struct SamplerJob {
    /// The local-clock instant it was released for.
    release_local: i128,
    /// Set by the read, taken by the send.
    sample: Option<SamplePacket>,
    read: bool,
}

/// A plant node: sensor (sampler + VPS) and actuator (VPH) of one remote system.
///
/// Without a CPU every action is instantaneous: the sample is read and sent at the sampling
/// instant, a reply is applied on delivery. With a CPU (`docs/node-kernels.md`, "PBASC on node
/// kernels") the sampling instant releases a job of the `sampler` task ([`LOOP_TASK`]); the
/// plant is sampled, `T_i` chosen and `u_p[i]` formed when its [`ACTION_READ`] segment ends, and
/// the packet leaves when its [`ACTION_SEND`] segment ends. The next sampling instant is the
/// local-clock instant of this release plus `T_i` (a timer by the plant's clock; if it is already
/// past at the read, the next job is released at once). A reply is applied when the receive
/// handler [`NET_RX`] ends (on delivery if the CPU has none).
pub struct PlantNode {
    /// Its loop's addresses.
    pub addr: LoopAddress,
    /// Node name (diagnostics).
    name: String,
    /// The sampling policy (Γ_d or FSP).
    pub policy: Box<dyn SamplingPolicy>,
    /// Index of the next sample.
    pub i: u64,
    /// `T_{i-1}`.
    pub t_prev: SimDuration,
    /// End of the run: sampling instants are in `[0, end)`.
    pub end: SimTime,
    /// Local instant of the pending sampling timer.
    next_local: Option<i128>,
    /// Local instant of the release being made.
    releasing: Option<i128>,
    /// The next sampling timer, scheduled when the handler ends (after the sends).
    next_sample: Option<(SimTime, i128)>,
    jobs: BTreeMap<JobId, SamplerJob>,
    /// Replies waiting for the receive handler.
    rx: VecDeque<PacketId>,
}

impl PlantNode {
    /// The plant node of the loop at `addr`, named `name`; it has a CPU when that loop's
    /// [`LoopState::plant_cpu`] is set. The first sampling instant (`Msg::Timer(TIMER_SAMPLE)`)
    /// is scheduled by the caller.
    pub fn new(
        addr: LoopAddress,
        name: impl Into<String>,
        policy: Box<dyn SamplingPolicy>,
        end: SimTime,
    ) -> Self {
        PlantNode {
            addr,
            name: name.into(),
            policy,
            i: 0,
            t_prev: SimDuration::ZERO,
            end,
            next_local: None,
            releasing: None,
            next_sample: None,
            jobs: BTreeMap::new(),
            rx: VecDeque::new(),
        }
    }

    /// Samples the plant at `now`: A6/VPH (26), Γ_d or FSP, VPS (25), energy bookkeeping.
    fn read_sample(
        &mut self,
        ctx: &mut Context<'_, Msg, PbascWorld>,
    ) -> Result<SamplePacket, Box<dyn std::error::Error + Send + Sync>> {
        let now = ctx.now();
        let i = self.i;
        let lp = self.addr.index;
        let w = &mut ctx.world().loops[lp];
        let n = w.plant.system().dof();
        let x = w.plant.state().clone();
        let q = DVector::from_column_slice(&x.as_slice()[..n]);
        let qd = DVector::from_column_slice(&x.as_slice()[n..2 * n]);
        let traj = w.reference.traj.sample(now.as_secs_f64());
        let (e, s) = tracking(&q, &qd, &traj, &w.reference.lambda);
        // A6 / VPH (26): close the period [t_{i-1}, t_i) and decide what is held from t_i.
        if i >= 1 {
            let held = w.receiver.at_sample(now).clone();
            // Through `system_mut` only on a change: an untouched system lets the next ODE
            // segment start from the right-hand side the last one ended with.
            if !crate::ode::same_bits(w.plant.system().v_cd.as_slice(), held.as_slice()) {
                w.plant.system_mut().v_cd.copy_from(&held);
            }
            w.energy.hold_changed(now, &held);
        }
        // Γ_d (15)-(16) or FSP: T_i from e(t_i), s(t_i).
        let t_i = self.policy.next_interval(&e, &s);
        if t_i.is_zero() {
            return Err("the sampling policy returned a zero interval".into());
        }
        // VPS (25).
        let sys = w.plant.system();
        let (iu, iq, iv) = (sys.i_up(), sys.i_up_sq(), sys.i_vcd_sq());
        let u_p = if i == 0 {
            vps::first_sample(n)
        } else {
            let integral = DVector::from_column_slice(&x.as_slice()[iu..iu + n]);
            vps::sample(&integral, self.t_prev, t_i)?
        };
        let quad = (i >= 1).then(|| IntervalQuadrature {
            up_sq: x[iq],
            vcd_sq: x[iv],
        });
        w.energy.on_sample(now, quad, &u_p, t_i);
        // Restart the quadratures for [t_i, t_{i+1}].
        {
            let xs = w.plant.state_mut();
            for k in iu..iu + n {
                xs[k] = 0.0;
            }
            xs[iq] = 0.0;
            xs[iv] = 0.0;
        }
        w.samples.push(SampleRow {
            seq: i,
            t: now,
            interval: t_i,
            e_norm: e.norm(),
            s_norm: s.norm(),
            up_norm: u_p.norm(),
            vcd_norm: w.plant.system().v_cd.norm(),
        });
        w.current_interval = t_i;
        w.last_sample = now;
        self.t_prev = t_i;
        self.i += 1;
        Ok(SamplePacket {
            lp,
            seq: i,
            u_p,
            weight: t_i,
        })
    }

    /// Hands a sample to the network.
    fn send_sample(
        &mut self,
        ctx: &mut Context<'_, Msg, PbascWorld>,
        p: SamplePacket,
    ) -> HandlerResult {
        let now = ctx.now();
        let a = self.addr;
        let w = ctx.world();
        let n = w.loops[a.index].plant.system().dof();
        let id = w.host.send(
            now,
            SendRequest {
                src: a.plant,
                dst: Destination::Node(a.controller),
                flow: a.samples_flow,
                bytes: sample_bytes(n),
            },
        );
        w.sample_payloads.insert(id, p);
        w.loops[a.index].counters.samples_sent += 1;
        arm(ctx)
    }

    /// A6 on a reply that reached the plant's software.
    fn apply_reply(&mut self, ctx: &mut Context<'_, Msg, PbascWorld>, id: PacketId) {
        let now = ctx.now();
        let w = ctx.world();
        let Some(p) = w.reply_payloads.remove(&id) else {
            return;
        };
        let w = &mut w.loops[p.lp];
        w.counters.replies_received += 1;
        let outcome = w.receiver.on_reply(p.seq, &p.v_c, now);
        if outcome.applies_now() {
            let held = w.receiver.held().clone();
            w.plant.system_mut().v_cd.copy_from(&held);
            w.energy.hold_changed(now, &held);
        }
    }

    fn sample_dropped(ctx: &mut Context<'_, Msg, PbascWorld>, id: PacketId) {
        let w = ctx.world();
        if let Some(p) = w.sample_payloads.remove(&id) {
            w.loops[p.lp].counters.samples_lost += 1;
        }
    }

    /// Plans the sampling instant at local instant `local` (not before now, only inside the run).
    fn plan_sample(&mut self, ctx: &mut Context<'_, Msg, PbascWorld>, local: i128) {
        let now = ctx.now();
        let Some(cpu) = &ctx.world().loops[self.addr.index].plant_cpu else {
            return;
        };
        let Some(t) = cpu.kernel.clock().sim_at(local) else {
            return;
        };
        let t = t.max(now);
        if t < self.end {
            self.next_sample = Some((t, local));
        }
    }

    /// A release dropped, or a job killed, before its read: the next sampling instant is one
    /// interval in force `T_{i-1}` after it.
    fn resample_after(
        &mut self,
        ctx: &mut Context<'_, Msg, PbascWorld>,
        local: i128,
    ) -> HandlerResult {
        if self.i == 0 {
            return Err(
                "the first sampler job ended before its sensor read (its deadline is \
                        shorter than its read segment?): no sampling interval is known, \
                        sampling cannot continue"
                    .into(),
            );
        }
        self.plan_sample(ctx, local + self.t_prev.as_nanos() as i128);
        Ok(())
    }

    fn on_cpu_event(
        &mut self,
        ev: NodeEvent,
        ctx: &mut Context<'_, Msg, PbascWorld>,
    ) -> HandlerResult {
        let now = ctx.now();
        match ev {
            NodeEvent::JobReleased {
                task: LOOP_TASK,
                job,
                ..
            } => {
                let release_local = self.releasing.take().unwrap_or_default();
                self.jobs.insert(
                    job,
                    SamplerJob {
                        release_local,
                        sample: None,
                        read: false,
                    },
                );
            }
            NodeEvent::ReleaseSkipped {
                task: LOOP_TASK, ..
            } => {
                let local = self.releasing.take().unwrap_or_default();
                self.resample_after(ctx, local)?;
            }
            NodeEvent::SegmentDone {
                task: LOOP_TASK,
                job,
                action_tag,
                ..
            } => match action_tag {
                ACTION_READ => {
                    ctx.world().loops[self.addr.index].advance(now)?;
                    let p = self.read_sample(ctx)?;
                    let local = self.jobs.get(&job).map_or(0, |j| j.release_local);
                    self.plan_sample(ctx, local + p.weight.as_nanos() as i128);
                    if let Some(j) = self.jobs.get_mut(&job) {
                        j.sample = Some(p);
                        j.read = true;
                    }
                    if let Some(cpu) = ctx.world().loops[self.addr.index].plant_cpu.as_mut() {
                        cpu.mark_input(LOOP_TASK, job, now);
                    }
                }
                ACTION_SEND => {
                    if let Some(p) = self.jobs.get_mut(&job).and_then(|j| j.sample.take()) {
                        self.send_sample(ctx, p)?;
                        if let Some(cpu) = ctx.world().loops[self.addr.index].plant_cpu.as_mut() {
                            cpu.mark_output(LOOP_TASK, job, now);
                        }
                    }
                }
                _ => {}
            },
            NodeEvent::JobFinished {
                task: LOOP_TASK,
                job,
                ..
            } => {
                self.jobs.remove(&job);
                if let Some(cpu) = ctx.world().loops[self.addr.index].plant_cpu.as_mut() {
                    cpu.forget(LOOP_TASK, job);
                }
            }
            NodeEvent::JobAborted {
                task: LOOP_TASK,
                job,
                ..
            } => {
                if let Some(cpu) = ctx.world().loops[self.addr.index].plant_cpu.as_mut() {
                    cpu.forget(LOOP_TASK, job);
                }
                if let Some(j) = self.jobs.remove(&job)
                    && !j.read
                {
                    self.resample_after(ctx, j.release_local)?;
                }
            }
            NodeEvent::HandlerDone {
                handler: NET_RX, ..
            } => {
                if let Some(id) = self.rx.pop_front() {
                    ctx.world().loops[self.addr.index].advance(now)?;
                    self.apply_reply(ctx, id);
                }
            }
            _ => {}
        }
        Ok(())
    }

    /// Processes everything the CPU reports at now, then schedules the next sampling instant
    /// and re-arms the CPU timer.
    fn run_cpu(&mut self, ctx: &mut Context<'_, Msg, PbascWorld>) -> HandlerResult {
        if !drain_cpu(
            self,
            ctx,
            CpuSlot::Plant(self.addr.index),
            Self::on_cpu_event,
        )? {
            return Ok(());
        }
        if let Some((t, local)) = self.next_sample.take() {
            ctx.schedule_at(t, ctx.me(), Msg::Timer(TIMER_SAMPLE))?;
            self.next_local = Some(local);
        }
        rearm_cpu(ctx, CpuSlot::Plant(self.addr.index))
    }

    /// The paper's instantaneous node.
    fn handle_direct(&mut self, msg: Msg, ctx: &mut Context<'_, Msg, PbascWorld>) -> HandlerResult {
        match msg {
            Msg::Timer(_) => {
                let now = ctx.now();
                let p = self.read_sample(ctx)?;
                let t_i = p.weight;
                self.send_sample(ctx, p)?;
                if now + t_i < self.end {
                    ctx.schedule_in(t_i, ctx.me(), Msg::Timer(TIMER_SAMPLE))?;
                }
            }
            Msg::Net(NetEvent::Delivered { id, .. }) => self.apply_reply(ctx, id),
            Msg::Net(NetEvent::Dropped { id, .. }) => Self::sample_dropped(ctx, id),
            Msg::NetPoll => {}
        }
        Ok(())
    }
}

impl Component<Msg, PbascWorld> for PlantNode {
    fn name(&self) -> &str {
        &self.name
    }
    fn handle(&mut self, msg: Msg, ctx: &mut Context<'_, Msg, PbascWorld>) -> HandlerResult {
        let now = ctx.now();
        let lp = self.addr.index;
        let w = ctx.world();
        // A CPU timer changes the plant only through an action, which advances it first
        // (`on_cpu_event`); not cutting the ODE at every scheduling event keeps it cheap.
        if msg != Msg::Timer(TIMER_CPU) || w.loops[lp].plant_cpu.is_none() {
            w.loops[lp].advance(now)?;
        }
        let known = match msg {
            Msg::Net(NetEvent::Delivered { id, .. }) => w.reply_payloads.contains_key(&id),
            _ => false,
        };
        let Some(cpu) = w.loops[lp].plant_cpu.as_mut() else {
            return self.handle_direct(msg, ctx);
        };
        match msg {
            Msg::Timer(TIMER_SAMPLE) => {
                let local = cpu.kernel.clock().local_at(now);
                self.releasing = Some(self.next_local.take().unwrap_or(local));
                cpu.kernel.release(now, LOOP_TASK)?;
            }
            Msg::Timer(_) => cpu.timer_fired(),
            Msg::Net(NetEvent::Delivered { id, .. }) => {
                if cpu.kernel.handler_count() > NET_RX as usize {
                    if known {
                        self.rx.push_back(id);
                        cpu.kernel.interrupt(now, NET_RX)?;
                    }
                } else {
                    self.apply_reply(ctx, id);
                }
            }
            Msg::Net(NetEvent::Dropped { id, .. }) => Self::sample_dropped(ctx, id),
            Msg::NetPoll => {}
        }
        self.run_cpu(ctx)
    }
}

/// A controller job between its release and its end.
struct ControllerJob {
    sample: SamplePacket,
    reply: Option<ReplyPacket>,
}

/// A controller node: the networked controller H_c (27) with its scattering (20) and A5, for
/// one plant (node 1 of a classic scenario) or several (`[loops] controller = "shared"`), each
/// with its own H_c instance and its own A5 filter.
///
/// Without a CPU a sample is filtered (A5), answered and the reply sent on delivery. With a CPU,
/// a delivered sample first runs the receive handler [`NET_RX`] (if the CPU has one); when it
/// ends, A5 filters the sample and a job of the `controller` task ([`LOOP_TASK`]) is released
/// for it; (20) + (27) are computed, with `r_c` at that instant, when its [`ACTION_COMPUTE`]
/// segment ends, and the reply leaves when its [`ACTION_SEND`] segment ends. A shared controller
/// runs one job per sample, whatever its loop, on its one CPU (first released, first served at
/// equal priority).
pub struct ControllerNode {
    /// Node name (diagnostics).
    name: String,
    /// Index of its CPU in [`PbascWorld::controller_cpus`].
    cpu: usize,
    /// The loops it serves: `(address, H_c, A5 filter)`, indexed through `slot`.
    served: Vec<Served>,
    /// `slot[loop index]`: position in `served`.
    slot: Vec<Option<usize>>,
    /// The bias schedule r_c(t) (the same for every loop).
    pub bias: BiasSchedule,
    /// Delivered samples waiting for the receive handler.
    rx: VecDeque<SamplePacket>,
    /// Accepted samples waiting for their job number.
    releasing: VecDeque<SamplePacket>,
    jobs: BTreeMap<JobId, ControllerJob>,
}

/// One loop served by a controller node.
struct Served {
    addr: LoopAddress,
    ctrl: NetworkedController,
    filter: SeqFilter,
}

impl ControllerNode {
    /// Controller node `cpu` (its index in [`PbascWorld::controller_cpus`], where its CPU is
    /// when it has one), named `name`, serving the loops `(address, H_c)` with `bias`; each
    /// loop gets a fresh A5 filter.
    pub fn new(
        name: impl Into<String>,
        cpu: usize,
        loops: Vec<(LoopAddress, NetworkedController)>,
        bias: BiasSchedule,
    ) -> Self {
        let mut slot = Vec::new();
        let served: Vec<Served> = loops
            .into_iter()
            .enumerate()
            .map(|(i, (addr, ctrl))| {
                if slot.len() <= addr.index {
                    slot.resize(addr.index + 1, None);
                }
                slot[addr.index] = Some(i);
                Served {
                    addr,
                    ctrl,
                    filter: SeqFilter::new(),
                }
            })
            .collect();
        ControllerNode {
            name: name.into(),
            cpu,
            served,
            slot,
            bias,
            rx: VecDeque::new(),
            releasing: VecDeque::new(),
            jobs: BTreeMap::new(),
        }
    }

    fn served(&mut self, lp: usize) -> Option<&mut Served> {
        let i = self.slot.get(lp).copied().flatten()?;
        self.served.get_mut(i)
    }

    /// A5; `true` if the sample is fresh (a sample of a loop this node does not serve is not).
    fn accept(&mut self, ctx: &mut Context<'_, Msg, PbascWorld>, p: &SamplePacket) -> bool {
        let Some(sv) = self.served(p.lp) else {
            return false;
        };
        if sv.filter.accept(p.seq) {
            return true;
        }
        ctx.world().loops[p.lp].counters.samples_dropped_stale += 1;
        false
    }

    /// (20) + (27) at now.
    fn compute(
        &mut self,
        ctx: &mut Context<'_, Msg, PbascWorld>,
        p: &SamplePacket,
    ) -> Option<ReplyPacket> {
        let now = ctx.now();
        let i = self.slot.get(p.lp).copied().flatten()?;
        let ctrl = &self.served[i].ctrl;
        let r_c = self.bias.at(now, ctrl.len());
        let reply = ctrl.reply(&p.u_p, &r_c);
        ctx.world().loops[p.lp]
            .energy
            .controller_exchange(&p.u_p, &reply, p.weight);
        Some(ReplyPacket {
            lp: p.lp,
            seq: p.seq,
            v_c: reply.v_c,
        })
    }

    fn send_reply(
        &mut self,
        ctx: &mut Context<'_, Msg, PbascWorld>,
        r: ReplyPacket,
    ) -> HandlerResult {
        let now = ctx.now();
        let Some(sv) = self.served(r.lp) else {
            return Ok(());
        };
        let (a, n) = (sv.addr, sv.ctrl.len());
        let w = ctx.world();
        let id = w.host.send(
            now,
            SendRequest {
                src: a.controller,
                dst: Destination::Node(a.plant),
                flow: a.replies_flow,
                bytes: reply_bytes(n),
            },
        );
        w.loops[a.index].counters.replies_sent += 1;
        w.reply_payloads.insert(id, r);
        arm(ctx)
    }

    fn reply_dropped(ctx: &mut Context<'_, Msg, PbascWorld>, id: PacketId) {
        let w = ctx.world();
        if let Some(r) = w.reply_payloads.remove(&id) {
            w.loops[r.lp].counters.replies_lost += 1;
        }
    }

    /// A sample reached the controller's software: A5, then a job for it.
    fn receive(
        &mut self,
        ctx: &mut Context<'_, Msg, PbascWorld>,
        p: SamplePacket,
    ) -> HandlerResult {
        if !self.accept(ctx, &p) {
            return Ok(());
        }
        let now = ctx.now();
        if let Some(cpu) = ctx.world().controller_cpus[self.cpu].as_mut() {
            self.releasing.push_back(p);
            cpu.kernel.release(now, LOOP_TASK)?;
        }
        Ok(())
    }

    fn on_cpu_event(
        &mut self,
        ev: NodeEvent,
        ctx: &mut Context<'_, Msg, PbascWorld>,
    ) -> HandlerResult {
        let now = ctx.now();
        match ev {
            NodeEvent::HandlerDone {
                handler: NET_RX, ..
            } => {
                if let Some(p) = self.rx.pop_front() {
                    self.receive(ctx, p)?;
                }
            }
            NodeEvent::JobReleased {
                task: LOOP_TASK,
                job,
                ..
            } => {
                if let Some(sample) = self.releasing.pop_front() {
                    self.jobs.insert(
                        job,
                        ControllerJob {
                            sample,
                            reply: None,
                        },
                    );
                    if let Some(cpu) = ctx.world().controller_cpus[self.cpu].as_mut() {
                        cpu.mark_input(LOOP_TASK, job, now);
                    }
                }
            }
            NodeEvent::ReleaseSkipped {
                task: LOOP_TASK, ..
            } => {
                self.releasing.pop_front();
            }
            NodeEvent::SegmentDone {
                task: LOOP_TASK,
                job,
                action_tag,
                ..
            } => match action_tag {
                ACTION_COMPUTE => {
                    if let Some(mut j) = self.jobs.remove(&job) {
                        j.reply = self.compute(ctx, &j.sample);
                        self.jobs.insert(job, j);
                    }
                }
                ACTION_SEND => {
                    if let Some(r) = self.jobs.get_mut(&job).and_then(|j| j.reply.take()) {
                        self.send_reply(ctx, r)?;
                        if let Some(cpu) = ctx.world().controller_cpus[self.cpu].as_mut() {
                            cpu.mark_output(LOOP_TASK, job, now);
                        }
                    }
                }
                _ => {}
            },
            NodeEvent::JobFinished {
                task: LOOP_TASK,
                job,
                ..
            }
            | NodeEvent::JobAborted {
                task: LOOP_TASK,
                job,
                ..
            } => {
                self.jobs.remove(&job);
                if let Some(cpu) = ctx.world().controller_cpus[self.cpu].as_mut() {
                    cpu.forget(LOOP_TASK, job);
                }
            }
            _ => {}
        }
        Ok(())
    }

    fn run_cpu(&mut self, ctx: &mut Context<'_, Msg, PbascWorld>) -> HandlerResult {
        if !drain_cpu(self, ctx, CpuSlot::Controller(self.cpu), Self::on_cpu_event)? {
            return Ok(());
        }
        rearm_cpu(ctx, CpuSlot::Controller(self.cpu))
    }
}

impl Component<Msg, PbascWorld> for ControllerNode {
    fn name(&self) -> &str {
        &self.name
    }
    fn handle(&mut self, msg: Msg, ctx: &mut Context<'_, Msg, PbascWorld>) -> HandlerResult {
        let now = ctx.now();
        match msg {
            Msg::Net(NetEvent::Delivered { id, .. }) => {
                let w = ctx.world();
                let Some(p) = w.sample_payloads.remove(&id) else {
                    return Ok(());
                };
                w.loops[p.lp].counters.samples_received += 1;
                match w.controller_cpus[self.cpu].as_mut() {
                    None => {
                        if self.accept(ctx, &p)
                            && let Some(r) = self.compute(ctx, &p)
                        {
                            self.send_reply(ctx, r)?;
                        }
                        return Ok(());
                    }
                    Some(cpu) if cpu.kernel.handler_count() > NET_RX as usize => {
                        self.rx.push_back(p);
                        cpu.kernel.interrupt(now, NET_RX)?;
                    }
                    Some(_) => self.receive(ctx, p)?,
                }
            }
            Msg::Net(NetEvent::Dropped { id, .. }) => Self::reply_dropped(ctx, id),
            Msg::Timer(_) => match ctx.world().controller_cpus[self.cpu].as_mut() {
                Some(cpu) => cpu.timer_fired(),
                None => return Ok(()),
            },
            Msg::NetPoll => return Ok(()),
        }
        self.run_cpu(ctx)
    }
}

/// Hands the calling node every event its CPU reports at now, until there are none (handling
/// one may make more due at the same instant). `Ok(false)` if the node has no CPU.
fn drain_cpu<N>(
    node: &mut N,
    ctx: &mut Context<'_, Msg, PbascWorld>,
    cpu: CpuSlot,
    on_event: fn(&mut N, NodeEvent, &mut Context<'_, Msg, PbascWorld>) -> HandlerResult,
) -> Result<bool, Box<dyn std::error::Error + Send + Sync>> {
    let now = ctx.now();
    loop {
        let Some(c) = cpu.of(ctx.world()).as_mut() else {
            return Ok(false);
        };
        let evs = c.take_events(now);
        if evs.is_empty() {
            c.recycle(evs);
            return Ok(true);
        }
        for ev in &evs {
            on_event(node, *ev, ctx)?;
        }
        if let Some(c) = cpu.of(ctx.world()).as_mut() {
            c.recycle(evs);
        }
    }
}

/// Re-arms the CPU timer of the calling node (the CPU is taken out of the world for the call).
fn rearm_cpu(ctx: &mut Context<'_, Msg, PbascWorld>, cpu: CpuSlot) -> HandlerResult {
    let Some(mut c) = cpu.of(ctx.world()).take() else {
        return Ok(());
    };
    let r = c.rearm(ctx, TIMER_CPU);
    *cpu.of(ctx.world()) = Some(c);
    r
}
