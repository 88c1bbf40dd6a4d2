//! The model audit: where the simulation disagrees with measured data, which physical effect
//! explains it, and how much the extended model gains. Pure: no I/O, no async; randomness comes
//! from the nominal scenario's seed.
//!
//! Conventions (stated once here):
//! - A *signature* is a statistic of a flow series with a null distribution simulated from the
//!   calibrated baseline (`null_simulations` seeds split from the scenario seed). Its z-score is
//!   (statistic - null mean) / null sd.
//! - Selection: an effect with k fitted parameters is claimed when its signature has
//!   z > max([`Z_CLAIM`], sqrt(k ln N)) (N flow pairs): z^2 is the signature's likelihood-ratio
//!   statistic and k ln N the BIC penalty of the extra parameters.
//! - A z-score's own standard error, from its null's finite size: sqrt((1 + z^2 / 2) / M) for M
//!   null simulations (the null mean's error sd / sqrt(M) and the null sd's, about
//!   sd / sqrt(2M), carried through z; [`z_standard_error`]).
//! - Confidence = 1 / (1 + exp(-(z^2 - k ln N) / 2)) (the BIC approximation of the posterior
//!   probability at even prior odds), capped at M / (M + 1) for M null simulations (the null
//!   cannot vouch for rarer events than it has samples for), times Phi((z - threshold) / z_sd):
//!   the chance that the null's own sampling error has not carried z across the threshold, so a
//!   claim that another seed's null might not make is not stated with near certainty.
//! - KL: D(measured || model) on the joint (du, dv) 0.1 px histogram ([`crate::stats::kl`]),
//!   the model's histogram pooled over [`KL_SIMULATIONS`] seeds. Held out: the model (effect
//!   parameters and calibration) is fitted on the first half of the record and scored on the
//!   second half.

pub mod blind;
pub mod body_resonance;
pub mod camera_roll;
pub mod flows;
pub mod illumination;
pub mod model;
pub mod road_impulses;
pub mod road_waviness;
pub mod signatures;
pub mod speed_amplitude;
pub mod transmitter_offset;
pub mod vibration_mode;

use serde::Serialize;
use serde_json::Value;

use crate::stats::kl::SamplingFloor;

/// Phi(x), where the audit's confidences read it.
pub use crate::stats::tail::standard_normal_cdf;
pub use flows::{audit_flows, FlowAuditOptions};
pub use illumination::audit_illumination;

/// `x` with `digits` significant digits, for evidence sentences ("0.00042", "0.093", "12").
pub fn significant_digits(x: f64, digits: i32) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let decimals = (digits - 1 - x.abs().log10().floor() as i32).max(0) as usize;
    format!("{x:.decimals$}")
}

/// The results of parallel runs in index order, or the error of the lowest-indexed run that
/// failed: a parallel `collect` into `Result` keeps whichever error came first in time, and the
/// message (a frame, a seed's draw) must not depend on the thread count.
pub fn in_order<T>(results: Vec<Result<T, AuditError>>) -> Result<Vec<T>, AuditError> {
    results.into_iter().collect()
}

/// Smallest z-score at which a signature counts as evidence at all.
pub const Z_CLAIM: f64 = 5.0;
/// Seeds pooled into a model's histogram for KL: 32 runs put about 32 model samples behind every
/// data sample, so the model's sampling noise adds about 1/32 to the data's floor of about
/// (K - 1) / 2N nats (K occupied bins, N data pairs), and the pseudo-count is negligible.
pub const KL_SIMULATIONS: usize = 32;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    /// The calibrated baseline explains every signature.
    Consistent,
    /// At least one finding or unexplained signature.
    Discrepant,
}

