//! The scenario as submitted (every field but `link` optional) and its resolution into a
//! validated [`Scenario`] with the link's defaults.

use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::error::{from_value, join, Range, SpecError};
use crate::physics::camera::Camera;
use crate::physics::defaults;
use crate::physics::motion::{
    distance_clear_of_m, frame_leaving_image, frame_reaching_transmitter, MIN_DEPTH_M,
};
use crate::physics::scenario::{Link, Scenario, Transmitter};
use crate::physics::vibration::Vibration;

/// Documented limits of a scenario (also in docs/spec.md).
pub mod limits {
    use super::Range;
    pub const SPEED_KMH: Range = Range::open_closed(0.0, 300.0);
    pub const FPS: Range = Range::open_closed(0.0, 100_000.0);
    pub const FRAMES_MIN: u32 = 2;
    pub const FRAMES_MAX: u32 = 1_000_000;
    pub const DISTANCE_M: Range = Range::open_closed(1.0, 10_000.0);
    pub const OFFSET_M: Range = Range::closed(-1000.0, 1000.0);
    /// Phone lenses are a few mm; 0.1 mm leaves room below any camera made while keeping the
    /// illumination model's numbers from underflowing (near zero every image collapses to the
    /// principal point).
    pub const FOCAL_LENGTH_MM: Range = Range::closed(0.1, 5000.0);
    /// The smallest sensor pixels are about 0.5 um; 0.1 um leaves room below them, and away
    /// from the underflow near zero.
    pub const PIXEL_PITCH_UM: Range = Range::closed(0.1, 1000.0);
    pub const SIDE_PX_MIN: u32 = 2;
    pub const SIDE_PX_MAX: u32 = 16_384;
    pub const F_NUMBER: Range = Range::closed(0.5, 128.0);
    pub const LEDS_MAX: u32 = 256;
    /// LED sizes and pitches, from a 1 um micro-LED up.
    pub const LENGTH_MM: Range = Range::closed(0.001, 10_000.0);
    pub const SPACING_M: Range = Range::closed(0.0, 20.0);
    /// Below about 6e-7 deg cos rounds to 1 and the Lambertian order is infinite; no LED or
    /// laser diode is near 0.001 deg.
    pub const HALF_ANGLE_DEG: Range = Range::closed_open(0.001, 90.0);
    pub const FREQ_HZ: Range = Range::open_closed(0.0, 50_000.0);
    pub const AMPLITUDE: Range = Range::closed(-10_000.0, 10_000.0);
    pub const ROAD: Range = Range::closed(0.0, 10_000.0);
    pub const TIME_CONSTANT_S: Range = Range::open_closed(0.0, 10_000.0);
    pub const PHASE_DEG: Range = Range::closed(-360_000.0, 360_000.0);
    /// Under-damped resonances only (a band, not a relaxation).
    pub const DAMPING_RATIO: Range = Range::open(0.0, 1.0);
    /// Road spectrum slopes: ISO 8608 roads have w near 2; a suspension steepens the body's.
    pub const WAVINESS: Range = Range::closed(0.5, 6.0);
    /// Road amplitude ~ speed^exponent: 0.5 for a Brownian road, (w - 1) / 2 for an ISO 8608
    /// road of waviness w seen at a fixed frequency; the range spans w from -3 to 9 and more.
    pub const SPEED_EXPONENT: Range = Range::closed(-2.0, 4.0);
}

