//! DCF channel access (IEEE 802.11-2016 10.3.4, 10.3.3): deferral and backoff as arithmetic.
//!
//! One [`ChannelAccess`] per station holds the station's view of the medium (physical carrier
//! sense, its own transmission, the NAV) and its backoff counter. It never schedules anything:
//! it answers "when will this station be granted access, if nothing changes?"
//! ([`ChannelAccess::grant_time`]) and, when the medium turns busy, how many idle slots were
//! counted down since the last idle instant ([`ChannelAccess::freeze`]). The owner keeps one
//! pending access deadline per station and re-arms it (generation counter) when the answer
//! changes. No event per slot: slot counts are exact integer divisions of idle time.
//!
//! Rules (10.3.4.3, backoff procedure for DCF):
//! - counting starts when the medium has been idle for DIFS, or EIFS after a reception that
//!   ended in a PHY error / bad FCS (10.3.2.3), and not before the backoff was drawn;
//! - a slot is counted only once wholly idle; a busy medium freezes the counter;
//! - a zero counter (or no backoff pending) with DIFS/EIFS of idle medium grants access.
//!
//! ```text
//!  medium  | rx (other) |  difs  | slot | slot | slot |
//!  station              ^ idle    ^ count start       ^ grant (backoff 3)
//! ```

use crate::time::{SimDuration, SimTime};

/// Station-local channel-access state.
#[derive(Clone, Debug)]
pub struct ChannelAccess {
    /// Signals currently arriving (physical carrier sense), not counting the own transmission.
    pub phys_busy: u32,
    /// The station is transmitting.
    pub tx_busy: bool,
    /// Virtual carrier sense: NAV set until this instant.
    pub nav_until: SimTime,
    /// Last instant the medium became idle (all of the above clear).
    pub idle_since: SimTime,
    /// The last reception ended in a PHY error or bad FCS and no correct frame came since:
    /// the next deferral uses EIFS (10.3.2.3).
    pub rx_error: bool,
    /// Pending backoff counter in slots (`None`: no backoff pending).
    pub backoff: Option<u32>,
    /// Instant the pending backoff was drawn (counting never starts before).
    pub backoff_from: SimTime,
    /// With immediate access off: a frame that reached an empty queue on an idle medium is
    /// not granted before this instant (its arrival plus DIFS, or EIFS).
    pub access_from: SimTime,
    /// Instant of the armed access grant, if any.
    pub armed: Option<SimTime>,
    /// Generation of the armed grant (stale agenda entries carry an older one).
    pub generation: u64,
    /// Whether the medium was busy at the last update (to detect transitions).
    pub was_busy: bool,
}

/// Inter-frame spaces used by the arithmetic.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Ifs {
    /// DIFS (0 in TrueTime mode).
    pub difs: SimDuration,
    /// EIFS (0 in TrueTime mode).
    pub eifs: SimDuration,
    /// aSlotTime.
    pub slot: SimDuration,
}

impl Default for ChannelAccess {
    fn default() -> Self {
        ChannelAccess {
            phys_busy: 0,
            tx_busy: false,
            nav_until: SimTime::ZERO,
            idle_since: SimTime::ZERO,
            rx_error: false,
            backoff: None,
            backoff_from: SimTime::ZERO,
            access_from: SimTime::ZERO,
            armed: None,
            generation: 0,
            was_busy: false,
        }
    }
}

impl ChannelAccess {
    /// Physical or virtual carrier sense reports busy at `now`, or the station transmits.
    #[inline]
    pub fn busy(&self, now: SimTime) -> bool {
        self.phys_busy > 0 || self.tx_busy || self.nav_until > now
    }

    /// End of the DIFS/EIFS that follows the current idle period's start.
    #[inline]
    pub fn ifs_end(&self, ifs: &Ifs) -> SimTime {
        let gap = if self.rx_error { ifs.eifs } else { ifs.difs };
        self.idle_since + gap
    }

    /// End of the deferral: the DIFS/EIFS after the idle period's start, and with immediate
    /// access off not before `access_from`.
    #[inline]
    pub fn defer_end(&self, ifs: &Ifs) -> SimTime {
        self.ifs_end(ifs).max(self.access_from)
    }

    /// Instant from which idle slots count down the backoff.
    #[inline]
    pub fn count_start(&self, ifs: &Ifs) -> SimTime {
        self.defer_end(ifs).max(self.backoff_from)
    }

    /// The access grant if the medium stays idle from now on (call only while idle).
    #[inline]
    pub fn grant_time(&self, now: SimTime, ifs: &Ifs) -> SimTime {
        let k = self.backoff.unwrap_or(0) as u64;
        (self.count_start(ifs) + ifs.slot * k).max(now)
    }

    /// Whole idle slots counted between the count start and `now`.
    #[inline]
    pub fn slots_elapsed(&self, now: SimTime, ifs: &Ifs) -> u64 {
        let start = self.count_start(ifs);
        if now > start {
            (now - start).as_nanos() / ifs.slot.as_nanos()
        } else {
            0
        }
    }

    /// The medium turned busy at `now` while a grant was armed: counts the idle slots down,
    /// disarms, and returns the slots counted. The caller draws a fresh backoff if
    /// `self.backoff` is `None` and a frame is waiting (it found the medium busy, 10.3.4.3).
    #[inline]
    pub fn freeze(&mut self, now: SimTime, ifs: &Ifs) -> u64 {
        let mut counted = 0;
        if let Some(k) = self.backoff {
            let e = self.slots_elapsed(now, ifs).min(k as u64);
            self.backoff = Some(k - e as u32);
            counted = e;
        }
        if self.rx_error && now >= self.ifs_end(ifs) {
            // EIFS was completed: a later busy period that is not an error defers by DIFS.
            self.rx_error = false;
        }
        self.disarm();
        counted
    }

    /// Cancels the armed grant.
    #[inline]
    pub fn disarm(&mut self) {
        self.armed = None;
        self.generation += 1;
    }

    /// Arms the grant at `at`; returns the generation to put in the agenda entry.
    #[inline]
    pub fn arm(&mut self, at: SimTime) -> u64 {
        self.generation += 1;
        self.armed = Some(at);
        self.generation
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ifs() -> Ifs {
        Ifs {
            difs: SimDuration::from_micros(50),
            eifs: SimDuration::from_micros(364),
            slot: SimDuration::from_micros(20),
        }
    }

    #[test]
    fn grant_after_difs_and_slots() {
        // | busy until 100 | difs (50) | slot | slot | slot | -> grant at 210 us
        let mut a = ChannelAccess {
            idle_since: SimTime::from_nanos(100_000),
            backoff: Some(3),
            ..Default::default()
        };
        assert_eq!(
            a.grant_time(SimTime::from_nanos(100_000), &ifs()),
            SimTime::from_nanos(210_000)
        );
        // Busy at 185 us: one slot counted (150..170), the partial one (170..185) is not.
        a.arm(SimTime::from_nanos(210_000));
        assert_eq!(a.freeze(SimTime::from_nanos(185_000), &ifs()), 1);
        assert_eq!(a.backoff, Some(2));
        assert!(a.armed.is_none());
    }

    #[test]
    fn eifs_after_error() {
        let a = ChannelAccess {
            idle_since: SimTime::from_nanos(1_000),
            rx_error: true,
            backoff: Some(0),
            ..Default::default()
        };
        assert_eq!(
            a.grant_time(SimTime::from_nanos(1_000), &ifs()),
            SimTime::from_nanos(365_000)
        );
    }
}