/// One claimed effect.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct Finding {
    pub effect: &'static str,
    pub confidence: f64,
    pub params: Value,
    pub evidence: String,
    /// The signature's z-score against the null (what the confidence rests on).
    pub z: f64,
    /// The z-score's standard error from the null's finite size ([`z_standard_error`]); 0 where
    /// the statistic has no simulated null (the illumination audit's likelihood ratios).
    pub z_sd: f64,
    /// The series the deciding signature was read from, for a figure: {`title`, `x_label`,
    /// `y_label`, `x`, `y`, optional `model` (on the same x), `mark_x`, `log_y`}.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub signature: Option<Value>,
}

/// A residual signature no catalogued effect explains.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct Unexplained {
    pub signature: &'static str,
    pub z: f64,
    /// As [`Finding::z_sd`].
    pub z_sd: f64,
    pub evidence: String,
}

/// KL of the baseline and the extended model against the data, nats and the paper's convention.
#[derive(Debug, Clone, Copy, Serialize, utoipa::ToSchema)]
pub struct KlSummary {
    pub baseline_nats: f64,
    pub extended_nats: f64,
    pub held_out_baseline_nats: f64,
    pub held_out_extended_nats: f64,
    pub baseline_paper: f64,
    pub extended_paper: f64,
    pub held_out_baseline_paper: f64,
    pub held_out_extended_paper: f64,
    /// Flow audits: the KL a record as long as the data, drawn from each model itself, scores
    /// ([`crate::stats::kl::sampling_floor`] over the KL runs). KL minus this floor is the
    /// misfit the record can show; within about two sds of it the histogram cannot tell that
    /// model from the data.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sampling_floor: Option<SamplingFloors>,
    /// Flow audits: the 1-D KLs of du and of dv alone (the paper's histograms, same bins and
    /// smoothing): which axis carries the misfit.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub marginal: Option<Marginals>,
    /// Flow audits: the divergence (nats) of the data's flow spectra from each model's, shape
    /// only (each PSD normalised over the search band, `details.band_hz`; du's and dv's summed): what the
    /// histogram KL cannot see, e.g. a vibration mode of the same variance as the motion it
    /// replaces.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spectral: Option<ModelScores>,
}

/// The KL of each image axis alone.
#[derive(Debug, Clone, Copy, Serialize, utoipa::ToSchema)]
pub struct Marginals {
    pub du: ModelScores,
    pub dv: ModelScores,
}

/// The KL's sampling floor of each model, in-sample and held out.
#[derive(Debug, Clone, Copy, Serialize, utoipa::ToSchema)]
pub struct SamplingFloors {
    pub baseline: SamplingFloor,
    pub extended: SamplingFloor,
    pub held_out_baseline: SamplingFloor,
    pub held_out_extended: SamplingFloor,
}

/// One measure for each model against the data, in-sample and held out (nats).
#[derive(Debug, Clone, Copy, Serialize, utoipa::ToSchema)]
pub struct ModelScores {
    pub baseline_nats: f64,
    pub extended_nats: f64,
    pub held_out_baseline_nats: f64,
    pub held_out_extended_nats: f64,
}

/// The result of an audit.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct AuditReport {
    pub verdict: Verdict,
    pub findings: Vec<Finding>,
    pub unexplained: Vec<Unexplained>,
    pub kl: KlSummary,
    /// Everything else worth showing: calibration, signatures, the extended model.
    pub details: Value,
    /// Data for figures, serialised as top-level fields: `histograms` (flow audits), `rows`,
    /// `extended_rows`, `measured` (illumination audits); the report pages draw them.
    #[serde(flatten)]
    pub figure_data: serde_json::Map<String, Value>,
}

/// Bad measured data, named by field or row.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct AuditError {
    pub field: String,
    pub message: String,
}

impl AuditError {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            message: message.into(),
        }
    }
}

/// The confidence rule of the module doc.
pub fn confidence(z: f64, k_params: usize, n: usize, null_simulations: usize) -> f64 {
    let lr = z * z - k_params as f64 * (n as f64).ln();
    let bic = 1.0 / (1.0 + (-lr / 2.0).exp());
    let cap = null_simulations as f64 / (null_simulations as f64 + 1.0);
    let margin = (z - z_threshold(k_params, n)) / z_standard_error(z, null_simulations);
    bic.min(cap) * standard_normal_cdf(margin)
}

