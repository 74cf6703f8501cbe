//! The PBASC loops of a control world: each loop's state, statistics and counters, and the
//! packets in flight.

use super::*;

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
    pub(super) fn push(&mut self, e: f64) {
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

/// The state of one control loop (one remote system and what its two ends know of it): the
/// parts the endpoint [`Node`](super::super::Node)s drive ([`parts`](super::parts)).
pub struct LoopState {
    /// Its nodes, flows and packet sizes ([`sample_bytes`], [`reply_bytes`]).
    pub addr: LoopAddr,
    /// The sampling rule: Γ_d (15)-(16) or FSP, deciding `T_i` at each read.
    pub policy: Box<dyn SamplingPolicy>,
    /// Index `i` of the next sample (its sequence number).
    pub next_seq: u64,
    /// `T_{i-1}`, the interval in force.
    pub t_prev: SimDuration,
    /// The plant node's local-clock instant the next check was planned for (with a CPU).
    pub next_local: Option<i128>,
    /// H_c (20) + (27) at the controller.
    pub ctrl: NetworkedController,
    /// A5 at the controller.
    pub filter: SeqFilter,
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
    /// Integrals over the log grid by the trapezoid rule, e = y − y_d: ∫ e eᵀ dt (n x n,
    /// row-major; its diagonal is each joint's ISE).
    pub grid_eet: Vec<f64>,
    /// ∫ |e_j| dt per joint (IAE), the same rule.
    pub grid_iae: Vec<f64>,
    /// The last log point: its time (s) and e.
    pub(super) grid_last: Option<(f64, Vec<f64>)>,
    /// The error statistics and the grid integrals count log points at or after it (s;
    /// `[analysis] warmup`, default 0).
    pub warmup_s: f64,
}

/// The PBASC loops of a control world ([`super::super::ControlWorld::pbasc`]), by PBASC
/// loop index (0-based; the world's loop index minus its grid loops). Their packets are the
/// world's payloads, their node CPUs the world's, by node id.
#[derive(Default)]
pub struct PbascLoops {
    /// The loops, by PBASC loop index (0-based).
    pub loops: Vec<LoopState>,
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
    /// A loop at `addr`; `plant` starts at t = 0.
    pub fn new(
        addr: LoopAddr,
        plant: Segmented<ArmLoop>,
        reference: Reference,
        parts: (Box<dyn SamplingPolicy>, NetworkedController),
        receiver: PlantReceiver,
        energy: EnergyMonitor,
    ) -> Self {
        let n = plant.system().dof();
        let (policy, ctrl) = parts;
        LoopState {
            addr,
            policy,
            next_seq: 0,
            t_prev: SimDuration::ZERO,
            next_local: None,
            ctrl,
            filter: SeqFilter::new(),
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

    pub(super) fn quadratures(&self) -> IntervalQuadrature {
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

impl PbascLoops {
    /// The PBASC part of a world with `loops`.
    pub fn new(loops: Vec<LoopState>) -> Self {
        PbascLoops { loops }
    }

    /// Closes every loop at `end`.
    pub fn finish(&mut self, end: SimTime) -> Result<(), crate::ode::OdeError> {
        self.loops.iter_mut().try_for_each(|l| l.finish(end))
    }
}
