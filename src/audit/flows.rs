//! The flow audit: calibrate the baseline, compare every signature with its null, fit the
//! effects the signatures point to, select with the penalty of `super`, and measure the gain.

use rayon::prelude::*;
use serde_json::json;

use super::model::{
    calibrate, detect_resolution_px, simulate, split_seed, Effect, ImageAxis, Measurement, Model,
};
use super::signatures::{
    band, null_moments, peak, roll_step_var_rad2, segment_len, stats, variance_spread,
    variance_windows, window_variances, Geometry, Peak, Stats,
};
use super::{
    body_resonance, camera_roll, confidence, near_threshold_note, road_impulses, road_waviness,
    significant_digits, sort_findings, speed_amplitude, transmitter_offset, vibration_mode,
    z_standard_error, z_threshold, AuditError, AuditReport, Finding, KlSummary, Marginals,
    ModelScores, SamplingFloors, Unexplained, Verdict, KL_SIMULATIONS, Z_CLAIM,
};
use crate::measure::sampling::Gyro;
use crate::physics::motion::Flows;
use crate::physics::scenario::Scenario;
use crate::progress::Progress;
use crate::stats::histogram::{counts_1d, counts_2d, BIN_PX};
use crate::stats::kl::{kl_counts_nats, pool_counts, sampling_floor, KlPair, SamplingFloor};
use crate::stats::spectrum::{shape_divergence_nats, welch};
use crate::stats::Histogram1d;

/// Fewest flow pairs an audit accepts: four Welch segments of 64 and a usable null.
pub const MIN_FLOWS: usize = 256;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlowAuditOptions<'a> {
    /// Simulations of the calibrated baseline that make each signature's null distribution (24
    /// by default). Each z carries its standard error, about sqrt((1 + z^2 / 2) / M); on a real
    /// record a borderline signature (z near 5) read 4.3-8.2 as the scenario seed changed at 24
    /// and 5.0-5.9 at 96, which the real-data examples use (docs/audit.md, step 4).
    pub null_simulations: usize,
    /// Seeds the variance calibration pools.
    pub calibration_seeds: usize,
    /// The measured flows come from a gyro (an IMU's), sampled, integrated and interpolated to
    /// the frame rate; every simulation goes through the same chain (see [`Measurement`]).
    /// None: the motion was measured at every frame (a camera).
    pub gyro: Option<Gyro>,
    /// Spans of flow pairs the tracker measured as one displacement, the transmitter being off
    /// inside them (a blinking transmitter; see [`Measurement::bridged`]): every simulation is
    /// reported alike.
    pub bridged: &'a [std::ops::Range<usize>],
}

impl Default for FlowAuditOptions<'_> {
    fn default() -> Self {
        Self {
            null_simulations: 24,
            calibration_seeds: 4,
            gyro: None,
            bridged: &[],
        }
    }
}

/// What the effect modules look at.
pub struct Evidence<'a> {
    pub measured: &'a Flows,
    pub nominal: &'a Scenario,
    /// How the data were measured; the null's simulations are measured alike.
    pub measurement: Measurement<'a>,
    /// The top of the spectral search band (Hz).
    pub band_hi_hz: f64,
    /// What the null simulates, for evidence sentences ("the calibrated model's", ...).
    pub against: &'static str,
    pub geometry: &'a Geometry,
    pub data: &'a Stats,
    pub null: &'a [Stats],
    pub null_mean_psd: [Vec<f64>; 2],
    /// Each null series' peak against the mean of the others (leave one out).
    pub null_peaks: [Vec<Peak>; 2],
    pub fps: f64,
}

impl<'a> Evidence<'a> {
    /// `null`: the signatures of simulations of the model the signatures are tested against
    /// (the calibrated baseline, or it with one effect), from which the mean spectra and the
    /// null's own peaks follow.
    fn new(
        measured: &'a Flows,
        nominal: &'a Scenario,
        against: &'static str,
        measurement: Measurement<'a>,
        geometry: &'a Geometry,
        data: &'a Stats,
        null: &'a [Stats],
    ) -> Self {
        let fps = nominal.fps;
        let band_hi_hz = measurement.band_hi_hz(fps);
        let m = null.len();
        let bins = data.psd[0].psd.len();
        let mean_psd = |i: usize, skip: Option<usize>| -> Vec<f64> {
            let count = (m - skip.is_some() as usize) as f64;
            (0..bins)
                .map(|k| {
                    null.iter()
                        .enumerate()
                        .filter(|(j, _)| Some(*j) != skip)
                        .map(|(_, s)| s.psd[i].psd[k])
                        .sum::<f64>()
                        / count
                })
                .collect()
        };
        let null_peaks = [0, 1].map(|i| {
            (0..m)
                .map(|j| peak(&null[j].psd[i], &mean_psd(i, Some(j)), band_hi_hz))
                .collect::<Vec<_>>()
        });
        Self {
            measured,
            nominal,
            measurement,
            band_hi_hz,
            against,
            geometry,
            data,
            null,
            null_mean_psd: [mean_psd(0, None), mean_psd(1, None)],
            null_peaks,
            fps,
        }
    }
}

/// A signature's verdict: an effect that would explain it (None: nothing in the catalogue).
pub struct Candidate {
    pub signature: &'static str,
    pub effect: Option<Effect>,
    pub z: f64,
    pub evidence: String,
}

