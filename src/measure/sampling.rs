//! A gyro slower than the camera: flows derived from an IMU are the camera's angular rates
//! sampled at `sample_rate_hz` < fps, integrated to angles by the trapezoid rule and
//! interpolated linearly to the frame times (`scripts/imu_to_flows.py`). Nothing above the
//! gyro's Nyquist frequency survives, and the chain is a low-pass below it: the trapezoid rule
//! passes x cot x of a sinusoid's amplitude (x = pi f / sample_rate_hz: 0.88 at 20 Hz and 0 at
//! Nyquist for 104.4 Hz), the linear interpolation sinc^2(f / sample_rate_hz) (0.89 at 20 Hz).
//! A model compared with such flows must be measured through the same chain, or the data's
//! spectrum looks steeper than any road. The gyro's own anti-alias filter is taken as ideal:
//! nothing above its Nyquist frequency folds into the samples (a MEMS gyro filters before it
//! decimates; point samples of a model's white road would fold ten times its in-band power into
//! the band). Its quantisation is modelled: a rate of a few LSB is not smooth.

/// The frequency, as a fraction of the gyro's rate, at which the chain passes half the power
/// ((x cot x sinc^2(x / pi))^2 = 1/2): 23.1 Hz for 104.4 Hz. Above it the flows carry more of
/// what the chain does not model (the gyro's own filter, its timestamps' jitter, its noise) than
/// of the motion.
pub const HALF_POWER_FRACTION: f64 = 0.2215;

use crate::stats::spectrum::low_pass;

/// A gyro, in the flows' units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gyro {
    pub sample_rate_hz: f64,
    /// The rate's quantum (one LSB) as a flow: LSB (rad/s) x focal length (px) / fps, px per
    /// frame; 0: continuous.
    pub resolution_px: f64,
}

impl Gyro {
    /// The fraction of a sinusoid's amplitude at `f_hz` the chain passes (below the gyro's
    /// Nyquist frequency; at and above it, 0): x cot x (trapezoid) times sinc^2 (linear
    /// interpolation), x = pi f / rate.
    pub fn amplitude_response(&self, f_hz: f64) -> f64 {
        let x = std::f64::consts::PI * f_hz / self.sample_rate_hz;
        if !x.is_finite() || x <= 0.0 {
            1.0
        } else if x >= std::f64::consts::FRAC_PI_2 {
            0.0
        } else {
            x / x.tan() * (x.sin() / x).powi(2)
        }
    }

    /// The same gyro without quantisation (the chain is then linear).
    pub fn continuous(self) -> Self {
        Self {
            resolution_px: 0.0,
            ..self
        }
    }
}

/// The flows `flows` (one per frame pair at `fps`, px per frame) as the chain above reports
/// them: the rate (flow per frame), low-passed at the gyro's Nyquist frequency (ideal, the
/// record taken as circular), is sampled at k / rate (k = 0, 1, ...; flow j is the rate at
/// frame j + 1/2, linearly between, held past the ends) and rounded to the gyro's resolution,
/// integrated by the trapezoid rule from 0 at frame 0, and the integral interpolated linearly
/// back at every frame (the last sample lies at or after the last frame). A rate at or above
/// `fps`, or one that is not a positive number, leaves the flows as they are; so does a
/// resolution too fine to round to.
pub fn through_gyro(flows: &[f64], fps: f64, gyro: Gyro) -> Vec<f64> {
    let n = flows.len();
    let rate = gyro.sample_rate_hz;
    if n == 0 || !(rate > 0.0 && rate < fps) {
        return flows.to_vec();
    }
    let q = gyro.resolution_px;
    let sample = |x: f64| {
        if q.is_normal() && q > 0.0 {
            (x / q).round() * q
        } else {
            x
        }
    };
    // Linear interpolation of `ys` (at 0, 1, 2, ...) at `x`, held beyond both ends.
    let at = |ys: &[f64], x: f64| -> f64 {
        let last = ys.len() - 1;
        if x <= 0.0 {
            return ys[0];
        }
        if x >= last as f64 {
            return ys[last];
        }
        let i = x.floor() as usize;
        ys[i] + (x - i as f64) * (ys[i + 1] - ys[i])
    };
    let flows = &low_pass(flows, fps, 0.5 * rate);
    let frames_per_sample = fps / gyro.sample_rate_hz;
    let sample_count = (n as f64 / frames_per_sample).ceil() as usize + 1;
    let mut angle = Vec::with_capacity(sample_count);
    let mut previous_rate = sample(at(flows, -0.5));
    angle.push(0.0);
    for k in 1..sample_count {
        let rate = sample(at(flows, k as f64 * frames_per_sample - 0.5));
        let last = *angle.last().expect("starts with 0");
        angle.push(last + 0.5 * (rate + previous_rate) * frames_per_sample);
        previous_rate = rate;
    }
    let back: Vec<f64> = (0..=n)
        .map(|j| at(&angle, j as f64 / frames_per_sample))
        .collect();
    back.windows(2).map(|w| w[1] - w[0]).collect()
}

#[cfg(test)]
mod tests {
    use super::{through_gyro, Gyro, HALF_POWER_FRACTION};

    const IMU: Gyro = Gyro {
        sample_rate_hz: 104.4,
        resolution_px: 0.0,
    };
    use std::f64::consts::PI;

