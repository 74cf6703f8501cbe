//! The part of `modelDescription.xml` kairos reads: the FMI version, the interfaces offered
//! (`ModelExchange`, `CoSimulation` and their `modelIdentifier`), the GUID or instantiation
//! token, the variables (name, value reference, causality, variability, type, start) and the
//! continuous states (FMI 2: `ModelStructure/Derivatives`; FMI 3:
//! `ModelStructure/ContinuousStateDerivative`) and the number of event indicators.

use quick_xml::events::{BytesStart, Event};

use super::FmiVersion;

/// One model variable.
#[derive(Debug, Clone, PartialEq)]
pub struct Variable {
    /// Its name.
    pub name: String,
    /// Its value reference.
    pub vr: u32,
    /// `causality` (default `local`).
    pub causality: String,
    /// `variability` (default `continuous`).
    pub variability: String,
    /// The type element: `Real` (FMI 2) or `Float64` (FMI 3) for the variables kairos reads
    /// and writes; others by their element name.
    pub kind: String,
    /// FMI 2: the 1-based index of the state this is the derivative of; FMI 3: its value
    /// reference.
    pub derivative: Option<u32>,
}

impl Variable {
    /// A real variable kairos can read and write (FMI 2 `Real`, FMI 3 `Float64`).
    pub fn is_real(&self) -> bool {
        self.kind == "Real" || self.kind == "Float64"
    }
}

/// What kairos reads of a model description.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelDescription {
    /// FMI 2 or 3.
    pub version: FmiVersion,
    /// `fmiVersion` as written.
    pub version_text: String,
    /// `guid` (FMI 2) or `instantiationToken` (FMI 3).
    pub token: String,
    /// `modelIdentifier` of `<ModelExchange>`, if offered.
    pub model_exchange: Option<String>,
    /// `modelIdentifier` of `<CoSimulation>`, if offered.
    pub co_simulation: Option<String>,
    /// The variables in document order.
    pub variables: Vec<Variable>,
    /// The value references of the continuous states, in the order of the state vector.
    pub states: Vec<u32>,
    /// The number of event indicators.
    pub event_indicators: usize,
}

/// Why `modelDescription.xml` cannot be used ([`parse`]). Every message starts with the
/// file's name.
#[derive(Debug, thiserror::Error)]
pub enum MdError {
    /// The XML does not parse.
    #[error("modelDescription.xml is not valid XML: {0}")]
    Xml(quick_xml::Error),
    /// An attribute does not parse.
    #[error("modelDescription.xml: a bad attribute: {0}")]
    Attribute(quick_xml::events::attributes::AttrError),
    /// An attribute's value has a bad escape.
    #[error("modelDescription.xml: attribute `{name}`: {source}")]
    Escape {
        /// The attribute.
        name: String,
        /// Why.
        source: quick_xml::Error,
    },
    /// A numeric attribute is not a number.
    #[error("modelDescription.xml: {what} `{value}` is not a valid number")]
    Number {
        /// The attribute.
        what: &'static str,
        /// Its value.
        value: String,
    },
    /// An `fmiVersion` other than 2.x or 3.x.
    #[error("modelDescription.xml declares fmiVersion = `{0}`; kairos reads FMI 2.0 and 3.0")]
    Version(String),
    /// The root element is not `<fmiModelDescription>`.
    #[error("modelDescription.xml: the root element is <{0}>, not <fmiModelDescription>")]
    Root(String),
    /// No root element at all.
    #[error("modelDescription.xml has no <fmiModelDescription> element")]
    NoRoot,
    /// `<ModelExchange>` or `<CoSimulation>` without a `modelIdentifier`.
    #[error("modelDescription.xml: <{0}> has no modelIdentifier")]
    NoModelIdentifier(String),
    /// A `modelIdentifier` that is not a plain file name.
    #[error("modelDescription.xml: modelIdentifier `{0}` is not a plain file name")]
    BadModelIdentifier(String),
    /// Neither interface offered.
    #[error("modelDescription.xml offers neither <ModelExchange> nor <CoSimulation>")]
    NoInterface,
    /// FMI 2: a `Derivatives/Unknown` without `index`.
    #[error("modelDescription.xml: a Derivatives/Unknown has no index")]
    NoDerivativeIndex,
    /// FMI 3: a `ContinuousStateDerivative` without `valueReference`.
    #[error("modelDescription.xml: a ContinuousStateDerivative has no valueReference")]
    NoDerivativeReference,
    /// A variable without `name`.
    #[error("modelDescription.xml: a variable has no name")]
    NoName,
    /// A variable without `valueReference`.
    #[error("modelDescription.xml: variable `{0}` has no valueReference")]
    NoValueReference(String),
    /// A state derivative without `derivative`.
    #[error(
        "modelDescription.xml: `{0}` is listed as a state derivative but has no `derivative` attribute"
    )]
    NoDerivativeAttribute(String),
    /// FMI 2: a `derivative` index past the variables.
    #[error(
        "modelDescription.xml: `{name}` is the derivative of variable {index}, which does not exist"
    )]
    NoSuchState {
        /// The derivative's name.
        name: String,
        /// The 1-based index it gives.
        index: u32,
    },
    /// FMI 2: a `Derivatives` index past the variables.
    #[error("modelDescription.xml: Derivatives lists variable {0}, which does not exist")]
    NoSuchDerivative(usize),
    /// FMI 3: a `ContinuousStateDerivative` reference no variable has.
    #[error(
        "modelDescription.xml: ContinuousStateDerivative names value reference {0}, which no variable has"
    )]
    NoSuchReference(u32),
}

