//! Step 5, held out: the selected effects refitted on the first half of the record, with its
//! own calibrated baseline and nulls simulated from models calibrated there, and both models
//! scored on the second half.

use super::context::{Context, Scores};
use crate::audit::model::{Effect, ImageAxis, Model};
use crate::audit::signatures::{null_moments, roll_step_var_rad2, stats, Geometry, Stats};
use crate::audit::{
    body_resonance, camera_roll, road_impulses, road_waviness, speed_amplitude, transmitter_offset,
    vibration_mode, AuditError,
};

pub(super) struct HeldOut {
    pub baseline: Scores,
    /// None without effects (the extended model is the baseline).
    pub extended: Option<Scores>,
    /// The effects as refitted on the first half.
    pub effects: Vec<Effect>,
    /// "first_half"; "whole_record" when the first half's model could not run and the whole
    /// record's fit was scored instead.
    pub fit: &'static str,
    /// Effects whose first-half refit could not run, held out with the whole record's fit.
    pub whole_record_effects: Vec<&'static str>,
}

/// Everything a refit on the first half reads.
struct FirstHalf<'c, 'a> {
    ctx: &'c Context<'a>,
    half: usize,
    geometry: Geometry,
    /// The first half's signatures against its own baseline.
    data: Stats,
    /// The first half's baseline null, for the refits by simulation (empty when none needs it).
    base_null: Vec<Stats>,
    /// The whole record's claimed effects.
    effects: &'c [Effect],
    /// The whole record's baseline null.
    whole_record_null: &'c [Stats],
    /// Per axis, the speed effect the whole record's impulses were tested against.
    tails_tested_with_speed: &'c [Option<Effect>; 2],
    /// Where the whole record's roll was read.
    image_at: &'c Geometry,
    /// The whole record drifts steadily: its offset is read with an intercept
    /// (`transmitter_offset::estimate_m`).
    steady_drift: bool,
}

pub(super) fn held_out(
    ctx: &Context,
    effects: &[Effect],
    extended: &Model,
    null: &[Stats],
    tails_tested_with_speed: &[Option<Effect>; 2],
    image_at: &Geometry,
    steady_drift: bool,
) -> Result<HeldOut, AuditError> {
    let n = ctx.n();
    let half = n / 2;
    let held_base = ctx.calibrate(&[], 0..half)?;
    let geometry = Geometry::of(ctx.nominal, &held_base)?;
    let data = stats(ctx.measured, 0..half, &geometry, ctx.nominal.fps);
    let mut first = FirstHalf {
        ctx,
        half,
        geometry,
        data,
        base_null: Vec::new(),
        effects,
        whole_record_null: null,
        tails_tested_with_speed,
        image_at,
        steady_drift,
    };
    // Refits by simulation need the first part's own baseline null.
    let simulated_refit = |e: &Effect| {
        matches!(
            e,
            Effect::BodyResonance { .. }
                | Effect::RoadWaviness { .. }
                | Effect::SpeedAmplitude { .. }
        )
    };
    if effects.iter().any(simulated_refit) {
        first.base_null = first.first_half_null(&[])?;
    }
    let mut held_effects: Vec<Effect> = Vec::new();
    let mut whole_record_effects: Vec<&'static str> = Vec::new();
    for e in effects {
        // A refit the first part cannot support (a model out of its domain, a speed too steady
        // over it) keeps the fit of the whole record, and `details` names it.
        let refitted = first.refit(e, &held_effects);
        held_effects.push(refitted.unwrap_or_else(|_| {
            whole_record_effects.push(e.name());
            e.clone()
        }));
    }
    // A refit the first part cannot run (its calibration or its KL runs leave the model's
    // domain) is scored as the whole record's fit, whose runs (the same seeds) stayed inside
    // it; `details.held_out_fit` says so.
    let mut fit = "first_half";
    let held_ext = match ctx.calibrate(&held_effects, 0..half) {
        Ok(model) => model,
        Err(e) if ctx.progress.is_cancelled() => return Err(e),
        Err(_) => {
            fit = "whole_record";
            extended.clone()
        }
    };
    let baseline = ctx.kl(&held_base, |i| ctx.null_seed(i), half..n, false)?;
    let extended = if effects.is_empty() {
        None
    } else {
        Some(
            match ctx.kl(&held_ext, |i| ctx.ext_seed(i), half..n, false) {
                Ok(scores) => scores,
                Err(e) if ctx.progress.is_cancelled() => return Err(e),
                Err(_) => {
                    fit = "whole_record";
                    ctx.kl(extended, |i| ctx.ext_seed(i), half..n, false)?
                }
            },
        )
    };
    Ok(HeldOut {
        baseline,
        extended,
        effects: held_effects,
        fit,
        whole_record_effects,
    })
}

