//! The parts of a PBASC loop as the endpoint [`Node`](super::super::Node)s drive them: the
//! sampler's read (A6 closing the period, Γ_d or FSP, the VPS), the controller's A5 and H_c,
//! and the VPH taking a reply through the A5/A6 receiver. Each advances the arm lazily to the
//! instant it acts at, as the other plants are advanced.

use super::*;

impl LoopState {
    /// The sampler's read at `now`, `t_i`: the arm is advanced to `now`; A6 / VPH (26) close
    /// the period `[t_{i-1}, t_i)` (for `i ≥ 1`) and decide what is held from `t_i`; Γ_d
    /// (15)-(16) or FSP chooses `T_i` from `e(t_i)`, `s(t_i)`; the VPS (25) forms `u_p[i]`
    /// (`u_p[0] = 0`); the quadratures restart for `[t_i, t_{i+1}]`.
    ///
    /// Returns `(i, u_p[i], T_i)`: the sequence number, the sample, and its weight, which is
    /// also the time to the next check (the rule plans its next instant at the read).
    pub fn read(
        &mut self,
        now: SimTime,
    ) -> Result<(u64, Vec<f64>, SimDuration), Box<dyn std::error::Error + Send + Sync>> {
        self.advance(now)?;
        let i = self.next_seq;
        let n = self.plant.system().dof();
        let x = self.plant.state().clone();
        let q = DVector::from_column_slice(&x.as_slice()[..n]);
        let qd = DVector::from_column_slice(&x.as_slice()[n..2 * n]);
        let traj = self.reference.traj.sample(now.as_secs_f64());
        let (e, s) = tracking(&q, &qd, &traj, &self.reference.lambda);
        if i >= 1 {
            let held = self.receiver.at_sample(now).clone();
            // Through `system_mut` only on a change: an untouched system lets the next ODE
            // segment start from the right-hand side the last one ended with.
            if !crate::ode::same_bits(self.plant.system().v_cd.as_slice(), held.as_slice()) {
                self.plant.system_mut().v_cd.copy_from(&held);
            }
            self.energy.hold_changed(now, &held);
        }
        let t_i = self.policy.next_interval(&e, &s);
        if t_i.is_zero() {
            return Err("the sampling policy returned a zero interval".into());
        }
        let sys = self.plant.system();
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
        self.energy.on_sample(now, quad, &u_p, t_i);
        {
            let xs = self.plant.state_mut();
            for k in iu..iu + n {
                xs[k] = 0.0;
            }
            xs[iq] = 0.0;
            xs[iv] = 0.0;
        }
        self.samples.push(SampleRow {
            seq: i,
            t: now,
            interval: t_i,
            e_norm: e.norm(),
            s_norm: s.norm(),
            up_norm: u_p.norm(),
            vcd_norm: self.plant.system().v_cd.norm(),
        });
        self.current_interval = t_i;
        self.last_sample = now;
        self.t_prev = t_i;
        self.next_seq += 1;
        Ok((i, u_p.as_slice().to_vec(), t_i))
    }

    /// A5 at the controller: whether sample `seq` is newer than every one processed so far; a
    /// stale one is counted and dropped.
    pub fn accept(&mut self, seq: u64) -> bool {
        if self.filter.accept(seq) {
            return true;
        }
        self.counters.samples_dropped_stale += 1;
        false
    }

    /// H_c (20) + (27) at `now` on `u_pd[i]` of weight `T_i`, with `r_c` at `now`: `v_c[i]`,
    /// and the controller's exchange for the energy monitor (R14).
    pub fn compute(&mut self, u_pd: &[f64], weight: SimDuration, now: SimTime) -> Vec<f64> {
        let u_pd = DVector::from_column_slice(u_pd);
        let r_c = self.reference.bias.at(now, self.ctrl.len());
        let reply = self.ctrl.reply(&u_pd, &r_c);
        self.energy.controller_exchange(&u_pd, &reply, weight);
        reply.v_c.as_slice().to_vec()
    }

    /// The VPH takes the reply `v_c` to sample `seq` at `now` through the A5/A6 receiver (the
    /// arm advanced to `now` first); when it takes effect, the held `v_cd` changes.
    pub fn hold(
        &mut self,
        seq: u64,
        v_c: &[f64],
        now: SimTime,
    ) -> Result<(), crate::ode::OdeError> {
        self.advance(now)?;
        let outcome = self
            .receiver
            .on_reply(seq, &DVector::from_column_slice(v_c), now);
        if outcome.applies_now() {
            let held = self.receiver.held().clone();
            self.plant.system_mut().v_cd.copy_from(&held);
            self.energy.hold_changed(now, &held);
        }
        Ok(())
    }
}