fn check_measured(measured: &Flows, nominal: &Scenario) -> Result<(), AuditError> {
    let n = measured.du.len();
    if measured.dv.len() != n {
        return Err(AuditError::new(
            "measured",
            format!("du has {n} values but dv has {}", measured.dv.len()),
        ));
    }
    for (name, x) in [("du", &measured.du), ("dv", &measured.dv)] {
        if let Some(k) = x.iter().position(|v| !v.is_finite()) {
            return Err(AuditError::new(
                format!("measured.{name}[{k}]"),
                format!("flow pair {k} has no finite {name}; an audit needs every pair (drop or interpolate gaps first)"),
            ));
        }
    }
    if n < MIN_FLOWS {
        return Err(AuditError::new(
            "measured",
            format!("has {n} flow pairs; an audit needs at least {MIN_FLOWS} for its spectra and null distributions"),
        ));
    }
    for (name, x) in [("du", &measured.du), ("dv", &measured.dv)] {
        if x.iter().all(|&v| v == x[0]) {
            return Err(AuditError::new(
                format!("measured.{name}"),
                format!(
                    "every flow is {} px: a record with no motion on an axis has nothing to \
                     calibrate the model to (a still camera, a flow rounded away, or a tracker \
                     that lost the light)",
                    x[0]
                ),
            ));
        }
    }
    if n + 1 != nominal.frames as usize {
        return Err(AuditError::new(
            "scenario.frames",
            format!(
                "is {} but the measured series has {n} flow pairs ({} frames)",
                nominal.frames,
                n + 1
            ),
        ));
    }
    Ok(())
}

struct Context<'a> {
    nominal: &'a Scenario,
    measurement: Measurement<'a>,
    calibration_seeds: Vec<u64>,
    progress: &'a Progress,
}

