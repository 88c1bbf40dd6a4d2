//! Vehicle vibration (the paper's eqs. 16-17), one model per degree of freedom of each vehicle:
//! a sum of sinusoidal modes plus a road-irregularity term.
//!
//! How speed enters: the road term is a spatial process sampled at the vehicle's speed. An
//! ISO 8608 road profile with waviness w = 2 is Brownian along the road, so over one frame the
//! vehicle covers v/fps metres and the road input's increment has variance
//! `road^2 * v / fps`; the suspension keeps the body bounded, modelled as a first-order
//! restoring term with time constant `road_time_constant_s` (an Ornstein-Uhlenbeck process).
//! The per-frame motion from the road therefore grows as sqrt(speed), while the sinusoidal
//! body modes keep their amplitude. At speed 0 only the modes remain.
//!
//! Random draws (mode phases left unset, road innovations) come from a ChaCha8 stream per
//! degree of freedom, so changing one axis never changes the draws of another.
//!
//! Optional road impulses (bumps, potholes, expansion joints; not in the paper) are kicks of a
//! fixed size and random sign arriving as a Bernoulli approximation of a Poisson process of
//! `rate_hz`, each relaxing with the road time constant. They draw from a third stream per
//! degree of freedom, so adding them leaves every other draw, and so existing results, unchanged.
//!
//! An optional road-excited body resonance (not in the paper) is the body's response to the
//! broadband road through one damped mode: white noise through a second-order resonator of
//! natural frequency `freq_hz` and damping ratio `damping_ratio`, scaled to a stationary rms.
//! Unlike a sinusoidal mode its amplitude and phase wander, so its position is Gaussian and its
//! spectrum a band of half-power width about 2 zeta f, not a line. Discretised by impulse
//! invariance as an AR(2) process with poles exp((-zeta +- i sqrt(1 - zeta^2)) 2 pi f dt),
//! started from its stationary distribution; it draws from a fourth stream per degree of freedom.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// A sinusoidal body mode of a translational axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TranslationMode {
    pub freq_hz: f64,
    pub amplitude_mm: f64,
    /// Phase at t = 0; drawn uniformly from the seed when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phase_deg: Option<f64>,
}

/// A sinusoidal mode of a posture axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RotationMode {
    pub freq_hz: f64,
    pub amplitude_mrad: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phase_deg: Option<f64>,
}

pub const DEFAULT_ROAD_TIME_CONSTANT_S: f64 = 0.1;

fn default_tau() -> f64 {
    DEFAULT_ROAD_TIME_CONSTANT_S
}

/// Road impulses on a translational axis: kicks of `amplitude_mm` at `rate_hz` on average.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TranslationImpulses {
    pub rate_hz: f64,
    pub amplitude_mm: f64,
}

/// Road impulses on a posture axis: kicks of `amplitude_mrad` at `rate_hz` on average.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RotationImpulses {
    pub rate_hz: f64,
    pub amplitude_mrad: f64,
}

/// A road-excited body resonance of a translational axis (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TranslationResonance {
    pub freq_hz: f64,
    pub damping_ratio: f64,
    /// Stationary rms of the displacement.
    pub rms_mm: f64,
}

/// A road-excited body resonance of a posture axis (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RotationResonance {
    pub freq_hz: f64,
    pub damping_ratio: f64,
    pub rms_mrad: f64,
}

/// Vibration of a translational degree of freedom (x or y), millimetres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TranslationAxis {
    pub modes: Vec<TranslationMode>,
    /// Road roughness seen through the suspension: increment std in mm per sqrt(metre driven).
    pub road_mm_per_sqrt_m: f64,
    #[serde(default = "default_tau")]
    pub road_time_constant_s: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub impulses: Option<TranslationImpulses>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resonance: Option<TranslationResonance>,
}

/// Vibration of a posture degree of freedom (pitch, yaw or roll), milliradians.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RotationAxis {
    pub modes: Vec<RotationMode>,
    /// Road-induced posture noise: increment std in mrad per sqrt(metre driven).
    pub road_mrad_per_sqrt_m: f64,
    #[serde(default = "default_tau")]
    pub road_time_constant_s: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub impulses: Option<RotationImpulses>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resonance: Option<RotationResonance>,
}

