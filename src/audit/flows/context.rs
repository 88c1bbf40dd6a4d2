//! What every step of the flow audit asks of the record and the simulations: a model calibrated
//! over a range of the record, simulations of it measured as the data were, a null distribution
//! of its signatures, and its scores against the data.

use std::ops::Range;

use rayon::prelude::*;

use super::{cancelled, FlowAuditOptions};
use crate::audit::model::{
    calibrate, detect_resolution_px, simulate, split_seed, Effect, ImageAxis, Measurement, Model,
};
use crate::audit::signatures::{
    band, segment_len, stats, variance_spread, variance_windows, Geometry, Stats,
};
use crate::audit::{in_order, AuditError, KL_SIMULATIONS};
use crate::physics::motion::Flows;
use crate::physics::scenario::Scenario;
use crate::progress::Progress;
use crate::stats::histogram::{counts_1d, counts_2d, BIN_PX};
use crate::stats::kl::{kl_counts_nats, pool_counts, sampling_floor, KlPair, SamplingFloor};
use crate::stats::spectrum::{shape_divergence_nats, welch};

pub(super) struct Context<'a> {
    pub nominal: &'a Scenario,
    pub measured: &'a Flows,
    /// How the data were measured; every simulation is measured alike.
    pub measurement: Measurement<'a>,
    calibration_seeds: Vec<u64>,
    pub progress: &'a Progress,
    /// Simulations per null distribution.
    pub m_null: usize,
}

impl<'a> Context<'a> {
    pub fn new(
        nominal: &'a Scenario,
        measured: &'a Flows,
        options: &FlowAuditOptions<'a>,
        progress: &'a Progress,
    ) -> Self {
        Self {
            nominal,
            measured,
            measurement: Measurement {
                resolution_px: detect_resolution_px(measured, options.bridged),
                gyro: options.gyro,
                bridged: options.bridged,
            },
            calibration_seeds: (0..options.calibration_seeds.max(1) as u64)
                .map(|i| split_seed(nominal.seed, i))
                .collect(),
            progress,
            m_null: options.null_simulations.max(4),
        }
    }

    /// Flow pairs in the record.
    pub fn n(&self) -> usize {
        self.measured.du.len()
    }

    /// The seed of the baseline's i-th null run (and KL run).
    pub fn null_seed(&self, i: usize) -> u64 {
        split_seed(self.nominal.seed, 1000 + i as u64)
    }

    /// The seed of the extended model's i-th KL run.
    pub fn ext_seed(&self, i: usize) -> u64 {
        split_seed(self.nominal.seed, 2000 + i as u64)
    }

    /// One simulation of `s` as the data were measured; a cancelled job stops here, so a
    /// cancel takes effect within one simulation however long the record.
    pub fn simulate(&self, s: &Scenario, seed: u64) -> Result<Flows, AuditError> {
        if self.progress.is_cancelled() {
            return Err(cancelled(crate::progress::Cancelled));
        }
        simulate(s, seed, self.measurement)
    }

    /// The nominal model with `effects`, its vibration scaled to the record's variances over
    /// `range`.
    pub fn calibrate(&self, effects: &[Effect], range: Range<usize>) -> Result<Model, AuditError> {
        if self.progress.is_cancelled() {
            return Err(cancelled(crate::progress::Cancelled));
        }
        calibrate(
            self.nominal,
            effects,
            self.measured,
            range,
            &self.calibration_seeds,
            self.measurement,
        )
    }

