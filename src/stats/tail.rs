//! Normal tails for a maximum: the largest of many bins stands out by chance far more often than
//! one bin does, so its z is reported as the normal deviate of the same tail probability.

/// Phi(x): the standard normal distribution function.
pub fn standard_normal_cdf(x: f64) -> f64 {
    0.5 * libm::erfc(-x / std::f64::consts::SQRT_2)
}

/// ln P(Z > z) for a standard normal Z, accurate far into the tail (where P underflows, its
/// asymptotic series' first terms).
pub fn ln_upper_tail(z: f64) -> f64 {
    if z < 30.0 {
        standard_normal_cdf(-z).ln()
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
    z_of_ln_tail(ln_tail_of_maximum(ln_upper_tail(z_max), bins))
}

/// ln P(max > x) of `bins` independent variables each with ln P(X > x) = `ln_q`:
/// ln(1 - (1 - q)^bins).
pub fn ln_tail_of_maximum(ln_q: f64, bins: usize) -> f64 {
    let b = bins.max(1) as f64;
    if ln_q + b.ln() < -18.0 {
        ln_q + b.ln() // b q, to first order: 1 - (1 - q)^b loses every digit here
    } else {
        (-(b * (-ln_q.exp()).ln_1p()).exp_m1()).ln()
    }
}

/// The normal deviate z whose upper tail is ln P(Z > z) = `ln_p` (at most 0).
pub fn z_of_ln_tail(ln_p: f64) -> f64 {
    if ln_p.is_nan() {
        return f64::NAN;
    }
    if ln_p >= 0.0 {
        return f64::NEG_INFINITY;
    }
    if ln_p == f64::NEG_INFINITY {
        return f64::INFINITY;
    }
    // ln_upper_tail falls monotonically: bisect for the z whose tail is ln_p. The upper bound
    // follows from ln Q(z) < -z^2 / 2 for z > 1.
    let (mut lo, mut hi) = (-40.0f64, (-2.0 * ln_p).sqrt().max(1.0) + 1.0);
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

/// psi_1(x), the trigamma function, for x > 0: the recurrence psi_1(x) = psi_1(x + 1) + 1 / x^2
/// up to 6, then the asymptotic series (error below 1e-10 there).
pub fn trigamma(mut x: f64) -> f64 {
    let mut sum = 0.0;
    while x < 6.0 {
        sum += 1.0 / (x * x);
        x += 1.0;
    }
    let x2 = 1.0 / (x * x);
    let series =
        1.0 / 6.0 - x2 * (1.0 / 30.0 - x2 * (1.0 / 42.0 - x2 * (1.0 / 30.0 - x2 * 5.0 / 66.0)));
    sum + 1.0 / x + x2 / 2.0 + x2 / x * series
}

/// ln P(F > x) for F ~ F(d1, d2), the ratio of two independent chi-squares over their degrees
/// of freedom: P = I_t(d2 / 2, d1 / 2) with t = d2 / (d2 + d1 x). Where P underflows (far past
/// z = 37) the leading term of I_t's series stands in: t^a (1 - t)^b / (a B(a, b)), which leaves
/// out a hypergeometric factor of at least 1 (0.008 nats at F(15, 360), ln x = 8; a few nats for
/// far larger d2), so it errs on the side of a smaller z. NaN where the arguments allow no F
/// (x NaN, d1 or d2 not positive).
pub fn ln_f_upper_tail(x: f64, d1: f64, d2: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    let (a, b) = (d2 / 2.0, d1 / 2.0);
    let t = d2 / (d2 + d1 * x);
    let Ok(p) = statrs::function::beta::checked_beta_reg(a, b, t) else {
        return f64::NAN;
    };
    if p > 1e-300 {
        p.ln()
    } else {
        a * t.ln() + b * (-t).ln_1p() - a.ln() - statrs::function::beta::ln_beta(a, b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tail_is_continuous_where_its_formula_changes() {
        // Q(3) = 1.3499e-3; at 30 both formulas agree to 1e-4 in ln.
        assert!((ln_upper_tail(3.0).exp() / 1.3499e-3 - 1.0).abs() < 1e-4);
        let exact = (0.5 * libm::erfc(30.0 / std::f64::consts::SQRT_2)).ln();
        assert!(
            (ln_upper_tail(30.0) - exact).abs() < 1e-4,
            "{}",
            ln_upper_tail(30.0) - exact
        );
        assert!(ln_upper_tail(29.9) > ln_upper_tail(30.0));
    }

    #[test]
    fn trigamma_matches_its_closed_forms() {
        let pi2 = std::f64::consts::PI.powi(2);
        for (x, exact) in [
            (0.5, pi2 / 2.0),
            (1.0, pi2 / 6.0),
            (2.0, pi2 / 6.0 - 1.0),
            (10.0, 0.105_166_335_681_685_75),
        ] {
            assert!(
                (trigamma(x) / exact - 1.0).abs() < 1e-10,
                "{x}: {}",
                trigamma(x)
            );
        }
        // The asymptotic series takes over at 6: no step there (its truncation error, 1.5e-11,
        // is the step; a series one term shorter would step by 2e-10).
        assert!((trigamma(5.999_999) - trigamma(6.0) - 1e-6 * 0.032_79).abs() < 3e-11);
    }

    #[test]
    fn the_f_tail_matches_its_closed_form_far_into_the_tail() {
        // F(2, d2): P(F > x) = (1 + 2 x / d2)^(-d2 / 2).
        for d2 in [4.0f64, 30.0, 360.0] {
            for x in [0.5f64, 3.0, 30.0, 1e3, 1e6] {
                let exact = -d2 / 2.0 * (2.0 * x / d2).ln_1p();
                let got = ln_f_upper_tail(x, 2.0, d2);
                let tolerance = if exact > -690.0 { 1e-9 } else { 0.05 };
                assert!(
                    (got - exact).abs() < tolerance * exact.abs().max(1.0),
                    "d2 {d2}, x {x}: {got} vs {exact}"
                );
            }
        }
        // Where the leading term stands in, it leaves out a factor of at least 1: F(15, 360) at
        // ln x = 8 has ln P = -843.092 (mpmath).
        let far = ln_f_upper_tail(8f64.exp(), 15.0, 360.0);
        assert!(far < -843.092 && far > -843.092 - 0.05, "{far}");
        assert_eq!(ln_f_upper_tail(0.0, 12.0, 300.0), 0.0);
        assert!(ln_f_upper_tail(f64::NAN, 12.0, 300.0).is_nan());
        assert!(ln_f_upper_tail(3.0, 0.0, 300.0).is_nan());
    }

    #[test]
    fn the_normal_deviate_of_a_tail_inverts_the_tail() {
        for z in [-3.0, 0.0, 1.645, 5.0, 12.0, 40.0] {
            assert!((z_of_ln_tail(ln_upper_tail(z)) - z).abs() < 1e-9, "{z}");
        }
        assert_eq!(z_of_ln_tail(f64::NEG_INFINITY), f64::INFINITY);
        assert!(z_of_ln_tail(f64::NAN).is_nan());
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
