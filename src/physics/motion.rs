//! Vehicle motion (the paper's eqs. 11-15): where the transmitter's image is in each frame.
//!
//! The world frame is the camera frame at t = 0 without vibration. At frame k the camera sits at
//! C_k (driving plus its vibration) with posture R_k, the transmitter at P_k; the transmitter is
//! seen at X_k = R_k (P_k - C_k) and imaged at u = cx + f X.x / X.z, v = cy + f X.y / X.z.
//! For i2v and v2i the distance shrinks as d - v t (the camera's motion in i2v equals the
//! transmitter's in v2i, eqs. 14-15), or by the distance driven at a measured speed (an audit's
//! `speed_kmh` column); for v2v both drive at the same speed and the spacing stays d.

use nalgebra::{Rotation3, Vector3};

use super::camera::posture;
use super::scenario::Scenario;
use super::vibration::{Dof, VibrationSeries};

/// Closer than this the pinhole model (and the vehicle) stops making sense.
pub const MIN_DEPTH_M: f64 = 1.0;

/// Where the transmitter is relative to the camera in one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Camera posture R.
    pub rotation: Rotation3<f64>,
    /// Transmitter reference point minus camera position, world axes, metres.
    pub relative_m: Vector3<f64>,
}

impl Pose {
    /// A point of the transmitter, given by its offset from the reference point (world axes),
    /// in the camera frame.
    pub fn to_camera(&self, offset_m: Vector3<f64>) -> Vector3<f64> {
        self.rotation * (self.relative_m + offset_m)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum MotionError {
    #[error("the transmitter comes within {MIN_DEPTH_M} m of the camera at frame {frame} (t = {time_s:.3} s)")]
    Reached { frame: usize, time_s: f64 },
    #[error(
        "the transmitter leaves the image at frame {frame} (u = {} px, v = {} px)",
        image_px(*.u_px),
        image_px(*.v_px)
    )]
    LeavesImage { frame: usize, u_px: f64, v_px: f64 },
}

/// An image coordinate for a message: a tenth of a pixel, or three digits and an exponent far
/// off the sensor (a pinhole at a near-zero depth throws the image billions of pixels away).
fn image_px(x: f64) -> String {
    if x.abs() < 1e7 {
        format!("{x:.1}")
    } else {
        format!("{x:.3e}")
    }
}

/// Nominal distance along the axis at time t, without vibration.
pub fn nominal_depth_m(s: &Scenario, t_s: f64) -> f64 {
    if !s.link.closes_distance() {
        return s.distance_m;
    }
    match s.speed_profile_mps.as_deref() {
        None => s.distance_m - s.speed_mps() * t_s,
        Some(_) => {
            // Frame k lies k / fps in; between frames the distance moves at that pair's speed.
            let at = (t_s * s.fps).max(0.0);
            let k = at.floor() as usize;
            let speed = s.speed();
            let before: f64 = (0..k).map(|j| speed.at_frame(j)).sum::<f64>() / s.fps;
            s.distance_m - before - speed.at_frame(k) * (at - k as f64) / s.fps
        }
    }
}

/// The nominal distance at every frame (the profile summed once, not per frame).
fn nominal_depths_m(s: &Scenario) -> Vec<f64> {
    let frames = s.frames as usize;
    if s.speed_profile_mps.is_none() || !s.link.closes_distance() {
        return (0..frames)
            .map(|k| nominal_depth_m(s, k as f64 / s.fps))
            .collect();
    }
    let speed = s.speed();
    let mut travelled_m = 0.0;
    (0..frames)
        .map(|k| {
            let z = s.distance_m - travelled_m;
            travelled_m += speed.at_frame(k) / s.fps;
            z
        })
        .collect()
}

/// The start distance an error asks for when a record of `travel_m` comes within
/// [`MIN_DEPTH_M`] of the light: rounded up to 0.1 m, so the number shown is enough.
pub fn distance_clear_of_m(travel_m: f64) -> f64 {
    ((travel_m + MIN_DEPTH_M) * 10.0).ceil() / 10.0
}

/// First frame at which the nominal motion comes within [`MIN_DEPTH_M`], if any.
pub fn frame_reaching_transmitter(s: &Scenario) -> Option<usize> {
    if s.speed_profile_mps.is_some() {
        return nominal_depths_m(s).iter().position(|&z| z <= MIN_DEPTH_M);
    }
    let last = nominal_depth_m(s, s.duration_s());
    if last > MIN_DEPTH_M {
        return None;
    }
    let t_reach = (s.distance_m - MIN_DEPTH_M) / s.speed_mps();
    Some((t_reach * s.fps).ceil().max(0.0) as usize)
}

/// First frame at which the nominal motion (no vibration) images the transmitter outside the
/// sensor, with that image position, if any. Without vibration the image moves along a ray from
/// the principal point (u - cx = f x / z, z only shrinking), so the record stays in the image
/// when its first and last frames do, and only then is a scan needed.
pub fn frame_leaving_image(s: &Scenario) -> Option<MotionError> {
    let [x0, y0] = s.led_offset_m;
    let outside = |z: f64| {
        let (u_px, v_px) = s.camera.project(&Vector3::new(x0, y0, z))?;
        (!s.camera.contains(u_px, v_px)).then_some((u_px, v_px))
    };
    let first_m = s.distance_m;
    let last_m = nominal_depth_m(s, s.duration_s());
    if first_m <= MIN_DEPTH_M || last_m <= MIN_DEPTH_M {
        return None; // the depth check's to report
    }
    if outside(first_m).is_none() && outside(last_m).is_none() {
        return None;
    }
    nominal_depths_m(s)
        .into_iter()
        .enumerate()
        .find_map(|(frame, z)| {
            outside(z).map(|(u_px, v_px)| MotionError::LeavesImage { frame, u_px, v_px })
        })
}

