//! The loop engine of `kind = "control"`: K loops, each composed of parts (an LTI plant, a
//! sampling rule, a control law, a hold), on one network (`docs/control-loops.md`).
//!
//! Timing without node CPUs: a sample taken at t_k is sent at t_k; the controller computes
//! when it arrives and sends the control at once; the plant applies the control when it
//! arrives and holds it (zero-order hold) until the next one. A node with a CPU
//! ([`CpuNode`]) runs these as jobs of its loop tasks instead: a sampler check releases the
//! sampler task (read at the end of its first segment, send at the end of its second), an
//! arriving sample releases the controller task (compute, then send), and the node kernel's
//! scheduler decides when each segment ends. Every network node that is a loop
//! endpoint is one [`Node`] component, so one controller node may serve several loops.
//!
//! The plants live in the world and are advanced lazily to `now` by whoever reads or changes
//! them ([`LoopRt::advance_to`]); an advance splits at every switch of a piecewise-constant
//! reference, so the cost integrals are exact for those references. A [`Logger`] component
//! fires on the `log_period` grid, advances every loop and writes one `trace.csv` row: the
//! trace and the integrals are split at the same instants whether or not the files are written,
//! so a sweep's summary equals a single run's.
//!
//! Flows: loop i (0-based) sends its samples on flow 2i and its controls on flow 2i + 1.
//!
//! A loop's law is built in ([`Law::Builtin`]) or supplied by the caller of the run
//! ([`Law::External`], e.g. a Python function). An external law may fail, and so may the
//! check that its control is finite: the handler then returns [`ControllerFailed`], which
//! stops the kernel like any handler error (the run's `RunError::Controller`).

use std::collections::{BTreeMap, VecDeque};

use nalgebra::{DMatrix, DVector};
use rand_distr::{Distribution, StandardNormal};

use super::cpu::NodeCpu;
use super::pbasc::{ACTION_COMPUTE, ACTION_READ, ACTION_SEND};
use super::{HasNet, Msg, NetHost, arm};
use crate::control::law::{ControlLaw, ExternalLaw, ExternalLawError};
use crate::control::sampling_rule::Trigger;
use crate::control::trajectory::Trajectory;
use crate::kernel::{Component, ComponentId, Context, HandlerResult};
use crate::lti::LtiPlant;
use crate::net::{Destination, FlowId, NetEvent, NodeId, SendRequest};
use crate::node::{JobId, NodeEvent, TaskId};
use crate::output::Trace;
use crate::rng::Stream;
use crate::time::{SimDuration, SimTime};

/// What the plant does at a check while the control of its last sample has not arrived.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OnMissing {
    /// Keep applying the last control (a plain zero-order hold).
    Hold,
    /// Apply u = 0 from that check on, until a control arrives.
    Zero,
}

/// Per-loop counters (the `loops` entries of `summary.json`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LoopCounters {
    /// Sampler checks (every `period`).
    pub checks: u64,
    /// Samples the sampler sent.
    pub samples_sent: u64,
    /// Samples that reached the controller.
    pub samples_received: u64,
    /// Samples the network dropped.
    pub samples_lost: u64,
    /// Controls the controller sent.
    pub controls_sent: u64,
    /// Controls that reached the plant.
    pub controls_received: u64,
    /// Controls applied by the hold (received and newer than the one applied).
    pub controls_applied: u64,
    /// Controls that arrived after a newer one had been applied (ignored).
    pub controls_stale: u64,
    /// Controls the network dropped.
    pub controls_lost: u64,
    /// Checks at which `on_missing = "zero"` set u to zero.
    pub zeroed: u64,
}

/// One sample's timeline (a `samples.csv` row).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampleRecord {
    /// Sequence number (1, 2, ... per loop).
    pub seq: u64,
    /// Sampling instant.
    pub sampled: SimTime,
    /// Arrival at the controller.
    pub received: Option<SimTime>,
    /// Application of its control at the plant.
    pub applied: Option<SimTime>,
}

/// The network addresses of a loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LoopAddr {
    /// Plant node id.
    pub plant: NodeId,
    /// Controller node id.
    pub controller: NodeId,
    /// Flow of the samples.
    pub samples: FlowId,
    /// Flow of the controls.
    pub controls: FlowId,
    /// Payload bytes of a sample and of a control.
    pub sample_bytes: u32,
    /// Payload bytes of a control.
    pub control_bytes: u32,
}

/// The control law of a loop.
pub enum Law {
    /// One of kairos' laws (state feedback, PID, discrete state space).
    Builtin(Box<dyn ControlLaw>),
    /// A law the caller of the run supplied (`controller = { kind = "python" }`).
    External(Box<dyn ExternalLaw>),
}

