//! `body_resonance` {freq_hz, damping_ratio, rms_px, axis}: the body's response to the road
//! through one damped mode (a quarter-car body mode), the resonance of `physics::vibration`. Its
//! amplitude and phase wander, so its spectrum is a band of half-power width about 2 zeta f and
//! its flows are Gaussian; a `vibration_mode` is a line of fixed amplitude. The spectral-peak
//! signature finds both; this fit tells them apart.
//!
//! Fit: the Whittle likelihood of the residual flow's periodogram
//! ([`crate::stats::spectrum::periodogram`]) under E[I_k] = c B_k + s G_k(f0, zeta). B is the
//! calibrated baseline's mean periodogram over the null simulations; c rescales it, because the
//! baseline's calibration absorbed part of the resonance's variance. G is the flow periodogram
//! of a unit-innovation resonance (the simulator's AR(2), exactly). (c, s) by Fisher scoring at
//! each (f0, zeta) of a grid, then golden-section refinement of f0 and zeta. The position rms is
//! sqrt(s) times the AR(2)'s stationary gain.
//!
//! A peak whose fitted half-power width spans at least [`MIN_WIDTH_BINS`] Fourier bins (1/T Hz
//! each, T the record's length) is a band; a narrower one is a line (a sinusoid's periodogram
//! fills one or two bins). So is a fit at the damping search's floor, however many bins that
//! spans: a long record (50 s) spreads even the floor's width over several bins, and a line
//! then fits as the narrowest band the search allows.

use std::f64::consts::TAU;

use super::flows::{Candidate, Evidence};
use super::model::{Effect, ImageAxis, Measurement};
use super::signatures::{detrend_quadratic, Stats};
use crate::physics::vibration::Ar2;
use crate::stats::optimise::maximise;
use crate::stats::spectrum::periodogram;

/// Narrowest fitted half-power width, in Fourier bins, that counts as a band.
pub const MIN_WIDTH_BINS: f64 = 2.0;
/// Lowest frequency fitted: below it the quadratic detrend has removed the power.
const LOWEST_HZ: f64 = 0.4;
/// How far above the spectral peak the likelihood's window reaches, Hz (it starts at
/// [`LOWEST_HZ`]).
const WINDOW_HZ: f64 = 6.0;
/// The natural frequency is searched from a quarter of the spectral peak's frequency to this far
/// above it, Hz: a band's flows weigh its upper side by f^2 and the peak of the ratio to the
/// baseline's spectrum can sit well above the natural frequency (4.9 Hz for a 1.6 Hz band).
const SEARCH_HZ: f64 = 3.0;
const ZETA_RANGE: (f64, f64) = (0.003, 0.8);
const F_GRID: usize = 80;

/// A resonance fitted to one axis's residual flows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BandFit {
    pub freq_hz: f64,
    pub damping_ratio: f64,
    pub rms_px: f64,
    /// Half-power width 2 zeta f0 in Fourier bins of the record.
    pub width_bins: f64,
    /// Standard errors of the frequency and the damping ratio: the inverse of the Whittle
    /// likelihood's Fisher information at the fit (all four parameters free). A 5 s record holds
    /// few independent bins of a band: the damping ratio is known to 24-46 % at best.
    pub freq_hz_sd: f64,
    pub damping_ratio_sd: f64,
}

impl BandFit {
    pub fn is_band(&self) -> bool {
        self.width_bins >= MIN_WIDTH_BINS && self.damping_ratio > 1.05 * ZETA_RANGE.0
    }

    /// A fit at the damping search's upper end: what the likelihood found is broader than any
    /// one damped resonance (the spectrum's tilt, which `spectral_shape_u|v` reports), so it says
    /// nothing about the peak; the peak is then fitted as a line.
    pub fn at_damping_bound(&self) -> bool {
        self.damping_ratio >= 0.95 * ZETA_RANGE.1
    }

    /// A band the fit can vouch for: wide enough, and not at the damping bound.
    pub fn is_resonance(&self) -> bool {
        self.is_band() && !self.at_damping_bound()
    }