/// The standard error of a z-score (statistic - null mean) / null sd whose mean and sd come from
/// `null_simulations` draws of a roughly normal null: var(mean) = sd^2 / M and
/// var(sample sd) ~ sd^2 / 2M, so var(z) ~ (1 + z^2 / 2) / M. The data's own statistic is taken
/// as fixed; where it is read against the null's mean spectrum its error adds to this.
pub fn z_standard_error(z: f64, null_simulations: usize) -> f64 {
    ((1.0 + 0.5 * z * z) / null_simulations.max(1) as f64).sqrt()
}

/// A note for an evidence sentence when z lies within two of its standard errors of the claim
/// threshold: whether the signature is claimed then rests on the null's draw.
pub fn near_threshold_note(z: f64, threshold: f64, null_simulations: usize) -> Option<String> {
    let sd = z_standard_error(z, null_simulations);
    ((z - threshold).abs() < 2.0 * sd).then(|| {
        format!(
            "; z = {z:.1} +- {sd:.1} lies within two of its standard errors of the claim \
             threshold {threshold:.1}, so a null drawn from other seeds may decide otherwise \
             (more `null_simulations` narrow it)"
        )
    })
}

/// The z threshold of the selection rule for an effect with `k_params` parameters.
pub fn z_threshold(k_params: usize, n: usize) -> f64 {
    Z_CLAIM.max((k_params as f64 * (n as f64).ln()).sqrt())
}

/// Sorts findings by confidence, then by z (both descending).
pub fn sort_findings(findings: &mut [Finding]) {
    findings.sort_by(|a, b| {
        b.confidence
            .total_cmp(&a.confidence)
            .then(b.z.total_cmp(&a.z))
    });
}

#[cfg(test)]
mod digits_tests {
    #[test]
    fn evidence_numbers_keep_their_significant_digits() {
        assert_eq!(super::significant_digits(0.000423, 2), "0.00042");
        assert_eq!(super::significant_digits(-0.0932, 2), "-0.093");
        assert_eq!(super::significant_digits(12.3, 2), "12");
        assert_eq!(super::significant_digits(0.0, 2), "0");
    }
}

#[cfg(test)]
mod z_tests {
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    use super::*;

    /// The standard error of a z-score read against M null draws is the spread its draws give:
    /// a statistic 6 sds out, z recomputed against 2000 independent nulls of 96.
    #[test]
    fn a_z_scores_standard_error_is_the_spread_of_its_nulls() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (m, x) = (96, 6.0);
        let zs: Vec<f64> = (0..2000)
            .map(|_| {
                let null: Vec<f64> = (0..m).map(|_| StandardNormal.sample(&mut rng)).collect();
                let (mean, sd) = signatures::null_moments(&null, 0.0);
                (x - mean) / sd
            })
            .collect();
        let mean = zs.iter().sum::<f64>() / zs.len() as f64;
        let spread = (zs.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / 1999.0).sqrt();
        let said = z_standard_error(x, m);
        assert!(
            (spread / said - 1.0).abs() < 0.1,
            "spread {spread}, said {said}"
        );
    }

    /// A claim at the threshold is a coin toss for another null, whatever the BIC says; far
    /// past it the confidence is the BIC's, capped by the null's size.
    #[test]
    fn the_confidence_falls_to_half_at_the_threshold() {
        let n = 5000;
        let at = z_threshold(2, n);
        assert!((confidence(at, 2, n, 96) - 0.5 * (96.0 / 97.0)).abs() < 0.01);
        assert!((confidence(20.0, 2, n, 96) - 96.0 / 97.0).abs() < 1e-9);
        assert!(confidence(at + 0.3, 2, n, 24) < confidence(at + 0.3, 2, n, 96));
        assert!(near_threshold_note(at + 0.3, at, 96).is_some());
        assert!(near_threshold_note(at + 3.0, at, 96).is_none());
    }
}