impl std::fmt::Debug for Law {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Law::Builtin(l) => l.fmt(f),
            Law::External(_) => f.write_str("External"),
        }
    }
}

/// The external law of a loop failed at `time`, or left a non-finite entry in u: the handler
/// error that stops the run.
#[derive(Debug, thiserror::Error)]
#[error("loop '{loop_name}': its controller failed at t = {time}: {source}")]
pub struct ControllerFailed {
    /// The loop's name.
    pub loop_name: String,
    /// The simulated time of the computation.
    pub time: SimTime,
    /// What the law returned (or the engine's finiteness check).
    pub source: ExternalLawError,
}

/// The engine's check of an external law's control: every entry finite.
#[derive(Debug, thiserror::Error)]
#[error("the control it returned is not finite: u{index} = {value} (1-based)")]
pub struct NotFiniteControl {
    /// 1-based entry of u.
    pub index: usize,
    /// Its value.
    pub value: f64,
}

/// One loop at run time.
#[derive(Debug)]
pub struct LoopRt {
    /// Its name.
    pub name: String,
    /// The addresses.
    pub addr: LoopAddr,
    /// The plant and its integrals.
    pub plant: LtiPlant,
    /// The plant's time.
    pub t: SimTime,
    /// The control held at the plant.
    pub u: Vec<f64>,
    /// The disturbance input held (empty without `g`).
    pub w: Vec<f64>,
    /// References, one per output.
    pub refs: Vec<Trajectory>,
    /// The next instant at which a reference switches (`SimTime::MAX`: none).
    next_switch: SimTime,
    /// Integrals of the plant's forms: the loop cost, then the squared error of each output.
    pub integrals: Vec<f64>,
    /// ∫ |r_j − y_j| dt per output (composite Simpson over the segments).
    pub iae: Vec<f64>,
    /// The sampling rule.
    pub trigger: Trigger,
    /// Check period.
    pub period: SimDuration,
    /// Index of the next check.
    pub k: u64,
    /// The control law.
    pub law: Law,
    /// Whether the law is told the actual interval between the samples it computes from
    /// (aperiodic samplers) or the period.
    pub actual_interval: bool,
    /// Sampling instant of the last sample the controller computed from.
    last_computed: Option<SimTime>,
    /// What the hold does when a control is missing.
    pub on_missing: OnMissing,
    /// Sequence number of the last sample sent.
    seq_sent: u64,
    /// Sequence number of the control applied.
    seq_applied: u64,
    /// Counters.
    pub counters: LoopCounters,
    /// Every sample sent (recorded when the files are written or for the summary's delays).
    pub samples: Vec<SampleRecord>,
    /// Scratch for [`LoopRt::segment`] (no allocation per interval).
    scratch: Scratch,
    /// The process disturbance (None: w = 0).
    disturbance: Option<Disturbance>,
    /// The next instant w changes (`SimTime::MAX`: never).
    next_disturbance: SimTime,
    /// Measurement noise added at every read.
    noise: Option<MeasurementNoise>,
    /// An FMU plant in place of `plant` (which then only gives the loop's dimensions).
    fmu: Option<Box<crate::fmu::FmuPlant>>,
}

/// A piecewise-constant Gaussian disturbance: w = S ξ_k over [k T, (k + 1) T), S Sᵀ the
/// covariance, ξ_k p standard normals drawn in order from the loop's stream.
#[derive(Debug)]
pub struct Disturbance {
    /// T.
    pub period: SimDuration,
    /// S (p x p).
    pub sqrt_cov: DMatrix<f64>,
    /// `loop.<name>.disturbance`.
    pub stream: Stream,
    /// Index of the current interval.
    k: u64,
}

impl Disturbance {
    /// A disturbance of period `period` and covariance square root `sqrt_cov`.
    pub fn new(period: SimDuration, sqrt_cov: DMatrix<f64>, stream: Stream) -> Disturbance {
        Disturbance {
            period,
            sqrt_cov,
            stream,
            k: 0,
        }
    }
}

/// y_j + std_j ξ_j at every read, ξ standard normals drawn in output order.
#[derive(Debug)]
pub struct MeasurementNoise {
    /// Standard deviation per output.
    pub std: Vec<f64>,
    /// `loop.<name>.measurement`.
    pub stream: Stream,
}

/// Buffers reused by every interval of a loop.
#[derive(Debug)]
struct Scratch {
    /// u as a vector (m).
    u: DVector<f64>,
    /// y and D u (q each).
    y: DVector<f64>,
    du: DVector<f64>,
    /// The state at the interval's midpoint (n).
    xm: DVector<f64>,
    /// r at the interval's start.
    r: Vec<f64>,
    /// |r − y| at the start, midpoint and end.
    e0: Vec<f64>,
    em: Vec<f64>,
    e1: Vec<f64>,
}

