//! `simulate`: flows of one scenario, their statistics and histograms, and KL against measured
//! flows when given.

use serde::Serialize;

use super::{load_flows, JobContext, JobError};
use crate::physics::motion::{analytic_flows, Flows, MotionError};
use crate::physics::scenario::Scenario;
use crate::spec::{join, Method, SimulateSpec, SpecError};
use crate::stats::histogram::{joint_cells, JOINT_CELLS_MAX};
use crate::stats::kl::small_sample_warning;
use crate::stats::{flow_stats, kl_flows, FlowStats, Histogram1d, Histogram2d, Kl, BIN_PX};

#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct Histograms {
    pub bin_px: f64,
    pub du: Histogram1d,
    pub dv: Histogram1d,
    pub joint: Histogram2d,
}

impl Histograms {
    pub fn of(flows: &Flows) -> Self {
        Self {
            bin_px: BIN_PX,
            du: Histogram1d::from_samples(&flows.du),
            dv: Histogram1d::from_samples(&flows.dv),
            joint: Histogram2d::from_samples(&flows.du, &flows.dv),
        }
    }
}

/// Statistics every flow-producing job reports.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct FlowSummary {
    pub pairs: usize,
    pub stats: FlowStats,
    /// Null when no pair is finite.
    #[schema(nullable)]
    pub p_exceed_1px: f64,
    pub histogram: Histograms,
}

impl FlowSummary {
    pub fn of(flows: &Flows) -> Self {
        let (stats, p_exceed_1px) = flow_stats(&flows.du, &flows.dv);
        Self {
            pairs: flows.du.len(),
            stats,
            p_exceed_1px,
            histogram: Histograms::of(flows),
        }
    }
}

#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct FlowSeries {
    /// px per frame pair; null where the tracker had no estimate.
    #[schema(value_type = Vec<Option<f64>>)]
    pub du: Vec<f64>,
    #[schema(value_type = Vec<Option<f64>>)]
    pub dv: Vec<f64>,
}

#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct MeasuredSummary {
    pub pairs: usize,
    pub stats: FlowStats,
    /// Null when no pair is finite.
    #[schema(nullable)]
    pub p_exceed_1px: f64,
}

#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct SimulateResult {
    pub kind: &'static str,
    pub method: Method,
    pub scenario: Scenario,
    #[serde(flatten)]
    pub summary: FlowSummary,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub flows: Option<FlowSeries>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub measured: Option<MeasuredSummary>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kl: Option<Kl>,
    /// What weakens the comparison with `measured` (a series of another length than the
    /// simulation's); empty without one.
    pub warnings: Vec<String>,
}

/// The scenario's analytic flows; a motion that leaves the model's domain is the spec's fault,
/// reported at `path` (`scenario`, `base`).
pub fn scenario_flows(s: &Scenario, path: &str) -> Result<Flows, JobError> {
    analytic_flows(s).map(|(_, flows)| flows).map_err(|e| {
        // Would the transmitter stay in the image without vibration? Then the vibration
        // carries it out, not the geometry.
        let still = || {
            let mut q = s.clone();
            q.vibration = crate::physics::vibration::Vibration::default();
            analytic_flows(&q).is_ok()
        };
        let camera = &s.camera;
        let (field, hint) = match e {
            MotionError::Reached { .. } => (
                join(path, "distance_m"),
                "; make distance_m larger or lower speed_kmh or frames".to_string(),
            ),
            MotionError::LeavesImage { .. } if still() => {
                (
                    join(path, "vibration"),
                    format!(
                    "; the vibration's amplitudes carry the transmitter out of the image (without \
                     vibration it stays in): make them smaller, or give the camera a larger \
                     image or a wider view (camera: {} x {} px of {} um at f = {} mm)",
                    camera.width_px, camera.height_px, camera.pixel_pitch_um, camera.focal_length_mm
                ),
                )
            }
            MotionError::LeavesImage { .. } => (
                join(path, "led_offset_m"),
                "; move the transmitter nearer the axis, shorten the record or use a wider image"
                    .to_string(),
            ),
        };
        JobError::Invalid(SpecError::new(field, format!("{e}{hint}")))
    })
}

