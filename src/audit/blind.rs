//! The blind-test generator: draws an effect, its parameters from the documented detectable
//! ranges (docs/audit.md) and seeds, and hides it in otherwise baseline data. Used by
//! `tests/audit_blind.rs` (a few cases) and `benches/audit_blind.rs` (the full rates).
//!
//! The nominal scenario is the paper's i2v case (30 km/h, 5000 frames at 1000 fps, the
//! calibrated default vibration); the data come from the same model at an unknown seed, plus
//! the hidden effect. Roll is only visible off the axis, so its cases put the transmitter at a
//! known offset of (2.0, 1.0) m in both the nominal scenario and the data.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::model::{simulate, Effect, ImageAxis, Measurement};
use super::AuditError;
use crate::measure::csv::PeakSample;
use crate::physics::camera::Camera;
use crate::physics::defaults;
use crate::physics::illumination::{pixel_illumination, Led, LinkAngles};
use crate::physics::motion::Flows;
use crate::physics::pixel_aperture::PixelModel;
use crate::physics::scenario::{Link, Scenario};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hidden {
    Nothing,
    TransmitterOffset,
    VibrationMode,
    CameraRoll,
    RoadImpulses,
    BodyResonance,
    RoadWaviness,
    /// The road's growth with speed, in a record whose measured speed ramps.
    SpeedAmplitude,
    /// No effect, in a record whose measured speed ramps (the model's own sqrt(speed) road).
    NothingAtVaryingSpeed,
}

impl Hidden {
    pub const EFFECTS: [Hidden; 7] = [
        Hidden::TransmitterOffset,
        Hidden::VibrationMode,
        Hidden::CameraRoll,
        Hidden::RoadImpulses,
        Hidden::BodyResonance,
        Hidden::RoadWaviness,
        Hidden::SpeedAmplitude,
    ];
    /// The cases with nothing hidden: at the nominal speed, and with a measured speed ramp.
    pub const CLEAN: [Hidden; 2] = [Hidden::Nothing, Hidden::NothingAtVaryingSpeed];
}

/// One blind case.
pub struct FlowCase {
    pub nominal: Scenario,
    pub truth: Option<Effect>,
    pub measured: Flows,
}

fn signed(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    let x = rng.gen_range(lo..hi);
    if rng.gen() {
        x
    } else {
        -x
    }
}

/// A blind flow case; `quantised` rounds the data to 0.1 px as the paper's POC did.
pub fn flow_case(hidden: Hidden, case_seed: u64, quantised: bool) -> Result<FlowCase, AuditError> {
    let measurement = Measurement {
        resolution_px: if quantised { 0.1 } else { 0.0 },
        ..Default::default()
    };
    measured_case(hidden, case_seed, measurement)
}

/// A blind flow case as `measurement` reports it (a grid, a gyro's chain).
pub fn measured_case(
    hidden: Hidden,
    case_seed: u64,
    measurement: Measurement,
) -> Result<FlowCase, AuditError> {
    let frames = defaults::scenario(Link::I2v).frames;
    measured_case_of_length(hidden, case_seed, measurement, frames)
}

/// [`measured_case`] with a record of `frames` frames instead of the paper's 5000 (the same
/// draws of effect and seeds): how a figure scales with the record's length. The camera drives
/// towards the light, so a longer record starts farther away and ends where the paper's does.
pub fn measured_case_of_length(
    hidden: Hidden,
    case_seed: u64,
    measurement: Measurement,
    frames: u32,
) -> Result<FlowCase, AuditError> {
    measured_case_on(hidden, case_seed, measurement, frames, Link::I2v)
}