    pub fn effect(&self, axis: ImageAxis) -> Effect {
        Effect::BodyResonance {
            freq_hz: self.freq_hz,
            damping_ratio: self.damping_ratio,
            rms_px: self.rms_px,
            axis,
            freq_hz_sd: self.freq_hz_sd,
            damping_ratio_sd: self.damping_ratio_sd,
        }
    }
}

/// The flow periodogram of a unit-innovation resonance at `f_hz`: |e^(iw) - 1|^2 / |A(e^-iw)|^2
/// with A(z) = 1 - a1 z - a2 z^2.
fn flow_gain(f_hz: f64, Ar2 { a1, a2, .. }: Ar2, fps: f64) -> f64 {
    let w = TAU * f_hz / fps;
    let re = 1.0 - a1 * w.cos() - a2 * (2.0 * w).cos();
    let im = a1 * w.sin() + a2 * (2.0 * w).sin();
    (2.0 - 2.0 * w.cos()) / (re * re + im * im)
}

/// Ratio of a resonance's flow rms to its position rms: flows are x_(k+1) - x_k, of variance
/// 2 var(x) (1 - rho1) with rho1 = a1 / (1 - a2) the AR(2)'s lag-one correlation.
pub fn flow_rms_per_position_rms(freq_hz: f64, zeta: f64, fps: f64) -> f64 {
    (2.0 * Ar2::resonance(freq_hz, zeta, fps).one_minus_rho1).sqrt()
}

/// The mean periodogram of the null simulations' residual flows over `range` (detrended as the
/// data are): the calibrated baseline's expected periodogram.
pub fn background(
    null: &[Stats],
    axis: ImageAxis,
    range: std::ops::Range<usize>,
    fps: f64,
) -> Vec<f64> {
    let mut mean: Vec<f64> = Vec::new();
    for s in null {
        let p = periodogram(
            &detrend_quadratic(&axis.flows(&s.residual)[range.clone()]),
            fps,
        );
        if mean.is_empty() {
            mean = vec![0.0; p.psd.len()];
        }
        mean.iter_mut()
            .zip(&p.psd)
            .for_each(|(m, v)| *m += v / null.len() as f64);
    }
    mean
}

/// Whittle negative log-likelihood of periodogram `i` under c b + s g, minimised over c, s > 0
/// by Fisher scoring; returns (nll, c, s).
fn whittle(i: &[f64], b: &[f64], g: &[f64]) -> (f64, f64, f64) {
    let (sum_i, sum_b, sum_g) = (
        i.iter().sum::<f64>(),
        b.iter().sum::<f64>(),
        g.iter().sum::<f64>(),
    );
    let mut c = 1.0;
    let mut s = ((sum_i - sum_b).max(0.05 * sum_i) / sum_g).max(1e-300);
    for _ in 0..12 {
        let (mut u, mut f) = ([0.0; 2], [0.0; 3]);
        for k in 0..i.len() {
            let m = (c * b[k] + s * g[k]).max(1e-300);
            let r = (i[k] - m) / (m * m);
            u[0] += b[k] * r;
            u[1] += g[k] * r;
            let w = 1.0 / (m * m);
            f[0] += b[k] * b[k] * w;
            f[1] += b[k] * g[k] * w;
            f[2] += g[k] * g[k] * w;
        }
        let det = f[0] * f[2] - f[1] * f[1];
        if det.abs() < 1e-300 || !det.is_finite() {
            break;
        }
        let dc = (f[2] * u[0] - f[1] * u[1]) / det;
        let ds = (f[0] * u[1] - f[1] * u[0]) / det;
        // Stay positive: never step past a tenth of the current value.
        c = (c + dc).max(0.1 * c);
        s = (s + ds).max(0.1 * s);
    }
    let nll = (0..i.len())
        .map(|k| {
            let m = (c * b[k] + s * g[k]).max(1e-300);
            m.ln() + i[k] / m
        })
        .sum();
    (nll, c, s)
}

