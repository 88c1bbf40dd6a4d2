//! `audit`: the nominal scenario against measured flows (see [`crate::audit`]). The flows
//! come from a flow CSV (file or dataset) or from frames, tracked first exactly as the `track`
//! job does.

use serde::Serialize;

use super::{load_flow_series, JobContext, JobError};
use crate::audit::{audit_flows, AuditError, AuditReport};
use crate::measure::render::Roi;
use crate::physics::motion::Flows;
use crate::spec::{AuditMeasured, AuditSpec, SpecError};

#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct AuditResult {
    pub kind: &'static str,
    #[serde(flatten)]
    pub report: AuditReport,
    /// When the measured data were frames: how they were tracked.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tracked: Option<Tracked>,
}

/// The tracking that turned an audit's frames into its flow series.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct Tracked {
    pub frames: usize,
    pub width_px: usize,
    pub height_px: usize,
    pub bit_depth: u32,
    /// The window of the first pair (given, or found by detection).
    pub roi: Roi,
    pub warnings: Vec<String>,
    /// Flow pairs in runs the transmitter was off inside (blinking), each run measured as one
    /// displacement spread evenly over its pairs, and every simulation reported alike; 0
    /// without a blink sequence.
    pub bridged_pairs: usize,
}

/// Audit errors are the data's fault: they name a field (or a row) and map to exit 2 / 4xx.
pub fn invalid(e: AuditError) -> JobError {
    if e.message == "cancelled" && e.field.is_empty() {
        return JobError::Cancelled;
    }
    JobError::Invalid(SpecError::new(e.field, e.message))
}

/// Runs an audit on flows already at hand, with the speed measured over each pair if known.
/// The audit of `measured` (with its speed over each pair, if measured; `bridged`: runs of
/// pairs measured as one displacement, see [`crate::audit::model::Measurement::bridged`]).
pub fn run_on(
    spec: &AuditSpec,
    measured: &Flows,
    speed_kmh: Option<&[f64]>,
    bridged: &[std::ops::Range<usize>],
    ctx: &JobContext,
) -> Result<AuditResult, JobError> {
    let mut scenario = spec.scenario.clone();
    if let Some(v) = speed_kmh {
        // The nominal speed is the road's reference: the measured mean unless the spec set it.
        if !spec.speed_given && !v.is_empty() {
            scenario.speed_kmh = v.iter().sum::<f64>() / v.len() as f64;
        }
        scenario.speed_profile_mps = Some(v.iter().map(|kmh| kmh / 3.6).collect());
    }
    if !spec.frames_given {
        let max_pairs = crate::spec::scenario::limits::FRAMES_MAX as usize - 1;
        if measured.du.len() > max_pairs {
            return Err(JobError::Invalid(SpecError::new(
                "measured",
                format!(
                    "has {} flow pairs; an audit takes at most {max_pairs} (the scenario's \
                     frame limit): audit a part of the record",
                    measured.du.len()
                ),
            )));
        }
        scenario.frames = measured.du.len() as u32 + 1;
    }
    if let (Some(v), Some(frame)) = (
        speed_kmh,
        crate::physics::motion::frame_reaching_transmitter(&scenario),
    ) {
        let travel_m: f64 = v.iter().sum::<f64>() / 3.6 / scenario.fps;
        return Err(JobError::Invalid(SpecError::new(
            "measured",
            format!(
                "at the measured speed (the speed_kmh column) the camera comes within 1 m of the \
                 light at frame {frame}: the record drives {travel_m:.1} m; make \
                 scenario.distance_m greater than {:.1}",
                travel_m + 1.0
            ),
        )));
    }
    let options = crate::audit::FlowAuditOptions {
        bridged,
        ..spec.options
    };
    let report = audit_flows(&scenario, measured, options, ctx.progress).map_err(invalid)?;
    Ok(AuditResult {
        kind: "audit",
        report,
        tracked: None,
    })
}

