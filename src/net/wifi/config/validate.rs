//! [`WifiConfig::validate`] and the other checks and derived figures of a configuration:
//! node names, value ranges, probabilities.

use super::*;

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> WifiConfigError {
    WifiConfigError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

fn check_prob(field: &str, p: f64) -> Result<(), WifiConfigError> {
    if (0.0..=1.0).contains(&p) {
        Ok(())
    } else {
        Err(invalid(field, format!("probability {p} not in [0, 1]")))
    }
}

impl WifiConfig {
    /// Parses the TOML body of a `[network]` table (without the `model` key).
    pub fn from_toml_str(text: &str) -> Result<WifiConfig, toml::de::Error> {
        toml::from_str(text)
    }

    /// The id of the node named `name`.
    pub fn node_index(&self, name: &str) -> Option<u32> {
        self.nodes
            .iter()
            .position(|n| n.name == name)
            .map(|i| i as u32)
    }

    fn node(&self, context: &str, name: &str) -> Result<u32, WifiConfigError> {
        self.node_index(name)
            .ok_or_else(|| WifiConfigError::UnknownNode {
                context: context.to_string(),
                name: name.to_string(),
            })
    }

    /// The position of each node (m): its `position_m`, or `[i, 0, 0]` for node `i` without
    /// one.
    pub fn positions_m(&self) -> impl Iterator<Item = [f64; 3]> + '_ {
        self.nodes
            .iter()
            .enumerate()
            .map(|(i, n)| n.position_m.unwrap_or([i as f64, 0.0, 0.0]))
    }

    /// Checks names and ranges.
    pub fn validate(&self) -> Result<(), WifiConfigError> {
        if self.nodes.is_empty() {
            return Err(WifiConfigError::NoNodes);
        }
        if self.nodes.len() > MAX_STATIONS {
            return Err(invalid(
                "nodes",
                format!(
                    "{} nodes exceed the limit of {MAX_STATIONS} stations (a hard limit, \
                     docs/limits.md)",
                    self.nodes.len()
                ),
            ));
        }
        let mut names = std::collections::HashSet::with_capacity(self.nodes.len());
        for (i, n) in self.nodes.iter().enumerate() {
            if !names.insert(n.name.as_str()) {
                return Err(WifiConfigError::DuplicateNode(n.name.clone()));
            }
            if let Some(p) = n.position_m
                && p.iter().any(|x| !x.is_finite() || x.abs() > MAX_POSITION_M)
            {
                return Err(invalid(
                    format!("nodes.{i}.position_m"),
                    format!(
                        "{p:?}: every coordinate must be a finite number within \
                         ±{MAX_POSITION_M:e} m (a hard limit: propagation delays stay far from \
                         64-bit overflow)"
                    ),
                ));
            }
        }
        if self.phy.basic_rates.is_empty() {
            return Err(invalid("phy.basic_rates", "must not be empty"));
        }
        if self.phy.slot.is_zero() {
            return Err(invalid("phy.slot", "must be positive"));
        }
        for (f, v) in [
            ("phy.slot", Some(self.phy.slot)),
            ("phy.sifs", Some(self.phy.sifs)),
            ("phy.preamble_detection", Some(self.phy.preamble_detection)),
            ("phy.cca_busy_delay", Some(self.phy.cca_busy_delay)),
            ("mac.ack_timeout", self.mac.ack_timeout),
            ("truetime.ack_timeout", Some(self.truetime.ack_timeout)),
        ] {
            if let Some(v) = v
                && v > MAX_TIMING
            {
                return Err(invalid(
                    f,
                    format!(
                        "{v} is longer than {MAX_TIMING} (a hard limit: the standard values are \
                         microseconds, and every IFS sum must stay far from 64-bit overflow)"
                    ),
                ));
            }
        }
        self.check_delay_spread()?;
        let m = &self.mac;
        if !(m.cw_min + 1).is_power_of_two() || !(m.cw_max + 1).is_power_of_two() {
            return Err(invalid("mac.cw_min/cw_max", "must be 2^k - 1"));
        }
        if m.cw_max < m.cw_min || m.cw_max > 65535 {
            return Err(invalid("mac.cw_max", "must be in [cw_min, 65535]"));
        }
        if m.short_retry_limit == 0 || m.long_retry_limit == 0 {
            return Err(invalid("mac.*_retry_limit", "must be at least 1 attempt"));
        }
        if m.queue_length == 0 {
            return Err(invalid("mac.queue_length", "must be at least 1"));
        }
        check_prob("loss.per_attempt", self.loss.per_attempt)?;
        check_prob("loss.post_mac", self.loss.post_mac)?;
        for l in &self.loss.links {
            self.node("loss.links.from", &l.from)?;
            self.node("loss.links.to", &l.to)?;
            check_prob("loss.links.per_attempt", l.per_attempt)?;
        }
        if let Some(pl) = &self.path_loss {
            for (f, v) in [
                ("tx_power_dbm", pl.tx_power_dbm),
                ("reference_loss_db", pl.reference_loss_db),
                ("exponent", pl.exponent),
                ("rx_threshold_dbm", pl.rx_threshold_dbm),
            ] {
                if !v.is_finite() {
                    return Err(invalid(format!("path_loss.{f}"), "not finite"));
                }
            }
        }
        if self.truetime.min_frame_bits == 0 {
            return Err(invalid("truetime.min_frame_bits", "must be positive"));
        }
        for (i, t) in self.traffic.iter().enumerate() {
            let ctx = format!("traffic.{}", t.name);
            if self.traffic[..i].iter().any(|u| u.name == t.name) {
                return Err(invalid(ctx, "duplicate traffic source name"));
            }
            let src = self.node(&format!("{ctx}.src"), &t.src)?;
            if let DstName::Node(d) = &t.dst {
                let dst = self.node(&format!("{ctx}.dst"), d)?;
                if dst == src {
                    return Err(invalid(format!("{ctx}.dst"), "equals src"));
                }
            }
            if t.bytes == 0 || t.bytes > crate::net::wifi::phy::sizes::MAX_MSDU {
                return Err(invalid(format!("{ctx}.bytes"), "must be in [1, 2304]"));
            }
            let allowed: &[&str] = match t.kind {
                TrafficKind::Saturated => &[],
                TrafficKind::Periodic => &["period", "count"],
                TrafficKind::Poisson => &["rate_per_s"],
                TrafficKind::OnOff => &["period", "count", "on", "off"],
                TrafficKind::Disturbance => &["period", "count", "d"],
            };
            let given = [
                ("period", t.period.is_some()),
                ("count", t.count.is_some()),
                ("rate_per_s", t.rate_per_s.is_some()),
                ("on", t.on.is_some()),
                ("off", t.off.is_some()),
                ("d", t.d.is_some()),
            ];
            for (f, g) in given {
                if g && !allowed.contains(&f) {
                    return Err(invalid(
                        format!("{ctx}.{f}"),
                        format!("does not apply to kind {:?}", t.kind),
                    ));
                }
            }
            let needs = |f: &str, ok: bool| -> Result<(), WifiConfigError> {
                if ok {
                    Ok(())
                } else {
                    Err(invalid(format!("{ctx}.{f}"), "required for this kind"))
                }
            };
            match t.kind {
                TrafficKind::Periodic => needs("period", t.period.is_some())?,
                TrafficKind::Poisson => needs("rate_per_s", t.rate_per_s.is_some())?,
                TrafficKind::OnOff => {
                    needs("period", t.period.is_some())?;
                    needs("on", t.on.is_some())?;
                    needs("off", t.off.is_some())?;
                }
                _ => {}
            }
            if t.period.is_some_and(|p| p.is_zero()) {
                return Err(invalid(format!("{ctx}.period"), "must be positive"));
            }
            if t.count == Some(0) {
                return Err(invalid(format!("{ctx}.count"), "must be at least 1"));
            }
            if let Some(r) = t.rate_per_s
                && (!r.is_finite() || r <= 0.0)
            {
                return Err(invalid(format!("{ctx}.rate_per_s"), "must be positive"));
            }
            if let Some(d) = t.d {
                check_prob(&format!("{ctx}.d"), d)?;
            }
            if t.on.is_some_and(|p| p.is_zero()) {
                return Err(invalid(format!("{ctx}.on"), "must be positive"));
            }
            if let (Some(on), Some(off)) = (t.on, t.off)
                && on.checked_add(off).is_none()
            {
                return Err(invalid(
                    format!("{ctx}.off"),
                    format!("on + off = {on} + {off} overflows 64-bit nanoseconds"),
                ));
            }
        }
        self.longest_step()?;
        Ok(())
    }

    /// The longest interval the channel ever schedules ahead of the current instant: a
    /// deferral (EIFS + `slot * cw_max`), a frame with its propagation (airtime + largest
    /// delay + CCA delay), an ACK/CTS timeout, a NAV. Every sum is checked: an overflow is an
    /// error at the key that causes it (with the bounds of [`validate`](Self::validate) it
    /// cannot happen, and the sum stays below a few hours).
    pub fn longest_step(&self) -> Result<SimDuration, WifiConfigError> {
        use crate::net::wifi::phy::{sizes, truetime_airtime, txtime_with};
        let over = |f: &str, what: &str| invalid(f, format!("{what} overflows 64-bit nanoseconds"));
        let p = &self.phy;
        let difs = p
            .slot
            .checked_mul(2)
            .and_then(|d| d.checked_add(p.sifs))
            .ok_or_else(|| over("phy.sifs", "DIFS = SIFS + 2 slots"))?;
        let ack_r1 = txtime_with(p.preamble, sizes::ACK, Rate::R1);
        let eifs = difs
            .checked_add(p.sifs)
            .and_then(|d| d.checked_add(ack_r1))
            .ok_or_else(|| over("phy.sifs", "EIFS = SIFS + DIFS + ACK time"))?;
        let backoff = p
            .slot
            .checked_mul(u64::from(self.mac.cw_max))
            .ok_or_else(|| over("phy.slot", "slot * cw_max"))?;
        let deferral = eifs
            .checked_add(backoff)
            .ok_or_else(|| over("phy.slot", "EIFS + slot * cw_max"))?;
        let llc = if self.mac.llc_snap {
            sizes::LLC_SNAP
        } else {
            0
        };
        let largest = sizes::MAX_MSDU + sizes::DATA_HEADER + sizes::FCS + llc;
        let airtime = txtime_with(p.preamble, largest, Rate::R1).max(truetime_airtime(
            8 * u64::from(sizes::MAX_MSDU),
            u64::from(self.truetime.min_frame_bits),
            Rate::R1,
        ));
        // Positions are within ±MAX_POSITION_M: no two nodes are farther apart than the
        // diagonal of that cube.
        let span = self.positions_m().fold(0.0f64, |m, q| {
            m.max(q.iter().fold(0.0f64, |a, x| a.max(x.abs())))
        });
        let delay = SimDuration::checked_from_secs_f64(
            2.0 * span * 3f64.sqrt() / crate::net::wifi::medium::SPEED_OF_LIGHT_M_PER_S,
        )
        .ok_or_else(|| over("nodes", "the propagation delay"))?;
        let frame = airtime
            .checked_add(delay)
            .and_then(|d| d.checked_add(p.cca_busy_delay.min(airtime)))
            .ok_or_else(|| over("nodes", "airtime + propagation delay"))?;
        let ack_timeout = p
            .sifs
            .checked_add(p.slot)
            .and_then(|d| d.checked_add(p.preamble.duration()))
            .ok_or_else(|| over("phy.sifs", "SIFS + slot + preamble (ACK timeout)"))?
            .max(self.mac.ack_timeout.unwrap_or_default())
            .max(self.truetime.ack_timeout);
        // The Duration/ID field is at most 32767 us.
        let nav = SimDuration::from_micros(32_767);
        Ok(deferral.max(frame).max(ack_timeout).max(nav))
    }

    /// Checks that no two nodes are so far apart that a frame's last signal start could come
    /// after its first signal end. The model walks a frame's arrivals as every start (first
    /// energy plus the CCA busy delay) in order of propagation delay, then every end
    /// (`Arrivals` in `network/mod.rs`), so the spread of the delays from one transmitter must
    /// stay below the shortest frame's airtime less the CCA busy delay: the PLCP preamble and
    /// header alone (96 us short, 192 us long) in `standard` fidelity, and in `truetime` an
    /// ACK-sized frame at 11 Mbit/s padded to `min_frame_bits`. In `standard` fidelity that is
    /// about 28 km (long preamble: 57 km) less the CCA delay's 300 m per microsecond; 802.11's
    /// DCF is not meant for such distances (its slot leaves about 1 us, 300 m, of
    /// propagation). The bounding box of the positions is checked first, the pairs only when
    /// its diagonal is too long.
    fn check_delay_spread(&self) -> Result<(), WifiConfigError> {
        if !self.phy.propagation {
            return Ok(());
        }
        let shortest = match self.fidelity {
            Fidelity::Standard => self.phy.preamble.duration(),
            Fidelity::Truetime => crate::net::wifi::phy::truetime_airtime(
                8 * 14,
                u64::from(self.truetime.min_frame_bits),
                Rate::R11,
            ),
        };
        // The CCA delay is capped at the frame's airtime less 1 ns where it is applied.
        let cca = self.phy.cca_busy_delay.min(SimDuration::from_nanos(
            shortest.as_nanos().saturating_sub(1),
        ));
        let limit = SimDuration::from_nanos(shortest.as_nanos() - cca.as_nanos());
        let pos: Vec<[f64; 3]> = self.positions_m().collect();
        let c = crate::net::wifi::medium::SPEED_OF_LIGHT_M_PER_S;
        let delay = |d: f64| SimDuration::from_secs_f64(d / c);
        let dist = crate::net::wifi::medium::distance_m;
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in &pos {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if pos.is_empty() || delay(dist(lo, hi)) < limit {
            return Ok(());
        }
        for (i, &p) in pos.iter().enumerate() {
            for (j, &q) in pos.iter().enumerate().skip(i + 1) {
                let d = dist(p, q);
                if delay(d) >= limit {
                    return Err(invalid(
                        format!("nodes.{j}.position_m"),
                        format!(
                            "`{}` is {d:.0} m from `{}`: {} of propagation, not below the \
                             shortest frame's airtime ({shortest}) less the CCA busy delay \
                             ({cca}), which the model needs (every signal start of a frame \
                             before its first end; docs/limits.md); place the nodes within {} m \
                             of each other",
                            self.nodes[j].name,
                            self.nodes[i].name,
                            delay(d),
                            (limit.as_secs_f64() * c).floor()
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Checks what the traffic sources of a run of `duration` would generate, before any work:
    /// each source's packet rate (at most [`MAX_SOURCE_RATE_PER_S`]) and the packets of the
    /// whole run (at most [`MAX_RUN_PACKETS`]); both are soft limits, skipped when
    /// `allow_large`. Also checks (always) that the run's last instant plus the longest step
    /// the channel schedules ahead fits in 64-bit nanoseconds. Returns the estimate: an upper
    /// bound for periodic, on/off and disturbance sources (every draw enqueues), the expected
    /// count for Poisson ones; saturated sources are bounded by the channel itself: with path
    /// loss, one packet per airtime of its DATA frame for each (a station sends one frame at
    /// a time), and where every station hears every other one packet per DIFS + airtime for
    /// all of them together (the channel carries one frame at a time).
    pub fn check_load(
        &self,
        duration: SimDuration,
        allow_large: bool,
    ) -> Result<u64, WifiConfigError> {
        use crate::net::wifi::phy::{sizes, truetime_airtime, txtime_with};
        let step = self.longest_step()?;
        if duration.checked_add(step).is_none() {
            return Err(invalid(
                "nodes",
                format!(
                    "the run ({duration}) plus the channel's longest step ({step}) overflows 64-bit nanoseconds"
                ),
            ));
        }
        let ns = |d: SimDuration| u128::from(d.as_nanos());
        let mut total: u128 = 0;
        // (packets, field) of the source that contributes most.
        let mut largest: Option<(u128, String)> = None;
        // (window, DATA airtime, key) of each saturated source of an all-hear-all channel.
        let mut saturated: Vec<(SimDuration, SimDuration, String)> = Vec::new();
        for t in &self.traffic {
            let ctx = format!("traffic.{}", t.name);
            // A source fires from `start` to the end of the run, both included.
            let window = duration.checked_sub(t.start);
            let (packets, field): (u128, String) = match t.kind {
                TrafficKind::Saturated => {
                    let air = match self.fidelity {
                        Fidelity::Standard => {
                            let llc = if self.mac.llc_snap {
                                sizes::LLC_SNAP
                            } else {
                                0
                            };
                            let mpdu = t.bytes + sizes::DATA_HEADER + sizes::FCS + llc;
                            txtime_with(self.phy.preamble, mpdu, self.phy.data_rate)
                        }
                        Fidelity::Truetime => truetime_airtime(
                            8 * u64::from(t.bytes),
                            u64::from(self.truetime.min_frame_bits),
                            self.phy.data_rate,
                        ),
                    };
                    let Some(w) = window else { continue };
                    if self.path_loss.is_none() {
                        // Counted below, for all saturated sources together.
                        saturated.push((w, air, format!("{ctx}.kind")));
                        continue;
                    }
                    (ns(w) / ns(air).max(1) + 1, format!("{ctx}.kind"))
                }
                TrafficKind::Poisson => {
                    let r = t.rate_per_s.unwrap_or(0.0);
                    if r > MAX_SOURCE_RATE_PER_S && !allow_large {
                        return Err(invalid(
                            format!("{ctx}.rate_per_s"),
                            format!(
                                "{r:.0} packets/s exceeds the limit of {MAX_SOURCE_RATE_PER_S:.0} \
                                 packets/s per traffic source (pass --allow-large to lift it, \
                                 docs/limits.md)"
                            ),
                        ));
                    }
                    let p = window.map_or(0.0, |w| (r * w.as_secs_f64()).ceil());
                    // Saturates at u128::MAX for an absurd product (only with allow_large).
                    (p as u128, format!("{ctx}.rate_per_s"))
                }
                TrafficKind::Periodic | TrafficKind::OnOff | TrafficKind::Disturbance => {
                    let period = t.period.unwrap_or(match t.kind {
                        TrafficKind::Disturbance => SimDuration::from_millis(50),
                        _ => SimDuration::from_secs(1),
                    });
                    let count = t.count.unwrap_or(1);
                    let firings_per_s = 1e9 / period.as_nanos().max(1) as f64;
                    let rate = f64::from(count) * firings_per_s;
                    let field = if firings_per_s > MAX_SOURCE_RATE_PER_S || count == 1 {
                        format!("{ctx}.period")
                    } else {
                        format!("{ctx}.count")
                    };
                    if rate > MAX_SOURCE_RATE_PER_S && !allow_large {
                        return Err(invalid(
                            field,
                            format!(
                                "{rate:.0} packets/s ({count} every {period}) exceeds the limit of \
                                 {MAX_SOURCE_RATE_PER_S:.0} packets/s per traffic source (pass \
                                 --allow-large to lift it, docs/limits.md)"
                            ),
                        ));
                    }
                    let firings = window.map_or(0, |w| ns(w) / ns(period).max(1) + 1);
                    (u128::from(count) * firings, field)
                }
            };
            total = total.saturating_add(packets);
            if largest.as_ref().is_none_or(|(p, _)| packets > *p) {
                largest = Some((packets, field));
            }
        }
        // Where every station hears every other, the channel carries one DATA frame at a time
        // (DIFS, then the frame): saturated sources together finish about one packet per
        // DIFS + airtime of their shortest frame over the longest window, plus the one each
        // holds at the end. The key is that of the source with the longest window.
        if let Some((w, _, field)) = saturated.iter().max_by_key(|(w, _, _)| *w).cloned() {
            // `longest_step` has checked DIFS; zero (a larger estimate) cannot happen.
            let difs = match self.fidelity {
                Fidelity::Standard => self
                    .phy
                    .slot
                    .checked_mul(2)
                    .and_then(|d| d.checked_add(self.phy.sifs))
                    .unwrap_or_default(),
                Fidelity::Truetime => SimDuration::ZERO,
            };
            let air = saturated
                .iter()
                .map(|(_, a, _)| *a)
                .min()
                .unwrap_or_default();
            let gap = difs.checked_add(air).unwrap_or(air);
            let packets = ns(w) / ns(gap).max(1) + saturated.len() as u128;
            total = total.saturating_add(packets);
            if largest.as_ref().is_none_or(|(p, _)| packets > *p) {
                largest = Some((packets, field));
            }
        }
        if total > u128::from(MAX_RUN_PACKETS)
            && !allow_large
            && let Some((packets, field)) = largest
        {
            let name = field.rsplit_once('.').map_or(field.as_str(), |(a, _)| a);
            return Err(invalid(
                field.clone(),
                format!(
                    "the traffic sources would generate up to {total} packets in {duration} \
                     ({name}: {packets} packets), over the limit of {MAX_RUN_PACKETS} packets \
                     per run (pass --allow-large to lift it, docs/limits.md)"
                ),
            ));
        }
        Ok(u64::try_from(total).unwrap_or(u64::MAX))
    }
}
