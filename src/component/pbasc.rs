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
//! Discrete part: node 0 (`plant`) samples at the instants chosen by the policy (Γ_d (15)-(16)
//! or FSP), forms `u_p[i]` by the VPS (25) and sends it with its sequence number `i` and its
//! weight `T_i`; node 1 (`controller`) drops stale packets (A5), solves (20)+(27) and replies
//! `v_c[i]`; node 0 takes replies through the A5/A6 receiver and sets the held `v_cd`.
//!
//! Packet encodings (their sizes are what the network carries): sample = sequence number
//! (u32) + timestamp (u64 ns) + weight `T_i` (u64 ns) + `n` f64 = `20 + 8n` bytes; reply =
//! sequence number (u32) + timestamp (u64 ns) + `n` f64 = `12 + 8n` bytes.

use std::cell::RefCell;
use std::collections::BTreeMap;

use nalgebra::{DMatrix, DVector};

use super::{HasNet, Msg, NetHost, arm};
use crate::control::controller::{BiasSchedule, NetworkedController};
use crate::control::energy::{EnergyMonitor, IntervalQuadrature};
use crate::control::local::tracking;
use crate::control::packet::{PlantReceiver, SeqFilter};
use crate::control::scattering::Scattering;
use crate::control::trajectory::{JointTrajectories, TrajectorySample};
use crate::control::trigger::SamplingPolicy;
use crate::control::vps;
use crate::dynamics::{Chain, Workspace, cholesky_solve_in_place};
use crate::kernel::{Component, Context, HandlerResult};
use crate::net::{Destination, NetEvent, PacketId, SendRequest};
use crate::ode::{OdeSystem, Segmented};
use crate::output::Trace;
use crate::time::{SimDuration, SimTime};

