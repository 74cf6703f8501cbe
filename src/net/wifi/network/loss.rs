//! The loss models (`[network.loss]`, `docs/wifi.md`): a frame error on a link, drawn per
//! attempt at the receiver (`per_attempt`, overridden per link by `[[network.loss.links]]`),
//! which makes the receiver see a bad FCS (then EIFS) and the sender miss its ACK; and a
//! data dropout after the MAC (`post_mac`), drawn once per delivered packet, which the MAC
//! does not see. Each draw comes from the receiver's own stream (`net.wifi.<node>.loss`,
//! `net.wifi.<node>.post_mac`), and no draw is made while the probability is zero.

use super::*;

/// The per-link frame error probabilities that differ from `loss.per_attempt`, by
/// (transmitter, receiver). Later entries override earlier ones, as the configuration lists
/// them; a symmetric entry sets both directions.
pub(super) fn link_table(cfg: &WifiConfig) -> HashMap<(u32, u32), f64> {
    let mut table = HashMap::new();
    for l in &cfg.loss.links {
        let a = cfg.node_index(&l.from).unwrap_or(0);
        let b = cfg.node_index(&l.to).unwrap_or(0);
        table.insert((a, b), l.per_attempt);
        if l.symmetric {
            table.insert((b, a), l.per_attempt);
        }
    }
    table
}

impl WifiNetwork {
    /// Whether the frame of `from` that station `to` decoded is destroyed on the link.
    pub(super) fn lost_on_link(&mut self, from: u32, to: usize) -> bool {
        let p = if self.link_loss.is_empty() {
            self.cfg.loss.per_attempt
        } else {
            self.link_loss
                .get(&(from, to as u32))
                .copied()
                .unwrap_or(self.cfg.loss.per_attempt)
        };
        if p <= 0.0 {
            return false;
        }
        let x: f64 = self.rngs[to].loss.random();
        x < p
    }

    /// Whether the packet the MAC of station `j` delivered is dropped before its application.
    pub(super) fn post_mac_lost(&mut self, j: usize) -> bool {
        let p = self.cfg.loss.post_mac;
        if p <= 0.0 {
            return false;
        }
        let x: f64 = self.rngs[j].post_mac.random();
        x < p
    }
}
