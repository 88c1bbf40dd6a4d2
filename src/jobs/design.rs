//! `design`: the uses the paper names for its models, answered with the model's assumptions
//! stated. Closed forms from `physics::design` for S_I; simulations with the scenario's
//! (by default the calibrated) vibration for the tracking window and the frame rate.

use serde::Serialize;
use serde_json::{json, Map, Value};

use super::simulate::scenario_flows;
use super::{JobContext, JobError};
use crate::physics::design::{
    max_pixel_pitch_um, min_focal_length_mm, min_led_diameter_mm, quantile, reach_distance_m,
    window_half_width_px,
};
use crate::physics::scenario::Scenario;
use crate::spec::design::{AreaQuestion, DesignSpec, Question};
use crate::spec::scenario::limits;
use crate::stats::flow_stats;

#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct DesignResult {
    pub kind: &'static str,
    pub question: &'static str,
    /// False when no value within the given bounds meets the target; `reason` says why.
    pub reachable: bool,
    /// The answer as a sentence.
    pub answer: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// The numbers of the answer, named with their units.
    #[serde(flatten)]
    pub values: Map<String, Value>,
    pub assumptions: Vec<String>,
}

pub fn run(spec: &DesignSpec, ctx: &JobContext) -> Result<DesignResult, JobError> {
    match spec {
        DesignSpec::Area(q, a) => Ok(area(*q, a)),
        DesignSpec::TrackingWindow {
            scenario,
            probability,
        } => tracking_window(scenario, *probability),
        DesignSpec::FrameRate {
            scenario,
            probability,
            max_motion_px,
            fps_range_hz,
        } => frame_rate(scenario, *probability, *max_motion_px, *fps_range_hz, ctx),
    }
}

fn area_assumptions() -> Vec<String> {
    [
        "Projected LED area S_I = f^2 S / (sigma^2 d^2) (the paper's eq. 24), with the magnification M ~ f/d (d >> f).",
        "The LED is a disc of diameter D (S = pi D^2 / 4) facing the camera on the optical axis.",
        "While S_I >= 1 the brightest pixel's DC gain does not depend on distance (eq. 25); below one pixel it falls as 1/d^2 (eq. 26).",
        "No fill factor, blur, saturation or sub-pixel straddling: a spot of about one pixel often straddles two pixels in practice, so keep a margin (k > 1).",
    ]
    .map(String::from)
    .to_vec()
}

/// The smallest LED, shortest lens or coarsest pixels with S_I >= k at the target distance.
fn area(q: Question, a: &AreaQuestion) -> DesignResult {
    let (d, k) = (a.target_distance_m, a.min_projected_area_px);
    let (lo, hi) = a.available;
    let cam = &a.camera;
    // (field, unit, required value, true when larger values also meet the target)
    let (field, unit, what, required, larger_ok) = match q {
        Question::LedDiameter => (
            "led_diameter_mm",
            "mm",
            "LED diameter",
            min_led_diameter_mm(cam.focal_px(), d, k),
            true,
        ),
        Question::FocalLength => (
            "focal_length_mm",
            "mm",
            "focal length",
            min_focal_length_mm(cam.pixel_pitch_um, a.led.diameter_mm, d, k),
            true,
        ),
        _ => (
            "pixel_pitch_um",
            "um",
            "pixel pitch",
            max_pixel_pitch_um(cam.focal_length_mm, a.led.diameter_mm, d, k),
            false,
        ),
    };
    let chosen = if larger_ok {
        (required <= hi).then_some(required.max(lo))
    } else {
        (required >= lo).then_some(required.min(hi))
    };
    let mut values = Map::new();
    values.insert("target_distance_m".into(), json!(d));
    values.insert("min_projected_area_px".into(), json!(k));
    values.insert(format!("required_{field}"), json!(required));
    values.insert(field.into(), chosen.map_or(Value::Null, |c| json!(c)));
    values.insert(format!("available_{field}"), json!([lo, hi]));
    let (mut focal_mm, mut pitch_um, mut diameter_mm) =
        (cam.focal_length_mm, cam.pixel_pitch_um, a.led.diameter_mm);
    if let Some(c) = chosen {
        match q {
            Question::LedDiameter => diameter_mm = c,
            Question::FocalLength => focal_mm = c,
            _ => pitch_um = c,
        }
        let focal_px = focal_mm * 1e-3 / (pitch_um * 1e-6);
        let s_m2 = std::f64::consts::PI * (diameter_mm * 1e-3 / 2.0).powi(2);
        values.insert(
            "projected_area_px".into(),
            json!(focal_px.powi(2) * s_m2 / (d * d)),
        );
        values.insert(
            "reach_distance_m".into(),
            json!(reach_distance_m(focal_px, diameter_mm, k)),
        );
    }
    values.insert("focal_length_mm_used".into(), json!(focal_mm));
    values.insert("pixel_pitch_um_used".into(), json!(pitch_um));
    values.insert("led_diameter_mm_used".into(), json!(diameter_mm));
    let bound = if larger_ok { "at least" } else { "at most" };
    let article = if what.starts_with("LED") { "an" } else { "a" };
    let (reachable, answer, reason) = match chosen {
        Some(c) => (
            true,
            format!(
                "With {article} {what} of {c:.4} {unit}, S_I >= {k} px at {d} m (the target needs {bound} {required:.4} {unit})."
            ),
            None,
        ),
        None => {
            let (edge, word) = if larger_ok { (hi, "largest") } else { (lo, "smallest") };
            (
                false,
                format!("No available {what} keeps S_I >= {k} px at {d} m."),
                Some(format!(
                    "S_I >= {k} px at {d} m needs {article} {what} of {bound} {required:.4} {unit}; the {word} available is {edge} {unit}."
                )),
            )
        }
    };
    let mut assumptions = area_assumptions();
    if q == Question::FocalLength {
        assumptions.push(
            "A longer lens only enlarges S_I (and narrows the field of view): the answer is the shortest lens that reaches the target.".into(),
        );
    }
    if q == Question::PixelPitch {
        assumptions.push(
            "Finer pixels only enlarge S_I: the answer is the coarsest pitch that reaches the target.".into(),
        );
    }
    DesignResult {
        kind: "design",
        question: q.name(),
        reachable,
        answer,
        reason,
        values,
        assumptions,
    }
}

