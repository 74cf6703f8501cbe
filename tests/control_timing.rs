//! Control timing with a known answer: a sampled first-order plant whose controller task reads
//! the sensor at each release and writes the actuator a constant computation delay τ later
//! (a node-kernel task with a constant execution time between the two actions), driven by the
//! event kernel exactly as PBASC runs drive their CPUs (`NodeCpu`, one timer at `poll_at`).
//!
//! Closed form (Åström & Wittenmark, *Computer-Controlled Systems*, 3rd ed., section 2.3,
//! "systems with time delay", delay τ < h): with the plant x' = a x + b u held between events,
//! ```text
//! x[k+1] = Φ x[k] + Γ0 u[k] + Γ1 u[k-1],   Φ = e^{ah},
//! Γ0 = ∫_0^{h-τ} e^{as} ds b = (e^{a(h-τ)} - 1) b / a,
//! Γ1 = e^{a(h-τ)} ∫_0^τ e^{as} ds b = e^{a(h-τ)} (e^{aτ} - 1) b / a,
//! ```
//! and u[k] = -K x[k] (u[-1] = 0: the actuator holds 0 until the first write). The test
//! computes this recursion and compares the simulated x at every sampling instant.

use kairos::component::Msg;
use kairos::component::cpu::NodeCpu;
use kairos::kernel::{Component, Context, HandlerResult, Kernel, TieOrder};
use kairos::node::{
    ExecTime, NodeEvent, NodeKernel, NodeKernelConfig, SchedulerConfig, SchedulingPolicy,
    SegmentConfig, TaskConfig,
};
use kairos::ode::{DVector, Method, OdeSystem, Segmented};
use kairos::rng::StreamFactory;
use kairos::time::{SimDuration, SimTime};

const READ: u32 = 1;
const WRITE: u32 = 2;

/// x' = a x + b u, u held.
struct FirstOrder {
    a: f64,
    b: f64,
    u: f64,
}

impl OdeSystem for FirstOrder {
    fn dim(&self) -> usize {
        1
    }
    fn rhs(&self, _t: f64, x: &DVector<f64>, dx: &mut DVector<f64>) {
        dx[0] = self.a * x[0] + self.b * self.u;
    }
}

struct World {
    plant: Segmented<FirstOrder>,
    cpu: Option<NodeCpu>,
    /// x at each sensor read.
    reads: Vec<(SimTime, f64)>,
    /// The control computed at the last read, written at the end of the compute segment.
    u_next: f64,
    k_gain: f64,
}

/// The controller node: its CPU runs one periodic task [read (0) -> compute (τ) -> write].
struct Node;

impl Component<Msg, World> for Node {
    fn name(&self) -> &str {
        "node"
    }
    fn handle(&mut self, _msg: Msg, ctx: &mut Context<'_, Msg, World>) -> HandlerResult {
        let now = ctx.now();
        let w = ctx.world();
        w.plant.advance_to(now, &mut |_, _| {})?;
        let mut cpu = w.cpu.take().expect("cpu");
        cpu.timer_fired();
        loop {
            let evs = cpu.take_events(now);
            if evs.is_empty() {
                break;
            }
            for ev in evs {
                if let NodeEvent::SegmentDone { action_tag, .. } = ev {
                    let w = ctx.world();
                    match action_tag {
                        READ => {
                            let x = w.plant.state()[0];
                            w.reads.push((now, x));
                            w.u_next = -w.k_gain * x;
                        }
                        WRITE => w.plant.system_mut().u = w.u_next,
                        _ => {}
                    }
                }
            }
        }
        let r = cpu.rearm(ctx, 0);
        ctx.world().cpu = Some(cpu);
        r
    }
}

