//! Kernel: ordering, cancellation, errors; a property test against a sorted-vector model.

use kairos::kernel::{
    Component, ComponentId, Context, EventQueue, HandlerResult, Kernel, ScheduleError, StopReason,
    TieOrder,
};
use kairos::time::{SimDuration, SimTime};
use proptest::prelude::*;
use std::cell::RefCell;
use std::rc::Rc;

/// Records (time, message) of every delivery into the world.
struct Recorder;
impl Component<u32, Vec<(SimTime, u32)>> for Recorder {
    fn name(&self) -> &str {
        "recorder"
    }
    fn handle(
        &mut self,
        msg: u32,
        ctx: &mut Context<'_, u32, Vec<(SimTime, u32)>>,
    ) -> HandlerResult {
        let now = ctx.now();
        ctx.world().push((now, msg));
        Ok(())
    }
}

#[test]
fn same_time_events_fire_in_insertion_order_and_ties_are_counted() {
    let mut k = Kernel::new(Vec::new(), TieOrder::Fifo);
    let r = k.add(Box::new(Recorder));
    let t = SimTime::from_nanos(1_000);
    for m in [5, 3, 9, 1] {
        k.schedule_at(t, r, m).unwrap();
    }
    k.schedule_at(SimTime::from_nanos(10), r, 0).unwrap();
    assert_eq!(k.run().unwrap(), StopReason::QueueEmpty);
    let msgs: Vec<u32> = k.world().iter().map(|x| x.1).collect();
    assert_eq!(msgs, vec![0, 5, 3, 9, 1]);
    assert_eq!(k.stats().events, 5);
    assert_eq!(k.stats().same_time_ties, 3);
}

#[test]
fn shuffled_ties_reorder_only_simultaneous_events() {
    let mut k = Kernel::new(Vec::new(), TieOrder::Shuffled(11));
    let r = k.add(Box::new(Recorder));
    for m in 0..20 {
        k.schedule_at(SimTime::from_nanos(100), r, m).unwrap();
    }
    k.schedule_at(SimTime::from_nanos(50), r, 99).unwrap();
    k.schedule_at(SimTime::from_nanos(200), r, 98).unwrap();
    k.run().unwrap();
    let w = k.world();
    assert_eq!(w[0].1, 99);
    assert_eq!(w[21].1, 98);
    let mid: Vec<u32> = w[1..21].iter().map(|x| x.1).collect();
    assert_ne!(
        mid,
        (0..20).collect::<Vec<_>>(),
        "seeded shuffle left FIFO order"
    );
    let mut sorted = mid.clone();
    sorted.sort();
    assert_eq!(sorted, (0..20).collect::<Vec<_>>());
}

/// Schedules a chain: on message n, cancels the event it stored and schedules n+1.
struct Canceller {
    victim: Option<kairos::kernel::Handle>,
}
impl Component<u32, Vec<(SimTime, u32)>> for Canceller {
    fn name(&self) -> &str {
        "canceller"
    }
    fn handle(
        &mut self,
        msg: u32,
        ctx: &mut Context<'_, u32, Vec<(SimTime, u32)>>,
    ) -> HandlerResult {
        let now = ctx.now();
        ctx.world().push((now, msg));
        if msg == 0 {
            // Schedule a victim at +10 and cancel it at once; schedule 1 at +5 which reschedules
            // nothing. The victim must never fire.
            let h = ctx.schedule_in(SimDuration::from_nanos(10), ctx.me(), 666)?;
            self.victim = Some(h);
            ctx.schedule_in(SimDuration::from_nanos(5), ctx.me(), 1)?;
        } else if msg == 1 {
            assert!(ctx.cancel(self.victim.unwrap()));
            assert!(!ctx.cancel(self.victim.unwrap()));
        }
        Ok(())
    }
}

#[test]
fn cancelled_events_never_fire() {
    let mut k = Kernel::new(Vec::new(), TieOrder::Fifo);
    let c = k.add(Box::new(Canceller { victim: None }));
    k.schedule_at(SimTime::ZERO, c, 0).unwrap();
    k.run().unwrap();
    assert_eq!(
        k.world().iter().map(|x| x.1).collect::<Vec<_>>(),
        vec![0, 1]
    );
}

