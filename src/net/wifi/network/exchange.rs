//! The frame exchange (10.3.2, 10.3.4.4): receiving a frame, delivering its packet (duplicate
//! filter, post-MAC loss), responding after SIFS (ACK, CTS), timeouts, the end of an exchange,
//! success and failure with the contention window and the retry limits.

use super::*;

impl WifiNetwork {
    pub(super) fn set_response(&mut self, j: usize, now: SimTime, r: Response) {
        self.stations[j].response = Some(r);
        let at = now + self.phy.sifs;
        self.push(at, Ev::Respond { node: j as u32 });
    }

    pub(super) fn receive(&mut self, j: usize, tx: u32, now: SimTime) {
        let f = self.frames[tx as usize];
        let standard = self.cfg.fidelity == Fidelity::Standard;
        if f.rx == Some(j as u32) {
            self.frames[tx as usize].received = true;
            self.meta[tx as usize].ok_receivers += 1;
            match f.kind {
                FrameKind::Data => {
                    let st = &mut self.stations[j];
                    let dup = f.retry && st.last_seq_from.get(&f.tx) == Some(&f.seq);
                    st.last_seq_from.insert(f.tx, f.seq);
                    if !dup && let Some(p) = f.packet {
                        self.deliver(p, j, now);
                    }
                    if standard {
                        let rate = self.ack_rate(Rate::from_kbps(f.rate_kbps).unwrap_or(Rate::R1));
                        self.set_response(j, now, Response::Ack { to: f.tx, rate });
                    }
                }
                FrameKind::Ack => {
                    if let Exchange::AwaitAck { tx: t } = self.stations[j].ex
                        && self.frames[t as usize].rx == Some(f.tx)
                    {
                        self.success(j, now);
                    }
                }
                FrameKind::Rts => {
                    if self.stations[j].ca.nav_until <= now {
                        let rate = self.ack_rate(Rate::from_kbps(f.rate_kbps).unwrap_or(Rate::R1));
                        let cts_air = self.phy.txtime(sizes::CTS, rate);
                        let rem = SimDuration::from_micros(f.duration_us as u64)
                            .as_nanos()
                            .saturating_sub((self.phy.sifs + cts_air).as_nanos());
                        let duration_us = phy::duration_field_us(SimDuration::from_nanos(rem));
                        self.set_response(
                            j,
                            now,
                            Response::Cts {
                                to: f.tx,
                                rate,
                                duration_us,
                            },
                        );
                    }
                }
                FrameKind::Cts => {
                    if let Exchange::AwaitCts { tx: t } = self.stations[j].ex
                        && self.frames[t as usize].rx == Some(f.tx)
                    {
                        let st = &mut self.stations[j];
                        st.timeout_gen += 1;
                        st.timeout_expired = false;
                        st.ex = Exchange::DataAfterCts;
                        self.set_response(j, now, Response::DataAfterCts);
                    }
                }
            }
        } else if f.rx.is_none() {
            self.meta[tx as usize].ok_receivers += 1;
            if let Some(p) = f.packet {
                self.deliver_broadcast(p, j, now);
            }
        } else if standard && f.duration_us > 0 {
            let st = &mut self.stations[j];
            let until = now + SimDuration::from_micros(f.duration_us as u64);
            if until > st.ca.nav_until {
                // The NAV end is armed by `update_access` while the medium is physically idle.
                st.ca.nav_until = until;
            }
        }
    }

    pub(super) fn deliver(&mut self, p: PacketId, j: usize, now: SimTime) {
        if self.packets[p as usize].outcome.is_some() {
            return;
        }
        let src = self.packets[p as usize].src as usize;
        self.settle(src, now);
        if let Some(a) = self.stations[src].acct.as_mut()
            && a.pkt == p
        {
            self.packets[p as usize].breakdown.final_exchange = a.attempt;
            a.done = true;
        }
        let lost = self.post_mac_lost(j);
        let r = &mut self.packets[p as usize];
        r.t_done = Some(now);
        let flow = r.flow;
        if lost {
            r.outcome = Some(Outcome::LostPostMac);
            self.out.push(NetEvent::Dropped {
                id: p,
                flow,
                src: src as NodeId,
                at: now,
                reason: DropReason::LostPostMac,
            });
        } else {
            r.outcome = Some(Outcome::Delivered);
            let bytes = r.bytes as u64;
            let s = &mut self.stations[src].stats;
            s.delivered += 1;
            s.delivered_bytes += bytes;
            self.out.push(NetEvent::Delivered {
                id: p,
                flow,
                dst: j as u32,
                at: now,
            });
        }
    }

    pub(super) fn deliver_broadcast(&mut self, p: PacketId, j: usize, now: SimTime) {
        if self.post_mac_lost(j) {
            return;
        }
        let flow = self.packets[p as usize].flow;
        self.out.push(NetEvent::Delivered {
            id: p,
            flow,
            dst: j as u32,
            at: now,
        });
    }

