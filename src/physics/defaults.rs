//! Default scenarios per link, with the vibration calibrated to the paper's simulated variances.
//!
//! The paper's Tables I-II (camera and vibration parameters) are not legible, so the defaults
//! were obtained with occsim's own `calibrate` job (`examples/calibrate_*.json`), against the
//! paper's simulated variances at 30 km/h (Figs. 7-9), 5000 frames at 1000 fps, seed 1:
//!
//! 1. v2i: the headlight car's body translation (x, y) on the template of
//!    [`super::vibration::translation_template`]; the camera on its pole is still.
//! 2. i2v: the camera's car has the same body translation (the paper: the camera's motion in
//!    i2v equals the transmitter's in v2i); the dashboard camera's posture (pitch, yaw) on the
//!    rotation template is calibrated on top of it.
//! 3. v2v: both cars have that body translation; the rear camera's posture is calibrated on top.
//!
//! `tests/defaults.rs` re-runs those calibrations and checks they reproduce these numbers.

use super::camera::Camera;
use super::scenario::{Link, Scenario, Transmitter};
use super::vibration::{rotation_template, translation_template, Vibration};

/// Calibrated road coefficients (modes follow from the template), from `examples/calibrate_*.json`.
pub mod calibrated {
    /// Car body translation, mm per sqrt(m) (v2i calibration).
    pub const BODY_X_MM_PER_SQRT_M: f64 = 2.17525;
    pub const BODY_Y_MM_PER_SQRT_M: f64 = 4.07696;
    /// Dashboard camera posture, mrad per sqrt(m) (i2v calibration).
    pub const I2V_PITCH_MRAD_PER_SQRT_M: f64 = 0.67341;
    pub const I2V_YAW_MRAD_PER_SQRT_M: f64 = 0.59623;
    /// Rear camera posture, mrad per sqrt(m) (v2v calibration).
    pub const V2V_PITCH_MRAD_PER_SQRT_M: f64 = 0.24386;
    pub const V2V_YAW_MRAD_PER_SQRT_M: f64 = 0.20387;
}

/// The paper's simulated variances at 30 km/h (Figs. 7-9): (var du, var dv) in px^2.
pub fn paper_simulated_variances_px2(link: Link) -> (f64, f64) {
    match link {
        Link::I2v => (4.57e-2, 5.97e-2),
        Link::V2i => (5.47e-4, 1.93e-3),
        Link::V2v => (6.23e-3, 1.23e-2),
    }
}

pub const DEFAULT_SPEED_KMH: f64 = 30.0;
pub const DEFAULT_FPS: f64 = 1000.0;
pub const DEFAULT_FRAMES: u32 = 5000;
pub const DEFAULT_SEED: u64 = 1;

/// Initial distance (i2v, v2i) or spacing (v2v): 60 m leaves 18 m at the end of a 5 s record
/// at 30 km/h; the paper's v2v spacing was about 30 m.
pub fn distance_m(link: Link) -> f64 {
    match link {
        Link::I2v | Link::V2i => 60.0,
        Link::V2v => 30.0,
    }
}

/// The paper's traffic light for i2v (32 x 32 LEDs at 15 mm pitch, 26 deg half-value angle),
/// a headlight pair for v2i and v2v.
pub fn transmitter(link: Link) -> Transmitter {
    match link {
        Link::I2v => Transmitter::Array {
            rows: 32,
            cols: 32,
            pitch_mm: 15.0,
            diameter_mm: 5.0,
            half_angle_deg: 26.0,
        },
        Link::V2i | Link::V2v => Transmitter::Headlight {
            spacing_m: 1.4,
            diameter_mm: 60.0,
            half_angle_deg: 20.0,
        },
    }
}

/// Body translation of a car: the v2i calibration.
pub fn car_body() -> (
    super::vibration::TranslationAxis,
    super::vibration::TranslationAxis,
) {
    (
        translation_template(calibrated::BODY_X_MM_PER_SQRT_M),
        translation_template(calibrated::BODY_Y_MM_PER_SQRT_M),
    )
}

pub fn vibration(link: Link) -> Vibration {
    use calibrated::*;
    let mut vib = Vibration::default();
    let (x, y) = car_body();
    match link {
        Link::V2i => {
            vib.transmitter.x = x;
            vib.transmitter.y = y;
        }
        Link::I2v => {
            vib.camera.x = x;
            vib.camera.y = y;
            vib.camera.pitch = rotation_template(I2V_PITCH_MRAD_PER_SQRT_M);
            vib.camera.yaw = rotation_template(I2V_YAW_MRAD_PER_SQRT_M);
        }
        Link::V2v => {
            vib.camera.x = x.clone();
            vib.camera.y = y.clone();
            vib.transmitter.x = x;
            vib.transmitter.y = y;
            vib.camera.pitch = rotation_template(V2V_PITCH_MRAD_PER_SQRT_M);
            vib.camera.yaw = rotation_template(V2V_YAW_MRAD_PER_SQRT_M);
        }
    }
    vib
}

pub fn scenario(link: Link) -> Scenario {
    Scenario {
        link,
        speed_kmh: DEFAULT_SPEED_KMH,
        fps: DEFAULT_FPS,
        frames: DEFAULT_FRAMES,
        seed: DEFAULT_SEED,
        distance_m: distance_m(link),
        led_offset_m: [0.0, 0.0],
        camera: Camera::default(),
        transmitter: transmitter(link),
        vibration: vibration(link),
        speed_profile_mps: None,
    }
}
