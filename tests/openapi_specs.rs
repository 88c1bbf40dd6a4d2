//! The job spec and result schemas of `/openapi.json` against real specs and results: every
//! spec in `examples/` (each also runs in other tests) fits its kind's schema, specs the parser
//! refuses for a misspelt or misplaced field do not, and a result of every kind fits its
//! result schema with no undocumented field. The check is a small JSON Schema subset, the one
//! the document uses: `$ref`, `oneOf` (with a `kind` discriminator), `allOf` (a result with
//! flattened parts), `type`, `enum`, `properties`, `required`, `additionalProperties`, `items`.

use serde_json::{json, Value};

fn document() -> Value {
    serde_json::from_str(&occsim::http::openapi::document_json()).unwrap()
}

fn resolve<'a>(doc: &'a Value, reference: &str) -> &'a Value {
    let name = reference
        .strip_prefix("#/components/schemas/")
        .unwrap_or_else(|| panic!("unexpected $ref {reference}"));
    &doc["components"]["schemas"][name]
}

fn type_matches(name: &str, v: &Value) -> bool {
    match name {
        "object" => v.is_object(),
        "array" => v.is_array(),
        "string" => v.is_string(),
        "boolean" => v.is_boolean(),
        "null" => v.is_null(),
        "number" => v.is_number(),
        "integer" => v.is_i64() || v.is_u64(),
        other => panic!("unexpected type {other}"),
    }
}

/// Which fields an object may hold besides its schema's `properties`: specs follow
/// `additionalProperties` (absent: any); results must document every field they write.
#[derive(Clone, Copy, PartialEq)]
enum Extra {
    AsDeclared,
    OnlyDeclaredOrMap,
}

/// An `allOf`'s parts (each resolved) merged into one object schema: their properties,
/// required fields and any `additionalProperties` schema.
fn merge_all_of(doc: &Value, parts: &[Value]) -> Value {
    let mut merged = json!({"type": "object", "properties": {}, "required": []});
    for part in parts {
        let part = match part["$ref"].as_str() {
            Some(r) => resolve(doc, r),
            None => part,
        };
        let part = match part["allOf"].as_array() {
            Some(inner) => merge_all_of(doc, inner),
            None => part.clone(),
        };
        for (k, v) in part["properties"].as_object().into_iter().flatten() {
            merged["properties"][k] = v.clone();
        }
        for r in part["required"].as_array().into_iter().flatten() {
            merged["required"].as_array_mut().unwrap().push(r.clone());
        }
        if part["additionalProperties"].is_object() {
            merged["additionalProperties"] = part["additionalProperties"].clone();
        }
    }
    merged
}

/// `Ok` when `v` fits `schema`; else the path of the first misfit and why.
fn check(doc: &Value, schema: &Value, v: &Value, path: &str) -> Result<(), String> {
    check_with(doc, schema, v, path, Extra::AsDeclared)
}

fn check_with(
    doc: &Value,
    schema: &Value,
    v: &Value,
    path: &str,
    extra: Extra,
) -> Result<(), String> {
    let check = |doc, schema, v, path: &str| check_with(doc, schema, v, path, extra);
    if let Some(r) = schema["$ref"].as_str() {
        return check(doc, resolve(doc, r), v, path);
    }
    if let Some(parts) = schema["allOf"].as_array() {
        return check(doc, &merge_all_of(doc, parts), v, path);
    }
    if let Some(branches) = schema["oneOf"].as_array() {
        if let Some(mapping) = schema["discriminator"]["mapping"].as_object() {
            let kind = v["kind"].as_str().unwrap_or_default();
            let r = mapping
                .get(kind)
                .and_then(Value::as_str)
                .ok_or(format!("{path}kind: '{kind}' is not a documented kind"))?;
            return check(doc, resolve(doc, r), v, path);
        }
        let errors: Vec<String> = branches
            .iter()
            .filter_map(|b| check(doc, b, v, path).err())
            .collect();
        return if errors.len() < branches.len() {
            Ok(())
        } else {
            Err(errors.join("; "))
        };
    }
    match &schema["type"] {
        Value::String(t) if !type_matches(t, v) => return Err(format!("{path}: not {t}")),
        Value::Array(ts) if !ts.iter().any(|t| type_matches(t.as_str().unwrap(), v)) => {
            return Err(format!("{path}: not any of {ts:?}"))
        }
        _ => {}
    }
    if let Some(values) = schema["enum"].as_array() {
        if !values.contains(v) {
            return Err(format!("{path}: {v} is not one of {values:?}"));
        }
    }
    if let Some(object) = v.as_object() {
        let properties = schema["properties"].as_object();
        for (key, value) in object {
            match properties.and_then(|p| p.get(key)) {
                Some(s) => check(doc, s, value, &format!("{path}{key}."))?,
                None if schema["additionalProperties"] == false => {
                    return Err(format!("{path}{key}: not a documented field"))
                }
                None if extra == Extra::OnlyDeclaredOrMap
                    && !schema["additionalProperties"].is_object()
                    && properties.is_some() =>
                {
                    return Err(format!("{path}{key}: not a documented field"))
                }
                None => {}
            }
        }
        for required in schema["required"].as_array().into_iter().flatten() {
            if !object.contains_key(required.as_str().unwrap()) {
                return Err(format!("{path}{required}: required"));
            }
        }
    }
    if let (Some(items), Some(array)) = (schema.get("items"), v.as_array()) {
        for (i, item) in array.iter().enumerate() {
            check(doc, items, item, &format!("{path}[{i}]."))?;
        }
    }
    Ok(())
}

