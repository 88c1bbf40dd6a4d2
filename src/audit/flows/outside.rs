//! The signatures outside the catalogue: no effect explains them, so they can only go to
//! `unexplained`.

use super::context::Scores;
use super::{Candidate, Evidence};
use crate::audit::model::{variance, ImageAxis};
use crate::audit::signatures::{null_moments, variance_spread, variance_windows, window_variances};
use crate::audit::significant_digits;
use crate::physics::motion::Flows;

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