impl Default for TranslationAxis {
    fn default() -> Self {
        Self {
            modes: Vec::new(),
            road_mm_per_sqrt_m: 0.0,
            road_time_constant_s: DEFAULT_ROAD_TIME_CONSTANT_S,
            impulses: None,
            resonance: None,
        }
    }
}

impl Default for RotationAxis {
    fn default() -> Self {
        Self {
            modes: Vec::new(),
            road_mrad_per_sqrt_m: 0.0,
            road_time_constant_s: DEFAULT_ROAD_TIME_CONSTANT_S,
            impulses: None,
            resonance: None,
        }
    }
}

/// The five degrees of freedom of one vehicle (or of a fixed mount, which has none by default).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleVibration {
    pub x: TranslationAxis,
    pub y: TranslationAxis,
    /// Rotation about x (alpha in the paper): moves the image vertically.
    pub pitch: RotationAxis,
    /// Rotation about y (beta): moves the image horizontally.
    pub yaw: RotationAxis,
    /// Rotation about the optical axis (gamma): not in the paper's model; zero by default.
    pub roll: RotationAxis,
}

/// Vibration of the camera's vehicle and of the transmitter's.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Vibration {
    pub camera: VehicleVibration,
    pub transmitter: VehicleVibration,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Vehicle {
    Camera,
    Transmitter,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Dof {
    X,
    Y,
    Pitch,
    Yaw,
    Roll,
}

impl Dof {
    pub const ALL: [Dof; 5] = [Dof::X, Dof::Y, Dof::Pitch, Dof::Yaw, Dof::Roll];

    /// Which image axis this degree of freedom mainly moves: 'u' (x, yaw), 'v' (y, pitch), none for roll.
    pub fn image_axis(self) -> Option<char> {
        match self {
            Dof::X | Dof::Yaw => Some('u'),
            Dof::Y | Dof::Pitch => Some('v'),
            Dof::Roll => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Dof::X => "x",
            Dof::Y => "y",
            Dof::Pitch => "pitch",
            Dof::Yaw => "yaw",
            Dof::Roll => "roll",
        }
    }
}

/// One degree of freedom reduced to SI units (metres or radians) for sampling.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisModel {
    /// (frequency Hz, amplitude m or rad, phase rad if fixed).
    pub modes: Vec<(f64, f64, Option<f64>)>,
    /// Increment std per sqrt(metre driven), m or rad.
    pub road_per_sqrt_m: f64,
    pub road_time_constant_s: f64,
    /// Road impulses: (rate Hz, kick size m or rad).
    pub impulses: Option<(f64, f64)>,
    /// Body resonance: (frequency Hz, damping ratio, stationary rms m or rad).
    pub resonance: Option<(f64, f64, f64)>,
}

impl TranslationAxis {
    pub fn model(&self) -> AxisModel {
        AxisModel {
            modes: self
                .modes
                .iter()
                .map(|m| {
                    (
                        m.freq_hz,
                        m.amplitude_mm * 1e-3,
                        m.phase_deg.map(f64::to_radians),
                    )
                })
                .collect(),
            road_per_sqrt_m: self.road_mm_per_sqrt_m * 1e-3,
            road_time_constant_s: self.road_time_constant_s,
            impulses: self.impulses.map(|i| (i.rate_hz, i.amplitude_mm * 1e-3)),
            resonance: self
                .resonance
                .map(|r| (r.freq_hz, r.damping_ratio, r.rms_mm * 1e-3)),
        }
    }

    fn scale(&mut self, k: f64) {
        self.modes.iter_mut().for_each(|m| m.amplitude_mm *= k);
        self.road_mm_per_sqrt_m *= k;
        if let Some(r) = &mut self.resonance {
            r.rms_mm *= k;
        }
    }

    fn is_still(&self) -> bool {
        self.road_mm_per_sqrt_m == 0.0
            && self.modes.iter().all(|m| m.amplitude_mm == 0.0)
            && self.impulses.is_none_or(|i| i.amplitude_mm == 0.0)
            && self.resonance.is_none_or(|r| r.rms_mm == 0.0)
    }
}