/// Refuses flows whose dense joint histogram would exceed [`JOINT_CELLS_MAX`] cells (motion of
/// hundreds of px per frame, from a spec that is valid field by field).
fn check_histogram_size(flows: &Flows) -> Result<(), JobError> {
    let cells = joint_cells(&flows.du, &flows.dv);
    if cells <= JOINT_CELLS_MAX {
        return Ok(());
    }
    let span = |x: &[f64]| {
        let finite = x.iter().filter(|v| v.is_finite());
        finite.clone().fold(f64::MIN, |a, &b| a.max(b)) - finite.fold(f64::MAX, |a, &b| a.min(b))
    };
    Err(JobError::Invalid(SpecError::new(
        "scenario.vibration",
        format!(
            "the flows span {:.0} px (du) by {:.0} px (dv) per frame: their joint histogram of 0.1 px \
             bins would hold {cells} cells, more than {JOINT_CELLS_MAX}; motion this large is far \
             beyond any tracking window: make the vibration's amplitudes smaller",
            span(&flows.du),
            span(&flows.dv)
        ),
    )))
}

pub fn run(spec: &SimulateSpec, ctx: &JobContext) -> Result<SimulateResult, JobError> {
    ctx.progress.checkpoint(0.0)?;
    let flows = match spec.method {
        Method::Analytic => scenario_flows(&spec.scenario, "scenario")?,
        Method::Image => {
            // Validates the motion (the same errors as analytic), then renders and measures.
            scenario_flows(&spec.scenario, "scenario")?;
            use crate::measure::render::{image_flows, ImageFlowsError, MAX_RENDER_WINDOW_PX};
            image_flows(
                &spec.scenario,
                &spec.render,
                crate::measure::poc::PocConfig::default(),
                |done| ctx.progress.checkpoint(0.5 * done).is_ok(),
            )
            .map_err(|e| match e {
                ImageFlowsError::Motion(e) => JobError::Failed(e.to_string()),
                ImageFlowsError::Stopped => JobError::Cancelled,
                ImageFlowsError::WindowTooLarge(w, h) => JobError::Invalid(SpecError::new(
                    "method",
                    format!(
                        "the transmitter's image needs a {w} x {h} px render window, more than \
                         the image method's {MAX_RENDER_WINDOW_PX} px; use method analytic, or a \
                         longer distance or a shorter focal length"
                    ),
                )),
            })?
            .0
        }
    };
    ctx.progress.checkpoint(0.5)?;
    check_histogram_size(&flows)?;
    let mut warnings = Vec::new();
    let (measured, kl) = match &spec.measured {
        Some(src) => {
            let m = load_flows(ctx, src, "measured", spec.scenario.fps)?;
            let (stats, p) = flow_stats(&m.du, &m.dv);
            let kl = kl_flows((&m.du, &m.dv), (&flows.du, &flows.dv));
            warnings.extend(small_sample_warning((&m.du, &m.dv)));
            if m.du.len() != flows.du.len() {
                let frames = m.du.len() + 1;
                let fix = if frames <= crate::spec::scenario::limits::FRAMES_MAX as usize {
                    format!("set scenario.frames to {frames} to match")
                } else {
                    "compare a part of the series".to_string()
                };
                warnings.push(format!(
                    "the measured series has {} pairs and the simulation {} (scenario.frames = \
                     {}): the KL compares histograms of different sizes; {fix}",
                    m.du.len(),
                    flows.du.len(),
                    spec.scenario.frames,
                ));
            }
            (
                Some(MeasuredSummary {
                    pairs: m.du.len(),
                    stats,
                    p_exceed_1px: p,
                }),
                Some(kl),
            )
        }
        None => (None, None),
    };
    Ok(SimulateResult {
        kind: "simulate",
        method: spec.method,
        scenario: spec.scenario.clone(),
        summary: FlowSummary::of(&flows),
        flows: spec.include_flows.then(|| FlowSeries {
            du: flows.du.clone(),
            dv: flows.dv.clone(),
        }),
        measured,
        kl,
        warnings,
    })
}
