//! The series a finding's signature was read from, for its figure in the report.

use serde_json::json;

use super::Evidence;
use crate::audit::model::{Effect, ImageAxis};
use crate::audit::transmitter_offset;

/// Chunks the mean-flow-against-1/z^2 figure averages over.
const TREND_CHUNKS: usize = 40;

/// The series a finding's signature was read from, for its figure: the residual spectrum
/// against the calibrated model's for a mode, the mean flow against the 1/z^2 regressor with
/// the fitted line for an offset. None for effects without a one-curve signature.
pub(super) fn signature_series(effect: &Effect, ev: &Evidence) -> Option<serde_json::Value> {
    match *effect {
        Effect::VibrationMode { freq_hz, axis, .. }
        | Effect::BodyResonance { freq_hz, axis, .. } => {
            let what = if matches!(effect, Effect::VibrationMode { .. }) {
                "mode"
            } else {
                "body resonance"
            };
            let title = format!("a {freq_hz:.2} Hz {what} the model lacks");
            Some(spectrum_figure(ev, axis, &title, Some(freq_hz)))
        }
        Effect::TransmitterOffset { .. } => {
            let g = &ev.geometry.drift_per_m;
            let n = g.len().min(ev.measured.du.len());
            let chunks = TREND_CHUNKS.min(n);
            let size = n / chunks;
            let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
            // The axis whose offset estimate stands out more.
            let i = if ev.data.offset_m[0].abs() >= ev.data.offset_m[1].abs() {
                0
            } else {
                1
            };
            let axis = [ImageAxis::U, ImageAxis::V][i];
            let flows = axis.flows(ev.measured);
            let drift = axis.flows(&ev.geometry.drift);
            let steady = ev.steady_drift();
            let slope = transmitter_offset::estimate_m(ev.data, steady)[i];
            let intercept = if steady { ev.data.mean_px[i] } else { 0.0 };
            let (mut x, mut y, mut model) = (Vec::new(), Vec::new(), Vec::new());
            for c in 0..chunks {
                let r = c * size..(c + 1) * size;
                let gx = mean(&g[r.clone()]);
                let resid: Vec<f64> = flows[r.clone()]
                    .iter()
                    .zip(&drift[r])
                    .map(|(f, d)| f - d)
                    .collect();
                x.push(gx);
                y.push(mean(&resid));
                model.push(intercept + slope * gx);
            }
            Some(json!({
                "title": format!("Mean d{} against the 1/z² regressor: a transmitter offset", axis.name()),
                "x_label": "f (1/z_(k+1) - 1/z_k) (px per m of offset, ∝ 1/z²)",
                "y_label": format!("mean d{} minus the model's drift (px/frame)", axis.name()),
                "x": x,
                "y": y,
                "model": model,
                "model_label": format!(
                    "fitted line: extra offset {slope:.2} m, steady drift {} px/frame",
                    crate::audit::significant_digits(intercept, 2)
                ),
                "log_y": false,
            }))
        }
        Effect::RoadWaviness { waviness, axis } => {
            let title = format!("the road's falls as f^-{waviness:.2}");
            Some(spectrum_figure(ev, axis, &title, None))
        }
        Effect::CameraRoll { .. } | Effect::RoadImpulses { .. } | Effect::SpeedAmplitude { .. } => {
            None
        }
    }
}

/// The residual spectrum of one axis over the search band against the calibrated baseline's,
/// log scale, optionally marking the frequency that decided.
fn spectrum_figure(
    ev: &Evidence,
    axis: ImageAxis,
    title: &str,
    mark_x: Option<f64>,
) -> serde_json::Value {
    let i = axis as usize;
    let psd = &ev.data.psd[i];
    // Every bin above DC up to the band's top: a band below the search's first Welch bin (a
    // body mode near 1.5 Hz against bins 0.98 Hz apart) shows between the bins either side.
    let k: Vec<usize> = (1..psd.freq_hz.len())
        .filter(|&j| psd.freq_hz[j] <= ev.band_hi_hz)
        .collect();
    let mut figure = json!({
        "title": format!("Residual d{} spectrum: {title}", axis.name()),
        "x_label": "frequency (Hz)",
        "y_label": format!("PSD of residual d{} (px²/Hz)", axis.name()),
        "x": k.iter().map(|&j| psd.freq_hz[j]).collect::<Vec<_>>(),
        "y": k.iter().map(|&j| psd.psd[j]).collect::<Vec<_>>(),
        "model": k.iter().map(|&j| ev.null_mean_psd[i][j]).collect::<Vec<_>>(),
        "model_label": "calibrated baseline (null mean)",
        "log_y": true,
    });
    if let Some(x) = mark_x {
        figure["mark_x"] = json!(x);
    }
    figure
}
