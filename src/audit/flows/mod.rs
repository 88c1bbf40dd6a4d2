//! The flow audit, in the five steps: calibrate the baseline to the record (1), read
//! every signature against a null simulated from it (2), let each catalogued effect's signature
//! name its effect ([`candidates`], 3), select with the penalty of `super` ([`selection`], 4),
//! and measure the gain in-sample and held out ([`held_out`], 5).

mod candidates;
mod context;
mod figures;
mod held_out;
mod outside;
mod selection;

use rayon::prelude::*;
use serde_json::json;

use super::model::{simulate, Effect, ImageAxis, Measurement, Model};
use super::signatures::{self, peak, stats, Geometry, Peak, PeakNull, Stats};
use super::{
    near_threshold_note, sort_findings, z_standard_error, z_threshold, AuditError, AuditReport,
    KlSummary, Marginals, ModelScores, SamplingFloors, Unexplained, Verdict, KL_SIMULATIONS,
    Z_CLAIM,
};
use crate::measure::sampling::Gyro;
use crate::physics::motion::Flows;
use crate::physics::scenario::Scenario;
use crate::progress::Progress;
use crate::stats::histogram::counts_1d;
use crate::stats::Histogram1d;
use context::{Context, Scores};
use held_out::HeldOut;
use selection::Selection;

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
    /// Per axis, each null series' mean of the others' PSDs (leave one out), and its peak
    /// against that.
    pub null_others_mean_psd: [Vec<Vec<f64>>; 2],
    pub null_peaks: [Vec<Peak>; 2],
    /// What chance makes of the data's in-band peak, per axis.
    pub peak_nulls: [PeakNull; 2],
    pub fps: f64,
    /// [`Evidence::steady_drift`], computed once.
    steady_drift: std::cell::OnceCell<bool>,
}

impl<'a> Evidence<'a> {
    /// Whether the record drifts steadily beside any offset
    /// ([`super::transmitter_offset::beside_steady_drift`]); the offset's candidate, its figure
    /// and its held-out refit all read it.
    pub fn steady_drift(&self) -> bool {
        *self
            .steady_drift
            .get_or_init(|| super::transmitter_offset::beside_steady_drift(self))
    }

    /// `null`: the signatures of simulations of the model the signatures are tested against
    /// (the calibrated baseline, or it with one effect), from which the mean spectra and the
    /// null's own peaks follow.
    pub(crate) fn new(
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
        let others = [0, 1].map(|i| (0..m).map(|j| mean_psd(i, Some(j))).collect::<Vec<_>>());
        let null_peaks = [0, 1].map(|i| {
            (0..m)
                .map(|j| peak(&null[j].psd[i], &others[i][j], band_hi_hz))
                .collect::<Vec<_>>()
        });
        let peak_nulls = [0, 1].map(|i| {
            let band = signatures::band(&data.psd[i], band_hi_hz);
            let log_ratios: Vec<Vec<f64>> = (0..m)
                .map(|j| {
                    band.iter()
                        .map(|&k| signatures::log_ratio(&null[j].psd[i], &others[i][j], k))
                        .collect()
                })
                .collect();
            PeakNull::of(&log_ratios)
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
            null_others_mean_psd: others,
            null_peaks,
            peak_nulls,
            steady_drift: std::cell::OnceCell::new(),
            fps,
        }
    }

    /// The same record's evidence against another model's null (a re-test).
    fn retest_against<'b>(&'b self, against: &'static str, null: &'b [Stats]) -> Evidence<'b> {
        Evidence::new(
            self.measured,
            self.nominal,
            against,
            self.measurement,
            self.geometry,
            self.data,
            null,
        )
    }
}

/// A signature's verdict: an effect that would explain it (None: nothing in the catalogue).
pub struct Candidate {
    pub signature: &'static str,
    pub effect: Option<Effect>,
    pub z: f64,
    pub evidence: String,
}

