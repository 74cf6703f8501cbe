//! The event kernel: time, events and handlers — nothing else.
//!
//! A [`Kernel`] owns a pending-event set ([`queue::EventQueue`]), a list of components
//! (handlers, addressed by [`ComponentId`]) and a *world* value `W` that every handler may read
//! and write (the glue puts the continuous subsystem there). Events carry a message of the
//! caller's type `M`; the kernel never looks inside.
//!
//! # Ordering guarantee (the determinism contract)
//! Events fire in increasing time; events at the same instant fire in the order in which they
//! were scheduled (a stable sequence number; a reschedule counts as a new scheduling). This holds
//! whatever the number of threads of the process, since a kernel runs on one thread. With
//! [`TieOrder::Shuffled`], simultaneous events fire in a seeded pseudo-random order instead, so a
//! user can check that a result does not hinge on tie order (`kairos run --shuffle-ties SEED`).
//! The kernel counts every event that fires at the same instant as the previous one
//! ([`RunStats::same_time_ties`]).
//!
//! # Errors
//! Scheduling in the past is an error ([`ScheduleError::InThePast`]), never a silent reorder.
//! A handler that fails stops the run: [`Kernel::run_until`] returns a [`SimError`] that names
//! the simulated time and the component; the kernel is then stopped and later calls return the
//! same error.
//!
//! ```
//! use kairos::kernel::{Component, Context, HandlerResult, Kernel, TieOrder};
//! use kairos::time::{SimDuration, SimTime};
//!
//! struct Ticker { period: SimDuration }
//! impl Component<(), u32> for Ticker {
//!     fn name(&self) -> &str { "ticker" }
//!     fn handle(&mut self, _msg: (), ctx: &mut Context<'_, (), u32>) -> HandlerResult {
//!         *ctx.world() += 1;
//!         ctx.schedule_in(self.period, ctx.me(), ())?;
//!         Ok(())
//!     }
//! }
//! let mut k = Kernel::new(0u32, TieOrder::Fifo);
//! let id = k.add(Box::new(Ticker { period: SimDuration::from_millis(10) }));
//! k.schedule_at(SimTime::ZERO, id, ()).unwrap();
//! k.run_until(SimTime::from_nanos(95_000_000)).unwrap();
//! assert_eq!(*k.world(), 10); // t = 0, 10, ..., 90 ms
//! ```

pub mod queue;

pub use queue::{EventQueue, Handle, TieOrder};

use crate::time::{SimDuration, SimTime};

/// Addresses a component of a kernel (its index in order of [`Kernel::add`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ComponentId(pub u32);

/// What a handler returns: `Err` stops the run.
pub type HandlerResult = Result<(), Box<dyn std::error::Error + Send + Sync>>;

/// An event handler.
pub trait Component<M, W> {
    /// A stable name, used in errors and traces.
    fn name(&self) -> &str;
    /// Handles one message delivered at `ctx.now()`.
    fn handle(&mut self, msg: M, ctx: &mut Context<'_, M, W>) -> HandlerResult;
}

/// Why an event could not be scheduled.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ScheduleError {
    /// The requested instant is earlier than the current time; nothing was scheduled.
    #[error("cannot schedule at {at}: it is before the current time {now}; nothing was scheduled")]
    InThePast {
        /// Requested instant.
        at: SimTime,
        /// Current time.
        now: SimTime,
    },
    /// The target component does not exist; nothing was scheduled.
    #[error("no component with id {0:?}; nothing was scheduled")]
    NoSuchComponent(ComponentId),
    /// The requested instant overflows simulated time.
    #[error("instant overflows simulated time; nothing was scheduled")]
    Overflow,
}

/// A failed run: which component failed, when, and why. Fatal: the kernel is stopped.
#[derive(Debug, thiserror::Error)]
#[error("simulation failed at t = {time} in component '{component}': {source}")]
pub struct SimError {
    /// Simulated time of the failing event.
    pub time: SimTime,
    /// Name of the component whose handler failed.
    pub component: String,
    /// The handler's error.
    pub source: Box<dyn std::error::Error + Send + Sync>,
}

/// Why [`Kernel::run_until`] returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// The end time was reached (events after it stay pending).
    EndTime,
    /// No event was pending.
    QueueEmpty,
    /// A handler called [`Context::stop`].
    Stopped,
}

/// Counters of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct RunStats {
    /// Events delivered to handlers.
    pub events: u64,
    /// Events that fired at the same instant as the event before them.
    pub same_time_ties: u64,
}

struct Pending<M> {
    target: ComponentId,
    msg: M,
}

type Tracer<M> = Box<dyn FnMut(SimTime, ComponentId, &str, &M)>;