fn motion_assumptions(s: &Scenario) -> Vec<String> {
    vec![
        format!(
            "Per-frame motion from the analytic motion model of the {} link at {} km/h, {} frames at {} fps, seed {}, with the scenario's vibration (by default the paper-calibrated one).",
            s.link.name(), s.speed_kmh, s.frames, s.fps, s.seed
        ),
        "The window is square and centred on the transmitter's last position, with no motion prediction.".into(),
        "The transmitter is a point (its image's reference point): add the spot's own size to the window.".into(),
        "Quantiles are nearest-rank over the simulated frame pairs: a probability finer than 1/pairs is not resolved.".into(),
    ]
}

/// The window (px) holding the per-frame motion with probability p.
fn tracking_window(s: &Scenario, p: f64) -> Result<DesignResult, JobError> {
    let flows = scenario_flows(s, "scenario")?;
    let (_, p_exceed) = flow_stats(&flows.du, &flows.dv);
    let abs = |xs: &[f64]| xs.iter().map(|x| x.abs()).collect::<Vec<_>>();
    let (Some(w), Some(w_du), Some(w_dv)) = (
        window_half_width_px(&flows.du, &flows.dv, p),
        quantile(abs(&flows.du), p),
        quantile(abs(&flows.dv), p),
    ) else {
        return Err(JobError::Failed(
            "the scenario produced no finite flows".into(),
        ));
    };
    let pairs = flows.du.len();
    let side = 2.0 * w.ceil() + 1.0;
    let mut values = Map::new();
    values.insert("probability".into(), json!(p));
    values.insert("half_width_px".into(), json!(w));
    values.insert("du_half_width_px".into(), json!(w_du));
    values.insert("dv_half_width_px".into(), json!(w_dv));
    values.insert("window_side_px".into(), json!(side));
    values.insert("pairs".into(), json!(pairs));
    values.insert("p_exceed_1px".into(), json!(p_exceed));
    // The whole trade-off, for the figure: probability against half-width, 1 % steps.
    let grid: Vec<f64> = (1..=100).map(|i| i as f64 / 100.0).collect();
    let widths: Vec<Option<f64>> = grid
        .iter()
        .map(|&q| window_half_width_px(&flows.du, &flows.dv, q))
        .collect();
    values.insert(
        "window_curve".into(),
        json!({"probability": grid, "half_width_px": widths}),
    );
    let mut assumptions = motion_assumptions(s);
    if p > 1.0 - 1.0 / pairs as f64 {
        assumptions.push(format!(
            "With {pairs} pair{}, probability {p} is the largest motion simulated: use more frames to resolve it.",
            if pairs == 1 { "" } else { "s" }
        ));
    }
    Ok(DesignResult {
        kind: "design",
        question: "tracking_window",
        reachable: true,
        answer: format!(
            "With probability {p}, the per-frame motion stays within {w:.3} px on both axes ({w_du:.3} px in du, {w_dv:.3} px in dv): \
             a window of {side} x {side} px centred on the last position holds it."
        ),
        reason: None,
        values,
        assumptions,
    })
}

/// The scenario at another frame rate over the same record duration and seed.
fn at_rate(s: &Scenario, fps: f64) -> Scenario {
    let frames = (s.duration_s() * fps).round() + 1.0;
    Scenario {
        fps,
        frames: frames.clamp(limits::FRAMES_MIN as f64, limits::FRAMES_MAX as f64) as u32,
        ..s.clone()
    }
}

/// The motion quantile at each rate tried, kept for the figure of the search.
struct Search<'a> {
    scenario: &'a Scenario,
    probability: f64,
    tried: Vec<(f64, f64)>,
}

