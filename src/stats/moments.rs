//! Means, unbiased variances, extremes and the one-pixel exceedance of flow series.

use serde::{Deserialize, Serialize};

/// Reads what serde_json writes for a number that is not finite (null) back as NaN, so a stored
/// result with a variance of one sample reads back as it was computed.
pub fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Moments {
    /// Null when no sample is finite (variance and sd: fewer than two).
    #[schema(nullable)]
    #[serde(deserialize_with = "nan_if_null")]
    pub mean_px: f64,
    #[schema(nullable)]
    #[serde(deserialize_with = "nan_if_null")]
    pub variance_px2: f64,
    #[schema(nullable)]
    #[serde(deserialize_with = "nan_if_null")]
    pub std_px: f64,
    pub max_abs_px: f64,
    pub count: usize,
}

impl Moments {
    /// Moments of the finite samples (NaN marks a missing estimate and is skipped).
    pub fn of(xs: &[f64]) -> Self {
        let finite = || xs.iter().copied().filter(|x| x.is_finite());
        let n = finite().count();
        let mean = if n > 0 {
            finite().sum::<f64>() / n as f64
        } else {
            f64::NAN
        };
        let var = if n > 1 {
            finite().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64
        } else {
            f64::NAN
        };
        let max_abs = finite().fold(0.0f64, |m, x| m.max(x.abs()));
        Self {
            mean_px: mean,
            variance_px2: var,
            std_px: var.sqrt(),
            max_abs_px: max_abs,
            count: n,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct FlowStats {
    pub du: Moments,
    pub dv: Moments,
}

/// Statistics of a flow series, and the fraction of pairs with |du| >= 1 or |dv| >= 1.
pub fn flow_stats(du: &[f64], dv: &[f64]) -> (FlowStats, f64) {
    let pairs: Vec<(f64, f64)> = du
        .iter()
        .zip(dv)
        .map(|(&a, &b)| (a, b))
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .collect();
    let exceed = pairs
        .iter()
        .filter(|(a, b)| a.abs() >= 1.0 || b.abs() >= 1.0)
        .count();
    let p_exceed = if pairs.is_empty() {
        f64::NAN
    } else {
        exceed as f64 / pairs.len() as f64
    };
    (
        FlowStats {
            du: Moments::of(du),
            dv: Moments::of(dv),
        },
        p_exceed,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moments_of_a_small_series() {
        let m = Moments::of(&[1.0, 2.0, 3.0, 4.0, f64::NAN]);
        assert_eq!(m.count, 4);
        assert!((m.mean_px - 2.5).abs() < 1e-12);
        assert!((m.variance_px2 - 5.0 / 3.0).abs() < 1e-12);
        assert_eq!(m.max_abs_px, 4.0);
    }

    #[test]
    fn a_variance_of_one_sample_is_stored_as_null_and_reads_back_as_nan() {
        let m = Moments::of(&[1.5]);
        let text = serde_json::to_string(&m).unwrap();
        assert!(text.contains("\"variance_px2\":null"), "{text}");
        let back: Moments = serde_json::from_str(&text).unwrap();
        assert_eq!(back.mean_px, 1.5);
        assert!(back.variance_px2.is_nan() && back.std_px.is_nan());
    }

    #[test]
    fn exceedance_counts_either_axis() {
        let (_, p) = flow_stats(&[0.0, 1.0, -0.2, 0.1], &[0.0, 0.0, -1.5, 0.99]);
        assert!((p - 0.5).abs() < 1e-12);
    }
}