    pub(super) fn on_respond(&mut self, j: usize, now: SimTime) {
        self.settle(j, now);
        let Some(r) = self.stations[j].response.take() else {
            return;
        };
        let short = self.cfg.phy.preamble == phy::Preamble::Short;
        match r {
            Response::Ack { to, rate } => {
                let f = FrameRecord {
                    start: now,
                    end: now,
                    kind: FrameKind::Ack,
                    tx: j as u32,
                    rx: Some(to),
                    rate_kbps: rate.kbps(),
                    short_preamble: short,
                    mpdu_bytes: sizes::ACK,
                    duration_us: 0,
                    seq: 0,
                    retry: false,
                    packet: None,
                    received: false,
                };
                let air = self.phy.txtime(sizes::ACK, rate);
                self.transmit(j, now, f, air, true);
            }
            Response::Cts {
                to,
                rate,
                duration_us,
            } => {
                let f = FrameRecord {
                    start: now,
                    end: now,
                    kind: FrameKind::Cts,
                    tx: j as u32,
                    rx: Some(to),
                    rate_kbps: rate.kbps(),
                    short_preamble: short,
                    mpdu_bytes: sizes::CTS,
                    duration_us,
                    seq: 0,
                    retry: false,
                    packet: None,
                    received: false,
                };
                let air = self.phy.txtime(sizes::CTS, rate);
                self.transmit(j, now, f, air, true);
            }
            Response::DataAfterCts => {
                if self.stations[j].ex != Exchange::DataAfterCts
                    || self.stations[j].txop.queue.is_empty()
                {
                    return;
                }
                let (f, air) = self.data_frame(j);
                let tx = self.frames.len() as u32;
                self.stations[j].ex = Exchange::AwaitAck { tx };
                self.transmit(j, now, f, air, true);
            }
        }
    }

    pub(super) fn on_timeout(&mut self, i: usize, generation: u64, now: SimTime) {
        let st = &self.stations[i];
        if st.timeout_gen != generation {
            return;
        }
        match st.ex {
            Exchange::AwaitAck { .. } | Exchange::AwaitCts { .. } => {
                if st.lock.is_some() {
                    // A reception started within the timeout: decide at its end.
                    self.stations[i].timeout_expired = true;
                } else {
                    self.failure(i, now);
                }
            }
            Exchange::TrueTimeFailed => self.failure(i, now),
            _ => {}
        }
    }

    pub(super) fn on_exchange_end(&mut self, tx: u32, now: SimTime) {
        let i = self.frames[tx as usize].tx as usize;
        match self.stations[i].ex {
            Exchange::Broadcast { tx: t } if t == tx => {
                self.settle(i, now);
                let m = self.meta[tx as usize];
                self.frames[tx as usize].received = m.in_range > 0 && m.ok_receivers == m.in_range;
                let p = self.stations[i].txop.queue[0];
                let attempt = self.stations[i].acct.map(|a| a.attempt).unwrap_or_default();
                let r = &mut self.packets[p as usize];
                if m.ok_receivers > 0 {
                    r.breakdown.final_exchange = attempt;
                    r.outcome = Some(Outcome::Delivered);
                    r.t_done = Some(now);
                    let bytes = r.bytes as u64;
                    let s = &mut self.stations[i].stats;
                    s.delivered += 1;
                    s.delivered_bytes += bytes;
                } else {
                    r.breakdown.failed_attempts = attempt;
                    self.emit_drop(p, now, Outcome::DroppedRetryLimit);
                }
                self.stations[i].ex = Exchange::Idle;
                self.finish_hol(i, now);
            }
            Exchange::TrueTime { tx: t } if t == tx => {
                if self.frames[tx as usize].received {
                    self.success(i, now);
                } else {
                    self.settle(i, now);
                    let st = &mut self.stations[i];
                    st.ex = Exchange::TrueTimeFailed;
                    st.timeout_gen += 1;
                    let generation = st.timeout_gen;
                    let at = now + self.cfg.truetime.ack_timeout;
                    self.push(
                        at,
                        Ev::Timeout {
                            node: i as u32,
                            generation,
                        },
                    );
                }
            }
            _ => {}
        }
    }

    pub(super) fn success(&mut self, i: usize, now: SimTime) {
        self.settle(i, now);
        let st = &mut self.stations[i];
        st.ex = Exchange::Idle;
        st.timeout_gen += 1;
        st.timeout_expired = false;
        self.finish_hol(i, now);
    }

    pub(super) fn failure(&mut self, i: usize, now: SimTime) {
        self.settle(i, now);
        let truetime = self.cfg.fidelity == Fidelity::Truetime;
        let st = &mut self.stations[i];
        st.stats.failed_attempts += 1;
        let (which, limit) = if truetime {
            (
                RetryCounter::Short,
                self.cfg.truetime.retry_limit.saturating_add(1),
            )
        } else if matches!(st.ex, Exchange::AwaitCts { .. }) || !st.hol_rts {
            (RetryCounter::Short, self.cfg.mac.short_retry_limit)
        } else {
            (RetryCounter::Long, self.cfg.mac.long_retry_limit)
        };
        st.ex = Exchange::Idle;
        st.timeout_gen += 1;
        st.timeout_expired = false;
        let mut attempt = SimDuration::ZERO;
        let mut pkt = None;
        if let Some(a) = st.acct.as_mut() {
            attempt = a.attempt;
            a.attempt = SimDuration::ZERO;
            pkt = (!a.done).then_some(a.pkt);
        }
        if let Some(p) = pkt {
            self.packets[p as usize].breakdown.failed_attempts += attempt;
        }
        let discard = self.stations[i].txop.on_failure(which, limit);
        if discard {
            let p = self.stations[i].txop.queue[0];
            if self.packets[p as usize].outcome.is_none() {
                self.emit_drop(p, now, Outcome::DroppedRetryLimit);
            }
            self.finish_hol(i, now);
        } else {
            self.draw_backoff(i, now);
            self.update_access(i, now);
        }
    }
}