/// [`measured_case_of_length`] on another link's default scenario: v2v keeps its 30 m spacing
/// at any record length, so roll (seen in proportion to offset / distance) shows alike in a 5 s
/// and a 50 s record, where an i2v record of 50 s starts 435 m away. (A v2v spacing does not
/// change, so an offset gives no drift there.)
pub fn measured_case_on(
    hidden: Hidden,
    case_seed: u64,
    measurement: Measurement,
    frames: u32,
    link: Link,
) -> Result<FlowCase, AuditError> {
    let mut rng = ChaCha8Rng::seed_from_u64(case_seed);
    let mut nominal = defaults::scenario(link);
    let longer_s = (frames as f64 - nominal.frames as f64) / nominal.fps;
    if link.closes_distance() {
        nominal.distance_m += nominal.speed_mps() * longer_s.max(0.0);
    }
    nominal.frames = frames;
    nominal.seed = rng.gen();
    let data_seed: u64 = rng.gen();
    let axis = if rng.gen() {
        ImageAxis::U
    } else {
        ImageAxis::V
    };
    let truth = match hidden {
        Hidden::Nothing => None,
        Hidden::TransmitterOffset => Some(Effect::TransmitterOffset {
            x_m: signed(&mut rng, 1.0, 2.0),
            y_m: signed(&mut rng, 0.5, 1.0),
        }),
        Hidden::VibrationMode => {
            let freq_hz = loop {
                let f = rng.gen_range(4.0..30.0);
                if (f - 10.0f64).abs() > 1.5 {
                    break f;
                }
            };
            let flow_amplitude_px = rng.gen_range(0.25..0.5);
            Some(Effect::VibrationMode {
                freq_hz,
                amplitude_px: flow_amplitude_px
                    / (2.0 * (std::f64::consts::PI * freq_hz / nominal.fps).sin()),
                axis,
            })
        }
        Hidden::CameraRoll => {
            nominal.led_offset_m = [2.0, 1.0];
            Some(Effect::CameraRoll {
                rms_mrad: rng.gen_range(3.0..8.0),
            })
        }
        Hidden::RoadImpulses => Some(Effect::RoadImpulses {
            rate_hz: rng.gen_range(4.0..10.0),
            amplitude_px: rng.gen_range(2.0..4.0),
            axis,
        }),
        Hidden::BodyResonance => {
            let freq_hz = rng.gen_range(1.5..5.0);
            let damping_ratio = rng.gen_range(0.2..0.4);
            let flow_rms_px = rng.gen_range(0.15..0.3);
            Some(Effect::BodyResonance {
                freq_hz,
                damping_ratio,
                rms_px: flow_rms_px
                    / super::body_resonance::flow_rms_per_position_rms(
                        freq_hz,
                        damping_ratio,
                        nominal.fps,
                    ),
                axis,
                freq_hz_sd: 0.0,
                damping_ratio_sd: 0.0,
            })
        }
        Hidden::RoadWaviness => {
            let range = if rng.gen() {
                WAVINESS_STEEPER
            } else {
                WAVINESS_FLATTER
            };
            Some(Effect::RoadWaviness {
                waviness: rng.gen_range(range),
                axis,
            })
        }
        Hidden::SpeedAmplitude => {
            nominal.speed_profile_mps = Some(speed_ramp(&mut rng, frames));
            keep_ahead(&mut nominal);
            let range = if rng.gen() {
                SPEED_EXPONENT_STEEPER
            } else {
                SPEED_EXPONENT_FLATTER
            };
            Some(Effect::SpeedAmplitude {
                exponent: rng.gen_range(range),
                axis,
            })
        }
        Hidden::NothingAtVaryingSpeed => {
            nominal.speed_profile_mps = Some(speed_ramp(&mut rng, frames));
            keep_ahead(&mut nominal);
            None
        }
    };
    let mut actual = nominal.clone();
    if let Some(e) = &truth {
        e.apply(&mut actual);
    }
    let measured = simulate(&actual, data_seed, measurement)?;
    Ok(FlowCase {
        nominal,
        truth,
        measured,
    })
}

/// A measured speed that ramps linearly over the record, from 15-25 km/h to 35-45 km/h (or
/// back: accelerating or braking at even odds), about the nominal 30 km/h: one value per flow
/// pair, m/s.
fn speed_ramp(rng: &mut ChaCha8Rng, frames: u32) -> std::sync::Arc<[f64]> {
    let (slow, fast) = (rng.gen_range(15.0..25.0), rng.gen_range(35.0..45.0));
    let (from, to) = if rng.gen() {
        (slow, fast)
    } else {
        (fast, slow)
    };
    let pairs = frames.saturating_sub(1).max(2) as usize;
    (0..pairs)
        .map(|k| (from + (to - from) * k as f64 / (pairs - 1) as f64) / 3.6)
        .collect()
}

/// Starts a ramp that drives farther than the nominal speed would as much farther away, so the
/// record ends no nearer the light than the nominal one (a 50 s ramp at 35 km/h would pass it).
fn keep_ahead(nominal: &mut Scenario) {
    let driven_m = nominal
        .speed_profile_mps
        .as_deref()
        .map_or(0.0, |v| v.iter().sum::<f64>() / nominal.fps);
    nominal.distance_m += (driven_m - nominal.speed_mps() * nominal.duration_s()).max(0.0);
}