fn check_spec(doc: &Value, spec: &Value) -> Result<(), String> {
    check(doc, &doc["components"]["schemas"]["JobSpecBody"], spec, "")
}

#[test]
fn every_example_spec_fits_its_kinds_schema() {
    let doc = document();
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/examples");
    let mut checked = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "json") {
            let spec: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap())
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            // The parser takes it too (the service takes datasets, examples name files).
            occsim::spec::parse_job(&spec)
                .unwrap_or_else(|e| panic!("{}: {}: {}", path.display(), e.field, e.message));
            if let Err(e) = check_spec(&doc, &spec) {
                panic!("{} does not fit the documented schema: {e}", path.display());
            }
            checked += 1;
        }
    }
    assert!(checked >= 10, "only {checked} examples");
}

#[test]
fn specs_of_every_kind_fit_and_misspelt_ones_do_not() {
    let doc = document();
    let data = json!({"dataset": "0123"});
    let good = [
        json!({"kind": "simulate", "scenario": {"link": "v2v", "frames": 500, "camera": {"f_number": 8}},
               "method": "image", "render": {"bit_depth": 12}, "measured": data}),
        json!({"kind": "sweep", "base": {"link": "v2v"}, "axes": {"speed_kmh": [20, 40]}}),
        json!({"kind": "illumination", "led": {"diameter_mm": 5}, "distances_m": [10, 20],
               "pixel_model": {"fill_factor": 0.5}}),
        json!({"kind": "track", "frames": data, "fps": 1000, "subpixel": "paper_grid",
               "roi": {"x_px": 0, "y_px": 0, "width_px": 64, "height_px": 64}}),
        json!({"kind": "calibrate", "scenario": {"link": "i2v"},
               "target": {"du_variance_px2": 0.02, "dv_variance_px2": 0.05}}),
        json!({"kind": "audit", "scenario": {"link": "i2v"}, "measured": data}),
        json!({"kind": "illumination_audit", "measured": data, "bit_depth": 8}),
        json!({"kind": "design", "question": "frame_rate", "scenario": {"link": "i2v"}, "max_motion_px": 0.5}),
    ];
    for spec in &good {
        occsim::spec::parse_job(spec).unwrap_or_else(|e| panic!("{spec}: {}", e.field));
        check_spec(&doc, spec).unwrap_or_else(|e| panic!("{spec}: {e}"));
    }
    // Each refused by the parser, naming the field; the schema names the same misfit.
    let bad = [
        (
            json!({"kind": "simulate", "scenario": {"link": "v2v", "sped_kmh": 30}}),
            "scenario.sped_kmh",
        ),
        (
            json!({"kind": "simulate", "scenario": {"link": "x2y"}}),
            "scenario.link",
        ),
        (
            json!({"kind": "sweep", "base": {}, "axes": {}, "seed": 1}),
            "seed",
        ),
        (
            json!({"kind": "track", "frames": data, "subpixel": "fine"}),
            "subpixel",
        ),
        (json!({"kind": "design", "question": "colour"}), "question"),
        (
            json!({"kind": "simulation", "scenario": {"link": "v2v"}}),
            "kind",
        ),
        (
            json!({"kind": "calibrate", "scenario": {"link": "v2v"}, "target": {"du_variance": 1}}),
            "target.du_variance",
        ),
    ];
    for (spec, field) in &bad {
        assert!(
            occsim::spec::parse_job(spec).is_err(),
            "the parser took {spec}"
        );
        let e = check_spec(&doc, spec).expect_err(&format!("the schema took {spec}"));
        assert!(
            e.contains(field),
            "{spec}: expected a misfit at {field}, got {e}"
        );
    }
}

fn run(spec: Value) -> Value {
    let parsed = occsim::spec::parse_job(&spec).unwrap_or_else(|e| panic!("{spec}: {}", e.field));
    occsim::jobs::execute(
        &parsed,
        &occsim::jobs::JobContext {
            sources: &occsim::jobs::LocalFiles,
            progress: &occsim::progress::Progress::new(),
        },
    )
    .unwrap_or_else(|e| panic!("{spec}: {e}"))
}

