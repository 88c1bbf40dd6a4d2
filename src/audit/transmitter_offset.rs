//! `transmitter_offset` {x_m, y_m}: the transmitter sits off the optical axis.
//!
//! u = cx + f x / z, so as the distance closes the image drifts outward: du per frame
//! = f x (1/z_(k+1) - 1/z_k) ~ f x v / (fps z^2), rising as 1/z^2. The drift is linear in the
//! offset, so a least-squares regression of the residual flow on that regressor estimates it
//! (see `signatures`). On a link whose distance does not change (v2v) the offset gives no drift
//! and is not identifiable from flows.
//!
//! The null (simulations of the calibrated baseline) knows only the model's slow wander. A real
//! posture wanders far more at low frequencies (a red spectrum, steering), and any slow wander
//! projects onto the smooth 1/z^2 regressor; so the slope is also judged against the record's
//! own noise ([`spectral_slope_sd_m`]), and claimed as an offset only if it stands out from both.

use rustfft::num_complex::Complex;

use super::flows::{Candidate, Evidence};
use super::model::Effect;
use super::signatures::{centred, null_moments, straight_line_regressor, Stats};
use super::{z_threshold, Z_CLAIM};

pub const SIGNATURE: &str = "mean_flow_trend";
/// The chunk means of the flow must follow the 1/z^2 regressor this closely (Pearson r on the
/// axis with the stronger trend) for the trend to be blamed on an offset; a slow posture wander
/// also makes a trend, but not of that shape.
pub const SHAPE_R_MIN: f64 = 0.5;

/// Sd of the slope <r, g> / <g, g> over series with the power spectrum of `residual` and random
/// phases (the DC and Nyquist terms of random sign). With R, G the DFTs, <s, g> = sum_k S_k
/// conj(G_k) / n; a conjugate pair contributes 2 |R_k G_k| cos(phase), of variance 2 |R_k G_k|^2,
/// a real bin |R_k G_k|^2, so var = sum over all bins |R_k G_k|^2 / (n <g, g>)^2: exact, no
/// draws. A red residual (a real posture's slow wander, a steady yaw rate) makes it large; a
/// residual the model explains gives about the null's sd.
pub fn spectral_slope_sd_m(residual: &[f64], g: &[f64]) -> f64 {
    let n = residual.len();
    let dft = |x: &[f64]| {
        let mut buf: Vec<Complex<f64>> = x.iter().map(|&v| Complex::new(v, 0.0)).collect();
        crate::stats::spectrum::fft_forward(n).process(&mut buf);
        buf
    };
    let (r, gk) = (dft(residual), dft(g));
    let var_sum: f64 = r
        .iter()
        .zip(&gk)
        .map(|(a, b)| a.norm_sqr() * b.norm_sqr())
        .sum();
    let gg: f64 = g.iter().map(|v| v * v).sum();
    var_sum.sqrt() / (n as f64 * gg)
}

/// The offset estimate of a record: the model's offset plus the regression's.
pub fn fit(nominal_offset_m: [f64; 2], estimate_m: [f64; 2]) -> Effect {
    Effect::TransmitterOffset {
        x_m: nominal_offset_m[0] + estimate_m[0],
        y_m: nominal_offset_m[1] + estimate_m[1],
    }
}

/// The steady drift's z per axis: the intercept of the regression on [1, 1/z^2]
/// ([`Stats::mean_px`]) against the larger of the null's sd and the record's own noise (its
/// regressor, 1 with its projection on 1/z^2 removed, against the residual of both terms).
pub fn steady_drift_z(ev: &Evidence) -> [f64; 2] {
    let n = ev.measured.du.len();
    let g = &ev.geometry.drift_per_m[..n];
    let gg: f64 = g.iter().map(|v| v * v).sum();
    let along = g.iter().sum::<f64>() / gg;
    let ones: Vec<f64> = g.iter().map(|gk| 1.0 - along * gk).collect();
    let line = straight_line_regressor(g);
    let mut z = [0.0; 2];
    for (i, zi) in z.iter_mut().enumerate() {
        let null: Vec<f64> = ev.null.iter().map(|s| s.mean_px[i]).collect();
        let (m, sd) = null_moments(&null, 1e-9);
        let sd_self = spectral_slope_sd_m(&trend_free_residual(ev, i, &line), &ones);
        *zi = (ev.data.mean_px[i] - m) / sd.max(sd_self);
    }
    z
}

