//! The extended pixel model: the brightest pixel's value when the LED's spot lands at a random
//! sub-pixel position, each pixel is sensitive only over part of its area (fill factor), the
//! lens blurs the spot, the sensor clips and ambient light adds a pedestal. With a centred spot,
//! fill factor 1, no blur, no clip and no pedestal it is the paper's min(1, S_I) (eqs. 25-26).
//!
//! Geometry (an approximation stated once): the round spot of area S_I px is replaced by the
//! square of the same area (side w = sqrt(S_I)), and a pixel's sensitive area by a centred
//! square of side a = sqrt(fill_factor); the blur is a Gaussian PSF of sd `blur_px_at_1m / d`
//! (focus at infinity: the defocus circle shrinks as 1/d). Then the light a pixel collects is a
//! product of two 1-D integrals in closed form, and the brightest pixel is the one nearest the
//! spot's centre in each direction.
//!
//! Levels are relative to the *signal plateau*: the near-field value of a large spot with no
//! pedestal and no clip. The value is min(level, signal + offset).

use std::f64::consts::{FRAC_1_SQRT_2, PI};

/// Sub-pixel positions per direction averaged over for a random spot position (a stratified
/// grid: K^2 cells, [`PixelModel::cells`]).
pub const POSITIONS_PER_AXIS: usize = 8;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, utoipa::ToSchema)]
#[schema(as = ResolvedPixelModel)]
pub struct PixelModel {
    /// Random sub-pixel spot position (true) or a spot centred on a pixel (the paper).
    pub random_position: bool,
    pub fill_factor: f64,
    /// Gaussian PSF sd in px times the distance in m.
    pub blur_px_at_1m: f64,
    /// Clip level relative to the signal plateau; infinite for no clipping (null in JSON).
    #[schema(nullable)]
    pub saturation_level: f64,
    /// Pedestal relative to the signal plateau; negative for a black level subtracted too
    /// far (the value floors at zero).
    pub ambient_offset: f64,
}

impl PixelModel {
    /// The paper's model.
    pub const PAPER: PixelModel = PixelModel {
        random_position: false,
        fill_factor: 1.0,
        blur_px_at_1m: 0.0,
        saturation_level: f64::INFINITY,
        ambient_offset: 0.0,
    };

    /// The brightest pixel's value (relative to the signal plateau) with the spot's centre at
    /// (`ox_px`, `oy_px`) from the pixel's centre (each in [-0.5, 0.5]), at distance
    /// `distance_m` where the spot covers `spot_area_px` pixels.
    pub fn peak_at(&self, spot_area_px: f64, distance_m: f64, ox_px: f64, oy_px: f64) -> f64 {
        let e = |o: f64| self.window(o, spot_area_px, distance_m);
        self.value(spot_area_px, e(ox_px), e(oy_px))
    }

    /// The fraction of the spot in the brightest pixel's sensitive window along one direction.
    fn window(&self, o: f64, spot_area_px: f64, distance_m: f64) -> f64 {
        let sigma = self.blur_px_at_1m / distance_m;
        window_fraction(o, self.fill_factor.sqrt(), spot_area_px.sqrt(), sigma)
    }

    fn value(&self, spot_area_px: f64, ex: f64, ey: f64) -> f64 {
        let signal = spot_area_px * ex * ey / self.fill_factor;
        // A negative pedestal (a black level subtracted too far) floors at zero, as a
        // sensor's output does.
        (signal + self.ambient_offset)
            .max(0.0)
            .min(self.saturation_level)
    }

    /// The modelled positions of the spot's centre: with a random position, the K x K cells of a
    /// stratified grid over the pixel, each as (the value at its centre, the variance of the
    /// value over the cell); else the centred spot, with no variance. A spot lands anywhere in
    /// its cell, and across a cell of 1/8 px the value of a spot near a pixel's size moves by
    /// tens of DN: a likelihood of the centres alone calls every value between them improbable
    /// (blind curves drawn at continuous positions then read 85 % of straddles, and their
    /// generating model scored worse than the paper's). The value is taken as linear across the
    /// cell in each direction, so each direction adds (its change across the cell)^2 / 12.
    pub fn cells(&self, spot_area_px: f64, distance_m: f64) -> Vec<(f64, f64)> {
        if !self.random_position {
            let e = self.window(0.0, spot_area_px, distance_m);
            return vec![(self.value(spot_area_px, e, e), 0.0)];
        }
        let k = POSITIONS_PER_AXIS as f64;
        let half_cell = 0.5 / k;
        // Per direction: the window fraction at each cell's two edges and its centre.
        let e: Vec<[f64; 3]> = (0..POSITIONS_PER_AXIS)
            .map(|i| {
                let c = (i as f64 + 0.5) / k - 0.5;
                [c - half_cell, c, c + half_cell].map(|o| self.window(o, spot_area_px, distance_m))
            })
            .collect();
        let v = |x: f64, y: f64| self.value(spot_area_px, x, y);
        let mut out = Vec::with_capacity(e.len() * e.len());
        for ex in &e {
            for ey in &e {
                let across_x = v(ex[2], ey[1]) - v(ex[0], ey[1]);
                let across_y = v(ex[1], ey[2]) - v(ex[1], ey[0]);
                out.push((
                    v(ex[1], ey[1]),
                    (across_x * across_x + across_y * across_y) / 12.0,
                ));
            }
        }
        out
    }

