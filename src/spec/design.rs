//! The `design` job: one design question per job, answered from the paper's models.
//!
//! - `led_diameter`, `focal_length`, `pixel_pitch`: the smallest LED, the shortest lens or the
//!   coarsest pixels that keep S_I >= `min_projected_area_px` (default 1) at
//!   `target_distance_m`, given `camera` and `led`; an optional `<quantity>_range_<unit>` says
//!   what is available, and a requirement outside it is reported as unreachable.
//! - `tracking_window`: the window that holds the per-frame motion of `scenario` with
//!   probability `probability`.
//! - `frame_rate`: the lowest frame rate in `fps_range_hz` that keeps the per-frame motion of
//!   `scenario` within `max_motion_px` with probability `probability`.

use serde::Deserialize;
use serde_json::Value;

use super::error::{from_value, Range, SpecError};
use super::scenario::{limits, CameraDto};
use super::{parse_scenario, LedDto};
use crate::physics::camera::Camera;
use crate::physics::illumination::Led;
use crate::physics::scenario::Scenario;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Question {
    LedDiameter,
    FocalLength,
    PixelPitch,
    TrackingWindow,
    FrameRate,
}

impl Question {
    pub fn name(self) -> &'static str {
        match self {
            Question::LedDiameter => "led_diameter",
            Question::FocalLength => "focal_length",
            Question::PixelPitch => "pixel_pitch",
            Question::TrackingWindow => "tracking_window",
            Question::FrameRate => "frame_rate",
        }
    }
}

#[derive(Debug, Clone)]
pub struct AreaQuestion {
    pub camera: Camera,
    pub led: Led,
    pub target_distance_m: f64,
    pub min_projected_area_px: f64,
    /// What is available of the solved quantity, in its unit (mm or um).
    pub available: (f64, f64),
}

#[derive(Debug, Clone)]
pub enum DesignSpec {
    /// S_I >= k by choosing one of LED diameter, focal length or pixel pitch.
    Area(Question, AreaQuestion),
    TrackingWindow {
        scenario: Scenario,
        probability: f64,
    },
    FrameRate {
        scenario: Scenario,
        probability: f64,
        max_motion_px: f64,
        fps_range_hz: (f64, f64),
    },
}

/// `design`: the LED, focal length or pixel pitch for a projected area, the tracking window,
/// or the frame rate for a motion limit.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct DesignDto {
    #[allow(dead_code)]
    kind: String,
    question: Question,
    /// Area questions: the camera (the paper's by default); the quantity asked for is not given.
    camera: Option<CameraDto>,
    /// Area questions: the LED (5 mm, 26 deg by default); for `led_diameter` no diameter.
    led: Option<LedDto>,
    /// Area questions (required): the distance, m, at which the LED must cover the area.
    target_distance_m: Option<f64>,
    /// Area questions: the projected area S_I to reach, px (default 1; at most the sensor's).
    min_projected_area_px: Option<f64>,
    /// `led_diameter`: the diameters available, mm, [low, high].
    diameter_range_mm: Option<[f64; 2]>,
    /// `focal_length`: the focal lengths available, mm, [low, high].
    focal_length_range_mm: Option<[f64; 2]>,
    /// `pixel_pitch`: the pixel pitches available, um, [low, high].
    pixel_pitch_range_um: Option<[f64; 2]>,
    /// Motion questions (required): the link to size for.
    #[schema(value_type = Option<super::ScenarioDto>)]
    scenario: Option<Value>,
    /// Motion questions: the share of frame pairs whose motion must fit, (0, 1], default 0.99.
    probability: Option<f64>,
    /// `frame_rate` (required): the per-frame motion bound, px.
    max_motion_px: Option<f64>,
    /// `frame_rate`: the rates to search, Hz, [low, high]; by default from 2.5 times the
    /// highest vibration mode to 100000.
    fps_range_hz: Option<[f64; 2]>,
}

