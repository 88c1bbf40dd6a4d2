//! `illumination`: the pixel illumination model over a list of distances.

use serde::Serialize;

use crate::physics::camera::Camera;
use crate::physics::illumination::{
    crossover_distance_m, lambertian_order, pixel_illumination, PixelIllumination,
};
use crate::spec::IlluminationSpec;

#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub distance_m: f64,
    pub projected_area_px: f64,
    pub dc_gain_total: f64,
    pub dc_gain_pixel: f64,
    pub normalized_peak: f64,
    pub magnification: f64,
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
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct LedOut {
    pub diameter_mm: f64,
    pub half_angle_deg: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct IlluminationResult {
    pub kind: &'static str,
    pub camera: Camera,
    pub led: LedOut,
    pub lambertian_order: f64,
    /// Distance where the projected LED area is one pixel (S_I = 1).
    pub crossover_distance_m: f64,
    /// The near-field DC gain at a pixel (eq. 25), independent of distance.
    pub plateau_dc_gain_pixel: f64,
    pub rows: Vec<Row>,
}

pub fn run(spec: &IlluminationSpec) -> IlluminationResult {
    let crossover = crossover_distance_m(&spec.camera, &spec.led);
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
        crossover_distance_m: crossover,
        plateau_dc_gain_pixel: plateau,
        rows: spec
            .distances_m
            .iter()
            .map(|&d| pixel_illumination(&spec.camera, &spec.led, spec.angles, d).into())
            .collect(),
    }
}