    /// Mean and sd over positions (the cells' spread and the spread within them).
    pub fn peak_moments(&self, spot_area_px: f64, distance_m: f64) -> (f64, f64) {
        let cells = self.cells(spot_area_px, distance_m);
        let n = cells.len() as f64;
        let m = cells.iter().map(|c| c.0).sum::<f64>() / n;
        let var = cells.iter().map(|(v, w)| (v - m).powi(2) + w).sum::<f64>() / n;
        (m, var.sqrt())
    }
}

/// Fraction of a 1-D spot (a box of width `w` blurred by a Gaussian of sd `sigma`, centred at
/// `o` from the window centre) that falls in a window of width `a`.
pub fn window_fraction(o: f64, a: f64, w: f64, sigma: f64) -> f64 {
    // I(t) = integral of Phi(t'/sigma) dt' up to t = t Phi(t/sigma) + sigma phi(t/sigma).
    let big_i = |t: f64| {
        if sigma < 1e-9 {
            t.max(0.0)
        } else {
            let x = t / sigma;
            t * normal_cdf(x) + sigma * (-0.5 * x * x).exp() / (2.0 * PI).sqrt()
        }
    };
    let (p, q, h) = (o - a / 2.0, o + a / 2.0, w / 2.0);
    ((big_i(q + h) - big_i(p + h) - big_i(q - h) + big_i(p - h)) / w).clamp(0.0, 1.0)
}

/// Standard normal CDF via erfc (Numerical Recipes' Chebyshev fit, relative error < 1.2e-7).
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * erfc(-x * FRAC_1_SQRT_2)
}

fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let r = t
        * (-z * z - 1.26551223
            + t * (1.00002368
                + t * (0.37409196
                    + t * (0.09678418
                        + t * (-0.18628806
                            + t * (0.27886807
                                + t * (-1.13520398
                                    + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277)))))))))
            .exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_model_is_min_one_s_i() {
        for s_i in [0.2, 0.9, 1.0, 1.5, 4.0, 30.0] {
            let (m, sd) = PixelModel::PAPER.peak_moments(s_i, 10.0);
            assert!((m - f64::min(1.0, s_i)).abs() < 1e-9, "S_I {s_i}: {m}");
            assert_eq!(sd, 0.0);
        }
    }

    #[test]
    fn straddling_lowers_and_scatters_small_spots_only() {
        let model = PixelModel {
            random_position: true,
            ..PixelModel::PAPER
        };
        // By hand for S_I = 0.5 (a square of side a = 0.7071 landing uniformly): along each
        // axis the pixel holds all of it for |o| <= (1 - a) / 2 (a share 1 - a), else a
        // fraction falling linearly from 1 to 1/2, so E = (1 - a) + a 3/4 = 0.8232 and
        // E[e^2] = (1 - a) + a 7/12 = 0.7054; the peak is 0.5 ex ey, ex and ey independent:
        // mean 0.5 0.8232^2 = 0.3388, sd sqrt(0.25 0.7054^2 - 0.3388^2) = 0.0981.
        let (small, sd_small) = model.peak_moments(0.5, 20.0);
        assert!((small - 0.3388).abs() < 0.002, "{small}");
        assert!((sd_small - 0.0981).abs() < 0.003, "{sd_small}");
        let (large, sd_large) = model.peak_moments(25.0, 3.0);
        assert!((large - 1.0).abs() < 1e-6 && sd_large < 1e-6);
    }

    /// The grid's moments are those of a spot landing anywhere in the pixel (a 256 x 256 grid
    /// of positions, as the blind generator draws them), within 1 % of the plateau.
    #[test]
    fn the_grids_moments_are_those_of_a_continuous_position() {
        for model in [
            PixelModel {
                random_position: true,
                ..PixelModel::PAPER
            },
            PixelModel {
                random_position: true,
                fill_factor: 0.5,
                saturation_level: 0.7,
                ..PixelModel::PAPER
            },
        ] {
            for s_i in [0.3, 0.9, 1.3, 2.2] {
                let fine = 256;
                let values: Vec<f64> = (0..fine * fine)
                    .map(|i| {
                        let o = |j: usize| (j as f64 + 0.5) / fine as f64 - 0.5;
                        model.peak_at(s_i, 20.0, o(i / fine), o(i % fine))
                    })
                    .collect();
                let m = values.iter().sum::<f64>() / values.len() as f64;
                let sd = (values.iter().map(|v| (v - m).powi(2)).sum::<f64>()
                    / values.len() as f64)
                    .sqrt();
                let (cm, csd) = model.peak_moments(s_i, 20.0);
                assert!((cm - m).abs() < 0.01, "S_I {s_i}: mean {cm} vs {m}");
                assert!((csd - sd).abs() < 0.01, "S_I {s_i}: sd {csd} vs {sd}");
            }
        }
    }

    #[test]
    fn blur_conserves_light_and_the_cdf_is_accurate() {
        let f = window_fraction(0.0, 1000.0, 1.0, 2.0);
        assert!((f - 1.0).abs() < 1e-6);
        // A point blurred by sd 0.5 over a centred window 1 wide: Phi(1) - Phi(-1).
        let f = window_fraction(0.0, 1.0, 1e-6, 0.5);
        assert!((f - 0.682_689_49).abs() < 1e-6, "{f}");
        // Off centre by 0.5: Phi(2) - Phi(0).
        let f = window_fraction(0.5, 1.0, 1e-6, 0.5);
        assert!((f - 0.477_249_87).abs() < 1e-6, "{f}");
        assert!((normal_cdf(1.0) - 0.841_344_746).abs() < 1e-6);
        assert!((normal_cdf(-2.0) - 0.022_750_132).abs() < 1e-6);
    }
}