impl RotationAxis {
    pub fn model(&self) -> AxisModel {
        AxisModel {
            modes: self
                .modes
                .iter()
                .map(|m| {
                    (
                        m.freq_hz,
                        m.amplitude_mrad * 1e-3,
                        m.phase_deg.map(f64::to_radians),
                    )
                })
                .collect(),
            road_per_sqrt_m: self.road_mrad_per_sqrt_m * 1e-3,
            road_time_constant_s: self.road_time_constant_s,
            impulses: self.impulses.map(|i| (i.rate_hz, i.amplitude_mrad * 1e-3)),
            resonance: self
                .resonance
                .map(|r| (r.freq_hz, r.damping_ratio, r.rms_mrad * 1e-3)),
        }
    }

    fn scale(&mut self, k: f64) {
        self.modes.iter_mut().for_each(|m| m.amplitude_mrad *= k);
        self.road_mrad_per_sqrt_m *= k;
        if let Some(r) = &mut self.resonance {
            r.rms_mrad *= k;
        }
    }

    fn is_still(&self) -> bool {
        self.road_mrad_per_sqrt_m == 0.0
            && self.modes.iter().all(|m| m.amplitude_mrad == 0.0)
            && self.impulses.is_none_or(|i| i.amplitude_mrad == 0.0)
            && self.resonance.is_none_or(|r| r.rms_mrad == 0.0)
    }
}

/// The raw parameters of one degree of freedom in its wire units, with their field names
/// (what validation checks and reports).
#[derive(Debug, Clone, PartialEq)]
pub struct AxisParams {
    /// (freq_hz, amplitude in mm or mrad, phase_deg).
    pub modes: Vec<(f64, f64, Option<f64>)>,
    pub road: f64,
    pub road_time_constant_s: f64,
    pub amplitude_field: &'static str,
    pub road_field: &'static str,
    /// Road impulses (rate_hz, amplitude in mm or mrad), if any.
    pub impulses: Option<(f64, f64)>,
    /// Body resonance (freq_hz, damping_ratio, rms in mm or mrad), if any.
    pub resonance: Option<(f64, f64, f64)>,
    pub rms_field: &'static str,
}

impl VehicleVibration {
    pub fn params(&self, dof: Dof) -> AxisParams {
        let rot = |a: &RotationAxis| AxisParams {
            modes: a
                .modes
                .iter()
                .map(|m| (m.freq_hz, m.amplitude_mrad, m.phase_deg))
                .collect(),
            road: a.road_mrad_per_sqrt_m,
            road_time_constant_s: a.road_time_constant_s,
            amplitude_field: "amplitude_mrad",
            road_field: "road_mrad_per_sqrt_m",
            impulses: a.impulses.map(|i| (i.rate_hz, i.amplitude_mrad)),
            resonance: a
                .resonance
                .map(|r| (r.freq_hz, r.damping_ratio, r.rms_mrad)),
            rms_field: "rms_mrad",
        };
        let tr = |a: &TranslationAxis| AxisParams {
            modes: a
                .modes
                .iter()
                .map(|m| (m.freq_hz, m.amplitude_mm, m.phase_deg))
                .collect(),
            road: a.road_mm_per_sqrt_m,
            road_time_constant_s: a.road_time_constant_s,
            amplitude_field: "amplitude_mm",
            road_field: "road_mm_per_sqrt_m",
            impulses: a.impulses.map(|i| (i.rate_hz, i.amplitude_mm)),
            resonance: a.resonance.map(|r| (r.freq_hz, r.damping_ratio, r.rms_mm)),
            rms_field: "rms_mm",
        };
        match dof {
            Dof::X => tr(&self.x),
            Dof::Y => tr(&self.y),
            Dof::Pitch => rot(&self.pitch),
            Dof::Yaw => rot(&self.yaw),
            Dof::Roll => rot(&self.roll),
        }
    }

    pub fn model(&self, dof: Dof) -> AxisModel {
        match dof {
            Dof::X => self.x.model(),
            Dof::Y => self.y.model(),
            Dof::Pitch => self.pitch.model(),
            Dof::Yaw => self.yaw.model(),
            Dof::Roll => self.roll.model(),
        }
    }