fn range_of(field: &str, given: Option<[f64; 2]>, limit: Range) -> Result<(f64, f64), SpecError> {
    match given {
        None => Ok((0.0, limit.hi)),
        Some([lo, hi]) => {
            limit.check(&format!("{field}[0]"), lo)?;
            limit.check(&format!("{field}[1]"), hi)?;
            if lo > hi {
                return Err(SpecError::new(
                    field,
                    format!("must be [low, high], got [{lo}, {hi}]"),
                ));
            }
            Ok((lo, hi))
        }
    }
}

/// Refuses fields that belong to another question, so a typo'd question is not silently ignored.
fn not_for(question: Question, fields: &[(&str, bool)]) -> Result<(), SpecError> {
    match fields.iter().find(|(_, given)| *given) {
        Some((name, _)) => Err(SpecError::new(
            *name,
            format!("is not a field of design question '{}'", question.name()),
        )),
        None => Ok(()),
    }
}

fn probability(p: Option<f64>) -> Result<f64, SpecError> {
    Range::open_closed(0.0, 1.0).check("probability", p.unwrap_or(0.99))
}

fn max_mode_freq_hz(s: &Scenario) -> f64 {
    use crate::physics::vibration::{Dof, Vehicle};
    let mut top = 0.0f64;
    for v in [Vehicle::Camera, Vehicle::Transmitter] {
        for d in Dof::ALL {
            for m in &s.vibration.vehicle(v).params(d).modes {
                top = top.max(m.0);
            }
        }
    }
    top
}