/// The record's residual on axis `i` with every trend term taken off (steady drift, 1/z^2,
/// straight line; `line` = [`straight_line_regressor`]): the noise a trend's z is judged
/// against. `Stats::residual` keeps the trends the offset fit leaves, and a trend counted as
/// the record's own noise would hide itself.
fn trend_free_residual(ev: &Evidence, i: usize, line: &[f64]) -> Vec<f64> {
    let d = &ev.data;
    let n = line.len();
    // The line is orthogonal to 1 and 1/z^2, so the other two keep their two-term fit.
    let line_per_frame = if d.line_px[i].is_finite() {
        d.line_px[i] / n as f64
    } else {
        0.0
    };
    [&d.residual.du, &d.residual.dv][i]
        .iter()
        .zip(&ev.geometry.drift_per_m[..n])
        .zip(line)
        .map(|((r, gk), lk)| {
            r + (d.offset_m[i] - d.steady_offset_m[i]) * gk - d.mean_px[i] - line_per_frame * lk
        })
        .collect()
}

/// Whether the record drifts steadily beside any offset ([`steady_drift_z`] past [`Z_CLAIM`] on
/// an axis): its offset is then read with the intercept ([`Stats::steady_offset_m`]).
pub fn beside_steady_drift(ev: &Evidence) -> bool {
    ev.geometry.closes && steady_drift_z(ev).iter().any(|z| z.abs() >= Z_CLAIM)
}

/// The offset estimate (m, added to the model's) of `stats`, read with the intercept when the
/// record drifts steadily.
pub fn estimate_m(stats: &Stats, steady: bool) -> [f64; 2] {
    if steady {
        stats.steady_offset_m
    } else {
        stats.offset_m
    }
}

