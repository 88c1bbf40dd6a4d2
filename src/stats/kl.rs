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

/// What the plug-in KL of `samples` measured values scores to first order when they come from
/// the model itself: (K - 1) / 2N over the K bins the sample occupies (Miller's bias of the
/// measured histogram). A record's KL below a few times this says little about the model.
pub fn plug_in_bias_nats(bins: usize, samples: usize) -> f64 {
    bins.saturating_sub(1) as f64 / (2.0 * samples.max(1) as f64)
}

/// A warning for a joint-histogram KL from too few measured pairs to tell models apart: when
/// the first-order bias [`plug_in_bias_nats`] exceeds [`KL_BIAS_WARN_NATS`].
pub fn small_sample_warning(measured: (&[f64], &[f64])) -> Option<String> {
    // The measured histogram's bias: how long or wide the simulation is does not enter.
    let p = counts_2d(measured.0, measured.1);
    let n: u64 = p.values().sum();
    let bias = plug_in_bias_nats(p.len(), n as usize);
    (n > 0 && bias > KL_BIAS_WARN_NATS).then(|| {
        format!(
            "the KL rests on {n} measured pair(s) over {} occupied 0.1 px bins: from so few, \
             a record drawn from the model itself would score about (K - 1) / 2N = {bias:.2} \
             nats, so the KL says little about the model; measure a longer record",
            p.len()
        )
    })
}

/// Above this first-order bias a KL is flagged as resting on too few pairs: about the
/// divergence of N(0, 1) from N(0, 1.4^2); the paper's 5000-frame records sit near 0.04.
pub const KL_BIAS_WARN_NATS: f64 = 0.1;

/// The plug-in KL's sampling floor, simulated: the mean over `runs` (records of one model, each
/// as long as the data) of D(run || the other runs pooled). The plug-in estimate is biased up by
/// about (K - 1) / 2N for K bins and N samples even when the data come from the model itself; on
/// a sparse joint histogram (K near N / 10) that asymptotic value is too low, so it is simulated.
/// KL minus this floor estimates the divergence the record can show; the runs' spread is the
/// spread of a record's KL (wider than multinomial counts give, as flows are correlated in time).
/// NaN for fewer than 2 runs or an empty one. Each run is scored against one run fewer than the
/// data is (31 against 32 in the audit): a difference of about 1/N_runs^2 of the floor.
pub fn sampling_floor<K: Ord + Copy>(runs: &[BTreeMap<K, u64>]) -> SamplingFloor {
    if runs.len() < 2 {
        return SamplingFloor {
            mean_nats: f64::NAN,
            sd_nats: f64::NAN,
        };
    }
    let pooled = pool_counts(runs);
    let each: Vec<f64> = runs
        .iter()
        .map(|run| {
            let mut others = pooled.clone();
            for (k, c) in run {
                let left = others.get_mut(k).expect("pooled holds every run's bins");
                *left -= c;
                if *left == 0 {
                    others.remove(k);
                }
            }
            kl_counts_nats(run, &others)
        })
        .collect();
    let n = each.len() as f64;
    let mean_nats = each.iter().sum::<f64>() / n;
    let var = each.iter().map(|d| (d - mean_nats).powi(2)).sum::<f64>() / (n - 1.0);
    SamplingFloor {
        mean_nats,
        sd_nats: var.sqrt(),
    }
}

/// The bin counts of several runs added up.
pub fn pool_counts<K: Ord + Copy>(runs: &[BTreeMap<K, u64>]) -> BTreeMap<K, u64> {
    let mut pooled = BTreeMap::new();
    for run in runs {
        for (&k, &c) in run {
            *pooled.entry(k).or_insert(0u64) += c;
        }
    }
    pooled
}

/// What a record drawn from the model itself scores: mean and sd over the model's runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SamplingFloor {
    /// Null with fewer than two runs.
    #[schema(nullable)]
    pub mean_nats: f64,
    #[schema(nullable)]
    pub sd_nats: f64,
}

