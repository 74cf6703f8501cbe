//! The `[network]` table: which model carries the packets (`model = ...`).

use crate::net::Network;
use crate::net::link::{LinkConfig, LinkNetwork};
use crate::net::wifi::{WifiConfig, WifiNetwork};
use crate::rng::StreamFactory;
use crate::scenario::{Loaded, ScenarioError};
use crate::time::SimDuration;

/// `[network]`: `model = "ideal" | "delay" | "loss" | "wifi80211b"` and that model's keys.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(tag = "model", rename_all = "snake_case")]
pub enum NetworkSection {
    /// Instant delivery, no loss (the link keys are accepted and must describe no delay/loss).
    Ideal(LinkConfig),
    /// Constant or random delay (`delay = {...}`), optional loss.
    Delay(LinkConfig),
    /// Bernoulli loss (`loss = p`), optional delay.
    Loss(LinkConfig),
    /// The 802.11b DCF channel (`docs/wifi.md`); its nodes must include `plant` and
    /// `controller` for control-loop kinds.
    #[serde(rename = "wifi80211b")]
    Wifi80211b(Box<WifiConfig>),
}

impl Default for NetworkSection {
    fn default() -> Self {
        NetworkSection::Ideal(LinkConfig::default())
    }
}

impl NetworkSection {
    /// Checks the section against the scenario's node names, for a run of `duration`. For the
    /// 802.11b model this includes the hard limits and the resource guards of the traffic
    /// sources ([`WifiConfig::check_load`], soft limits lifted by `l.allow_large`), before
    /// the channel is built.
    pub fn check(
        &self,
        l: &Loaded,
        nodes: &[String],
        duration: SimDuration,
    ) -> Result<(), ScenarioError> {
        if let NetworkSection::Wifi80211b(c) = self {
            c.validate().map_err(|e| wifi_error(l, c, &e))?;
            c.check_load(duration, l.allow_large)
                .map_err(|e| wifi_error(l, c, &e))?;
        }
        self.build(l, nodes, &StreamFactory::new(0, 0)).map(|_| ())
    }

    /// Builds the model with its random streams.
    pub fn build(
        &self,
        l: &Loaded,
        nodes: &[String],
        streams: &StreamFactory,
    ) -> Result<Box<dyn Network>, ScenarioError> {
        match self {
            NetworkSection::Ideal(c) | NetworkSection::Delay(c) | NetworkSection::Loss(c) => {
                if !(0.0..=1.0).contains(&c.loss) {
                    return Err(l.source().error_key(
                        "network.loss",
                        format!("probability {} is outside [0, 1]", c.loss),
                    ));
                }
                let mut net =
                    LinkNetwork::new(c, nodes, streams).map_err(|e| link_error(l, c, &e))?;
                net.set_warmup(crate::time::SimTime::ZERO + l.analysis.warmup);
                Ok(Box::new(net))
            }
            NetworkSection::Wifi80211b(c) => {
                let mut net = WifiNetwork::new(c, streams).map_err(|e| wifi_error(l, c, &e))?;
                net.set_warmup(crate::time::SimTime::ZERO + l.analysis.warmup);
                // Control-loop kinds address the endpoints by node id 0 and 1.
                for (i, name) in nodes.iter().enumerate() {
                    match net.node_id(name) {
                        Some(id) if id as usize == i => {}
                        Some(_) => {
                            return Err(l.source().error_key(
                                "network.nodes",
                                format!("node `{name}` must be number {} in [[network.nodes]] (the loop endpoints come first: {})", i + 1, nodes.join(", ")),
                            ));
                        }
                        None => {
                            return Err(l.source().error_key(
                                "network.nodes",
                                format!("no node named `{name}`: this kind needs nodes {} first in [[network.nodes]]", nodes.join(", ")),
                            ));
                        }
                    }
                }
                Ok(Box::new(net))
            }
        }
    }
}