    /// Multiplies every amplitude of one degree of freedom (modes, road, resonance) by `k`.
    pub fn scale(&mut self, dof: Dof, k: f64) {
        match dof {
            Dof::X => self.x.scale(k),
            Dof::Y => self.y.scale(k),
            Dof::Pitch => self.pitch.scale(k),
            Dof::Yaw => self.yaw.scale(k),
            Dof::Roll => self.roll.scale(k),
        }
    }

    pub fn is_still(&self, dof: Dof) -> bool {
        match dof {
            Dof::X => self.x.is_still(),
            Dof::Y => self.y.is_still(),
            Dof::Pitch => self.pitch.is_still(),
            Dof::Yaw => self.yaw.is_still(),
            Dof::Roll => self.roll.is_still(),
        }
    }
}

impl Vibration {
    pub fn vehicle(&self, v: Vehicle) -> &VehicleVibration {
        match v {
            Vehicle::Camera => &self.camera,
            Vehicle::Transmitter => &self.transmitter,
        }
    }

    pub fn vehicle_mut(&mut self, v: Vehicle) -> &mut VehicleVibration {
        match v {
            Vehicle::Camera => &mut self.camera,
            Vehicle::Transmitter => &mut self.transmitter,
        }
    }

    /// Samples every degree of freedom at frames 0..frames.
    pub fn sample(&self, seed: u64, frames: usize, fps: f64, speed_mps: f64) -> VibrationSeries {
        let sample_vehicle = |v: Vehicle| {
            let vib = self.vehicle(v);
            Dof::ALL.map(|dof| {
                let stream = stream_id(v, dof);
                vib.model(dof).sample(seed, stream, frames, fps, speed_mps)
            })
        };
        VibrationSeries {
            camera: sample_vehicle(Vehicle::Camera),
            transmitter: sample_vehicle(Vehicle::Transmitter),
        }
    }
}

/// Sampled vibration in SI units (m for x and y, rad for pitch, yaw, roll), indexed by
/// `Dof as usize` in the order of [`Dof::ALL`].
#[derive(Debug, Clone)]
pub struct VibrationSeries {
    pub camera: [Vec<f64>; 5],
    pub transmitter: [Vec<f64>; 5],
}

fn stream_id(v: Vehicle, dof: Dof) -> u64 {
    let vehicle = match v {
        Vehicle::Camera => 0,
        Vehicle::Transmitter => 1,
    };
    // Two streams per degree of freedom: phases, road innovations (impulses use stream + 64).
    2 * (vehicle * 8 + dof as u64)
}

/// Offset of the impulse stream from a degree of freedom's phase stream (above every other id).
const IMPULSE_STREAM_OFFSET: u64 = 64;
/// Offset of the resonance stream (above every impulse stream).
const RESONANCE_STREAM_OFFSET: u64 = 128;

/// A resonance of `freq_hz` and damping ratio `zeta` sampled at `fps` (impulse invariance):
/// x_k = a1 x_(k-1) + a2 x_(k-2) + e_k, poles r e^(+-i theta), r = exp(-zeta w),
/// theta = w sqrt(1 - zeta^2), w = 2 pi f / fps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ar2 {
    pub a1: f64,
    pub a2: f64,
    /// Stationary variance per unit innovation variance: (1 - a2) / ((1 + a2)((1 - a2)^2 - a1^2)).
    pub variance_gain: f64,
    /// 1 - rho1, rho1 = a1 / (1 - a2) the lag-one correlation: flows x_(k+1) - x_k have variance
    /// 2 var(x) (1 - rho1).
    pub one_minus_rho1: f64,
}

