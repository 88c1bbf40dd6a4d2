//! `track`: frames from a file or dataset -> flows by POC, their statistics and histograms as in
//! `simulate`, and KL against a simulated scenario when one is given.

use serde::Serialize;

use super::simulate::{scenario_flows, FlowSeries, FlowSummary, MeasuredSummary};
use super::{JobContext, JobError};
use crate::measure::open::open_frames;
use crate::measure::poc::{PocConfig, Subpixel};
use crate::measure::render::Roi;
use crate::measure::track::{track, TrackError, TrackOptions};
use crate::spec::{join, SpecError, TrackSpec};
use crate::stats::kl::small_sample_warning;
use crate::stats::{flow_stats, kl_flows, Kl};

#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct TrackResult {
    pub kind: &'static str,
    pub fps: f64,
    pub frames: usize,
    pub width_px: usize,
    pub height_px: usize,
    pub bit_depth: u32,
    /// The window of the first pair (given, or found by detection).
    pub roi: Roi,
    pub subpixel: Subpixel,
    /// One entry per frame pair; null where no estimate is possible.
    pub flows: FlowSeries,
    #[serde(flatten)]
    pub summary: FlowSummary,
    /// The scenario's simulated flows, when one was given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub simulated: Option<MeasuredSummary>,
    /// D(measured || simulated), when a scenario was given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kl: Option<Kl>,
    pub warnings: Vec<String>,
    /// Under a blink sequence: the runs of pairs whose `flows` are null because the transmitter
    /// was off inside them, each measured as one displacement between the lit frames at its
    /// ends. Absent when there are none.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub bridged: Vec<BridgedPairs>,
    /// Under a blink sequence, the first and the last frame the transmitter was lit in (for an
    /// audit, which starts and ends the record there).
    #[serde(skip)]
    pub first_lit_frame: Option<usize>,
    #[serde(skip)]
    pub last_lit_frame: Option<usize>,
}

/// Flow pairs `first_pair .. first_pair + pairs` measured as one displacement.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct BridgedPairs {
    pub first_pair: usize,
    pub pairs: usize,
    /// The displacement over the whole run, px.
    pub du_px: f64,
    pub dv_px: f64,
}

/// The largest |du| or |dv| of the pairs that have an estimate, px.
fn largest_step_px(du: &[f64], dv: &[f64]) -> f64 {
    du.iter()
        .chain(dv)
        .filter(|x| x.is_finite())
        .fold(0.0, |m: f64, x| m.max(x.abs()))
}

pub fn run(spec: &TrackSpec, ctx: &JobContext) -> Result<TrackResult, JobError> {
    run_at(spec, ctx, "")
}