/// Re-locates an error that toml could only place at the whole `[network]` table.
///
/// `NetworkSection` is internally tagged (`model = ...`), and serde reads such an enum through
/// a buffer that loses the spans: an error in any of its keys comes back located at the
/// table. This re-reads the file with the `model = ...` entry blanked out (same length, so
/// every offset is still the file's) as `{ network: <the model's struct> }`, which toml
/// locates precisely. Other errors pass through unchanged.
pub fn locate_network_error(l: &Loaded, e: ScenarioError) -> ScenarioError {
    #[derive(serde::Deserialize)]
    #[allow(dead_code)] // read only for its errors
    struct Only<T> {
        network: T,
    }
    // A station template's error names its key in its message (`TryFrom` cannot locate it).
    let prefix = crate::net::wifi::stations::KEY_PREFIX;
    if let Some(pos) = e.message.find(prefix)
        && let Some((key, msg)) = e.message[pos + "at ".len()..].split_once(": ")
    {
        return l.source().error_key(key, msg.to_string());
    }
    // Located at the table: the error itself, or a missing field reported as
    // `network.<field>` although it may be missing from any table inside `[network]`.
    let at_table = match e.key.as_deref() {
        Some("network") => true,
        Some(k) => k.strip_prefix("network.").is_some_and(|f| {
            !f.contains('.') && e.message.starts_with(&format!("missing field `{f}`"))
        }),
        None => false,
    };
    if !at_table {
        return e;
    }
    let Some(at) = crate::scenario::diag::locate(&l.text, "network.model") else {
        return e;
    };
    let line_end = l.text[at..].find('\n').map_or(l.text.len(), |i| at + i);
    let mut blanked = l.text.clone();
    blanked.replace_range(at..line_end, &" ".repeat(line_end - at));
    let model = toml::from_str::<toml::Table>(&l.text)
        .ok()
        .and_then(|d| d.get("network")?.get("model")?.as_str().map(str::to_string));
    let again = match model.as_deref() {
        Some("ideal" | "delay" | "loss") => toml::from_str::<Only<LinkConfig>>(&blanked).err(),
        Some("wifi80211b") => toml::from_str::<Only<WifiConfig>>(&blanked).err(),
        _ => None,
    };
    match again {
        Some(precise) => {
            let src = crate::scenario::Source {
                file: &l.path,
                text: &blanked,
            };
            let mut err = src.from_toml(&precise);
            if err.key.as_deref().is_some_and(|k| k != "network") && err.key != e.key {
                // The blanked line is never the error line; show the file's own text anyway.
                err.source_line = err
                    .location
                    .and_then(|(n, _)| l.text.lines().nth(n - 1).map(str::to_string));
                err
            } else {
                e
            }
        }
        None => e,
    }
}

/// Locates a link configuration error at the key it is about (`network.delay`,
/// `network.direction.<i>.loss`, ...).
fn link_error(l: &Loaded, c: &LinkConfig, e: &crate::net::link::LinkConfigError) -> ScenarioError {
    use crate::net::link::LinkConfigError as E;
    // `place` is "network" or "<from> -> <to>" (a direction override).
    let at = |place: &str, field: &str| match c
        .directions
        .iter()
        .position(|d| format!("{} -> {}", d.from, d.to) == place)
    {
        Some(i) => format!("network.direction.{i}.{field}"),
        None => format!("network.{field}"),
    };
    let key = match e {
        E::DuplicateNode(_) | E::EmptyNodeName => "network".to_string(),
        E::UnknownNode(n) => c
            .directions
            .iter()
            .enumerate()
            .find_map(|(i, d)| {
                (d.from == *n)
                    .then(|| format!("network.direction.{i}.from"))
                    .or_else(|| (d.to == *n).then(|| format!("network.direction.{i}.to")))
            })
            .unwrap_or_else(|| "network.direction".into()),
        E::SelfDirection(n) => c
            .directions
            .iter()
            .position(|d| d.from == *n && d.to == *n)
            .map_or("network.direction".into(), |i| {
                format!("network.direction.{i}.to")
            }),
        E::DuplicateDirection { from, to } => c
            .directions
            .iter()
            .rposition(|d| d.from == *from && d.to == *to)
            .map_or("network.direction".into(), |i| {
                format!("network.direction.{i}")
            }),
        E::LossOutOfRange { place, .. } => at(place, "loss"),
        E::UniformMinAboveMax { place, .. } | E::BadEmpiricalTable { place, .. } => {
            at(place, "delay")
        }
    };
    l.source().error_key(&key, e.to_string())
}

