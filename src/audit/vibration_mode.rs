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
use super::signatures::{null_moments, peak};

pub const SIGNATURES: [&str; 2] = ["spectral_peak_u", "spectral_peak_v"];
/// Half-width of the fine frequency search around the Welch peak, Hz.
const SEARCH_HZ: f64 = 1.5;
const STEP_HZ: f64 = 0.005;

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
    let steps = (2.0 * SEARCH_HZ / STEP_HZ) as usize;
    let grid: Vec<f64> = (0..=steps)
        .map(|i| (near_hz - SEARCH_HZ + i as f64 * STEP_HZ).max(STEP_HZ))
        .collect();
    let power: Vec<f64> = grid.iter().map(|&f| dft_power(residual, f, fps)).collect();
    let (best, &p_max) = power
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .expect("grid is not empty");
    // Noise floor: the median power of the search window away from the line (+-0.5 Hz).
    let mut off: Vec<f64> = grid
        .iter()
        .zip(&power)
        .filter(|(f, _)| (**f - grid[best]).abs() > 0.5)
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
    let null: Vec<f64> = ev.null_peaks[i].iter().map(|p| p.log_ratio).collect();
    let (m, sd) = null_moments(&null, 1e-3);
    let z = (data.log_ratio - m) / sd;
    if !data.freq_hz.is_finite() {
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
         (z = {z:.1}): a body or mount mode of about {amplitude_px:.2} px amplitude the model \
         lacks; add a {freq_hz:.2} Hz mode",
        axis.name(),
        data.freq_hz,
        data.log_ratio.exp(),
        ev.against,
    );
    Some(Candidate {
        signature: SIGNATURES[i],
        effect: Some(effect),
        z,
        evidence,
    })
}