pub fn parse_design(value: &Value) -> Result<DesignSpec, SpecError> {
    let dto: DesignDto = from_value(value, "")?;
    let q = dto.question;
    match q {
        Question::LedDiameter | Question::FocalLength | Question::PixelPitch => {
            not_for(
                q,
                &[
                    ("scenario", dto.scenario.is_some()),
                    ("probability", dto.probability.is_some()),
                    ("max_motion_px", dto.max_motion_px.is_some()),
                    ("fps_range_hz", dto.fps_range_hz.is_some()),
                ],
            )?;
            let (own, others): (&str, [(&str, bool); 2]) = match q {
                Question::LedDiameter => (
                    "diameter_range_mm",
                    [
                        ("focal_length_range_mm", dto.focal_length_range_mm.is_some()),
                        ("pixel_pitch_range_um", dto.pixel_pitch_range_um.is_some()),
                    ],
                ),
                Question::FocalLength => (
                    "focal_length_range_mm",
                    [
                        ("diameter_range_mm", dto.diameter_range_mm.is_some()),
                        ("pixel_pitch_range_um", dto.pixel_pitch_range_um.is_some()),
                    ],
                ),
                _ => (
                    "pixel_pitch_range_um",
                    [
                        ("diameter_range_mm", dto.diameter_range_mm.is_some()),
                        ("focal_length_range_mm", dto.focal_length_range_mm.is_some()),
                    ],
                ),
            };
            not_for(q, &others)?;
            let available = match q {
                Question::LedDiameter => range_of(own, dto.diameter_range_mm, limits::LENGTH_MM)?,
                Question::FocalLength => {
                    range_of(own, dto.focal_length_range_mm, limits::FOCAL_LENGTH_MM)?
                }
                _ => range_of(own, dto.pixel_pitch_range_um, limits::PIXEL_PITCH_UM)?,
            };
            let camera_dto = dto.camera.unwrap_or_default();
            let led_dto = dto.led.unwrap_or(LedDto {
                diameter_mm: None,
                half_angle_deg: None,
            });
            // The quantity asked for is the answer, not an input: given, it would be ignored.
            let (answer_field, given) = match q {
                Question::LedDiameter => ("led.diameter_mm", led_dto.diameter_mm.is_some()),
                Question::FocalLength => (
                    "camera.focal_length_mm",
                    camera_dto.focal_length_mm.is_some(),
                ),
                _ => ("camera.pixel_pitch_um", camera_dto.pixel_pitch_um.is_some()),
            };
            if given {
                return Err(SpecError::new(
                    answer_field,
                    format!(
                        "is what design question '{}' solves for, so it cannot be given; say \
                         what is available with {own}",
                        q.name()
                    ),
                ));
            }
            let camera = camera_dto.resolve("camera")?;
            let led = Led {
                diameter_mm: limits::LENGTH_MM
                    .check("led.diameter_mm", led_dto.diameter_mm.unwrap_or(5.0))?,
                half_angle_deg: limits::HALF_ANGLE_DEG
                    .check("led.half_angle_deg", led_dto.half_angle_deg.unwrap_or(26.0))?,
            };
            let target_distance_m = Range::open_closed(0.0, 100_000.0).check(
                "target_distance_m",
                dto.target_distance_m.ok_or_else(|| {
                    SpecError::new(
                        "target_distance_m",
                        "missing; the distance (m) the LED must be seen at",
                    )
                })?,
            )?;
            // When the focal length is the question, the camera's own does not count: the
            // search's shortest must still give a real image.
            let (focal_mm, which) = if q == Question::FocalLength {
                (available.0, "the shortest of focal_length_range_mm")
            } else {
                (camera.focal_length_mm, "the focal length")
            };
            if target_distance_m <= focal_mm * 1e-3 {
                return Err(SpecError::new(
                    "target_distance_m",
                    format!("must exceed {which} ({focal_mm} mm) for a real image"),
                ));
            }
            // An LED image larger than the sensor is no longer a spot in the frame.
            let sensor_px = f64::from(camera.width_px) * f64::from(camera.height_px);
            let min_projected_area_px = Range::open_closed(0.0, sensor_px).check(
                "min_projected_area_px",
                dto.min_projected_area_px.unwrap_or(1.0),
            )?;
            Ok(DesignSpec::Area(
                q,
                AreaQuestion {
                    camera,
                    led,
                    target_distance_m,
                    min_projected_area_px,
                    available,
                },
            ))
        }
        Question::TrackingWindow | Question::FrameRate => {
            let area_fields = [
                ("camera", dto.camera.is_some()),
                ("led", dto.led.is_some()),
                ("target_distance_m", dto.target_distance_m.is_some()),
                ("min_projected_area_px", dto.min_projected_area_px.is_some()),
                ("diameter_range_mm", dto.diameter_range_mm.is_some()),
                ("focal_length_range_mm", dto.focal_length_range_mm.is_some()),
                ("pixel_pitch_range_um", dto.pixel_pitch_range_um.is_some()),
            ];
            not_for(q, &area_fields)?;
            let raw = dto.scenario.ok_or_else(|| {
                SpecError::new(
                    "scenario",
                    "missing; the link, speed and frame rate to size for",
                )
            })?;
            let scenario = parse_scenario(&raw, "scenario")?;
            let probability = probability(dto.probability)?;
            if q == Question::TrackingWindow {
                not_for(
                    q,
                    &[
                        ("max_motion_px", dto.max_motion_px.is_some()),
                        ("fps_range_hz", dto.fps_range_hz.is_some()),
                    ],
                )?;
                return Ok(DesignSpec::TrackingWindow {
                    scenario,
                    probability,
                });
            }
            let max_motion_px = Range::open_closed(0.0, 10_000.0).check(
                "max_motion_px",
                dto.max_motion_px.ok_or_else(|| {
                    SpecError::new("max_motion_px", "missing; the per-frame motion bound (px)")
                })?,
            )?;
            // Every rate searched must sample the vibration modes (and keep them below Nyquist);
            // by default the search starts a little above that.
            let top_mode_hz = max_mode_freq_hz(&scenario);
            let fps_range_hz = match dto.fps_range_hz {
                Some(r) => range_of("fps_range_hz", Some(r), limits::FPS)?,
                None => ((2.5 * top_mode_hz).max(1.0), limits::FPS.hi),
            };
            if fps_range_hz.0 <= 2.0 * top_mode_hz {
                return Err(SpecError::new(
                    "fps_range_hz[0]",
                    format!(
                        "must exceed twice the highest vibration mode ({top_mode_hz} Hz), got {}",
                        fps_range_hz.0
                    ),
                ));
            }
            Ok(DesignSpec::FrameRate {
                scenario,
                probability,
                max_motion_px,
                fps_range_hz,
            })
        }
    }
}