struct Failing;
impl Component<u32, ()> for Failing {
    fn name(&self) -> &str {
        "plant"
    }
    fn handle(&mut self, _: u32, ctx: &mut Context<'_, u32, ()>) -> HandlerResult {
        if ctx.now() >= SimTime::from_nanos(30) {
            return Err("state is NaN".into());
        }
        ctx.schedule_in(SimDuration::from_nanos(10), ctx.me(), 0)?;
        Ok(())
    }
}

#[test]
fn a_failing_handler_stops_the_run_with_time_and_component() {
    let mut k = Kernel::new((), TieOrder::Fifo);
    let c = k.add(Box::new(Failing));
    k.schedule_at(SimTime::ZERO, c, 0).unwrap();
    let e = k.run().unwrap_err();
    assert_eq!(e.time, SimTime::from_nanos(30));
    assert_eq!(e.component, "plant");
    assert!(e.to_string().contains("plant") && e.to_string().contains("NaN"));
    assert!(k.run().is_err(), "a failed kernel stays failed");
}

#[test]
fn scheduling_in_the_past_or_to_nobody_is_an_error() {
    let mut k = Kernel::new(Vec::new(), TieOrder::Fifo);
    let r = k.add(Box::new(Recorder));
    k.schedule_at(SimTime::from_nanos(100), r, 1).unwrap();
    k.run_until(SimTime::from_nanos(200)).unwrap();
    assert_eq!(k.now(), SimTime::from_nanos(200));
    assert!(matches!(
        k.schedule_at(SimTime::from_nanos(50), r, 2),
        Err(ScheduleError::InThePast { .. })
    ));
    assert!(matches!(
        k.schedule_at(SimTime::from_nanos(300), ComponentId(7), 2),
        Err(ScheduleError::NoSuchComponent(_))
    ));
}

#[test]
fn run_until_leaves_later_events_pending() {
    let mut k = Kernel::new(Vec::new(), TieOrder::Fifo);
    let r = k.add(Box::new(Recorder));
    for t in [10, 20, 30] {
        k.schedule_at(SimTime::from_nanos(t), r, t as u32).unwrap();
    }
    assert_eq!(
        k.run_until(SimTime::from_nanos(20)).unwrap(),
        StopReason::EndTime
    );
    assert_eq!(k.world().len(), 2, "an event exactly at the end time fires");
    assert_eq!(k.pending(), 1);
}

#[test]
fn the_tracer_sees_every_event() {
    let seen = Rc::new(RefCell::new(Vec::new()));
    let mut k = Kernel::new(Vec::new(), TieOrder::Fifo);
    let r = k.add(Box::new(Recorder));
    let s2 = seen.clone();
    k.set_tracer(move |t, id, name, m: &u32| s2.borrow_mut().push((t, id, name.to_string(), *m)));
    for i in 0..4 {
        k.schedule_at(SimTime::from_nanos(i * 3), r, i as u32)
            .unwrap();
    }
    k.run().unwrap();
    let seen = seen.borrow();
    assert_eq!(seen.len(), 4);
    assert!(seen.iter().all(|x| x.1 == r && x.2 == "recorder"));
}

#[derive(Debug, Clone)]
enum Op {
    Schedule(u64),
    Cancel(prop::sample::Index),
    Reschedule(prop::sample::Index, u64),
    /// Cancels one of the live entries.
    CancelLive(prop::sample::Index),
    /// Reschedules one of the live entries.
    RescheduleLive(prop::sample::Index, u64),
    Pop,
    /// Posts (no handle) at an instant.
    Post(u64),
    /// Posts at the instant of the last pop (the kernel's use: a delivery "now").
    PostNow,
}

/// Short sequences over few instants (many ties, cancels of already-fired entries).
fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        4 => (0u64..50).prop_map(Op::Schedule),
        2 => any::<prop::sample::Index>().prop_map(Op::Cancel),
        1 => (any::<prop::sample::Index>(), 0u64..50).prop_map(|(i, t)| Op::Reschedule(i, t)),
        3 => Just(Op::Pop),
        1 => (0u64..50).prop_map(Op::Post),
        2 => Just(Op::PostNow),
    ]
}

