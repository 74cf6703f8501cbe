//! A URDF robot as the plant of a `kind = "control"` loop with any control law
//! (`docs/control-loops.md`, "`kind = "urdf"` with other controllers").
//!
//! The plant is the rigid-body model `M(q) q̈ + h(q, q̇) + D q̇ + F_c sign(q̇) = τ`
//! (Featherstone, *Rigid Body Dynamics Algorithms*, eq. 1.1 with the URDF's damping and
//! friction, `docs/dynamics.md`), solved for q̈ by the articulated-body algorithm. Its input is
//! the joint torque (force for a prismatic joint) u = τ, held between events; its output is
//! y = q; its state is x = [q; q̇] (2n entries, the order of the trace's `x` columns).
//!
//! The loop cost and the per-output error integrals are quadratures of the same ODE, integrated
//! with the plant by the scenario's integrator (`simulation.integrator`), with the reference
//! r held over each advance as for the LTI plants:
//!
//! - `J' = xᵀ Q_x x + eᵀ Q_y e + uᵀ R u`, e = r − y;
//! - `ISE_j' = e_j²` and `IAE_j' = |e_j|` per joint.
//!
//! The ODE state is `[q (n), q̇ (n), J, ISE (n), IAE (n)]`; the quadratures restart from zero at
//! every advance and are added to the caller's accumulators at its end, so the state the
//! right-hand side reads is never touched between segments.

use std::cell::RefCell;

use nalgebra::{DMatrix, DVector};

use crate::dynamics::{Chain, Workspace};
use crate::ode::{Method, OdeError, OdeSystem, Segmented};
use crate::time::SimTime;

/// The weights of the loop cost of a robot plant.
#[derive(Clone, Debug)]
pub struct RobotWeights {
    /// Q_x (2n x 2n, on x = [q; q̇]).
    pub q_x: DMatrix<f64>,
    /// Q_y (n x n, on e = r − q).
    pub q_y: DMatrix<f64>,
    /// R (n x n, on u = τ).
    pub r: DMatrix<f64>,
}

/// The right-hand side: the robot under the held torque, with the cost quadratures.
struct RobotOde {
    chain: Chain,
    n: usize,
    /// The held torque.
    u: Vec<f64>,
    /// The held reference.
    r: Vec<f64>,
    weights: RobotWeights,
    scratch: RefCell<(Workspace, Vec<f64>, Vec<f64>)>,
}

impl OdeSystem for RobotOde {
    fn dim(&self) -> usize {
        4 * self.n + 1
    }

    /// The right-hand side reads q and q̇ only; the cost and error integrals never feed back.
    fn coupled_dim(&self) -> usize {
        2 * self.n
    }

    fn rhs(&self, _t: f64, x: &DVector<f64>, dx: &mut DVector<f64>) {
        let n = self.n;
        let mut sc = self.scratch.borrow_mut();
        let (ws, qdd, e) = &mut *sc;
        let (x, dx) = (x.as_slice(), dx.as_mut_slice());
        let (q, qd) = (&x[..n], &x[n..2 * n]);
        let ok = self
            .chain
            .forward_dynamics_aba_with(ws, q, qd, &self.u, qdd)
            .is_ok();
        for j in 0..n {
            dx[j] = qd[j];
            dx[n + j] = if ok { qdd[j] } else { f64::NAN };
            e[j] = self.r[j] - q[j];
        }
        let w = &self.weights;
        let quad = |m: &DMatrix<f64>, v: &[f64]| -> f64 {
            let k = v.len();
            let mut s = 0.0;
            for i in 0..k {
                for j in 0..k {
                    s += v[i] * m[(i, j)] * v[j];
                }
            }
            s
        };
        dx[2 * n] = quad(&w.q_x, &x[..2 * n]) + quad(&w.q_y, e) + quad(&w.r, &self.u);
        for j in 0..n {
            dx[2 * n + 1 + j] = e[j] * e[j];
            dx[3 * n + 1 + j] = e[j].abs();
        }
    }
}

/// A URDF robot plant: torque in, joint positions out.
pub struct RobotPlant {
    ode: Segmented<RobotOde>,
    n: usize,
    /// The first integration failure (the plant stops there; the run reports it).
    failure: Option<OdeError>,
}

impl std::fmt::Debug for RobotPlant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotPlant")
            .field("joints", &self.n)
            .field("t", &self.ode.time())
            .finish()
    }
}

impl RobotPlant {
    /// The robot `chain` at q(0) = `q0`, q̇(0) = `qd0`, integrated by `method`. The lengths
    /// (`chain.dof()` for the vectors, the shapes of [`RobotWeights`]) are the caller's to check.
    pub fn new(
        chain: Chain,
        q0: &[f64],
        qd0: &[f64],
        weights: RobotWeights,
        method: Method,
    ) -> RobotPlant {
        let n = chain.dof();
        let mut x0 = DVector::zeros(4 * n + 1);
        x0.as_mut_slice()[..n].copy_from_slice(q0);
        x0.as_mut_slice()[n..2 * n].copy_from_slice(qd0);
        let ws = chain.workspace();
        let sys = RobotOde {
            chain,
            n,
            u: vec![0.0; n],
            r: vec![0.0; n],
            weights,
            scratch: RefCell::new((ws, vec![0.0; n], vec![0.0; n])),
        };
        RobotPlant {
            ode: Segmented::new(sys, x0, method, None),
            n,
            failure: None,
        }
    }

    /// Number of joints (inputs = outputs = n, states = 2n).
    pub fn joints(&self) -> usize {
        self.n
    }

    /// x = [q; q̇].
    pub fn state(&self) -> &[f64] {
        &self.ode.state().as_slice()[..2 * self.n]
    }

    /// y = q.
    pub fn outputs(&self) -> &[f64] {
        &self.ode.state().as_slice()[..self.n]
    }

    /// The first integration failure, if any.
    pub fn failure(&self) -> Option<&OdeError> {
        self.failure.as_ref()
    }

    /// The integrator's work counters so far.
    pub fn stats(&self) -> crate::ode::SegmentStats {
        self.ode.stats()
    }

    /// Advances to `t1` with the torque `u` and the reference `r` held, adding the cost
    /// integral to `acc[0]`, each joint's ISE to `acc[1 + j]` and its IAE to `iae[j]`. After a
    /// failure the plant no longer moves.
    pub fn advance(&mut self, t1: SimTime, u: &[f64], r: &[f64], acc: &mut [f64], iae: &mut [f64]) {
        let n = self.n;
        if self.failure.is_some() || t1 <= self.ode.time() {
            return;
        }
        let sys = self.ode.system();
        // Through `system_mut` only on a change: an untouched system lets the segment start
        // from the right-hand side the last one ended with (first-same-as-last).
        if !crate::ode::same_bits(&sys.u, u) || !crate::ode::same_bits(&sys.r, r) {
            let s = self.ode.system_mut();
            s.u.copy_from_slice(u);
            s.r.copy_from_slice(r);
        }
        self.ode.state_mut().as_mut_slice()[2 * n..].fill(0.0);
        if let Err(e) = self.ode.advance_to(t1, &mut |_, _| {}) {
            self.failure = Some(e);
            return;
        }
        let x = self.ode.state().as_slice();
        acc[0] += x[2 * n];
        for j in 0..n {
            acc[1 + j] += x[2 * n + 1 + j];
            iae[j] += x[3 * n + 1 + j];
        }
    }
}
