//! `illumination_audit`: a measured brightest-pixel curve against the pixel illumination model
//! (see [`crate::audit::illumination`]).

use serde::Serialize;

use super::audit::invalid;
use super::{load_peaks, JobContext, JobError};
use crate::audit::{audit_illumination, AuditReport};
use crate::spec::IlluminationAuditSpec;

#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct IlluminationAuditResult {
    pub kind: &'static str,
    #[serde(flatten)]
    pub report: AuditReport,
}

pub fn run(
    spec: &IlluminationAuditSpec,
    ctx: &JobContext,
) -> Result<IlluminationAuditResult, JobError> {
    let samples = load_peaks(ctx, &spec.measured, "measured")?;
    let max_value = (2f64).powi(spec.bit_depth as i32) - 1.0;
    let report = audit_illumination(&spec.camera, &spec.led, &samples, max_value).map_err(|e| {
        // A row's error names its file, as the CSV reader's own errors do.
        let named = if e.field == "measured" && e.message.starts_with("row ") {
            let name = super::source_name(&spec.measured);
            crate::audit::AuditError::new(e.field.clone(), format!("{name} {}", e.message))
        } else {
            e
        };
        invalid(named)
    })?;
    Ok(IlluminationAuditResult {
        kind: "illumination_audit",
        report,
    })
}