/// Fits a resonance near `near_hz` to `residual` (one axis's residual flows) against the
/// baseline's expected periodogram `background` (same length of record), the resonance's
/// spectrum as `measurement` passes it (so the fit states the motion, not what a gyro made of
/// it).
pub fn fit(
    residual: &[f64],
    background: &[f64],
    fps: f64,
    near_hz: f64,
    measurement: Measurement,
) -> BandFit {
    let p = periodogram(&detrend_quadratic(residual), fps);
    // Below the Nyquist frequency with room: a fitted resonance must be one the spec accepts;
    // behind a gyro, below its chain's half-power frequency as the search band is.
    let hi = (0.45 * fps)
        .min(near_hz + WINDOW_HZ)
        .min(measurement.gyro_half_power_hz(fps).unwrap_or(f64::INFINITY));
    let bins: Vec<usize> = (1..p.freq_hz.len())
        .filter(|&k| p.freq_hz[k] >= LOWEST_HZ && p.freq_hz[k] <= hi)
        .collect();
    let i: Vec<f64> = bins.iter().map(|&k| p.psd[k]).collect();
    let b: Vec<f64> = bins.iter().map(|&k| background[k]).collect();
    let passed: Vec<f64> = p
        .freq_hz
        .iter()
        .map(|&f| measurement.amplitude_response(f, fps).powi(2))
        .collect();
    let nll = |f0: f64, zeta: f64| {
        let ar = Ar2::resonance(f0, zeta, fps);
        let g: Vec<f64> = bins
            .iter()
            .map(|&k| flow_gain(p.freq_hz[k], ar, fps) * passed[k])
            .collect();
        whittle(&i, &b, &g)
    };
    // Both searched on log scales: a grid, then each refined in turn (the likelihood is smooth
    // near its optimum).
    let ln_f = (
        (near_hz / 4.0).max(LOWEST_HZ).ln(),
        (near_hz + SEARCH_HZ).min(hi).ln(),
    );
    let ln_zeta = (ZETA_RANGE.0.ln(), ZETA_RANGE.1.ln());
    let mut best = (f64::INFINITY, near_hz, 0.1);
    for fi in 0..=F_GRID {
        let f0 = (ln_f.0 + (ln_f.1 - ln_f.0) * fi as f64 / F_GRID as f64).exp();
        for zi in 0..=16 {
            let zeta = (ln_zeta.0 + (ln_zeta.1 - ln_zeta.0) * zi as f64 / 16.0).exp();
            let (v, _, _) = nll(f0, zeta);
            if v < best.0 {
                best = (v, f0, zeta);
            }
        }
    }
    let (_, mut f0, mut zeta) = best;
    let f_step = (ln_f.1 - ln_f.0) / F_GRID as f64;
    let z_step = (ln_zeta.1 - ln_zeta.0) / 16.0;
    for _ in 0..2 {
        let lz = zeta.ln();
        zeta = maximise(
            |l| -nll(f0, l.exp()).0,
            ((lz - z_step).max(ln_zeta.0), (lz + z_step).min(ln_zeta.1)),
            4,
        )
        .exp();
        let lf = f0.ln();
        f0 = maximise(
            |l| -nll(l.exp(), zeta).0,
            ((lf - f_step).max(ln_f.0), (lf + f_step).min(ln_f.1)),
            4,
        )
        .exp();
    }
    let (_, c, s) = nll(f0, zeta);
    let ar = Ar2::resonance(f0, zeta, fps);
    let record_s = residual.len() as f64 / fps;
    let gains = |f0: f64, zeta: f64| -> Vec<f64> {
        let ar = Ar2::resonance(f0, zeta, fps);
        bins.iter()
            .map(|&k| flow_gain(p.freq_hz[k], ar, fps) * passed[k])
            .collect()
    };
    let [freq_hz_sd, damping_ratio_sd] = standard_errors(&b, c, s, f0, zeta, gains);
    BandFit {
        freq_hz: f0,
        damping_ratio: zeta,
        rms_px: (s * ar.variance_gain).sqrt(),
        width_bins: 2.0 * zeta * f0 * record_s,
        freq_hz_sd,
        damping_ratio_sd,
    }
}