impl Candidate {
    /// Its effect pays for its parameters: z past the BIC threshold of a record of `n` pairs.
    pub fn significant(&self, n: usize) -> bool {
        self.effect
            .as_ref()
            .is_some_and(|e| self.z > z_threshold(e.fitted_parameters(), n))
    }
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

/// Audits measured flows against the nominal scenario (whose `frames` must match them).
pub fn audit_flows(
    nominal: &Scenario,
    measured: &Flows,
    options: FlowAuditOptions,
    progress: &Progress,
) -> Result<AuditReport, AuditError> {
    check_measured(measured, nominal)?;
    let n = measured.du.len();
    check_speed_profile(nominal, n)?;
    let ctx = Context::new(nominal, measured, &options, progress);

    // 1. The baseline calibrated to the data's variances.
    let baseline = ctx.calibrate(&[], 0..n)?;
    let geometry = Geometry::of(nominal, &baseline)?;
    progress.checkpoint(0.1).map_err(cancelled)?;

    // 2. Null distributions: the signatures of simulations of the calibrated baseline.
    let base_scenario = baseline.scenario(nominal);
    let null_flows: Vec<Flows> = super::in_order(
        (0..ctx.m_null)
            .into_par_iter()
            .map(|i| ctx.simulate(&base_scenario, ctx.null_seed(i)))
            .collect(),
    )
    .map_err(|e| record_too_large(e, &baseline))?;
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

    // 3. Candidates: each catalogued effect's signature, and the ones no effect explains.
    let (mut candidates, assessment) = candidates::assess(&ctx, &ev, &baseline)?;

    // 4. Selection, and the model with what it claims.
    let mut selection = selection::select(&candidates, &ev, ctx.m_null);
    let (extended, ext) = selection::fit_extended(&ctx, &mut selection)?;
    sort_findings(&mut selection.findings);
    progress.checkpoint(0.7).map_err(cancelled)?;

    // 5. The gain, in-sample and held out (fit on the first half, score on the second).
    let base = ctx.kl(&baseline, |i| ctx.null_seed(i), 0..n, true)?;
    let ext = ext.as_ref().unwrap_or(&base);
    // Stationarity: tested against both models' KL runs, so an effect that makes the variance
    // wander (a band's slow beats, a burst of kicks) explains what it makes.
    for c in outside::variance_change_signatures(
        measured,
        nominal.fps,
        &base,
        ext,
        !selection.effects.is_empty(),
    ) {
        if c.z > Z_CLAIM {
            selection.unexplained.push(Unexplained {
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
    let held = held_out::held_out(
        &ctx,
        &selection.effects,
        &extended,
        &null,
        &assessment.tails_tested_with_speed,
        assessment.image_at(&geometry),
        ev.steady_drift(),
    )?;
    progress.checkpoint(0.95).map_err(cancelled)?;

    // Histograms for figures: the data and one simulation of each model (the first KL seed).
    let ext_flows = simulate(
        &extended.scenario(nominal),
        ctx.ext_seed(0),
        ctx.measurement,
    )?;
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

    let verdict = if selection.findings.is_empty() && selection.unexplained.is_empty() {
        Verdict::Consistent
    } else {
        Verdict::Discrepant
    };
    let kl = kl_summary(&base, ext, &held);
    let details = details(
        &ctx,
        &ev,
        &baseline,
        &extended,
        &candidates,
        &selection,
        &held,
    );
    Ok(AuditReport {
        verdict,
        findings: selection.findings,
        unexplained: selection.unexplained,
        kl,
        details,
        figure_data,
    })
}

fn check_speed_profile(nominal: &Scenario, n: usize) -> Result<(), AuditError> {
    let Some(v) = nominal.speed_profile_mps.as_deref() else {
        return Ok(());
    };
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
    Ok(())
}

/// The nominal geometry ran (it was checked at submit): a calibrated baseline that leaves
/// the model's domain does so because the record's variances need that much vibration, so the
/// error names `measured`.
fn record_too_large(e: AuditError, baseline: &Model) -> AuditError {
    if e.field != "scenario" {
        return e;
    }
    let detail = e
        .message
        .strip_suffix(super::model::DOMAIN_HINT)
        .unwrap_or(&e.message);
    AuditError::new(
        "measured",
        format!(
            "the record moves more than the scenario's light can and stay in the image: \
             calibrated to its variances (the du amplitudes x{}, the dv amplitudes x{} of the \
             nominal), {detail}; check the record's units (px per frame) and the scenario's \
             camera and distance",
            super::significant_digits(baseline.scale_u, 3),
            super::significant_digits(baseline.scale_v, 3)
        ),
    )
}

fn cancelled(_: crate::progress::Cancelled) -> AuditError {
    AuditError::new("", "cancelled")
}

/// The KLs of both models, in-sample and held out, with their floors, marginals and spectra.
fn kl_summary(base: &Scores, ext: &Scores, held: &HeldOut) -> KlSummary {
    let (held_b, held_e) = (
        &held.baseline,
        held.extended.as_ref().unwrap_or(&held.baseline),
    );
    let axis_scores = |a: ImageAxis| ModelScores {
        baseline_nats: base.marginal_nats[a as usize],
        extended_nats: ext.marginal_nats[a as usize],
        held_out_baseline_nats: held_b.marginal_nats[a as usize],
        held_out_extended_nats: held_e.marginal_nats[a as usize],
    };
    KlSummary {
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
    }
}

/// The report's `details`: how the record was read, every signature with what became of it,
/// and the models' effects in-sample and held out.
fn details(
    ctx: &Context,
    ev: &Evidence,
    baseline: &Model,
    extended: &Model,
    candidates: &[Candidate],
    selection: &Selection,
    held: &HeldOut,
) -> serde_json::Value {
    let (measured, nominal) = (ctx.measured, ctx.nominal);
    // The evidence of a signature that did not stand out says what it would mean if it had.
    let signatures: Vec<_> = candidates
        .iter()
        .map(|c| {
            let status = selection.status(c.signature);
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
    let effect_list = |effects: &[Effect]| {
        effects
            .iter()
            .map(|e| json!({"effect": e.name(), "params": e.params()}))
            .collect::<Vec<_>>()
    };
    json!({
        "flow_pairs": ctx.n(),
        "resolution_px": ctx.measurement.resolution_px,
        "gyro": ctx.measurement.gyro.map(|g| json!({"sample_rate_hz": g.sample_rate_hz, "resolution_px": g.resolution_px})),
        "band_hz": [super::signatures::BAND_LO_HZ, ev.band_hi_hz],
        "null_simulations": ctx.m_null,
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
        "extended_effects": effect_list(&selection.effects),
        "held_out_effects": effect_list(&held.effects),
        // first_half; whole_record when the first half's refit could not run.
        "held_out_fit": held.fit,
        // Effects whose first-half refit could not run, held out with the whole record's fit.
        "held_out_whole_record_effects": held.whole_record_effects,
    })
}

#[cfg(test)]
mod tests {
    use crate::audit::blind::chance_peaks;

    /// A chance in-band peak reads as often as its z says: on records of the model itself, z
    /// passes 2, 2.5 and 3 about 2.3 %, 0.62 % and 0.135 % of the time. Read as a normal against
    /// the null runs' maxima (the first version) it passed them about twice to eight times as
    /// often (`benches/peak_tail.rs` has the full rates).
    #[test]
    fn a_chance_spectral_peak_reads_as_often_as_its_z_says() {
        let peaks = chance_peaks(5000, 40, 25, 24);
        let past = |z: &[f64], t: f64| z.iter().filter(|&&v| v > t).count();
        let z = &peaks.z;
        // 2000 peaks: 45.6 expected past 2 (sd 6.7), 12.4 past 2.5 (sd 3.5), 2.7 past 3; each
        // null set moves its records together, so the counts spread wider.
        assert!(
            (22..=70).contains(&past(z, 2.0)),
            "{} of {}",
            past(z, 2.0),
            z.len()
        );
        assert!(past(z, 2.5) <= 24, "{} of {}", past(z, 2.5), z.len());
        assert!(past(z, 3.0) <= 8, "{} of {}", past(z, 3.0), z.len());
        assert!(z.iter().all(|v| v.is_finite()));
        // The first version's reading fails the same bounds.
        let first = &peaks.first_version_z;
        assert!(past(first, 2.0) > 70 || past(first, 2.5) > 24 || past(first, 3.0) > 8);
    }
}
