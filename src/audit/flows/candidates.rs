//! Step 3: each catalogued effect's signature read against the calibrated baseline's null, with
//! the re-tests that keep two signatures from standing for each other, and the signatures no
//! catalogued effect explains. The order of the candidates is the order of selection.

use super::context::Context;
use super::outside::{line_above_band_signatures, mean_flow_signatures};
use super::{Candidate, Evidence};
use crate::audit::model::{Effect, ImageAxis, Model};
use crate::audit::signatures::Geometry;
use crate::audit::{
    camera_roll, road_impulses, road_waviness, speed_amplitude, transmitter_offset, vibration_mode,
    z_standard_error, AuditError,
};

/// What the held-out refit needs of the assessment besides the candidates.
pub(super) struct Assessment {
    /// The geometry at a significant fitted offset (None: no offset stood out), where the
    /// roll's coupling is read.
    offset_geometry: Option<Geometry>,
    /// Per axis, the speed effect whose model the impulses were re-tested against (the held-out
    /// refit counts its excess over that model's tails in the first half).
    pub tails_tested_with_speed: [Option<Effect>; 2],
}

impl Assessment {
    /// Where the image is, for the roll's coupling: at a significant fitted offset, else where
    /// the baseline puts it.
    pub fn image_at<'g>(&'g self, baseline_geometry: &'g Geometry) -> &'g Geometry {
        image_at(&self.offset_geometry, baseline_geometry)
    }
}

fn image_at<'g>(offset_geometry: &'g Option<Geometry>, baseline: &'g Geometry) -> &'g Geometry {
    offset_geometry.as_ref().unwrap_or(baseline)
}

/// The candidates, in the order of selection, and what the held-out refit needs besides.
pub(super) fn assess(
    ctx: &Context,
    ev: &Evidence,
    baseline: &Model,
) -> Result<(Vec<Candidate>, Assessment), AuditError> {
    let n = ctx.n();
    let mut candidates: Vec<Candidate> = Vec::new();
    candidates.extend(transmitter_offset::assess(ev));
    // The geometry only needs the offset; vibration is set aside.
    let offset = candidates
        .iter()
        .filter(|c| c.significant(n))
        .find_map(|c| c.effect.clone())
        .filter(|e| matches!(e, Effect::TransmitterOffset { .. }));
    let offset_geometry = offset.and_then(|e| {
        let mut at = baseline.clone();
        at.effects.push(e);
        Geometry::of(ctx.nominal, &at).ok()
    });
    let mut tilts = Vec::new();
    for axis in [ImageAxis::U, ImageAxis::V] {
        let (tilt, peak) = peak_and_tilt(ctx, ev, axis)?;
        tilts.push(tilt);
        candidates.extend(peak);
    }
    let mut speeds = Vec::new();
    for axis in [ImageAxis::U, ImageAxis::V] {
        speeds.extend(speed_amplitude::assess(
            ev,
            axis,
            &ctx.model_with(Vec::new(), 0..n),
        )?);
    }
    let mut tails_tested_with_speed: [Option<Effect>; 2] = [None, None];
    for axis in [ImageAxis::U, ImageAxis::V] {
        let (impulses, tested_with) = impulses(ctx, ev, axis, &speeds);
        tails_tested_with_speed[axis as usize] = tested_with;
        candidates.extend(impulses.map(|c| unless_behind_gyro(ctx, c)));
    }
    let image_at = image_at(&offset_geometry, ev.geometry);
    candidates.extend(
        camera_roll::assess(ev, (&image_at.u_rel_px, &image_at.v_rel_px))
            .map(|c| unless_behind_gyro(ctx, c)),
    );
    candidates.extend(mean_flow_signatures(ev));
    candidates.extend(line_above_band_signatures(ev));
    candidates.extend(tilts);
    candidates.extend(speeds);
    Ok((
        candidates,
        Assessment {
            offset_geometry,
            tails_tested_with_speed,
        },
    ))
}

/// Per axis the spectrum has two signatures that can stand for each other: a peak (a mode or a
/// band) and a tilt (a road waviness). A band at low frequencies tilts the spectrum, and a
/// steeper road's excess there looks like a peak. When both stand out, each is re-tested
/// against simulations of the model with the other; what the other explains is dropped (if
/// each explains the other, the stronger stays). Returns the tilt's candidate and the peak's.
fn peak_and_tilt(
    ctx: &Context,
    ev: &Evidence,
    axis: ImageAxis,
) -> Result<(Candidate, Option<Candidate>), AuditError> {
    let n = ctx.n();
    let tilt = road_waviness::assess(ev, axis, &ctx.model_with(Vec::new(), 0..n))?;
    let peak = match vibration_mode::assess(ev, axis) {
        Some(peak) if tilt.significant(n) && peak.significant(n) => peak,
        peak => return Ok((tilt, peak)),
    };
    let (tilt_effect, peak_effect) = (
        tilt.effect.clone().expect("significant"),
        peak.effect.clone().expect("significant"),
    );
    let tilted_null = ctx.null_with(&tilt_effect, ev.geometry)?;
    let peak_given_tilt = vibration_mode::assess(
        &ev.retest_against("the calibrated model's with the tilt", &tilted_null),
        axis,
    );
    let peaked_null = ctx.null_with(&peak_effect, ev.geometry)?;
    let tilt_given_peak = road_waviness::assess(
        &ev.retest_against("the calibrated model's with the peak", &peaked_null),
        axis,
        &ctx.model_with(vec![peak_effect], 0..n),
    )?;
    Ok(
        match keep_peak_and_tilt(
            (
                peak_given_tilt.as_ref().is_some_and(|c| c.significant(n)),
                tilt_given_peak.significant(n),
            ),
            (
                // No peak at all against the tilted model: the tilt explains all of it.
                peak_given_tilt.as_ref().map_or(f64::NEG_INFINITY, |c| c.z),
                tilt_given_peak.z,
            ),
            (peak.z, tilt.z),
            ctx.m_null,
        ) {
            (true, true) => (tilt_given_peak, peak_given_tilt),
            (true, false) => (tilt_given_peak, Some(peak)),
            _ => (tilt, peak_given_tilt),
        },
    )
}

