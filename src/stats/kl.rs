//! Kullback-Leibler divergence between flow histograms on the 0.1 px bins.
//!
//! `kl_nats` = D(P || Q) = sum_i P_i ln(P_i / Q_i) with P the measured histogram and Q the
//! simulated one. P_i = p_i / N_p. Q gets a pseudo-count of [`PSEUDO_COUNT`] on every bin of the
//! union of both supports, Q_i = (q_i + 0.5) / (N_q + 0.5 K), so a measured bin the simulation
//! never hit costs a finite amount instead of infinity.
//!
//! `kl_paper` is the paper's convention: log base 2 summed over densities (probabilities / bin
//! area), which is KL_bits / bin area: / 0.1 for a 1-D marginal, / 0.01 for the joint (du, dv).
//! It gives 0.123 for N(0,1) vs N(0,1.1^2) and 0.426 for N(0,1) vs N(0,1.2^2).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::histogram::{counts_1d, counts_2d, BIN_PX};

pub const PSEUDO_COUNT: f64 = 0.5;

/// Divergence from probabilities given bin by bin (both sum to 1, Q > 0 wherever P > 0).
pub fn kl_probabilities_nats(p: &[f64], q: &[f64]) -> f64 {
    p.iter()
        .zip(q)
        .filter(|(&pi, _)| pi > 0.0)
        .map(|(&pi, &qi)| pi * (pi / qi).ln())
        .sum()
}

/// D(P || Q) in nats from sparse bin counts, with the smoothing of the module doc.
pub fn kl_counts_nats<K: Ord + Copy>(p: &BTreeMap<K, u64>, q: &BTreeMap<K, u64>) -> f64 {
    let n_p: u64 = p.values().sum();
    let n_q: u64 = q.values().sum();
    if n_p == 0 {
        return f64::NAN;
    }
    let support = p
        .keys()
        .chain(q.keys())
        .collect::<std::collections::BTreeSet<_>>()
        .len() as f64;
    let q_total = n_q as f64 + PSEUDO_COUNT * support;
    p.iter()
        .filter(|(_, &c)| c > 0)
        .map(|(k, &c)| {
            let pi = c as f64 / n_p as f64;
            let qi = (q.get(k).copied().unwrap_or(0) as f64 + PSEUDO_COUNT) / q_total;
            pi * (pi / qi).ln()
        })
        .sum()
}

/// One divergence in both conventions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct KlPair {
    pub kl_nats: f64,
    pub kl_paper: f64,
}

impl KlPair {
    pub fn from_nats(kl_nats: f64, bin_area: f64) -> Self {
        Self {
            kl_nats,
            kl_paper: kl_nats / std::f64::consts::LN_2 / bin_area,
        }
    }
}

/// KL of a measured flow series against a simulated one: the joint (du, dv) histogram at the
/// top level, and each marginal.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Kl {
    pub kl_nats: f64,
    pub kl_paper: f64,
    pub du: KlPair,
    pub dv: KlPair,
}

pub fn kl_flows(measured: (&[f64], &[f64]), simulated: (&[f64], &[f64])) -> Kl {
    let joint = KlPair::from_nats(
        kl_counts_nats(
            &counts_2d(measured.0, measured.1),
            &counts_2d(simulated.0, simulated.1),
        ),
        BIN_PX * BIN_PX,
    );
    Kl {
        kl_nats: joint.kl_nats,
        kl_paper: joint.kl_paper,
        du: KlPair::from_nats(
            kl_counts_nats(&counts_1d(measured.0), &counts_1d(simulated.0)),
            BIN_PX,
        ),
        dv: KlPair::from_nats(
            kl_counts_nats(&counts_1d(measured.1), &counts_1d(simulated.1)),
            BIN_PX,
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::histogram::bin_center_px;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    fn phi(x: f64) -> f64 {
        0.5 * (1.0 + libm::erf(x / std::f64::consts::SQRT_2))
    }

    fn binned_normal(sd: f64) -> Vec<f64> {
        (-100..=100)
            .map(|i| {
                let c = bin_center_px(i);
                phi((c + 0.05) / sd) - phi((c - 0.05) / sd)
            })
            .collect()
    }

    #[test]
    fn papers_reference_divergences() {
        let p = binned_normal(1.0);
        for (sd, want_paper, want_nats) in [(1.1, 0.123, 0.0085), (1.2, 0.426, 0.0295)] {
            let nats = kl_probabilities_nats(&p, &binned_normal(sd));
            let pair = KlPair::from_nats(nats, BIN_PX);
            assert!(
                (pair.kl_paper - want_paper).abs() <= 0.002,
                "sd {sd}: kl_paper {}",
                pair.kl_paper
            );
            assert!(
                (pair.kl_nats - want_nats).abs() <= 0.0005,
                "sd {sd}: kl_nats {}",
                pair.kl_nats
            );
        }
    }

    #[test]
    fn sampled_histograms_give_the_same_reference_values() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let draw = |sd: f64, rng: &mut rand_chacha::ChaCha8Rng| -> Vec<f64> {
            let n = Normal::new(0.0, sd).unwrap();
            (0..400_000).map(|_| n.sample(rng)).collect()
        };
        let p = draw(1.0, &mut rng);
        let q = draw(1.2, &mut rng);
        let nats = kl_counts_nats(&counts_1d(&p), &counts_1d(&q));
        assert!((nats - 0.0295).abs() <= 0.0015, "{nats}");
        assert!(kl_counts_nats(&counts_1d(&p), &counts_1d(&p)).abs() < 1e-3);
    }

    #[test]
    fn smoothing_keeps_disjoint_supports_finite() {
        let p = counts_1d(&[0.0, 0.0, 0.1]);
        let q = counts_1d(&[5.0, 5.0]);
        let d = kl_counts_nats(&p, &q);
        assert!(d.is_finite() && d > 1.0);
    }
}
