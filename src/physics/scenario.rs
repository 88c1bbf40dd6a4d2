//! The resolved scenario: every field set (defaults applied, values validated by `spec`).

use serde::{Deserialize, Serialize};

use std::sync::Arc;

use super::camera::Camera;
use super::vibration::{Speed, Vibration};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Link {
    /// Infrastructure to vehicle: LED fixed (traffic light), camera on the moving car.
    I2v,
    /// Vehicle to infrastructure: LED on the car (headlight), camera fixed by the road.
    V2i,
    /// Vehicle to vehicle: both move at the same speed, constant spacing.
    V2v,
}

impl Link {
    pub const ALL: [Link; 3] = [Link::I2v, Link::V2i, Link::V2v];

    pub fn name(self) -> &'static str {
        match self {
            Link::I2v => "i2v",
            Link::V2i => "v2i",
            Link::V2v => "v2v",
        }
    }

    /// Does the distance between camera and transmitter shrink as the vehicle drives?
    pub fn closes_distance(self) -> bool {
        !matches!(self, Link::V2v)
    }
}

/// The light source. Its reference point (the array centre, the middle between two
/// headlights, the LED) sits at `led_offset_m` off the axis at `distance_m`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[schema(as = ResolvedTransmitter)]
#[serde(tag = "type", rename_all = "lowercase", deny_unknown_fields)]
pub enum Transmitter {
    /// An LED array such as the paper's traffic light (32 x 32 LEDs, 15 mm pitch).
    Array {
        rows: u32,
        cols: u32,
        pitch_mm: f64,
        diameter_mm: f64,
        half_angle_deg: f64,
    },
    /// A single LED.
    Led {
        diameter_mm: f64,
        half_angle_deg: f64,
    },
    /// A pair of headlights `spacing_m` apart, centred on the reference point.
    Headlight {
        spacing_m: f64,
        diameter_mm: f64,
        half_angle_deg: f64,
    },
}

impl Transmitter {
    pub fn half_angle_deg(&self) -> f64 {
        match *self {
            Transmitter::Array { half_angle_deg, .. }
            | Transmitter::Led { half_angle_deg, .. }
            | Transmitter::Headlight { half_angle_deg, .. } => half_angle_deg,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[schema(as = ResolvedScenario)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub link: Link,
    pub speed_kmh: f64,
    pub fps: f64,
    pub frames: u32,
    pub seed: u64,
    /// Initial distance along the optical axis (i2v, v2i) or the constant spacing (v2v).
    pub distance_m: f64,
    /// Transmitter offset from the optical axis at t = 0, camera frame (x right, y down).
    pub led_offset_m: [f64; 2],
    pub camera: Camera,
    pub transmitter: Transmitter,
    pub vibration: Vibration,
    /// Measured speeds (m/s), one per frame pair, where the speed varies along the record (an
    /// audit's `speed_kmh` column); None: `speed_kmh` throughout. Set by an audit, never by a
    /// spec, and not serialised.
    #[serde(skip)]
    pub speed_profile_mps: Option<Arc<[f64]>>,
}

impl Scenario {
    pub fn speed_mps(&self) -> f64 {
        self.speed_kmh / 3.6
    }

    /// The speed over the record: `speed_kmh`, or the measured profile against it.
    pub fn speed(&self) -> Speed<'_> {
        Speed {
            nominal_mps: self.speed_mps(),
            per_pair_mps: self.speed_profile_mps.as_deref(),
        }
    }

    pub fn duration_s(&self) -> f64 {
        (self.frames as f64 - 1.0) / self.fps
    }
}
