//! Channel access of the DCF (IEEE 802.11-2016 10.3.4.3) as the channel drives it: the delay
//! accounting of the head-of-line packet, backoff draws, freezing and re-arming the access
//! grant when a station's view of the medium changes, and the grant itself. The arithmetic
//! of one station's deferral and backoff is `super::super::access::ChannelAccess`.

use super::*;

/// The [`Arming`] of a `WifiNetwork`: its deadline tables and counters, borrowed field by
/// field so that a station can be borrowed beside them.
macro_rules! arming {
    ($net:expr) => {
        Arming {
            grants: &mut $net.grants,
            navs: &mut $net.navs,
            seq: &mut $net.seq,
            fresh: &mut $net.fresh,
        }
    };
}
pub(super) use arming;

impl WifiNetwork {
    // ----- delay accounting ------------------------------------------------------------------

    /// Attributes the time since the last settle to the head-of-line packet's buckets, by the
    /// station state during that interval (unchanged since, by construction: every handler
    /// settles before it mutates).
    #[inline(always)]
    pub(super) fn settle(&mut self, i: usize, now: SimTime) {
        settle_station(&mut self.stations[i], &mut self.packets, &self.ifs, now);
    }

    // ----- channel access --------------------------------------------------------------------

    pub(super) fn draw_backoff(&mut self, i: usize, now: SimTime) {
        let st = &mut self.stations[i];
        let cw = st.txop.cw;
        let k = match st.forced.pop_front() {
            Some(k) => k.min(cw),
            None => self.rngs[i].backoff.random_range(0..=cw),
        };
        st.ca.backoff = Some(k);
        st.ca.backoff_from = now;
        if let Some(&p) = st.txop.queue.front() {
            self.packets[p as usize].backoff_slots_drawn += k as u64;
        }
        self.draws.push(BackoffDraw {
            node: i as u32,
            at: now,
            slots: k,
            cw,
        });
    }

    /// Reacts to a possible change of the station's medium state: freezes the backoff when
    /// the medium turns busy, records the idle instant when it turns idle, arms the grant.
    #[inline(always)]
    pub(super) fn update_access(&mut self, i: usize, now: SimTime) {
        let draw = access_station(&mut self.stations[i], i, now, &self.ifs, &mut arming!(self));
        if draw {
            // The frame found the medium busy during its DIFS: back off (10.3.4.3).
            self.draw_backoff(i, now);
        }
    }

    pub(super) fn on_access(&mut self, i: usize, now: SimTime) {
        self.settle(i, now);
        let st = &mut self.stations[i];
        st.ca.armed = None;
        st.ca.backoff = None;
        if st.ex == Exchange::Idle && st.response.is_none() && !st.txop.queue.is_empty() {
            self.start_attempt(i, now);
        }
    }
}

/// [`WifiNetwork::settle`] on one station, with the packet log borrowed apart (so that a
/// handler can keep its borrow of the station).
#[inline(always)]
pub(super) fn settle_station(
    st: &mut Station,
    packets: &mut [PacketRecord],
    ifs: &Ifs,
    now: SimTime,
) {
    let Some(a) = st.acct.as_mut() else { return };
    if a.done || now <= a.since {
        a.since = a.since.max(now);
        return;
    }
    let since = a.since;
    let d = now - since;
    let b = &mut packets[a.pkt as usize].breakdown;
    if st.ex != Exchange::Idle {
        a.attempt += d;
    } else if st.ca.phys_busy > 0
        || st.response.is_some()
        || st.ca.tx_busy
        || st.ca.nav_until > since
    {
        // The signal first: most settles that find the station frozen are those of rx ends.
        b.frozen += d;
    } else {
        let e = st.ca.defer_end(ifs);
        if now <= e {
            b.ifs += d;
        } else if since >= e {
            b.backoff += d;
        } else {
            b.ifs += e - since;
            b.backoff += now - e;
        }
    }
    a.since = now;
}

/// What arming and cancelling a station's deadlines touches besides the station.
pub(super) struct Arming<'a> {
    pub(super) grants: &'a mut Deadlines,
    pub(super) navs: &'a mut Deadlines,
    pub(super) seq: &'a mut u64,
    pub(super) fresh: &'a mut u128,
}

impl Arming<'_> {
    /// Lowers `fresh` to the key of a deadline just armed (stored only when lower: most are
    /// later than something scheduled before).
    #[inline(always)]
    fn lower(&mut self, k: u128) {
        if k < *self.fresh {
            *self.fresh = k;
        }
    }
}

/// [`WifiNetwork::update_access`] on one station (`i`) with the deadline tables borrowed apart
/// (one borrow of the station: this runs at every arrival at every station). Returns `true`
/// if the caller must draw a backoff: the station's frame found the medium busy during its
/// DIFS (10.3.4.3). The draw touches nothing this function reads, so it may follow it.
#[inline(always)]
pub(super) fn access_station(
    st: &mut Station,
    i: usize,
    now: SimTime,
    ifs: &Ifs,
    arm: &mut Arming<'_>,
) -> bool {
    let busy = st.ca.busy(now);
    let mut draw = false;
    if busy && !st.ca.was_busy {
        st.ca.was_busy = true;
        if st.ca.armed.is_some() {
            let had_backoff = st.ca.backoff.is_some();
            st.ca.freeze(now, ifs);
            arm.grants.clear(i);
            draw = !had_backoff && st.frame_waiting();
        } else if st.ca.rx_error && now >= st.ca.ifs_end(ifs) {
            st.ca.rx_error = false;
        }
    } else if !busy && st.ca.was_busy {
        st.ca.was_busy = false;
        st.ca.idle_since = now;
    }
    // NAV end: an agenda entry only while the medium is physically idle (otherwise the
    // end of the physical busy period re-evaluates).
    if st.ca.phys_busy == 0 && !st.ca.tx_busy && st.ca.nav_until > now {
        let until = st.ca.nav_until;
        if st.nav_armed != Some(until) {
            st.nav_armed = Some(until);
            *arm.seq += 1;
            let k = arm.navs.set(i, until, *arm.seq);
            arm.lower(k);
        }
    } else if st.nav_armed.is_some() {
        st.nav_armed = None;
        arm.navs.clear(i);
    }
    if !busy && st.ca.armed.is_none() && st.contending() {
        let at = st.ca.grant_time(now, ifs);
        st.ca.arm(at);
        *arm.seq += 1;
        let k = arm.grants.set(i, at, *arm.seq);
        arm.lower(k);
    }
    draw
}
