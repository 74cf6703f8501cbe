//! One loop at run time: its plant advanced lazily (exact LTI steps, an FMU or a URDF robot),
//! its sampling rule, law, hold, noise streams and integrals.

use super::*;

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
    pub(super) next_switch: SimTime,
    /// Whether every reference keeps its value from one switch to the next
    /// ([`refs_hold_between_switches`]), so that r evaluated once after a switch serves every
    /// segment until the next one.
    refs_hold: bool,
    /// Whether the scratch's r is that of every instant before `next_switch` (`refs_hold` and
    /// evaluated since `next_switch` was last set).
    r_current: bool,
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
    /// The plant node's local-clock reading at the first check (0 without a CPU): check k is
    /// at local instant `local0 + k period`.
    pub(super) local0: i128,
    /// The control law.
    pub law: Law,
    /// Whether the law is told the actual interval between the samples it computes from
    /// (aperiodic samplers) or the period.
    pub actual_interval: bool,
    /// Sampling instant of the last sample the controller computed from.
    pub(super) last_computed: Option<SimTime>,
    /// What the hold does when a control is missing.
    pub on_missing: OnMissing,
    /// Sequence number of the last sample sent.
    pub(super) seq_sent: u64,
    /// Sequence number of the control applied.
    pub(super) seq_applied: u64,
    /// Counters.
    pub counters: LoopCounters,
    /// Every sample sent (recorded when the files are written or for the summary's delays).
    pub samples: Vec<SampleRecord>,
    /// Scratch for [`LoopRt::segment`] (no allocation per interval).
    pub(super) scratch: Scratch,
    /// The process disturbance (None: w = 0).
    pub(super) disturbance: Option<Disturbance>,
    /// The next instant w changes (`SimTime::MAX`: never).
    pub(super) next_disturbance: SimTime,
    /// Measurement noise added at every read.
    pub(super) noise: Option<MeasurementNoise>,
    /// A numerically integrated plant in place of `plant` (which then only gives the loop's
    /// dimensions).
    pub(super) integrated: Option<Integrated>,
}