fn attr(e: &BytesStart<'_>, name: &str) -> Result<Option<String>, MdError> {
    for a in e.attributes() {
        let a = a.map_err(MdError::Attribute)?;
        if a.key.local_name().as_ref() == name.as_bytes() {
            let v = a.unescape_value().map_err(|source| MdError::Escape {
                name: name.to_string(),
                source,
            })?;
            return Ok(Some(v.into_owned()));
        }
    }
    Ok(None)
}

fn number<T: std::str::FromStr>(
    v: Option<String>,
    what: &'static str,
) -> Result<Option<T>, MdError> {
    v.map(|s| {
        s.trim().parse::<T>().map_err(|_| MdError::Number {
            what,
            value: s.clone(),
        })
    })
    .transpose()
}

/// The FMI 3 type elements of model variables.
const FMI3_TYPES: &[&str] = &[
    "Float32",
    "Float64",
    "Int8",
    "UInt8",
    "Int16",
    "UInt16",
    "Int32",
    "UInt32",
    "Int64",
    "UInt64",
    "Boolean",
    "String",
    "Binary",
    "Enumeration",
    "Clock",
];

/// Parses `xml`. Errors: not XML, no `fmiModelDescription` root, an `fmiVersion` other than
/// 2.x or 3.x, neither interface offered, a variable without a name or value reference.
pub fn parse(xml: &str) -> Result<ModelDescription, MdError> {
    let mut r = quick_xml::Reader::from_str(xml);
    let mut md: Option<ModelDescription> = None;
    // Element names from the root down to the current element.
    let mut path: Vec<String> = Vec::new();
    // FMI 2: the 1-based indices of the derivatives in ModelStructure/Derivatives.
    let mut derivative_indices: Vec<usize> = Vec::new();
    // FMI 3: the value references of the state derivatives.
    let mut derivative_vrs: Vec<u32> = Vec::new();
    let mut fmi3_indicators = 0usize;
    loop {
        let ev = r.read_event().map_err(MdError::Xml)?;
        let (e, empty) = match &ev {
            Event::Start(e) => (e, false),
            Event::Empty(e) => (e, true),
            Event::End(_) => {
                path.pop();
                continue;
            }
            Event::Eof => break,
            _ => continue,
        };
        let name = String::from_utf8_lossy(e.local_name().as_ref()).into_owned();
        let parent = path.last().map(String::as_str);
        match (path.len(), name.as_str()) {
            (0, "fmiModelDescription") => {
                let v = attr(e, "fmiVersion")?.unwrap_or_default();
                let version = if v.starts_with("2.") {
                    FmiVersion::V2
                } else if v.starts_with("3.") {
                    FmiVersion::V3
                } else {
                    return Err(MdError::Version(v));
                };
                let token = match version {
                    FmiVersion::V2 => attr(e, "guid")?,
                    FmiVersion::V3 => attr(e, "instantiationToken")?,
                }
                .unwrap_or_default();
                let event_indicators = match version {
                    FmiVersion::V2 => number(
                        attr(e, "numberOfEventIndicators")?,
                        "numberOfEventIndicators",
                    )?
                    .unwrap_or(0usize),
                    FmiVersion::V3 => 0,
                };
                md = Some(ModelDescription {
                    version,
                    version_text: v,
                    token,
                    model_exchange: None,
                    co_simulation: None,
                    variables: Vec::new(),
                    states: Vec::new(),
                    event_indicators,
                });
            }
            (0, other) => {
                return Err(MdError::Root(other.to_string()));
            }
            _ => {
                let Some(m) = md.as_mut() else { continue };
                match (parent, name.as_str()) {
                    (Some("fmiModelDescription"), "ModelExchange" | "CoSimulation") => {
                        let id = attr(e, "modelIdentifier")?
                            .ok_or_else(|| MdError::NoModelIdentifier(name.clone()))?;
                        if id.is_empty()
                            || !id
                                .chars()
                                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
                        {
                            return Err(MdError::BadModelIdentifier(id));
                        }
                        if name == "ModelExchange" {
                            m.model_exchange = Some(id);
                        } else {
                            m.co_simulation = Some(id);
                        }
                    }
                    (Some("ModelVariables"), "ScalarVariable") if m.version == FmiVersion::V2 => {
                        m.variables.push(variable(e, String::new())?);
                    }
                    (Some("ScalarVariable"), kind) if m.version == FmiVersion::V2 => {
                        if let Some(v) = m.variables.last_mut() {
                            v.kind = kind.to_string();
                            v.derivative = number(attr(e, "derivative")?, "derivative")?;
                        }
                    }
                    (Some("ModelVariables"), kind)
                        if m.version == FmiVersion::V3 && FMI3_TYPES.contains(&kind) =>
                    {
                        let mut v = variable(e, kind.to_string())?;
                        v.derivative = number(attr(e, "derivative")?, "derivative")?;
                        m.variables.push(v);
                    }
                    (Some("Derivatives"), "Unknown") if m.version == FmiVersion::V2 => {
                        let i = number(attr(e, "index")?, "index")?
                            .ok_or(MdError::NoDerivativeIndex)?;
                        derivative_indices.push(i);
                    }
                    (Some("ModelStructure"), "ContinuousStateDerivative") => {
                        let vr = number(attr(e, "valueReference")?, "valueReference")?
                            .ok_or(MdError::NoDerivativeReference)?;
                        derivative_vrs.push(vr);
                    }
                    (Some("ModelStructure"), "EventIndicator") => fmi3_indicators += 1,
                    _ => {}
                }
            }
        }
        if !empty {
            path.push(name);
        }
    }
    let mut m = md.ok_or(MdError::NoRoot)?;
    if m.model_exchange.is_none() && m.co_simulation.is_none() {
        return Err(MdError::NoInterface);
    }
    let state_of = |d: &Variable| -> Result<u32, MdError> {
        let s = d
            .derivative
            .ok_or_else(|| MdError::NoDerivativeAttribute(d.name.clone()))?;
        match m.version {
            FmiVersion::V2 => m
                .variables
                .get((s as usize).wrapping_sub(1))
                .map(|v| v.vr)
                .ok_or_else(|| MdError::NoSuchState {
                    name: d.name.clone(),
                    index: s,
                }),
            FmiVersion::V3 => Ok(s),
        }
    };
    let mut states = Vec::new();
    match m.version {
        FmiVersion::V2 => {
            for i in &derivative_indices {
                let d = m
                    .variables
                    .get(i.wrapping_sub(1))
                    .ok_or(MdError::NoSuchDerivative(*i))?;
                states.push(state_of(d)?);
            }
        }
        FmiVersion::V3 => {
            m.event_indicators = fmi3_indicators;
            for vr in &derivative_vrs {
                let d = m
                    .variables
                    .iter()
                    .find(|v| v.vr == *vr)
                    .ok_or(MdError::NoSuchReference(*vr))?;
                states.push(state_of(d)?);
            }
        }
    }
    m.states = states;
    Ok(m)
}

fn variable(e: &BytesStart<'_>, kind: String) -> Result<Variable, MdError> {
    let name = attr(e, "name")?.ok_or(MdError::NoName)?;
    let vr = number(attr(e, "valueReference")?, "valueReference")?
        .ok_or_else(|| MdError::NoValueReference(name.clone()))?;
    Ok(Variable {
        name,
        vr,
        causality: attr(e, "causality")?.unwrap_or_else(|| "local".into()),
        variability: attr(e, "variability")?.unwrap_or_else(|| "continuous".into()),
        kind,
        derivative: None,
    })
}
