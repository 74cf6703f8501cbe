//! Transmissions and their arrivals (clause 16 PHY as the medium sees it): building data
//! frames, starting an attempt, the end of a transmission, per-link losses, and the arrival of
//! a frame's start and end at every station that hears it (reception locks, collisions).

use super::channel_access::{Arming, access_station, arming, settle_station};
use super::*;
use std::rc::Rc;

/// What a frame's correct reception does at the stations it is not addressed to, fixed for
/// the frame's whole walk of arrivals.
#[derive(Clone, Copy, Debug)]
pub(super) struct Others {
    /// The frame's receiver (`None`: broadcast, which every station receives).
    rx: Option<u32>,
    /// The NAV it sets at the others (Duration field, standard mode only).
    nav: Option<SimDuration>,
}

impl WifiNetwork {
    // ----- transmissions ---------------------------------------------------------------------

    pub(super) fn transmit(
        &mut self,
        i: usize,
        now: SimTime,
        mut f: FrameRecord,
        air: SimDuration,
        response: bool,
    ) -> u32 {
        let tx = self.frames.len() as u32;
        f.start = now;
        f.end = now + air;
        let end = f.end;
        let unicast_rx = f.rx;
        // What a correct reception does at a station the frame is not for (`receive`): set
        // the NAV from a unicast frame's Duration field (10.3.2.4).
        let others = Others {
            rx: f.rx,
            nav: (self.cfg.fidelity == Fidelity::Standard && f.rx.is_some() && f.duration_us > 0)
                .then(|| SimDuration::from_micros(f.duration_us as u64)),
        };
        self.frames.push(f);
        let order = self.geo.arrival_order(i as u32);
        let in_range = order.len();
        self.meta.push(TxMeta {
            response,
            ok_receivers: 0,
            in_range,
        });
        let st = &mut self.stations[i];
        st.ca.tx_busy = true;
        st.lock = None;
        st.stats.airtime += air;
        self.push(end, Ev::TxEnd { tx });
        let max_d = order.max_delay();
        let rx_d = unicast_rx
            .filter(|&j| self.geo.hears(i as u32, j))
            .map(|j| self.geo.delay(i as u32, j));
        let cca = self
            .cfg
            .phy
            .cca_busy_delay
            .min(SimDuration::from_nanos(air.as_nanos().saturating_sub(1)));
        let m = order.len();
        if m > 0 {
            let base_seq = self.seq + 1;
            self.seq += 2 * m as u64;
            let a = Arrivals {
                tx,
                from: i as u32,
                others,
                order,
                start: now,
                end,
                cca,
                base_seq,
                pos: 0,
                key: 0,
            };
            let slot = match self.free_arrivals.pop() {
                Some(s) => {
                    self.arrivals[s as usize] = a;
                    s
                }
                None => {
                    self.arrivals.push(a);
                    self.arrivals.len() as u32 - 1
                }
            };
            let (t, q) = self.arrival_key(slot);
            let key = pack(t, q);
            self.arrivals[slot as usize].key = key;
            self.walks.push(slot);
            self.fresh = self.fresh.min(key);
        }
        match self.stations[i].ex {
            Exchange::Broadcast { .. } => self.push(end + max_d, Ev::ExchangeEnd { tx }),
            Exchange::TrueTime { .. } => self.push(
                end + rx_d.unwrap_or(SimDuration::ZERO),
                Ev::ExchangeEnd { tx },
            ),
            _ => {}
        }
        self.update_access(i, now);
        tx
    }

    pub(super) fn data_frame(&mut self, i: usize) -> (FrameRecord, SimDuration) {
        let p = self.stations[i].txop.queue[0];
        let r = &self.packets[p as usize];
        let st = &mut self.stations[i];
        let seq = match st.hol_seq {
            Some(s) => s,
            None => {
                let s = st.txop.take_seq();
                st.hol_seq = Some(s);
                s
            }
        };
        let retry = st.hol_sent;
        st.hol_sent = true;
        let rx = match r.dst {
            Destination::Node(n) => Some(n),
            Destination::Broadcast => None,
        };
        let bytes = r.bytes;
        let (mpdu, short, duration_us) = match self.cfg.fidelity {
            Fidelity::Standard => {
                let dur = if rx.is_some() {
                    phy::duration_field_us(self.phy.sifs + self.ack_airtime())
                } else {
                    0
                };
                (
                    self.mpdu_bytes(bytes),
                    self.cfg.phy.preamble == phy::Preamble::Short,
                    dur,
                )
            }
            Fidelity::Truetime => (bytes, false, 0),
        };
        (
            FrameRecord {
                start: SimTime::ZERO,
                end: SimTime::ZERO,
                kind: FrameKind::Data,
                tx: i as u32,
                rx,
                rate_kbps: self.cfg.phy.data_rate.kbps(),
                short_preamble: short,
                mpdu_bytes: mpdu,
                duration_us,
                seq,
                retry,
                packet: Some(p),
                received: false,
            },
            self.data_airtime(bytes),
        )
    }

