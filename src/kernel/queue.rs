//! The pending-event set: a binary min-heap keyed by (time, tie key) with lazy cancellation.
//!
//! - `schedule` is O(log n) worst case and O(1) on average for a random insertion time.
//! - `pop` is O(log n) amortised (cancelled or rescheduled entries are skipped when they reach
//!   the top, so each heap entry is removed at most once). A pop leaves the root *vacant*; the
//!   next insertion (usually made by the handler of the popped event) fills it with a single
//!   sift, so a pop followed by a schedule (the "hold" step of every event-driven model) costs
//!   one sift instead of two. If a pop or peek comes first, the vacancy is removed then.
//! - `cancel` is O(1) amortised: it frees the slot and leaves the heap entry to be skipped
//!   later. When stale entries outnumber live ones by more than 2:1 (and at least 1024), the heap
//!   is compacted in O(n), so memory stays proportional to the live entries even when timers are
//!   cancelled far more often than they fire (an 802.11 backoff freezes at every busy medium).
//! - `reschedule` is O(log n): it inserts a new heap entry and invalidates the old one; the
//!   handle stays valid.
//! - Ties: entries with equal time pop in increasing tie key. In [`TieOrder::Fifo`] the tie key is
//!   the insertion sequence number n (a `reschedule` counts as a new insertion), so simultaneous
//!   events fire in the order they were scheduled. In [`TieOrder::Shuffled`]`(seed)` the key is
//!   `mix64(n ^ mix64(seed))` with `mix64` SplitMix64's output function, a bijection: a seeded,
//!   reproducible random order among simultaneous events, for auditing that results do not
//!   hinge on tie order. Neither order depends on the heap's internal layout: the (time, key)
//!   pairs are distinct, so the pop sequence is fully determined by the operations.
//! - `post` adds an entry without a handle (it cannot be cancelled or moved). Under
//!   [`TieOrder::Fifo`], entries posted at one instant go to a FIFO *lane* beside the heap
//!   instead of into it: their tie keys are consecutive sequence numbers, so the lane is
//!   already in key order and its front competes with the heap's root by rank alone. An entry
//!   therefore pops exactly where `schedule` would have put it (same key, same rank); it only
//!   skips the heap's sifts and the slot bookkeeping. This is the network driver's delivery of
//!   a poll's outcomes "now", two thirds of the events of a many-loop run on an ideal link.
//!   A post at another instant than the lane's (or any post under `Shuffled`) is a `schedule`.
//! - Any instant may be scheduled, including one earlier than the last popped (the
//!   [`Kernel`](super::Kernel) forbids that, this structure does not rely on it).
//!
//! # Why this structure
//!
//! Measured with `cargo bench --bench kernel` (hold model, N = 1 000 pending; figures and
//! machine in `docs/performance.md`). The heap is hand-written over a `Vec` of 24-byte entries
//! (`time`, `key`, `slot`, `version`), ordered as one `u128` (`time << 64 | key`), so an ordering
//! test is one wide integer compare; sifts are bottom-up (the vacancy goes down along the smaller
//! child, one compare per level, then the new entry moves up, usually a step or two because new
//! events belong near the bottom). This executes 356 instructions per hold step against 453 for
//! the previous `std::collections::BinaryHeap` of the same entries with a pop and a push (-21 %),
//! and about as many as a bare `BinaryHeap<Reverse<(u64, u64)>>` with no payload, handles or
//! cancellation (351). The `priority-queue` crate needs 1 157 and has no stable order for equal
//! priorities. Not chosen: a 4-ary heap (slower here); a monotone radix heap (it requires that no
//! insertion precede the last pop, which this API allows, and it would still need the tie key
//! within a time bucket); a calendar or ladder queue (its speed depends on tuning the bucket
//! width to the event-time distribution, and the binary heap already meets the 10 M hold
//! steps/s target at N = 1 000).

use crate::time::SimTime;
use std::collections::VecDeque;

/// How simultaneous events are ordered.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum TieOrder {
    /// In insertion order (the default, and the determinism contract).
    #[default]
    Fifo,
    /// In a seeded pseudo-random order (`--shuffle-ties SEED`).
    Shuffled(u64),
}

/// Names a scheduled entry; stays valid across `reschedule` until the entry fires or is
/// cancelled. Dropping a handle does not cancel anything.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Handle {
    slot: u32,
    generation: u32,
}