/// The simulator core; see the module documentation.
pub struct Kernel<M, W> {
    queue: EventQueue<Pending<M>>,
    components: Vec<Option<Box<dyn Component<M, W>>>>,
    names: Vec<String>,
    world: W,
    now: SimTime,
    last_fired: Option<SimTime>,
    stats: RunStats,
    tracer: Option<Tracer<M>>,
    stop_requested: bool,
    failed: Option<(SimTime, String, String)>,
    horizon: Option<SimTime>,
}

/// What a handler sees: the time, its own id, the event set and the world.
pub struct Context<'a, M, W> {
    now: SimTime,
    me: ComponentId,
    n_components: usize,
    queue: &'a mut EventQueue<Pending<M>>,
    world: &'a mut W,
    stop: &'a mut bool,
    /// How far a component may look ahead: the kernel's horizon, else the `end` of the
    /// `run_until` that delivers this event.
    end: SimTime,
}

fn schedule_checked<M>(
    queue: &mut EventQueue<Pending<M>>,
    n_components: usize,
    now: SimTime,
    at: SimTime,
    target: ComponentId,
    msg: M,
) -> Result<Handle, ScheduleError> {
    if at < now {
        return Err(ScheduleError::InThePast { at, now });
    }
    if target.0 as usize >= n_components {
        return Err(ScheduleError::NoSuchComponent(target));
    }
    Ok(queue.schedule(at, Pending { target, msg }))
}

impl<M, W> Context<'_, M, W> {
    /// The current simulated time.
    pub fn now(&self) -> SimTime {
        self.now
    }
    /// The id of the component being run.
    pub fn me(&self) -> ComponentId {
        self.me
    }
    /// The shared world (e.g. the continuous subsystem).
    pub fn world(&mut self) -> &mut W {
        self.world
    }
    /// Schedules `msg` for `target` at `at` (>= now).
    pub fn schedule_at(
        &mut self,
        at: SimTime,
        target: ComponentId,
        msg: M,
    ) -> Result<Handle, ScheduleError> {
        schedule_checked(self.queue, self.n_components, self.now, at, target, msg)
    }
    /// Schedules `msg` for `target` after `delay`.
    pub fn schedule_in(
        &mut self,
        delay: SimDuration,
        target: ComponentId,
        msg: M,
    ) -> Result<Handle, ScheduleError> {
        let at = self.now.checked_add(delay).ok_or(ScheduleError::Overflow)?;
        self.schedule_at(at, target, msg)
    }
    /// Sends `msg` to `target` now (it fires after the events already pending at this instant).
    pub fn send(&mut self, target: ComponentId, msg: M) -> Result<Handle, ScheduleError> {
        self.schedule_at(self.now, target, msg)
    }
    /// Sends `msg` to `target` now, as [`Context::send`] does (it fires at the same place in
    /// the order), but without a handle: it cannot be cancelled, and it skips the pending-event
    /// heap ([`EventQueue::post`]).
    pub fn post(&mut self, target: ComponentId, msg: M) -> Result<(), ScheduleError> {
        if target.0 as usize >= self.n_components {
            return Err(ScheduleError::NoSuchComponent(target));
        }
        self.queue.post(self.now, Pending { target, msg });
        Ok(())
    }
    /// Cancels a pending event; `false` if it already fired or was cancelled.
    pub fn cancel(&mut self, h: Handle) -> bool {
        self.queue.cancel(h).is_some()
    }
    /// Moves a pending event to `at` (>= now); `Ok(false)` if it is no longer pending.
    pub fn reschedule(&mut self, h: Handle, at: SimTime) -> Result<bool, ScheduleError> {
        if at < self.now {
            return Err(ScheduleError::InThePast { at, now: self.now });
        }
        Ok(self.queue.reschedule(h, at))
    }
    /// The instant of a pending event.
    pub fn time_of(&self, h: Handle) -> Option<SimTime> {
        self.queue.time_of(h)
    }
    /// Ends the run after this handler returns.
    pub fn stop(&mut self) {
        *self.stop = true;
    }
    /// The instant before which no other event fires: the earliest pending event (this
    /// instant, if events are pending now, including those this handler sent), else just after
    /// the kernel's horizon ([`Kernel::set_horizon`]; without one, the `end` of this call of
    /// [`Kernel::run_until`]). A component may advance a model
    /// of its own up to (excluding) this instant without a kernel event per step: nothing
    /// else can observe or change the world in between, so the order of events is the same
    /// (lookahead, as in conservative parallel simulation).
    pub fn quiet_until(&mut self) -> SimTime {
        let next = self.queue.peek_time().unwrap_or(SimTime::MAX);
        let after_end = SimTime::from_nanos(self.end.as_nanos().saturating_add(1));
        next.min(after_end)
    }
}

#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct Replayed(String);