    /// The scenario of a model calibrated over `range` with `with` and one more effect.
    pub fn model_with(
        &self,
        with: Vec<Effect>,
        range: Range<usize>,
    ) -> impl Fn(&Effect) -> Result<Scenario, AuditError> + Sync + '_ {
        move |e: &Effect| {
            let mut effects = with.clone();
            effects.push(e.clone());
            Ok(self
                .calibrate(&effects, range.clone())?
                .scenario(self.nominal))
        }
    }

    /// The signatures over `range` of `runs` simulations of `s` (a null distribution).
    pub fn null_stats(
        &self,
        s: &Scenario,
        runs: usize,
        seed: impl Fn(usize) -> u64 + Sync,
        range: Range<usize>,
        geometry: &Geometry,
    ) -> Result<Vec<Stats>, AuditError> {
        let runs = (0..runs)
            .into_par_iter()
            .map(|j| {
                let flows = self.simulate(s, seed(j))?;
                Ok(stats(&flows, range.clone(), geometry, s.fps))
            })
            .collect::<Vec<_>>();
        in_order(runs)
    }

    /// A null for the model with one effect, over the whole record: the signatures of its
    /// simulations.
    pub fn null_with(&self, e: &Effect, geometry: &Geometry) -> Result<Vec<Stats>, AuditError> {
        let n = self.n();
        let s = self.model_with(Vec::new(), 0..n)(e)?;
        self.null_stats(&s, self.m_null, |i| self.null_seed(i), 0..n, geometry)
    }

    /// KL of the record over `range` against the model's flows over the same range, pooled over
    /// [`KL_SIMULATIONS`] seeds: so many that the model's histogram is close to its expectation
    /// and only the data's side carries a sampling floor. Also the divergence of the spectral
    /// shapes over the search band, du's and dv's summed, against the runs' mean spectra. With
    /// `stationarity`, each run's variance spreads too (the null the in-sample check needs).
    pub fn kl(
        &self,
        model: &Model,
        seed: impl Fn(usize) -> u64 + Sync,
        range: Range<usize>,
        stationarity: bool,
    ) -> Result<Scores, AuditError> {
        let measured = self.measured;
        let s = model.scenario(self.nominal);
        let runs: Vec<Flows> = in_order(
            (0..KL_SIMULATIONS)
                .into_par_iter()
                .map(|i| self.simulate(&s, seed(i)))
                .collect(),
        )?;
        let joint = |f: &Flows| counts_2d(&f.du[range.clone()], &f.dv[range.clone()]);
        let run_counts: Vec<_> = runs.iter().map(joint).collect();
        let pooled = pool_counts(&run_counts);
        let kl = KlPair::from_nats(kl_counts_nats(&joint(measured), &pooled), BIN_PX * BIN_PX);
        let fps = self.nominal.fps;
        let seg = segment_len(range.len());
        let mut spectral_nats = 0.0;
        let mut marginal_nats = [0.0; 2];
        let windows = variance_windows(range.len(), fps);
        let mut variance_spreads = [Vec::new(), Vec::new()];
        for axis in [ImageAxis::U, ImageAxis::V] {
            if stationarity {
                variance_spreads[axis as usize] = runs
                    .iter()
                    .map(|f| variance_spread(&axis.flows(f)[range.clone()], windows))
                    .collect();
            }
            let of = |f: &Flows| counts_1d(&axis.flows(f)[range.clone()]);
            let runs_1d: Vec<_> = runs.iter().map(of).collect();
            marginal_nats[axis as usize] = kl_counts_nats(&of(measured), &pool_counts(&runs_1d));
            let data = welch(&axis.flows(measured)[range.clone()], fps, seg);
            let mut mean = vec![0.0; data.psd.len()];
            for f in &runs {
                for (m, p) in mean
                    .iter_mut()
                    .zip(welch(&axis.flows(f)[range.clone()], fps, seg).psd)
                {
                    *m += p / runs.len() as f64;
                }
            }
            spectral_nats += shape_divergence_nats(
                &data.psd,
                &mean,
                &band(&data, self.measurement.band_hi_hz(fps)),
            );
        }
        Ok(Scores {
            nats: kl.kl_nats,
            paper: kl.kl_paper,
            floor: sampling_floor(&run_counts),
            marginal_nats,
            spectral_nats,
            variance_spreads,
        })
    }
}

/// One model's scores against the data: the joint histogram KL (nats, paper convention), the KL
/// a record of the model itself scores (the estimate's sampling floor), the marginals' KLs and
/// the spectral-shape divergence (nats).
pub(super) struct Scores {
    pub nats: f64,
    pub paper: f64,
    pub floor: SamplingFloor,
    /// The 1-D KLs of du and dv (the paper's histograms).
    pub marginal_nats: [f64; 2],
    pub spectral_nats: f64,
    /// Each run's [`variance_spread`] of du and dv: the model's null for the stationarity
    /// signature (empty unless asked for).
    pub variance_spreads: [Vec<f64>; 2],
}
