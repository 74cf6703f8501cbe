//! Station templates: `[[network.stations]]` expands into ordinary `[[network.nodes]]` and
//! `[[network.traffic]]` entries while the scenario is read (`docs/wifi.md`, "Station
//! templates").
//!
//! The expansion is exactly a listing: template i's stations `<name>0 .. <name>{count-1}` are
//! appended to the node list after the listed nodes (and after the stations of templates
//! before it), each with its position from the placement; a template with `traffic` appends one
//! source per station, named like the station, with `src` the station, after the listed
//! sources. Node ids, flows (1000 + index in the source list, unless given), random streams
//! (keyed by node and source names) are therefore those of the same list written by hand.
//! The resolved scenario (`kairos explain`) shows the expanded lists and no `stations`.

use std::f64::consts::TAU;

use rand::Rng;
use serde::Deserialize;

use super::config::{
    DstName, LossConfig, MAX_STATIONS, MacConfig, NodeConfig, PathLossConfig, PhyConfig,
    QueuePolicy, TrafficConfig, TrafficKind, TrueTimeConfig, WifiConfig,
};
use crate::rng::StreamFactory;
use crate::time::SimDuration;

/// `[network]` of `model = "wifi80211b"` as written: [`WifiConfig`] plus `stations`.
#[derive(Clone, Debug, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(rename = "WifiConfig")]
pub struct WifiConfigInput {
    /// Model fidelity: `"standard"` (default) or `"truetime"`.
    #[serde(default)]
    pub fidelity: super::config::Fidelity,
    /// The nodes, in NodeId order (ids are indices in this list); the stations of the
    /// templates follow them.
    #[serde(default)]
    pub nodes: Vec<NodeConfig>,
    /// Station templates (`docs/wifi.md`): `count` stations named `<name>0 ..`, placed by
    /// `placement`, each optionally with a traffic source.
    #[serde(default)]
    pub stations: Vec<StationTemplate>,
    /// PHY parameters.
    #[serde(default)]
    pub phy: PhyConfig,
    /// MAC parameters.
    #[serde(default)]
    pub mac: MacConfig,
    /// Loss models.
    #[serde(default)]
    pub loss: LossConfig,
    /// Optional log-distance path loss.
    #[serde(default)]
    pub path_loss: Option<PathLossConfig>,
    /// Traffic sources; the templates' sources follow them.
    #[serde(default)]
    pub traffic: Vec<TrafficConfig>,
    /// Parameters of the `truetime` fidelity mode.
    #[serde(default)]
    pub truetime: TrueTimeConfig,
}

/// One `[[network.stations]]` entry.
#[derive(Clone, Debug, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct StationTemplate {
    /// Stations are `<name>0 .. <name>{count-1}`.
    pub name: String,
    /// Number of stations, at least 1.
    pub count: u32,
    /// Where they stand.
    pub placement: Placement,
    /// One traffic source per station (the keys of `[[network.traffic]]` without `name` and
    /// `src`: the source is named like its station and sends from it).
    #[serde(default)]
    pub traffic: Option<StationTraffic>,
}

/// A 3-vector in metres, or a number meaning that many metres along +x.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(untagged)]
pub enum Step {
    /// `[dx, dy, dz]`.
    Vector([f64; 3]),
    /// `d`: `[d, 0, 0]`.
    AlongX(f64),
}

impl Step {
    fn vector(self) -> [f64; 3] {
        match self {
            Step::Vector(v) => v,
            Step::AlongX(d) => [d, 0.0, 0.0],
        }
    }
}

/// A spacing of a grid: a number (the same along x and y) or `[dx, dy]`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(untagged)]
pub enum GridSpacing {
    /// `[dx, dy]`.
    Pair([f64; 2]),
    /// `d`: `[d, d]`.
    Same(f64),
}