    fn flows_of_sine(f_hz: f64, fps: f64, n: usize) -> Vec<f64> {
        let p = |k: usize| (2.0 * PI * f_hz * k as f64 / fps).sin();
        (0..n).map(|k| p(k + 1) - p(k)).collect()
    }

    /// Amplitude of the component of `x` at `f_hz` (what passes, without the images the
    /// interpolation adds above the gyro's Nyquist frequency).
    fn amplitude_at(x: &[f64], f_hz: f64, fps: f64) -> f64 {
        let w = 2.0 * PI * f_hz / fps;
        let (c, s) = x.iter().enumerate().fold((0.0, 0.0), |(c, s), (j, v)| {
            (c + v * (w * j as f64).cos(), s + v * (w * j as f64).sin())
        });
        2.0 * c.hypot(s) / x.len() as f64
    }

    #[test]
    fn a_steady_turn_passes_as_piecewise_constant_flows() {
        // A constant rate integrates exactly, and the interpolation keeps a ramp.
        let flows = vec![0.3; 1000];
        let out = through_gyro(&flows, 1000.0, IMU);
        assert_eq!(out.len(), 1000);
        for (j, f) in out.iter().enumerate() {
            assert!((f - 0.3).abs() < 1e-12, "frame {j}: {f}");
        }
        // A camera-rate gyro changes nothing.
        let camera_rate = Gyro {
            sample_rate_hz: 1000.0,
            ..IMU
        };
        assert_eq!(through_gyro(&flows, 1000.0, camera_rate), flows);
    }

    #[test]
    fn slow_motion_passes_and_the_gyros_nyquist_frequency_is_gone() {
        let (fps, rate) = (1000.0, IMU.sample_rate_hz);
        let kept = |f_hz: f64| {
            let x = flows_of_sine(f_hz, fps, 5000);
            amplitude_at(&through_gyro(&x, fps, IMU), f_hz, fps) / amplitude_at(&x, f_hz, fps)
        };
        for f_hz in [3.0, 10.0, 20.0, 40.0] {
            let (k, e) = (kept(f_hz), IMU.amplitude_response(f_hz));
            assert!((k - e).abs() < 0.01, "{f_hz} Hz kept {k}, expected {e}");
        }
        let half_power = kept(HALF_POWER_FRACTION * rate).powi(2);
        assert!((half_power - 0.5).abs() < 0.01, "{half_power}");
        // Above Nyquist nothing folds into the band: a 90 Hz mode would alias to 14.4 Hz.
        let fast = flows_of_sine(90.0, fps, 5000);
        let folded = amplitude_at(&through_gyro(&fast, fps, IMU), rate - 90.0, fps);
        assert!(folded < 0.01 * amplitude_at(&fast, 90.0, fps), "{folded}");
        // At Nyquist the rate samples alternate in sign and the trapezoid sums them to nothing.
        let k = kept(rate / 2.0);
        assert!(k < 0.01, "{} Hz kept {k}", rate / 2.0);
    }

    #[test]
    fn a_gyro_that_is_no_gyro_leaves_the_flows() {
        let flows = flows_of_sine(3.0, 1000.0, 300);
        for rate in [0.0, -5.0, f64::NAN, f64::INFINITY] {
            let g = Gyro {
                sample_rate_hz: rate,
                ..IMU
            };
            assert_eq!(through_gyro(&flows, 1000.0, g), flows, "{rate}");
            assert_eq!(g.amplitude_response(10.0), 1.0, "{rate}");
        }
        // A quantum too small to divide by is no rounding.
        let fine = Gyro {
            resolution_px: 1e-320,
            ..IMU
        };
        assert_eq!(
            through_gyro(&flows, 1000.0, fine),
            through_gyro(&flows, 1000.0, IMU)
        );
    }

    #[test]
    fn the_unrounded_chain_is_linear() {
        // The audit's variance calibration relies on it (flows at scale k are F0 + k (F1 - F0)).
        let (x, y) = (
            flows_of_sine(3.0, 1000.0, 2000),
            flows_of_sine(17.0, 1000.0, 2000),
        );
        let mix: Vec<f64> = x.iter().zip(&y).map(|(a, b)| 0.7 * a - 2.0 * b).collect();
        let (fx, fy) = (through_gyro(&x, 1000.0, IMU), through_gyro(&y, 1000.0, IMU));
        for (j, m) in through_gyro(&mix, 1000.0, IMU).iter().enumerate() {
            assert!((m - (0.7 * fx[j] - 2.0 * fy[j])).abs() < 1e-12, "frame {j}");
        }
    }

    #[test]
    fn a_quantised_gyro_adds_its_rounding_noise() {
        // Rates rounded to a quantum q carry white noise of variance q^2 / 12 per sample; the
        // trapezoid averages two samples (half the variance) and the flows within a sample
        // interval share one value.
        let fps = 1000.0;
        let slow = flows_of_sine(3.0, fps, 5000);
        let q = 0.01;
        let coarse = Gyro {
            resolution_px: q,
            ..IMU
        };
        let noise: Vec<f64> = through_gyro(&slow, fps, coarse)
            .iter()
            .zip(through_gyro(&slow, fps, IMU))
            .map(|(a, b)| a - b)
            .collect();
        let var = noise.iter().map(|v| v * v).sum::<f64>() / noise.len() as f64;
        let expected = q * q / 12.0 / 2.0;
        assert!((var / expected - 1.0).abs() < 0.2, "{var} vs {expected}");
        assert_eq!(coarse.continuous(), IMU);
    }
}