pub fn assess(ev: &Evidence) -> Option<Candidate> {
    if !ev.geometry.closes {
        return None;
    }
    // Without a steady drift the slope is read without an intercept, the steadier estimate (1
    // and 1/z^2 are alike over a record: with one, offsets of the blind tests fitted within 25 %
    // in 60 % instead of 100 %); with one, the intercept takes the drift.
    let steady = ev.steady_drift();
    let slope = |s: &Stats, i: usize| estimate_m(s, steady)[i];
    // z against the model's null, and against the record's own noise (the slope's sd if the
    // residual kept its spectrum but had random phases): the null knows only the model's slow
    // wander, so a trend counts as an offset only if it also stands out from the record's.
    let (mut z2, mut z2_self) = (0.0, 0.0);
    let mut z_axis = [0.0; 2];
    let mut sd_ratio = [1.0; 2];
    let g = &ev.geometry.drift_per_m[..ev.measured.du.len()];
    let regressor = if steady { centred(g) } else { g.to_vec() };
    for (i, z) in z_axis.iter_mut().enumerate() {
        let null: Vec<f64> = ev.null.iter().map(|s| slope(s, i)).collect();
        let (m, sd) = null_moments(&null, 1e-6);
        *z = (slope(ev.data, i) - m) / sd;
        z2 += z.powi(2);
        let residual = [&ev.data.residual.du, &ev.data.residual.dv][i];
        let sd_self = spectral_slope_sd_m(residual, &regressor);
        sd_ratio[i] = sd_self / sd;
        z2_self += ((slope(ev.data, i) - m) / sd.max(sd_self)).powi(2);
    }
    let (z_null, z) = (z2.sqrt(), z2_self.sqrt());
    let stronger = if z_axis[0].abs() >= z_axis[1].abs() {
        0
    } else {
        1
    };
    let r = ev.data.drift_r[stronger];
    let effect = fit(ev.nominal.led_offset_m, estimate_m(ev.data, steady));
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
    let beside = if steady {
        format!(
            " (read beside a steady drift of du {} and dv {} px per frame, which an offset \
             cannot make)",
            super::significant_digits(ev.data.mean_px[0], 2),
            super::significant_digits(ev.data.mean_px[1], 2)
        )
    } else {
        String::new()
    };
    let evidence = format!(
        "mean du {:.3} px, dv {:.3} px per frame over the last tenth of the record, rising as 1/z^2 \
         (r = {:.2} for du, {:.2} for dv; z = {z:.1} against the larger of the null's and the record's own noise){beside}: the transmitter sits about {} and {} the optical axis \
         (nominal {x0:.2} m, {y0:.2} m); set led_offset_m to [{x_m:.2}, {y_m:.2}]",
        mean(&ev.measured.du[last_tenth.clone()]),
        mean(&ev.measured.dv[last_tenth]),
        ev.data.drift_r[0],
        ev.data.drift_r[1],
        side(x_m, "right of", "left of"),
        side(y_m, "below", "above"),
    );
    // A NaN r (chunk means without any trend) does not follow 1/z^2 either.
    if r.is_nan() || r.abs() < SHAPE_R_MIN {
        return Some(Candidate {
            signature: SIGNATURE,
            effect: None,
            z: z_null,
            evidence: format!(
                "the mean d{} departs from the model's but does not follow the 1/z^2 of an offset \
                 transmitter (r = {r:.2} < {SHAPE_R_MIN}): a steady or slow drift (a posture wander, \
                 a curve), not a cause in the catalogue",
                ["u", "v"][stronger]
            ),
        });
    }
    // A straight-line trend beside the 1/z^2 fit (a posture drifting steadily, a slow curve):
    // an offset cannot make it, and a line partly projects onto 1/z^2, so the slope would size
    // an offset that is not there.
    let line = straight_line_regressor(g);
    let z_line = |i: usize| {
        let null: Vec<f64> = ev.null.iter().map(|s| s.line_px[i]).collect();
        let (m, sd) = null_moments(&null, 1e-9);
        let sd_self = spectral_slope_sd_m(&trend_free_residual(ev, i, &line), &line) * n as f64;
        (ev.data.line_px[i] - m) / sd.max(sd_self)
    };
    let (z_line_u, z_line_v) = (z_line(0), z_line(1));
    let (line_axis, z_line_max) = if z_line_u.abs() >= z_line_v.abs() {
        (0, z_line_u)
    } else {
        (1, z_line_v)
    };
    if z_line_max.abs() >= Z_CLAIM {
        return Some(Candidate {
            signature: SIGNATURE,
            effect: None,
            z: z_line_max.abs(),
            evidence: format!(
                "the mean d{a} changes over the record along a straight line in time ({} px per \
                 frame from start to end beside the 1/z^2 fit, z = {z_line_max:.1} against the larger of \
                 the null's and the record's own noise), which an offset transmitter's 1/z^2 drift \
                 cannot make: a posture drifting steadily or a slow curve, not a cause in the catalogue",
                super::significant_digits(ev.data.line_px[line_axis], 2),
                a = ["u", "v"][line_axis]
            ),
        });
    }
    if z < z_threshold(effect.fitted_parameters(), n) && z_null >= Z_CLAIM {
        return Some(Candidate {
            signature: SIGNATURE,
            effect: None,
            z: z_null,
            evidence: format!(
                "the mean flow trends with the 1/z^2 regressor beyond the model's null (z = {z_null:.1}) \
                 but not beyond the record's own noise (z = {z:.1} with the slope's sd from the residual's \
                 spectrum, {:.0}x and {:.0}x the null's in du and dv): a posture wander or a curve the model \
                 lacks, not evidence of an offset",
                sd_ratio[0], sd_ratio[1]
            ),
        });
    }
    Some(Candidate {
        signature: SIGNATURE,
        effect: Some(effect),
        z,
        evidence,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn the_spectral_sd_is_the_sd_over_random_phases() {
        let n = 64;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let r: Vec<f64> = (0..n)
            .map(|k| (k as f64 * 0.3).sin() + rng.gen_range(-1.0..1.0))
            .collect();
        let g: Vec<f64> = (0..n).map(|k| 1.0 / (70.0 - k as f64).powi(2)).collect();
        let gg: f64 = g.iter().map(|v| v * v).sum();
        let mut spec: Vec<Complex<f64>> = r.iter().map(|&v| Complex::new(v, 0.0)).collect();
        crate::stats::spectrum::fft_forward(n).process(&mut spec);
        let inverse = crate::stats::spectrum::fft_inverse(n);
        let slopes: Vec<f64> = (0..4000)
            .map(|_| {
                let mut s = spec.clone();
                for k in 0..=n / 2 {
                    let phase = if k == 0 || 2 * k == n {
                        if rng.gen() {
                            0.0
                        } else {
                            std::f64::consts::PI
                        }
                    } else {
                        rng.gen_range(0.0..std::f64::consts::TAU)
                    };
                    s[k] = Complex::from_polar(spec[k].norm(), phase);
                    if k > 0 && 2 * k != n {
                        s[n - k] = s[k].conj();
                    }
                }
                inverse.process(&mut s);
                s.iter()
                    .zip(&g)
                    .map(|(a, b)| a.re / n as f64 * b)
                    .sum::<f64>()
                    / gg
            })
            .collect();
        let (_, sd) = null_moments(&slopes, 0.0);
        let want = spectral_slope_sd_m(&r, &g);
        assert!((sd / want - 1.0).abs() < 0.05, "{sd} vs {want}");
    }
}
