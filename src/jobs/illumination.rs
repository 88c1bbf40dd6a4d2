//! `illumination`: the pixel illumination model over a list of distances.

use serde::Serialize;

use crate::physics::camera::Camera;
use crate::physics::illumination::{
    crossover_distance_at_m, lambertian_order, pixel_illumination, PixelIllumination,
};
use crate::physics::pixel_aperture::PixelModel;
use crate::spec::IlluminationSpec;

#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
#[schema(as = IlluminationRow)]
pub struct Row {
    pub distance_m: f64,
    pub projected_area_px: f64,
    pub dc_gain_total: f64,
    pub dc_gain_pixel: f64,
    pub normalized_peak: f64,
    pub magnification: f64,
    /// With `pixel_model`: the brightest pixel's mean and sd over spot positions, relative to
    /// the signal plateau (`physics::pixel_aperture`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub extended_peak_mean: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub extended_peak_sd: Option<f64>,
}

impl From<PixelIllumination> for Row {
    fn from(p: PixelIllumination) -> Self {
        Self {
            distance_m: p.distance_m,
            projected_area_px: p.projected_area_px,
            dc_gain_total: p.dc_gain_total,
            dc_gain_pixel: p.dc_gain_pixel,
            normalized_peak: p.normalized_peak,
            magnification: p.magnification,
            extended_peak_mean: None,
            extended_peak_sd: None,
        }
    }
}

#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
#[schema(as = ResolvedLed)]
pub struct LedOut {
    pub diameter_mm: f64,
    pub half_angle_deg: f64,
}

#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct IlluminationResult {
    pub kind: &'static str,
    pub camera: Camera,
    pub led: LedOut,
    pub lambertian_order: f64,
    /// The link's angles (deg) and whether the LED's image is foreshortened at phi.
    pub irradiance_angle_deg: f64,
    pub incidence_angle_deg: f64,
    pub led_foreshortening: bool,
    /// Distance where the projected LED area is one pixel (S_I = 1), at the link's angles.
    pub crossover_distance_m: f64,
    /// The near-field DC gain at a pixel (eq. 25), independent of distance.
    pub plateau_dc_gain_pixel: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pixel_model: Option<PixelModel>,
    pub rows: Vec<Row>,
}

pub fn run(spec: &IlluminationSpec) -> IlluminationResult {
    let crossover = crossover_distance_at_m(&spec.camera, &spec.led, spec.angles);
    let plateau =
        pixel_illumination(&spec.camera, &spec.led, spec.angles, crossover * 0.5).dc_gain_pixel;
    IlluminationResult {
        kind: "illumination",
        camera: spec.camera,
        led: LedOut {
            diameter_mm: spec.led.diameter_mm,
            half_angle_deg: spec.led.half_angle_deg,
        },
        lambertian_order: lambertian_order(spec.led.half_angle_deg),
        irradiance_angle_deg: spec.angles.irradiance_deg,
        incidence_angle_deg: spec.angles.incidence_deg,
        led_foreshortening: spec.angles.foreshortened,
        crossover_distance_m: crossover,
        plateau_dc_gain_pixel: plateau,
        pixel_model: spec.pixel_model,
        rows: spec
            .distances_m
            .iter()
            .map(|&d| {
                let p = pixel_illumination(&spec.camera, &spec.led, spec.angles, d);
                let mut row = Row::from(p);
                if let Some(m) = &spec.pixel_model {
                    let (mean, sd) = m.peak_moments(p.projected_area_px, d);
                    row.extended_peak_mean = Some(mean);
                    row.extended_peak_sd = Some(sd);
                }
                row
            })
            .collect(),
    }
}