impl Context<'_> {
    /// One simulation of `s` as the data were measured; a cancelled job stops here, so a
    /// cancel takes effect within one simulation however long the record.
    fn simulate(&self, s: &Scenario, seed: u64) -> Result<Flows, AuditError> {
        if self.progress.is_cancelled() {
            return Err(cancelled(crate::progress::Cancelled));
        }
        simulate(s, seed, self.measurement)
    }

    fn calibrate(
        &self,
        measured: &Flows,
        effects: &[Effect],
        range: std::ops::Range<usize>,
    ) -> Result<Model, AuditError> {
        if self.progress.is_cancelled() {
            return Err(cancelled(crate::progress::Cancelled));
        }
        calibrate(
            self.nominal,
            effects,
            measured,
            range,
            &self.calibration_seeds,
            self.measurement,
        )
    }

    /// The signatures over `range` of `runs` simulations of `s` (a null distribution).
    fn null_stats(
        &self,
        s: &Scenario,
        runs: usize,
        seed: impl Fn(usize) -> u64 + Sync,
        range: std::ops::Range<usize>,
        geometry: &Geometry,
    ) -> Result<Vec<Stats>, AuditError> {
        let runs = (0..runs)
            .into_par_iter()
            .map(|j| {
                let flows = self.simulate(s, seed(j))?;
                Ok(stats(&flows, range.clone(), geometry, s.fps))
            })
            .collect::<Vec<_>>();
        super::in_order(runs)
    }

    /// KL of `measured[range]` against the model's flows over the same range, pooled over
    /// [`KL_SIMULATIONS`] seeds: so many that the model's histogram is close to its expectation
    /// and only the data's side carries a sampling floor. Also the divergence of the spectral
    /// shapes over the search band, du's and dv's summed, against the runs' mean spectra. With
    /// `stationarity`, each run's variance spreads too (the null the in-sample check needs).
    fn kl(
        &self,
        measured: &Flows,
        model: &Model,
        seed: impl Fn(usize) -> u64 + Sync,
        range: std::ops::Range<usize>,
        stationarity: bool,
    ) -> Result<Scores, AuditError> {
        let s = model.scenario(self.nominal);
        let runs: Vec<Flows> = super::in_order(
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
struct Scores {
    nats: f64,
    paper: f64,
    floor: SamplingFloor,
    /// The 1-D KLs of du and dv (the paper's histograms).
    marginal_nats: [f64; 2],
    spectral_nats: f64,
    /// Each run's [`variance_spread`] of du and dv: the model's null for the stationarity
    /// signature (empty unless asked for).
    variance_spreads: [Vec<f64>; 2],
}

/// Which of a peak and a tilt of one axis, both standing out against the baseline, to keep, given
/// whether each still stands out against the model with the other: what the other explains is
/// dropped; if each explains the other, the stronger (larger z against the baseline) stays.
fn keep_peak_and_tilt(
    peak_survives: bool,
    tilt_survives: bool,
    peak_z: f64,
    tilt_z: f64,
) -> (bool, bool) {
    if peak_survives || tilt_survives {
        (peak_survives, tilt_survives)
    } else {
        (peak_z >= tilt_z, peak_z < tilt_z)
    }
}

/// Audits measured flows against the nominal scenario (whose `frames` must match them).
pub fn audit_flows(
    nominal: &Scenario,
    measured: &Flows,
    options: FlowAuditOptions,
    progress: &Progress,
) -> Result<AuditReport, AuditError> {
    check_measured(measured, nominal)?;
    let n = measured.du.len();
    if let Some(v) = nominal.speed_profile_mps.as_deref() {
        if v.len() != n {
            return Err(AuditError::new(
                "measured.speed_kmh",
                format!("has {} values for {n} flow pairs", v.len()),
            ));
        }
        if let Some(k) = v.iter().position(|x| !(x.is_finite() && *x > 0.0)) {
            return Err(AuditError::new(
                format!("measured.speed_kmh[{k}]"),
                format!("must be a positive speed, got {} km/h", v[k] * 3.6),
            ));
        }
    }
    let m_null = options.null_simulations.max(4);
    let ctx = Context {
        nominal,
        measurement: Measurement {
            resolution_px: detect_resolution_px(measured, options.bridged),
            gyro: options.gyro,
            bridged: options.bridged,
        },
        calibration_seeds: (0..options.calibration_seeds.max(1) as u64)
            .map(|i| split_seed(nominal.seed, i))
            .collect(),
        progress,
    };
    let null_seed = |i: usize| split_seed(nominal.seed, 1000 + i as u64);
    let ext_seed = |i: usize| split_seed(nominal.seed, 2000 + i as u64);

    // 1. The baseline calibrated to the data's variances.
    let baseline = ctx.calibrate(measured, &[], 0..n)?;
    let geometry = Geometry::of(nominal, &baseline)?;
    progress.checkpoint(0.1).map_err(cancelled)?;

    // 2. Null distributions: the signatures of simulations of the calibrated baseline.
    let base_scenario = baseline.scenario(nominal);
    let null_flows: Vec<Flows> = super::in_order(
        (0..m_null)
            .into_par_iter()
            .map(|i| ctx.simulate(&base_scenario, null_seed(i)))
            .collect(),
    )?;
    let null: Vec<Stats> = null_flows
        .par_iter()
        .map(|f| stats(f, 0..n, &geometry, nominal.fps))
        .collect();
    progress.checkpoint(0.5).map_err(cancelled)?;
    let data = stats(measured, 0..n, &geometry, nominal.fps);
    let ev = Evidence::new(
        measured,
        nominal,
        "the calibrated model's",
        ctx.measurement,
        &geometry,
        &data,
        &null,
    );

    // The scenario of a model (calibrated over a range) with `with` and one more effect.
    let model_at = |with: Vec<Effect>, range: std::ops::Range<usize>| {
        let ctx = &ctx;
        move |e: &Effect| -> Result<Scenario, AuditError> {
            let mut effects = with.clone();
            effects.push(e.clone());
            Ok(ctx
                .calibrate(measured, &effects, range.clone())?
                .scenario(nominal))
        }
    };
    // A null for the model with one effect: the signatures of its simulations.
    let null_with = |e: &Effect| -> Result<Vec<Stats>, AuditError> {
        let s = model_at(Vec::new(), 0..n)(e)?;
        ctx.null_stats(&s, m_null, null_seed, 0..n, &geometry)
    };
    let significant = |c: &Candidate| {
        c.effect
            .as_ref()
            .is_some_and(|e| c.z > z_threshold(e.fitted_parameters(), n))
    };

    // 3. Candidates: each catalogued effect's signature, and the ones no effect explains.
    let mut candidates: Vec<Candidate> = Vec::new();
    candidates.extend(transmitter_offset::assess(&ev));
    // Where the image is, for the roll's coupling: at a significant fitted offset, else the
    // nominal's (the geometry only needs the offset; vibration is set aside).
    let offset = candidates
        .iter()
        .filter(|c| significant(c))
        .find_map(|c| c.effect.clone())
        .filter(|e| matches!(e, Effect::TransmitterOffset { .. }));
    let offset_geometry = offset.and_then(|e| {
        let mut at = baseline.clone();
        at.effects.push(e);
        Geometry::of(nominal, &at).ok()
    });
    let image_at = offset_geometry.as_ref().unwrap_or(&geometry);
    // Per axis the spectrum has two signatures that can stand for each other: a peak (a mode or
    // a band) and a tilt (a road waviness). A band at low frequencies tilts the spectrum, and a
    // steeper road's excess there looks like a peak. When both stand out, each is re-tested
    // against simulations of the model with the other; what the other explains is dropped
    // (if each explains the other, the stronger stays).
    let mut tilts = Vec::new();
    for axis in [ImageAxis::U, ImageAxis::V] {
        let tilt = road_waviness::assess(&ev, axis, &model_at(Vec::new(), 0..n))?;
        let peak = vibration_mode::assess(&ev, axis);
        let (tilt, peak) = match peak {
            Some(peak) if significant(&tilt) && significant(&peak) => {
                let (tilt_effect, peak_effect) = (
                    tilt.effect.clone().expect("significant"),
                    peak.effect.clone().expect("significant"),
                );
                let tilted_null = null_with(&tilt_effect)?;
                let ev_t = Evidence::new(
                    measured,
                    nominal,
                    "the calibrated model's with the tilt",
                    ctx.measurement,
                    &geometry,
                    &data,
                    &tilted_null,
                );
                let peak_given_tilt = vibration_mode::assess(&ev_t, axis);
                let peaked_null = null_with(&peak_effect)?;
                let ev_p = Evidence::new(
                    measured,
                    nominal,
                    "the calibrated model's with the peak",
                    ctx.measurement,
                    &geometry,
                    &data,
                    &peaked_null,
                );
                let tilt_given_peak =
                    road_waviness::assess(&ev_p, axis, &model_at(vec![peak_effect], 0..n))?;
                match keep_peak_and_tilt(
                    peak_given_tilt.as_ref().is_some_and(significant),
                    significant(&tilt_given_peak),
                    peak.z,
                    tilt.z,
                ) {
                    (true, true) => (tilt_given_peak, peak_given_tilt),
                    (true, false) => (tilt_given_peak, Some(peak)),
                    _ => (tilt, peak_given_tilt),
                }
            }
            peak => (tilt, peak),
        };
        tilts.push(tilt);
        candidates.extend(peak);
    }
    // Behind a gyro the roll and impulse fits read what the gyro reported, not the motion (the
    // roll's coupling is high-passed, a kick is spread over a sample interval and low-passed),
    // and the chain cannot be divided out of them: their signatures are reported, not claimed.
    let unless_behind_gyro = |mut c: Candidate| {
        if ctx.measurement.gyro.is_some() {
            if let Some(e) = c.effect.take() {
                c.evidence = format!(
                    "{}; but behind a gyro the {} fit states what the gyro reported, not the \
                     motion, so it is not claimed",
                    c.evidence,
                    e.name()
                );
            }
        }
        c
    };
    // Where the speed varies, a road that grows faster with it puts the record's largest flows
    // at its fastest end, and a tail count against a model that grows as sqrt(speed) reads them
    // as kicks: impulses on an axis with a speed signature are re-tested against the model
    // with its fitted exponent.
    let mut speeds = Vec::new();
    // Per axis, the speed effect whose model the impulses were re-tested against (the held-out
    // refit counts its excess over that model's tails in the first half).
    let mut tails_tested_with_speed: [Option<Effect>; 2] = [None, None];
    for axis in [ImageAxis::U, ImageAxis::V] {
        speeds.extend(speed_amplitude::assess(
            &ev,
            axis,
            &model_at(Vec::new(), 0..n),
        )?);
    }
    for axis in [ImageAxis::U, ImageAxis::V] {
        let mut impulses = road_impulses::assess(&ev, axis);
        let speed_effect = speeds.iter().filter(|c| significant(c)).find_map(|c| {
            c.effect
                .clone()
                .filter(|e| matches!(e, Effect::SpeedAmplitude { axis: a, .. } if *a == axis))
        });
        let retest = match speed_effect {
            Some(e) if impulses.as_ref().is_some_and(significant) => {
                null_with(&e).ok().map(|null| (e, null))
            }
            _ => None,
        };
        if let Some((speed_effect, sped_null)) = retest {
            let ev_s = Evidence::new(
                measured,
                nominal,
                "the calibrated model's with the speed exponent",
                ctx.measurement,
                &geometry,
                &data,
                &sped_null,
            );
            impulses = road_impulses::assess(&ev_s, axis);
            tails_tested_with_speed[axis as usize] = Some(speed_effect);
        }
        candidates.extend(impulses.map(unless_behind_gyro));
    }
    candidates.extend(
        camera_roll::assess(&ev, (&image_at.u_rel_px, &image_at.v_rel_px)).map(unless_behind_gyro),
    );
    candidates.extend(mean_flow_signatures(&ev));
    candidates.extend(tilts);
    candidates.extend(speeds);

    // 4. Selection.
    let mut findings = Vec::new();
    let mut unexplained = Vec::new();
    let mut effects = Vec::new();
    // The signatures behind `effects`, in the same order, and those of effects moved to
    // `unexplained` because the model cannot run with them.
    let mut claimed = Vec::new();
    let mut out_of_domain = Vec::new();
    let near =
        |z: f64, threshold: f64| near_threshold_note(z, threshold, m_null).unwrap_or_default();
    for c in &candidates {
        match &c.effect {
            Some(e) if c.z > z_threshold(e.fitted_parameters(), n) => {
                let threshold = z_threshold(e.fitted_parameters(), n);
                findings.push(Finding {
                    effect: e.name(),
                    confidence: confidence(c.z, e.fitted_parameters(), n, m_null),
                    params: e.params(),
                    evidence: format!("{}{}", c.evidence, near(c.z, threshold)),
                    z: c.z,
                    z_sd: z_standard_error(c.z, m_null),
                    signature: signature_series(e, &ev),
                });
                effects.push(e.clone());
                claimed.push(c.signature);
            }
            // A signature that stands out but not by enough to pay for its effect's parameters
            // is reported, not dropped: the model misses something the record cannot yet name.
            Some(e) if c.z > Z_CLAIM => {
                let k = e.fitted_parameters();
                let threshold = z_threshold(k, n);
                unexplained.push(Unexplained {
                    signature: c.signature,
                    z: c.z,
                    z_sd: z_standard_error(c.z, m_null),
                    evidence: format!(
                        "{}; but {} fits {k} parameters, which {n} flow pairs let it claim only \
                         past z = {threshold:.2} (the BIC penalty), so it is not claimed{}",
                        c.evidence,
                        e.name(),
                        near(c.z, threshold),
                    ),
                });
            }
            None if c.z > Z_CLAIM => unexplained.push(Unexplained {
                signature: c.signature,
                z: c.z,
                z_sd: z_standard_error(c.z, m_null),
                evidence: format!("{}{}", c.evidence, near(c.z, Z_CLAIM)),
            }),
            _ => {}
        }
    }
    // An extension the model cannot run (an offset that leaves the image, say, in its
    // calibration or in any of its KL runs) is not a cause.
    let (extended, ext) = loop {
        let fitted = ctx.calibrate(measured, &effects, 0..n).and_then(|model| {
            let scores = if effects.is_empty() {
                None
            } else {
                Some(ctx.kl(measured, &model, ext_seed, 0..n, true)?)
            };
            Ok((model, scores))
        });
        match fitted {
            Ok(fitted) => break fitted,
            Err(e) if effects.is_empty() || progress.is_cancelled() => return Err(e),
            Err(_) => {}
        }
        let e = effects.pop().expect("not empty");
        out_of_domain.extend(claimed.pop());
        let pos = findings
            .iter()
            .rposition(|f| f.effect == e.name())
            .expect("every effect has its finding");
        let f = findings.remove(pos);
        unexplained.push(Unexplained {
            signature: "model_domain",
            z: f.z,
            z_sd: f.z_sd,
            evidence: format!(
                "{}; but the fitted {} takes the model out of its domain, so it is not claimed",
                f.evidence, f.effect
            ),
        });
    };
    sort_findings(&mut findings);
    progress.checkpoint(0.7).map_err(cancelled)?;

    // 5. The gain, in-sample and held out (fit on the first half, score on the second).
    let base = ctx.kl(measured, &baseline, null_seed, 0..n, true)?;
    let ext = ext.as_ref().unwrap_or(&base);
    // Stationarity: tested against both models' KL runs, so an effect that makes the variance
    // wander (a band's slow beats, a burst of kicks) explains what it makes.
    for c in variance_change_signatures(measured, nominal.fps, &base, ext, !effects.is_empty()) {
        if c.z > Z_CLAIM {
            unexplained.push(Unexplained {
                signature: c.signature,
                z: c.z,
                z_sd: z_standard_error(c.z, KL_SIMULATIONS),
                evidence: format!(
                    "{}{}",
                    c.evidence,
                    near_threshold_note(c.z, Z_CLAIM, KL_SIMULATIONS).unwrap_or_default()
                ),
            });
        }
        candidates.push(c);
    }
    let half = n / 2;
    let held_base = ctx.calibrate(measured, &[], 0..half)?;
    let held_geometry = Geometry::of(nominal, &held_base)?;
    let first = stats(measured, 0..half, &held_geometry, nominal.fps);
    let mean_tails = |null: &[Stats], axis: ImageAxis| {
        let counts: Vec<f64> = null.iter().map(|s| s.tail_count[axis as usize]).collect();
        null_moments(&counts, 0.0).0
    };
    // The refit sees only the first part: its own baseline, and nulls simulated from models
    // calibrated there.
    let fps = nominal.fps;
    let first_null = |with: &[Effect]| -> Result<Vec<Stats>, AuditError> {
        let s = ctx.calibrate(measured, with, 0..half)?.scenario(nominal);
        ctx.null_stats(&s, m_null, null_seed, 0..half, &held_geometry)
    };
    // Refits by simulation, which need the first part's own baseline null.
    let simulated_refit = |e: &Effect| {
        matches!(
            e,
            Effect::BodyResonance { .. }
                | Effect::RoadWaviness { .. }
                | Effect::SpeedAmplitude { .. }
        )
    };
    let base_first = if effects.iter().any(simulated_refit) {
        first_null(&[])?
    } else {
        Vec::new()
    };
    let tilted = |axis: ImageAxis| {
        effects
            .iter()
            .any(|e| matches!(e, Effect::RoadWaviness { axis: a, .. } if *a == axis))
    };
    let waviness_refit = |with: Vec<Effect>, null: &[Stats], axis: ImageAxis| {
        road_waviness::refit(
            &model_at(with, 0..half),
            &held_geometry,
            0..half,
            &first,
            null,
            axis,
            nominal,
            ctx.measurement,
        )
    };
    let mut held_effects: Vec<Effect> = Vec::new();
    let mut kept_whole_record_fit: Vec<&'static str> = Vec::new();
    for e in &effects {
        let refitted = (|| -> Result<Effect, AuditError> {
            Ok(match *e {
                Effect::TransmitterOffset { .. } => {
                    transmitter_offset::fit(nominal.led_offset_m, first.offset_m)
                }
                Effect::VibrationMode { freq_hz, axis, .. } => vibration_mode::fit(
                    axis.flows(&first.residual),
                    freq_hz,
                    fps,
                    axis,
                    ctx.measurement,
                ),
                Effect::CameraRoll { .. } => camera_roll::fit(
                    // Read where the whole record's roll was: at a fitted offset, if any.
                    roll_step_var_rad2(
                        &first.residual,
                        &image_at.u_rel_px[0..half],
                        &image_at.v_rel_px[0..half],
                    ),
                    fps,
                    nominal.vibration.camera.roll.road_time_constant_s,
                ),
                Effect::RoadImpulses { axis, .. } => {
                    // The baseline's tails are spread evenly over the record; a speed ramp's
                    // gather at its fast end, so their first-half count is simulated.
                    let expected = match &tails_tested_with_speed[axis as usize] {
                        Some(speed) => mean_tails(&first_null(std::slice::from_ref(speed))?, axis),
                        None => mean_tails(&null, axis) * half as f64 / n as f64,
                    };
                    road_impulses::fit(&first, axis, expected, half as f64 / fps)
                }
                Effect::BodyResonance { freq_hz, axis, .. } => {
                    // On an axis with a tilt too, against the model with the tilt refitted on
                    // the first part alone (as in-sample the band was fitted against the tilt).
                    let tilted_null;
                    let null = if tilted(axis) {
                        let w = waviness_refit(Vec::new(), &base_first, axis)?;
                        tilted_null = first_null(&[w])?;
                        &tilted_null
                    } else {
                        &base_first
                    };
                    let residual = axis.flows(&first.residual);
                    let background = body_resonance::background(null, axis, 0..half, fps);
                    body_resonance::fit(residual, &background, fps, freq_hz, ctx.measurement)
                        .effect(axis)
                }
                Effect::RoadWaviness { axis, .. } => {
                    // As in-sample, given the axis's peak when one is claimed with the tilt.
                    let with: Vec<Effect> = held_effects
                        .iter()
                        .filter(|h| {
                            matches!(h, Effect::VibrationMode { axis: a, .. }
                                | Effect::BodyResonance { axis: a, .. } if *a == axis)
                        })
                        .cloned()
                        .collect();
                    let peaked_null;
                    let null = if with.is_empty() {
                        &base_first
                    } else {
                        peaked_null = first_null(&with)?;
                        &peaked_null
                    };
                    waviness_refit(with, null, axis)?
                }
                Effect::SpeedAmplitude { axis, .. } => speed_amplitude::refit(
                    &model_at(Vec::new(), 0..half),
                    &held_geometry,
                    0..half,
                    &first,
                    &base_first,
                    axis,
                    nominal,
                    ctx.measurement,
                )?,
            })
        })();
        // A refit the first part cannot support (a model out of its domain, a speed too steady
        // over it) keeps the fit of the whole record, and `details` names it.
        held_effects.push(refitted.unwrap_or_else(|_| {
            kept_whole_record_fit.push(e.name());
            e.clone()
        }));
    }
    // A refit the first part cannot run (its calibration or its KL runs leave the model's
    // domain) is scored as the whole record's fit, whose runs (the same seeds) stayed inside
    // it; `details.held_out_fit` says so.
    let mut held_out_fit = "first_half";
    let held_ext = match ctx.calibrate(measured, &held_effects, 0..half) {
        Ok(model) => model,
        Err(e) if progress.is_cancelled() => return Err(e),
        Err(_) => {
            held_out_fit = "whole_record";
            extended.clone()
        }
    };
    let held_b = ctx.kl(measured, &held_base, null_seed, half..n, false)?;
    let held_e = if effects.is_empty() {
        None
    } else {
        Some(
            match ctx.kl(measured, &held_ext, ext_seed, half..n, false) {
                Ok(scores) => scores,
                Err(e) if progress.is_cancelled() => return Err(e),
                Err(_) => {
                    held_out_fit = "whole_record";
                    ctx.kl(measured, &extended, ext_seed, half..n, false)?
                }
            },
        )
    };
    let held_e = held_e.as_ref().unwrap_or(&held_b);
    progress.checkpoint(0.95).map_err(cancelled)?;

    // Histograms for figures: the data and one simulation of each model (the first KL seed).
    let ext_flows = simulate(&extended.scenario(nominal), ext_seed(0), ctx.measurement)?;
    let hist = |f: &Flows| {
        json!({
            "du": Histogram1d::from_samples(&f.du),
            "dv": Histogram1d::from_samples(&f.dv),
        })
    };
    let mut figure_data = serde_json::Map::new();
    figure_data.insert(
        "histograms".into(),
        json!({
            "measured": hist(measured),
            "baseline": hist(&null_flows[0]),
            "extended": hist(&ext_flows),
        }),
    );

    // Every signature with what became of it; the evidence of one that did not stand out says
    // what it would mean if it had.
    let signatures: Vec<_> = candidates
        .iter()
        .map(|c| {
            let status = if claimed.contains(&c.signature) {
                "claimed"
            } else if out_of_domain.contains(&c.signature)
                || unexplained.iter().any(|u| u.signature == c.signature)
            {
                "unexplained"
            } else {
                "not significant"
            };
            let evidence = if status == "not significant" {
                format!(
                    "not significant (z = {:.1}); had it stood out: {}",
                    c.z, c.evidence
                )
            } else {
                c.evidence.clone()
            };
            json!({"signature": c.signature, "z": c.z, "status": status, "evidence": evidence})
        })
        .collect();
    let verdict = if findings.is_empty() && unexplained.is_empty() {
        Verdict::Consistent
    } else {
        Verdict::Discrepant
    };
    let axis_scores = |a: ImageAxis| ModelScores {
        baseline_nats: base.marginal_nats[a as usize],
        extended_nats: ext.marginal_nats[a as usize],
        held_out_baseline_nats: held_b.marginal_nats[a as usize],
        held_out_extended_nats: held_e.marginal_nats[a as usize],
    };
    Ok(AuditReport {
        verdict,
        findings,
        unexplained,
        kl: KlSummary {
            baseline_nats: base.nats,
            extended_nats: ext.nats,
            held_out_baseline_nats: held_b.nats,
            held_out_extended_nats: held_e.nats,
            baseline_paper: base.paper,
            extended_paper: ext.paper,
            held_out_baseline_paper: held_b.paper,
            held_out_extended_paper: held_e.paper,
            sampling_floor: Some(SamplingFloors {
                baseline: base.floor,
                extended: ext.floor,
                held_out_baseline: held_b.floor,
                held_out_extended: held_e.floor,
            }),
            marginal: Some(Marginals {
                du: axis_scores(ImageAxis::U),
                dv: axis_scores(ImageAxis::V),
            }),
            spectral: Some(ModelScores {
                baseline_nats: base.spectral_nats,
                extended_nats: ext.spectral_nats,
                held_out_baseline_nats: held_b.spectral_nats,
                held_out_extended_nats: held_e.spectral_nats,
            }),
        },
        details: json!({
            "flow_pairs": n,
            "resolution_px": ctx.measurement.resolution_px,
            "gyro": ctx.measurement.gyro.map(|g| json!({"sample_rate_hz": g.sample_rate_hz, "resolution_px": g.resolution_px})),
            "band_hz": [super::signatures::BAND_LO_HZ, ev.band_hi_hz],
            "null_simulations": m_null,
            // The measured speed every simulation drove at (the CSV's speed_kmh), if given.
            "speed_kmh": nominal.speed_profile_mps.as_deref().map(|v| {
                let kmh = |x: f64| x * 3.6;
                let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
                json!({
                    "first": kmh(v[0]),
                    "last": kmh(v[v.len() - 1]),
                    "min": kmh(lo),
                    "max": kmh(hi),
                    "mean": kmh(v.iter().sum::<f64>() / v.len() as f64),
                })
            }),
            // 1: the axis's flows all fall in one 0.1 px bin, and the histogram KLs cannot see it.
            "histogram_bins": {
                "du": counts_1d(&measured.du).len(),
                "dv": counts_1d(&measured.dv).len(),
            },
            "calibration": {
                "baseline_scale": {"du": baseline.scale_u, "dv": baseline.scale_v},
                "extended_scale": {"du": extended.scale_u, "dv": extended.scale_v},
            },
            "signatures": signatures,
            "extended_effects": effects.iter().map(|e| json!({"effect": e.name(), "params": e.params()})).collect::<Vec<_>>(),
            "held_out_effects": held_effects.iter().map(|e| json!({"effect": e.name(), "params": e.params()})).collect::<Vec<_>>(),
            // first_half; whole_record when the first half's refit could not run (above).
            "held_out_fit": held_out_fit,
            // Effects whose first-half refit could not run, held out with the whole record's fit.
            "held_out_whole_record_effects": kept_whole_record_fit,
        }),
        figure_data,
    })
}

fn cancelled(_: crate::progress::Cancelled) -> AuditError {
    AuditError::new("", "cancelled")
}

/// The signature outside the catalogue: a steady mean flow.
fn mean_flow_signatures(ev: &Evidence) -> Vec<Candidate> {
    let mut out = Vec::new();
    for axis in [ImageAxis::U, ImageAxis::V] {
        let i = axis as usize;
        let null: Vec<f64> = ev.null.iter().map(|s| s.mean_px[i]).collect();
        let (m, sd) = null_moments(&null, 1e-6);
        let z = ((ev.data.mean_px[i] - m) / sd).abs();
        out.push(Candidate {
            signature: ["mean_flow_u", "mean_flow_v"][i],
            effect: None,
            z,
            evidence: format!(
                "a steady mean d{} of {} px per frame beyond what the model's geometry gives (z = {z:.1}): \
                 a drift the catalogue has no cause for (a curve, a relative speed, a slow posture change)",
                axis.name(),
                super::significant_digits(ev.data.mean_px[i], 2)
            ),
        });
    }
    out
}

/// The stationarity signature, outside the catalogue: the variance of an axis changes over the
/// record more than the model's runs do ([`variance_spread`], one-sided). With effects claimed
/// its z is the smaller of those against the baseline's and the extended model's runs.
fn variance_change_signatures(
    measured: &Flows,
    fps: f64,
    base: &Scores,
    ext: &Scores,
    extended: bool,
) -> Vec<Candidate> {
    let n = measured.du.len();
    let windows = variance_windows(n, fps);
    let mut out = Vec::new();
    for axis in [ImageAxis::U, ImageAxis::V] {
        let i = axis as usize;
        let x = axis.flows(measured);
        let spread = variance_spread(x, windows);
        let z_of = |(m, sd): (f64, f64)| ((spread - m) / sd).max(0.0);
        let (m, sd) = null_moments(&base.variance_spreads[i], 1e-9);
        let z_base = z_of((m, sd));
        let z_ext = z_of(null_moments(&ext.variance_spreads[i], 1e-9));
        let z = if extended { z_base.min(z_ext) } else { z_base };
        let v = window_variances(x, windows);
        let (lo, hi) = v.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &w| {
            (lo.min(w), hi.max(w))
        });
        let first = super::model::variance(&x[..n / 2]);
        let second = super::model::variance(&x[n / 2..]);
        let extended_note = if extended {
            format!(", z = {z_ext:.1} against the extended model's")
        } else {
            String::new()
        };
        out.push(Candidate {
            signature: ["variance_change_u", "variance_change_v"][i],
            effect: None,
            z,
            evidence: format!(
                "the d{a} variance changes over the record: its {windows} windows of {w} s span \
                 a factor of {ratio:.1} (the second half {second_ratio:.2} times the first), the \
                 sd of its log is {spread:.2} against the calibrated model's {m:.2} +- {sd:.2} \
                 (z = {z_base:.1}{extended_note}): the motion is not stationary (a change of \
                 road surface, speed or driving), which no stationary model follows and a \
                 held-out score also measures; audit stretches of steady driving separately",
                a = axis.name(),
                w = significant_digits((n / windows) as f64 / fps, 2),
                ratio = hi / lo.max(1e-300),
                second_ratio = second / first.max(1e-300),
            ),
        });
    }
    out
}

/// Chunks the mean-flow-against-1/z^2 figure averages over.
const TREND_CHUNKS: usize = 40;

/// The series a finding's signature was read from, for its figure: the residual spectrum
/// against the calibrated model's for a mode, the mean flow against the 1/z^2 regressor with
/// the fitted line for an offset. None for effects without a one-curve signature.
fn signature_series(effect: &Effect, ev: &Evidence) -> Option<serde_json::Value> {
    match *effect {
        Effect::VibrationMode { freq_hz, axis, .. }
        | Effect::BodyResonance { freq_hz, axis, .. } => {
            let what = if matches!(effect, Effect::VibrationMode { .. }) {
                "mode"
            } else {
                "body resonance"
            };
            let title = format!("a {freq_hz:.2} Hz {what} the model lacks");
            Some(spectrum_figure(ev, axis, &title, Some(freq_hz)))
        }
        Effect::TransmitterOffset { .. } => {
            let g = &ev.geometry.drift_per_m;
            let n = g.len().min(ev.measured.du.len());
            let chunks = TREND_CHUNKS.min(n);
            let size = n / chunks;
            let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
            // The axis whose offset estimate stands out more.
            let i = if ev.data.offset_m[0].abs() >= ev.data.offset_m[1].abs() {
                0
            } else {
                1
            };
            let axis = [ImageAxis::U, ImageAxis::V][i];
            let flows = axis.flows(ev.measured);
            let drift = axis.flows(&ev.geometry.drift);
            let slope = ev.data.offset_m[i];
            let (mut x, mut y, mut model) = (Vec::new(), Vec::new(), Vec::new());
            for c in 0..chunks {
                let r = c * size..(c + 1) * size;
                let gx = mean(&g[r.clone()]);
                let resid: Vec<f64> = flows[r.clone()]
                    .iter()
                    .zip(&drift[r])
                    .map(|(f, d)| f - d)
                    .collect();
                x.push(gx);
                y.push(mean(&resid));
                model.push(slope * gx);
            }
            Some(json!({
                "title": format!("Mean d{} against the 1/z² regressor: a transmitter offset", axis.name()),
                "x_label": "f (1/z_(k+1) - 1/z_k) (px per m of offset, ∝ 1/z²)",
                "y_label": format!("mean d{} minus the model's drift (px/frame)", axis.name()),
                "x": x,
                "y": y,
                "model": model,
                "model_label": format!("fitted line: extra offset {slope:.2} m"),
                "log_y": false,
            }))
        }
        Effect::RoadWaviness { waviness, axis } => {
            let title = format!("the road's falls as f^-{waviness:.2}");
            Some(spectrum_figure(ev, axis, &title, None))
        }
        Effect::CameraRoll { .. } | Effect::RoadImpulses { .. } | Effect::SpeedAmplitude { .. } => {
            None
        }
    }
}

/// The residual spectrum of one axis over the search band against the calibrated baseline's,
/// log scale, optionally marking the frequency that decided.
fn spectrum_figure(
    ev: &Evidence,
    axis: ImageAxis,
    title: &str,
    mark_x: Option<f64>,
) -> serde_json::Value {
    let i = axis as usize;
    let psd = &ev.data.psd[i];
    // Every bin above DC up to the band's top: a band below the search's first Welch bin (a
    // body mode near 1.5 Hz against bins 0.98 Hz apart) shows between the bins either side.
    let k: Vec<usize> = (1..psd.freq_hz.len())
        .filter(|&j| psd.freq_hz[j] <= ev.band_hi_hz)
        .collect();
    let mut figure = json!({
        "title": format!("Residual d{} spectrum: {title}", axis.name()),
        "x_label": "frequency (Hz)",
        "y_label": format!("PSD of residual d{} (px²/Hz)", axis.name()),
        "x": k.iter().map(|&j| psd.freq_hz[j]).collect::<Vec<_>>(),
        "y": k.iter().map(|&j| psd.psd[j]).collect::<Vec<_>>(),
        "model": k.iter().map(|&j| ev.null_mean_psd[i][j]).collect::<Vec<_>>(),
        "model_label": "calibrated baseline (null mean)",
        "log_y": true,
    });
    if let Some(x) = mark_x {
        figure["mark_x"] = json!(x);
    }
    figure
}

#[cfg(test)]
mod tests {
    use super::keep_peak_and_tilt;

    #[test]
    fn a_peak_and_a_tilt_keep_what_the_other_does_not_explain() {
        assert_eq!(keep_peak_and_tilt(true, true, 9.0, 20.0), (true, true));
        assert_eq!(keep_peak_and_tilt(true, false, 9.0, 20.0), (true, false));
        assert_eq!(keep_peak_and_tilt(false, true, 20.0, 9.0), (false, true));
        // Each explains the other: one of them stays, the stronger.
        assert_eq!(keep_peak_and_tilt(false, false, 9.0, 20.0), (false, true));
        assert_eq!(keep_peak_and_tilt(false, false, 20.0, 9.0), (true, false));
    }
}