    pub(super) fn start_attempt(&mut self, i: usize, now: SimTime) {
        let p = self.stations[i].txop.queue[0];
        let unicast;
        {
            let r = &mut self.packets[p as usize];
            r.attempts += 1;
            r.t_first_attempt.get_or_insert(now);
            unicast = matches!(r.dst, Destination::Node(_));
        }
        let st = &mut self.stations[i];
        st.stats.attempts += 1;
        if unicast {
            st.stats.unicast_attempts += 1;
        }
        let bytes = self.packets[p as usize].bytes;
        let mpdu = self.mpdu_bytes(bytes);
        let use_rts = self.cfg.fidelity == Fidelity::Standard
            && unicast
            && self.cfg.mac.rts_threshold_bytes.is_some_and(|t| mpdu > t);
        if use_rts {
            let Destination::Node(dst) = self.packets[p as usize].dst else {
                return;
            };
            let rts_rate = self.ack_rate(self.cfg.phy.data_rate);
            let cts_air = self.phy.txtime(sizes::CTS, self.ack_rate(rts_rate));
            let nav = self.phy.sifs * 3 + cts_air + self.data_airtime(bytes) + self.ack_airtime();
            let f = FrameRecord {
                start: now,
                end: now,
                kind: FrameKind::Rts,
                tx: i as u32,
                rx: Some(dst),
                rate_kbps: rts_rate.kbps(),
                short_preamble: self.cfg.phy.preamble == phy::Preamble::Short,
                mpdu_bytes: sizes::RTS,
                duration_us: phy::duration_field_us(nav),
                seq: 0,
                retry: false,
                packet: Some(p),
                received: false,
            };
            let air = self.phy.txtime(sizes::RTS, rts_rate);
            self.stations[i].hol_rts = true;
            let tx = self.frames.len() as u32;
            self.stations[i].ex = Exchange::AwaitCts { tx };
            self.transmit(i, now, f, air, false);
        } else {
            let (f, air) = self.data_frame(i);
            let tx = self.frames.len() as u32;
            self.stations[i].ex = match (self.cfg.fidelity, unicast) {
                (_, false) => Exchange::Broadcast { tx },
                (Fidelity::Standard, true) => Exchange::AwaitAck { tx },
                (Fidelity::Truetime, true) => Exchange::TrueTime { tx },
            };
            self.transmit(i, now, f, air, false);
        }
    }

    pub(super) fn on_tx_end(&mut self, tx: u32, now: SimTime) {
        let i = self.frames[tx as usize].tx as usize;
        self.settle(i, now);
        self.stations[i].ca.tx_busy = false;
        self.stations[i].energy_end = now;
        self.update_access(i, now);
        let st = &mut self.stations[i];
        match st.ex {
            Exchange::AwaitAck { tx: t } | Exchange::AwaitCts { tx: t } if t == tx => {
                st.timeout_gen += 1;
                st.timeout_expired = false;
                let generation = st.timeout_gen;
                let at = now + self.cfg.mac.ack_timeout.unwrap_or(self.phy.ack_timeout());
                self.push(
                    at,
                    Ev::Timeout {
                        node: i as u32,
                        generation,
                    },
                );
            }
            _ => {}
        }
    }

    /// Instant and sequence number of the next arrival of `slot`.
    #[inline(always)]
    pub(super) fn arrival_key(&self, slot: u32) -> (SimTime, u64) {
        let a = &self.arrivals[slot as usize];
        let m = a.order.len();
        if a.pos < m {
            let (_, d, k) = a.order.get(a.pos);
            (a.start + d + a.cca, a.base_seq + 2 * k as u64)
        } else {
            let (_, d, k) = a.order.get(a.pos - m);
            (a.end + d, a.base_seq + 2 * k as u64 + 1)
        }
    }