/// |r_j − y_j| into `e`, y = C x + D u.
fn abs_errors(sys: &crate::lti::Lti, x: Option<&DVector<f64>>, sc: &mut Scratch, which: u8) {
    // `None`: the midpoint state in the scratch itself.
    let x = x.unwrap_or(&sc.xm);
    sys.output_into(x, &sc.u, &mut sc.y, &mut sc.du);
    let e = match which {
        0 => &mut sc.e0,
        1 => &mut sc.em,
        _ => &mut sc.e1,
    };
    for ((e, r), y) in e.iter_mut().zip(&sc.r).zip(sc.y.as_slice()) {
        *e = (r - y).abs();
    }
}

impl LoopRt {
    /// A loop at t = 0 with u = 0.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        name: String,
        addr: LoopAddr,
        plant: LtiPlant,
        refs: Vec<Trajectory>,
        trigger: Trigger,
        period: SimDuration,
        law: Law,
        actual_interval: bool,
        on_missing: OnMissing,
        forms: usize,
    ) -> LoopRt {
        let sys = plant.system();
        let (m, p, q, n) = (
            sys.inputs(),
            sys.disturbances(),
            sys.outputs(),
            sys.states(),
        );
        let mut lp = LoopRt {
            name,
            addr,
            plant,
            t: SimTime::ZERO,
            u: vec![0.0; m],
            w: vec![0.0; p],
            refs,
            next_switch: SimTime::MAX,
            integrals: vec![0.0; forms],
            iae: vec![0.0; q],
            trigger,
            period,
            k: 0,
            law,
            actual_interval,
            last_computed: None,
            on_missing,
            seq_sent: 0,
            seq_applied: 0,
            counters: LoopCounters::default(),
            samples: Vec::new(),
            disturbance: None,
            next_disturbance: SimTime::MAX,
            noise: None,
            fmu: None,
            scratch: Scratch {
                u: DVector::zeros(m),
                y: DVector::zeros(q),
                du: DVector::zeros(q),
                xm: DVector::zeros(n),
                r: Vec::new(),
                e0: vec![0.0; q],
                em: vec![0.0; q],
                e1: vec![0.0; q],
            },
        };
        lp.next_switch = lp.switch_after(SimTime::ZERO);
        lp
    }

    /// Adds a process disturbance: w_0 is drawn now (t = 0).
    pub fn with_disturbance(mut self, d: Disturbance) -> LoopRt {
        self.disturbance = Some(d);
        self.draw_disturbance();
        self
    }

    /// Makes an FMU the plant.
    pub fn with_fmu(mut self, p: crate::fmu::FmuPlant) -> LoopRt {
        self.fmu = Some(Box::new(p));
        self
    }

    /// The FMU plant, if the plant is one.
    pub fn fmu(&self) -> Option<&crate::fmu::FmuPlant> {
        self.fmu.as_deref()
    }

    /// The FMU plant's failure, if any, with the loop's name.
    pub fn fmu_failure(&self) -> Option<(String, crate::fmu::FmuFailure)> {
        let f = self.fmu.as_ref()?.failure()?;
        Some((self.name.clone(), f))
    }

    /// An FMU plant's advance to `t` (seconds from the SimTime), split at reference switches.
    fn advance_fmu(&mut self, t: SimTime) {
        while self.t < t {
            let end = t.min(self.next_switch);
            let r = self.r_at(self.t);
            let Some(f) = self.fmu.as_mut() else { return };
            f.advance(
                end.as_secs_f64(),
                &self.u,
                &r,
                &mut self.integrals,
                &mut self.iae,
            );
            self.t = end;
            if self.t == self.next_switch {
                self.next_switch = self.switch_after(self.t);
            }
        }
    }

    /// Adds measurement noise.
    pub fn with_noise(mut self, n: MeasurementNoise) -> LoopRt {
        self.noise = Some(n);
        self
    }

    /// w = S ξ for the interval starting now; arms the next change.
    fn draw_disturbance(&mut self) {
        let Some(d) = self.disturbance.as_mut() else {
            return;
        };
        let p = d.sqrt_cov.nrows();
        let xi = DVector::from_iterator(p, (0..p).map(|_| StandardNormal.sample(&mut d.stream)));
        let w = &d.sqrt_cov * xi;
        self.w.copy_from_slice(w.as_slice());
        d.k += 1;
        self.next_disturbance = d
            .period
            .checked_mul(d.k)
            .map_or(SimTime::MAX, |x| SimTime::ZERO + x);
    }

    fn switch_after(&self, t: SimTime) -> SimTime {
        self.refs
            .iter()
            .filter_map(|r| r.next_switch_after_ns(t.as_nanos()))
            .min()
            .map_or(SimTime::MAX, SimTime::from_nanos)
    }

    /// The references at `t`.
    pub fn r_at(&self, t: SimTime) -> Vec<f64> {
        self.refs
            .iter()
            .map(|r| r.value_at_ns(t.as_nanos()))
            .collect()
    }

    /// y = C x + D u now.
    pub fn y(&self) -> DVector<f64> {
        if let Some(f) = &self.fmu {
            return DVector::from_vec(f.outputs(&self.u));
        }
        self.plant
            .system()
            .output(self.plant.state(), &DVector::from_column_slice(&self.u))
    }

    /// y = C x + D u now, appended to `out`.
    fn y_into(&mut self, out: &mut Vec<f64>) {
        if let Some(f) = &self.fmu {
            out.extend(f.outputs(&self.u));
            return;
        }
        let sc = &mut self.scratch;
        for (v, u) in sc.u.as_mut_slice().iter_mut().zip(&self.u) {
            *v = *u;
        }
        self.plant
            .system()
            .output_into(self.plant.state(), &sc.u, &mut sc.y, &mut sc.du);
        out.extend_from_slice(sc.y.as_slice());
    }

    /// Advances the plant to `t` with the held u, w, splitting at reference switches.
    pub fn advance_to(&mut self, t: SimTime) {
        if self.fmu.is_some() {
            return self.advance_fmu(t);
        }
        while self.t < t {
            let end = t.min(self.next_switch).min(self.next_disturbance);
            self.segment(end);
            if self.t == self.next_switch {
                self.next_switch = self.switch_after(self.t);
            }
            if self.t == self.next_disturbance {
                self.draw_disturbance();
            }
        }
    }

    fn segment(&mut self, end: SimTime) {
        let h = end - self.t;
        let sc = &mut self.scratch;
        let t_ns = self.t.as_nanos();
        sc.r.clear();
        sc.r.extend(self.refs.iter().map(|r| r.value_at_ns(t_ns)));
        for (v, u) in sc.u.as_mut_slice().iter_mut().zip(&self.u) {
            *v = *u;
        }
        // IAE by Simpson's rule on the segment (the trapezoid when h is an odd number of ns).
        abs_errors(self.plant.system(), Some(self.plant.state()), sc, 0);
        let mid = h.as_nanos() % 2 == 0;
        if mid {
            let half = SimDuration::from_nanos(h.as_nanos() / 2);
            self.plant.peek_into(half, &self.u, &self.w, &mut sc.xm);
            abs_errors(self.plant.system(), None, sc, 1);
        }
        self.plant
            .advance(h, &self.u, &self.w, &sc.r, &mut self.integrals);
        abs_errors(self.plant.system(), Some(self.plant.state()), sc, 2);
        let hs = h.as_secs_f64();
        for j in 0..self.iae.len() {
            self.iae[j] += if mid {
                hs / 6.0 * (sc.e0[j] + 4.0 * sc.em[j] + sc.e1[j])
            } else {
                hs / 2.0 * (sc.e0[j] + sc.e1[j])
            };
        }
        self.t = end;
    }

    /// The values of a trace row: x, y, r, u.
    fn trace_row(&self, row: &mut Vec<f64>) {
        match &self.fmu {
            Some(f) => row.extend(f.state()),
            None => row.extend(self.plant.state().iter()),
        }
        row.extend(self.y().iter());
        row.extend(self.r_at(self.t));
        row.extend(self.u.iter());
    }

    /// Trace columns of a loop named `name` with n states, q outputs, m inputs (1-based).
    pub fn trace_columns(name: &str, n: usize, q: usize, m: usize) -> Vec<String> {
        let mut c = Vec::with_capacity(n + 2 * q + m);
        c.extend((1..=n).map(|i| format!("{name}.x{i}")));
        c.extend((1..=q).map(|j| format!("{name}.y{j}")));
        c.extend((1..=q).map(|j| format!("{name}.r{j}")));
        c.extend((1..=m).map(|k| format!("{name}.u{k}")));
        c
    }
}