impl<M, W> Kernel<M, W> {
    /// A kernel at t = 0 with no components.
    pub fn new(world: W, order: TieOrder) -> Self {
        Kernel {
            queue: EventQueue::new(order),
            components: Vec::new(),
            names: Vec::new(),
            world,
            now: SimTime::ZERO,
            last_fired: None,
            stats: RunStats::default(),
            tracer: None,
            stop_requested: false,
            failed: None,
            horizon: None,
        }
    }

    /// Adds a component and returns its id.
    pub fn add(&mut self, c: Box<dyn Component<M, W>>) -> ComponentId {
        self.names.push(c.name().to_string());
        self.components.push(Some(c));
        ComponentId((self.components.len() - 1) as u32)
    }

    /// The name of a component.
    pub fn name_of(&self, id: ComponentId) -> Option<&str> {
        self.names.get(id.0 as usize).map(String::as_str)
    }

    /// Schedules `msg` for `target` at `at` (>= now).
    pub fn schedule_at(
        &mut self,
        at: SimTime,
        target: ComponentId,
        msg: M,
    ) -> Result<Handle, ScheduleError> {
        schedule_checked(
            &mut self.queue,
            self.components.len(),
            self.now,
            at,
            target,
            msg,
        )
    }

    /// Cancels a pending event; `false` if it already fired or was cancelled.
    pub fn cancel(&mut self, h: Handle) -> bool {
        self.queue.cancel(h).is_some()
    }

    /// Installs a hook that sees every event (time, target, target name, message) just before
    /// it is delivered. Outputs use it; the kernel does not know what they record.
    pub fn set_tracer(&mut self, t: impl FnMut(SimTime, ComponentId, &str, &M) + 'static) {
        self.tracer = Some(Box::new(t));
    }

    /// The current simulated time.
    pub fn now(&self) -> SimTime {
        self.now
    }
    /// The shared world.
    pub fn world(&self) -> &W {
        &self.world
    }
    /// The shared world, mutably.
    pub fn world_mut(&mut self) -> &mut W {
        &mut self.world
    }
    /// Gives the world back.
    pub fn into_world(self) -> W {
        self.world
    }
    /// Counters so far.
    pub fn stats(&self) -> RunStats {
        self.stats
    }
    /// Declares that the run will not go past `end` (inclusive): [`Context::quiet_until`] is
    /// then bounded by it rather than by each [`Kernel::run_until`]'s end, so a run cut into
    /// slices (for a progress bar) sees the same events as one `run_until(end)`.
    pub fn set_horizon(&mut self, end: SimTime) {
        self.horizon = Some(end);
    }
    /// Number of pending events.
    pub fn pending(&self) -> usize {
        self.queue.len()
    }

    /// Delivers every event with time <= `end`, in order, then sets the time to `end` (unless a
    /// handler stopped the run, or `end` is [`SimTime::MAX`], in which case the time stays at the
    /// last event). Returns why it stopped.
    pub fn run_until(&mut self, end: SimTime) -> Result<StopReason, SimError> {
        if let Some((time, component, msg)) = &self.failed {
            return Err(SimError {
                time: *time,
                component: component.clone(),
                source: Box::new(Replayed(format!("(kernel already stopped) {msg}"))),
            });
        }
        self.stop_requested = false;
        loop {
            let Some(t) = self.queue.peek_time() else {
                if end != SimTime::MAX {
                    self.now = self.now.max(end);
                }
                return Ok(StopReason::QueueEmpty);
            };
            if t > end {
                self.now = self.now.max(end);
                return Ok(StopReason::EndTime);
            }
            let (t, Pending { target, msg }) = self.queue.pop().expect("peeked");
            self.now = t;
            if self.last_fired == Some(t) {
                self.stats.same_time_ties += 1;
            }
            self.last_fired = Some(t);
            self.stats.events += 1;
            let idx = target.0 as usize;
            if let Some(tr) = self.tracer.as_mut() {
                tr(t, target, &self.names[idx], &msg);
            }
            let mut comp = self.components[idx]
                .take()
                .expect("a component is never re-entered");
            let mut ctx = Context {
                now: t,
                me: target,
                n_components: self.components.len(),
                queue: &mut self.queue,
                world: &mut self.world,
                stop: &mut self.stop_requested,
                end: self.horizon.unwrap_or(end),
            };
            let result = comp.handle(msg, &mut ctx);
            self.components[idx] = Some(comp);
            if let Err(source) = result {
                let component = self.names[idx].clone();
                self.failed = Some((t, component.clone(), source.to_string()));
                return Err(SimError {
                    time: t,
                    component,
                    source,
                });
            }
            if self.stop_requested {
                return Ok(StopReason::Stopped);
            }
        }
    }

    /// Runs until the queue is empty or a handler stops the run.
    pub fn run(&mut self) -> Result<StopReason, SimError> {
        self.run_until(SimTime::MAX)
    }
}