#[test]
fn a_result_of_every_kind_fits_its_documented_schema() {
    let doc = document();
    let data = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data");
    let dir = tempfile::tempdir().unwrap();
    let flows = format!("{data}/comma2k19_flows_5s.csv");
    let ball = format!("{data}/photron/ball_12bit.cihx");
    let peaks = dir.path().join("peaks.csv");
    let case = occsim::audit::blind::pixel_case(occsim::audit::blind::HiddenPixel::Saturation, 2);
    let mut text = String::from("distance_m,peak\n");
    for s in &case.samples {
        text += &format!("{},{}\n", s.distance_m, s.peak);
    }
    std::fs::write(&peaks, text).unwrap();
    // A spot drifting over 300 frames: enough pairs for an audit of frames.
    let spot: Vec<Vec<u16>> = (0..300)
        .map(|k| {
            let t = k as f64 / 1000.0;
            let (cx, cy) = (16.0 + 0.8 * (20.0 * t).sin(), 16.0 + 0.5 * (70.0 * t).cos());
            (0..32 * 32)
                .map(|i| {
                    let (x, y) = ((i % 32) as f64 - cx, (i / 32) as f64 - cy);
                    (20.0 + 200.0 * (-(x * x + y * y) / 8.0).exp()) as u16
                })
                .collect()
        })
        .collect();
    let frames = dir.path().join("frames.npy");
    std::fs::write(&frames, occsim::measure::npy::write_npy(32, 32, 8, &spot)).unwrap();
    let example = |name: &str| {
        let path = format!("{}/examples/{name}.json", env!("CARGO_MANIFEST_DIR"));
        serde_json::from_str::<Value>(&std::fs::read_to_string(path).unwrap()).unwrap()
    };
    let specs = [
        json!({"kind": "simulate", "scenario": {"link": "i2v", "seed": 3},
               "measured": {"file": flows}, "include_flows": true}),
        json!({"kind": "simulate", "scenario": {"link": "v2v", "frames": 40, "seed": 1,
               "camera": {"width_px": 128, "height_px": 128}}, "method": "image"}),
        json!({"kind": "sweep", "base": {"link": "v2v", "frames": 200},
               "axes": {"speed_kmh": [20, 40], "link": ["i2v", "v2v"]}}),
        json!({"kind": "illumination", "distances_m": [5, 50], "pixel_model": {"fill_factor": 0.5}}),
        json!({"kind": "illumination", "distances_m": [5, 50]}),
        json!({"kind": "track", "frames": {"file": ball}, "scenario": {"link": "v2v"}}),
        json!({"kind": "calibrate", "scenario": {"link": "i2v"}, "measured": {"file": flows}}),
        example("calibrate_v2v"),
        example("audit_comma2k19_5s"),
        json!({"kind": "audit", "scenario": {"link": "v2v"}, "measured": {"frames": {"file": frames}}}),
        json!({"kind": "illumination_audit", "measured": {"file": peaks}}),
        example("illumination_audit_synthetic"),
        example("design_frame_rate"),
        example("design_led_diameter"),
        example("design_tracking_window"),
    ];
    let mut kinds = std::collections::BTreeSet::new();
    for spec in specs {
        let result = run(spec.clone());
        assert_eq!(result["kind"], spec["kind"]);
        kinds.insert(spec["kind"].as_str().unwrap().to_string());
        let schema = &doc["components"]["schemas"]["JobResultBody"];
        if let Err(e) = check_with(&doc, schema, &result, "", Extra::OnlyDeclaredOrMap) {
            panic!(
                "a {} result does not fit its documented schema: {e}",
                spec["kind"]
            );
        }
    }
    assert_eq!(kinds.len(), occsim::spec::JOB_KINDS.len(), "{kinds:?}");
    // The check can fail: a renamed field and a wrong type are caught.
    let mut renamed = run(example("design_frame_rate"));
    let answer = renamed.as_object_mut().unwrap().remove("answer").unwrap();
    renamed["answr"] = answer;
    let schema = &doc["components"]["schemas"]["JobResultBody"];
    assert!(check_with(&doc, schema, &renamed, "", Extra::OnlyDeclaredOrMap).is_err());
    let mut wrong = run(json!({"kind": "illumination", "distances_m": [5]}));
    wrong["rows"][0]["distance_m"] = json!("5 m");
    let e = check_with(&doc, schema, &wrong, "", Extra::OnlyDeclaredOrMap).unwrap_err();
    assert!(e.contains("rows.[0].distance_m"), "{e}");
    let mut undocumented = run(json!({"kind": "illumination", "distances_m": [5]}));
    undocumented["led"]["colour"] = json!("red");
    let e = check_with(&doc, schema, &undocumented, "", Extra::OnlyDeclaredOrMap).unwrap_err();
    assert!(e.contains("led.colour: not a documented field"), "{e}");
}