/// A packet's content.
#[derive(Clone, Debug, PartialEq)]
pub enum Payload {
    /// A measurement of loop `lp`.
    Sample {
        /// Loop index.
        lp: usize,
        /// Its sequence number.
        seq: u64,
        /// Sampling instant.
        at: SimTime,
        /// y.
        y: Vec<f64>,
    },
    /// A control of loop `lp`, computed from sample `seq`.
    Control {
        /// Loop index.
        lp: usize,
        /// The sample it answers.
        seq: u64,
        /// u.
        u: Vec<f64>,
    },
}

/// The shared state of a `kind = "control"` run.
pub struct ControlWorld {
    /// The network.
    pub host: NetHost,
    /// The loops, in scenario order.
    pub loops: Vec<LoopRt>,
    /// Packets in flight.
    pub payloads: super::IdMap<Payload>,
    /// `trace.csv`.
    pub trace: Trace,
    /// The CPU of each node that has one, by node id.
    pub cpus: Vec<Option<CpuNode>>,
    /// Scratch row.
    row: Vec<f64>,
    /// Vectors of payloads that arrived, reused for the next ones (no allocation per packet).
    spare: Vec<Vec<f64>>,
    /// Per loop, the integrals and the IAE at the warm-up instant (`[analysis] warmup`);
    /// `None` before it or without one.
    pub at_warmup: Option<Vec<(Vec<f64>, Vec<f64>)>>,
}