/// Node ids of the two loop endpoints on every network.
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
        q.copy_from_slice(&x.as_slice()[..n]);
        qd.copy_from_slice(&x.as_slice()[n..2 * n]);
        self.traj.sample_into(t, traj);
        let sqrt_2b = self.scat.sqrt_2b();
        let b = self.scat.b();
        let (mut up_sq, mut vcd_sq, mut port) = (0.0, 0.0, 0.0);
        for j in 0..n {
            let e = q[j] - traj.pos[j];
            let s = (qd[j] - traj.vel[j]) + self.lambda[j] * e; // (34)
            let z = b * s - sqrt_2b * self.v_cd[j]; // (18)
            let up = (b * s + z) / sqrt_2b; // (18)
            rhs[j] = self.r_p[j] - z; // f_p: negative feedback, Fig. 2
            sv[j] = s;
            dx[2 * n + j] = up; // VPS integral (25)
            up_sq += up * up;
            vcd_sq += self.v_cd[j] * self.v_cd[j];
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
        let ok = cholesky_solve_in_place(m, rhs).is_ok();
        for j in 0..n {
            // y_r'' = y_d'' - Lambda e' (32).
            let yr_acc = traj.acc[j] - self.lambda[j] * (qd[j] - traj.vel[j]);
            dx[j] = qd[j];
            dx[n + j] = if ok { yr_acc + rhs[j] } else { f64::NAN };
        }
        dx[3 * n] = up_sq;
        dx[3 * n + 1] = vcd_sq;
        dx[3 * n + 2] = port;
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
    /// `{mean, rms, max}` as JSON (radians for revolute joints).
    pub fn json(&self) -> serde_json::Value {
        let n = self.count.max(1) as f64;
        serde_json::json!({
            "mean": self.sum_abs / n,
            "rms": (self.sum_sq / n).sqrt(),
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
    seq: u64,
    u_p: DVector<f64>,
    weight: SimDuration,
}

struct ReplyPacket {
    seq: u64,
    v_c: DVector<f64>,
}

/// The shared state of a PBASC run.
pub struct PbascWorld {
    /// The continuous part.
    pub plant: Segmented<ArmLoop>,
    /// References for the outputs.
    pub reference: Reference,
    /// `trace.csv`.
    pub trace: Trace,
    /// The network.
    pub host: NetHost,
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

impl PbascWorld {
    /// A world; `plant` starts at t = 0.
    pub fn new(
        plant: Segmented<ArmLoop>,
        reference: Reference,
        host: NetHost,
        receiver: PlantReceiver,
        energy: EnergyMonitor,
    ) -> Self {
        let n = plant.system().dof();
        PbascWorld {
            plant,
            reference,
            trace: Trace::new(trace_columns(n)),
            host,
            receiver,
            energy,
            samples: Vec::new(),
            counters: LoopCounters::default(),
            err_yda: vec![ErrStats::default(); n],
            err_yd: vec![ErrStats::default(); n],
            current_interval: SimDuration::ZERO,
            last_sample: SimTime::ZERO,
            sample_payloads: BTreeMap::new(),
            reply_payloads: BTreeMap::new(),
        }
    }

    /// Advances the plant to `t`, logging the trace and the error statistics on the way.
    pub fn advance(&mut self, t: SimTime) -> Result<(), crate::ode::OdeError> {
        let n = self.plant.system().dof();
        let interval = self.current_interval.as_secs_f64();
        let t_i = self.last_sample.as_secs_f64();
        let PbascWorld {
            plant,
            reference,
            trace,
            err_yda,
            err_yd,
            ..
        } = self;
        let mut row = vec![0.0; 5 * n + 2];
        let mut r_c = DVector::zeros(n);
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
                err_yda[j].push(y - yda);
                err_yd[j].push(e);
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

    /// Closes the run at `end`: final advance and energy tail.
    pub fn finish(&mut self, end: SimTime) -> Result<(), crate::ode::OdeError> {
        self.advance(end)?;
        let q = self.quadratures();
        self.energy.finish(end, q);
        Ok(())
    }
}

/// Node 0: sensor (sampler + VPS) and actuator (VPH) of the remote system.
pub struct PlantNode {
    /// The sampling policy (Γ_d or FSP).
    pub policy: Box<dyn SamplingPolicy>,
    /// Index of the next sample.
    pub i: u64,
    /// `T_{i-1}`.
    pub t_prev: SimDuration,
    /// End of the run: sampling instants are in `[0, end)`.
    pub end: SimTime,
}

impl PlantNode {
    fn sample(&mut self, ctx: &mut Context<'_, Msg, PbascWorld>) -> HandlerResult {
        let now = ctx.now();
        let i = self.i;
        let w = ctx.world();
        let n = w.plant.system().dof();
        let x = w.plant.state().clone();
        let q = DVector::from_column_slice(&x.as_slice()[..n]);
        let qd = DVector::from_column_slice(&x.as_slice()[n..2 * n]);
        let traj = w.reference.traj.sample(now.as_secs_f64());
        let (e, s) = tracking(&q, &qd, &traj, &w.reference.lambda);
        // A6 / VPH (26): close the period [t_{i-1}, t_i) and decide what is held from t_i.
        if i >= 1 {
            let held = w.receiver.at_sample(now).clone();
            w.plant.system_mut().v_cd.copy_from(&held);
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
        let id = w.host.send(
            now,
            SendRequest {
                src: PLANT_NODE,
                dst: Destination::Node(CONTROLLER_NODE),
                flow: FLOW_SAMPLES,
                bytes: sample_bytes(n),
            },
        );
        w.sample_payloads.insert(
            id,
            SamplePacket {
                seq: i,
                u_p,
                weight: t_i,
            },
        );
        w.counters.samples_sent += 1;
        arm(ctx)?;
        self.t_prev = t_i;
        self.i += 1;
        if now + t_i < self.end {
            ctx.schedule_in(t_i, ctx.me(), Msg::Timer(0))?;
        }
        Ok(())
    }
}

impl Component<Msg, PbascWorld> for PlantNode {
    fn name(&self) -> &str {
        "plant"
    }
    fn handle(&mut self, msg: Msg, ctx: &mut Context<'_, Msg, PbascWorld>) -> HandlerResult {
        let now = ctx.now();
        ctx.world().advance(now)?;
        match msg {
            Msg::Timer(_) => self.sample(ctx)?,
            Msg::Net(NetEvent::Delivered { id, .. }) => {
                let w = ctx.world();
                let Some(p) = w.reply_payloads.remove(&id) else {
                    return Ok(());
                };
                w.counters.replies_received += 1;
                let outcome = w.receiver.on_reply(p.seq, &p.v_c, now);
                if outcome.applies_now() {
                    let held = w.receiver.held().clone();
                    w.plant.system_mut().v_cd.copy_from(&held);
                    w.energy.hold_changed(now, &held);
                }
            }
            Msg::Net(NetEvent::Dropped { id, .. }) => {
                let w = ctx.world();
                if w.sample_payloads.remove(&id).is_some() {
                    w.counters.samples_lost += 1;
                }
            }
            Msg::NetPoll => {}
        }
        Ok(())
    }
}

/// Node 1: the networked controller H_c (27) with its scattering (20) and A5.
pub struct ControllerNode {
    /// H_c.
    pub ctrl: NetworkedController,
    /// The bias schedule r_c(t).
    pub bias: BiasSchedule,
    /// A5 at the controller.
    pub filter: SeqFilter,
}

impl Component<Msg, PbascWorld> for ControllerNode {
    fn name(&self) -> &str {
        "controller"
    }
    fn handle(&mut self, msg: Msg, ctx: &mut Context<'_, Msg, PbascWorld>) -> HandlerResult {
        let now = ctx.now();
        match msg {
            Msg::Net(NetEvent::Delivered { id, .. }) => {
                let w = ctx.world();
                let Some(p) = w.sample_payloads.remove(&id) else {
                    return Ok(());
                };
                w.counters.samples_received += 1;
                if !self.filter.accept(p.seq) {
                    w.counters.samples_dropped_stale += 1;
                    return Ok(());
                }
                let n = self.ctrl.len();
                let r_c = self.bias.at(now, n);
                let reply = self.ctrl.reply(&p.u_p, &r_c);
                w.energy.controller_exchange(&p.u_p, &reply, p.weight);
                let id = w.host.send(
                    now,
                    SendRequest {
                        src: CONTROLLER_NODE,
                        dst: Destination::Node(PLANT_NODE),
                        flow: FLOW_REPLIES,
                        bytes: reply_bytes(n),
                    },
                );
                w.reply_payloads.insert(
                    id,
                    ReplyPacket {
                        seq: p.seq,
                        v_c: reply.v_c,
                    },
                );
                w.counters.replies_sent += 1;
                arm(ctx)
            }
            Msg::Net(NetEvent::Dropped { id, .. }) => {
                let w = ctx.world();
                if w.reply_payloads.remove(&id).is_some() {
                    w.counters.replies_lost += 1;
                }
                Ok(())
            }
            _ => Ok(()),
        }
    }
}