/// Speed exponents the generator hides (the model's: 0.5): a road motion that grows faster
/// with speed (an ISO 8608 road of waviness 3.4-5 at a fixed frequency, or vibration that
/// follows the engine), or one that hardly grows (a motion the speed does not drive).
pub const SPEED_EXPONENT_STEEPER: std::ops::Range<f64> = 1.2..2.0;
pub const SPEED_EXPONENT_FLATTER: std::ops::Range<f64> = -0.5..0.0;
/// Tolerance on a fitted speed exponent (ours: the issue names none for this effect).
pub const SPEED_EXPONENT_TOLERANCE: f64 = 0.25;

/// Illumination effects hidden by the generator (the last one is "none").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HiddenPixel {
    Nothing,
    PixelStraddle,
    FillFactor,
    DefocusBlur,
    Saturation,
    AmbientOffset,
}

impl HiddenPixel {
    pub const EFFECTS: [HiddenPixel; 5] = [
        HiddenPixel::PixelStraddle,
        HiddenPixel::FillFactor,
        HiddenPixel::DefocusBlur,
        HiddenPixel::Saturation,
        HiddenPixel::AmbientOffset,
    ];

    pub fn name(self) -> &'static str {
        match self {
            HiddenPixel::Nothing => "none",
            HiddenPixel::PixelStraddle => "pixel_straddle",
            HiddenPixel::FillFactor => "fill_factor",
            HiddenPixel::DefocusBlur => "defocus_blur",
            HiddenPixel::Saturation => "saturation",
            HiddenPixel::AmbientOffset => "ambient_offset",
        }
    }
}

pub struct PixelCase {
    pub camera: Camera,
    pub led: Led,
    pub truth: PixelModel,
    /// The generator's signal plateau (DN); its read noise is [`PIXEL_NOISE_DN`].
    pub plateau_dn: f64,
    pub samples: Vec<PeakSample>,
}

impl PixelCase {
    /// The model that generated the samples: the hidden one, clipped at 255 DN as the generator
    /// clips (an ambient offset can lift the plateau past the 8-bit range).
    pub fn generating_model(&self) -> PixelModel {
        let mut m = self.truth;
        m.saturation_level = m.saturation_level.min(255.0 / self.plateau_dn);
        m
    }
}

/// Read noise of the blind illumination cases, DN.
pub const PIXEL_NOISE_DN: f64 = 1.0;

/// A blind illumination case: the paper's 5 mm LED and camera, distances 2-40 m in 0.5 m steps,
/// 4 frames per distance, each at a random sub-pixel position (uniform over the pixel, not the
/// model's grid of positions) when the model straddles, a plateau of 150-220 DN, read noise of
/// 1 DN, values rounded to integers and clipped at 255.
pub fn pixel_case(hidden: HiddenPixel, case_seed: u64) -> PixelCase {
    let mut rng = ChaCha8Rng::seed_from_u64(case_seed);
    let mut truth = PixelModel::PAPER;
    match hidden {
        HiddenPixel::Nothing => {}
        HiddenPixel::PixelStraddle => truth.random_position = true,
        HiddenPixel::FillFactor => {
            truth.random_position = true;
            truth.fill_factor = rng.gen_range(0.3..0.7);
        }
        HiddenPixel::DefocusBlur => truth.blur_px_at_1m = rng.gen_range(3.0..10.0),
        HiddenPixel::Saturation => truth.saturation_level = rng.gen_range(0.5..0.85),
        HiddenPixel::AmbientOffset => truth.ambient_offset = rng.gen_range(0.05..0.3),
    }
    let plateau_dn = rng.gen_range(150.0..220.0);
    pixel_case_of(truth, plateau_dn, &mut rng)
}

