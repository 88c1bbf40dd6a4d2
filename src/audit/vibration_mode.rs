//! `vibration_mode` {freq_hz, amplitude_px, axis}: a sinusoidal vibration the model lacks, seen
//! as a spectral peak of the residual flow above the calibrated model's spectrum.
//!
//! A mode u_k = A cos(w k + p) (w = 2 pi f / fps) gives flows of amplitude B = 2 A sin(w / 2).
//! A peak as wide as a band is a `body_resonance` instead (see there).
//! The frequency is refined on the whole residual record with a fine DFT grid (0.005 Hz) around
//! the Welch peak, B from the DFT magnitude with the local noise floor removed.

use std::f64::consts::PI;

use super::body_resonance;
use super::flows::{Candidate, Evidence};
use super::model::{Effect, ImageAxis, Measurement};
use super::signatures::{peak, segment_len};

pub const SIGNATURES: [&str; 2] = ["spectral_peak_u", "spectral_peak_v"];
/// Half-width of the fine frequency search around the Welch peak, Hz, and at least 1.5 of the
/// Welch bins the peak was read on: a short record's segments are short, and its peak bin can
/// lie more than 1.5 Hz from the line (7.8 Hz bins at 1000 samples).
const SEARCH_HZ: f64 = 1.5;
const SEARCH_BINS: f64 = 1.5;
/// Half-width around the line left out of the noise floor, Hz, and at least two widths of the
/// record's own DFT main lobe (fps / n), which is wider than 0.5 Hz below 4000 samples.
const LINE_HZ: f64 = 0.5;
const STEP_HZ: f64 = 0.005;

/// How far from its Welch peak a mode is searched for (and may be fitted), Hz.
pub fn search_hz(welch_bin_hz: f64) -> f64 {
    SEARCH_HZ.max(SEARCH_BINS * welch_bin_hz)
}

fn dft_power(x: &[f64], freq_hz: f64, fps: f64) -> f64 {
    let w = 2.0 * PI * freq_hz / fps;
    let (mut re, mut im) = (0.0, 0.0);
    // Rotate a phasor instead of calling sin/cos per sample; renormalised every 1024 steps.
    let (c, s) = (w.cos(), -w.sin());
    let (mut pr, mut pi) = (1.0, 0.0);
    for (k, &v) in x.iter().enumerate() {
        re += v * pr;
        im += v * pi;
        let (nr, ni) = (pr * c - pi * s, pr * s + pi * c);
        pr = nr;
        pi = ni;
        if k % 1024 == 1023 {
            let norm = (pr * pr + pi * pi).sqrt();
            pr /= norm;
            pi /= norm;
        }
    }
    re * re + im * im
}

/// Frequency and image amplitude of the strongest sinusoid near `near_hz` in the residual flow.
pub fn fit(
    residual: &[f64],
    near_hz: f64,
    fps: f64,
    axis: ImageAxis,
    measurement: Measurement,
) -> Effect {
    let n = residual.len() as f64;
    let welch_bin_hz = fps / segment_len(residual.len()) as f64;
    let search_hz = search_hz(welch_bin_hz);
    let line_hz = LINE_HZ.max(2.0 * fps / n);
    let steps = (2.0 * search_hz / STEP_HZ) as usize;
    let grid: Vec<f64> = (0..=steps)
        .map(|i| (near_hz - search_hz + i as f64 * STEP_HZ).clamp(STEP_HZ, fps / 2.0))
        .collect();
    let power: Vec<f64> = grid.iter().map(|&f| dft_power(residual, f, fps)).collect();
    let (best, &p_max) = power
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .expect("grid is not empty");
    // Noise floor: the median power of the search window away from the line.
    let mut off: Vec<f64> = grid
        .iter()
        .zip(&power)
        .filter(|(f, _)| (**f - grid[best]).abs() > line_hz)
        .map(|(_, p)| *p)
        .collect();
    off.sort_by(f64::total_cmp);
    let floor = off.get(off.len() / 2).copied().unwrap_or(0.0);
    let flow_amp = 2.0 * (p_max - floor).max(0.0).sqrt() / n;
    let freq_hz = grid[best];
    Effect::VibrationMode {
        freq_hz,
        amplitude_px: flow_amp
            / (2.0 * (PI * freq_hz / fps).sin())
            / measurement.amplitude_response(freq_hz, fps).max(1e-6),
        axis,
    }
}

