//! Histograms on the 0.1 px grid (see the module doc of `stats` for the bin convention).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

pub const BIN_PX: f64 = 0.1;
/// 1 / BIN_PX, exact, so bin edges land where decimal intuition puts them (0.15 -> bin 2).
const BINS_PER_PX: f64 = 10.0;

/// Index of the bin holding `x_px`: bin i is centred on i * 0.1 px and covers [i - 0.5, i + 0.5) * 0.1.
pub fn bin_index(x_px: f64) -> i64 {
    (x_px * BINS_PER_PX + 0.5).floor() as i64
}

pub fn bin_center_px(index: i64) -> f64 {
    index as f64 / BINS_PER_PX
}

/// A 1-D histogram: `counts[j]` is the bin centred on `first_center_px + j * bin_px`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Histogram1d {
    pub first_center_px: f64,
    pub counts: Vec<u64>,
}

/// A joint histogram of (du, dv): `counts[row][col]`, rows are dv bins, columns du bins.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Histogram2d {
    pub du_first_center_px: f64,
    pub dv_first_center_px: f64,
    pub counts: Vec<Vec<u64>>,
}

/// Most cells a dense joint histogram may hold (rows x columns, empty cells included): 2000 x
/// 2000 bins, 200 px of flow per frame on each axis, 32 MB of counts. Flows that span more are
/// far beyond any tracking window, and their dense histogram (and its JSON) would exhaust memory.
pub const JOINT_CELLS_MAX: u64 = 4_000_000;

/// Cells of the dense joint histogram of (du, dv): the span of du's bins times dv's, over the
/// pairs where both are finite (0 when there are none).
pub fn joint_cells(du: &[f64], dv: &[f64]) -> u64 {
    let mut span = [(i64::MAX, i64::MIN); 2];
    for (&u, &v) in du
        .iter()
        .zip(dv)
        .filter(|(u, v)| u.is_finite() && v.is_finite())
    {
        for (s, x) in span.iter_mut().zip([u, v]) {
            let i = bin_index(x);
            *s = (s.0.min(i), s.1.max(i));
        }
    }
    span.iter()
        .map(|&(lo, hi)| if lo > hi { 0 } else { (hi - lo + 1) as u64 })
        .fold(1u64, |a, b| a.saturating_mul(b))
}

/// Sparse counts by bin index: the form KL and merging work on.
pub fn counts_1d(xs: &[f64]) -> BTreeMap<i64, u64> {
    let mut m = BTreeMap::new();
    for &x in xs.iter().filter(|x| x.is_finite()) {
        *m.entry(bin_index(x)).or_insert(0) += 1;
    }
    m
}

pub fn counts_2d(du: &[f64], dv: &[f64]) -> BTreeMap<(i64, i64), u64> {
    let mut m = BTreeMap::new();
    for (&u, &v) in du
        .iter()
        .zip(dv)
        .filter(|(u, v)| u.is_finite() && v.is_finite())
    {
        *m.entry((bin_index(u), bin_index(v))).or_insert(0) += 1;
    }
    m
}

impl Histogram1d {
    pub fn from_samples(xs: &[f64]) -> Self {
        let m = counts_1d(xs);
        let (Some((&lo, _)), Some((&hi, _))) = (m.first_key_value(), m.last_key_value()) else {
            return Self {
                first_center_px: 0.0,
                counts: Vec::new(),
            };
        };
        let counts = (lo..=hi).map(|i| m.get(&i).copied().unwrap_or(0)).collect();
        Self {
            first_center_px: bin_center_px(lo),
            counts,
        }
    }

    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }
}

impl Histogram2d {
    pub fn from_samples(du: &[f64], dv: &[f64]) -> Self {
        let m = counts_2d(du, dv);
        if m.is_empty() {
            return Self {
                du_first_center_px: 0.0,
                dv_first_center_px: 0.0,
                counts: Vec::new(),
            };
        }
        let (u_lo, u_hi) = m
            .keys()
            .fold((i64::MAX, i64::MIN), |(a, b), &(u, _)| (a.min(u), b.max(u)));
        let (v_lo, v_hi) = m
            .keys()
            .fold((i64::MAX, i64::MIN), |(a, b), &(_, v)| (a.min(v), b.max(v)));
        let mut counts = vec![vec![0u64; (u_hi - u_lo + 1) as usize]; (v_hi - v_lo + 1) as usize];
        for (&(u, v), &c) in &m {
            counts[(v - v_lo) as usize][(u - u_lo) as usize] = c;
        }
        Self {
            du_first_center_px: bin_center_px(u_lo),
            dv_first_center_px: bin_center_px(v_lo),
            counts,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bin_edges_follow_the_convention() {
        assert_eq!(bin_index(0.0), 0);
        assert_eq!(bin_index(-0.05), 0);
        assert_eq!(bin_index(0.0499), 0);
        assert_eq!(bin_index(0.05), 1);
        assert_eq!(bin_index(0.15), 2);
        assert_eq!(bin_index(-0.0501), -1);
        assert_eq!(bin_index(-0.15), -1);
        assert_eq!(bin_index(1.0), 10);
    }

    #[test]
    fn histograms_count_every_finite_sample_once() {
        let xs = [0.0, 0.02, -0.3, 0.31, f64::NAN];
        let h = Histogram1d::from_samples(&xs);
        assert_eq!(h.first_center_px, -0.3);
        assert_eq!(h.counts, vec![1, 0, 0, 2, 0, 0, 1]);
        assert_eq!(joint_cells(&[0.0, 0.1, 0.1], &[-0.1, 0.2, 0.2]), 2 * 4);
        assert_eq!(joint_cells(&[f64::NAN], &[0.0]), 0);
        let j = Histogram2d::from_samples(&[0.0, 0.1, 0.1], &[-0.1, 0.2, 0.2]);
        assert_eq!((j.du_first_center_px, j.dv_first_center_px), (0.0, -0.1));
        assert_eq!(
            j.counts,
            vec![vec![1, 0], vec![0, 0], vec![0, 0], vec![0, 2]]
        );
    }
}