/// [`run`] for a track spec at `at` in the job spec (an audit's `measured`): errors name
/// their fields under it.
pub fn run_at(spec: &TrackSpec, ctx: &JobContext, at: &str) -> Result<TrackResult, JobError> {
    let frames_field = join(at, "frames");
    ctx.progress.checkpoint(0.0)?;
    let path = ctx.sources.resolve(&spec.frames, &frames_field)?;
    let mut src =
        open_frames(&path).map_err(|e| SpecError::new(frames_field.clone(), e.to_string()))?;
    let info = src.info();
    let simulated = spec
        .scenario
        .as_ref()
        .map(|s| scenario_flows(s, "scenario"))
        .transpose()?;
    // The search spans the default flow bound, or more where the scenario compared with
    // moves farther (its largest step plus a pixel): a scenario never narrows what is measured,
    // so the flows do not depend on the model they are compared with.
    let simulated_max_px = simulated.as_ref().map(|f| largest_step_px(&f.du, &f.dv));
    let max_flow_px = TrackOptions::default()
        .max_flow_px
        .max(simulated_max_px.unwrap_or(0.0) + 1.0);
    let opts = TrackOptions {
        roi: spec.roi,
        threshold: spec.threshold,
        max_flow_px,
        blink: spec.blink.clone(),
        poc: match spec.subpixel {
            Subpixel::Continuous => PocConfig::default(),
            Subpixel::PaperGrid => PocConfig::paper(),
        },
        ..Default::default()
    };
    let progress = ctx.progress;
    let result = track(src.as_mut(), &opts, |f| {
        progress.set(0.95 * f);
        !progress.is_cancelled()
    })
    .map_err(|e| match e {
        _ if ctx.progress.is_cancelled() => JobError::Cancelled,
        TrackError::Read(e) => SpecError::new(frames_field.clone(), e.to_string()).into(),
        TrackError::Input { field, message } => SpecError::new(join(at, field), message).into(),
    })?;
    let mut warnings = result.warnings;
    let fps = match (spec.fps, info.record_rate_hz) {
        (Some(f), _) => f,
        (None, Some(f)) => f,
        (None, None) => {
            warnings
                .push("no `fps` given and the file states no frame rate: 1000 fps assumed".into());
            1000.0
        }
    };
    if let (Some(f), Some(rate)) = (spec.fps, info.record_rate_hz) {
        if (f - rate).abs() > 1e-6 * rate {
            warnings.push(format!(
                "the frame rate used is {f} fps (`fps`, or an audit's scenario.fps) but the \
                 file was recorded at {rate} fps: flows are per recorded frame, so a model \
                 compared with them should run at {rate} fps"
            ));
        }
    }
    let flows = result.flows;
    if let Some(model_px) = simulated_max_px {
        let measured_px = largest_step_px(&flows.du, &flows.dv);
        if measured_px > model_px + 1.0 {
            warnings.push(format!(
                "the tracked flows reach {measured_px:.2} px per frame, the scenario's at most \
                 {model_px:.2}: the record moves in a way the scenario compared with does not"
            ));
        }
    }
    if let Some(s) = &spec.scenario {
        if (s.fps - fps).abs() > 1e-6 * fps {
            warnings.push(format!(
                "scenario.fps is {} but the frames run at {fps} fps: the KL compares flows per \
                 frame at different frame rates",
                s.fps
            ));
        }
        if s.frames as usize != info.frames {
            warnings.push(format!(
                "scenario.frames is {} but the file holds {} frames: the KL compares histograms \
                 of {} simulated and {} measured pairs",
                s.frames,
                info.frames,
                s.frames.saturating_sub(1),
                info.frames.saturating_sub(1)
            ));
        }
    }
    let (simulated, kl) = match simulated {
        Some(sim) => {
            let (stats, p) = flow_stats(&sim.du, &sim.dv);
            // KL on the pairs that have an estimate.
            let (du, dv): (Vec<f64>, Vec<f64>) = flows
                .du
                .iter()
                .zip(&flows.dv)
                .filter(|(a, b)| a.is_finite() && b.is_finite())
                .map(|(&a, &b)| (a, b))
                .unzip();
            (
                Some(MeasuredSummary {
                    pairs: sim.du.len(),
                    stats,
                    p_exceed_1px: p,
                }),
                (!du.is_empty()).then(|| {
                    warnings.extend(small_sample_warning((&du, &dv)));
                    kl_flows((&du, &dv), (&sim.du, &sim.dv))
                }),
            )
        }
        None => (None, None),
    };
    Ok(TrackResult {
        kind: "track",
        fps,
        frames: info.frames,
        width_px: info.width_px,
        height_px: info.height_px,
        bit_depth: info.bit_depth,
        roi: result.roi,
        subpixel: spec.subpixel,
        summary: FlowSummary::of(&flows),
        flows: FlowSeries {
            du: flows.du,
            dv: flows.dv,
        },
        simulated,
        kl,
        warnings,
        first_lit_frame: result.first_lit_frame,
        last_lit_frame: result.last_lit_frame,
        bridged: result
            .bridges
            .into_iter()
            .map(|b| BridgedPairs {
                first_pair: b.pairs.start,
                pairs: b.pairs.len(),
                du_px: b.du_px,
                dv_px: b.dv_px,
            })
            .collect(),
    })
}
