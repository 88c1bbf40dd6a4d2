//! `camera_roll` {rms_mrad}: rotation about the optical axis (gamma, not in the paper's model).
//!
//! A roll increment dg moves an image point at (a, b) from the principal point by
//! (-b dg, a dg), so du and dv become correlated as -a b var(dg), growing with the
//! transmitter's image position. The cross-moment regression in `signatures` estimates var(dg);
//! the rms roll follows from the OU roll process (`model::roll_rms_mrad`). On the axis (a b = 0)
//! roll leaves no first-order trace and is not identifiable.

use super::flows::{Candidate, Evidence};
use super::model::{roll_rms_mrad, Effect};
use super::signatures::{null_moments, roll_step_var_rad2};

pub const SIGNATURE: &str = "du_dv_coupling";

/// The roll whose OU process (time constant `time_constant_s`, the nominal scenario's) steps
/// with variance `step_var_rad2` per frame.
pub fn fit(step_var_rad2: f64, fps: f64, time_constant_s: f64) -> Effect {
    Effect::CameraRoll {
        rms_mrad: roll_rms_mrad(fps, step_var_rad2, time_constant_s),
    }
}

/// The roll signature with the image at `at` (positions from the principal point per pair,
/// px): the nominal geometry's, or a fitted offset's when one was found (the coupling grows
/// with a b, so an offset the nominal does not know would misstate the roll, or hide it on an
/// on-axis nominal).
pub fn assess(ev: &Evidence, at: (&[f64], &[f64])) -> Option<Candidate> {
    let (u_rel, v_rel) = at;
    let s2 = roll_step_var_rad2(&ev.data.residual, u_rel, v_rel);
    if !s2.is_finite() {
        return None;
    }
    let null: Vec<f64> = ev
        .null
        .iter()
        .map(|s| roll_step_var_rad2(&s.residual, u_rel, v_rel))
        .collect();
    let (m, sd) = null_moments(&null, 1e-15);
    let z = (s2 - m) / sd;
    let effect = fit(
        s2,
        ev.fps,
        ev.nominal.vibration.camera.roll.road_time_constant_s,
    );
    let Effect::CameraRoll { rms_mrad } = effect else {
        unreachable!("fit returns a roll")
    };
    let (a, b) = (u_rel[u_rel.len() - 1], v_rel[v_rel.len() - 1]);
    let evidence = format!(
        "du and dv are coupled as the rotation about the principal point predicts for an image at \
         ({a:.0}, {b:.0}) px from it (z = {z:.1}): the camera rolls by about {rms_mrad:.2} mrad rms"
    );
    Some(Candidate {
        signature: SIGNATURE,
        effect: Some(effect),
        z,
        evidence,
    })
}
