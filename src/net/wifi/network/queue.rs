//! The transmit queue (`txop.rs` holds its state): enqueue with drop-tail and keep-newest,
//! head of line, traffic-source firings, and the head-of-line packet leaving the MAC.

use super::*;

impl WifiNetwork {
    // ----- queue -----------------------------------------------------------------------------

    pub(super) fn emit_drop(&mut self, p: PacketId, now: SimTime, outcome: Outcome) {
        let r = &mut self.packets[p as usize];
        r.outcome = Some(outcome);
        r.t_done = Some(now);
        let reason = match outcome {
            Outcome::DroppedQueue => DropReason::DroppedQueue,
            Outcome::LostPostMac => DropReason::LostPostMac,
            _ => DropReason::DroppedRetryLimit,
        };
        self.out.push(NetEvent::Dropped {
            id: p,
            flow: r.flow,
            src: r.src,
            at: now,
            reason,
        });
    }

    pub(super) fn enqueue(
        &mut self,
        now: SimTime,
        req: SendRequest,
        keep_newest: bool,
    ) -> PacketId {
        let id = self.packets.len() as PacketId;
        self.packets.push(PacketRecord::new(id, &req, now));
        let i = req.src as usize;
        if i >= self.stations.len() {
            self.emit_drop(id, now, Outcome::DroppedQueue);
            return id;
        }
        if keep_newest {
            let q = &self.stations[i].txop.queue;
            let stale: Vec<PacketId> = q
                .iter()
                .skip(1)
                .copied()
                .filter(|&p| self.packets[p as usize].flow == req.flow)
                .collect();
            for p in stale {
                self.stations[i].txop.queue.retain(|&x| x != p);
                let r = &mut self.packets[p as usize];
                r.breakdown.queue = now - r.t_enqueue;
                self.emit_drop(p, now, Outcome::DroppedQueue);
            }
        }
        let st = &mut self.stations[i];
        if st.txop.queue.len() >= st.txop.capacity {
            self.emit_drop(id, now, Outcome::DroppedQueue);
            return id;
        }
        st.txop.queue.push_back(id);
        if st.txop.queue.len() == 1 {
            self.start_hol(i, now);
            if self.stations[i].ca.backoff.is_none() && self.stations[i].ca.busy(now) {
                self.draw_backoff(i, now);
            } else if !self.cfg.mac.immediate_access && self.stations[i].ca.backoff.is_none() {
                // ns-3's reading: DIFS (EIFS) of idle medium from the arrival on.
                let ca = &mut self.stations[i].ca;
                let gap = if ca.rx_error {
                    self.ifs.eifs
                } else {
                    self.ifs.difs
                };
                ca.access_from = now + gap;
            }
            self.update_access(i, now);
        }
        id
    }

    pub(super) fn start_hol(&mut self, i: usize, now: SimTime) {
        let st = &mut self.stations[i];
        if let Some(&p) = st.txop.queue.front() {
            let r = &mut self.packets[p as usize];
            r.t_hol = Some(now);
            r.breakdown.queue = now - r.t_enqueue;
            st.acct = Some(Acct {
                pkt: p,
                since: now,
                attempt: SimDuration::ZERO,
                done: false,
            });
            st.hol_seq = None;
            st.hol_sent = false;
            st.hol_rts = false;
        } else {
            st.acct = None;
        }
    }

    pub(super) fn on_traffic(&mut self, k: usize, now: SimTime) {
        let (n, next) = self.sources[k].fire(now);
        let s = &self.sources[k];
        let req = SendRequest {
            src: s.src,
            dst: s.dst,
            flow: s.flow,
            bytes: s.bytes,
        };
        let keep = s.policy == QueuePolicy::KeepNewest;
        for _ in 0..n {
            self.enqueue(now, req, keep);
        }
        if let Some(t) = next {
            self.push(t, Ev::Traffic(k as u32));
        }
    }

    /// The head-of-line packet leaves the MAC (success, discard or broadcast sent).
    pub(super) fn finish_hol(&mut self, i: usize, now: SimTime) {
        let st = &mut self.stations[i];
        let Some(p) = st.txop.queue.pop_front() else {
            return;
        };
        st.txop.reset();
        st.acct = None;
        let flow = self.packets[p as usize].flow;
        if let Some(&(_, k)) = self.stations[i].saturated.iter().find(|(f, _)| *f == flow) {
            let s = &self.sources[k];
            let req = SendRequest {
                src: s.src,
                dst: s.dst,
                flow: s.flow,
                bytes: s.bytes,
            };
            // Pushed directly: the head-of-line logic below takes it.
            let id = self.packets.len() as PacketId;
            self.packets.push(PacketRecord::new(id, &req, now));
            self.stations[i].txop.queue.push_back(id);
        }
        self.start_hol(i, now);
        match self.cfg.fidelity {
            // Post-backoff after every transmission (10.3.4.3).
            Fidelity::Standard => self.draw_backoff(i, now),
            Fidelity::Truetime => {
                if !self.stations[i].txop.queue.is_empty() && self.stations[i].ca.busy(now) {
                    self.draw_backoff(i, now);
                }
            }
        }
        self.update_access(i, now);
    }
}