/// One divergence in both conventions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct KlPair {
    /// Null when either series has no finite value.
    #[schema(nullable)]
    pub kl_nats: f64,
    #[schema(nullable)]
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
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Kl {
    /// Null when either series has no finite value.
    #[schema(nullable)]
    pub kl_nats: f64,
    #[schema(nullable)]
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

    fn normal_records(
        sd: f64,
        n: usize,
        records: usize,
        rng: &mut rand_chacha::ChaCha8Rng,
    ) -> Vec<Vec<f64>> {
        let d = Normal::new(0.0, sd).unwrap();
        (0..records)
            .map(|_| (0..n).map(|_| d.sample(rng)).collect())
            .collect()
    }

    #[test]
    fn sampling_floor_is_what_a_record_of_the_model_itself_scores() {
        // A sparse joint histogram, as in an audit: 2500 pairs on 0.1 px bins.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (du, dv) = (
            normal_records(0.2, 2500, 72, &mut rng),
            normal_records(0.25, 2500, 72, &mut rng),
        );
        let joint: Vec<_> = du.iter().zip(&dv).map(|(u, v)| counts_2d(u, v)).collect();
        let (model_runs, fresh) = joint.split_at(32);
        let floor = sampling_floor(model_runs).mean_nats;
        let pooled = pool_counts(model_runs);
        let scored = fresh
            .iter()
            .map(|r| kl_counts_nats(r, &pooled))
            .sum::<f64>()
            / fresh.len() as f64;
        assert!(floor > 0.02, "floor {floor}");
        assert!(
            (scored - floor).abs() <= 0.05 * floor,
            "fresh records score {scored}, floor {floor}"
        );
        assert!(sampling_floor(&joint[..1]).mean_nats.is_nan());
    }

    #[test]
    fn kl_above_the_floor_estimates_the_true_divergence() {
        // Model N(0, 0.25^2), records of 2500 samples. Near the model, where a gain is decided,
        // KL minus the floor is the binned divergence; the plain KL is off by the floor. Far from
        // it the data's own bias differs from the model's (other bins are occupied): there the
        // correction is good to half the floor.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
        let model: Vec<_> = normal_records(0.25, 2500, 32, &mut rng)
            .iter()
            .map(|r| counts_1d(r))
            .collect();
        let floor = sampling_floor(&model).mean_nats;
        assert!(floor > 0.002, "floor {floor}");
        let pooled = pool_counts(&model);
        // Bins past 1.5 px (5 sd of the data) carry no mass (and the model's underflow).
        let within = |p: Vec<f64>| p[85..=115].to_vec();
        for (sd, tolerance) in [(0.25, 0.15), (0.26, 0.15), (0.3, 0.5)] {
            let data = normal_records(sd, 2500, 200, &mut rng);
            let plain = data
                .iter()
                .map(|r| kl_counts_nats(&counts_1d(r), &pooled))
                .sum::<f64>()
                / data.len() as f64;
            let truth =
                kl_probabilities_nats(&within(binned_normal(sd)), &within(binned_normal(0.25)));
            let above = plain - floor;
            assert!(
                (above - truth).abs() <= tolerance * floor,
                "sd {sd}: plain {plain} floor {floor} truth {truth}"
            );
            assert!(
                plain - truth > 0.5 * floor,
                "sd {sd}: plain {plain} truth {truth}"
            );
        }
    }

    #[test]
    fn smoothing_keeps_disjoint_supports_finite() {
        let p = counts_1d(&[0.0, 0.0, 0.1]);
        let q = counts_1d(&[5.0, 5.0]);
        // P = {2/3, 1/3} on bins 0 and 1; Q's two counts at bin 50, a pseudo-count of 0.5 on
        // each of the 3 bins of the union: Q = 0.5 / 3.5 = 1/7 on both of P's bins.
        let d = kl_counts_nats(&p, &q);
        let by_hand = 2.0 / 3.0 * (14.0_f64 / 3.0).ln() + 1.0 / 3.0 * (7.0_f64 / 3.0).ln();
        assert!((d - by_hand).abs() < 1e-12, "{d} vs {by_hand}");
        assert!((d - 1.30940).abs() < 1e-5);
    }

    #[test]
    fn a_kl_from_few_scattered_pairs_is_flagged_and_a_long_records_is_not() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut draw = |n: usize| -> Vec<f64> {
            let d = Normal::new(0.0, 0.3).unwrap();
            (0..n).map(|_| d.sample(&mut rng)).collect()
        };
        let (short_u, short_v) = (draw(50), draw(50));
        let warning = small_sample_warning((&short_u, &short_v)).unwrap();
        assert!(
            warning.contains("the KL rests on 50 measured pair(s)"),
            "{warning}"
        );
        let (long_u, long_v) = (draw(4999), draw(4999));
        assert_eq!(small_sample_warning((&long_u, &long_v)), None);
        assert_eq!(plug_in_bias_nats(401, 5000), 0.04);
    }

    #[test]
    fn flow_kl_by_hand_joint_and_marginals_in_both_conventions() {
        // Measured pairs (0, 0) and (0.1, 0); simulated (0, 0) three times. Joint: P = 1/2 on
        // two bins; Q = (3 + 0.5) / 4 and 0.5 / 4 over the union's 2 bins. D(P || Q), not
        // D(Q || P) (which would be 0.693 nats here).
        let kl = kl_flows((&[0.0, 0.1], &[0.0, 0.0]), (&[0.0; 3], &[0.0; 3]));
        let by_hand = 0.5 * (0.5_f64 / 0.875).ln() + 0.5 * (0.5_f64 / 0.125).ln();
        assert!((kl.kl_nats - by_hand).abs() < 1e-12, "{kl:?}");
        assert!((kl.kl_nats - 0.41334).abs() < 1e-5);
        // The paper's convention: bits over the bin's area, 0.01 px^2 joint, 0.1 px marginal.
        assert!((kl.kl_paper - 59.633).abs() < 1e-3, "{kl:?}");
        assert!((kl.du.kl_nats - by_hand).abs() < 1e-12);
        assert!((kl.du.kl_paper - 5.9633).abs() < 1e-4, "{kl:?}");
        // dv: every value in the one bin on both sides.
        assert_eq!(kl.dv.kl_nats, 0.0);
    }
}