    /// Processes the next arrival (at `now`, already counted: that of the frame `walks[w]`) and
    /// every later one that comes before any other event, frame after frame in the order of
    /// their keys. `bound` is the key of the next event other than an arrival.
    pub(super) fn on_arrivals(&mut self, mut now: SimTime, mut w: usize, bound: u128) {
        // The bound is lowered by whatever the handlers schedule (`fresh`). Cancellations only
        // make it conservative: the walk then returns to the agenda one arrival early, which
        // changes no order.
        self.fresh = u128::MAX;
        let mut bound = bound.min(self.limit_key());
        loop {
            // The next arrival of any other frame bounds this frame's walk.
            let (others_next, mut ow) = match self.walks.len() {
                // This frame alone, or beside one other (a collision of two): no scan.
                1 => (u128::MAX, usize::MAX),
                2 => (self.arrivals[self.walks[1 - w] as usize].key, 1 - w),
                _ => {
                    let mut best = (u128::MAX, usize::MAX);
                    for (v, &s) in self.walks.iter().enumerate() {
                        let k = self.arrivals[s as usize].key;
                        if v != w && k < best.0 {
                            best = (k, v);
                        }
                    }
                    best
                }
            };
            let len = self.walks.len();
            let stop = self.walk_frame(w, now, bound, others_next);
            let scheduled = self.fresh != u128::MAX;
            bound = bound.min(self.fresh);
            self.fresh = u128::MAX;
            if stop {
                return;
            }
            let (k, next) = if scheduled {
                // A handler may have put a frame on air: look at every walk.
                self.next_arrival()
            } else {
                // Nothing scheduled, so no walk was added. This frame stopped at the bound,
                // at `others_next` or at an arrival that may not go ahead of it, or ended
                // (`swap_remove`: the last walk took its place); the next arrival is
                // `others_next` unless the bound comes first.
                if self.walks.len() < len && ow == self.walks.len() {
                    ow = w;
                }
                (others_next, ow)
            };
            if k >= bound || self.yields() {
                return;
            }
            // Another frame's arrival is the next event (the walk sets the clock).
            now = SimTime::from_nanos((k >> 64) as u64);
            self.events += 1;
            w = next;
        }
    }

    /// Walks the frame `walks[w]` from its next arrival (at `now`, already counted) while its
    /// arrivals come before `bound` (a packed key, lowered by what the handlers schedule) and
    /// before `others_next`, the next arrival of any other frame, or may go ahead of it
    /// ([`goes_ahead`]). Returns `true` if the walk must return to the agenda (an outcome
    /// waits in [`Network::advance_quiet`]).
    fn walk_frame(&mut self, w: usize, now: SimTime, bound: u128, others_next: u128) -> bool {
        // One copy of the walk per representation of the order, so that the step reads the
        // k-th arrival without matching on the representation.
        let slot = self.walks[w];
        match &self.arrivals[slot as usize].order {
            o @ ArrivalOrder::AllAtOnce { from, .. } => {
                let (from, m) = (*from, o.len());
                self.walk_order(w, now, bound, others_next, m, move |p: u32| {
                    let j = if p < from { p } else { p + 1 };
                    (j, 0, p)
                })
            }
            ArrivalOrder::List(l) => {
                // The walk's arrival count from the list itself.
                let l = l.clone();
                let m = l.len() as u32;
                self.walk_order(w, now, bound, others_next, m, move |p: u32| {
                    let (j, d, k) = l[p as usize];
                    (j, d.as_nanos(), k)
                })
            }
        }
    }

