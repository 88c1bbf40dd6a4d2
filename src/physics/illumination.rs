//! Pixel illumination (the paper's Section V, eqs. 18-26): thin lens, Lambertian LED, total DC
//! gain, projected LED area in pixels and the DC gain at the brightest pixel.

use std::f64::consts::PI;

use super::camera::Camera;

/// Lambertian order m = -ln 2 / ln cos(phi_1/2) (6.49 for a 26 deg half-value angle).
pub fn lambertian_order(half_angle_deg: f64) -> f64 {
    -std::f64::consts::LN_2 / half_angle_deg.to_radians().cos().ln()
}

/// Radiant intensity pattern R0(phi) = (m+1)/(2 pi) cos^m(phi), per steradian.
pub fn lambertian_intensity(order: f64, irradiance_angle_deg: f64) -> f64 {
    (order + 1.0) / (2.0 * PI) * irradiance_angle_deg.to_radians().cos().powf(order)
}

/// Thin lens (eq. 18): image distance d' = 1 / (1/f - 1/d), metres.
pub fn image_distance_m(focal_length_m: f64, object_distance_m: f64) -> f64 {
    1.0 / (1.0 / focal_length_m - 1.0 / object_distance_m)
}

/// Lens magnification M = d'/d (eq. 20); the paper approximates it by f/d for d >> f.
pub fn magnification(focal_length_m: f64, object_distance_m: f64) -> f64 {
    image_distance_m(focal_length_m, object_distance_m) / object_distance_m
}

/// One LED as the illumination model sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Led {
    pub diameter_mm: f64,
    pub half_angle_deg: f64,
}

impl Led {
    pub fn area_m2(&self) -> f64 {
        let r = self.diameter_mm * 1e-3 / 2.0;
        PI * r * r
    }
}

/// Angles of the link: irradiance angle at the LED (phi) and incidence at the lens (psi).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LinkAngles {
    pub irradiance_deg: f64,
    pub incidence_deg: f64,
    /// The LED is a flat emitter (a traffic light's face, a lamp's lens) seen at phi, so its
    /// image shrinks to S cos phi. False: the paper's S_I, the LED's full area at every phi.
    pub foreshortened: bool,
}

impl LinkAngles {
    /// The share of the LED's area its image shows: cos phi when foreshortened, else 1.
    pub fn area_factor(&self) -> f64 {
        if self.foreshortened {
            self.irradiance_deg.to_radians().cos()
        } else {
            1.0
        }
    }
}

/// The model evaluated at one distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelIllumination {
    pub distance_m: f64,
    /// S_I = f^2 S / (sigma^2 d^2) (eq. 24), pixels, with the paper's M ~ f/d (times cos phi
    /// for a foreshortened LED).
    pub projected_area_px: f64,
    /// H_t(0) = R0(phi) A_p cos(psi) / d^2 (eq. 23; eq. 22 is the Lambertian order m).
    pub dc_gain_total: f64,
    /// H_p(0) = H_t / S_I where S_I > 1 (eq. 25), else H_t (eq. 26).
    pub dc_gain_pixel: f64,
    /// H_p relative to its near-field plateau: min(1, S_I).
    pub normalized_peak: f64,
    pub magnification: f64,
}

/// Distance at which S_I = 1: d = (f / sigma) sqrt(S), on the LED's axis.
pub fn crossover_distance_m(camera: &Camera, led: &Led) -> f64 {
    camera.focal_px() * led.area_m2().sqrt()
}

/// The same at the link's angles: sqrt(cos phi) nearer for a foreshortened LED.
pub fn crossover_distance_at_m(camera: &Camera, led: &Led, angles: LinkAngles) -> f64 {
    crossover_distance_m(camera, led) * angles.area_factor().sqrt()
}

