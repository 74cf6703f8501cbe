//! Channel access of the DCF (IEEE 802.11-2016 10.3.4.3) as the channel drives it: the delay
//! accounting of the head-of-line packet, backoff draws, freezing and re-arming the access
//! grant when a station's view of the medium changes, and the grant itself. The arithmetic
//! of one station's deferral and backoff is `super::super::access::ChannelAccess`.

use super::*;

impl WifiNetwork {
    // ----- delay accounting ------------------------------------------------------------------

    /// Attributes the time since the last settle to the head-of-line packet's buckets, by the
    /// station state during that interval (unchanged since, by construction: every handler
    /// settles before it mutates).
    pub(super) fn settle(&mut self, i: usize, now: SimTime) {
        let ifs = self.ifs;
        let st = &mut self.stations[i];
        let Some(a) = st.acct.as_mut() else { return };
        if a.done || now <= a.since {
            a.since = a.since.max(now);
            return;
        }
        let since = a.since;
        let d = now - since;
        let b = &mut self.packets[a.pkt as usize].breakdown;
        if st.ex != Exchange::Idle {
            a.attempt += d;
        } else if st.response.is_some()
            || st.ca.phys_busy > 0
            || st.ca.tx_busy
            || st.ca.nav_until > since
        {
            b.frozen += d;
        } else {
            let e = st.ca.defer_end(&ifs);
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

    // ----- channel access --------------------------------------------------------------------

    pub(super) fn contending(&self, i: usize) -> bool {
        let s = &self.stations[i];
        s.ex == Exchange::Idle
            && s.response.is_none()
            && (!s.txop.queue.is_empty() || s.ca.backoff.is_some())
    }

    pub(super) fn frame_waiting(&self, i: usize) -> bool {
        let s = &self.stations[i];
        s.ex == Exchange::Idle && !s.txop.queue.is_empty()
    }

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
    pub(super) fn update_access(&mut self, i: usize, now: SimTime) {
        let ifs = self.ifs;
        let busy = self.stations[i].ca.busy(now);
        let was = self.stations[i].ca.was_busy;
        if busy && !was {
            self.stations[i].ca.was_busy = true;
            if self.stations[i].ca.armed.is_some() {
                let had_backoff = self.stations[i].ca.backoff.is_some();
                self.stations[i].ca.freeze(now, &ifs);
                self.grants.clear(i);
                if !had_backoff && self.frame_waiting(i) {
                    // The frame found the medium busy during its DIFS: back off (10.3.4.3).
                    self.draw_backoff(i, now);
                }
            } else {
                let ca = &mut self.stations[i].ca;
                if ca.rx_error && now >= ca.ifs_end(&ifs) {
                    ca.rx_error = false;
                }
            }
        } else if !busy && was {
            let ca = &mut self.stations[i].ca;
            ca.was_busy = false;
            ca.idle_since = now;
        }
        // NAV end: an agenda entry only while the medium is physically idle (otherwise the
        // end of the physical busy period re-evaluates).
        let ca = &self.stations[i].ca;
        let want_nav = ca.phys_busy == 0 && !ca.tx_busy && ca.nav_until > now;
        if want_nav {
            let until = ca.nav_until;
            if self.stations[i].nav_armed != Some(until) {
                self.arm_nav(i, until);
                self.stations[i].nav_armed = Some(until);
            }
        } else if self.stations[i].nav_armed.is_some() {
            self.navs.clear(i);
            self.stations[i].nav_armed = None;
        }
        if !busy && self.stations[i].ca.armed.is_none() && self.contending(i) {
            let at = self.stations[i].ca.grant_time(now, &ifs);
            self.stations[i].ca.arm(at);
            self.arm_grant(i, at);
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