/// The camera (defaults: the paper's).
#[derive(Debug, Clone, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[schema(as = Camera)]
#[serde(deny_unknown_fields)]
pub struct CameraDto {
    pub focal_length_mm: Option<f64>,
    pub pixel_pitch_um: Option<f64>,
    pub width_px: Option<u32>,
    pub height_px: Option<u32>,
    pub f_number: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum TransmitterType {
    Array,
    Led,
    Headlight,
}

/// The transmitter (defaults: the link's).
#[derive(Debug, Clone, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[schema(as = Transmitter)]
#[serde(deny_unknown_fields)]
pub struct TransmitterDto {
    #[serde(rename = "type")]
    pub kind: Option<TransmitterType>,
    pub rows: Option<u32>,
    pub cols: Option<u32>,
    pub pitch_mm: Option<f64>,
    pub diameter_mm: Option<f64>,
    pub half_angle_deg: Option<f64>,
    pub spacing_m: Option<f64>,
}

/// A link scenario; every field but `link` has the link's calibrated default.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
#[schema(as = Scenario)]
#[serde(deny_unknown_fields)]
pub struct ScenarioDto {
    #[schema(schema_with = super::schema::link)]
    pub link: Link,
    pub speed_kmh: Option<f64>,
    pub fps: Option<f64>,
    pub frames: Option<u32>,
    pub seed: Option<u64>,
    pub distance_m: Option<f64>,
    pub led_offset_m: Option<[f64; 2]>,
    pub camera: Option<CameraDto>,
    pub transmitter: Option<TransmitterDto>,
    /// A JSON merge patch (RFC 7386) onto the link's calibrated default vibration.
    #[schema(value_type = Option<Object>)]
    pub vibration: Option<Value>,
}

impl CameraDto {
    pub fn resolve(&self, path: &str) -> Result<Camera, SpecError> {
        let d = Camera::default();
        let side = |name: &str, v: Option<u32>, default: u32| -> Result<u32, SpecError> {
            let v = v.unwrap_or(default);
            if (limits::SIDE_PX_MIN..=limits::SIDE_PX_MAX).contains(&v) {
                Ok(v)
            } else {
                Err(SpecError::new(
                    join(path, name),
                    format!(
                        "must be in [{}, {}], got {v}",
                        limits::SIDE_PX_MIN,
                        limits::SIDE_PX_MAX
                    ),
                ))
            }
        };
        Ok(Camera {
            focal_length_mm: limits::FOCAL_LENGTH_MM.check(
                &join(path, "focal_length_mm"),
                self.focal_length_mm.unwrap_or(d.focal_length_mm),
            )?,
            pixel_pitch_um: limits::PIXEL_PITCH_UM.check(
                &join(path, "pixel_pitch_um"),
                self.pixel_pitch_um.unwrap_or(d.pixel_pitch_um),
            )?,
            width_px: side("width_px", self.width_px, d.width_px)?,
            height_px: side("height_px", self.height_px, d.height_px)?,
            f_number: limits::F_NUMBER
                .check(&join(path, "f_number"), self.f_number.unwrap_or(d.f_number))?,
        })
    }
}

impl TransmitterDto {
    pub fn resolve(&self, path: &str, default: &Transmitter) -> Result<Transmitter, SpecError> {
        let default_type = match default {
            Transmitter::Array { .. } => TransmitterType::Array,
            Transmitter::Led { .. } => TransmitterType::Led,
            Transmitter::Headlight { .. } => TransmitterType::Headlight,
        };
        let kind = self.kind.unwrap_or(default_type);
        // Defaults of the chosen type: the link's own if it is that type, else the paper's values.
        let base = if kind == default_type {
            default.clone()
        } else {
            match kind {
                TransmitterType::Array => defaults::transmitter(Link::I2v),
                TransmitterType::Headlight => defaults::transmitter(Link::V2i),
                TransmitterType::Led => Transmitter::Led {
                    diameter_mm: 5.0,
                    half_angle_deg: 26.0,
                },
            }
        };
        let f = |name: &str| join(path, name);
        let not_for = |name: &str, given: bool| -> Result<(), SpecError> {
            if given {
                Err(SpecError::new(
                    f(name),
                    format!("is not a field of a transmitter of type {kind:?}").to_lowercase(),
                ))
            } else {
                Ok(())
            }
        };
        let count = |name: &str, v: Option<u32>, d: u32| -> Result<u32, SpecError> {
            let v = v.unwrap_or(d);
            if (1..=limits::LEDS_MAX).contains(&v) {
                Ok(v)
            } else {
                Err(SpecError::new(
                    f(name),
                    format!("must be in [1, {}], got {v}", limits::LEDS_MAX),
                ))
            }
        };
        let half_angle = |d: f64| {
            limits::HALF_ANGLE_DEG.check(&f("half_angle_deg"), self.half_angle_deg.unwrap_or(d))
        };
        let diameter =
            |d: f64| limits::LENGTH_MM.check(&f("diameter_mm"), self.diameter_mm.unwrap_or(d));
        Ok(match base {
            Transmitter::Array {
                rows,
                cols,
                pitch_mm,
                diameter_mm,
                half_angle_deg,
            } => {
                not_for("spacing_m", self.spacing_m.is_some())?;
                let pitch =
                    limits::LENGTH_MM.check(&f("pitch_mm"), self.pitch_mm.unwrap_or(pitch_mm))?;
                let diameter_mm = diameter(diameter_mm)?;
                if diameter_mm > pitch {
                    return Err(SpecError::new(
                        f("diameter_mm"),
                        format!("LEDs of {diameter_mm} mm overlap at a pitch of {pitch} mm; must be <= pitch_mm"),
                    ));
                }
                Transmitter::Array {
                    rows: count("rows", self.rows, rows)?,
                    cols: count("cols", self.cols, cols)?,
                    pitch_mm: pitch,
                    diameter_mm,
                    half_angle_deg: half_angle(half_angle_deg)?,
                }
            }
            Transmitter::Led {
                diameter_mm,
                half_angle_deg,
            } => {
                for (name, given) in [
                    ("rows", self.rows.is_some()),
                    ("cols", self.cols.is_some()),
                    ("pitch_mm", self.pitch_mm.is_some()),
                    ("spacing_m", self.spacing_m.is_some()),
                ] {
                    not_for(name, given)?;
                }
                Transmitter::Led {
                    diameter_mm: diameter(diameter_mm)?,
                    half_angle_deg: half_angle(half_angle_deg)?,
                }
            }
            Transmitter::Headlight {
                spacing_m,
                diameter_mm,
                half_angle_deg,
            } => {
                for (name, given) in [
                    ("rows", self.rows.is_some()),
                    ("cols", self.cols.is_some()),
                    ("pitch_mm", self.pitch_mm.is_some()),
                ] {
                    not_for(name, given)?;
                }
                Transmitter::Headlight {
                    spacing_m: limits::SPACING_M
                        .check(&f("spacing_m"), self.spacing_m.unwrap_or(spacing_m))?,
                    diameter_mm: diameter(diameter_mm)?,
                    half_angle_deg: half_angle(half_angle_deg)?,
                }
            }
        })
    }
}

/// Whether a scenario object states field `key`: present and not `null` (a `null` reads as
/// the default, as if absent).
pub fn states(scenario: &Value, key: &str) -> bool {
    scenario.get(key).is_some_and(|v| !v.is_null())
}

/// RFC 7386 merge patch: objects merge key by key, `null` deletes, anything else replaces.
pub fn merge_patch(target: &mut Value, patch: &Value) {
    match (target, patch) {
        (Value::Object(t), Value::Object(p)) => {
            for (k, v) in p {
                if v.is_null() {
                    t.remove(k);
                } else {
                    merge_patch(t.entry(k.clone()).or_insert(Value::Null), v);
                }
            }
        }
        (t, p) => *t = p.clone(),
    }
}

fn resolve_vibration(
    path: &str,
    link: Link,
    patch: Option<&Value>,
    fps: f64,
) -> Result<Vibration, SpecError> {
    let vib = match patch {
        None => defaults::vibration(link),
        Some(p) => {
            if !p.is_object() {
                return Err(SpecError::new(
                    path,
                    "must be an object (a merge patch onto the link's default vibration)",
                ));
            }
            let mut v =
                serde_json::to_value(defaults::vibration(link)).expect("vibration serialises");
            merge_patch(&mut v, p);
            from_value::<Vibration>(&v, path)?
        }
    };
    validate_vibration(path, link, &vib, fps).map_err(|e| {
        // A default mode the user never wrote is above Nyquist: the frame rate is the cause.
        let given = patch.is_some_and(|p| {
            e.field
                .strip_prefix(path)
                .is_some_and(|rest| mentions(p, rest))
        });
        if given {
            e
        } else {
            let fps_field = path
                .strip_suffix("vibration")
                .map_or_else(|| "fps".to_string(), |base| format!("{base}fps"));
            SpecError::new(
                fps_field,
                format!(
                    "is {} Hz, too slow for the link's default vibration ({} {}); give a \
                     higher fps, or a vibration without that mode",
                    super::error::number(fps),
                    e.field,
                    e.message
                ),
            )
        }
    })?;
    Ok(vib)
}

/// Does the merge patch `p` write the path `rest` (".camera.x.modes[0].freq_hz")? An array is
/// written whole by a merge patch, so a path through an array the patch sets counts.
fn mentions(p: &Value, rest: &str) -> bool {
    let mut v = p;
    for part in rest.split('.').filter(|s| !s.is_empty()) {
        let key = part.split('[').next().unwrap_or(part);
        match v.get(key) {
            Some(next) if next.is_array() => return true,
            Some(next) => v = next,
            None => return false,
        }
    }
    true
}

fn validate_vibration(path: &str, link: Link, vib: &Vibration, fps: f64) -> Result<(), SpecError> {
    use crate::physics::vibration::{Dof, Vehicle};
    for vehicle in [Vehicle::Camera, Vehicle::Transmitter] {
        let vp = join(
            path,
            if vehicle == Vehicle::Camera {
                "camera"
            } else {
                "transmitter"
            },
        );
        let v = vib.vehicle(vehicle);
        for dof in Dof::ALL {
            let ap = join(&vp, dof.name());
            let params = v.params(dof);
            let (modes, road, tau) = (&params.modes, params.road, params.road_time_constant_s);
            let (amp_name, road_name) = (params.amplitude_field, params.road_field);
            if modes.len() > 64 {
                return Err(SpecError::new(
                    join(&ap, "modes"),
                    format!("at most 64 modes, got {}", modes.len()),
                ));
            }
            for (i, (freq, amp, phase)) in modes.iter().enumerate() {
                let mp = format!("{ap}.modes[{i}]");
                limits::FREQ_HZ.check(&join(&mp, "freq_hz"), *freq)?;
                if *freq >= fps / 2.0 {
                    return Err(SpecError::new(
                        join(&mp, "freq_hz"),
                        format!(
                            "must be below the Nyquist frequency fps/2 = {} Hz, got {freq}",
                            super::error::number(fps / 2.0)
                        ),
                    ));
                }
                limits::AMPLITUDE.check(&join(&mp, amp_name), *amp)?;
                if let Some(p) = phase {
                    limits::PHASE_DEG.check(&join(&mp, "phase_deg"), *p)?;
                }
            }
            limits::ROAD.check(&join(&ap, road_name), road)?;
            limits::TIME_CONSTANT_S.check(&join(&ap, "road_time_constant_s"), tau)?;
            if let Some((rate_hz, amp)) = params.impulses {
                let ip = join(&ap, "impulses");
                Range::closed(0.0, fps / 2.0).check(&join(&ip, "rate_hz"), rate_hz)?;
                limits::AMPLITUDE.check(&join(&ip, amp_name), amp)?;
            }
            if let Some(w) = params.road_waviness {
                limits::WAVINESS.check(&join(&ap, "road_waviness"), w)?;
            }
            if let Some(q) = params.road_speed_exponent {
                limits::SPEED_EXPONENT.check(&join(&ap, "road_speed_exponent"), q)?;
            }
            if let Some((freq, zeta, rms)) = params.resonance {
                let rp = join(&ap, "resonance");
                limits::FREQ_HZ.check(&join(&rp, "freq_hz"), freq)?;
                if freq >= fps / 2.0 {
                    return Err(SpecError::new(
                        join(&rp, "freq_hz"),
                        format!(
                            "must be below the Nyquist frequency fps/2 = {} Hz, got {freq}",
                            super::error::number(fps / 2.0)
                        ),
                    ));
                }
                limits::DAMPING_RATIO.check(&join(&rp, "damping_ratio"), zeta)?;
                limits::ROAD.check(&join(&rp, params.rms_field), rms)?;
            }
            // What the model cannot carry is refused, not silently dropped.
            let road_driven = if road != 0.0 {
                Some(road_name)
            } else if params.impulses.is_some_and(|(r, a)| r > 0.0 && a != 0.0) {
                Some("impulses")
            } else if params.resonance.is_some_and(|r| r.2 != 0.0) {
                Some("resonance")
            } else {
                None
            };
            let moving = if modes.iter().any(|m| m.1 != 0.0) {
                Some("modes")
            } else {
                road_driven
            };
            let posture = !matches!(dof, Dof::X | Dof::Y);
            if let Some(field) = moving.filter(|_| vehicle == Vehicle::Transmitter && posture) {
                return Err(SpecError::new(
                    join(&ap, field),
                    "a transmitter's posture does not move its image: occsim takes the light as \
                     a point at the vehicle's reference, which turning does not move; give the \
                     transmitter's motion as x and y",
                ));
            }
            // A roadside mount (the i2v traffic light, the v2i camera) is not driven over the
            // road: a road term sampled at the vehicle's speed would move it with the car.
            let fixed = matches!(
                (link, vehicle),
                (Link::I2v, Vehicle::Transmitter) | (Link::V2i, Vehicle::Camera)
            );
            if let Some(field) = road_driven.filter(|_| fixed) {
                return Err(SpecError::new(
                    join(&ap, field),
                    format!(
                        "the {} of the {} link stands by the road: a road term, driven at the \
                         vehicle's speed, does not move it; give a mount's sway as modes",
                        if vehicle == Vehicle::Camera {
                            "camera"
                        } else {
                            "transmitter"
                        },
                        link.name()
                    ),
                ));
            }
        }
    }
    Ok(())
}

impl ScenarioDto {
    /// Applies the link's defaults and checks every field and the motion's geometry
    /// ([`check_geometry`]); `path` prefixes field names.
    pub fn resolve(&self, path: &str) -> Result<Scenario, SpecError> {
        let s = self.resolve_fields(path)?;
        check_geometry(&s, path)?;
        Ok(s)
    }

