//! One-dimensional maximisation for the audits' fits: smooth, unimodal near the optimum, cheap to
//! evaluate; a coarse grid guards against local maxima, golden sections refine.

/// The argument of the maximum of `f` over `range`: the best of `grid` + 1 even steps, then
/// golden-section refinement between its neighbours.
pub fn maximise(f: impl Fn(f64) -> f64, (lo, hi): (f64, f64), grid: usize) -> f64 {
    let step = (hi - lo) / grid as f64;
    let best = (0..=grid)
        .map(|i| lo + i as f64 * step)
        .max_by(|a, b| f(*a).total_cmp(&f(*b)))
        .expect("grid");
    let (mut a, mut b) = ((best - step).max(lo), (best + step).min(hi));
    let g = 0.618_033_988_75;
    for _ in 0..30 {
        let (c, d) = (b - g * (b - a), a + g * (b - a));
        if f(c) > f(d) {
            b = d
        } else {
            a = c
        }
    }
    (a + b) / 2.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_the_global_maximum_past_a_local_one() {
        // Local maximum at -1 (height 1), global at 2 (height 2).
        let f = |x: f64| (-(x + 1.0).powi(2) * 4.0).exp() + 2.0 * (-(x - 2.0).powi(2) * 4.0).exp();
        assert!((maximise(f, (-3.0, 3.0), 24) - 2.0).abs() < 1e-6);
    }
}
