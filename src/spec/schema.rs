//! The OpenAPI schema of each job kind's spec, derived from the same DTOs the parser reads,
//! so the documented fields are the accepted ones. Ranges and cross-field rules are checked
//! by the parser (its errors name the field); the schemas give names, types and nesting.

use utoipa::openapi::schema::{ObjectBuilder, Schema, Type};
use utoipa::openapi::RefOr;
use utoipa::{PartialSchema, ToSchema};

use super::audit::{AuditDto, IlluminationAuditDto};
use super::calibrate::CalibrateDto;
use super::design::DesignDto;
use super::illumination::IlluminationDto;
use super::simulate::{SimulateDto, SweepDto};
use super::track::TrackDto;

/// Every job kind with the name of its spec's schema.
pub const KIND_SCHEMAS: [(&str, &str); 8] = [
    ("simulate", "SimulateSpec"),
    ("sweep", "SweepSpec"),
    ("illumination", "IlluminationSpec"),
    ("track", "TrackSpec"),
    ("calibrate", "CalibrateSpec"),
    ("audit", "AuditSpec"),
    ("illumination_audit", "IlluminationAuditSpec"),
    ("design", "DesignSpec"),
];

/// Adds each kind's spec schema (named as in [`KIND_SCHEMAS`], with `kind` required and fixed
/// to the kind) and every named schema they refer to (scenario, camera, data source, ...).
pub fn add_schemas(out: &mut Vec<(String, RefOr<Schema>)>) {
    add::<SimulateDto>("simulate", out);
    add::<SweepDto>("sweep", out);
    add::<IlluminationDto>("illumination", out);
    add::<TrackDto>("track", out);
    add::<CalibrateDto>("calibrate", out);
    add::<AuditDto>("audit", out);
    add::<IlluminationAuditDto>("illumination_audit", out);
    add::<DesignDto>("design", out);
}

fn add<T: ToSchema>(kind: &str, out: &mut Vec<(String, RefOr<Schema>)>) {
    let (_, name) = KIND_SCHEMAS
        .iter()
        .find(|(k, _)| *k == kind)
        .expect("every kind is listed");
    out.push(((*name).into(), pinned::<T>(kind)));
    T::schemas(out);
}

fn pinned<T: PartialSchema>(kind: &str) -> RefOr<Schema> {
    let mut schema = T::schema();
    if let RefOr::T(Schema::Object(object)) = &mut schema {
        object.properties.insert(
            "kind".into(),
            ObjectBuilder::new()
                .schema_type(Type::String)
                .enum_values(Some([kind]))
                .into(),
        );
        if !object.required.iter().any(|r| r == "kind") {
            object.required.insert(0, "kind".into());
        }
    }
    schema
}

fn string_enum(values: &[&str], description: &str) -> ObjectBuilder {
    ObjectBuilder::new()
        .schema_type(Type::String)
        .enum_values(Some(values.iter().copied()))
        .description(Some(description))
}

/// `physics::scenario::Link` on the wire.
pub fn link() -> ObjectBuilder {
    string_enum(
        &LINKS,
        "i2v: roadside light, camera in a car; v2i: car light, roadside camera; v2v: car to car",
    )
}

/// `measure::poc::Subpixel` on the wire.
pub fn subpixel() -> ObjectBuilder {
    string_enum(
        &SUBPIXELS,
        "continuous (default): Newton refinement of the POC peak; paper_grid: the paper's 0.1 px grid",
    )
}

const LINKS: [&str; 3] = ["i2v", "v2i", "v2v"];
const SUBPIXELS: [&str; 2] = ["continuous", "paper_grid"];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measure::poc::Subpixel;
    use crate::physics::scenario::Link;
    use crate::spec::JOB_KINDS;

    #[test]
    fn every_kind_has_a_schema_with_its_kind_fixed() {
        let kinds: Vec<&str> = KIND_SCHEMAS.iter().map(|(k, _)| *k).collect();
        assert_eq!(kinds, JOB_KINDS);
        let mut schemas = Vec::new();
        add_schemas(&mut schemas);
        for (kind, name) in KIND_SCHEMAS {
            let (_, schema) = schemas.iter().find(|(n, _)| n == name).expect(name);
            let json = serde_json::to_value(schema).unwrap();
            assert_eq!(
                json["properties"]["kind"]["enum"],
                serde_json::json!([kind])
            );
            assert_eq!(json["required"][0], "kind");
            // deny_unknown_fields carries over: a misspelt field is not silently allowed.
            assert_eq!(json["additionalProperties"], false, "{kind}: {json}");
        }
    }

    #[test]
    fn the_hand_listed_enums_are_what_the_parser_takes() {
        for v in LINKS {
            serde_json::from_value::<Link>(serde_json::json!(v)).unwrap();
        }
        for v in SUBPIXELS {
            serde_json::from_value::<Subpixel>(serde_json::json!(v)).unwrap();
        }
        assert!(serde_json::from_value::<Link>(serde_json::json!("x2y")).is_err());
    }
}
