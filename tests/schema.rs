//! `kairos schema`: the committed `docs/kairos.schema.json` is its output, and the schema
//! describes every key of every bundled scenario.
//!
//! The structural check walks each scenario's keys through the schema (following `$ref`,
//! `allOf`, and picking the `oneOf` branch whose `const` tag matches, as a validator would)
//! and reports any key that no `properties` of the selected schema names.

use crate::scenarios::kairos;
use serde_json::Value;

fn schema() -> Value {
    serde_json::from_str(&kairos::experiment::json_schema()).expect("the schema is JSON")
}

fn resolve<'a>(root: &'a Value, s: &'a Value) -> &'a Value {
    match s.get("$ref").and_then(Value::as_str) {
        Some(r) => {
            let name = r.strip_prefix("#/$defs/").expect("local refs only");
            resolve(root, &root["$defs"][name])
        }
        None => s,
    }
}

/// The object schemas that apply to `v` under `s` (after `$ref`, `allOf`, `oneOf` by tag).
fn applicable<'a>(root: &'a Value, s: &'a Value, v: &Value, out: &mut Vec<&'a Value>) {
    let s = resolve(root, s);
    out.push(s);
    if let Some(all) = s.get("allOf").and_then(Value::as_array) {
        for sub in all {
            applicable(root, sub, v, out);
        }
    }
    for key in ["oneOf", "anyOf"] {
        if let Some(branches) = s.get(key).and_then(Value::as_array) {
            // The branch whose constant tag(s) match the value, else the first whose
            // properties name every key of the value.
            let fits = |b: &&Value| {
                let b = resolve(root, b);
                let Some(props) = b.get("properties").and_then(Value::as_object) else {
                    return false;
                };
                let Some(obj) = v.as_object() else {
                    return false;
                };
                match tags_match(root, b, v) {
                    Some(m) => m,
                    None => obj.keys().all(|k| props.contains_key(k)),
                }
            };
            if let Some(b) = branches.iter().find(fits) {
                applicable(root, b, v, out);
            }
        }
    }
}

/// Whether the `const` tags under `s` (at any depth: `simulation.kind`) match `v`; `None` if
/// `s` has no tag that `v` has a value for.
fn tags_match(root: &Value, s: &Value, v: &Value) -> Option<bool> {
    let s = resolve(root, s);
    if let Some(c) = s.get("const") {
        return Some(c == v);
    }
    let mut found = None;
    let subs = s
        .get("properties")
        .and_then(Value::as_object)
        .into_iter()
        .flatten()
        .filter_map(|(k, p)| Some((p, v.get(k)?)))
        .chain(
            s.get("allOf")
                .and_then(Value::as_array)
                .into_iter()
                .flatten()
                .map(|p| (p, v)),
        );
    for (p, x) in subs {
        match tags_match(root, p, x) {
            Some(false) => return Some(false),
            Some(true) => found = Some(true),
            None => {}
        }
    }
    found
}

/// Dotted paths of the keys of `v` that the schema `s` does not name.
fn unknown_keys(root: &Value, s: &Value, v: &Value, path: &str, out: &mut Vec<String>) {
    let mut schemas = Vec::new();
    applicable(root, s, v, &mut schemas);
    match v {
        Value::Object(obj) => {
            for (k, child) in obj {
                let here = format!("{path}{}{k}", if path.is_empty() { "" } else { "." });
                let sub = schemas
                    .iter()
                    .find_map(|sc| sc.get("properties").and_then(|p| p.get(k)));
                let open = schemas
                    .iter()
                    .any(|sc| sc.get("additionalProperties") == Some(&Value::Bool(true)));
                // A map (`[nodes.<name>]`): every key is checked against the value schema.
                let map_value = schemas
                    .iter()
                    .find_map(|sc| sc.get("additionalProperties").filter(|a| a.is_object()));
                match sub.or(map_value) {
                    Some(sub) => unknown_keys(root, sub, child, &here, out),
                    None if open => {}
                    None => out.push(here),
                }
            }
        }
        Value::Array(items) => {
            if let Some(item) = schemas.iter().find_map(|sc| sc.get("items")) {
                for (i, x) in items.iter().enumerate() {
                    unknown_keys(root, item, x, &format!("{path}.{i}"), out);
                }
            }
        }
        _ => {}
    }
}

fn toml_as_json(text: &str) -> Value {
    let t: toml::Table = toml::from_str(text).unwrap();
    serde_json::to_value(t).unwrap()
}

#[test]
fn committed_schema_is_the_output_of_kairos_schema() {
    let out = kairos().arg("schema").output().unwrap();
    assert!(out.status.success());
    let printed = String::from_utf8(out.stdout).unwrap();
    let committed = std::fs::read_to_string("docs/kairos.schema.json").unwrap();
    assert_eq!(
        printed, committed,
        "docs/kairos.schema.json is stale: run `kairos schema > docs/kairos.schema.json`"
    );
}

#[test]
fn schema_selects_the_kind_by_simulation_kind() {
    let s = schema();
    assert_eq!(s["$schema"], "https://json-schema.org/draft/2020-12/schema");
    let kinds: Vec<String> = s["oneOf"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| {
            resolve(&s, b)["properties"]["simulation"]["properties"]["kind"]["const"]
                .as_str()
                .unwrap()
                .to_string()
        })
        .collect();
    assert_eq!(
        kinds,
        ["oscillator", "plant", "network", "pbasc", "control"]
    );
}

#[test]
fn every_key_of_every_bundled_scenario_is_in_the_schema() {
    let s = schema();
    let mut files: Vec<_> = std::fs::read_dir("scenarios")
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 4);
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        assert!(
            text.starts_with("#:schema ../docs/kairos.schema.json\n"),
            "{}: first line should be the #:schema line",
            f.display()
        );
        let v = toml_as_json(&text);
        let mut unknown = Vec::new();
        unknown_keys(&s, &s, &v, "", &mut unknown);
        assert!(unknown.is_empty(), "{}: {unknown:?}", f.display());
        // Every top-level key is under the kind's own schema, not only "somewhere".
        let mut picked = Vec::new();
        applicable(&s, &s, &v, &mut picked);
        assert!(
            picked.iter().any(
                |sc| sc["properties"]["simulation"]["properties"]["kind"]["const"]
                    == v["simulation"]["kind"]
            ),
            "{}: no kind branch selected",
            f.display()
        );
    }
}

#[test]
fn the_structural_check_finds_misspelt_and_misplaced_keys() {
    let s = schema();
    let text = std::fs::read_to_string("scenarios/pbasc_nominal.toml")
        .unwrap()
        .replace("t_min = ", "tmin = ")
        .replace("data_rate = ", "datarate = ");
    let mut unknown = Vec::new();
    unknown_keys(&s, &s, &toml_as_json(&text), "", &mut unknown);
    unknown.sort();
    assert_eq!(unknown, ["network.phy.datarate", "sampling.tmin"]);
    // An oscillator key in a pbasc file.
    let text = std::fs::read_to_string("scenarios/pbasc_nominal.toml")
        .unwrap()
        .replace("[plant]\n", "[plant]\nmass_kg = 1.0\n");
    let mut unknown = Vec::new();
    unknown_keys(&s, &s, &toml_as_json(&text), "", &mut unknown);
    assert_eq!(unknown, ["plant.mass_kg"]);
}