/// The index in the file's `[[network.nodes]]` of the node `name`, or of its template (`plant`
/// for `plant.3`).
fn file_node_index(l: &Loaded, name: &str) -> Option<usize> {
    let doc: toml::Table = toml::from_str(&l.text).ok()?;
    let nodes = doc.get("network")?.get("nodes")?.as_array()?;
    let named = |n: &str| {
        nodes
            .iter()
            .position(|t| t.get("name").and_then(|v| v.as_str()) == Some(n))
    };
    named(name).or_else(|| named(name.split('.').next()?))
}

/// Locates a wifi configuration error at the key it names. The configuration names traffic
/// sources and nodes by name (`traffic.<name>.dst`); scenario keys index them
/// (`network.traffic.0.dst`).
pub(crate) fn wifi_error(
    l: &Loaded,
    c: &WifiConfig,
    e: &crate::net::wifi::WifiConfigError,
) -> ScenarioError {
    use crate::net::wifi::WifiConfigError as E;
    let field = match e {
        E::NoNodes => "nodes".to_string(),
        E::DuplicateNode(n) => c
            .nodes
            .iter()
            .rposition(|m| m.name == *n)
            .map_or("nodes".into(), |i| format!("nodes.{i}.name")),
        E::UnknownNode { context, .. } | E::Invalid { field: context, .. } => context.clone(),
    };
    let parts: Vec<&str> = field.split('.').collect();
    let key = match parts.as_slice() {
        ["traffic", name, rest @ ..] => {
            let i = c
                .traffic
                .iter()
                .rposition(|t| t.name == *name)
                .map_or(name.to_string(), |i| i.to_string());
            std::iter::once(format!("traffic.{i}"))
                .chain(rest.iter().map(|s| s.to_string()))
                .collect::<Vec<_>>()
                .join(".")
        }
        ["nodes", idx, rest @ ..] if idx.parse::<usize>().is_ok_and(|i| i < c.nodes.len()) => {
            // An index into `c.nodes`, which for a multi-loop run is the expanded list: the
            // file's entry is the one with that name, or the template it was copied from.
            let i = idx.parse::<usize>().unwrap_or_default();
            let i = file_node_index(l, &c.nodes[i].name).unwrap_or(i);
            std::iter::once(format!("nodes.{i}"))
                .chain(rest.iter().map(|s| s.to_string()))
                .collect::<Vec<_>>()
                .join(".")
        }
        ["loss", "links", f] => {
            // The first link whose `from`/`to` is not a node, or whose probability is bad.
            let bad = c.loss.links.iter().position(|k| match *f {
                "from" => c.node_index(&k.from).is_none(),
                "to" => c.node_index(&k.to).is_none(),
                _ => !(0.0..=1.0).contains(&k.per_attempt),
            });
            bad.map_or(field.clone(), |i| format!("loss.links.{i}.{f}"))
        }
        ["mac", "cw_min/cw_max"] => {
            if (c.mac.cw_min + 1).is_power_of_two() {
                "mac.cw_max".into()
            } else {
                "mac.cw_min".into()
            }
        }
        ["mac", "*_retry_limit"] => {
            if c.mac.short_retry_limit == 0 {
                "mac.short_retry_limit".into()
            } else {
                "mac.long_retry_limit".into()
            }
        }
        _ => field.clone(),
    };
    l.source()
        .error_key(&format!("network.{key}"), e.to_string())
}
