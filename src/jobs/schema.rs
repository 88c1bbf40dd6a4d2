//! The OpenAPI schema of each job kind's result, derived from the result types the jobs
//! serialise, so the documented fields are the written ones.

use utoipa::openapi::schema::{ObjectBuilder, Schema, Type};
use utoipa::openapi::RefOr;
use utoipa::ToSchema;

use super::audit::AuditResult;
use super::calibrate::CalibrateResult;
use super::design::DesignResult;
use super::illumination::IlluminationResult;
use super::illumination_audit::IlluminationAuditResult;
use super::simulate::SimulateResult;
use super::sweep::SweepResult;
use super::track::TrackResult;

/// Every job kind with the name of its result's schema.
pub const KIND_RESULTS: [(&str, &str); 8] = [
    ("simulate", "SimulateResult"),
    ("sweep", "SweepResult"),
    ("illumination", "IlluminationResult"),
    ("track", "TrackResult"),
    ("calibrate", "CalibrateResult"),
    ("audit", "AuditResult"),
    ("illumination_audit", "IlluminationAuditResult"),
    ("design", "DesignResult"),
];

/// Adds each kind's result schema (named as in [`KIND_RESULTS`], `kind` fixed to the kind) and
/// every named schema they refer to.
pub fn add_schemas(out: &mut Vec<(String, RefOr<Schema>)>) {
    add::<SimulateResult>("simulate", out);
    add::<SweepResult>("sweep", out);
    add::<IlluminationResult>("illumination", out);
    add::<TrackResult>("track", out);
    add::<CalibrateResult>("calibrate", out);
    add::<AuditResult>("audit", out);
    add::<IlluminationAuditResult>("illumination_audit", out);
    add::<DesignResult>("design", out);
}

fn add<T: ToSchema>(kind: &str, out: &mut Vec<(String, RefOr<Schema>)>) {
    let (_, name) = KIND_RESULTS
        .iter()
        .find(|(k, _)| *k == kind)
        .expect("every kind is listed");
    let mut schema = T::schema();
    pin_kind(&mut schema, kind);
    out.push(((*name).into(), schema));
    T::schemas(out);
}

/// Fixes the `kind` property to `kind`, in the object itself or, for a result with flattened
/// parts (an `allOf`), in the part that declares it.
fn pin_kind(schema: &mut RefOr<Schema>, kind: &str) {
    let pinned = || {
        ObjectBuilder::new()
            .schema_type(Type::String)
            .enum_values(Some([kind]))
            .into()
    };
    match schema {
        RefOr::T(Schema::Object(object)) => {
            object.properties.insert("kind".into(), pinned());
        }
        RefOr::T(Schema::AllOf(all_of)) => {
            for item in &mut all_of.items {
                if let RefOr::T(Schema::Object(object)) = item {
                    if object.properties.contains_key("kind") {
                        object.properties.insert("kind".into(), pinned());
                    }
                }
            }
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_has_a_result_schema_with_its_kind_fixed() {
        let kinds: Vec<&str> = KIND_RESULTS.iter().map(|(k, _)| *k).collect();
        assert_eq!(kinds, crate::spec::JOB_KINDS);
        let mut schemas = Vec::new();
        add_schemas(&mut schemas);
        for (kind, name) in KIND_RESULTS {
            let (_, schema) = schemas.iter().find(|(n, _)| n == name).expect(name);
            let json = serde_json::to_string(schema).unwrap();
            assert!(
                json.contains(&format!(
                    "\"kind\":{{\"type\":\"string\",\"enum\":[\"{kind}\"]}}"
                )),
                "{kind}: {json}"
            );
        }
    }
}