impl ControlWorld {
    /// A world around `host` with `loops`.
    pub fn new(
        host: NetHost,
        loops: Vec<LoopRt>,
        trace: Trace,
        cpus: Vec<Option<CpuNode>>,
    ) -> ControlWorld {
        ControlWorld {
            host,
            loops,
            payloads: Default::default(),
            trace,
            cpus,
            row: Vec::new(),
            spare: Vec::new(),
            at_warmup: None,
        }
    }
    /// An empty vector, reused if one is spare.
    fn vec(&mut self) -> Vec<f64> {
        let mut v = self.spare.pop().unwrap_or_default();
        v.clear();
        v
    }

    /// Gives `v` back for reuse.
    fn give(&mut self, v: Vec<f64>) {
        if self.spare.len() < 64 {
            self.spare.push(v);
        }
    }

    /// Advances every loop to `t`.
    pub fn advance_all(&mut self, t: SimTime) {
        for lp in &mut self.loops {
            lp.advance_to(t);
        }
    }
}

impl HasNet for ControlWorld {
    fn net_host(&mut self) -> &mut NetHost {
        &mut self.host
    }
}

/// Writes a trace row of every loop on the `log_period` grid.
pub struct Logger {
    /// The grid step.
    pub period: SimDuration,
    /// The last instant of the run (the last row is at the last grid point at or before it).
    pub end: SimTime,
    /// Index of the next row.
    pub k: u64,
}

/// Timer tag of the logger's warm-up instant (its log ticks are `Timer(0)`).
pub const WARMUP_TAG: u32 = 1;

impl Component<Msg, ControlWorld> for Logger {
    fn name(&self) -> &str {
        "trace"
    }
    fn handle(&mut self, msg: Msg, ctx: &mut Context<'_, Msg, ControlWorld>) -> HandlerResult {
        let now = ctx.now();
        let w = ctx.world();
        w.advance_all(now);
        if msg == Msg::Timer(WARMUP_TAG) {
            // The integrals so far, subtracted at the end: the costs count from now on.
            w.at_warmup = Some(
                w.loops
                    .iter()
                    .map(|lp| (lp.integrals.clone(), lp.iae.clone()))
                    .collect(),
            );
            return Ok(());
        }
        if w.trace.is_recording() {
            let mut row = std::mem::take(&mut w.row);
            row.clear();
            for lp in &w.loops {
                lp.trace_row(&mut row);
            }
            w.trace.push(now, &row);
            w.row = row;
        } else {
            w.trace.skip_row();
        }
        self.k += 1;
        if let Some(next) = self
            .period
            .checked_mul(self.k)
            .map(|d| SimTime::ZERO + d)
            .filter(|t| *t <= self.end)
        {
            ctx.schedule_at(next, ctx.me(), Msg::Timer(0))?;
        }
        Ok(())
    }
}

/// A network node that is a loop endpoint: the sampler and hold of the loops whose plant it
/// carries, the control law of the loops whose controller it carries.
pub struct Node {
    /// Its name.
    pub name: String,
    /// Its node id.
    pub id: NodeId,
    /// The end of the run: sampler checks happen at instants before it.
    pub end: SimTime,
}

/// Timer tags: the sampler check of loop `i` is `Timer(i)`.
pub fn check_tag(lp: usize) -> u32 {
    lp as u32
}

/// Timer tag of a node CPU's next instant.
pub const CPU_TAG: u32 = u32::MAX;

/// The role of a node CPU's loop task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TaskRole {
    /// The sampler of loop `i`: segment 1 ends with the read (and the sampling rule's
    /// decision), segment 2 with the send.
    Sampler(usize),
    /// The controller of loop `i`: segment 1 ends with the computation, segment 2 with the
    /// send.
    Controller(usize),
}

