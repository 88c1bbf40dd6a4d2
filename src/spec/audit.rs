//! `audit` and `illumination_audit`: measured flows or brightest-pixel values against the
//! calibrated model.

use serde::Deserialize;
use serde_json::Value;

use super::error::{from_value, SpecError};
use super::illumination::{parse_led, LedDto};
use super::scenario::ScenarioDto;
use super::scenario::{parse_scenario_fields, states};
use super::track::{parse_track_at, TrackSpec};
use super::{error, scenario};
use super::{parse_source, Source, SourceDto};
use crate::audit::FlowAuditOptions;
use crate::measure::sampling::Gyro;
use crate::physics::camera::Camera;
use crate::physics::illumination::Led;
use crate::physics::scenario::Scenario;

#[derive(Debug, Clone)]
pub struct AuditSpec {
    pub scenario: Scenario,
    /// True when the spec fixed `scenario.frames` (the measured series must then match it).
    pub frames_given: bool,
    /// True when the spec set `scenario.speed_kmh`; else a measured speed's mean stands in.
    pub speed_given: bool,
    pub measured: AuditMeasured,
    pub options: FlowAuditOptions<'static>,
}

/// What an audit measures: a flow series (CSV `frame,du,dv`), or frames that `track` turns
/// into one first (`{"frames": source, "roi", "threshold", "subpixel", "blink", "fps"}`).
#[derive(Debug, Clone)]
pub enum AuditMeasured {
    Flows(Source),
    Frames(Box<TrackSpec>),
}

#[derive(Debug, Clone)]
pub struct IlluminationAuditSpec {
    pub camera: Camera,
    pub led: Led,
    pub measured: Source,
    /// Bits per pixel value of the measured peaks (8 for the paper's camera).
    pub bit_depth: u32,
}

/// `audit`: what the model gets wrong in measured flows, why, and the gain of the fix.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct AuditDto {
    #[allow(dead_code)]
    kind: String,
    /// The nominal scenario, as the experimenters believe it.
    #[schema(value_type = ScenarioDto)]
    scenario: Value,
    /// Measured flows (`{"dataset": id}` of a CSV `frame,du,dv`), or frames to track:
    /// `{"frames": source, "roi", "threshold", "subpixel", "blink", "fps"}`.
    #[schema(value_type = Object)]
    measured: Value,
    null_simulations: Option<usize>,
    /// The measured flows come from a gyro (an IMU), not a camera. Absent: the flows were
    /// measured at every frame.
    gyro: Option<GyroDto>,
}

/// A gyro behind measured flows: its angular rates, low-passed at its Nyquist frequency (its
/// anti-alias filter, taken as ideal), sampled and rounded, integrated by the trapezoid rule and
/// interpolated linearly to the frame rate (`scripts/imu_to_flows.py`).
/// Every simulation the audit compares with the flows goes through the same chain, and its
/// spectra stop where the chain passes half the power (0.22 of the sample rate).
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct GyroDto {
    /// Hz, e.g. 104.4 (the comma2k19 IMU's); at most the scenario's fps.
    sample_rate_hz: f64,
    /// One LSB of the logged rates, rad/s (0.00121 for the comma2k19 IMU); absent or 0:
    /// continuous.
    resolution_rad_s: Option<f64>,
}

/// Most null simulations one audit may ask for.
pub const NULL_SIMULATIONS_MAX: usize = 1000;
/// Slowest gyro an audit accepts: its band (1 Hz to 0.22 of the rate) must hold a few Welch
/// bins.
pub const GYRO_SAMPLE_RATE_MIN_HZ: f64 = 20.0;
/// Coarsest gyro quantum an audit accepts (about 6 deg/s: beyond it no vehicle motion is
/// resolved).
pub const GYRO_RESOLUTION_MAX_RAD_S: f64 = 0.1;
/// Finest nonzero gyro quantum (about half a millionth of a degree per second, far below any
/// MEMS gyro's LSB; finer is taken for a typo, not rounded by).
pub const GYRO_RESOLUTION_MIN_RAD_S: f64 = 1e-8;

