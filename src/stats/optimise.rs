//! One-dimensional maximisation for the audits' fits: smooth, unimodal near the optimum, cheap to
//! evaluate; a coarse grid guards against local maxima, golden sections refine. And the secant
//! search of the indirect-inference fits: the parameter whose simulated statistic matches the
//! data's.

/// The argument of the maximum of `f` over `range`: the best of `grid` + 1 even steps, then
/// golden-section refinement between its neighbours.
pub fn maximise(f: impl Fn(f64) -> f64, (lo, hi): (f64, f64), grid: usize) -> f64 {
    let step = (hi - lo) / grid as f64;
    // Each point evaluated once (the fits behind `f` are the audits' cost); on a tie the last.
    let best = (0..=grid)
        .map(|i| {
            let x = lo + i as f64 * step;
            (x, f(x))
        })
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .expect("grid")
        .0;
    let (mut a, mut b) = ((best - step).max(lo), (best + step).min(hi));
    let g = 0.618_033_988_75;
    // Golden sections: each step keeps one of its two inner points as the next step's.
    let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..30 {
        if fc > fd {
            b = d;
            (d, fd) = (c, fc);
            c = b - g * (b - a);
            fc = f(c);
        } else {
            a = c;
            (c, fc) = (d, fd);
            d = a + g * (b - a);
            fd = f(d);
        }
    }
    (a + b) / 2.0
}

/// Which way a statistic moves as its parameter grows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Monotone {
    Rising,
    Falling,
}

/// The parameter in [lo, hi] at which `mean_at` (a simulated mean statistic) equals `measured`:
/// secant steps from `guess`, the first against a second simulated point `anchor`. A secant
/// whose slope has the wrong sign (or is not finite) carries no information and stops the
/// search; None when the first one does (the statistic does not respond to the parameter).
pub fn secant_match<E>(
    measured: f64,
    guess: f64,
    anchor: f64,
    (lo, hi): (f64, f64),
    steps: usize,
    direction: Monotone,
    mean_at: impl Fn(f64) -> Result<f64, E>,
) -> Result<Option<f64>, E> {
    let mut known = (anchor, mean_at(anchor)?);
    let mut x = guess;
    let mut informative = false;
    for _ in 0..steps {
        let d = mean_at(x)?;
        let slope = (d - known.1) / (x - known.0);
        let right_way = match direction {
            Monotone::Rising => slope > 0.0,
            Monotone::Falling => slope < 0.0,
        };
        if !(slope.is_finite() && right_way) {
            break;
        }
        informative = true;
        let next = (x + (measured - d) / slope).clamp(lo, hi);
        known = (x, d);
        x = next;
    }
    Ok(informative.then_some(x))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_secant_finds_where_a_monotone_statistic_matches() {
        let cube = |x: f64| Ok::<f64, ()>(x * x * x + x);
        let x = secant_match(10.0, 1.0, 1.3, (0.0, 5.0), 12, Monotone::Rising, cube)
            .unwrap()
            .unwrap();
        assert!((x * x * x + x - 10.0).abs() < 1e-6, "{x}");
        // A statistic that does not respond gives no answer.
        let flat = |_: f64| Ok::<f64, ()>(3.0);
        assert_eq!(
            secant_match(1.0, 1.0, 1.3, (0.0, 5.0), 2, Monotone::Rising, flat),
            Ok(None)
        );
        // The wrong direction is no information either.
        assert_eq!(
            secant_match(10.0, 1.0, 1.3, (0.0, 5.0), 2, Monotone::Falling, cube),
            Ok(None)
        );
    }

    #[test]
    fn evaluates_each_point_once() {
        let calls = std::cell::Cell::new(0);
        let x = maximise(
            |x: f64| {
                calls.set(calls.get() + 1);
                -(x - 0.3).powi(2)
            },
            (-1.0, 1.0),
            24,
        );
        assert!((x - 0.3).abs() < 1e-6, "{x}");
        assert_eq!(calls.get(), 25 + 2 + 30);
    }

    #[test]
    fn finds_the_global_maximum_past_a_local_one() {
        // Local maximum at -1 (height 1), global at 2 (height 2).
        let f = |x: f64| (-(x + 1.0).powi(2) * 4.0).exp() + 2.0 * (-(x - 2.0).powi(2) * 4.0).exp();
        assert!((maximise(f, (-3.0, 3.0), 24) - 2.0).abs() < 1e-6);
    }
}