    /// [`Self::walk_frame`] over an order of `m` arrivals given as `get(p) = (receiver, delay
    /// in ns, position in NodeId order)` of the p-th arrival.
    #[inline(always)]
    fn walk_order(
        &mut self,
        w: usize,
        mut now: SimTime,
        bound: u128,
        others_next: u128,
        m: u32,
        get: impl Fn(u32) -> (u32, u64, u32),
    ) -> bool {
        let stop = bound.min(others_next);
        // Going ahead of the other frame: with two frames on air (a collision of two, the
        // common case; beside more the walk keeps to the order of keys), and not in
        // `advance_quiet` (an outcome may stop the walk at any arrival). The handlers add no
        // frame during the walk.
        let other = if self.ahead && !self.quiet && self.walks.len() == 2 {
            Some(self.other_frame(w, bound, others_next))
        } else {
            None
        };
        // The walk's state in locals (the handlers may add frames, never touch this one);
        // the position, the clock and the event count are written back only when the walk
        // stops (no handler reads them).
        let slot = self.walks[w];
        let a = &self.arrivals[slot as usize];
        let (tx, from, others, base_seq, pos0) = (a.tx, a.from, a.others, a.base_seq, a.pos);
        let start = (a.start + a.cca).as_nanos();
        let end = a.end.as_nanos();
        let quiet = self.quiet;
        let mut pos = pos0;
        // The receiver of the arrival at `pos` (the step reads the next one ahead).
        let mut j = get(if pos < m { pos } else { pos - m }).0 as usize;
        // Rx starts schedule nothing (`fresh` stays) and hand out no outcome.
        let mut stopped_at = None;
        if pos < m {
            loop {
                self.on_rx_start(j, tx, now);
                pos += 1;
                let (t, key, nj) = if pos < m {
                    let (nj, d, k) = get(pos);
                    let t = start + d;
                    (
                        t,
                        ((t as u128) << 64) | (base_seq + 2 * k as u64) as u128,
                        nj,
                    )
                } else {
                    let (nj, d, k) = get(0);
                    let t = end + d;
                    (
                        t,
                        ((t as u128) << 64) | (base_seq + 2 * k as u64 + 1) as u128,
                        nj,
                    )
                };
                if key >= stop
                    && !other.as_ref().is_some_and(|o| {
                        goes_ahead(o, &self.stations[nj as usize], nj, tx, key, pos < m)
                    })
                {
                    stopped_at = Some(key);
                    break;
                }
                // Nothing else comes first: this arrival is the next event.
                now = SimTime::from_nanos(t);
                j = nj as usize;
                if pos == m {
                    break;
                }
            }
        }
        let stopped = match stopped_at {
            Some(key) => {
                let a = &mut self.arrivals[slot as usize];
                a.pos = pos;
                a.key = key;
                false
            }
            None => loop {
                self.on_rx_end(j, tx, from, others, now);
                pos += 1;
                if pos >= 2 * m {
                    // Drop the order now: a computed one is not kept alive by a free slot.
                    let a = &mut self.arrivals[slot as usize];
                    a.pos = pos;
                    a.key = u128::MAX;
                    a.order = ArrivalOrder::AllAtOnce { n: 0, from: 0 };
                    self.free_arrivals.push(slot);
                    // The handlers may add frames (at the end), never remove one: `w` is this
                    // one.
                    self.walks.swap_remove(w);
                    break quiet && !self.out.is_empty();
                }
                let (nj, d, k) = get(pos - m);
                let t = end + d;
                let key = ((t as u128) << 64) | (base_seq + 2 * k as u64 + 1) as u128;
                // What the handlers scheduled bounds the walk too (`fresh` only decreases).
                let yields = quiet && !self.out.is_empty();
                if key >= self.fresh
                    || yields
                    || (key >= stop
                        && !other.as_ref().is_some_and(|o| {
                            goes_ahead(o, &self.stations[nj as usize], nj, tx, key, false)
                        }))
                {
                    let a = &mut self.arrivals[slot as usize];
                    a.pos = pos;
                    a.key = key;
                    break yields;
                }
                // Nothing else comes first: this arrival is the next event.
                now = SimTime::from_nanos(t);
                j = nj as usize;
            },
        };
        // The clock at the latest instant reached: this walk may have gone ahead of the other
        // frame's next arrival, with which the next walk starts (no handler reads the clock).
        if now > self.now {
            self.now = now;
        }
        // Every arrival processed here but the first (counted by the caller) counts one.
        self.events += (pos - pos0 - 1) as u64;
        stopped
    }