impl Ar2 {
    /// The factors are computed without cancellation, so a resonance far below the frame rate or
    /// barely damped (w or zeta w near 0) stays finite: 1 - a1 - a2 = (1 - r)^2 + 4 r sin^2(theta / 2),
    /// 1 + a2 = 1 - r^2 = -expm1(-2 zeta w).
    pub fn resonance(freq_hz: f64, zeta: f64, fps: f64) -> Self {
        let w = std::f64::consts::TAU * freq_hz / fps;
        let r = (-zeta * w).exp();
        let theta = w * (1.0 - zeta * zeta).max(0.0).sqrt();
        let (a1, a2) = (2.0 * r * theta.cos(), -r * r);
        let one_minus_r = -(-zeta * w).exp_m1();
        let low = one_minus_r * one_minus_r + 4.0 * r * (theta / 2.0).sin().powi(2);
        let high = 1.0 + 2.0 * r * theta.cos() + r * r;
        let one_plus_a2 = -(-2.0 * zeta * w).exp_m1();
        Self {
            a1,
            a2,
            variance_gain: (1.0 + r * r) / (one_plus_a2 * low * high),
            one_minus_rho1: low / (1.0 + r * r),
        }
    }
}

impl AxisModel {
    /// n(t_k) for k in 0..frames: modes plus the road process (see the module doc).
    pub fn sample(
        &self,
        seed: u64,
        stream: u64,
        frames: usize,
        fps: f64,
        speed_mps: f64,
    ) -> Vec<f64> {
        let dt_s = 1.0 / fps;
        let mut phase_rng = ChaCha8Rng::seed_from_u64(seed);
        phase_rng.set_stream(stream);
        let modes: Vec<(f64, f64, f64)> = self
            .modes
            .iter()
            .map(|&(f, a, phase)| {
                let drawn: f64 = phase_rng.gen_range(0.0..std::f64::consts::TAU);
                (f, a, phase.unwrap_or(drawn))
            })
            .collect();
        let mut out: Vec<f64> = (0..frames)
            .map(|k| {
                let t = k as f64 * dt_s;
                modes
                    .iter()
                    .map(|&(f, a, p)| a * (std::f64::consts::TAU * f * t + p).cos())
                    .sum()
            })
            .collect();

        let step_var = self.road_per_sqrt_m.powi(2) * speed_mps * dt_s;
        if step_var > 0.0 {
            let mut road_rng = ChaCha8Rng::seed_from_u64(seed);
            road_rng.set_stream(stream + 1);
            let rho = (-dt_s / self.road_time_constant_s).exp();
            let step_sd = step_var.sqrt();
            let stationary_sd = (step_var / (1.0 - rho * rho)).sqrt();
            let mut g = stationary_sd * road_rng.sample::<f64, _>(StandardNormal);
            for n in out.iter_mut() {
                *n += g;
                g = rho * g + step_sd * road_rng.sample::<f64, _>(StandardNormal);
            }
        }
        if let Some((rate_hz, kick)) = self.impulses.filter(|&(r, a)| r > 0.0 && a != 0.0) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(stream + IMPULSE_STREAM_OFFSET);
            let rho = (-dt_s / self.road_time_constant_s).exp();
            let p_kick = (rate_hz * dt_s).min(1.0);
            let mut h = 0.0;
            for n in out.iter_mut() {
                h *= rho;
                // Draw both every frame so the kick times do not depend on the signs.
                let (u, up): (f64, bool) = (rng.gen(), rng.gen());
                if u < p_kick {
                    h += if up { kick } else { -kick };
                }
                *n += h;
            }
        }
        if let Some((freq_hz, zeta, rms)) = self.resonance.filter(|&(_, _, a)| a != 0.0) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(stream + RESONANCE_STREAM_OFFSET);
            let ar = Ar2::resonance(freq_hz, zeta, fps);
            let (a1, a2) = (ar.a1, ar.a2);
            let innovation_sd = rms / ar.variance_gain.sqrt();
            // The stationary start: x_0 ~ N(0, rms^2), x_1 | x_0 with lag-one correlation rho1.
            let rho1 = 1.0 - ar.one_minus_rho1;
            let mut normal = || rng.sample::<f64, _>(StandardNormal);
            let x0 = rms * normal();
            let x1 = rho1 * x0 + rms * (1.0 - rho1 * rho1).max(0.0).sqrt() * normal();
            // (x_(k-2), x_(k-1)) before step k.
            let mut last = [x0, x1];
            for (k, n) in out.iter_mut().enumerate() {
                *n += if k < 2 {
                    last[k]
                } else {
                    let next = a1 * last[1] + a2 * last[0] + innovation_sd * normal();
                    last = [last[1], next];
                    next
                };
            }
        }
        out
    }
}

