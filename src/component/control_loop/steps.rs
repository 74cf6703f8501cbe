//! The steps of a loop, as the endpoint [`Node`]s take them: a check, a read, a sample's
//! send, A5 and the law at the controller, a control's send, the hold; and the next check of a
//! rule that plans it at the read. Each dispatches to the loop's parts: a grid loop's
//! ([`LoopRt`]) or a PBASC loop's ([`pbasc::parts`]).

use super::*;
use crate::node::LocalClock;

type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// At a sampler check of loop `i`: the plant is advanced to `now`; on a grid loop the check is
/// counted and `on_missing = "zero"` applied.
pub(super) fn check(w: &mut ControlWorld, i: usize, now: SimTime) -> HandlerResult {
    match w.pbasc_index(i) {
        None => begin_check(w, i, now),
        Some(j) => pbasc_check(w, j, now)?,
    }
    Ok(())
}

/// [`check`] of PBASC loop `j`, out of line.
#[cold]
#[inline(never)]
fn pbasc_check(w: &mut ControlWorld, j: usize, now: SimTime) -> HandlerResult {
    w.pbasc.loops[j].advance(now)?;
    Ok(())
}

/// Reads loop `i` at `now`: `Some` if its sampling rule sends.
pub(super) fn take_reading(
    w: &mut ControlWorld,
    i: usize,
    now: SimTime,
) -> Result<Option<Reading>, BoxError> {
    match w.pbasc_index(i) {
        None => Ok(read(w, i, now).map(|y| Reading {
            y,
            seq: None,
            interval: None,
        })),
        Some(j) => pbasc_reading(w, j, now),
    }
}

/// [`take_reading`] of PBASC loop `j`, out of line.
#[cold]
#[inline(never)]
fn pbasc_reading(
    w: &mut ControlWorld,
    j: usize,
    now: SimTime,
) -> Result<Option<Reading>, BoxError> {
    let (seq, y, t_i) = w.pbasc.loops[j].read(now)?;
    Ok(Some(Reading {
        y,
        seq: Some(seq),
        interval: Some(t_i),
    }))
}

/// Sends the sample `r` of loop `i`, read at `at`, now.
pub(super) fn post_sample(w: &mut ControlWorld, i: usize, at: SimTime, r: Reading, now: SimTime) {
    match w.pbasc_index(i) {
        None => send_sample(w, i, at, r.y, now),
        Some(j) => post_pbasc_sample(w, i, j, at, r, now),
    }
}

/// [`post_sample`] of PBASC loop `j` (loop `i` of the run); out of line, so that the grid
/// loops' path stays small.
#[cold]
#[inline(never)]
fn post_pbasc_sample(
    w: &mut ControlWorld,
    i: usize,
    j: usize,
    at: SimTime,
    r: Reading,
    now: SimTime,
) {
    let lp = &mut w.pbasc.loops[j];
    lp.counters.samples_sent += 1;
    let a = lp.addr;
    let payload = Payload::Sample {
        lp: i,
        seq: r.seq.unwrap_or_default(),
        at,
        y: r.y,
    };
    send_sample_packet(w, a, payload, now);
}

/// Whether the controller of loop `i` takes sample `seq`: a PBASC controller drops stale
/// samples (A5), a grid loop's takes every one.
pub(super) fn accept(w: &mut ControlWorld, i: usize, seq: u64) -> bool {
    match w.pbasc_index(i) {
        Some(j) => w.pbasc.loops[j].accept(seq),
        None => true,
    }
}

/// The law of loop `i` on its sample `seq` (y, taken at `at`) at `now`.
pub(super) fn answer(
    w: &mut ControlWorld,
    i: usize,
    seq: u64,
    at: SimTime,
    y: &[f64],
    now: SimTime,
) -> Result<Vec<f64>, ControllerFailed> {
    match w.pbasc_index(i) {
        None => compute(w, i, at, y, now),
        Some(j) => Ok(pbasc_answer(w, j, seq, y, now)),
    }
}

/// [`answer`] of PBASC loop `j`, out of line. The sample's weight `T_i` (part of the packet,
/// `pbasc` module doc) is the interval its read chose, read back from the loop's sample
/// rows (row `i` is sample `i`) rather than copied through every payload: the grid loops'
/// payloads stay small.
#[cold]
#[inline(never)]
fn pbasc_answer(w: &mut ControlWorld, j: usize, seq: u64, y: &[f64], now: SimTime) -> Vec<f64> {
    let lp = &mut w.pbasc.loops[j];
    let weight = lp.samples.get(seq as usize).map_or(SimDuration::ZERO, |r| {
        debug_assert_eq!(r.seq, seq, "row i is sample i");
        r.interval
    });
    lp.compute(y, weight, now)
}

