//! Design answers from the paper's models (Section V and the motion model): what LED, lens or
//! pixel keeps the projected LED area S_I >= k at a distance, and how wide a tracking window
//! must be. Pure maths; `jobs::design` adds the simulations.
//!
//! From eq. 24, S_I = f_px^2 S / d^2 with f_px = f / sigma and S = pi D^2 / 4, so at distance d
//! S_I >= k holds exactly when D >= 2 d sqrt(k / pi) / f_px, f >= sigma d sqrt(k / S),
//! sigma <= f sqrt(S) / (d sqrt(k)), or d <= f_px sqrt(S / k).

use std::f64::consts::PI;

/// Smallest LED diameter (mm) with S_I >= k at `distance_m` for a focal length of `focal_px`.
pub fn min_led_diameter_mm(focal_px: f64, distance_m: f64, k: f64) -> f64 {
    2.0 * distance_m * (k / PI).sqrt() / focal_px * 1e3
}

fn led_area_m2(diameter_mm: f64) -> f64 {
    let r = diameter_mm * 1e-3 / 2.0;
    PI * r * r
}

/// Shortest focal length (mm) with S_I >= k at `distance_m`.
pub fn min_focal_length_mm(
    pixel_pitch_um: f64,
    led_diameter_mm: f64,
    distance_m: f64,
    k: f64,
) -> f64 {
    pixel_pitch_um * 1e-6 * distance_m * (k / led_area_m2(led_diameter_mm)).sqrt() * 1e3
}

/// Largest pixel pitch (um) with S_I >= k at `distance_m`.
pub fn max_pixel_pitch_um(
    focal_length_mm: f64,
    led_diameter_mm: f64,
    distance_m: f64,
    k: f64,
) -> f64 {
    focal_length_mm * 1e-3 * led_area_m2(led_diameter_mm).sqrt() / (distance_m * k.sqrt()) * 1e6
}

/// Farthest distance (m) with S_I >= k.
pub fn reach_distance_m(focal_px: f64, led_diameter_mm: f64, k: f64) -> f64 {
    focal_px * (led_area_m2(led_diameter_mm) / k).sqrt()
}

/// Smallest w with at least a fraction `p` of the finite pairs inside |du| <= w and |dv| <= w
/// (a square window centred on the last position), by the nearest-rank quantile of
/// max(|du|, |dv|). `None` without finite pairs or for p outside (0, 1].
pub fn window_half_width_px(du: &[f64], dv: &[f64], p: f64) -> Option<f64> {
    let m: Vec<f64> = du
        .iter()
        .zip(dv)
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(a, b)| a.abs().max(b.abs()))
        .collect();
    quantile(m, p)
}

/// Nearest-rank quantile of the finite values: the smallest x with at least p of them <= x.
pub fn quantile(mut xs: Vec<f64>, p: f64) -> Option<f64> {
    xs.retain(|x| x.is_finite());
    if xs.is_empty() || !(p > 0.0 && p <= 1.0) {
        return None;
    }
    xs.sort_by(f64::total_cmp);
    let rank = (p * xs.len() as f64).ceil() as usize;
    Some(xs[rank.clamp(1, xs.len()) - 1])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper: a 5 mm LED, f = 35 mm, 10 um pixels (f_px = 3500) reaches S_I = 1 at 15.5 m.
    #[test]
    fn the_papers_led_reaches_one_pixel_at_15_5_m() {
        let d = reach_distance_m(3500.0, 5.0, 1.0);
        assert!((d - 15.51).abs() < 0.01, "{d}");
        // Hand calculation: D = 2 * 15.5 * sqrt(1/pi) / 3500 = 4.997 mm.
        assert!((min_led_diameter_mm(3500.0, 15.5, 1.0) - 4.997).abs() < 1e-3);
        // f = 10e-6 * 15.5 / sqrt(pi 0.0025^2) = 34.98 mm; sigma = 0.035 * 4.431e-3 / 15.5 = 10.006 um.
        assert!((min_focal_length_mm(10.0, 5.0, 15.5, 1.0) - 34.980).abs() < 1e-3);
        assert!((max_pixel_pitch_um(35.0, 5.0, 15.5, 1.0) - 10.006).abs() < 1e-3);
        // S_I = 4 px needs twice the diameter, twice the focal length, half the pitch.
        assert!(
            (min_led_diameter_mm(3500.0, 15.5, 4.0) / min_led_diameter_mm(3500.0, 15.5, 1.0) - 2.0)
                .abs()
                < 1e-12
        );
        assert!(
            (max_pixel_pitch_um(35.0, 5.0, 15.5, 4.0) * 2.0
                - max_pixel_pitch_um(35.0, 5.0, 15.5, 1.0))
            .abs()
                < 1e-9
        );
    }

    #[test]
    fn window_quantiles_use_the_nearest_rank() {
        let du = [0.1, -0.5, 0.2, 0.0, f64::NAN];
        let dv = [0.0, 0.1, -0.3, 0.9, 0.0];
        // max(|du|, |dv|) of finite pairs: 0.1, 0.5, 0.3, 0.9.
        assert_eq!(window_half_width_px(&du, &dv, 0.5), Some(0.3));
        assert_eq!(window_half_width_px(&du, &dv, 0.75), Some(0.5));
        assert_eq!(window_half_width_px(&du, &dv, 1.0), Some(0.9));
        assert_eq!(window_half_width_px(&du, &dv, 0.0), None);
        assert_eq!(quantile(vec![], 0.5), None);
    }
}