/// Simulates `samples` periods; returns x at each read.
fn simulate(
    a: f64,
    b: f64,
    k_gain: f64,
    h: SimDuration,
    tau: SimDuration,
    samples: u64,
) -> Vec<f64> {
    let task = TaskConfig::periodic("control", h, SimDuration::ZERO).with_segments(vec![
        SegmentConfig {
            exec: ExecTime::Constant(SimDuration::ZERO),
            action: READ,
        },
        SegmentConfig {
            exec: ExecTime::Constant(tau),
            action: WRITE,
        },
    ]);
    let cfg = NodeKernelConfig {
        name: "node".into(),
        scheduler: SchedulerConfig {
            policy: SchedulingPolicy::RateMonotonic,
            preemptive: true,
        },
        context_switch: SimDuration::ZERO,
        clock: Default::default(),
        tasks: vec![task],
        interrupts: vec![],
    };
    let kernel = NodeKernel::new(&cfg, &StreamFactory::new(1, 0)).unwrap();
    let plant = Segmented::new(
        FirstOrder { a, b, u: 0.0 },
        DVector::from_element(1, 1.0),
        Method::Dopri5 {
            rtol: 1e-13,
            atol: 1e-16,
            h_max: None,
            h_init: None,
        },
        None,
    );
    let world = World {
        plant,
        cpu: Some(NodeCpu::new(kernel)),
        reads: Vec::new(),
        u_next: 0.0,
        k_gain,
    };
    let mut k = Kernel::new(world, TieOrder::Fifo);
    let id = k.add(Box::new(Node));
    k.schedule_at(SimTime::ZERO, id, Msg::Timer(0)).unwrap();
    // Up to just before release `samples`, so that reads 0..samples-1 happen.
    let end = SimTime::ZERO + SimDuration::from_nanos(h.as_nanos() * (samples - 1) + 1);
    k.run_until(end).unwrap();
    let w = k.into_world();
    let expected_t: Vec<SimTime> = (0..samples)
        .map(|i| SimTime::from_nanos(i * h.as_nanos()))
        .collect();
    let got_t: Vec<SimTime> = w.reads.iter().map(|r| r.0).collect();
    assert_eq!(got_t, expected_t, "reads at every release k h");
    w.reads.iter().map(|r| r.1).collect()
}

/// The delayed-ZOH recursion, x[0] = 1.
fn delayed_zoh(a: f64, b: f64, k_gain: f64, h: f64, tau: f64, samples: usize) -> Vec<f64> {
    let phi = (a * h).exp();
    let gamma0 = ((a * (h - tau)).exp() - 1.0) * b / a;
    let gamma1 = (a * (h - tau)).exp() * ((a * tau).exp() - 1.0) * b / a;
    let mut x = vec![1.0];
    let mut u_prev = 0.0;
    while x.len() < samples {
        let xk = *x.last().unwrap();
        let uk = -k_gain * xk;
        x.push(phi * xk + gamma0 * uk + gamma1 * u_prev);
        u_prev = uk;
    }
    x
}

fn check(a: f64, b: f64, k_gain: f64, h_ms: u64, tau_us: u64, samples: u64) {
    let h = SimDuration::from_millis(h_ms);
    let tau = SimDuration::from_micros(tau_us);
    let sim = simulate(a, b, k_gain, h, tau, samples);
    let want = delayed_zoh(
        a,
        b,
        k_gain,
        h.as_secs_f64(),
        tau.as_secs_f64(),
        samples as usize,
    );
    assert_eq!(sim.len(), want.len());
    for (k, (s, w)) in sim.iter().zip(&want).enumerate() {
        let rel = (s - w).abs() / w.abs();
        assert!(
            rel < 1e-9,
            "a = {a}, tau = {tau_us} us, k = {k}: simulated {s}, delayed ZOH {w}, rel {rel:e}"
        );
    }
}

#[test]
fn constant_computation_delay_matches_the_delayed_zoh_discretisation() {
    // Unstable plant, stabilised by u = -K x despite a 3 ms delay in a 10 ms period.
    check(1.5, 2.0, 3.0, 10, 3_000, 60);
    // Stable plant, delay of 90 % of the period.
    check(-2.0, 0.5, 4.0, 20, 18_000, 40);
}

#[test]
fn without_delay_it_is_the_plain_zoh_discretisation() {
    check(1.5, 2.0, 3.0, 10, 0, 60);
}

/// The delay matters: the same loop with τ = 0 is far from the delayed answer, so the
/// comparison above can fail.
#[test]
fn the_delayed_and_undelayed_answers_differ() {
    let d = delayed_zoh(1.5, 2.0, 3.0, 0.01, 0.003, 60);
    let z = delayed_zoh(1.5, 2.0, 3.0, 0.01, 0.0, 60);
    let rel = ((d[59] - z[59]) / z[59]).abs();
    assert!(rel > 1e-3, "rel = {rel}");
}