impl FirstHalf<'_, '_> {
    /// A null over the first half of the model calibrated there with `with`.
    fn first_half_null(&self, with: &[Effect]) -> Result<Vec<Stats>, AuditError> {
        let ctx = self.ctx;
        let s = ctx.calibrate(with, 0..self.half)?.scenario(ctx.nominal);
        ctx.null_stats(
            &s,
            ctx.m_null,
            |i| ctx.null_seed(i),
            0..self.half,
            &self.geometry,
        )
    }

    fn tilted(&self, axis: ImageAxis) -> bool {
        self.effects
            .iter()
            .any(|e| matches!(e, Effect::RoadWaviness { axis: a, .. } if *a == axis))
    }

    fn waviness(
        &self,
        with: Vec<Effect>,
        null: &[Stats],
        axis: ImageAxis,
    ) -> Result<Effect, AuditError> {
        let ctx = self.ctx;
        road_waviness::refit(
            &ctx.model_with(with, 0..self.half),
            &self.geometry,
            0..self.half,
            &self.data,
            null,
            axis,
            ctx.nominal,
            ctx.measurement,
        )
    }

    /// The whole record's effect `e` refitted on the first half; `refitted` holds the effects
    /// before it, already refitted.
    fn refit(&self, e: &Effect, refitted: &[Effect]) -> Result<Effect, AuditError> {
        let (ctx, half, n) = (self.ctx, self.half, self.ctx.n());
        let fps = ctx.nominal.fps;
        let first = &self.data;
        Ok(match *e {
            Effect::TransmitterOffset { .. } => transmitter_offset::fit(
                ctx.nominal.led_offset_m,
                transmitter_offset::estimate_m(first, self.steady_drift),
            ),
            Effect::VibrationMode { freq_hz, axis, .. } => vibration_mode::fit(
                axis.flows(&first.residual),
                freq_hz,
                fps,
                axis,
                ctx.measurement,
            ),
            Effect::CameraRoll { .. } => camera_roll::fit(
                // Read where the whole record's roll was: at a fitted offset, if any.
                roll_step_var_rad2(
                    &first.residual,
                    &self.image_at.u_rel_px[0..half],
                    &self.image_at.v_rel_px[0..half],
                ),
                fps,
                ctx.nominal.vibration.camera.roll.road_time_constant_s,
            ),
            Effect::RoadImpulses { axis, .. } => {
                // The baseline's tails are spread evenly over the record; a speed ramp's gather
                // at its fast end, so their first-half count is simulated.
                let mean_tails = |null: &[Stats]| {
                    let counts: Vec<f64> =
                        null.iter().map(|s| s.tail_count[axis as usize]).collect();
                    null_moments(&counts, 0.0).0
                };
                let expected = match &self.tails_tested_with_speed[axis as usize] {
                    Some(speed) => mean_tails(&self.first_half_null(std::slice::from_ref(speed))?),
                    None => mean_tails(self.whole_record_null) * half as f64 / n as f64,
                };
                road_impulses::fit(first, axis, expected, half as f64 / fps)
            }
            Effect::BodyResonance { freq_hz, axis, .. } => {
                // On an axis with a tilt too, against the model with the tilt refitted on the
                // first part alone (as in-sample the band was fitted against the tilt).
                let tilted_null;
                let null = if self.tilted(axis) {
                    let w = self.waviness(Vec::new(), &self.base_null, axis)?;
                    tilted_null = self.first_half_null(&[w])?;
                    &tilted_null
                } else {
                    &self.base_null
                };
                let residual = axis.flows(&first.residual);
                let background = body_resonance::background(null, axis, 0..half, fps);
                body_resonance::fit(residual, &background, fps, freq_hz, ctx.measurement)
                    .effect(axis)
            }
            Effect::RoadWaviness { axis, .. } => {
                // As in-sample, given the axis's peak when one is claimed with the tilt.
                let with: Vec<Effect> = refitted
                    .iter()
                    .filter(|h| {
                        matches!(h, Effect::VibrationMode { axis: a, .. }
                            | Effect::BodyResonance { axis: a, .. } if *a == axis)
                    })
                    .cloned()
                    .collect();
                let peaked_null;
                let null = if with.is_empty() {
                    &self.base_null
                } else {
                    peaked_null = self.first_half_null(&with)?;
                    &peaked_null
                };
                self.waviness(with, null, axis)?
            }
            Effect::SpeedAmplitude { axis, .. } => speed_amplitude::refit(
                &ctx.model_with(Vec::new(), 0..half),
                &self.geometry,
                0..half,
                first,
                &self.base_null,
                axis,
                ctx.nominal,
                ctx.measurement,
            )?,
        })
    }
}
