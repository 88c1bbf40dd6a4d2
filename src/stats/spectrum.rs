//! Welch power spectral density (one-sided, Hann window, 50 % overlap, mean removed per segment).
//!
//! FFT normalisation: rustfft computes the unnormalised DFT X_k = sum_n x_n e^(-2 pi i k n / N).
//! The density is P_k = c |X_k|^2 / (fs sum_n w_n^2) with c = 2 for 0 < k < N/2 (one-sided) and 1
//! at DC and Nyquist, so sum_k P_k * fs / N equals the variance of the windowed series.

use std::cell::RefCell;
use std::sync::Arc;

use rustfft::{num_complex::Complex, Fft, FftPlanner};
use serde::{Deserialize, Serialize};

thread_local! {
    /// One planner per thread: a plan's twiddle factors are computed once per size, not once per
    /// transform (an audit runs hundreds of same-size FFTs). The planner picks the same algorithm
    /// for a size every time, so results do not depend on which thread ran them.
    static PLANNER: RefCell<FftPlanner<f64>> = RefCell::new(FftPlanner::new());
}

/// The forward DFT of size `n` (unnormalised, as rustfft defines it), from this thread's cache.
pub fn fft_forward(n: usize) -> Arc<dyn Fft<f64>> {
    PLANNER.with(|p| p.borrow_mut().plan_fft_forward(n))
}

