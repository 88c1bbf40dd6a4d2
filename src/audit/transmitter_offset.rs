//! `transmitter_offset` {x_m, y_m}: the transmitter sits off the optical axis.
//!
//! u = cx + f x / z, so as the distance closes the image drifts outward: du per frame
//! = f x (1/z_(k+1) - 1/z_k) ~ f x v / (fps z^2), rising as 1/z^2. The drift is linear in the
//! offset, so a least-squares regression of the residual flow on that regressor estimates it
//! (see `signatures`). On a link whose distance does not change (v2v) the offset gives no drift
//! and is not identifiable from flows.

use super::flows::{Candidate, Evidence};
use super::model::Effect;
use super::signatures::null_moments;

pub const SIGNATURE: &str = "mean_flow_trend";
/// The chunk means of the flow must follow the 1/z^2 regressor this closely (Pearson r on the
/// axis with the stronger trend) for the trend to be blamed on an offset; a slow posture wander
/// also makes a trend, but not of that shape.
pub const SHAPE_R_MIN: f64 = 0.5;

/// The offset estimate of a record: the model's offset plus the regression's.
pub fn fit(nominal_offset_m: [f64; 2], estimate_m: [f64; 2]) -> Effect {
    Effect::TransmitterOffset {
        x_m: nominal_offset_m[0] + estimate_m[0],
        y_m: nominal_offset_m[1] + estimate_m[1],
    }
}

pub fn assess(ev: &Evidence) -> Option<Candidate> {
    if !ev.geometry.closes {
        return None;
    }
    let mut z2 = 0.0;
    let mut z_axis = [0.0; 2];
    for (i, z) in z_axis.iter_mut().enumerate() {
        let null: Vec<f64> = ev.null.iter().map(|s| s.offset_m[i]).collect();
        let (m, sd) = null_moments(&null, 1e-6);
        *z = (ev.data.offset_m[i] - m) / sd;
        z2 += z.powi(2);
    }
    let stronger = if z_axis[0].abs() >= z_axis[1].abs() {
        0
    } else {
        1
    };
    let r = ev.data.drift_r[stronger];
    let effect = fit(ev.nominal.led_offset_m, ev.data.offset_m);
    let Effect::TransmitterOffset { x_m, y_m } = effect else {
        unreachable!("fit returns an offset")
    };
    let n = ev.measured.du.len();
    let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
    let last_tenth = n - n / 10..n;
    let [x0, y0] = ev.nominal.led_offset_m;
    let side = |v: f64, pos: &str, neg: &str| {
        format!("{:.2} m {}", v.abs(), if v >= 0.0 { pos } else { neg })
    };
    let evidence = format!(
        "mean du {:.3} px, dv {:.3} px per frame over the last tenth of the record, rising as 1/z^2 \
         (r = {:.2} for du, {:.2} for dv): the transmitter sits about {} and {} the optical axis \
         (nominal {x0:.2} m, {y0:.2} m); set led_offset_m to [{x_m:.2}, {y_m:.2}]",
        mean(&ev.measured.du[last_tenth.clone()]),
        mean(&ev.measured.dv[last_tenth]),
        ev.data.drift_r[0],
        ev.data.drift_r[1],
        side(x_m, "right of", "left of"),
        side(y_m, "below", "above"),
    );
    if r.abs() < SHAPE_R_MIN {
        return Some(Candidate {
            signature: SIGNATURE,
            effect: None,
            z: z2.sqrt(),
            evidence: format!(
                "the mean d{} changes over the record but not as the 1/z^2 of an offset transmitter \
                 (r = {r:.2} < {SHAPE_R_MIN}): a slow posture wander or a curve, not a cause in the catalogue",
                ["u", "v"][stronger]
            ),
        });
    }
    Some(Candidate {
        signature: SIGNATURE,
        effect: Some(effect),
        z: z2.sqrt(),
        evidence,
    })
}