pub fn assess(ev: &Evidence, axis: ImageAxis) -> Option<Candidate> {
    let i = axis as usize;
    let data = peak(&ev.data.psd[i], &ev.null_mean_psd[i], ev.band_hi_hz);
    let z = ev.peak_nulls[i].z(&data);
    if !data.freq_hz.is_finite() || !z.is_finite() {
        return None;
    }
    let residual = axis.flows(&ev.data.residual);
    let background = body_resonance::background(ev.null, axis, 0..residual.len(), ev.fps);
    let band = body_resonance::fit(residual, &background, ev.fps, data.freq_hz, ev.measurement);
    if band.is_resonance() {
        let ratio = data.log_ratio.exp();
        return Some(body_resonance::candidate(
            SIGNATURES[i],
            z,
            ratio,
            &band,
            axis,
            ev,
        ));
    }
    let effect = fit(residual, data.freq_hz, ev.fps, axis, ev.measurement);
    let Effect::VibrationMode {
        freq_hz,
        amplitude_px,
        ..
    } = effect
    else {
        unreachable!("fit returns a mode")
    };
    let evidence = format!(
        "the d{} spectrum peaks at {freq_hz:.2} Hz; its Welch bin at {:.2} Hz is {:.1}x {} \
         (z = {z:.1}): a body or mount mode the model lacks, of about {amplitude_px:.2} px \
         amplitude in image position ({:.2} px per frame in flow); add a {freq_hz:.2} Hz mode",
        axis.name(),
        data.freq_hz,
        data.log_ratio.exp(),
        ev.against,
        amplitude_px * 2.0 * (PI * freq_hz / ev.fps).sin(),
    );
    Some(Candidate {
        signature: SIGNATURES[i],
        effect: Some(effect),
        z,
        evidence,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A 20 Hz mode of 0.3 px per frame in flow over white noise of 0.2 px.
    fn mode_in_noise(n: usize, seed: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|k| {
                let noise: f64 = (0..12).map(|_| rng.gen::<f64>()).sum::<f64>() - 6.0;
                0.3 * (2.0 * PI * 20.0 * k as f64 / 1000.0 + 0.4).cos() + 0.2 * noise
            })
            .collect()
    }

    fn fitted(residual: &[f64], near_hz: f64) -> (f64, f64) {
        match fit(
            residual,
            near_hz,
            1000.0,
            ImageAxis::U,
            Measurement::default(),
        ) {
            Effect::VibrationMode {
                freq_hz,
                amplitude_px,
                ..
            } => (freq_hz, amplitude_px),
            other => panic!("not a mode: {other:?}"),
        }
    }

    #[test]
    fn a_short_records_mode_is_found_from_its_coarse_welch_bin() {
        // 0.3 px per frame at 20 Hz is 0.3 / (2 sin(pi 20 / 1000)) = 2.39 px in position.
        let amplitude_px = 0.3 / (2.0 * (PI * 0.02).sin());
        for (n, welch_bin_hz) in [(300, 1000.0 / 64.0), (1000, 1000.0 / 128.0)] {
            assert_eq!(1000.0 / segment_len(n) as f64, welch_bin_hz);
            // The Welch peak can sit a whole bin from the line (23.44 Hz for 20 Hz was seen).
            for near_hz in [20.0 - welch_bin_hz, 20.0 + welch_bin_hz] {
                let (f, a) = fitted(&mode_in_noise(n, 3), near_hz);
                assert!((f - 20.0).abs() < 0.2, "n = {n}, near {near_hz}: {f} Hz");
                assert!(
                    (a / amplitude_px - 1.0).abs() < 0.3,
                    "n = {n}: {a} px for {amplitude_px}"
                );
            }
        }
    }

    #[test]
    fn a_long_records_search_stays_within_one_and_a_half_hertz() {
        // A 5000-frame record reads its peak on 0.98 Hz bins: a line 2 Hz away is not its.
        // Searched from 23 Hz the 20 Hz line (2.39 px) is out of reach: what is fitted there
        // is noise, far below the line's amplitude.
        let (f, a) = fitted(&mode_in_noise(5000, 4), 23.0);
        assert!((f - 23.0).abs() <= SEARCH_HZ + 1e-9, "{f}");
        assert!((f - 20.0).abs() > 1.0, "{f}");
        assert!(a < 0.24, "{a} px at {f} Hz");
        let (f, _) = fitted(&mode_in_noise(5000, 4), 20.6);
        assert!((f - 20.0).abs() < 0.05, "{f}");
    }
}