/// What a job of a loop task carries between its segments.
#[derive(Debug, Clone, PartialEq)]
enum Work {
    /// A sampler check, not read yet.
    Check,
    /// A sampler check read at `at`: `Some(y)` if the rule sends it.
    Read(SimTime, Option<Vec<f64>>),
    /// A sample for the controller, not computed yet.
    Sample { seq: u64, at: SimTime, y: Vec<f64> },
    /// A control computed, not sent yet.
    Control { seq: u64, u: Vec<f64> },
}

/// A node CPU of a control run: the node kernel and what its loop tasks' jobs carry.
pub struct CpuNode {
    /// The node kernel with its schedule trace.
    pub cpu: NodeCpu,
    /// Role of each task (loop tasks first; background tasks have none).
    roles: Vec<TaskRole>,
    /// Per loop task: work released and not yet matched to a job, in release order.
    queued: Vec<VecDeque<Work>>,
    /// Work of each live job.
    jobs: BTreeMap<(TaskId, JobId), Work>,
}

impl CpuNode {
    /// A CPU whose first `roles.len()` tasks are the loop tasks of `roles`.
    pub fn new(cpu: NodeCpu, roles: Vec<TaskRole>) -> CpuNode {
        CpuNode {
            cpu,
            queued: vec![VecDeque::new(); roles.len()],
            roles,
            jobs: BTreeMap::new(),
        }
    }

    fn task_of(&self, role: TaskRole) -> Option<TaskId> {
        self.roles
            .iter()
            .position(|r| *r == role)
            .map(|t| t as TaskId)
    }
}

/// At a sampler check of loop `i`: the plant is advanced to `now`, the check counted, and
/// `on_missing = "zero"` applied.
fn begin_check(w: &mut ControlWorld, i: usize, now: SimTime) {
    let lp = &mut w.loops[i];
    lp.advance_to(now);
    lp.counters.checks += 1;
    if lp.on_missing == OnMissing::Zero && lp.seq_applied < lp.seq_sent {
        lp.u.iter_mut().for_each(|u| *u = 0.0);
        lp.counters.zeroed += 1;
    }
}

/// Reads y of loop `i` at `now`; `Some(y)` if its sampling rule sends it.
fn read(w: &mut ControlWorld, i: usize, now: SimTime) -> Option<Vec<f64>> {
    let mut y = w.vec();
    let lp = &mut w.loops[i];
    lp.advance_to(now);
    lp.y_into(&mut y);
    if let Some(n) = lp.noise.as_mut() {
        for (yj, s) in y.iter_mut().zip(&n.std) {
            let xi: f64 = StandardNormal.sample(&mut n.stream);
            *yj += s * xi;
        }
    }
    if lp.trigger.check(&y) {
        Some(y)
    } else {
        w.give(y);
        None
    }
}

/// Sends the sample `y` of loop `i`, read at `at`, now.
fn send_sample(w: &mut ControlWorld, i: usize, at: SimTime, y: Vec<f64>, now: SimTime) {
    let lp = &mut w.loops[i];
    lp.seq_sent += 1;
    lp.counters.samples_sent += 1;
    let seq = lp.seq_sent;
    lp.samples.push(SampleRecord {
        seq,
        sampled: at,
        received: None,
        applied: None,
    });
    let a = lp.addr;
    let id = w.host.send(
        now,
        SendRequest {
            src: a.plant,
            dst: Destination::Node(a.controller),
            flow: a.samples,
            bytes: a.sample_bytes,
        },
    );
    w.payloads.insert(id, Payload::Sample { lp: i, seq, at, y });
}

/// The control law of loop `i` on the sample `seq` taken at `at`, with the reference at `now`.
/// Fails only with an external law (its error, or a non-finite control).
fn compute(
    w: &mut ControlWorld,
    i: usize,
    at: SimTime,
    y: &[f64],
    now: SimTime,
) -> Result<Vec<f64>, ControllerFailed> {
    let mut u = w.vec();
    let mut r = w.vec();
    let lp = &mut w.loops[i];
    r.extend(lp.refs.iter().map(|t| t.value_at_ns(now.as_nanos())));
    let h = match (lp.actual_interval, lp.last_computed) {
        (true, Some(prev)) if at > prev => (at - prev).as_secs_f64(),
        _ => lp.period.as_secs_f64(),
    };
    lp.last_computed = Some(lp.last_computed.map_or(at, |p| p.max(at)));
    // One entry per plant input (a built-in law's `controls()`, checked equal when it was
    // built).
    u.resize(lp.u.len(), 0.0);
    let outcome = match &mut lp.law {
        Law::Builtin(law) => {
            law.compute(y, &r, h, &mut u);
            Ok(())
        }
        Law::External(law) => {
            law.compute(now.as_secs_f64(), y, &r, h, &mut u)
                .and_then(|()| match u.iter().position(|v| !v.is_finite()) {
                    Some(j) => Err(Box::new(NotFiniteControl {
                        index: j + 1,
                        value: u[j],
                    }) as ExternalLawError),
                    None => Ok(()),
                })
        }
    };
    let failed = outcome.err().map(|source| ControllerFailed {
        loop_name: lp.name.clone(),
        time: now,
        source,
    });
    w.give(r);
    match failed {
        Some(e) => Err(e),
        None => Ok(u),
    }
}