impl Search<'_> {
    fn motion_at(&mut self, fps: f64) -> Result<f64, JobError> {
        let flows = scenario_flows(&at_rate(self.scenario, fps), "scenario")?;
        let w = window_half_width_px(&flows.du, &flows.dv, self.probability)
            .ok_or_else(|| JobError::Failed("the scenario produced no finite flows".into()))?;
        self.tried.push((fps, w));
        Ok(w)
    }

    fn tried_json(&self) -> Value {
        let mut t = self.tried.clone();
        t.sort_by(|a, b| a.0.total_cmp(&b.0));
        t.dedup_by(|a, b| a.0 == b.0);
        json!({"fps": t.iter().map(|p| p.0).collect::<Vec<_>>(),
               "half_width_px": t.iter().map(|p| p.1).collect::<Vec<_>>()})
    }
}

/// The lowest frame rate keeping the per-frame motion within `bound` px with probability p.
fn frame_rate(
    s: &Scenario,
    p: f64,
    bound_px: f64,
    (lo, hi): (f64, f64),
    ctx: &JobContext,
) -> Result<DesignResult, JobError> {
    let mut assumptions = motion_assumptions(s);
    assumptions[0] = format!(
        "Per-frame motion from the analytic motion model of the {} link at {} km/h over the scenario's record of {:.3} s (the frame count scales with the rate), seed {}, with the scenario's vibration (by default the paper-calibrated one).",
        s.link.name(), s.speed_kmh, s.duration_s(), s.seed
    );
    assumptions.push("The road term is sampled per frame as a Brownian increment: its per-frame step shrinks as 1/sqrt(fps), the body modes' as 1/fps, so the rate needed grows fast as the bound tightens.".into());
    assumptions.push("The motion quantile falls with the rate only up to sampling noise: the rate reported is checked by its own simulation.".into());
    // Records longer than the frame limit cannot be simulated: search no higher.
    let hi_frames = limits::FRAMES_MAX as f64 / s.duration_s().max(1e-12);
    let hi = if hi_frames < hi {
        assumptions.push(format!(
            "Rates above {hi_frames:.0} fps would need more than {} frames for this record and were not searched.",
            limits::FRAMES_MAX
        ));
        hi_frames.max(lo)
    } else {
        hi
    };
    let mut values = Map::new();
    values.insert("probability".into(), json!(p));
    values.insert("max_motion_px".into(), json!(bound_px));
    values.insert("fps_range_hz".into(), json!([lo, hi]));
    ctx.progress.checkpoint(0.0)?;
    let mut search = Search {
        scenario: s,
        probability: p,
        tried: Vec::new(),
    };
    let at_hi = search.motion_at(hi)?;
    if at_hi > bound_px {
        values.insert("fps".into(), Value::Null);
        values.insert("half_width_px_at_max_fps".into(), json!(at_hi));
        values.insert("rates_tried".into(), search.tried_json());
        return Ok(DesignResult {
            kind: "design",
            question: "frame_rate",
            reachable: false,
            answer: format!("No frame rate up to {hi:.0} fps keeps the per-frame motion within {bound_px} px with probability {p}."),
            reason: Some(format!(
                "At {hi:.0} fps the motion still reaches {at_hi:.4} px with probability {p}; raise the top of fps_range_hz, loosen max_motion_px or lower the probability."
            )),
            values,
            assumptions,
        });
    }
    let at_lo = search.motion_at(lo)?;
    let fps = if at_lo <= bound_px {
        lo
    } else {
        // Bisection on log(rate): the motion per frame falls roughly as a power of the rate.
        let (mut a, mut b) = (lo, hi);
        for step in 0..40 {
            if b / a < 1.0005 {
                break;
            }
            ctx.progress.checkpoint(step as f64 / 40.0)?;
            let m = (a * b).sqrt();
            if search.motion_at(m)? <= bound_px {
                b = m;
            } else {
                a = m;
            }
        }
        // Report a whole rate that its own simulation confirms.
        let mut f = b.ceil().min(hi);
        while f < hi && search.motion_at(f)? > bound_px {
            f = (f * 1.001).ceil().min(hi);
        }
        f
    };
    let w = search.motion_at(fps)?;
    values.insert("fps".into(), json!(fps));
    values.insert("half_width_px".into(), json!(w));
    values.insert("half_width_px_at_min_fps".into(), json!(at_lo));
    values.insert("rates_tried".into(), search.tried_json());
    let answer = if fps == lo && at_lo <= bound_px {
        format!("Already the lowest rate searched, {lo} fps, keeps the per-frame motion within {bound_px} px with probability {p} ({w:.4} px).")
    } else {
        format!("{fps} fps keeps the per-frame motion within {bound_px} px with probability {p} ({w:.4} px).")
    };
    Ok(DesignResult {
        kind: "design",
        question: "frame_rate",
        reachable: true,
        answer,
        reason: None,
        values,
        assumptions,
    })
}
