//! Objects must be written as objects. serde's derived structs also take a JSON array and read
//! it by position, so `"led": [3, 20]` would silently be an LED of 3 mm at some other field's 20,
//! whatever `deny_unknown_fields` says. Each spec DTO's own schema (the one the OpenAPI document
//! shows) says where an object is expected; an array there is refused, naming the field.

use std::any::TypeId;
use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use serde_json::{Map, Value};
use utoipa::ToSchema;

use super::error::{join, SpecError};

/// A DTO's schema as JSON, with the named schemas it refers to.
struct Schemas {
    root: Value,
    named: Map<String, Value>,
}

/// Refuses an array wherever `T`'s schema expects an object, in `value` at `path`.
pub fn objects_as_objects<T: ToSchema + 'static>(
    value: &Value,
    path: &str,
) -> Result<(), SpecError> {
    let schemas = schemas_of::<T>();
    check(&schemas, &schemas.root, value, path, 0)
}

/// Built once per type: a sweep resolves its scenario schema for every point.
fn schemas_of<T: ToSchema + 'static>() -> Arc<Schemas> {
    static CACHE: OnceLock<Mutex<HashMap<TypeId, Arc<Schemas>>>> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    let mut cache = cache
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    cache
        .entry(TypeId::of::<T>())
        .or_insert_with(|| {
            let mut refs = Vec::new();
            T::schemas(&mut refs);
            let named = refs
                .into_iter()
                .filter_map(|(name, s)| Some((name, serde_json::to_value(s).ok()?)))
                .collect();
            let root = serde_json::to_value(T::schema()).unwrap_or(Value::Null);
            Arc::new(Schemas { root, named })
        })
        .clone()
}

/// Nesting deeper than any spec's: a self-referring schema stops here.
const MAX_DEPTH: usize = 32;

fn check(
    schemas: &Schemas,
    schema: &Value,
    value: &Value,
    path: &str,
    depth: usize,
) -> Result<(), SpecError> {
    if depth > MAX_DEPTH {
        return Ok(());
    }
    let alternatives = alternatives(schemas, schema, depth);
    match value {
        Value::Array(items) => {
            let takes_array: Vec<&Value> = alternatives
                .iter()
                .copied()
                .filter(|s| takes(s, "array"))
                .collect();
            if takes_array.is_empty() && alternatives.iter().any(|s| takes(s, "object")) {
                return Err(SpecError::new(
                    path,
                    "must be a JSON object (its fields by name), not an array",
                ));
            }
            if let Some(item) = takes_array.iter().find_map(|s| s.get("items")) {
                for (i, v) in items.iter().enumerate() {
                    check(schemas, item, v, &format!("{path}[{i}]"), depth + 1)?;
                }
            }
        }
        Value::Object(fields) => {
            for (name, v) in fields {
                let property = alternatives
                    .iter()
                    .find_map(|s| s.get("properties").and_then(|p| p.get(name)));
                if let Some(property) = property {
                    check(schemas, property, v, &join(path, name), depth + 1)?;
                }
            }
        }
        _ => {}
    }
    Ok(())
}

/// The concrete schemas `schema` allows: itself, or its `oneOf` / `anyOf` / `allOf` members,
/// references resolved.
fn alternatives<'s>(schemas: &'s Schemas, schema: &'s Value, depth: usize) -> Vec<&'s Value> {
    if depth > MAX_DEPTH {
        return Vec::new();
    }
    if let Some(name) = schema
        .get("$ref")
        .and_then(Value::as_str)
        .and_then(|r| r.strip_prefix("#/components/schemas/"))
    {
        return match schemas.named.get(name) {
            Some(s) => alternatives(schemas, s, depth + 1),
            None => Vec::new(),
        };
    }
    let members = ["oneOf", "anyOf", "allOf"]
        .iter()
        .filter_map(|k| schema.get(*k).and_then(Value::as_array))
        .flatten()
        .flat_map(|m| alternatives(schemas, m, depth + 1));
    let mut out: Vec<&Value> = members.collect();
    if schema.get("type").is_some() || schema.get("properties").is_some() || out.is_empty() {
        out.push(schema);
    }
    out
}

/// Whether a concrete schema takes a JSON value of type `kind` ("object" or "array"); a schema
/// that names no type takes anything.
fn takes(schema: &Value, kind: &str) -> bool {
    match schema.get("type") {
        Some(Value::String(t)) => t == kind,
        Some(Value::Array(ts)) => ts.iter().any(|t| t == kind),
        _ => match kind {
            "object" => schema.get("properties").is_some() || schema.get("items").is_none(),
            _ => schema.get("items").is_some() || schema.get("properties").is_none(),
        },
    }
}

#[cfg(test)]
mod tests {
    use crate::spec::parse_job_str;

    fn refused(spec: &str) -> (String, String) {
        let e = parse_job_str(spec).expect_err(spec);
        (e.field, e.message)
    }

    #[test]
    fn an_array_written_for_an_object_is_refused_by_field() {
        // serde alone reads these by position: a camera of focal length 35 mm and so on.
        let camera = r#"{"kind": "simulate", "scenario": {"link": "i2v", "camera": [35, 10]}}"#;
        let (field, message) = refused(camera);
        assert_eq!(field, "scenario.camera");
        assert!(message.contains("must be a JSON object"), "{message}");
        let led = r#"{"kind": "illumination", "led": [3, 20], "distances_m": [5]}"#;
        assert_eq!(refused(led).0, "led");
        // Inside arrays and optional fields too.
        let mode = r#"{"kind": "simulate", "scenario": {"link": "i2v",
                       "vibration": {"camera": {"yaw": {"modes": [[3, 1]]}}}}}"#;
        assert_eq!(refused(mode).0, "scenario.vibration.camera.yaw.modes[0]");
        let gyro = r#"{"kind": "audit", "scenario": {"link": "i2v"},
                       "measured": {"dataset": "x"}, "gyro": [100]}"#;
        assert_eq!(refused(gyro).0, "gyro");
    }

    #[test]
    fn arrays_where_the_spec_takes_arrays_still_parse() {
        let spec = r#"{"kind": "simulate", "scenario": {"link": "i2v", "frames": 100,
                       "led_offset_m": [1.0, 0.5],
                       "vibration": {"camera": {"yaw": {"modes": [{"freq_hz": 3, "amplitude_mrad": 1}]}}}}}"#;
        parse_job_str(spec).unwrap();
        let sweep = r#"{"kind": "sweep", "base": {"link": "i2v", "frames": 100},
                        "axes": {"speed_kmh": [20, 40]}}"#;
        parse_job_str(sweep).unwrap();
        let illumination = r#"{"kind": "illumination", "distances_m": [5, 10]}"#;
        parse_job_str(illumination).unwrap();
    }
}