/// The curve of [`pixel_case`] for a given pixel model and plateau (effects combined, as a
/// small spot always straddles whatever else the sensor does).
pub fn pixel_case_of(truth: PixelModel, plateau_dn: f64, rng: &mut ChaCha8Rng) -> PixelCase {
    let camera = Camera::default();
    let led = Led {
        diameter_mm: 5.0,
        half_angle_deg: 26.0,
    };
    let normal = rand_distr::Normal::new(0.0, PIXEL_NOISE_DN).expect("valid");
    let mut samples = Vec::new();
    for i in 0..77 {
        let d = 2.0 + 0.5 * i as f64;
        let area = pixel_illumination(&camera, &led, LinkAngles::default(), d).projected_area_px;
        for _ in 0..4 {
            // A spot lands anywhere in the pixel, not on the model's grid of cells.
            let v = if truth.random_position {
                let (ox, oy) = (rng.gen_range(-0.5..0.5), rng.gen_range(-0.5..0.5));
                truth.peak_at(area, d, ox, oy)
            } else {
                truth.peak_at(area, d, 0.0, 0.0)
            };
            let noisy = plateau_dn * v + rng.sample::<f64, _>(normal);
            samples.push(PeakSample {
                distance_m: d,
                peak: noisy.round().clamp(0.0, 255.0),
            });
        }
    }
    PixelCase {
        camera,
        led,
        truth,
        plateau_dn,
        samples,
    }
}

/// A fitted damping ratio within 30 % of the truth, or within two of the fit's own standard
/// errors where those are wider, but never more than 60 %: a 5 s record pins a band's damping to
/// 24-46 % at best (the Whittle Cramer-Rao bound over the generator's range), so 30 % alone
/// would demand more than the data hold. The bench reports both rates.
pub fn damping_within(fitted: f64, truth: f64, fitted_sd: f64) -> bool {
    let err = (fitted - truth).abs();
    err <= (0.3 * truth).max((2.0 * fitted_sd).min(0.6 * truth))
}

/// Road waviness the generator hides, 0.6-1.6 away from the paper's 2 (measured roads spread
/// about ISO 8608's 2 both ways): steeper, as the dashcam's yaw spectrum is (docs/real_data.md)
/// and a suspension's roll-off makes it, or flatter (rough short waves).
pub const WAVINESS_STEEPER: std::ops::Range<f64> = 2.6..3.6;
pub const WAVINESS_FLATTER: std::ops::Range<f64> = 1.0..1.4;
/// Tolerance on a fitted waviness (ours: the issue names none for this effect).
pub const WAVINESS_TOLERANCE: f64 = 0.25;

/// Whether fitted `params` are within the tolerances of the hidden effect: offsets
/// +-25 %, frequency +-0.2 Hz, amplitudes +-30 %, roll rms +-30 %, impulse rate +-50 %; a body
/// resonance's frequency +-10 %, rms +-30 %, damping ratio as [`damping_within`] (docs/audit.md:
/// a band's centre and width are less sharp than a line's); a road waviness within
/// [`WAVINESS_TOLERANCE`].
/// Shared by the blind tests and the blind benchmark so both judge the same way.
pub fn params_within_tolerance(truth: &Effect, params: &serde_json::Value) -> bool {
    let rel = |a: f64, b: f64| (a / b - 1.0).abs();
    let get = |k: &str| params[k].as_f64().unwrap_or(f64::NAN);
    match *truth {
        Effect::TransmitterOffset { x_m, y_m } => {
            rel(get("x_m"), x_m) <= 0.25 && rel(get("y_m"), y_m) <= 0.25
        }
        Effect::VibrationMode {
            freq_hz,
            amplitude_px,
            axis,
        } => {
            (get("freq_hz") - freq_hz).abs() <= 0.2
                && rel(get("amplitude_px"), amplitude_px) <= 0.3
                && params["axis"] == axis.name()
        }
        Effect::CameraRoll { rms_mrad } => rel(get("rms_mrad"), rms_mrad) <= 0.3,
        Effect::RoadWaviness { waviness, axis } => {
            (get("waviness") - waviness).abs() <= WAVINESS_TOLERANCE
                && params["axis"] == axis.name()
        }
        Effect::SpeedAmplitude { exponent, axis } => {
            (get("exponent") - exponent).abs() <= SPEED_EXPONENT_TOLERANCE
                && params["axis"] == axis.name()
        }
        Effect::RoadImpulses {
            rate_hz,
            amplitude_px,
            axis,
        } => {
            rel(get("rate_hz"), rate_hz) <= 0.5
                && rel(get("amplitude_px"), amplitude_px) <= 0.3
                && params["axis"] == axis.name()
        }
        Effect::BodyResonance {
            freq_hz,
            damping_ratio,
            rms_px,
            axis,
            ..
        } => {
            rel(get("freq_hz"), freq_hz) <= 0.1
                && damping_within(get("damping_ratio"), damping_ratio, get("damping_ratio_sd"))
                && rel(get("rms_px"), rms_px) <= 0.3
                && params["axis"] == axis.name()
        }
    }
}