/// Sends the control `u` of loop `i`, answering sample `seq`, now.
pub(super) fn post_control(w: &mut ControlWorld, i: usize, seq: u64, u: Vec<f64>, now: SimTime) {
    match w.pbasc_index(i) {
        None => send_control(w, i, seq, u, now),
        Some(j) => post_pbasc_control(w, i, j, seq, u, now),
    }
}

/// [`post_control`] of PBASC loop `j` (loop `i` of the run), out of line.
#[cold]
#[inline(never)]
fn post_pbasc_control(
    w: &mut ControlWorld,
    i: usize,
    j: usize,
    seq: u64,
    u: Vec<f64>,
    now: SimTime,
) {
    let lp = &mut w.pbasc.loops[j];
    lp.counters.replies_sent += 1;
    let a = lp.addr;
    send_control_packet(w, a, Payload::Control { lp: i, seq, u }, now);
}

/// The hold of loop `i` takes the control `u` answering sample `seq` at `now`.
pub(super) fn hold(
    w: &mut ControlWorld,
    i: usize,
    seq: u64,
    u: Vec<f64>,
    now: SimTime,
) -> HandlerResult {
    match w.pbasc_index(i) {
        None => {
            apply_control(w, i, seq, u, now);
            Ok(())
        }
        Some(j) => pbasc_hold(w, j, seq, u, now),
    }
}

/// [`hold`] of PBASC loop `j`, out of line.
#[cold]
#[inline(never)]
fn pbasc_hold(
    w: &mut ControlWorld,
    j: usize,
    seq: u64,
    u: Vec<f64>,
    now: SimTime,
) -> HandlerResult {
    let r = w.pbasc.loops[j].hold(seq, &u, now);
    w.give(u);
    Ok(r?)
}

/// A packet of a loop reached its destination node: counted (receipt by the network
/// interface, before any `net_rx` handler or A5).
pub(super) fn received(w: &mut ControlWorld, p: &Payload, now: SimTime) {
    match *p {
        Payload::Sample { lp: i, seq, .. } => match w.pbasc_index(i) {
            Some(j) => w.pbasc.loops[j].counters.samples_received += 1,
            None => {
                let lp = &mut w.loops[i];
                lp.counters.samples_received += 1;
                if let Some(rec) = lp.samples.get_mut(seq as usize - 1) {
                    rec.received = Some(now);
                }
            }
        },
        Payload::Control { lp: i, .. } => match w.pbasc_index(i) {
            Some(j) => w.pbasc.loops[j].counters.replies_received += 1,
            None => w.loops[i].counters.controls_received += 1,
        },
    }
}

/// A packet of a loop that the network dropped: counted, its vector kept for reuse.
pub(super) fn lost(w: &mut ControlWorld, p: Payload) {
    match p {
        Payload::Sample { lp, y, .. } => {
            match w.pbasc_index(lp) {
                Some(j) => w.pbasc.loops[j].counters.samples_lost += 1,
                None => w.loops[lp].counters.samples_lost += 1,
            }
            w.give(y);
        }
        Payload::Control { lp, u, .. } => {
            match w.pbasc_index(lp) {
                Some(j) => w.pbasc.loops[j].counters.replies_lost += 1,
                None => w.loops[lp].counters.controls_lost += 1,
            }
            w.give(u);
        }
    }
}

/// Whether loop `i`'s sampling rule plans its next check at the read, from the interval the
/// read returns (PBASC's Γ_d and FSP), rather than on the `k·period` grid of its checks.
pub(super) fn plans_at_read(w: &ControlWorld, i: usize) -> bool {
    w.pbasc_index(i).is_some()
}

/// The local-clock instant the next check of loop `i` was planned for at a read, taken.
pub(super) fn take_planned_local(w: &mut ControlWorld, i: usize) -> Option<i128> {
    let j = w.pbasc_index(i)?;
    w.pbasc.loops[j].next_local.take()
}

/// The next check of loop `i`, whose rule planned it at the read: `interval` after the check
/// released at local instant `local` on the node's `clock` (with a CPU), or after `now`
/// (without). `None` at or after the end.
pub(super) fn plan_at_read(
    w: &mut ControlWorld,
    clock: Option<LocalClock>,
    i: usize,
    local: i128,
    interval: SimDuration,
    now: SimTime,
    end: SimTime,
) -> Option<SimTime> {
    let Some(c) = clock else {
        return Some(now + interval).filter(|t| *t < end);
    };
    let local = local + interval.as_nanos() as i128;
    let t = c.sim_at(local)?.max(now);
    if t >= end {
        return None;
    }
    if let Some(j) = w.pbasc_index(i) {
        w.pbasc.loops[j].next_local = Some(local);
    }
    Some(t)
}