    /// The frame on air beside `walks[w]` (two on air), ahead of whose pending arrivals the
    /// walk of `walks[w]` may go ([`goes_ahead`]) below `bound` and less than `ahead_gap`
    /// after its next arrival (`others_next`): nothing that arrival or the ones after it
    /// schedule (a response after SIFS, a grant after DIFS) puts a frame on air before that.
    /// Nothing goes ahead of it if its delays by node are not at hand (an order not cached).
    fn other_frame(&self, w: usize, bound: u128, others_next: u128) -> Other {
        let b = &self.arrivals[self.walks[1 - w] as usize];
        let (delays, known) = match &b.order {
            ArrivalOrder::AllAtOnce { .. } => (None, true),
            ArrivalOrder::List(_) => {
                let d = self.geo.delays_from(b.from);
                let known = d.is_some();
                (d, known)
            }
        };
        let gap_end = ((others_next >> 64) as u64).saturating_add(self.ahead_gap);
        Other {
            from: b.from,
            next: b.key,
            start: (b.start + b.cca).as_nanos(),
            end: b.end.as_nanos(),
            base_seq: b.base_seq,
            starts_pending: b.pos < b.order.len(),
            delays,
            until: if known {
                bound.min((gap_end as u128) << 64)
            } else {
                0
            },
        }
    }

    #[inline(always)]
    pub(super) fn on_rx_start(&mut self, j: usize, tx: u32, now: SimTime) {
        // The frame's first energy reached j one CCA delay ago: a signal (or j's own
        // transmission) that left j after that overlapped the frame's start.
        let head_overlapped = self.edge_overlaps && {
            let f = &self.frames[tx as usize];
            let cca = self.cfg.phy.cca_busy_delay.min(SimDuration::from_nanos(
                (f.end - f.start).as_nanos().saturating_sub(1),
            ));
            self.stations[j].energy_end + cca > now
        };
        let st = &mut self.stations[j];
        let ifs = &self.ifs;
        settle_station(st, &mut self.packets, ifs, now);
        st.ca.phys_busy += 1;
        if st.ca.tx_busy {
            // Half duplex: a transmitting station does not receive.
        } else if st.ca.phys_busy == 1 {
            st.lock = Some(Lock {
                tx,
                start: now,
                corrupted: head_overlapped,
            });
        } else if let Some(l) = st.lock.as_mut() {
            // A second signal (the configuration read only here: most rx starts lock or find
            // the station busy without a lock).
            let energy_only = self.cfg.phy.collision_rx == CollisionRx::EnergyOnly;
            if energy_only && now < l.start + self.cfg.phy.preamble_detection {
                st.lock = None;
            } else {
                l.corrupted = true;
            }
        }
        // `update_access` with the medium busy (a signal arrives): freeze on the transition
        // to busy, and no NAV end while physically busy; nothing is armed.
        let mut draw = false;
        if !st.ca.was_busy {
            st.ca.was_busy = true;
            if st.ca.armed.is_some() {
                let had_backoff = st.ca.backoff.is_some();
                st.ca.freeze(now, ifs);
                self.grants.clear(j);
                draw = !had_backoff && st.frame_waiting();
            } else if st.ca.rx_error && now >= st.ca.ifs_end(ifs) {
                st.ca.rx_error = false;
            }
        }
        if st.nav_armed.is_some() {
            st.nav_armed = None;
            self.navs.clear(j);
        }
        if draw {
            // The frame found the medium busy during its DIFS: back off (10.3.4.3).
            self.draw_backoff(j, now);
        }
    }