/// The pose of every frame, vibration included.
pub fn poses(s: &Scenario, vib: &VibrationSeries) -> Vec<Pose> {
    let [x0, y0] = s.led_offset_m;
    let (cam, tx) = (&vib.camera, &vib.transmitter);
    let at = |series: &[Vec<f64>; 5], dof: Dof, k: usize| series[dof as usize][k];
    nominal_depths_m(s)
        .into_iter()
        .enumerate()
        .map(|(k, z)| {
            let relative_m = Vector3::new(
                x0 + at(tx, Dof::X, k) - at(cam, Dof::X, k),
                y0 + at(tx, Dof::Y, k) - at(cam, Dof::Y, k),
                z,
            );
            let rotation = posture(
                at(cam, Dof::Pitch, k),
                at(cam, Dof::Yaw, k),
                at(cam, Dof::Roll, k),
            );
            Pose {
                rotation,
                relative_m,
            }
        })
        .collect()
}

/// Image position of the transmitter's reference point in every frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageTrack {
    pub u_px: Vec<f64>,
    pub v_px: Vec<f64>,
    pub depth_m: Vec<f64>,
}

/// Per-pair optical flow: du_k = u_(k+1) - u_k, px per frame (N frames give N-1 flows).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Flows {
    pub du: Vec<f64>,
    pub dv: Vec<f64>,
}

impl ImageTrack {
    pub fn flows(&self) -> Flows {
        let diff = |x: &[f64]| x.windows(2).map(|w| w[1] - w[0]).collect();
        Flows {
            du: diff(&self.u_px),
            dv: diff(&self.v_px),
        }
    }
}

/// Projects the reference point of every pose; fails where it is too close or outside the image.
pub fn image_track(s: &Scenario, poses: &[Pose]) -> Result<ImageTrack, MotionError> {
    let n = poses.len();
    let mut track = ImageTrack {
        u_px: Vec::with_capacity(n),
        v_px: Vec::with_capacity(n),
        depth_m: Vec::with_capacity(n),
    };
    for (k, pose) in poses.iter().enumerate() {
        let p = pose.to_camera(Vector3::zeros());
        if p.z < MIN_DEPTH_M {
            return Err(MotionError::Reached {
                frame: k,
                time_s: k as f64 / s.fps,
            });
        }
        let (u, v) = s.camera.project(&p).expect("depth checked above");
        if !s.camera.contains(u, v) {
            return Err(MotionError::LeavesImage {
                frame: k,
                u_px: u,
                v_px: v,
            });
        }
        track.u_px.push(u);
        track.v_px.push(v);
        track.depth_m.push(p.z);
    }
    Ok(track)
}

/// The analytic method: sample the vibration, move, project, difference.
pub fn analytic_flows(s: &Scenario) -> Result<(ImageTrack, Flows), MotionError> {
    let vib = s
        .vibration
        .sample(s.seed, s.frames as usize, s.fps, s.speed());
    let track = image_track(s, &poses(s, &vib))?;
    let flows = track.flows();
    Ok((track, flows))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::defaults;
    use crate::physics::scenario::Link;

    #[test]
    fn a_measured_speed_moves_the_distance_as_driven() {
        let mut s = defaults::scenario(Link::I2v);
        s.frames = 1001;
        let constant = nominal_depths_m(&s);
        // The nominal speed measured at every pair: the same distances.
        s.speed_profile_mps = Some(vec![s.speed_mps(); 1000].into());
        let measured = nominal_depths_m(&s);
        assert!(constant
            .iter()
            .zip(&measured)
            .all(|(a, b)| (a - b).abs() < 1e-9));
        // Twice the speed over the second half: 3/2 of the travel.
        let v = s.speed_mps();
        s.speed_profile_mps = Some(
            (0..1000)
                .map(|k| if k < 500 { v } else { 2.0 * v })
                .collect(),
        );
        let depths = nominal_depths_m(&s);
        let travelled = s.distance_m - depths[1000];
        assert!((travelled - 1.5 * v).abs() < 1e-9, "{travelled}");
        assert!((nominal_depth_m(&s, 0.75) - depths[750]).abs() < 1e-9);
        assert!((nominal_depth_m(&s, 0.7505) - (depths[750] - 2.0 * v * 0.0005)).abs() < 1e-9);
        // A profile that reaches the light is caught at the frame it does.
        // (2 d per second: within 1 m at frame 500 (1 - 1 / d)).
        s.speed_profile_mps = Some(vec![s.distance_m * 2.0; 1000].into());
        let expected = (500.0 * (1.0 - MIN_DEPTH_M / s.distance_m)).ceil() as usize;
        assert_eq!(frame_reaching_transmitter(&s), Some(expected));
    }

    /// The check at submit finds the frame the projection itself fails at, and nothing for a
    /// record that stays in the image.
    #[test]
    fn the_nominal_exit_frame_is_the_projections() {
        let mut s = defaults::scenario(Link::I2v);
        s.vibration = crate::physics::vibration::Vibration::default();
        s.frames = 5000;
        for (offset, exits) in [([0.5, 0.2], false), ([3.0, 0.0], true), ([0.0, -2.5], true)] {
            s.led_offset_m = offset;
            let projected = analytic_flows(&s).err();
            assert_eq!(frame_leaving_image(&s), projected, "{offset:?}");
            assert_eq!(projected.is_some(), exits, "{offset:?}: {projected:?}");
        }
        s.led_offset_m = [30.0, 0.0];
        assert!(matches!(
            frame_leaving_image(&s),
            Some(MotionError::LeavesImage { frame: 0, .. })
        ));
    }
}