pub(super) fn parse_audit(value: &Value) -> Result<AuditSpec, SpecError> {
    let dto: AuditDto = from_value(value, "")?;
    let mut options = FlowAuditOptions::default();
    if let Some(m) = dto.null_simulations {
        if !(4..=NULL_SIMULATIONS_MAX).contains(&m) {
            return Err(SpecError::new(
                "null_simulations",
                format!("must be in [4, {NULL_SIMULATIONS_MAX}], got {m}"),
            ));
        }
        options.null_simulations = m;
    }
    // The record sets the frames and the speed the motion runs for: the job checks its
    // geometry then (`jobs::audit`).
    let scenario = parse_scenario_fields(&dto.scenario, "scenario")?;
    if let Some(gyro) = &dto.gyro {
        let rate = gyro.sample_rate_hz;
        if !(GYRO_SAMPLE_RATE_MIN_HZ..=scenario.fps).contains(&rate) {
            return Err(SpecError::new(
                "gyro.sample_rate_hz",
                format!(
                    "must be in [{GYRO_SAMPLE_RATE_MIN_HZ}, scenario.fps = {}] Hz, got {}",
                    scenario.fps,
                    error::number(rate)
                ),
            ));
        }
        let lsb = gyro.resolution_rad_s.unwrap_or(0.0);
        if !(lsb == 0.0 || (GYRO_RESOLUTION_MIN_RAD_S..=GYRO_RESOLUTION_MAX_RAD_S).contains(&lsb)) {
            return Err(SpecError::new(
                "gyro.resolution_rad_s",
                format!(
                    "must be 0 (continuous) or in [{GYRO_RESOLUTION_MIN_RAD_S:e}, \
                     {GYRO_RESOLUTION_MAX_RAD_S}] rad/s, got {}",
                    error::number(lsb)
                ),
            ));
        }
        if dto.measured.get("frames").is_some() {
            return Err(SpecError::new(
                "gyro",
                "applies to flows derived from a gyro (an IMU), not to tracked frames",
            ));
        }
        // A rate of one LSB turns the camera by LSB / fps per frame: a flow of that times f.
        options.gyro = Some(Gyro {
            sample_rate_hz: rate,
            resolution_px: lsb * scenario.camera.focal_px() / scenario.fps,
        });
    }
    let measured = if dto.measured.get("frames").is_some() {
        let mut track = parse_track_at(&dto.measured, "measured")?;
        // The audit simulates the record at the scenario's rate: a second rate for the
        // frames would compare flows per frame across frame rates.
        match track.fps {
            Some(fps) if (fps - scenario.fps).abs() > 1e-9 * scenario.fps => {
                return Err(SpecError::new(
                    "measured.fps",
                    format!(
                        "is {fps} but scenario.fps is {}: an audit simulates the record at the \
                         scenario's frame rate; give the rate once, as scenario.fps",
                        scenario.fps
                    ),
                ));
            }
            _ => track.fps = Some(scenario.fps),
        }
        AuditMeasured::Frames(Box::new(track))
    } else {
        AuditMeasured::Flows(parse_source(&dto.measured, "measured")?)
    };
    Ok(AuditSpec {
        scenario,
        frames_given: states(&dto.scenario, "frames"),
        speed_given: states(&dto.scenario, "speed_kmh"),
        measured,
        options,
    })
}

/// `illumination_audit`: measured brightest-pixel values against the pixel model.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct IlluminationAuditDto {
    #[allow(dead_code)]
    kind: String,
    camera: Option<scenario::CameraDto>,
    led: Option<LedDto>,
    /// CSV `distance_m,peak`.
    #[schema(value_type = SourceDto)]
    measured: Value,
    bit_depth: Option<u32>,
}

pub(super) fn parse_illumination_audit(value: &Value) -> Result<IlluminationAuditSpec, SpecError> {
    let dto: IlluminationAuditDto = from_value(value, "")?;
    let bit_depth = dto.bit_depth.unwrap_or(8);
    if !(1..=32).contains(&bit_depth) {
        return Err(SpecError::new(
            "bit_depth",
            format!("must be in [1, 32], got {bit_depth}"),
        ));
    }
    Ok(IlluminationAuditSpec {
        camera: dto.camera.unwrap_or_default().resolve("camera")?,
        led: parse_led(dto.led)?,
        measured: parse_source(&dto.measured, "measured")?,
        bit_depth,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `null` speed or frame count is not stated: the record's own (its mean speed, its
    /// length) is used, and no unit check compares the record with the default speed.
    #[test]
    fn a_null_speed_or_frame_count_is_not_stated() {
        let parse = |scenario: serde_json::Value| {
            parse_audit(&serde_json::json!({
                "kind": "audit",
                "scenario": scenario,
                "measured": {"file": "flows.csv"},
            }))
            .unwrap()
        };
        let spec = parse(serde_json::json!({"link": "i2v", "speed_kmh": null, "frames": null}));
        assert!(!spec.speed_given && !spec.frames_given);
        let spec = parse(serde_json::json!({"link": "i2v", "speed_kmh": 40, "frames": 500}));
        assert!(spec.speed_given && spec.frames_given);
    }
}