struct Slot<T> {
    generation: u32,
    version: u32,
    time: SimTime,
    payload: Option<T>,
}

/// A heap entry: 24 bytes, ordered by `rank()` alone.
#[derive(Clone, Copy, Debug)]
struct Entry {
    time_ns: u64,
    key: u64,
    slot: u32,
    version: u32,
}

impl Entry {
    /// (time, tie key) as one integer, so that an ordering test is a single 128-bit compare
    /// (two machine instructions, no branch) rather than a lexicographic pair compare.
    #[inline(always)]
    fn rank(&self) -> u128 {
        ((self.time_ns as u128) << 64) | self.key as u128
    }
}

/// Moves `e` up from the vacant position `pos` until its parent ranks no higher, stopping at
/// `root`; writes `e` into the final position.
#[inline(always)]
fn sift_up(h: &mut [Entry], root: usize, mut pos: usize, e: Entry) {
    let r = e.rank();
    while pos > root {
        let parent = (pos - 1) / 2;
        if h[parent].rank() <= r {
            break;
        }
        h[pos] = h[parent];
        pos = parent;
    }
    h[pos] = e;
}

/// Fills the vacant position `root` with `e`, bottom-up (Wegener's "bottom-up heapsort"
/// sift, as in `std`'s `BinaryHeap::pop`): the vacancy goes down to a leaf along the smaller
/// child (one compare per level), then `e` sifts up from there. New events in a simulation
/// usually belong near the bottom, so the second phase is short.
#[inline(always)]
fn sift_down(h: &mut [Entry], root: usize, e: Entry) {
    let n = h.len();
    let mut pos = root;
    let mut child = 2 * pos + 1;
    while child + 1 < n {
        let c = child + usize::from(h[child + 1].rank() < h[child].rank());
        h[pos] = h[c];
        pos = c;
        child = 2 * pos + 1;
    }
    if child < n {
        h[pos] = h[child];
        pos = child;
    }
    sift_up(h, root, pos, e);
}

/// SplitMix64's finaliser: a bijection on u64, so shuffled tie keys never collide.
pub(crate) fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A set of pending entries of type `T`, each at an instant.
pub struct EventQueue<T> {
    /// Binary min-heap on `Entry::rank`, root at index 0.
    heap: Vec<Entry>,
    /// `heap[0]` was popped but not yet removed: the next insertion takes its place.
    vacant_root: bool,
    slots: Vec<Slot<T>>,
    free: Vec<u32>,
    seq: u64,
    live: usize,
    /// Exactly the number of heap entries (other than a vacant root) that are not current.
    stale: usize,
    order: TieOrder,
    /// `mix64(seed)` under `TieOrder::Shuffled(seed)`, computed once.
    salt: u64,
    /// Posted entries at `lane_time`, in increasing tie key ([`EventQueue::post`]).
    lane: VecDeque<(u64, T)>,
    lane_time: SimTime,
}

impl<T> Default for EventQueue<T> {
    fn default() -> Self {
        Self::new(TieOrder::Fifo)
    }
}

impl<T> EventQueue<T> {
    /// An empty queue with the given tie order.
    pub fn new(order: TieOrder) -> Self {
        EventQueue {
            heap: Vec::new(),
            vacant_root: false,
            slots: Vec::new(),
            free: Vec::new(),
            seq: 0,
            live: 0,
            stale: 0,
            order,
            salt: match order {
                TieOrder::Fifo => 0,
                TieOrder::Shuffled(seed) => mix64(seed),
            },
            lane: VecDeque::new(),
            lane_time: SimTime::ZERO,
        }
    }

    #[inline]
    fn next_key(&mut self) -> u64 {
        let s = self.seq;
        self.seq += 1;
        match self.order {
            TieOrder::Fifo => s,
            TieOrder::Shuffled(_) => mix64(s ^ self.salt),
        }
    }

    /// Number of live (not cancelled, not yet popped) entries.
    pub fn len(&self) -> usize {
        self.live
    }

    /// `true` when no live entry is pending.
    pub fn is_empty(&self) -> bool {
        self.live == 0
    }

    /// Adds `e` to the heap, into the vacant root if there is one (one sift instead of the
    /// removal's sift plus the insertion's).
    #[inline]
    fn insert(&mut self, e: Entry) {
        if self.vacant_root {
            self.vacant_root = false;
            sift_down(&mut self.heap, 0, e);
        } else {
            let pos = self.heap.len();
            self.heap.push(e);
            sift_up(&mut self.heap, 0, pos, e);
        }
    }

