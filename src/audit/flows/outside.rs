//! The signatures outside the catalogue: no effect explains them, so they can only go to
//! `unexplained`.

use super::context::Scores;
use super::{Candidate, Evidence};
use crate::audit::model::{variance, ImageAxis};
use crate::audit::signatures::{
    line_excesses, null_moments, peak, variance_spread, variance_windows, window_variances,
};
use crate::audit::significant_digits;
use crate::physics::motion::Flows;
use crate::stats::tail::z_of_maximum;

/// The signature outside the catalogue: a steady mean flow.
pub(super) fn mean_flow_signatures(ev: &Evidence) -> Vec<Candidate> {
    let mut out = Vec::new();
    for axis in [ImageAxis::U, ImageAxis::V] {
        let i = axis as usize;
        let null: Vec<f64> = ev.null.iter().map(|s| s.mean_px[i]).collect();
        let (m, sd) = null_moments(&null, 1e-6);
        let z = ((ev.data.mean_px[i] - m) / sd).abs();
        out.push(Candidate {
            signature: ["mean_flow_u", "mean_flow_v"][i],
            effect: None,
            z,
            evidence: format!(
                "a steady mean d{} of {} px per frame beyond what the model's geometry gives (z = {z:.1}): \
                 a drift the catalogue has no cause for (a curve, a relative speed, a slow posture change)",
                axis.name(),
                significant_digits(ev.data.mean_px[i], 2)
            ),
        });
    }
    out
}

/// A line above the search band, outside the catalogue: the catalogue's modes and bands are
/// searched and fitted in 1-60 Hz, where vehicle and mount vibration lies, so a line above it
/// (an engine order, a fan, a tracker's periodic error) is named, not fitted. The null is one
/// bin's excess over its local level ([`line_excesses`]), pooled over every bin of every null
/// run (each against the mean of the other runs, leave one out); the data's largest excess is
/// z-scored against it and reported as the z of one normal variable with the tail of the largest
/// of that many bins ([`z_of_maximum`]). Absent when the record resolves nothing above the band
/// (a gyro, a low frame rate).
pub(super) fn line_above_band_signatures(ev: &Evidence) -> Vec<Candidate> {
    let Some(above) = ev.measurement.above_band_hz(ev.fps) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for axis in [ImageAxis::U, ImageAxis::V] {
        let i = axis as usize;
        let mean = &ev.null_mean_psd[i];
        let reach_hz = crate::audit::vibration_mode::search_hz(ev.data.psd[i].bin_width_hz());
        // Each series leaves out what its own in-band peak's fit could reach.
        let null: Vec<f64> = ev
            .null
            .iter()
            .zip(&ev.null_peaks[i])
            .zip(&ev.null_others_mean_psd[i])
            .flat_map(|((s, in_band), others)| {
                line_excesses(&s.psd[i], others, above, in_band.freq_hz, reach_hz)
                    .into_iter()
                    .map(|(_, e)| e)
            })
            .collect();
        let in_band = peak(&ev.data.psd[i], mean, ev.band_hi_hz);
        let data = line_excesses(&ev.data.psd[i], mean, above, in_band.freq_hz, reach_hz);
        let Some(&(freq_hz, excess)) = data.iter().max_by(|a, b| a.1.total_cmp(&b.1)) else {
            continue;
        };
        if null.len() < 2 {
            continue;
        }
        let (null_m, sd) = null_moments(&null, 1e-3);
        let z_bin = (excess - null_m) / sd;
        let z = z_of_maximum(z_bin, data.len());
        out.push(Candidate {
            signature: ["line_above_band_u", "line_above_band_v"][i],
            effect: None,
            z,
            evidence: format!(
                "the d{a} spectrum has a line at {freq_hz:.1} Hz, above the {lo:.0} Hz top of the \
                 band the catalogue's modes are fitted in (searched to {hi:.0} Hz): its Welch bin \
                 stands {ratio:.1}x above the data's excess over {against} in the bins either \
                 side ({z_bin:.1} sds of one bin's, z = {z:.1} as the largest of {bins}): an \
                 engine order, a fan, a mount, a tracker's periodic error, or the image of a \
                 slower sampler's rate (flows interpolated from an IMU); not fitted, so neither \
                 model's KL includes it",
                a = axis.name(),
                lo = above.0,
                hi = above.1,
                ratio = excess.exp(),
                against = ev.against,
                bins = data.len(),
            ),
        });
    }
    out
}

/// The stationarity signature, outside the catalogue: the variance of an axis changes over the
/// record more than the model's runs do ([`variance_spread`], one-sided). With effects claimed
/// its z is the smaller of those against the baseline's and the extended model's runs.
pub(super) fn variance_change_signatures(
    measured: &Flows,
    fps: f64,
    base: &Scores,
    ext: &Scores,
    extended: bool,
) -> Vec<Candidate> {
    let n = measured.du.len();
    let windows = variance_windows(n, fps);
    let mut out = Vec::new();
    for axis in [ImageAxis::U, ImageAxis::V] {
        let i = axis as usize;
        let x = axis.flows(measured);
        let spread = variance_spread(x, windows);
        let z_of = |(m, sd): (f64, f64)| ((spread - m) / sd).max(0.0);
        let (m, sd) = null_moments(&base.variance_spreads[i], 1e-9);
        let z_base = z_of((m, sd));
        let z_ext = z_of(null_moments(&ext.variance_spreads[i], 1e-9));
        let z = if extended { z_base.min(z_ext) } else { z_base };
        let v = window_variances(x, windows);
        let (lo, hi) = v.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &w| {
            (lo.min(w), hi.max(w))
        });
        let first = variance(&x[..n / 2]);
        let second = variance(&x[n / 2..]);
        let extended_note = if extended {
            format!(", z = {z_ext:.1} against the extended model's")
        } else {
            String::new()
        };
        out.push(Candidate {
            signature: ["variance_change_u", "variance_change_v"][i],
            effect: None,
            z,
            evidence: format!(
                "the d{a} variance changes over the record: its {windows} windows of {w} s span \
                 a factor of {ratio:.1} (the second half {second_ratio:.2} times the first), the \
                 sd of its log is {spread:.2} against the calibrated model's {m:.2} +- {sd:.2} \
                 (z = {z_base:.1}{extended_note}): the motion is not stationary (a change of \
                 road surface, speed or driving), which no stationary model follows and a \
                 held-out score also measures; audit stretches of steady driving separately",
                a = axis.name(),
                w = significant_digits((n / windows) as f64 / fps, 2),
                ratio = hi / lo.max(1e-300),
                second_ratio = second / first.max(1e-300),
            ),
        });
    }
    out
}