    /// As [`Self::resolve`] without the geometry: for a job whose measured record sets the
    /// frames (and speed) the motion runs for, which checks it then.
    pub fn resolve_fields(&self, path: &str) -> Result<Scenario, SpecError> {
        let f = |name: &str| join(path, name);
        let link = self.link;
        let speed_kmh = limits::SPEED_KMH.check(
            &f("speed_kmh"),
            self.speed_kmh.unwrap_or(defaults::DEFAULT_SPEED_KMH),
        )?;
        let fps = limits::FPS.check(&f("fps"), self.fps.unwrap_or(defaults::DEFAULT_FPS))?;
        let frames = self.frames.unwrap_or(defaults::DEFAULT_FRAMES);
        if !(limits::FRAMES_MIN..=limits::FRAMES_MAX).contains(&frames) {
            return Err(SpecError::new(
                f("frames"),
                format!(
                    "must be in [{}, {}], got {frames}",
                    limits::FRAMES_MIN,
                    limits::FRAMES_MAX
                ),
            ));
        }
        let distance_m = limits::DISTANCE_M.check(
            &f("distance_m"),
            self.distance_m.unwrap_or(defaults::distance_m(link)),
        )?;
        let led_offset_m = self.led_offset_m.unwrap_or([0.0, 0.0]);
        for (i, x) in led_offset_m.iter().enumerate() {
            limits::OFFSET_M.check(&format!("{}[{i}]", f("led_offset_m")), *x)?;
        }
        let camera = self
            .camera
            .clone()
            .unwrap_or_default()
            .resolve(&f("camera"))?;
        let transmitter = self
            .transmitter
            .clone()
            .unwrap_or_default()
            .resolve(&f("transmitter"), &defaults::transmitter(link))?;
        let vibration = resolve_vibration(&f("vibration"), link, self.vibration.as_ref(), fps)?;
        let s = Scenario {
            link,
            speed_kmh,
            fps,
            frames,
            seed: self.seed.unwrap_or(defaults::DEFAULT_SEED),
            distance_m,
            led_offset_m,
            camera,
            transmitter,
            vibration,
            speed_profile_mps: None,
        };
        Ok(s)
    }
}

/// The motion without vibration stays more than [`MIN_DEPTH_M`] from the transmitter and keeps
/// its image on the sensor; else an error naming `distance_m` or `led_offset_m` under `path`.
pub fn check_geometry(s: &Scenario, path: &str) -> Result<(), SpecError> {
    let f = |name: &str| join(path, name);
    let fps = s.fps;
    if let Some(frame) = frame_reaching_transmitter(s) {
        let travel_m = s.speed_mps() * s.duration_s();
        let clear_m = distance_clear_of_m(travel_m);
        // Only a distance the range allows is suggested.
        let fix = if clear_m <= limits::DISTANCE_M.hi {
            format!("make distance_m greater than {clear_m:.1}, or lower speed_kmh or frames")
        } else {
            format!(
                "lower speed_kmh or frames (distance_m is at most {})",
                limits::DISTANCE_M.hi
            )
        };
        return Err(SpecError::new(
                f("distance_m"),
                format!(
                    "the vehicle comes within {MIN_DEPTH_M} m of the transmitter at frame {frame} (t = {:.3} s): \
                     {} frames at {} km/h cover {travel_m:.1} m; {fix}",
                    frame as f64 / fps,
                    s.frames,
                    s.speed_kmh,
                ),
            ));
    }
    // Caught here, not when the job runs: the service answers 422 instead of queueing a
    // job that must fail. (Vibration carrying it out is found only by simulating.)
    if let Some(leaves) = frame_leaving_image(s) {
        return Err(SpecError::new(
            f("led_offset_m"),
            format!(
                "{leaves} without vibration; move the transmitter nearer the axis, \
                     shorten the record or use a wider image"
            ),
        ));
    }
    Ok(())
}

/// Parses and resolves a scenario from JSON.
pub fn parse_scenario(value: &Value, path: &str) -> Result<Scenario, SpecError> {
    from_value::<ScenarioDto>(value, path)?.resolve(path)
}

/// Parses and resolves a scenario from JSON without its geometry ([`ScenarioDto::resolve_fields`]).
pub fn parse_scenario_fields(value: &Value, path: &str) -> Result<Scenario, SpecError> {
    from_value::<ScenarioDto>(value, path)?.resolve_fields(path)
}
