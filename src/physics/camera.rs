//! Pinhole camera (the paper's eqs. 9-10): intrinsics from focal length, pixel pitch and
//! resolution, posture rotations and projection.

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

/// Camera optics and sensor, in the units the names carry. Defaults: the paper's Photron
/// IDP-Express R2000 with a 35 mm f/16 lens (1024 x 512 px, 10 um pitch).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[schema(as = ResolvedCamera)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    pub focal_length_mm: f64,
    pub pixel_pitch_um: f64,
    pub width_px: u32,
    pub height_px: u32,
    pub f_number: f64,
}

impl Default for Camera {
    fn default() -> Self {
        Self {
            focal_length_mm: 35.0,
            pixel_pitch_um: 10.0,
            width_px: 1024,
            height_px: 512,
            f_number: 16.0,
        }
    }
}

impl Camera {
    /// Focal length in pixels: f / pixel pitch (3500 for the paper's camera).
    pub fn focal_px(&self) -> f64 {
        self.focal_length_mm * 1e-3 / (self.pixel_pitch_um * 1e-6)
    }

    /// Principal point (cx, cy) = ((W-1)/2, (H-1)/2): the centre of the pixel grid.
    pub fn principal_point_px(&self) -> (f64, f64) {
        (
            (self.width_px as f64 - 1.0) / 2.0,
            (self.height_px as f64 - 1.0) / 2.0,
        )
    }

    /// Intrinsic matrix K with the principal point (the paper's K = diag(f, f, 1) with the
    /// origin moved to the image centre).
    pub fn intrinsics(&self) -> Matrix3<f64> {
        let f = self.focal_px();
        let (cx, cy) = self.principal_point_px();
        Matrix3::new(f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0)
    }

    /// Projects a point given in the camera frame to (u, v) pixels. `None` behind the camera.
    pub fn project(&self, p_cam_m: &Vector3<f64>) -> Option<(f64, f64)> {
        if p_cam_m.z <= 0.0 {
            return None;
        }
        let f = self.focal_px();
        let (cx, cy) = self.principal_point_px();
        Some((
            cx + f * p_cam_m.x / p_cam_m.z,
            cy + f * p_cam_m.y / p_cam_m.z,
        ))
    }

    pub fn contains(&self, u_px: f64, v_px: f64) -> bool {
        (-0.5..self.width_px as f64 - 0.5).contains(&u_px)
            && (-0.5..self.height_px as f64 - 0.5).contains(&v_px)
    }

    /// Entrance pupil area pi (f / 2N)^2 in m^2.
    pub fn pupil_area_m2(&self) -> f64 {
        let radius_m = self.focal_length_mm * 1e-3 / (2.0 * self.f_number);
        std::f64::consts::PI * radius_m * radius_m
    }
}

/// Camera posture R = Rx(alpha) Ry(beta) Rz(gamma) (the paper's eq. 10): alpha = pitch about
/// x, beta = yaw about y, gamma = roll about z, radians. A world point X is seen at R X.
pub fn posture(pitch_rad: f64, yaw_rad: f64, roll_rad: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::x_axis(), pitch_rad)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), yaw_rad)
        * Rotation3::from_axis_angle(&Vector3::z_axis(), roll_rad)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_camera_has_3500_px_focal_length() {
        assert!((Camera::default().focal_px() - 3500.0).abs() < 1e-9);
    }

    #[test]
    fn image_axes_follow_the_convention() {
        let cam = Camera::default();
        let (cx, cy) = cam.principal_point_px();
        assert_eq!((cx, cy), (511.5, 255.5));
        // On the axis: the principal point. Right of the axis (x > 0): u grows. Below (y > 0): v grows.
        assert_eq!(cam.project(&Vector3::new(0.0, 0.0, 10.0)), Some((cx, cy)));
        let (u, v) = cam.project(&Vector3::new(1.0, 0.5, 10.0)).unwrap();
        assert!((u - (cx + 350.0)).abs() < 1e-9 && (v - (cy + 175.0)).abs() < 1e-9);
        assert_eq!(cam.project(&Vector3::new(0.0, 0.0, -1.0)), None);
    }

    #[test]
    fn posture_composes_in_the_papers_order() {
        let (a, b, g) = (0.1, -0.2, 0.3);
        let r = posture(a, b, g).into_inner();
        let (ca, sa, cb, sb, cg, sg) = (a.cos(), a.sin(), b.cos(), b.sin(), g.cos(), g.sin());
        let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, ca, -sa, 0.0, sa, ca);
        let ry = Matrix3::new(cb, 0.0, sb, 0.0, 1.0, 0.0, -sb, 0.0, cb);
        let rz = Matrix3::new(cg, -sg, 0.0, sg, cg, 0.0, 0.0, 0.0, 1.0);
        assert!((r - rx * ry * rz).norm() < 1e-12);
    }

    #[test]
    fn small_pitch_moves_the_image_up_and_yaw_moves_it_right() {
        let cam = Camera::default();
        let p = Vector3::new(0.0, 0.0, 50.0);
        let (_, v) = cam.project(&(posture(1e-3, 0.0, 0.0) * p)).unwrap();
        assert!(
            (v - (255.5 - 3.5)).abs() < 1e-3,
            "pitch +1 mrad moves v by -f*1e-3, got {v}"
        );
        let (u, _) = cam.project(&(posture(0.0, 1e-3, 0.0) * p)).unwrap();
        assert!(
            (u - (511.5 + 3.5)).abs() < 1e-3,
            "yaw +1 mrad moves u by +f*1e-3, got {u}"
        );
    }
}