pub fn pixel_illumination(
    camera: &Camera,
    led: &Led,
    angles: LinkAngles,
    distance_m: f64,
) -> PixelIllumination {
    let f_m = camera.focal_length_mm * 1e-3;
    let order = lambertian_order(led.half_angle_deg);
    let dc_gain_total = lambertian_intensity(order, angles.irradiance_deg)
        * camera.pupil_area_m2()
        * angles.incidence_deg.to_radians().cos()
        / (distance_m * distance_m);
    let projected_area_px = camera.focal_px().powi(2) * led.area_m2() * angles.area_factor()
        / (distance_m * distance_m);
    let dc_gain_pixel = if projected_area_px > 1.0 {
        dc_gain_total / projected_area_px
    } else {
        dc_gain_total
    };
    PixelIllumination {
        distance_m,
        projected_area_px,
        dc_gain_total,
        dc_gain_pixel,
        normalized_peak: projected_area_px.min(1.0),
        magnification: magnification(f_m, distance_m),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LED5: Led = Led {
        diameter_mm: 5.0,
        half_angle_deg: 26.0,
    };

    #[test]
    fn papers_numbers() {
        let cam = Camera::default();
        let at = |d| pixel_illumination(&cam, &LED5, LinkAngles::default(), d);
        assert!(
            (at(15.0).projected_area_px - 1.07).abs() <= 0.01,
            "{}",
            at(15.0).projected_area_px
        );
        assert!(
            (at(16.0).projected_area_px - 0.94).abs() <= 0.01,
            "{}",
            at(16.0).projected_area_px
        );
        assert!((crossover_distance_m(&cam, &LED5) - 15.5).abs() <= 0.1);
        assert!(
            (lambertian_order(26.0) - 6.49).abs() <= 0.01,
            "{}",
            lambertian_order(26.0)
        );
    }

    #[test]
    fn pixel_gain_is_flat_in_the_near_field_and_continuous_at_the_crossover() {
        let cam = Camera::default();
        let at = |d| pixel_illumination(&cam, &LED5, LinkAngles::default(), d).dc_gain_pixel;
        let plateau = at(2.0);
        for d in [3.0, 5.0, 10.0, 15.0, 15.5] {
            assert!((at(d) / plateau - 1.0).abs() < 1e-12, "d = {d}");
        }
        let dc = crossover_distance_m(&cam, &LED5);
        assert!((at(dc - 1e-9) / at(dc + 1e-9) - 1.0).abs() < 1e-6);
        // Beyond, it falls as 1/d^2.
        assert!((at(20.0) / at(40.0) - 4.0).abs() < 1e-9);
        // The plateau equals sigma^2 A_p R0 / (f^2 S) (eq. 25).
        let sigma = 10e-6;
        let want =
            sigma * sigma * cam.pupil_area_m2() * lambertian_intensity(lambertian_order(26.0), 0.0)
                / (0.035f64.powi(2) * LED5.area_m2());
        assert!((plateau / want - 1.0).abs() < 1e-12);
    }

    #[test]
    fn thin_lens_magnification_approaches_f_over_d() {
        // 1 / (1/0.035 - 1/1) = 0.035 / 0.965: 3.6 % beyond f at 1 m, 3.5e-4 at 100 m.
        assert!((image_distance_m(0.035, 1.0) - 0.0362694).abs() < 1e-7);
        assert!((magnification(0.035, 100.0) / (0.035 / 100.0) - 1.00035012).abs() < 1e-8);
    }

    #[test]
    fn gains_at_10_m_by_hand() {
        // m = 6.4961, R0 = (m + 1) / 2 pi = 1.19305 / sr, A_p = pi (35 mm / 32)^2 = 3.7583e-6
        // m^2, S_I = 3500^2 pi 2.5e-3^2 / 10^2 = 2.40528 px.
        let cam = Camera::default();
        let at = |angles| pixel_illumination(&cam, &LED5, angles, 10.0);
        let on_axis = at(LinkAngles::default());
        assert!(
            (on_axis.dc_gain_total / 4.48378e-8 - 1.0).abs() < 1e-5,
            "{on_axis:?}"
        );
        assert!((on_axis.projected_area_px - 2.40528).abs() < 1e-5);
        assert!(
            (on_axis.dc_gain_pixel / 1.86414e-8 - 1.0).abs() < 1e-5,
            "{on_axis:?}"
        );
        // At the half-value angle the LED sends half its on-axis intensity; the lens takes
        // cos(psi) of the light arriving at psi.
        let half = at(LinkAngles {
            irradiance_deg: 26.0,
            ..LinkAngles::default()
        });
        assert!((half.dc_gain_total / on_axis.dc_gain_total - 0.5).abs() < 1e-12);
        assert_eq!(half.projected_area_px, on_axis.projected_area_px);
        let tilted = at(LinkAngles {
            incidence_deg: 60.0,
            ..LinkAngles::default()
        });
        assert!((tilted.dc_gain_total / on_axis.dc_gain_total - 0.5).abs() < 1e-12);
    }

    #[test]
    fn a_foreshortened_led_images_smaller_and_its_pixel_is_brighter() {
        // A flat LED seen 60 deg off its axis shows half its area: S_I 2.40528 / 2 = 1.20264 px
        // at 10 m, still above one pixel, so the pixel takes H_t / S_I, twice the paper's H_p
        // at that angle; the crossover comes sqrt(1/2) nearer (15.51 -> 10.97 m).
        let cam = Camera::default();
        let paper = LinkAngles {
            irradiance_deg: 60.0,
            ..LinkAngles::default()
        };
        let flat = LinkAngles {
            foreshortened: true,
            ..paper
        };
        let (p, f) = (
            pixel_illumination(&cam, &LED5, paper, 10.0),
            pixel_illumination(&cam, &LED5, flat, 10.0),
        );
        assert!((f.projected_area_px - 1.20264).abs() < 1e-5, "{f:?}");
        assert_eq!(f.dc_gain_total, p.dc_gain_total);
        assert!((f.dc_gain_pixel / p.dc_gain_pixel - 2.0).abs() < 1e-12);
        let crossover = crossover_distance_at_m(&cam, &LED5, flat);
        assert!((crossover - 10.9665).abs() < 1e-4, "{crossover}");
        assert!(
            (pixel_illumination(&cam, &LED5, flat, crossover).projected_area_px - 1.0).abs()
                < 1e-12
        );
        // On the LED's axis the two agree.
        let on_axis = LinkAngles {
            foreshortened: true,
            ..LinkAngles::default()
        };
        assert_eq!(
            pixel_illumination(&cam, &LED5, on_axis, 10.0),
            pixel_illumination(&cam, &LED5, LinkAngles::default(), 10.0)
        );
    }
}
