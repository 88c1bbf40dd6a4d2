//! The wire format of every job kind (the same JSON over HTTP and in `occsim run`) and its
//! validation into resolved specs. The only module that knows field names of the wire format.
//!
//! Parse, don't validate: `parse_job` turns JSON into a [`JobSpec`] whose scenarios are fully
//! resolved, or a [`SpecError`] naming the field. One file per job kind (`simulate` holds
//! `sweep`, `audit` holds `illumination_audit`); the scenario, shared by most, in `scenario`.

mod audit;
mod calibrate;
pub mod design;
pub mod error;
mod illumination;
pub(crate) mod json;
pub mod scenario;
pub mod schema;
mod shape;
mod simulate;
mod track;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};
use serde_json::Value;

pub use audit::{
    AuditMeasured, AuditSpec, IlluminationAuditSpec, GYRO_RESOLUTION_MAX_RAD_S,
    GYRO_RESOLUTION_MIN_RAD_S, GYRO_SAMPLE_RATE_MIN_HZ, NULL_SIMULATIONS_MAX,
};
pub use calibrate::{
    parse_axis_name, CalibrateSpec, CalibrationTarget, VarianceTarget, CALIBRATE_MIN_FLOWS,
};
pub use error::{from_value, join, Range, SpecError};
pub(crate) use illumination::LedDto;
pub use illumination::{IlluminationSpec, DISTANCES_MAX};
pub use scenario::{parse_scenario, ScenarioDto};
pub use simulate::{
    Method, SimulateSpec, SweepPoint, SweepSpec, SWEEP_POINTS_MAX, SWEEP_POINT_BYTES_MAX,
};
pub use track::TrackSpec;

/// Every job kind of the contract; those this build does not run are refused by name.
pub const JOB_KINDS: [&str; 8] = [
    "simulate",
    "sweep",
    "illumination",
    "track",
    "calibrate",
    "audit",
    "illumination_audit",
    "design",
];

/// Where measured data comes from. `file` only in `occsim run`; the server only takes datasets.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    File(PathBuf),
    Dataset(String),
}

/// Measured data: `{"dataset": "<id>"}` of an upload (`{"file": "path"}` only in `occsim run`).
#[derive(Debug, Clone, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[schema(as = DataSource)]
#[serde(deny_unknown_fields)]
pub(super) struct SourceDto {
    file: Option<String>,
    dataset: Option<String>,
}

pub(super) fn parse_source(value: &Value, path: &str) -> Result<Source, SpecError> {
    let dto: SourceDto = from_value(value, path)?;
    match (dto.file, dto.dataset) {
        (Some(f), None) if !f.is_empty() => Ok(Source::File(PathBuf::from(f))),
        (None, Some(d)) if !d.is_empty() => Ok(Source::Dataset(d)),
        _ => Err(SpecError::new(
            path,
            "must be exactly one of {\"file\": \"path\"} or {\"dataset\": \"id\"}",
        )),
    }
}

#[derive(Debug, Clone)]
pub enum JobSpec {
    Track(TrackSpec),
    Simulate(SimulateSpec),
    Sweep(SweepSpec),
    Illumination(IlluminationSpec),
    Calibrate(CalibrateSpec),
    Design(design::DesignSpec),
    Audit(AuditSpec),
    IlluminationAudit(IlluminationAuditSpec),
}

impl JobSpec {
    pub fn kind(&self) -> &'static str {
        match self {
            JobSpec::Track(_) => "track",
            JobSpec::Simulate(_) => "simulate",
            JobSpec::Sweep(_) => "sweep",
            JobSpec::Illumination(_) => "illumination",
            JobSpec::Calibrate(_) => "calibrate",
            JobSpec::Design(_) => "design",
            JobSpec::Audit(_) => "audit",
            JobSpec::IlluminationAudit(_) => "illumination_audit",
        }
    }
}

/// Parses a job spec from JSON text.
pub fn parse_job_str(text: &str) -> Result<JobSpec, SpecError> {
    let value: Value =
        json::parse_strict(text.as_bytes()).map_err(|e| SpecError::new("", json::describe(&e)))?;
    parse_job(&value)
}

/// Parses and validates a job spec.
pub fn parse_job(value: &Value) -> Result<JobSpec, SpecError> {
    let obj = value
        .as_object()
        .ok_or_else(|| SpecError::new("", "a job spec must be a JSON object"))?;
    let kind = match obj.get("kind") {
        Some(Value::String(k)) => k.as_str(),
        Some(other) => {
            return Err(SpecError::new(
                "kind",
                format!("must be a string, got {other}"),
            ))
        }
        None => {
            return Err(SpecError::new(
                "kind",
                format!("missing; one of {}", JOB_KINDS.join(", ")),
            ))
        }
    };
    match kind {
        "simulate" => simulate::parse_simulate(value).map(JobSpec::Simulate),
        "sweep" => simulate::parse_sweep(value).map(JobSpec::Sweep),
        "illumination" => illumination::parse_illumination(value).map(JobSpec::Illumination),
        "calibrate" => calibrate::parse_calibrate(value).map(JobSpec::Calibrate),
        "design" => design::parse_design(value).map(JobSpec::Design),
        "track" => track::parse_track(value).map(JobSpec::Track),
        "audit" => audit::parse_audit(value).map(JobSpec::Audit),
        "illumination_audit" => {
            audit::parse_illumination_audit(value).map(JobSpec::IlluminationAudit)
        }
        k if JOB_KINDS.contains(&k) => Err(SpecError::new(
            "kind",
            format!("job kind '{k}' is not built in this version of occsim"),
        )),
        k => Err(SpecError::new(
            "kind",
            format!("unknown job kind '{k}'; one of {}", JOB_KINDS.join(", ")),
        )),
    }
}
