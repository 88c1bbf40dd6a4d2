//! Normal tails for a maximum: the largest of many bins stands out by chance far more often than
//! one bin does, so its z is reported as the normal deviate of the same tail probability.

use crate::physics::pixel_aperture::normal_cdf;

/// ln P(Z > z) for a standard normal Z, accurate far into the tail (where P underflows, its
/// asymptotic series' first terms).
pub fn ln_upper_tail(z: f64) -> f64 {
    if z < 30.0 {
        normal_cdf(-z).ln()
    } else {
        -0.5 * z * z - z.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln() + (1.0 - 1.0 / (z * z)).ln()
    }
}

/// The z of one normal variable whose upper tail equals that of the largest of `bins`
/// independent ones at `z_max`: P(max > z_max) = 1 - (1 - Q(z_max))^bins. One bin gives z_max
/// back; more bins a smaller z. Adjacent spectral bins are correlated, so treating them as
/// independent makes the result conservative.
pub fn z_of_maximum(z_max: f64, bins: usize) -> f64 {
    if bins <= 1 || !z_max.is_finite() {
        return z_max;
    }
    let b = bins as f64;
    let ln_q = ln_upper_tail(z_max);
    let ln_p = if ln_q + b.ln() < -18.0 {
        ln_q + b.ln() // b Q, to first order: 1 - (1 - Q)^b loses every digit here
    } else {
        (-(b * (-ln_q.exp()).ln_1p()).exp_m1()).ln()
    };
    // ln_upper_tail falls monotonically: bisect for the z whose tail is ln_p.
    let (mut lo, mut hi) = (-40.0f64, z_max.max(0.0) + 1.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if ln_upper_tail(mid) > ln_p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tail_is_continuous_where_its_formula_changes() {
        // Q(3) = 1.3499e-3; at 30 both formulas agree to 1e-4 in ln.
        assert!((ln_upper_tail(3.0).exp() / 1.3499e-3 - 1.0).abs() < 1e-4);
        let exact = normal_cdf(-30.0).ln();
        assert!(
            (ln_upper_tail(30.0) - exact).abs() < 1e-4,
            "{}",
            ln_upper_tail(30.0) - exact
        );
        assert!(ln_upper_tail(29.9) > ln_upper_tail(30.0));
    }

    #[test]
    fn the_largest_of_many_bins_is_worth_less_than_one_bin() {
        assert_eq!(z_of_maximum(4.0, 1), 4.0);
        // 390 bins at z = 5: P = 390 Q(5) = 1.12e-4, a single normal's z of 3.69.
        let z = z_of_maximum(5.0, 390);
        assert!((z - 3.69).abs() < 0.01, "{z}");
        // A typical maximum of 390 null bins (P about a half) is worth about nothing.
        let typical = z_of_maximum(2.92, 390);
        assert!(typical.abs() < 0.1, "{typical}");
        // Far in the tail the penalty is a few units of z only.
        let strong = z_of_maximum(20.0, 390);
        assert!(strong > 19.5 && strong < 20.0, "{strong}");
        assert!(z_of_maximum(60.0, 390) > 59.0);
    }
}