/// Which of a peak and a tilt of one axis, both standing out against the baseline, to keep, given
/// each one's z against the model with the other (`given`: the peak's, then the tilt's), each
/// read against `null_simulations` runs: what the other explains (not significant against it) is
/// dropped. If each explains the other, the one whose model leaves clearly less of the other's
/// signature stays (by more than two standard errors of the difference): a steeper road explains
/// the low-frequency peak it makes entirely, while a broad band fitted to that peak leaves some
/// of the road's tilt (a blind w = 3.0 road on v: the peak read z = -0.01 against the tilted
/// model, the tilt 3.4 against the banded one). Otherwise the stronger (larger z against the
/// baseline) stays: where each model leaves nothing of the other (a blind band read 0.20 and
/// 0.48), which leaves less is the null's draw.
fn keep_peak_and_tilt(
    (peak_survives, tilt_survives): (bool, bool),
    (peak_given_tilt_z, tilt_given_peak_z): (f64, f64),
    (peak_z, tilt_z): (f64, f64),
    null_simulations: usize,
) -> (bool, bool) {
    if peak_survives || tilt_survives {
        return (peak_survives, tilt_survives);
    }
    // Below the null's mean a signature is gone, however far below.
    let (peak_left, tilt_left) = (peak_given_tilt_z.max(0.0), tilt_given_peak_z.max(0.0));
    let se = |z: f64| z_standard_error(z, null_simulations);
    let clear = 2.0 * se(peak_left).hypot(se(tilt_left));
    let keep_peak = if tilt_left - peak_left > clear {
        false
    } else if peak_left - tilt_left > clear {
        true
    } else {
        peak_z >= tilt_z
    };
    (keep_peak, !keep_peak)
}

/// Where the speed varies, a road that grows faster with it puts the record's largest flows at
/// its fastest end, and a tail count against a model that grows as sqrt(speed) reads them as
/// kicks: impulses on an axis with a speed signature are re-tested against the model with its
/// fitted exponent, which is returned beside the candidate when it was.
fn impulses(
    ctx: &Context,
    ev: &Evidence,
    axis: ImageAxis,
    speeds: &[Candidate],
) -> (Option<Candidate>, Option<Effect>) {
    let n = ctx.n();
    let impulses = road_impulses::assess(ev, axis);
    let speed_effect = speeds.iter().filter(|c| c.significant(n)).find_map(|c| {
        c.effect
            .clone()
            .filter(|e| matches!(e, Effect::SpeedAmplitude { axis: a, .. } if *a == axis))
    });
    let retest = match speed_effect {
        Some(e) if impulses.as_ref().is_some_and(|c| c.significant(n)) => {
            ctx.null_with(&e, ev.geometry).ok().map(|null| (e, null))
        }
        _ => None,
    };
    match retest {
        Some((speed_effect, sped_null)) => (
            road_impulses::assess(
                &ev.retest_against("the calibrated model's with the speed exponent", &sped_null),
                axis,
            ),
            Some(speed_effect),
        ),
        None => (impulses, None),
    }
}

/// Behind a gyro the roll and impulse fits read what the gyro reported, not the motion (the
/// roll's coupling is high-passed, a kick is spread over a sample interval and low-passed), and
/// the chain cannot be divided out of them: their signatures are reported, not claimed.
fn unless_behind_gyro(ctx: &Context, mut c: Candidate) -> Candidate {
    if ctx.measurement.gyro.is_some() {
        if let Some(e) = c.effect.take() {
            c.evidence = format!(
                "{}; but behind a gyro the {} fit states what the gyro reported, not the \
                 motion, so it is not claimed",
                c.evidence,
                e.name()
            );
        }
    }
    c
}

#[cfg(test)]
mod tests {
    use super::keep_peak_and_tilt;

    #[test]
    fn a_peak_and_a_tilt_keep_what_the_other_does_not_explain() {
        let keep = |survives, given, z| keep_peak_and_tilt(survives, given, z, 24);
        let given = (1.0, 2.0);
        assert_eq!(keep((true, true), given, (9.0, 20.0)), (true, true));
        assert_eq!(keep((true, false), given, (9.0, 20.0)), (true, false));
        assert_eq!(keep((false, true), given, (20.0, 9.0)), (false, true));
        // Each explains the other: the one whose model leaves clearly less of the other stays,
        // however strong each is against the baseline.
        let neither = (false, false);
        assert_eq!(keep(neither, (-0.01, 3.4), (8.2, 7.9)), (false, true));
        assert_eq!(keep(neither, (3.4, -0.01), (7.9, 8.2)), (true, false));
        assert_eq!(
            keep(neither, (f64::NEG_INFINITY, 1.0), (20.0, 9.0)),
            (false, true)
        );
        // Within the null's noise of each other (standard errors about 0.2 each at 24 runs):
        // the stronger stays.
        assert_eq!(keep(neither, (0.20, 0.48), (9.0, 6.3)), (true, false));
        assert_eq!(keep(neither, (0.48, 0.20), (6.3, 9.0)), (false, true));
        assert_eq!(keep(neither, (1.0, 1.0), (9.0, 20.0)), (false, true));
        // Both below the null's mean: both gone alike, however far below.
        assert_eq!(keep(neither, (-3.0, -0.5), (9.0, 6.3)), (true, false));
    }
}