    #[inline(always)]
    pub(super) fn on_rx_end(&mut self, j: usize, tx: u32, from: u32, others: Others, now: SimTime) {
        if self.edge_overlaps
            && self.stations[j]
                .lock
                .is_some_and(|l| l.tx == tx && !l.corrupted)
            && self.unseen_overlap(j, tx, now)
            && let Some(l) = self.stations[j].lock.as_mut()
        {
            l.corrupted = true;
        }
        let st = &mut self.stations[j];
        st.energy_end = now;
        settle_station(st, &mut self.packets, &self.ifs, now);
        st.ca.phys_busy -= 1;
        // The end of the locked frame: `Some(corrupted)`.
        let locked = match st.lock {
            Some(l) if l.tx == tx => {
                st.lock = None;
                Some(l.corrupted)
            }
            _ => None,
        };
        let addressed = others.rx.is_none_or(|r| r as usize == j);
        if locked == Some(false) && (addressed || !self.lossless) {
            // A reception that may reach `receive`, or a loss draw: the general path.
            return self.rx_end_decoded(j, tx, from, others, now);
        }
        // Nothing received here: one borrow of the station throughout.
        match locked {
            None => {}
            Some(true) => {
                st.ca.rx_error = true;
                st.stats.rx_errors += 1;
            }
            Some(false) => {
                // Decoded, not lost (lossless), for another station: set the NAV from the
                // Duration field (10.3.2.4).
                st.ca.rx_error = false;
                if let Some(d) = others.nav {
                    let until = now + d;
                    if until > st.ca.nav_until {
                        // The NAV end is armed below while the medium is physically idle.
                        st.ca.nav_until = until;
                    }
                }
            }
        }
        let draw = access_station(st, j, now, &self.ifs, &mut arming!(self));
        let fail = st.timeout_expired && st.ex.awaiting_response() && st.lock.is_none();
        if draw {
            self.draw_backoff(j, now);
        }
        if fail {
            self.failure(j, now);
        }
    }

    /// Whether another frame's energy reached station `j` before `now`, the end here of
    /// `frame`, while its rx start (one CCA delay after its energy) is still to come: it
    /// overlaps the last CCA delay of `frame`, which is then not received (the frames on air
    /// are a few, so this looks at each).
    fn unseen_overlap(&self, j: usize, frame: u32, now: SimTime) -> bool {
        self.walks.iter().any(|&slot| {
            let a = &self.arrivals[slot as usize];
            let node = self.frames[a.tx as usize].tx;
            if a.tx == frame || node as usize == j || !self.geo.hears(node, j as u32) {
                return false;
            }
            let energy = a.start + self.geo.delay(node, j as u32);
            energy < now && now <= energy + a.cca
        })
    }

    /// The rest of [`Self::on_rx_end`] for a locked frame that ended intact: the loss draw,
    /// then reception (or the NAV it sets at a station it is not for).
    fn rx_end_decoded(&mut self, j: usize, tx: u32, from: u32, others: Others, now: SimTime) {
        let lost = !self.lossless && self.lost_on_link(from, j);
        let st = &mut self.stations[j];
        if lost {
            st.ca.rx_error = true;
            st.stats.rx_errors += 1;
            st.stats.per_attempt_losses += 1;
        } else {
            st.ca.rx_error = false;
        }
        if !lost {
            if others.rx.is_none_or(|r| r as usize == j) {
                self.receive(j, tx, now);
            } else if let Some(d) = others.nav {
                let st = &mut self.stations[j];
                let until = now + d;
                if until > st.ca.nav_until {
                    // The NAV end is armed by `update_access` while the medium is physically
                    // idle.
                    st.ca.nav_until = until;
                }
            }
        }
        self.update_access(j, now);
        let st = &self.stations[j];
        if st.timeout_expired && st.ex.awaiting_response() && st.lock.is_none() {
            self.failure(j, now);
        }
    }
}

/// The other frame on air while a walk may go ahead of its pending arrivals
/// ([`WifiNetwork::other_frame`]).
pub(super) struct Other {
    /// Its transmitter.
    from: u32,
    /// Packed key of its next arrival: its pending arrivals are those from this one on.
    next: u128,
    /// Its first energy plus the CCA delay, and its end (ns).
    start: u64,
    end: u64,
    base_seq: u64,
    /// Its rx starts are not all processed.
    starts_pending: bool,
    /// Its delays by node id (`None`: every delay zero).
    delays: Option<Rc<[u64]>>,
    /// Arrivals go ahead of it only below this packed key.
    until: u128,
}