/// The work of a loop task's job that ended, or of a release that was dropped, before the
/// read: if it is the check of a loop whose rule plans at the read, that rule plans the next
/// check one interval in force (`T_{i-1}`) after the check's release, by `clock`. Returns the
/// check (instant, timer tag) to schedule, or an error if no interval is known yet.
pub(super) fn plan_after_lost_read(
    w: &mut ControlWorld,
    clock: LocalClock,
    role: Option<&TaskRole>,
    work: Option<Work>,
    now: SimTime,
    end: SimTime,
) -> Result<Option<(SimTime, u32)>, BoxError> {
    let (Some(&TaskRole::Sampler(i)), Some(Work::Check { local })) = (role, work) else {
        return Ok(None);
    };
    let Some(j) = w.pbasc_index(i) else {
        return Ok(None);
    };
    let lp = &w.pbasc.loops[j];
    if lp.next_seq == 0 {
        return Err(
            "the first sampler job ended before its sensor read (its deadline is \
                    shorter than its read segment?): no sampling interval is known, \
                    sampling cannot continue"
                .into(),
        );
    }
    let t_prev = lp.t_prev;
    let next = plan_at_read(w, Some(clock), i, local, t_prev, now, end);
    Ok(next.map(|t| (t, check_tag(i))))
}

/// At a sampler check of loop `i`: the plant is advanced to `now`, the check counted, and
/// `on_missing = "zero"` applied.
pub(super) fn begin_check(w: &mut ControlWorld, i: usize, now: SimTime) {
    let lp = &mut w.loops[i];
    lp.advance_to(now);
    lp.counters.checks += 1;
    if lp.on_missing == OnMissing::Zero && lp.seq_applied < lp.seq_sent {
        lp.u.iter_mut().for_each(|u| *u = 0.0);
        lp.counters.zeroed += 1;
    }
}

/// Reads y of loop `i` at `now`; `Some(y)` if its sampling rule sends it.
pub(super) fn read(w: &mut ControlWorld, i: usize, now: SimTime) -> Option<Vec<f64>> {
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
pub(super) fn send_sample(w: &mut ControlWorld, i: usize, at: SimTime, y: Vec<f64>, now: SimTime) {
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
    send_sample_packet(w, a, Payload::Sample { lp: i, seq, at, y }, now);
}

/// Puts a sample of the loop at `a` on the network now (plant to controller, on its sample
/// flow, of its sample size), its payload kept for the delivery.
fn send_sample_packet(w: &mut ControlWorld, a: LoopAddr, payload: Payload, now: SimTime) {
    let id = w.host.send(
        now,
        SendRequest {
            src: a.plant,
            dst: Destination::Node(a.controller),
            flow: a.samples,
            bytes: a.sample_bytes,
        },
    );
    w.payloads.insert(id, payload);
}

/// Puts a control of the loop at `a` on the network now (controller to plant, on its control
/// flow, of its control size), its payload kept for the delivery.
fn send_control_packet(w: &mut ControlWorld, a: LoopAddr, payload: Payload, now: SimTime) {
    let id = w.host.send(
        now,
        SendRequest {
            src: a.controller,
            dst: Destination::Node(a.plant),
            flow: a.controls,
            bytes: a.control_bytes,
        },
    );
    w.payloads.insert(id, payload);
}

/// The control law of loop `i` on the sample `seq` taken at `at`, with the reference at `now`.
/// Fails only with an external law (its error, or a non-finite control).
pub(super) fn compute(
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
pub(super) fn send_control(w: &mut ControlWorld, i: usize, seq: u64, u: Vec<f64>, now: SimTime) {
    let lp = &mut w.loops[i];
    lp.counters.controls_sent += 1;
    let a = lp.addr;
    send_control_packet(w, a, Payload::Control { lp: i, seq, u }, now);
}

/// The hold of loop `i` takes the control `u` answering sample `seq` at `now` (the plant is
/// advanced to `now` first): applied if newer than the one applied, else counted stale.
pub(super) fn apply_control(w: &mut ControlWorld, i: usize, seq: u64, u: Vec<f64>, now: SimTime) {
    let lp = &mut w.loops[i];
    lp.advance_to(now);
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