/// Chance in-band spectral peaks of records of the model itself (the paper's i2v, `frames`
/// frames, ending where the paper's does), each read against a null of `runs` other runs as the
/// audit reads a record: `sets` nulls of `per_set` records each, both axes.
pub struct ChancePeaks {
    /// The audit's z of each peak ([`super::signatures::PeakNull::z`]).
    pub z: Vec<f64>,
    /// The first version's z: the peak z-scored as a normal against the null runs' maxima.
    pub first_version_z: Vec<f64>,
    /// Each null's degrees of freedom per bin, per axis.
    pub dof: Vec<f64>,
    /// Bins in the search band.
    pub bins: usize,
}

pub fn chance_peaks(frames: u32, sets: u64, per_set: u64, runs: u64) -> ChancePeaks {
    use super::flows::Evidence;
    use super::signatures::{band, null_moments, peak, stats, Geometry, Stats};
    use rayon::prelude::*;

    let mut nominal = defaults::scenario(Link::I2v);
    nominal.distance_m +=
        nominal.speed_mps() * ((frames as f64 - nominal.frames as f64) / nominal.fps).max(0.0);
    nominal.frames = frames;
    let geometry = Geometry::of(&nominal, &super::model::Model::baseline())
        .expect("the default scenario stays in its domain");
    let measurement = Measurement::default();
    let n = frames as usize - 1;
    let series = |seed: u64| -> (Flows, Stats) {
        let flows = simulate(&nominal, seed, measurement).expect("the default scenario runs");
        let s = stats(&flows, 0..n, &geometry, nominal.fps);
        (flows, s)
    };
    let mut out = ChancePeaks {
        z: Vec::new(),
        first_version_z: Vec::new(),
        dof: Vec::new(),
        bins: 0,
    };
    for set in 0..sets {
        let null: Vec<Stats> = (0..runs)
            .into_par_iter()
            .map(|j| series(1_000_000 * set + j).1)
            .collect();
        let data: Vec<(Flows, Stats)> = (0..per_set)
            .into_par_iter()
            .map(|j| series(1_000_000 * set + 500_000 + j))
            .collect();
        for (k, (flows, s)) in data.iter().enumerate() {
            let ev = Evidence::new(flows, &nominal, "", measurement, &geometry, s, &null);
            for i in 0..2 {
                let p = peak(&s.psd[i], &ev.null_mean_psd[i], ev.band_hi_hz);
                out.z.push(ev.peak_nulls[i].z(&p));
                let maxima: Vec<f64> = ev.null_peaks[i].iter().map(|p| p.log_ratio).collect();
                let (m, sd) = null_moments(&maxima, 1e-3);
                out.first_version_z.push((p.log_ratio - m) / sd);
                if k == 0 {
                    out.dof.push(ev.peak_nulls[i].dof);
                    out.bins = band(&s.psd[i], ev.band_hi_hz).len();
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_finding_on_the_other_axis_is_not_within_tolerance() {
        let truth = Effect::RoadImpulses {
            rate_hz: 6.0,
            amplitude_px: 3.0,
            axis: ImageAxis::V,
        };
        let right = json!({"rate_hz": 7.0, "amplitude_px": 3.2, "axis": "v"});
        assert!(params_within_tolerance(&truth, &right));
        let wrong_axis = json!({"rate_hz": 7.0, "amplitude_px": 3.2, "axis": "u"});
        assert!(!params_within_tolerance(&truth, &wrong_axis));
        let wrong_rate = json!({"rate_hz": 9.5, "amplitude_px": 3.2, "axis": "v"});
        assert!(!params_within_tolerance(&truth, &wrong_rate));
        let mode = Effect::VibrationMode {
            freq_hz: 20.0,
            amplitude_px: 0.3,
            axis: ImageAxis::U,
        };
        assert!(params_within_tolerance(
            &mode,
            &json!({"freq_hz": 20.15, "amplitude_px": 0.35, "axis": "u"})
        ));
        assert!(!params_within_tolerance(
            &mode,
            &json!({"freq_hz": 20.25, "amplitude_px": 0.35, "axis": "u"})
        ));
    }
}