/// A plant that is integrated numerically instead of by exact LTI steps.
#[derive(Debug)]
pub(super) enum Integrated {
    /// An FMU (`kind = "fmu"`).
    Fmu(Box<crate::fmu::FmuPlant>),
    /// A URDF robot (`kind = "urdf"` under any law but `pbasc`).
    Robot(Box<RobotPlant>),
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
    pub(super) k: u64,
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
pub(super) struct Scratch {
    /// r at the interval's start.
    pub(super) r: Vec<f64>,
    /// |r − y| at the start, midpoint and end.
    pub(super) e0: Vec<f64>,
    pub(super) em: Vec<f64>,
    pub(super) e1: Vec<f64>,
}

/// Whether each of `refs` has one value from one of its switch instants
/// ([`Trajectory::next_switch_after_ns`]) to the next: `constant`, `step`, and `square` with an
/// even period in nanoseconds (with an odd one the value may also change between two
/// multiples of the half period the switches are reported at).
fn refs_hold_between_switches(refs: &[Trajectory]) -> bool {
    refs.iter().all(|r| match r {
        Trajectory::Constant { .. } | Trajectory::Step { .. } => true,
        Trajectory::Square { period, .. } => period.as_nanos() % 2 == 0,
        _ => false,
    })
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
        let (m, p, q) = (sys.inputs(), sys.disturbances(), sys.outputs());
        let refs_hold = refs_hold_between_switches(&refs);
        let mut lp = LoopRt {
            name,
            addr,
            plant,
            t: SimTime::ZERO,
            u: vec![0.0; m],
            w: vec![0.0; p],
            refs,
            next_switch: SimTime::MAX,
            refs_hold,
            r_current: false,
            integrals: vec![0.0; forms],
            iae: vec![0.0; q],
            trigger,
            period,
            k: 0,
            local0: 0,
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
            integrated: None,
            scratch: Scratch {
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
        self.integrated = Some(Integrated::Fmu(Box::new(p)));
        self
    }

    /// Makes a URDF robot the plant.
    pub fn with_robot(mut self, p: RobotPlant) -> LoopRt {
        self.integrated = Some(Integrated::Robot(Box::new(p)));
        self
    }

    /// The FMU plant, if the plant is one.
    pub fn fmu(&self) -> Option<&crate::fmu::FmuPlant> {
        match &self.integrated {
            Some(Integrated::Fmu(f)) => Some(f),
            _ => None,
        }
    }

    /// The robot plant, if the plant is one.
    pub fn robot(&self) -> Option<&RobotPlant> {
        match &self.integrated {
            Some(Integrated::Robot(p)) => Some(p),
            _ => None,
        }
    }

    /// The FMU plant's failure, if any, with the loop's name.
    pub fn fmu_failure(&self) -> Option<(String, crate::fmu::FmuFailure)> {
        let f = self.fmu()?.failure()?;
        Some((self.name.clone(), f))
    }

    /// The robot plant's integration failure, if any, with the loop's name.
    pub fn robot_failure(&self) -> Option<(String, crate::ode::OdeError)> {
        let e = self.robot()?.failure()?.clone();
        Some((self.name.clone(), e))
    }

    /// An integrated plant's advance to `t`, split at reference switches (r is held over each
    /// piece, as for the LTI plants).
    pub(super) fn advance_integrated(&mut self, t: SimTime) {
        while self.t < t {
            let end = t.min(self.next_switch);
            let r = self.r_at(self.t);
            match self.integrated.as_mut() {
                Some(Integrated::Fmu(f)) => f.advance(
                    end.as_secs_f64(),
                    &self.u,
                    &r,
                    &mut self.integrals,
                    &mut self.iae,
                ),
                Some(Integrated::Robot(p)) => {
                    p.advance(end, &self.u, &r, &mut self.integrals, &mut self.iae)
                }
                None => return,
            }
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
    pub(super) fn draw_disturbance(&mut self) {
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

    pub(super) fn switch_after(&self, t: SimTime) -> SimTime {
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
        match &self.integrated {
            Some(Integrated::Fmu(f)) => return DVector::from_vec(f.outputs(&self.u)),
            Some(Integrated::Robot(p)) => return DVector::from_column_slice(p.outputs()),
            None => {}
        }
        self.plant
            .system()
            .output(self.plant.state(), &DVector::from_column_slice(&self.u))
    }

    /// y = C x + D u now, appended to `out`.
    pub(super) fn y_into(&mut self, out: &mut Vec<f64>) {
        match &self.integrated {
            Some(Integrated::Fmu(f)) => return out.extend(f.outputs(&self.u)),
            Some(Integrated::Robot(p)) => return out.extend_from_slice(p.outputs()),
            None => {}
        }
        self.plant.output_extend(&self.u, out);
    }

    /// Advances the plant to `t` with the held u, w, splitting at reference switches.
    ///
    /// Inlined into the callers for its first test: most calls (the loop's handlers and the
    /// logger all advance the loop to `now`) find the plant there already.
    #[inline]
    pub fn advance_to(&mut self, t: SimTime) {
        if self.t < t {
            self.advance_to_later(t);
        }
    }

    /// [`LoopRt::advance_to`] a `t` after the plant's time.
    #[inline(never)]
    fn advance_to_later(&mut self, t: SimTime) {
        if self.integrated.is_some() {
            return self.advance_integrated(t);
        }
        while self.t < t {
            let end = t.min(self.next_switch).min(self.next_disturbance);
            self.segment(end);
            if self.t == self.next_switch {
                self.next_switch = self.switch_after(self.t);
                self.r_current = false;
            }
            if self.t == self.next_disturbance {
                self.draw_disturbance();
            }
        }
    }

    pub(super) fn segment(&mut self, end: SimTime) {
        let h = end - self.t;
        let sc = &mut self.scratch;
        if !self.r_current {
            let t_ns = self.t.as_nanos();
            sc.r.clear();
            sc.r.extend(self.refs.iter().map(|r| r.value_at_ns(t_ns)));
            self.r_current = self.refs_hold;
        }
        // IAE by Simpson's rule on the segment (the trapezoid when h is an odd number of ns):
        // |r − y| at the start, the midpoint and the end, with the advance.
        let mid = self.plant.advance_with_errors(
            h,
            (&self.u, &self.w, &sc.r),
            &mut self.integrals,
            [&mut sc.e0, &mut sc.em, &mut sc.e1],
        );
        let hs = h.as_secs_f64();
        for (((iae, e0), em), e1) in self.iae.iter_mut().zip(&sc.e0).zip(&sc.em).zip(&sc.e1) {
            *iae += if mid {
                hs / 6.0 * (e0 + 4.0 * em + e1)
            } else {
                hs / 2.0 * (e0 + e1)
            };
        }
        self.t = end;
    }

    /// The values of a trace row: x, y, r, u.
    pub(super) fn trace_row(&self, row: &mut Vec<f64>) {
        match &self.integrated {
            Some(Integrated::Fmu(f)) => row.extend(f.state()),
            Some(Integrated::Robot(p)) => row.extend_from_slice(p.state()),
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
