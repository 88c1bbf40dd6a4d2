//! `audit`: the nominal scenario against measured flows (see [`crate::audit`]). The audit takes
//! flows, so any source that yields them (a flow CSV or dataset today, tracked frames later)
//! plugs in here.

use serde::Serialize;

use super::{load_flows, JobContext, JobError};
use crate::audit::{audit_flows, AuditError, AuditReport};
use crate::physics::motion::Flows;
use crate::spec::{AuditSpec, SpecError};

#[derive(Debug, Clone, Serialize)]
pub struct AuditResult {
    pub kind: &'static str,
    #[serde(flatten)]
    pub report: AuditReport,
}

/// Audit errors are the data's fault: they name a field (or a row) and map to exit 2 / 4xx.
pub fn invalid(e: AuditError) -> JobError {
    if e.message == "cancelled" && e.field.is_empty() {
        return JobError::Cancelled;
    }
    JobError::Invalid(SpecError::new(e.field, e.message))
}

/// Runs an audit on flows already at hand.
pub fn run_on(
    spec: &AuditSpec,
    measured: &Flows,
    ctx: &JobContext,
) -> Result<AuditResult, JobError> {
    let mut scenario = spec.scenario.clone();
    if !spec.frames_given {
        scenario.frames = measured.du.len() as u32 + 1;
    }
    let report = audit_flows(&scenario, measured, spec.options, ctx.progress).map_err(invalid)?;
    Ok(AuditResult {
        kind: "audit",
        report,
    })
}

pub fn run(spec: &AuditSpec, ctx: &JobContext) -> Result<AuditResult, JobError> {
    let measured = load_flows(ctx, &spec.measured, "measured")?;
    run_on(spec, &measured, ctx)
}