/// Where a template's stations stand (station k of `count`, 0-based).
#[derive(Clone, Debug, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Placement {
    /// Evenly on a circle in the z = center plane, counter-clockwise from angle 0:
    /// `center + r (cos 2πk/count, sin 2πk/count, 0)`.
    Circle {
        /// r > 0.
        radius_m: f64,
        /// Centre (default the origin).
        #[serde(default)]
        center_m: [f64; 3],
    },
    /// On a line: `start + k spacing`.
    Line {
        /// Station 0.
        start_m: [f64; 3],
        /// The step between neighbours: `[dx, dy, dz]` or a number along +x.
        spacing_m: Step,
    },
    /// Row by row on a grid in the z = origin plane: `origin + (k mod columns) dx x̂ +
    /// (k div columns) dy ŷ`.
    Grid {
        /// Station 0.
        origin_m: [f64; 3],
        /// `[dx, dy]` or one number for both.
        spacing_m: GridSpacing,
        /// Stations per row, at least 1.
        columns: u32,
    },
    /// Uniform in the box [min, max] (each coordinate independently), from the stream
    /// `net.stations.<name>.placement` of `seed`: the same positions in every run of a sweep
    /// (a topology, not a random variable of the run; sweep `seed` to vary it).
    Random {
        /// Lower corner.
        min_m: [f64; 3],
        /// Upper corner.
        max_m: [f64; 3],
        /// Seed of the positions (default 1).
        #[serde(default = "default_seed")]
        seed: u64,
    },
}

fn default_seed() -> u64 {
    1
}

/// `[network.stations.traffic]`: a traffic source's keys without `name` and `src`.
#[derive(Clone, Debug, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct StationTraffic {
    /// Source kind.
    pub kind: TrafficKind,
    /// Destination node name or `"broadcast"`.
    pub dst: DstName,
    /// MSDU size in bytes (default 1500).
    #[serde(default = "default_bytes")]
    pub bytes: u32,
    /// Flow id (default 1000 + index of the source in the list; given, every station's source
    /// uses it).
    #[serde(default)]
    pub flow: Option<u32>,
    /// First instant (default `"0 s"`).
    #[serde(default)]
    pub start: SimDuration,
    /// Period (periodic, on_off, disturbance).
    #[serde(default)]
    pub period: Option<SimDuration>,
    /// Frames per period / per successful draw.
    #[serde(default)]
    pub count: Option<u32>,
    /// Mean arrival rate (poisson).
    #[serde(default)]
    pub rate_per_s: Option<f64>,
    /// On duration (on_off).
    #[serde(default)]
    pub on: Option<SimDuration>,
    /// Off duration (on_off).
    #[serde(default)]
    pub off: Option<SimDuration>,
    /// Threshold d of the disturbance draw.
    #[serde(default)]
    pub d: Option<f64>,
    /// Queue policy of this flow (default `"fifo"`).
    #[serde(default)]
    pub queue: QueuePolicy,
}

fn default_bytes() -> u32 {
    1500
}

/// The position of station `k` of `count` in `p` (`rng`: the random placement's stream).
fn position(p: &Placement, k: u32, count: u32, rng: &mut impl Rng) -> [f64; 3] {
    let kf = f64::from(k);
    match p {
        Placement::Circle { radius_m, center_m } => {
            let th = TAU * kf / f64::from(count);
            [
                center_m[0] + radius_m * th.cos(),
                center_m[1] + radius_m * th.sin(),
                center_m[2],
            ]
        }
        Placement::Line { start_m, spacing_m } => {
            let d = spacing_m.vector();
            [
                start_m[0] + kf * d[0],
                start_m[1] + kf * d[1],
                start_m[2] + kf * d[2],
            ]
        }
        Placement::Grid {
            origin_m,
            spacing_m,
            columns,
        } => {
            let [dx, dy] = match *spacing_m {
                GridSpacing::Pair(p) => p,
                GridSpacing::Same(d) => [d, d],
            };
            let c = (*columns).max(1);
            [
                origin_m[0] + f64::from(k % c) * dx,
                origin_m[1] + f64::from(k / c) * dy,
                origin_m[2],
            ]
        }
        Placement::Random { min_m, max_m, .. } => {
            let mut v = [0.0; 3];
            for i in 0..3 {
                let u: f64 = rng.random();
                v[i] = min_m[i] + u * (max_m[i] - min_m[i]);
            }
            v
        }
    }
}