pub fn run(spec: &AuditSpec, ctx: &JobContext) -> Result<AuditResult, JobError> {
    match &spec.measured {
        AuditMeasured::Flows(source) => {
            let measured = load_flow_series(ctx, source, "measured")?;
            run_on(
                spec,
                &measured.flows,
                measured.speed_kmh.as_deref(),
                &[],
                ctx,
            )
        }
        AuditMeasured::Frames(track_spec) => {
            let t = super::track::run_at(track_spec, ctx, "measured")?;
            // A blinking transmitter's off frames: each run of pairs they leave without an
            // estimate was measured as one displacement, spread evenly over its pairs here and
            // in every simulation alike.
            let mut measured = Flows {
                du: t.flows.du,
                dv: t.flows.dv,
            };
            let mut spans: Vec<std::ops::Range<usize>> = t
                .bridged
                .iter()
                .map(|b| b.first_pair..b.first_pair + b.pairs)
                .collect();
            for (b, span) in t.bridged.iter().zip(&spans) {
                for k in span.clone() {
                    measured.du[k] = b.du_px / b.pairs as f64;
                    measured.dv[k] = b.dv_px / b.pairs as f64;
                }
            }
            // Pairs after the last lit frame have no lit frame to bridge to: the record ends
            // at the last lit frame (unless the spec fixed its length).
            let mut warnings = t.warnings;
            if let (Some(last_lit), false) = (t.last_lit_frame, spec.frames_given) {
                // Pairs from the last lit frame on: pair k joins frames k and k + 1.
                let after = measured.du.len().saturating_sub(last_lit);
                if after > 0 && last_lit > 0 {
                    warnings.push(format!(
                        "the last {after} frame pairs follow the last lit frame ({last_lit}) \
                         and cannot be bridged: audited the record up to it"
                    ));
                    measured.du.truncate(last_lit);
                    measured.dv.truncate(last_lit);
                }
            }
            // Dark frames before the first lit one (a record that starts inside the code): the
            // record starts at the first lit frame, with the scenario where that frame is.
            let mut spec = std::borrow::Cow::Borrowed(spec);
            if let (Some(first_lit), false) = (t.first_lit_frame, spec.frames_given) {
                if first_lit > 0 && first_lit < measured.du.len() {
                    let s = &spec.scenario;
                    let moved_m = if s.link.closes_distance() {
                        s.speed_mps() * first_lit as f64 / s.fps
                    } else {
                        0.0
                    };
                    warnings.push(format!(
                        "the first {first_lit} frames are unlit (the record starts inside the \
                         code): audited from frame {first_lit}, {moved_m:.2} m nearer the light \
                         than scenario.distance_m"
                    ));
                    measured.du.drain(..first_lit);
                    measured.dv.drain(..first_lit);
                    for r in spans.iter_mut() {
                        *r = r.start - first_lit..r.end - first_lit;
                    }
                    spec.to_mut().scenario.distance_m -= moved_m;
                }
            }
            // A gap left would shift every later flow in time against the model: say where.
            if let Some(k) = measured
                .du
                .iter()
                .zip(&measured.dv)
                .position(|(a, b)| !a.is_finite() || !b.is_finite())
            {
                let gaps = measured.du.iter().filter(|x| !x.is_finite()).count();
                return Err(SpecError::new(
                    "measured.frames",
                    format!(
                        "tracking gave no estimate for {gaps} frame pairs (the first: pair {k}, \
                         frames {k} and {}); an audit needs an unbroken series (check the \
                         roi, the threshold, or a blink sequence: with one, runs of unlit \
                         frames between lit ones are bridged)",
                        k + 1
                    ),
                )
                .into());
            }
            let mut result = run_on(&spec, &measured, None, &spans, ctx)?;
            result.tracked = Some(Tracked {
                frames: t.frames,
                width_px: t.width_px,
                height_px: t.height_px,
                bit_depth: t.bit_depth,
                roi: t.roi,
                warnings,
                bridged_pairs: spans.iter().map(|r| r.len()).sum(),
            });
            Ok(result)
        }
    }
}