    /// Removes the root entry from the heap.
    fn remove_root(&mut self) {
        if let Some(last) = self.heap.pop()
            && !self.heap.is_empty()
        {
            sift_down(&mut self.heap, 0, last);
        }
    }

    /// Removes a vacant root, so that `heap[0]` (if any) is a real entry.
    #[inline]
    fn settle(&mut self) {
        if self.vacant_root {
            self.vacant_root = false;
            self.remove_root();
        }
    }

    /// Schedules `payload` at `time`.
    pub fn schedule(&mut self, time: SimTime, payload: T) -> Handle {
        let key = self.next_key();
        let slot = match self.free.pop() {
            Some(i) => {
                let s = &mut self.slots[i as usize];
                s.version = s.version.wrapping_add(1);
                s.time = time;
                s.payload = Some(payload);
                i
            }
            None => {
                self.slots.push(Slot {
                    generation: 0,
                    version: 0,
                    time,
                    payload: Some(payload),
                });
                (self.slots.len() - 1) as u32
            }
        };
        let s = &self.slots[slot as usize];
        let (version, generation) = (s.version, s.generation);
        self.insert(Entry {
            time_ns: time.0,
            key,
            slot,
            version,
        });
        self.live += 1;
        Handle { slot, generation }
    }

    /// Adds `payload` at `time` without a handle: it pops exactly where [`EventQueue::schedule`]
    /// would have put it (the same tie key is taken), but cannot be cancelled or moved. Under
    /// [`TieOrder::Fifo`] posts at one instant skip the heap (see the module documentation).
    pub fn post(&mut self, time: SimTime, payload: T) {
        if self.order == TieOrder::Fifo && (self.lane.is_empty() || self.lane_time == time) {
            let key = self.next_key();
            self.lane_time = time;
            self.lane.push_back((key, payload));
            self.live += 1;
        } else {
            self.schedule(time, payload);
        }
    }

    /// Whether the lane's front ranks before the heap's root (call after `settle_top`).
    #[inline]
    fn lane_first(&self) -> bool {
        match (self.lane.front(), self.heap.first()) {
            (None, _) => false,
            (Some(_), None) => true,
            (Some((key, _)), Some(top)) => {
                (((self.lane_time.as_nanos() as u128) << 64) | *key as u128) < top.rank()
            }
        }
    }

    fn live_slot(&self, h: Handle) -> Option<&Slot<T>> {
        self.slots
            .get(h.slot as usize)
            .filter(|s| s.generation == h.generation && s.payload.is_some())
    }

    /// `true` if the entry named by `h` is still pending.
    pub fn is_pending(&self, h: Handle) -> bool {
        self.live_slot(h).is_some()
    }

    /// The instant of a pending entry.
    pub fn time_of(&self, h: Handle) -> Option<SimTime> {
        self.live_slot(h).map(|s| s.time)
    }

    #[inline]
    fn release(&mut self, slot: u32) -> Option<T> {
        let s = &mut self.slots[slot as usize];
        let p = s.payload.take();
        s.generation = s.generation.wrapping_add(1);
        self.free.push(slot);
        self.live -= 1;
        p
    }

    /// Cancels a pending entry and returns its payload; `None` if it already fired or was
    /// cancelled (cancelling twice is harmless).
    pub fn cancel(&mut self, h: Handle) -> Option<T> {
        self.live_slot(h)?;
        let p = self.release(h.slot);
        self.note_stale();
        p
    }

    #[inline]
    fn note_stale(&mut self) {
        self.stale += 1;
        if self.stale > 1024 && self.stale > 2 * self.live {
            self.compact();
        }
    }

    /// Drops every stale entry and rebuilds the heap, in O(n).
    #[cold]
    #[inline(never)]
    fn compact(&mut self) {
        self.settle();
        let slots = &self.slots;
        self.heap.retain(|e| {
            let s = &slots[e.slot as usize];
            s.version == e.version && s.payload.is_some()
        });
        // Floyd's heap construction: sift every inner node down, last first.
        for i in (0..self.heap.len() / 2).rev() {
            let e = self.heap[i];
            sift_down(&mut self.heap, i, e);
        }
        self.stale = 0;
    }