/// The inverse DFT of size `n` (unnormalised: forward then inverse multiplies by n).
pub fn fft_inverse(n: usize) -> Arc<dyn Fft<f64>> {
    PLANNER.with(|p| p.borrow_mut().plan_fft_inverse(n))
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Spectrum {
    pub freq_hz: Vec<f64>,
    /// Power spectral density, series units squared per Hz.
    pub psd: Vec<f64>,
}

impl Spectrum {
    pub fn bin_width_hz(&self) -> f64 {
        self.freq_hz.get(1).copied().unwrap_or(0.0)
    }
}

/// Welch estimate with segments of `segment_len` samples (shortened to the series if longer).
/// NaN samples are replaced by the series mean. Needs at least 4 samples.
pub fn welch(x: &[f64], fs_hz: f64, segment_len: usize) -> Spectrum {
    let finite: Vec<f64> = x.iter().copied().filter(|v| v.is_finite()).collect();
    let mean = finite.iter().sum::<f64>() / finite.len().max(1) as f64;
    let x: Vec<f64> = x
        .iter()
        .map(|&v| if v.is_finite() { v } else { mean })
        .collect();
    let n = segment_len.min(x.len()).max(4) & !1;
    if x.len() < n {
        return Spectrum {
            freq_hz: Vec::new(),
            psd: Vec::new(),
        };
    }
    let window: Vec<f64> = (0..n)
        .map(|i| 0.5 - 0.5 * (std::f64::consts::TAU * i as f64 / n as f64).cos())
        .collect();
    let window_power: f64 = window.iter().map(|w| w * w).sum();
    let fft = fft_forward(n);
    let step = n / 2;
    let mut acc = vec![0.0; n / 2 + 1];
    let mut buf = vec![Complex::new(0.0, 0.0); n];
    let mut segments = 0usize;
    let mut start = 0;
    while start + n <= x.len() {
        let seg = &x[start..start + n];
        let seg_mean = seg.iter().sum::<f64>() / n as f64;
        for ((b, &s), &w) in buf.iter_mut().zip(seg).zip(&window) {
            *b = Complex::new((s - seg_mean) * w, 0.0);
        }
        fft.process(&mut buf);
        for (a, b) in acc.iter_mut().zip(&buf) {
            *a += b.norm_sqr();
        }
        segments += 1;
        start += step;
    }
    let psd = acc
        .iter()
        .enumerate()
        .map(|(k, &p)| {
            let one_sided = if k == 0 || k == n / 2 { 1.0 } else { 2.0 };
            one_sided * p / (segments as f64 * fs_hz * window_power)
        })
        .collect();
    Spectrum {
        freq_hz: (0..=n / 2).map(|k| k as f64 * fs_hz / n as f64).collect(),
        psd,
    }
}

/// The raw periodogram of the whole series (no window, no averaging; what a Whittle
/// likelihood takes): I_k = |X_k|^2 / N at the Fourier frequencies k fs / N, k = 0..=N/2, so
/// that white noise of variance s^2 has E[I_k] = s^2 at every k > 0, and each I_k with
/// 0 < k < N/2 is its expectation times an exponential variable (chi^2 with 2 degrees of
/// freedom over 2). Unlike [`welch`]'s, the `psd` field here is power per Fourier bin (series
/// units squared), not per Hz. An empty series gives an empty spectrum.
pub fn periodogram(x: &[f64], fs_hz: f64) -> Spectrum {
    let n = x.len();
    if n == 0 {
        return Spectrum {
            freq_hz: Vec::new(),
            psd: Vec::new(),
        };
    }
    let mut buf: Vec<Complex<f64>> = x.iter().map(|&v| Complex::new(v, 0.0)).collect();
    fft_forward(n).process(&mut buf);
    Spectrum {
        freq_hz: (0..=n / 2).map(|k| k as f64 * fs_hz / n as f64).collect(),
        psd: buf[..=n / 2]
            .iter()
            .map(|c| c.norm_sqr() / n as f64)
            .collect(),
    }
}

/// An ideal low-pass: the DFT bins above `cutoff_hz` set to zero (the series taken as
/// circular). The mean passes exactly. An empty series stays empty.
pub fn low_pass(x: &[f64], fs_hz: f64, cutoff_hz: f64) -> Vec<f64> {
    let n = x.len();
    if n == 0 {
        return Vec::new();
    }
    let mut buf: Vec<Complex<f64>> = x.iter().map(|&v| Complex::new(v, 0.0)).collect();
    fft_forward(n).process(&mut buf);
    for (k, c) in buf.iter_mut().enumerate() {
        // Bin k and its mirror n - k hold the same frequency.
        if k.min(n - k) as f64 * fs_hz / n as f64 > cutoff_hz {
            *c = Complex::new(0.0, 0.0);
        }
    }
    fft_inverse(n).process(&mut buf);
    buf.iter().map(|c| c.re / n as f64).collect()
}

/// KL divergence (nats) of the spectral shape of `measured` from that of `model` over the
/// bins `bins`: each PSD is normalised to sum to 1 over those bins, so only where the power
/// sits counts, not how much there is. A histogram of flows cannot tell a vibration mode from
/// Gaussian motion of the same variance; this can.
pub fn shape_divergence_nats(measured: &[f64], model: &[f64], bins: &[usize]) -> f64 {
    let total = |psd: &[f64]| bins.iter().map(|&k| psd[k].max(0.0)).sum::<f64>();
    let (tp, tq) = (total(measured), total(model));
    if tp <= 0.0 || tq <= 0.0 {
        return 0.0;
    }
    bins.iter()
        .map(|&k| {
            let p = measured[k].max(0.0) / tp;
            let q = (model[k].max(0.0) / tq).max(1e-300);
            if p > 0.0 {
                p * (p / q).ln()
            } else {
                0.0
            }
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_low_pass_keeps_what_is_below_its_cutoff_and_removes_what_is_above() {
        let fs = 1000.0;
        let sine = |f: f64, k: usize| (std::f64::consts::TAU * f * k as f64 / fs).sin();
        // Whole cycles in 1000 samples, so each tone sits on one bin.
        let x: Vec<f64> = (0..1000)
            .map(|k| 0.5 + sine(20.0, k) + sine(80.0, k))
            .collect();
        let y = low_pass(&x, fs, 52.2);
        for (k, v) in y.iter().enumerate() {
            assert!((v - 0.5 - sine(20.0, k)).abs() < 1e-9, "sample {k}: {v}");
        }
        assert!(low_pass(&[], fs, 10.0).is_empty());
    }

    #[test]
    fn a_sinusoid_peaks_at_its_frequency_and_carries_its_power() {
        let fs = 1000.0;
        let x: Vec<f64> = (0..5000)
            .map(|k| 0.3 * (std::f64::consts::TAU * 62.5 * k as f64 / fs).sin())
            .collect();
        let s = welch(&x, fs, 512);
        let (k_max, _) = s
            .psd
            .iter()
            .enumerate()
            .fold((0, 0.0), |m, (k, &p)| if p > m.1 { (k, p) } else { m });
        assert!((s.freq_hz[k_max] - 62.5).abs() < s.bin_width_hz());
        let power: f64 = s.psd.iter().sum::<f64>() * s.bin_width_hz();
        assert!((power / (0.09 / 2.0) - 1.0).abs() < 0.02, "power {power}");
    }

    #[test]
    fn the_periodogram_of_white_noise_is_its_variance() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let x: Vec<f64> = Normal::new(0.0, 1.5)
            .unwrap()
            .sample_iter(&mut rng)
            .take(8000)
            .collect();
        let p = periodogram(&x, 1000.0);
        assert_eq!(p.psd.len(), 4001);
        assert!((p.freq_hz[1] - 0.125).abs() < 1e-12);
        let mean = p.psd[1..].iter().sum::<f64>() / 4000.0;
        // 4000 exponential draws: the mean is within 5 % of 2.25 at 3 sd.
        assert!((mean / 2.25 - 1.0).abs() < 0.05, "{mean}");
    }

    #[test]
    fn white_noise_is_flat_at_variance_over_nyquist() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let x: Vec<f64> = (0..50_000)
            .map(|_| StandardNormal.sample(&mut rng))
            .collect();
        let s = welch(&x, 1000.0, 256);
        let mid: f64 = s.psd[10..100].iter().sum::<f64>() / 90.0;
        assert!((mid / (1.0 / 500.0) - 1.0).abs() < 0.05, "{mid}");
    }

    #[test]
    fn shape_divergence_sees_where_the_power_is_not_how_much() {
        let flat = vec![1.0; 50];
        let bins: Vec<usize> = (0..50).collect();
        let tripled: Vec<f64> = flat.iter().map(|p| 3.0 * p).collect();
        assert!(shape_divergence_nats(&flat, &tripled, &bins).abs() < 1e-12);
        let mut peaked = flat.clone();
        peaked[20] = 50.0; // half the power in one bin
        let d = shape_divergence_nats(&peaked, &flat, &bins);
        // p = 50/99 at the peak, 1/99 elsewhere; q = 1/50 everywhere.
        let expected = (50.0 / 99.0) * ((50.0 / 99.0) * 50.0f64).ln()
            + 49.0 * (1.0 / 99.0) * ((1.0 / 99.0) * 50.0f64).ln();
        assert!((d - expected).abs() < 1e-12, "{d} vs {expected}");
        assert!(shape_divergence_nats(&flat, &peaked, &bins) > 0.0);
    }
}