/// Long sequences dominated by cancels and reschedules of live entries: per 12 operations the
/// live entries grow by about 1 and the stale heap entries by 7, so the queue's compaction
/// threshold (more than 1024 stale, and twice the live entries) is crossed every ~1 800
/// operations, with a few hundred live entries left to rebuild the heap from.
fn churn_op() -> impl Strategy<Value = Op> {
    prop_oneof![
        4 => (0u64..1_000).prop_map(Op::Schedule),
        2 => any::<prop::sample::Index>().prop_map(Op::CancelLive),
        5 => (any::<prop::sample::Index>(), 0u64..1_000).prop_map(|(i, t)| Op::RescheduleLive(i, t)),
        1 => Just(Op::Pop),
        1 => Just(Op::PostNow),
    ]
}

/// SplitMix64's output function (Steele, Lea & Flood, "Fast splittable pseudorandom number
/// generators", OOPSLA 2014; constants of Vigna's `splitmix64.c`), written out independently
/// of the kernel's copy.
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Runs `ops` on an `EventQueue` and on a model, a vector of live (time, tie key, id) sorted
/// on demand, where the tie key of the n-th insertion (a reschedule counts) is n under
/// `TieOrder::Fifo` and `splitmix64(n ^ splitmix64(seed))` under `TieOrder::Shuffled(seed)`,
/// as `kernel::queue` documents. A post takes a tie key as a schedule does, but has no handle
/// (its id is `POSTED + n`, never cancelled or rescheduled). Every pop, every length and the
/// final drain must agree.
fn check_against_model(order: TieOrder, ops: Vec<Op>) -> Result<(), TestCaseError> {
    let tie_key = |n: u64| match order {
        TieOrder::Fifo => n,
        TieOrder::Shuffled(seed) => splitmix64(n ^ splitmix64(seed)),
    };
    let mut q = EventQueue::new(order);
    let mut handles = Vec::new();
    let mut model: Vec<(u64, u64, usize)> = Vec::new();
    let mut seq = 0u64;
    const POSTED: usize = 1 << 40;
    let mut posts = 0usize;
    let mut last_pop = 0u64;
    for o in ops {
        // Which handle a cancel or reschedule names: any handle ever issued (fired and cancelled
        // ones included), or for the `*Live` variants one of the live entries.
        let pick_any =
            |i: prop::sample::Index| (!handles.is_empty()).then(|| i.index(handles.len()));
        let pick_live = |i: prop::sample::Index| {
            (!model.is_empty())
                .then(|| model[i.index(model.len())].2)
                .filter(|id| *id < POSTED)
        };
        match o {
            Op::Schedule(t) => {
                let id = handles.len();
                handles.push(q.schedule(SimTime::from_nanos(t), id));
                model.push((t, tie_key(seq), id));
                seq += 1;
            }
            Op::Cancel(_) | Op::CancelLive(_) => {
                let target = match o {
                    Op::Cancel(i) => pick_any(i),
                    Op::CancelLive(i) => pick_live(i),
                    _ => unreachable!(),
                };
                let Some(i) = target else { continue };
                let got = q.cancel(handles[i]);
                let pos = model.iter().position(|m| m.2 == i);
                prop_assert_eq!(got, pos.map(|_| i));
                if let Some(p) = pos {
                    model.remove(p);
                }
                prop_assert!(!q.is_pending(handles[i]));
            }
            Op::Reschedule(_, t) | Op::RescheduleLive(_, t) => {
                let target = match o {
                    Op::Reschedule(i, _) => pick_any(i),
                    Op::RescheduleLive(i, _) => pick_live(i),
                    _ => unreachable!(),
                };
                let Some(i) = target else { continue };
                let ok = q.reschedule(handles[i], SimTime::from_nanos(t));
                let pos = model.iter().position(|m| m.2 == i);
                prop_assert_eq!(ok, pos.is_some());
                if let Some(p) = pos {
                    model[p] = (t, tie_key(seq), i);
                    seq += 1;
                    prop_assert_eq!(q.time_of(handles[i]), Some(SimTime::from_nanos(t)));
                }
            }
            Op::Post(_) | Op::PostNow => {
                let t = match o {
                    Op::Post(t) => t,
                    _ => last_pop,
                };
                q.post(SimTime::from_nanos(t), POSTED + posts);
                model.push((t, tie_key(seq), POSTED + posts));
                posts += 1;
                seq += 1;
            }
            Op::Pop => {
                model.sort();
                let expect = (!model.is_empty()).then(|| model.remove(0));
                if let Some(m) = expect {
                    last_pop = m.0;
                }
                prop_assert_eq!(q.peek_time().map(|t| t.as_nanos()), expect.map(|m| m.0));
                let got = q.pop();
                prop_assert_eq!(
                    got.map(|(t, id)| (t.as_nanos(), id)),
                    expect.map(|m| (m.0, m.2))
                );
            }
        }
        prop_assert_eq!(q.len(), model.len());
    }
    model.sort();
    let rest: Vec<usize> = std::iter::from_fn(|| q.pop()).map(|x| x.1).collect();
    prop_assert_eq!(rest, model.iter().map(|m| m.2).collect::<Vec<_>>());
    prop_assert!(q.is_empty());
    Ok(())
}