    /// Moves a pending entry to `time` (it then ties as if newly inserted). Returns `false` if the
    /// entry is no longer pending.
    pub fn reschedule(&mut self, h: Handle, time: SimTime) -> bool {
        if self.live_slot(h).is_none() {
            return false;
        }
        let key = self.next_key();
        let s = &mut self.slots[h.slot as usize];
        s.version = s.version.wrapping_add(1);
        s.time = time;
        let version = s.version;
        self.insert(Entry {
            time_ns: time.0,
            key,
            slot: h.slot,
            version,
        });
        self.note_stale();
        true
    }

    fn is_current(&self, e: &Entry) -> bool {
        let s = &self.slots[e.slot as usize];
        s.version == e.version && s.payload.is_some()
    }

    /// Makes `heap[0]` the earliest current entry (or empties the heap).
    #[inline]
    fn settle_top(&mut self) {
        self.settle();
        // `stale` counts exactly the stale entries in the heap: with none, the top is current.
        if self.stale == 0 {
            return;
        }
        while let Some(top) = self.heap.first() {
            if self.is_current(top) {
                break;
            }
            self.remove_root();
            self.stale -= 1;
        }
    }

    /// The instant of the earliest pending entry.
    pub fn peek_time(&mut self) -> Option<SimTime> {
        self.settle_top();
        if self.lane_first() {
            return Some(self.lane_time);
        }
        self.heap.first().map(|e| SimTime(e.time_ns))
    }

    /// Removes and returns the earliest pending entry.
    pub fn pop(&mut self) -> Option<(SimTime, T)> {
        self.settle_top();
        if self.lane_first() {
            let (_, p) = self.lane.pop_front().expect("lane_first saw an entry");
            self.live -= 1;
            return Some((self.lane_time, p));
        }
        let e = *self.heap.first()?;
        // The root stays in place, vacant: the next insertion (usually made by the handler of
        // this very event) fills it with one sift, or the next pop or peek removes it.
        self.vacant_root = true;
        let p = self.release(e.slot).expect("current entry has a payload");
        Some((SimTime(e.time_ns), p))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ties_pop_in_insertion_order() {
        let mut q = EventQueue::new(TieOrder::Fifo);
        for i in 0..10 {
            q.schedule(SimTime(5), i);
        }
        q.schedule(SimTime(1), 100);
        let got: Vec<_> = std::iter::from_fn(|| q.pop()).collect();
        assert_eq!(got[0], (SimTime(1), 100));
        assert_eq!(
            got[1..].iter().map(|x| x.1).collect::<Vec<_>>(),
            (0..10).collect::<Vec<_>>()
        );
    }

    #[test]
    fn cancel_and_reschedule() {
        let mut q = EventQueue::new(TieOrder::Fifo);
        let a = q.schedule(SimTime(10), 'a');
        let b = q.schedule(SimTime(20), 'b');
        let c = q.schedule(SimTime(30), 'c');
        assert_eq!(q.cancel(b), Some('b'));
        assert_eq!(q.cancel(b), None);
        assert!(q.reschedule(c, SimTime(5)));
        assert_eq!(q.time_of(c), Some(SimTime(5)));
        assert_eq!(q.len(), 2);
        assert_eq!(q.pop(), Some((SimTime(5), 'c')));
        assert_eq!(q.pop(), Some((SimTime(10), 'a')));
        assert_eq!(q.pop(), None);
        assert!(!q.reschedule(a, SimTime(1)));
        // A stale handle must not touch a reused slot.
        let d = q.schedule(SimTime(1), 'd');
        assert_eq!(q.cancel(a), None);
        assert!(q.is_pending(d));
    }

    #[test]
    fn shuffled_ties_are_a_seeded_permutation() {
        let order = |seed| {
            let mut q = EventQueue::new(TieOrder::Shuffled(seed));
            for i in 0..50 {
                q.schedule(SimTime(7), i);
            }
            std::iter::from_fn(|| q.pop())
                .map(|x| x.1)
                .collect::<Vec<_>>()
        };
        let a = order(1);
        assert_eq!(a, order(1));
        assert_ne!(a, order(2));
        assert_ne!(a, (0..50).collect::<Vec<_>>());
        let mut sorted = a.clone();
        sorted.sort();
        assert_eq!(sorted, (0..50).collect::<Vec<_>>());
    }
}