/// Sends the control `u` of loop `i`, answering sample `seq`, now.
fn send_control(w: &mut ControlWorld, i: usize, seq: u64, u: Vec<f64>, now: SimTime) {
    let lp = &mut w.loops[i];
    lp.counters.controls_sent += 1;
    let a = lp.addr;
    let id = w.host.send(
        now,
        SendRequest {
            src: a.controller,
            dst: Destination::Node(a.plant),
            flow: a.controls,
            bytes: a.control_bytes,
        },
    );
    w.payloads.insert(id, Payload::Control { lp: i, seq, u });
}

impl Node {
    /// Releases a job of `role`'s task carrying `work` on this node's CPU, if it has that task;
    /// gives `work` back otherwise.
    fn release(
        &self,
        ctx: &mut Context<'_, Msg, ControlWorld>,
        role: TaskRole,
        work: Work,
    ) -> Result<Option<Work>, Box<dyn std::error::Error + Send + Sync>> {
        let now = ctx.now();
        let id = self.id as usize;
        let Some(cn) = ctx.world().cpus.get_mut(id).and_then(Option::as_mut) else {
            return Ok(Some(work));
        };
        let Some(task) = cn.task_of(role) else {
            return Ok(Some(work));
        };
        cn.queued[task as usize].push_back(work);
        cn.cpu.kernel.release(now, task)?;
        self.drive_cpu(ctx)?;
        Ok(None)
    }

    /// Collects what the CPU did up to now and performs the loop tasks' segment actions;
    /// keeps its timer armed.
    fn drive_cpu(&self, ctx: &mut Context<'_, Msg, ControlWorld>) -> HandlerResult {
        let now = ctx.now();
        let id = self.id as usize;
        let Some(mut cn) = ctx.world().cpus.get_mut(id).and_then(Option::take) else {
            return Ok(());
        };
        let mut sent = false;
        let mut failed = None;
        while failed.is_none() {
            let evs = cn.cpu.take_events(now);
            if evs.is_empty() {
                break;
            }
            let w = ctx.world();
            for ev in &evs {
                match *ev {
                    NodeEvent::JobReleased { task, job, .. } => {
                        if let Some(work) = cn
                            .queued
                            .get_mut(task as usize)
                            .and_then(VecDeque::pop_front)
                        {
                            cn.cpu.mark_input(task, job, now);
                            cn.jobs.insert((task, job), work);
                        }
                    }
                    NodeEvent::ReleaseSkipped { task, .. } => {
                        // The work of a skipped release is dropped (a sample not computed).
                        if let Some(q) = cn.queued.get_mut(task as usize) {
                            q.pop_front();
                        }
                    }
                    NodeEvent::SegmentDone {
                        task,
                        job,
                        action_tag,
                        ..
                    } => {
                        let Some(&role) = cn.roles.get(task as usize) else {
                            continue;
                        };
                        let work = cn.jobs.remove(&(task, job));
                        let next = match (role, action_tag, work) {
                            (TaskRole::Sampler(i), ACTION_READ, Some(Work::Check)) => {
                                Some(Work::Read(now, read(w, i, now)))
                            }
                            (TaskRole::Sampler(i), ACTION_SEND, Some(Work::Read(at, y))) => {
                                if let Some(y) = y {
                                    send_sample(w, i, at, y, now);
                                    sent = true;
                                }
                                cn.cpu.mark_output(task, job, now);
                                None
                            }
                            (
                                TaskRole::Controller(i),
                                ACTION_COMPUTE,
                                Some(Work::Sample { seq, at, y }),
                            ) => match compute(w, i, at, &y, now) {
                                Ok(u) => Some(Work::Control { seq, u }),
                                Err(e) => {
                                    failed = Some(e);
                                    break;
                                }
                            },
                            (
                                TaskRole::Controller(i),
                                ACTION_SEND,
                                Some(Work::Control { seq, u }),
                            ) => {
                                send_control(w, i, seq, u, now);
                                sent = true;
                                cn.cpu.mark_output(task, job, now);
                                None
                            }
                            (_, _, other) => other,
                        };
                        if let Some(work) = next {
                            cn.jobs.insert((task, job), work);
                        }
                    }
                    NodeEvent::JobAborted { task, job, .. } => {
                        cn.jobs.remove(&(task, job));
                        cn.cpu.forget(task, job);
                    }
                    NodeEvent::JobFinished { task, job, .. } => {
                        cn.jobs.remove(&(task, job));
                    }
                    _ => {}
                }
            }
            cn.cpu.recycle(evs);
        }
        if let Some(e) = failed {
            // The run stops here: the CPU goes back into the world as it is.
            ctx.world().cpus[id] = Some(cn);
            return Err(e.into());
        }
        let r = cn.cpu.rearm(ctx, CPU_TAG);
        ctx.world().cpus[id] = Some(cn);
        r?;
        if sent {
            arm(ctx)?;
        }
        Ok(())
    }
}

