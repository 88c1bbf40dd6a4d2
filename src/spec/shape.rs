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

/// What a schema lets a JSON value be, compiled once from its JSON form with every reference
/// resolved: a sweep checks each of its points.
#[derive(Debug, Default)]
struct Shape {
    /// An object is allowed here (the schema or one of its alternatives is one).
    object: bool,
    /// An array is allowed here.
    array: bool,
    /// The fields of the object alternatives.
    fields: HashMap<String, Shape>,
    /// The items of the array alternative.
    items: Option<Box<Shape>>,
}

impl Shape {
    /// Anything goes, and nothing inside is checked.
    fn any() -> Self {
        Self {
            object: true,
            array: true,
            ..Self::default()
        }
    }
}

/// Refuses an array wherever `T`'s schema expects an object, in `value` at `path`.
pub fn objects_as_objects<T: ToSchema + 'static>(
    value: &Value,
    path: &str,
) -> Result<(), SpecError> {
    let shape = shape_of::<T>();
    let mut at = Vec::new();
    if check(&shape, value, &mut at) {
        return Ok(());
    }
    // Built only for the error: `at` holds the path innermost first.
    let field = at
        .iter()
        .rev()
        .fold(path.to_string(), |p, step| match step {
            Step::Field(name) => join(&p, name),
            Step::Item(i) => format!("{p}[{i}]"),
        });
    Err(SpecError::new(
        field,
        "must be a JSON object (its fields by name), not an array",
    ))
}

/// Built once per type and shared by every thread; the lock is held for the lookup and the
/// insert only, never while a shape compiles (two threads may compile the same one at first;
/// the first insert wins).
fn shape_of<T: ToSchema + 'static>() -> Arc<Shape> {
    static CACHE: OnceLock<Mutex<HashMap<TypeId, Arc<Shape>>>> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    let lock = || {
        cache
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    };
    if let Some(shape) = lock().get(&TypeId::of::<T>()) {
        return shape.clone();
    }
    let mut refs = Vec::new();
    T::schemas(&mut refs);
    let named: Map<String, Value> = refs
        .into_iter()
        .filter_map(|(name, s)| Some((name, serde_json::to_value(s).ok()?)))
        .collect();
    let root = serde_json::to_value(T::schema()).unwrap_or(Value::Null);
    let shape = Arc::new(compile(&named, &root, 0));
    lock().entry(TypeId::of::<T>()).or_insert(shape).clone()
}

/// Nesting deeper than any spec's: a self-referring schema takes anything past it.
const MAX_DEPTH: usize = 32;

fn compile(named: &Map<String, Value>, schema: &Value, depth: usize) -> Shape {
    if depth > MAX_DEPTH {
        return Shape::any();
    }
    let alternatives = alternatives(named, schema, depth);
    let mut shape = Shape {
        object: alternatives.iter().any(|s| takes(s, "object")),
        array: alternatives.iter().any(|s| takes(s, "array")),
        ..Shape::default()
    };
    for s in &alternatives {
        if let Some(properties) = s.get("properties").and_then(Value::as_object) {
            for (name, p) in properties {
                if !shape.fields.contains_key(name) {
                    shape
                        .fields
                        .insert(name.clone(), compile(named, p, depth + 1));
                }
            }
        }
    }
    if let Some(items) = alternatives
        .iter()
        .filter(|s| takes(s, "array"))
        .find_map(|s| s.get("items"))
    {
        shape.items = Some(Box::new(compile(named, items, depth + 1)));
    }
    shape
}

enum Step<'v> {
    Field(&'v str),
    Item(usize),
}

/// Whether `value` fits `shape`; if not, `at` gets the path to the misfit, innermost first.
fn check<'v>(shape: &Shape, value: &'v Value, at: &mut Vec<Step<'v>>) -> bool {
    match value {
        Value::Array(items) => {
            if !shape.array && shape.object {
                return false;
            }
            if let Some(item) = &shape.items {
                for (i, v) in items.iter().enumerate() {
                    if !check(item, v, at) {
                        at.push(Step::Item(i));
                        return false;
                    }
                }
            }
        }
        Value::Object(fields) => {
            for (name, v) in fields {
                if let Some(field) = shape.fields.get(name) {
                    if !check(field, v, at) {
                        at.push(Step::Field(name));
                        return false;
                    }
                }
            }
        }
        _ => {}
    }
    true
}

/// The concrete schemas `schema` allows: itself, or its `oneOf` / `anyOf` / `allOf` members,
/// references resolved.
fn alternatives<'s>(
    named: &'s Map<String, Value>,
    schema: &'s Value,
    depth: usize,
) -> Vec<&'s Value> {
    if depth > MAX_DEPTH {
        return Vec::new();
    }
    if let Some(name) = schema
        .get("$ref")
        .and_then(Value::as_str)
        .and_then(|r| r.strip_prefix("#/components/schemas/"))
    {
        return match named.get(name) {
            Some(s) => alternatives(named, s, depth + 1),
            None => Vec::new(),
        };
    }
    let members = ["oneOf", "anyOf", "allOf"]
        .iter()
        .filter_map(|k| schema.get(*k).and_then(Value::as_array))
        .flatten()
        .flat_map(|m| alternatives(named, m, depth + 1));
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

    /// A sweep's axis sets a field inside base: what base gives on the way must be an object,
    /// not overwritten (an array there was dropped without a word).
    #[test]
    fn a_sweep_axis_does_not_overwrite_what_base_gives_as_an_array() {
        let sweep = r#"{"kind": "sweep", "base": {"link": "i2v", "frames": 100, "camera": [35, 10]},
                        "axes": {"camera.focal_length_mm": [35, 50]}}"#;
        let (field, message) = refused(sweep);
        assert_eq!(field, "base.camera");
        assert!(message.contains("got an array"), "{message}");
        let other = r#"{"kind": "sweep", "base": {"link": "i2v", "frames": 100, "camera": [35, 10]},
                        "axes": {"speed_kmh": [20, 40]}}"#;
        assert_eq!(refused(other).0, "base.camera");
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