/// Standard errors of (f0, zeta) from the Whittle Fisher information
/// F_ij = sum_k dS_k/dp_i dS_k/dp_j / S_k^2 over p = (f0, zeta, s, c), S_k = c b_k + s g_k.
fn standard_errors(
    b: &[f64],
    c: f64,
    s: f64,
    f0: f64,
    zeta: f64,
    gains: impl Fn(f64, f64) -> Vec<f64>,
) -> [f64; 2] {
    let g = gains(f0, zeta);
    let derivative = |plus: Vec<f64>, minus: Vec<f64>, h: f64| -> Vec<f64> {
        plus.iter()
            .zip(&minus)
            .map(|(a, m)| s * (a - m) / (2.0 * h))
            .collect()
    };
    let (hf, hz) = (1e-5 * f0, 1e-5 * zeta);
    let d_f = derivative(gains(f0 + hf, zeta), gains(f0 - hf, zeta), hf);
    let d_z = derivative(gains(f0, zeta + hz), gains(f0, zeta - hz), hz);
    let mut fisher = nalgebra::Matrix4::<f64>::zeros();
    for k in 0..b.len() {
        let model = (c * b[k] + s * g[k]).max(1e-300);
        let j = nalgebra::Vector4::new(d_f[k], d_z[k], g[k], b[k]);
        fisher += j * j.transpose() / (model * model);
    }
    match fisher.try_inverse() {
        Some(cov) if cov[(0, 0)] >= 0.0 && cov[(1, 1)] >= 0.0 => {
            [cov[(0, 0)].sqrt(), cov[(1, 1)].sqrt()]
        }
        _ => [f64::INFINITY; 2],
    }
}