/// The checks of one template, as `(key under network.stations.<i>, message)`.
/// What is wrong with a station template ([`StationError`]); [`StationProblem::key`] is the
/// key of the template it is at.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StationProblem {
    /// A name that is empty, too long or has other characters.
    #[error("`{0}`: a template name is 1 to 64 letters, digits, `_`, `-` or `.`")]
    BadName(String),
    /// `count = 0`.
    #[error("must be at least 1")]
    ZeroCount,
    /// More than [`MAX_STATIONS`] stations with those of the templates before.
    #[error(
        "{count} stations here after {before} before: above the limit of {MAX_STATIONS} stations (a hard limit, docs/limits.md)"
    )]
    TooMany {
        /// This template's count.
        count: u32,
        /// The nodes and stations before it.
        before: usize,
    },
    /// A circle's radius that is not a positive number.
    #[error("must be a positive number of metres")]
    Radius,
    /// A non-finite coordinate; the key of the placement's field.
    #[error("must be finite")]
    NotFinite(&'static str),
    /// A grid of zero columns.
    #[error("must be at least 1")]
    ZeroColumns,
    /// A random box whose `max_m` is below its `min_m` in a coordinate.
    #[error("coordinate {coordinate} is below min_m's ({max} < {min})")]
    MaxBelowMin {
        /// The coordinate (from 1).
        coordinate: usize,
        /// `max_m`'s.
        max: f64,
        /// `min_m`'s.
        min: f64,
    },
    /// A station named as a node.
    #[error("station `{0}` collides with a node of the same name")]
    NodeCollision(String),
    /// A station's traffic source named as another traffic source.
    #[error("station `{0}`'s traffic source collides with a traffic source of the same name")]
    TrafficCollision(String),
}

impl StationProblem {
    /// The key, in the template, of what is wrong.
    pub fn key(&self) -> &'static str {
        match self {
            StationProblem::BadName(_)
            | StationProblem::NodeCollision(_)
            | StationProblem::TrafficCollision(_) => "name",
            StationProblem::ZeroCount | StationProblem::TooMany { .. } => "count",
            StationProblem::Radius => "placement.radius_m",
            StationProblem::NotFinite(k) => k,
            StationProblem::ZeroColumns => "placement.columns",
            StationProblem::MaxBelowMin { .. } => "placement.max_m",
        }
    }
}

/// Why the station templates cannot be expanded ([`WifiConfig`]'s `TryFrom`). Shown as
/// `at network.stations.<i>.<key>: <problem>` ([`KEY_PREFIX`]): deserialisation keeps only the
/// message, and the scenario layer moves it to that key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{KEY_PREFIX}{station}.{}: {problem}", .problem.key())]
pub struct StationError {
    /// The template (from 0).
    pub station: usize,
    /// What is wrong.
    pub problem: StationProblem,
}

fn check(t: &StationTemplate, before: usize) -> Result<(), StationProblem> {
    let e = Err;
    if t.name.is_empty()
        || t.name.len() > 64
        || !t
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c))
    {
        return e(StationProblem::BadName(t.name.clone()));
    }
    if t.count == 0 {
        return e(StationProblem::ZeroCount);
    }
    if before + t.count as usize > MAX_STATIONS {
        return e(StationProblem::TooMany {
            count: t.count,
            before,
        });
    }
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    match &t.placement {
        Placement::Circle { radius_m, center_m } => {
            if !(radius_m.is_finite() && *radius_m > 0.0) {
                return e(StationProblem::Radius);
            }
            if !finite(center_m) {
                return e(StationProblem::NotFinite("placement.center_m"));
            }
        }
        Placement::Line { start_m, spacing_m } => {
            if !finite(start_m) {
                return e(StationProblem::NotFinite("placement.start_m"));
            }
            if !finite(&spacing_m.vector()) {
                return e(StationProblem::NotFinite("placement.spacing_m"));
            }
        }
        Placement::Grid {
            origin_m,
            spacing_m,
            columns,
        } => {
            if *columns == 0 {
                return e(StationProblem::ZeroColumns);
            }
            if !finite(origin_m) {
                return e(StationProblem::NotFinite("placement.origin_m"));
            }
            let s = match *spacing_m {
                GridSpacing::Pair(p) => p,
                GridSpacing::Same(d) => [d, d],
            };
            if !finite(&s) {
                return e(StationProblem::NotFinite("placement.spacing_m"));
            }
        }
        Placement::Random { min_m, max_m, .. } => {
            if !finite(min_m) || !finite(max_m) {
                return e(StationProblem::NotFinite("placement.min_m"));
            }
            if let Some(i) = (0..3).find(|&i| max_m[i] < min_m[i]) {
                return e(StationProblem::MaxBelowMin {
                    coordinate: i + 1,
                    max: max_m[i],
                    min: min_m[i],
                });
            }
        }
    }
    Ok(())
}

