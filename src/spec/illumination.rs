//! `illumination`: the DC gain and the brightest pixel against distance, and the LED and
//! extended pixel model the illumination jobs share.

use serde::Deserialize;
use serde_json::Value;

use super::error::{from_value, Range, SpecError};
use super::scenario;
use crate::physics::camera::Camera;
use crate::physics::illumination::{Led, LinkAngles};
use crate::physics::pixel_aperture::PixelModel;

#[derive(Debug, Clone)]
pub struct IlluminationSpec {
    pub camera: Camera,
    pub led: Led,
    pub angles: LinkAngles,
    pub distances_m: Vec<f64>,
    /// The extended pixel model (straddle, fill factor, blur, clip, pedestal), when asked for.
    pub pixel_model: Option<PixelModel>,
}

#[derive(Deserialize, utoipa::ToSchema)]
#[schema(as = Led)]
#[serde(deny_unknown_fields)]
pub(crate) struct LedDto {
    pub(crate) diameter_mm: Option<f64>,
    pub(crate) half_angle_deg: Option<f64>,
}

/// `illumination`: the DC gain and the brightest pixel's value against distance (eqs. 25-26).
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct IlluminationDto {
    #[allow(dead_code)]
    kind: String,
    camera: Option<scenario::CameraDto>,
    led: Option<LedDto>,
    /// Distances, m (default 1 to 30 in 0.5 m steps), each beyond the focal length.
    distances_m: Option<Vec<f64>>,
    /// The angle phi at the LED between its axis and the camera, deg, [0, 89.9], default 0:
    /// scales H_t by cos^m phi.
    irradiance_angle_deg: Option<f64>,
    /// The angle psi at the lens between its axis and the LED, deg, default 0: scales H_t by
    /// cos psi; must image the LED on the sensor.
    incidence_angle_deg: Option<f64>,
    /// The LED is a flat emitter (a traffic light's face), whose image seen at phi shrinks to
    /// S cos phi: S_I and the crossover follow. Default false, the paper's S_I at every phi.
    led_foreshortening: Option<bool>,
    /// The extended pixel model: adds `extended_peak_mean` and `extended_peak_sd` to each row.
    pixel_model: Option<PixelModelDto>,
}

/// The extended pixel model's options (see `physics::pixel_aperture`); levels are fractions of
/// the signal plateau.
#[derive(Deserialize, utoipa::ToSchema)]
#[schema(as = PixelModel)]
#[serde(deny_unknown_fields)]
pub(super) struct PixelModelDto {
    /// The spot lands anywhere in the pixel (default true); false: centred, as the paper's.
    random_position: Option<bool>,
    /// The sensitive share of a pixel, (0, 1], default 1.
    fill_factor: Option<f64>,
    /// Gaussian PSF sd in px times the distance in m, [0, 10000], default 0.
    blur_px_at_1m: Option<f64>,
    /// Clip level relative to the signal plateau, (0, 1e6]; absent: no clipping.
    saturation_level: Option<f64>,
    /// A pedestal relative to the plateau, [-1, 1e6], default 0 (the value floors at zero).
    ambient_offset: Option<f64>,
}

pub(super) fn parse_pixel_model(dto: &PixelModelDto) -> Result<PixelModel, SpecError> {
    Ok(PixelModel {
        random_position: dto.random_position.unwrap_or(true),
        fill_factor: Range::open_closed(0.0, 1.0)
            .check("pixel_model.fill_factor", dto.fill_factor.unwrap_or(1.0))?,
        blur_px_at_1m: Range::closed(0.0, 10_000.0).check(
            "pixel_model.blur_px_at_1m",
            dto.blur_px_at_1m.unwrap_or(0.0),
        )?,
        saturation_level: match dto.saturation_level {
            Some(l) => Range::open_closed(0.0, 1e6).check("pixel_model.saturation_level", l)?,
            None => f64::INFINITY,
        },
        ambient_offset: Range::closed(-1.0, 1e6).check(
            "pixel_model.ambient_offset",
            dto.ambient_offset.unwrap_or(0.0),
        )?,
    })
}

pub const DISTANCES_MAX: usize = 100_000;

/// The LED of the illumination jobs; the paper's 5 mm, 26 deg LED by default.
pub(super) fn parse_led(dto: Option<LedDto>) -> Result<Led, SpecError> {
    let dto = dto.unwrap_or(LedDto {
        diameter_mm: None,
        half_angle_deg: None,
    });
    Ok(Led {
        diameter_mm: scenario::limits::LENGTH_MM
            .check("led.diameter_mm", dto.diameter_mm.unwrap_or(5.0))?,
        half_angle_deg: scenario::limits::HALF_ANGLE_DEG
            .check("led.half_angle_deg", dto.half_angle_deg.unwrap_or(26.0))?,
    })
}

pub(super) fn parse_illumination(value: &Value) -> Result<IlluminationSpec, SpecError> {
    let dto: IlluminationDto = from_value(value, "")?;
    let camera = dto.camera.unwrap_or_default().resolve("camera")?;
    let led = parse_led(dto.led)?;
    let distances_m = dto
        .distances_m
        .unwrap_or_else(|| (2..=60).map(|i| i as f64 * 0.5).collect());
    if distances_m.is_empty() || distances_m.len() > DISTANCES_MAX {
        return Err(SpecError::new(
            "distances_m",
            format!(
                "must list 1 to {DISTANCES_MAX} distances, got {}",
                distances_m.len()
            ),
        ));
    }
    let range = Range::open_closed(0.0, 100_000.0);
    for (i, &d) in distances_m.iter().enumerate() {
        range.check(&format!("distances_m[{i}]"), d)?;
        if d <= camera.focal_length_mm * 1e-3 {
            return Err(SpecError::new(
                format!("distances_m[{i}]"),
                format!(
                    "must exceed the focal length ({} mm) for a real image, got {} m",
                    camera.focal_length_mm,
                    super::error::number(d)
                ),
            ));
        }
    }
    let angle = Range::closed(0.0, 89.9);
    let angles = LinkAngles {
        irradiance_deg: angle.check(
            "irradiance_angle_deg",
            dto.irradiance_angle_deg.unwrap_or(0.0),
        )?,
        incidence_deg: angle.check(
            "incidence_angle_deg",
            dto.incidence_angle_deg.unwrap_or(0.0),
        )?,
        foreshortened: dto.led_foreshortening.unwrap_or(false),
    };
    // Light arriving at psi images f tan(psi) from the principal point: it must land on the
    // sensor, whose farthest pixel is its half-diagonal away.
    let off_centre_px = camera.focal_px() * angles.incidence_deg.to_radians().tan();
    let half_diagonal_px = 0.5 * f64::from(camera.width_px).hypot(f64::from(camera.height_px));
    if off_centre_px > half_diagonal_px {
        let widest_deg = (half_diagonal_px / camera.focal_px()).atan().to_degrees();
        return Err(SpecError::new(
            "incidence_angle_deg",
            format!(
                "images the LED {off_centre_px:.0} px from the principal point, off the sensor \
                 ({}x{} px: at most {half_diagonal_px:.0} px, an incidence of {widest_deg:.2} deg)",
                camera.width_px, camera.height_px
            ),
        ));
    }
    Ok(IlluminationSpec {
        camera,
        led,
        angles,
        distances_m,
        pixel_model: dto
            .pixel_model
            .as_ref()
            .map(parse_pixel_model)
            .transpose()?,
    })
}