proptest! {
    #[test]
    fn queue_matches_a_sorted_vector_model(ops in prop::collection::vec(op(), 1..300)) {
        check_against_model(TieOrder::Fifo, ops)?;
    }

    #[test]
    fn shuffled_queue_matches_a_model_keyed_by_splitmix64(
        seed in any::<u64>(),
        ops in prop::collection::vec(op(), 1..300),
    ) {
        check_against_model(TieOrder::Shuffled(seed), ops)?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn queue_matches_the_model_through_compactions(
        ops in prop::collection::vec(churn_op(), 3_000..6_000),
    ) {
        check_against_model(TieOrder::Fifo, ops)?;
    }
}

/// Records `quiet_until` as seen by each handler (after sending itself a message on `1`).
struct Looker;
impl Component<u32, Vec<(u32, SimTime)>> for Looker {
    fn name(&self) -> &str {
        "looker"
    }
    fn handle(
        &mut self,
        msg: u32,
        ctx: &mut Context<'_, u32, Vec<(u32, SimTime)>>,
    ) -> HandlerResult {
        if msg == 1 {
            ctx.send(ctx.me(), 2)?;
        }
        let q = ctx.quiet_until();
        ctx.world().push((msg, q));
        Ok(())
    }
}

#[test]
fn quiet_until_is_the_next_pending_event_or_just_past_the_horizon() {
    let ms = |x: u64| SimTime::from_nanos(x * 1_000_000);
    let run = |horizon: Option<SimTime>| {
        let mut k = Kernel::new(Vec::new(), TieOrder::Fifo);
        let id = k.add(Box::new(Looker));
        for (t, m) in [(1, 0), (1, 5), (4, 1), (9, 0)] {
            k.schedule_at(ms(t), id, m).unwrap();
        }
        if let Some(h) = horizon {
            k.set_horizon(h);
        }
        // Two slices, as a progress bar cuts a run.
        k.run_until(ms(6)).unwrap();
        k.run_until(ms(20)).unwrap();
        k.into_world()
    };
    let past = |t: SimTime| SimTime::from_nanos(t.as_nanos() + 1);
    assert_eq!(
        run(None),
        vec![
            (0, ms(1)), // the other event at 1 ms is pending
            (5, ms(4)),
            (1, ms(4)),       // it sent itself a message now
            (2, past(ms(6))), // nothing left before the slice's end
            (0, past(ms(20))),
        ]
    );
    assert_eq!(
        run(Some(ms(20))),
        vec![
            (0, ms(1)),
            (5, ms(4)),
            (1, ms(4)),
            (2, ms(9)), // the horizon, not the slice, bounds the lookahead
            (0, past(ms(20))),
        ]
    );
}
