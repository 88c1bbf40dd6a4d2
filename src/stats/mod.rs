//! Pure statistics of flow series. Conventions (stated once here, tested in each file):
//! - Histograms: bin width 0.1 px, bins centred on multiples of 0.1 px; the bin of 0 covers
//!   [-0.05, 0.05). Joint histograms use the same bins on both axes.
//! - Variances are unbiased (divide by n - 1).
//! - KL: D(P || Q), P = measured, Q = simulated, in nats; empty bins of Q are smoothed with a
//!   pseudo-count of 0.5 on every bin of the union of both supports (see `kl`). The paper's
//!   convention is reported alongside: log base 2 on densities, i.e. KL_bits / bin area.
//! - Spectra: one-sided Welch power spectral density, Hann window, 50 % overlap, units of the
//!   series squared per Hz; the DFT is unnormalised and the scaling is explicit (see `spectrum`).

pub mod histogram;
pub mod kl;
pub mod moments;
pub mod optimise;
pub mod spectrum;
pub mod tail;

pub use histogram::{Histogram1d, Histogram2d, BIN_PX};
pub use kl::{kl_flows, Kl, KlPair};
pub use moments::{flow_stats, FlowStats, Moments};