/// The prefix of an expansion error: the key it is located at. [`TryFrom`] cannot return a
/// located error, so the message starts with `at network.stations.<i>.<key>: ` and the
/// scenario layer moves it there (`experiment::network_section::locate_network_error`).
pub const KEY_PREFIX: &str = "at network.stations.";

impl TryFrom<WifiConfigInput> for WifiConfig {
    type Error = StationError;

    fn try_from(w: WifiConfigInput) -> Result<WifiConfig, StationError> {
        let mut nodes = w.nodes;
        let mut traffic = w.traffic;
        for (i, t) in w.stations.iter().enumerate() {
            let at = |problem| StationError {
                station: i,
                problem,
            };
            check(t, nodes.len()).map_err(at)?;
            let mut rng = match t.placement {
                Placement::Random { seed, .. } => StreamFactory::new(seed, 0)
                    .stream(&format!("net.stations.{}.placement", t.name)),
                _ => StreamFactory::new(0, 0).stream("unused"),
            };
            for k in 0..t.count {
                let name = format!("{}{k}", t.name);
                if nodes.iter().any(|n| n.name == name) {
                    return Err(at(StationProblem::NodeCollision(name)));
                }
                let pos = position(&t.placement, k, t.count, &mut rng);
                if let Some(tr) = &t.traffic {
                    if traffic.iter().any(|s| s.name == name) {
                        return Err(at(StationProblem::TrafficCollision(name)));
                    }
                    traffic.push(TrafficConfig {
                        name: name.clone(),
                        kind: tr.kind,
                        src: name.clone(),
                        dst: tr.dst.clone(),
                        bytes: tr.bytes,
                        flow: tr.flow,
                        start: tr.start,
                        period: tr.period,
                        count: tr.count,
                        rate_per_s: tr.rate_per_s,
                        on: tr.on,
                        off: tr.off,
                        d: tr.d,
                        queue: tr.queue,
                    });
                }
                nodes.push(NodeConfig {
                    name,
                    position_m: Some(pos),
                });
            }
        }
        Ok(WifiConfig {
            fidelity: w.fidelity,
            nodes,
            phy: w.phy,
            mac: w.mac,
            loss: w.loss,
            path_loss: w.path_loss,
            traffic,
            truetime: w.truetime,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // A test helper: a TOML error and a station error, both as the message the tests read.
    fn expand(text: &str) -> Result<WifiConfig, String> {
        let input: WifiConfigInput = toml::from_str(text).map_err(|e| e.to_string())?;
        WifiConfig::try_from(input).map_err(|e| e.to_string())
    }

    #[test]
    fn each_placement_puts_station_k_where_its_formula_says() {
        let c = expand(
            r#"
            [[stations]]
            name = "c"
            count = 4
            placement = { kind = "circle", radius_m = 2.0, center_m = [1.0, 1.0, 0.5] }
            [[stations]]
            name = "l"
            count = 3
            placement = { kind = "line", start_m = [0.0, 5.0, 0.0], spacing_m = 1.5 }
            [[stations]]
            name = "g"
            count = 5
            placement = { kind = "grid", origin_m = [0.0, 0.0, 1.0], spacing_m = [2.0, 3.0], columns = 2 }
            "#,
        )
        .unwrap();
        let p: Vec<(String, [f64; 3])> = c
            .nodes
            .iter()
            .map(|n| (n.name.clone(), n.position_m.unwrap()))
            .collect();
        let near = |a: [f64; 3], b: [f64; 3]| (0..3).all(|i| (a[i] - b[i]).abs() < 1e-12);
        // Circle: angle 0, 90, 180, 270 degrees, counter-clockwise.
        assert_eq!(p[0].0, "c0");
        assert!(near(p[0].1, [3.0, 1.0, 0.5]));
        assert!(near(p[1].1, [1.0, 3.0, 0.5]));
        assert!(near(p[2].1, [-1.0, 1.0, 0.5]));
        assert!(near(p[3].1, [1.0, -1.0, 0.5]));
        // Line: start + k * 1.5 x.
        assert_eq!(p[6].0, "l2");
        assert!(near(p[6].1, [3.0, 5.0, 0.0]));
        // Grid, 2 columns: (0,0) (2,0) (0,3) (2,3) (0,6).
        let g: Vec<[f64; 3]> = p[7..].iter().map(|x| x.1).collect();
        for (k, want) in [
            [0.0, 0.0, 1.0],
            [2.0, 0.0, 1.0],
            [0.0, 3.0, 1.0],
            [2.0, 3.0, 1.0],
            [0.0, 6.0, 1.0],
        ]
        .into_iter()
        .enumerate()
        {
            assert!(near(g[k], want), "grid station {k}: {:?}", g[k]);
        }
    }

    #[test]
    fn random_placement_stays_in_its_box_and_follows_its_seed() {
        let text = |seed: u64| {
            format!(
                "[[stations]]\nname = \"r\"\ncount = 200\nplacement = {{ kind = \"random\", min_m = [-1.0, 2.0, 0.0], max_m = [1.0, 4.0, 0.0], seed = {seed} }}\n"
            )
        };
        let a = expand(&text(7)).unwrap();
        let b = expand(&text(7)).unwrap();
        let c = expand(&text(8)).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
        let xs: Vec<[f64; 3]> = a.nodes.iter().map(|n| n.position_m.unwrap()).collect();
        assert!(
            xs.iter().all(|p| (-1.0..=1.0).contains(&p[0])
                && (2.0..=4.0).contains(&p[1])
                && p[2] == 0.0)
        );
        // Uniform: the mean of 200 draws of U[-1, 1] is within 4 standard errors of 0.
        let mean = xs.iter().map(|p| p[0]).sum::<f64>() / 200.0;
        assert!(mean.abs() < 4.0 * (1.0f64 / 3.0 / 200.0).sqrt(), "{mean}");
    }

    #[test]
    fn bad_templates_name_their_key() {
        let one = |placement: &str, extra: &str| {
            expand(&format!(
                "[[nodes]]\nname = \"ap\"\n[[stations]]\nname = \"sta\"\ncount = 3\nplacement = {placement}\n{extra}"
            ))
            .unwrap_err()
        };
        let e = expand("[[stations]]\nname = \"s\"\ncount = 0\nplacement = { kind = \"circle\", radius_m = 1.0 }\n").unwrap_err();
        assert!(e.starts_with("at network.stations.0.count:"), "{e}");
        let e = expand("[[stations]]\nname = \"s\"\ncount = 20000\nplacement = { kind = \"circle\", radius_m = 1.0 }\n").unwrap_err();
        assert!(
            e.contains("network.stations.0.count") && e.contains("10000"),
            "{e}"
        );
        let e = expand("[[nodes]]\nname = \"ap1\"\n[[stations]]\nname = \"ap\"\ncount = 2\nplacement = { kind = \"circle\", radius_m = 1.0 }\n").unwrap_err();
        assert!(
            e.starts_with("at network.stations.0.name:") && e.contains("ap1"),
            "{e}"
        );
        let e = one("{ kind = \"circle\", radius_m = -1.0 }", "");
        assert!(e.contains("placement.radius_m"), "{e}");
        let e = one(
            "{ kind = \"grid\", origin_m = [0.0, 0.0, 0.0], spacing_m = 1.0, columns = 0 }",
            "",
        );
        assert!(e.contains("placement.columns"), "{e}");
        let e =
            expand("[[stations]]\nname = \"s\"\ncount = 2\nplacement = { kind = \"spiral\" }\n")
                .unwrap_err();
        assert!(e.contains("spiral"), "{e}");
    }
}