/// Relative amplitudes of the default vibration template, per unit road coefficient r: the
/// 3 Hz and 10 Hz modes (the paper's representative frequencies) get amplitudes 2.42 r and
/// 0.726 r, which makes each mode carry 1/8 of the road term's per-frame flow variance at
/// 30 km/h and 1000 fps (so the road term carries 80 %). Tables I-II of the paper are not
/// legible; this split is our assumption, the overall scale r is calibrated (see `defaults`).
pub const TEMPLATE_MODES: [(f64, f64); 2] = [(3.0, 2.42), (10.0, 0.726)];

pub fn translation_template(road_mm_per_sqrt_m: f64) -> TranslationAxis {
    TranslationAxis {
        modes: TEMPLATE_MODES
            .iter()
            .map(|&(f, rel)| TranslationMode {
                freq_hz: f,
                amplitude_mm: rel * road_mm_per_sqrt_m,
                phase_deg: None,
            })
            .collect(),
        road_mm_per_sqrt_m,
        road_time_constant_s: DEFAULT_ROAD_TIME_CONSTANT_S,
        impulses: None,
        resonance: None,
    }
}

pub fn rotation_template(road_mrad_per_sqrt_m: f64) -> RotationAxis {
    RotationAxis {
        modes: TEMPLATE_MODES
            .iter()
            .map(|&(f, rel)| RotationMode {
                freq_hz: f,
                amplitude_mrad: rel * road_mrad_per_sqrt_m,
                phase_deg: None,
            })
            .collect(),
        road_mrad_per_sqrt_m,
        road_time_constant_s: DEFAULT_ROAD_TIME_CONSTANT_S,
        impulses: None,
        resonance: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fixed_phase_mode_is_a_cosine() {
        let m = AxisModel {
            modes: vec![(10.0, 2.0, Some(0.0))],
            road_per_sqrt_m: 0.0,
            road_time_constant_s: 0.1,
            impulses: None,
            resonance: None,
        };
        let s = m.sample(1, 0, 200, 1000.0, 10.0);
        for (k, x) in s.iter().enumerate() {
            let want = 2.0 * (std::f64::consts::TAU * 10.0 * k as f64 / 1000.0).cos();
            assert!((x - want).abs() < 1e-12);
        }
    }

    #[test]
    fn road_increments_grow_as_sqrt_speed_and_vanish_at_rest() {
        let m = AxisModel {
            modes: vec![],
            road_per_sqrt_m: 1e-3,
            road_time_constant_s: 0.1,
            impulses: None,
            resonance: None,
        };
        let inc_var = |v: f64| {
            let s = m.sample(7, 0, 20_000, 1000.0, v);
            let d: Vec<f64> = s.windows(2).map(|w| w[1] - w[0]).collect();
            d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64
        };
        let (slow, fast) = (inc_var(5.0), inc_var(20.0));
        // Expected increment variance: r^2 v dt (plus a small restoring term).
        assert!(
            (slow / (1e-6 * 5.0 / 1000.0) - 1.0).abs() < 0.05,
            "slow {slow}"
        );
        assert!((fast / slow - 4.0).abs() < 0.05, "ratio {}", fast / slow);
        assert!(m.sample(7, 0, 100, 1000.0, 0.0).iter().all(|&x| x == 0.0));
    }

    #[test]
    fn streams_are_independent_of_other_axes() {
        let mut a = Vibration::default();
        a.camera.pitch = rotation_template(1.0);
        let mut b = a.clone();
        b.camera.yaw = rotation_template(3.0);
        let (sa, sb) = (a.sample(5, 100, 1000.0, 8.0), b.sample(5, 100, 1000.0, 8.0));
        assert_eq!(
            sa.camera[Dof::Pitch as usize],
            sb.camera[Dof::Pitch as usize]
        );
        assert_ne!(sa.camera[Dof::Yaw as usize], sb.camera[Dof::Yaw as usize]);
    }

    #[test]
    fn impulses_add_kicks_at_their_rate_and_leave_other_draws_alone() {
        let mut a = Vibration::default();
        a.camera.pitch = rotation_template(1.0);
        let mut b = a.clone();
        b.camera.pitch.impulses = Some(RotationImpulses {
            rate_hz: 5.0,
            amplitude_mrad: 2.0,
        });
        let frames = 20_000;
        let (sa, sb) = (
            a.sample(9, frames, 1000.0, 8.0),
            b.sample(9, frames, 1000.0, 8.0),
        );
        let p = Dof::Pitch as usize;
        let extra: Vec<f64> = sb.camera[p]
            .iter()
            .zip(&sa.camera[p])
            .map(|(x, y)| x - y)
            .collect();
        let kicks = extra
            .windows(2)
            .filter(|w| (w[1] - w[0]).abs() > 1e-3)
            .count();
        // 20 s at 5 Hz: 100 kicks expected, Poisson sd 10.
        assert!((70..=130).contains(&kicks), "kicks {kicks}");
        assert_eq!(sa.camera[Dof::Yaw as usize], sb.camera[Dof::Yaw as usize]);
    }

    #[test]
    fn a_resonance_has_its_rms_and_its_band_and_leaves_other_draws_alone() {
        let (freq_hz, zeta, rms) = (4.0, 0.25, 2e-3);
        let m = AxisModel {
            modes: vec![],
            road_per_sqrt_m: 0.0,
            road_time_constant_s: 0.1,
            impulses: None,
            resonance: Some((freq_hz, zeta, rms)),
        };
        let fps = 1000.0;
        let x = m.sample(3, 0, 200_000, fps, 8.0);
        let var = x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64;
        // 200 s hold about 2 zeta f T = 400 independent band samples: rms within 10 %.
        assert!((var.sqrt() / rms - 1.0).abs() < 0.1, "rms {}", var.sqrt());
        // Lag-k autocorrelation of a resonance: exp(-zeta w t) cos(w_d t); at a quarter period
        // near zero, at half a period negative.
        let acf = |lag: usize| {
            x.windows(lag + 1).map(|w| w[0] * w[lag]).sum::<f64>() / (x.len() - lag) as f64 / var
        };
        let w = std::f64::consts::TAU * freq_hz;
        let wd = w * (1.0 - zeta * zeta).sqrt();
        for lag in [10, 62, 125] {
            let t = lag as f64 / fps;
            let want = (-zeta * w * t).exp() * ((wd * t).cos() + zeta * w / wd * (wd * t).sin());
            assert!(
                (acf(lag) - want).abs() < 0.06,
                "lag {lag}: {} vs {want}",
                acf(lag)
            );
        }
        let mut a = Vibration::default();
        a.camera.pitch = rotation_template(1.0);
        let mut b = a.clone();
        b.camera.pitch.resonance = Some(RotationResonance {
            freq_hz,
            damping_ratio: zeta,
            rms_mrad: 2.0,
        });
        let (sa, sb) = (a.sample(9, 1000, fps, 8.0), b.sample(9, 1000, fps, 8.0));
        assert_eq!(sa.camera[Dof::Yaw as usize], sb.camera[Dof::Yaw as usize]);
        // On its own axis it adds exactly the resonance alone: the modes' and the road's draws
        // are untouched.
        let alone = AxisModel {
            modes: vec![],
            road_per_sqrt_m: 0.0,
            road_time_constant_s: 0.1,
            impulses: None,
            resonance: Some((freq_hz, zeta, 2e-3)),
        }
        .sample(9, stream_id(Vehicle::Camera, Dof::Pitch), 1000, fps, 8.0);
        let p = Dof::Pitch as usize;
        for (k, ((b, a), r)) in sb.camera[p]
            .iter()
            .zip(&sa.camera[p])
            .zip(&alone)
            .enumerate()
        {
            assert!((b - a - r).abs() < 1e-15, "frame {k}");
        }
        assert!(alone.iter().any(|x| x.abs() > 1e-4));
        // Far below the frame rate and barely damped, the process stays finite.
        let slow = Ar2::resonance(1e-3, 1e-6, 1e5);
        assert!(slow.variance_gain.is_finite() && slow.variance_gain > 0.0);
        assert!(slow.one_minus_rho1 > 0.0 && slow.one_minus_rho1 < 1e-12);
    }
}