impl Component<Msg, ControlWorld> for Node {
    fn name(&self) -> &str {
        &self.name
    }
    fn handle(&mut self, msg: Msg, ctx: &mut Context<'_, Msg, ControlWorld>) -> HandlerResult {
        let now = ctx.now();
        match msg {
            Msg::Timer(CPU_TAG) => {
                let id = self.id as usize;
                if let Some(cn) = ctx.world().cpus.get_mut(id).and_then(Option::as_mut) {
                    cn.cpu.timer_fired();
                }
                self.drive_cpu(ctx)?;
            }
            Msg::Timer(tag) => {
                let i = tag as usize;
                begin_check(ctx.world(), i, now);
                if let Some(Work::Check) = self.release(ctx, TaskRole::Sampler(i), Work::Check)? {
                    // No CPU: read, decide and send at the check instant.
                    let w = ctx.world();
                    if let Some(y) = read(w, i, now) {
                        send_sample(w, i, now, y, now);
                        arm(ctx)?;
                    }
                }
                let lp = &mut ctx.world().loops[i];
                lp.k += 1;
                // k * period from integers: the grid never drifts. Checks happen at t < T: a
                // sample at the end instant could change nothing in the run.
                let end = self.end;
                if let Some(next) = lp
                    .period
                    .checked_mul(lp.k)
                    .map(|d| SimTime::ZERO + d)
                    .filter(|t| *t < end)
                {
                    ctx.schedule_at(next, ctx.me(), Msg::Timer(tag))?;
                }
            }
            Msg::Net(NetEvent::Delivered { id, .. }) => {
                let w = ctx.world();
                match w.payloads.remove(&id) {
                    Some(Payload::Sample { lp: i, seq, at, y }) => {
                        let lp = &mut w.loops[i];
                        lp.counters.samples_received += 1;
                        if let Some(rec) = lp.samples.get_mut(seq as usize - 1) {
                            rec.received = Some(now);
                        }
                        let work = Work::Sample { seq, at, y };
                        if let Some(Work::Sample { seq, at, y }) =
                            self.release(ctx, TaskRole::Controller(i), work)?
                        {
                            // No CPU: compute and send at once.
                            let w = ctx.world();
                            let u = compute(w, i, at, &y, now)?;
                            w.give(y);
                            send_control(w, i, seq, u, now);
                            arm(ctx)?;
                        }
                    }
                    Some(Payload::Control { lp: i, seq, u }) => {
                        let lp = &mut w.loops[i];
                        lp.advance_to(now);
                        lp.counters.controls_received += 1;
                        if seq > lp.seq_applied {
                            lp.u.copy_from_slice(&u);
                            lp.seq_applied = seq;
                            lp.counters.controls_applied += 1;
                            if let Some(rec) = lp.samples.get_mut(seq as usize - 1) {
                                rec.applied = Some(now);
                            }
                        } else {
                            lp.counters.controls_stale += 1;
                        }
                        w.give(u);
                    }
                    None => {}
                }
            }
            Msg::Net(NetEvent::Dropped { id, .. }) => {
                let w = ctx.world();
                match w.payloads.remove(&id) {
                    Some(Payload::Sample { lp, y, .. }) => {
                        w.loops[lp].counters.samples_lost += 1;
                        w.give(y);
                    }
                    Some(Payload::Control { lp, u, .. }) => {
                        w.loops[lp].counters.controls_lost += 1;
                        w.give(u);
                    }
                    None => {}
                }
            }
            Msg::NetPoll => {}
        }
        Ok(())
    }
}

/// The component id of network node `node` in a control run (0 is the network driver, 1 the
/// logger, then one component per endpoint node in node-id order).
pub fn node_component(node: NodeId) -> ComponentId {
    ComponentId(2 + node)
}