/// Whether the next arrival of a walk, at station `j` (`st`) with packed key `key` (of the frame
/// `tx`, an rx start if `rx_start`), may be processed before the pending arrivals of the other
/// frame on air `o` with smaller keys, keeping the order of events where it matters. It does
/// if it changes station `j` alone (arms nothing, schedules nothing, draws nothing, hands out
/// nothing: an rx start that does not draw a backoff, an rx end that leaves the station busy
/// and receives nothing), the other frame has no pending arrival at `j` before it (the order
/// at `j` is kept), `j` did not send the other frame (its delivery settles its sender's delay
/// accounting), and it comes below `o.until`. The other frame's arrivals, at other stations,
/// then see the same state whichever comes first (every node hears every other: a frame from
/// `o.from` reaches `j` at position `j` or `j - 1` in `NodeId` order).
#[inline(always)]
fn goes_ahead(o: &Other, st: &Station, j: u32, tx: u32, key: u128, rx_start: bool) -> bool {
    if key >= o.until || j == o.from {
        return false;
    }
    let alone = if rx_start {
        // `on_rx_start` draws a backoff only here (a frame that found the medium busy during
        // its DIFS).
        st.ca.was_busy || st.ca.armed.is_none() || st.ca.backoff.is_some() || !st.frame_waiting()
    } else {
        // Another signal (or the own transmission) keeps the medium busy after this end: no
        // NAV end, no grant, no freeze; not the end of an intact lock (reception, NAV); no
        // expired timeout waiting for the lock to end.
        st.ca.was_busy
            && (st.ca.phys_busy >= 2 || st.ca.tx_busy)
            && !st.timeout_expired
            && !st.lock.is_some_and(|l| l.tx == tx && !l.corrupted)
    };
    if !alone {
        return false;
    }
    let d = o.delays.as_ref().map_or(0, |t| t[j as usize]);
    let k = (if j < o.from { j } else { j - 1 }) as u64;
    if o.starts_pending {
        let start = (((o.start + d) as u128) << 64) | (o.base_seq + 2 * k) as u128;
        if start >= o.next && start < key {
            return false;
        }
    }
    let end = (((o.end + d) as u128) << 64) | (o.base_seq + 2 * k + 1) as u128;
    !(end >= o.next && end < key)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` saturated stations on a line 1 m apart (the bench's geometry: colliding frames
    /// reach the stations in different orders), the access point at one end.
    fn line(n: usize, extra: &str) -> WifiConfig {
        let mut t = String::from("nodes = [{ name = \"ap\" }");
        for i in 0..n {
            t += &format!(", {{ name = \"sta{i}\" }}");
        }
        t += "]\n";
        t += extra;
        for i in 0..n {
            t += &format!(
                "[[traffic]]\nname = \"sat{i}\"\nkind = \"saturated\"\nsrc = \"sta{i}\"\ndst = \"ap\"\nbytes = 1000\n"
            );
        }
        WifiConfig::from_toml_str(&t).expect("config")
    }

    fn run(cfg: &WifiConfig, ahead: bool) -> WifiNetwork {
        let mut net = WifiNetwork::new(cfg, &StreamFactory::new(3, 0)).expect("builds");
        assert!(net.ahead, "walks may go ahead in this configuration");
        net.ahead = ahead;
        let mut out = Vec::new();
        net.poll(SimTime::ZERO + SimDuration::from_secs(2), &mut out);
        net
    }

    /// A walk that goes ahead of the other frame's arrivals changes no event: the frame log,
    /// the packet log (delay breakdowns included), the backoff draws, the station counters
    /// and the event count are those of the walk in the order of keys.
    #[test]
    fn walking_ahead_of_another_frame_changes_nothing() {
        for (n, extra) in [
            (50, ""),
            (30, "[phy]\ncollision_rx = \"rx_error\"\n"),
            (30, "[phy]\ncca_busy_delay = \"0 s\"\n"),
            (20, "[mac]\nrts_threshold_bytes = 500\n"),
            (20, "[loss]\npost_mac = 0.1\n"),
        ] {
            let cfg = line(n, extra);
            let (a, b) = (run(&cfg, true), run(&cfg, false));
            assert!(a.frame_log().len() > 1000, "{n} {extra}");
            assert_eq!(a.frame_log(), b.frame_log(), "{n} {extra}");
            assert_eq!(a.packets(), b.packets(), "{n} {extra}");
            assert_eq!(a.backoff_draws(), b.backoff_draws(), "{n} {extra}");
            assert_eq!(a.events_processed(), b.events_processed(), "{n} {extra}");
            assert_eq!(a.now(), b.now(), "{n} {extra}");
            for i in 0..n as u32 + 1 {
                assert_eq!(
                    format!("{:?}", a.station_stats(i)),
                    format!("{:?}", b.station_stats(i)),
                    "{n} {extra}"
                );
            }
        }
    }
}