/// The candidate of a spectral peak that [`fit`] found to be a resonance.
pub fn candidate(
    signature: &'static str,
    z: f64,
    peak_ratio: f64,
    band: &BandFit,
    axis: ImageAxis,
    ev: &Evidence,
) -> Candidate {
    let record_s = ev.data.residual.du.len() as f64 / ev.fps;
    let evidence = format!(
        "the d{} spectrum has a band around {:.2} Hz, {peak_ratio:.1}x {} at its \
         peak (z = {z:.1}), {:.2} Hz wide at half power ({:.0} frequency bins of this {record_s:.1} s record; \
         a sinusoid fills one or two): a road-excited body resonance at {:.2} +- {:.2} Hz, damping ratio \
         {:.2} +- {:.2}, of about {:.2} px rms; add it as a resonance (random amplitude), not as a \
         fixed sinusoid",
        axis.name(),
        band.freq_hz,
        ev.against,
        2.0 * band.damping_ratio * band.freq_hz,
        band.width_bins,
        band.freq_hz,
        band.freq_hz_sd,
        band.damping_ratio,
        band.damping_ratio_sd,
        band.rms_px,
    );
    Candidate {
        signature,
        effect: Some(band.effect(axis)),
        z,
        evidence,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::vibration::AxisModel;

    fn resonance(freq_hz: f64, zeta: f64, rms: f64, seed: u64, frames: usize) -> Vec<f64> {
        let m = AxisModel {
            resonance: Some((freq_hz, zeta, rms)),
            ..Default::default()
        };
        m.sample(seed, 0, frames, 1000.0, 8.0)
    }

    fn flows(x: &[f64]) -> Vec<f64> {
        x.windows(2).map(|w| w[1] - w[0]).collect()
    }

    #[test]
    fn the_flow_gain_is_the_periodogram_of_simulated_flows() {
        let (f0, zeta) = (3.0, 0.3);
        let ar = Ar2::resonance(f0, zeta, 1000.0);
        let innovation_var = 1.0 / ar.variance_gain;
        let mut mean = vec![0.0; 2501];
        for seed in 0..40 {
            let p = periodogram(&flows(&resonance(f0, zeta, 1.0, seed, 5001)), 1000.0);
            mean.iter_mut()
                .zip(&p.psd)
                .for_each(|(m, v)| *m += v / 40.0);
        }
        // Four sub-bands across the band (1-3, 3-5, 5-7, 7-12 Hz) pooled over 40 runs: the shape,
        // not only the scale, within 10 % (at least 400 exponential draws each: 3 sd is 15 %, but
        // neighbouring bins of a band are correlated less than that suggests).
        for (lo, hi) in [(5, 15), (15, 25), (25, 35), (35, 60)] {
            let (got, want): (f64, f64) = (lo..hi)
                .map(|k| {
                    (
                        mean[k],
                        innovation_var * flow_gain(k as f64 * 0.2, ar, 1000.0),
                    )
                })
                .fold((0.0, 0.0), |(a, b), (g, w)| (a + g, b + w));
            assert!(
                (got / want - 1.0).abs() < 0.1,
                "bins {lo}..{hi}: {got} vs {want}"
            );
        }
        let ratio = flow_rms_per_position_rms(f0, zeta, 1000.0);
        let x = resonance(f0, zeta, 1.0, 1, 200_000);
        let d = flows(&x);
        let rms = (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt();
        assert!((rms / ratio - 1.0).abs() < 0.05, "{rms} vs {ratio}");
    }

    #[test]
    fn a_band_is_fitted_and_a_line_is_not_a_band() {
        let fps = 1000.0;
        // Background: white flows of sd 0.1 px.
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let noise: Vec<f64> = Normal::new(0.0, 0.1)
            .unwrap()
            .sample_iter(&mut rng)
            .take(5000)
            .collect();
        let background = vec![0.01; 2501];
        let (f0, zeta, rms) = (2.5, 0.3, 12.0);
        let band: Vec<f64> = flows(&resonance(f0, zeta, rms, 7, 5001))
            .iter()
            .zip(&noise)
            .map(|(a, b)| a + b)
            .collect();
        let fit_band = fit(&band, &background, fps, 2.9, Measurement::default());
        assert!(fit_band.is_band(), "{fit_band:?}");
        assert!((fit_band.freq_hz - f0).abs() < 0.3, "{fit_band:?}");
        assert!(
            (fit_band.damping_ratio / zeta - 1.0).abs() < 0.4,
            "{fit_band:?}"
        );
        assert!((fit_band.rms_px / rms - 1.0).abs() < 0.3, "{fit_band:?}");
        for f in [4.3, 12.7, 27.1] {
            let amp = 0.3;
            let line: Vec<f64> = noise
                .iter()
                .enumerate()
                .map(|(k, n)| n + amp * (TAU * f * k as f64 / fps + 0.4).cos())
                .collect();
            let fit_line = fit(&line, &background, fps, f, Measurement::default());
            assert!(!fit_line.is_band(), "{f} Hz: {fit_line:?}");
        }
        // A 50 s record: the damping floor's width spans several bins, a line is still a line.
        let long: Vec<f64> = Normal::new(0.0, 0.1)
            .unwrap()
            .sample_iter(&mut rng)
            .take(50_000)
            .enumerate()
            .map(|(k, n)| n + 0.3 * (TAU * 12.7 * k as f64 / fps + 0.4).cos())
            .collect();
        let fit_long = fit(
            &long,
            &vec![0.01; 25_001],
            fps,
            12.7,
            Measurement::default(),
        );
        assert!(fit_long.width_bins >= MIN_WIDTH_BINS, "{fit_long:?}");
        assert!(!fit_long.is_band(), "{fit_long:?}");
    }

    #[test]
    fn fits_behind_a_gyro_state_the_motion_not_what_the_gyro_reported() {
        use crate::audit::vibration_mode;
        use crate::measure::sampling::{through_gyro, Gyro};
        use crate::stats::spectrum::periodogram;
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let fps = 1000.0;
        let gyro = Gyro {
            sample_rate_hz: 104.4,
            resolution_px: 0.0,
        };
        let behind = Measurement {
            gyro: Some(gyro),
            ..Default::default()
        };
        let n = 50_000;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let white = Normal::new(0.0, 0.02).unwrap();
        let mut noise = |n: usize| -> Vec<f64> { (0..n).map(|_| white.sample(&mut rng)).collect() };
        // The background: the noise's mean periodogram through the chain.
        let mut background = vec![0.0; n / 2 + 1];
        for _ in 0..8 {
            let p = periodogram(&detrend_quadratic(&through_gyro(&noise(n), fps, gyro)), fps);
            background
                .iter_mut()
                .zip(&p.psd)
                .for_each(|(b, v)| *b += v / 8.0);
        }
        // A 20 Hz mode: the chain passes 0.78 of it; the fit divides that out.
        let (f, amplitude_px) = (20.0, 0.5);
        let line: Vec<f64> = (0..n)
            .map(|k| {
                let x = |k: usize| amplitude_px * (TAU * f * k as f64 / fps + 0.4).cos();
                x(k + 1) - x(k)
            })
            .zip(noise(n))
            .map(|(a, b)| a + b)
            .collect();
        let measured = through_gyro(&line, fps, gyro);
        let amplitude =
            |m: Measurement| match vibration_mode::fit(&measured, f, fps, ImageAxis::U, m) {
                Effect::VibrationMode { amplitude_px, .. } => amplitude_px,
                _ => unreachable!(),
            };
        let (motion, reported) = (amplitude(behind), amplitude(Measurement::default()));
        assert!((motion / amplitude_px - 1.0).abs() < 0.03, "{motion}");
        let passed = gyro.amplitude_response(f);
        assert!(
            (reported / motion - passed).abs() < 0.01,
            "{reported} {motion} {passed}"
        );
        // An 18 Hz band, damping 0.15: the rms is the motion's.
        let (f0, zeta, rms) = (18.0, 0.15, 0.2);
        let band: Vec<f64> = flows(&resonance(f0, zeta, rms, 11, n + 1))
            .iter()
            .zip(noise(n))
            .map(|(a, b)| a + b)
            .collect();
        let measured = through_gyro(&band, fps, gyro);
        let fit_at = |m: Measurement| fit(&measured, &background, fps, f0, m);
        let (motion, reported) = (fit_at(behind), fit_at(Measurement::default()));
        assert!(motion.is_band(), "{motion:?}");
        assert!((motion.freq_hz / f0 - 1.0).abs() < 0.05, "{motion:?}");
        assert!((motion.rms_px / rms - 1.0).abs() < 0.1, "{motion:?}");
        // Unaware of the chain the fit reads the smaller band the gyro reported.
        assert!(
            reported.rms_px < 0.9 * motion.rms_px,
            "{reported:?} vs {motion:?}"
        );
    }

    #[test]
    fn the_reported_standard_errors_match_the_spread_of_the_fits() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let (f0, zeta, fps) = (3.0, 0.3, 1000.0);
        let rms = 0.2 / flow_rms_per_position_rms(f0, zeta, fps);
        let noise = Normal::new(0.0, 0.3).unwrap();
        let background = vec![0.09; 2501];
        let (mut f, mut z, mut sd_f, mut sd_z) = (vec![], vec![], vec![], vec![]);
        for seed in 0..30 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed + 50);
            let d: Vec<f64> = flows(&resonance(f0, zeta, rms, seed, 5001))
                .iter()
                .map(|v| v + noise.sample(&mut rng))
                .collect();
            let b = fit(&d, &background, fps, f0 + 1.0, Measurement::default());
            assert!(b.is_band(), "seed {seed}: {b:?}");
            f.push(b.freq_hz);
            z.push(b.damping_ratio);
            sd_f.push(b.freq_hz_sd);
            sd_z.push(b.damping_ratio_sd);
        }
        let spread = |x: &[f64], truth: f64| {
            (x.iter().map(|v| (v - truth).powi(2)).sum::<f64>() / x.len() as f64).sqrt()
        };
        let median = |x: &mut Vec<f64>| {
            x.sort_by(f64::total_cmp);
            x[x.len() / 2]
        };
        // 30 fits: the rms error is known to about 13 %; the reported sd, an asymptotic bound, may
        // sit below the finite-record spread but not by more than a factor of two.
        for (name, x, sd, truth) in [("freq", &f, &mut sd_f, f0), ("zeta", &z, &mut sd_z, zeta)] {
            let (err, rep) = (spread(x, truth), median(sd));
            assert!(
                rep > 0.5 * err && rep < 1.5 * err,
                "{name}: reported {rep} vs rms error {err}"
            );
        }
    }
}
