//! The illumination audit: measured brightest-pixel values against distance, the paper's pixel
//! model (eqs. 25-26: gain x min(1, S_I)) against its extensions in
//! [`crate::physics::pixel_aperture`].
//!
//! Likelihood: each value is a mixture, over the modelled sub-pixel spot positions, of Gaussians
//! around gain x (that position's value) with variance noise^2 + 1/12 (integer quantisation);
//! the gain is the least-squares one on the position means, the noise the residual's excess
//! over the position scatter. Selection is over every subset of effects on
//! BIC = -2 ln L + k ln n (a position model with no parameter counts k = 1) plus [`BIC_MIN`] per
//! effect: an effect is in only if it lowers BIC by more than that. Confidence of a kept effect: 1 / (1 +
//! exp(-dBIC / 2)) with dBIC the BIC rise when it alone is dropped, capped at n / (n + 1).
//! The residual measure is the mean negative log-likelihood per sample (nats; `_paper` in
//! bits); held out: fit on the samples at even positions in distance order, score the odd.

use serde_json::json;

use super::{AuditError, AuditReport, Finding, KlSummary, Unexplained, Verdict};
use crate::measure::csv::PeakSample;
use crate::physics::camera::Camera;
use crate::physics::illumination::{pixel_illumination, Led, LinkAngles};
use crate::physics::pixel_aperture::PixelModel;
use crate::stats::optimise::maximise;

/// Smallest BIC drop that adds an effect: twice "very strong" on the Kass-Raftery scale,
/// because the Gaussian likelihood is only an approximation of the position scatter and
/// a misspecified likelihood rewards small spurious tweaks.
pub const BIC_MIN: f64 = 20.0;
pub const MIN_SAMPLES: usize = 12;
/// Floor of the fitted read noise, DN: below it the likelihood would trust single values
/// more than any sensor allows.
pub const NOISE_MIN_DN: f64 = 0.5;
/// A fitted fill factor this close to 1 is within the audit's resolution (+-0.1) of a fully
/// sensitive pixel: it is reported as plain straddling.
const FILL_FACTOR_RESOLVED_BELOW: f64 = 0.9;
const MIN_DISTANCES: usize = 4;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    PixelStraddle,
    FillFactor,
    DefocusBlur,
    Saturation,
    AmbientOffset,
}

const ALL: [Kind; 5] = [
    Kind::PixelStraddle,
    Kind::FillFactor,
    Kind::DefocusBlur,
    Kind::Saturation,
    Kind::AmbientOffset,
];

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::PixelStraddle => "pixel_straddle",
            Kind::FillFactor => "fill_factor",
            Kind::DefocusBlur => "defocus_blur",
            Kind::Saturation => "saturation",
            Kind::AmbientOffset => "ambient_offset",
        }
    }

    /// The range searched for the effect's parameter (none for straddling).
    fn range(self) -> Option<(f64, f64)> {
        match self {
            Kind::PixelStraddle => None,
            Kind::FillFactor => Some((0.1, 1.0)),
            Kind::DefocusBlur => Some((0.0, 40.0)),
            Kind::Saturation => Some((0.2, 1.5)),
            Kind::AmbientOffset => Some((-0.2, 0.6)),
        }
    }

    fn set(self, m: &mut PixelModel, x: f64) {
        match self {
            Kind::PixelStraddle => m.random_position = true,
            Kind::FillFactor => {
                m.random_position = true;
                m.fill_factor = x
            }
            Kind::DefocusBlur => m.blur_px_at_1m = x,
            Kind::Saturation => m.saturation_level = x,
            Kind::AmbientOffset => m.ambient_offset = x,
        }
    }
}

struct Data<'a> {
    samples: Vec<(&'a PeakSample, f64)>,
}

struct FitResult {
    log_l: f64,
    gain: f64,
    noise: f64,
}

impl Data<'_> {
    /// The modelled position cells (value, variance within the cell), per sample.
    fn peaks(&self, model: &PixelModel) -> Vec<Vec<(f64, f64)>> {
        self.samples
            .iter()
            .map(|(s, area)| model.cells(*area, s.distance_m))
            .collect()
    }

    fn evaluate(&self, model: &PixelModel) -> FitResult {
        let peaks = self.peaks(model);
        // Per sample: the measured value and the positions' mean and variance.
        let moments: Vec<(f64, f64, f64)> = self
            .samples
            .iter()
            .zip(&peaks)
            .map(|((s, _), p)| {
                let n = p.len() as f64;
                let m = p.iter().map(|c| c.0).sum::<f64>() / n;
                let var = p.iter().map(|(v, w)| (v - m).powi(2) + w).sum::<f64>() / n;
                (s.peak, m, var)
            })
            .collect();
        let n = self.samples.len() as f64;
        // Noise: what the residual has beyond the position scatter and the values' rounding to
        // whole DN (1/12 DN^2, which the likelihood adds back on its own).
        let noise_at = |gain: f64| {
            let excess = moments
                .iter()
                .map(|&(y, m, var)| (y - gain * m).powi(2) - gain * gain * var)
                .sum::<f64>()
                / n
                - 1.0 / 12.0;
            excess.max(NOISE_MIN_DN * NOISE_MIN_DN).sqrt()
        };
        // Gain: least squares on the positions' mean, then weighted by each value's variance
        // (noise plus position scatter), so scattered far values do not outweigh the plateau.
        let weighted_gain = |weight: &dyn Fn(f64) -> f64| {
            let (sxy, sxx) = moments.iter().fold((0.0, 0.0), |(a, b), &(y, m, var)| {
                let w = weight(var);
                (a + w * y * m, b + w * m * m)
            });
            if sxx > 0.0 {
                sxy / sxx
            } else {
                0.0
            }
        };
        let first = weighted_gain(&|_| 1.0);
        let first_noise = noise_at(first);
        let gain = weighted_gain(&|var| {
            1.0 / (first_noise * first_noise + 1.0 / 12.0 + first * first * var)
        });
        let noise = noise_at(gain);
        let log_l = self.log_likelihood(&peaks, gain, noise);
        FitResult { log_l, gain, noise }
    }

    /// Each value is a mixture over the modelled position cells of Gaussians around gain x the
    /// cell's value, of variance noise^2 + 1/12 + gain^2 x the variance within the cell.
    fn log_likelihood(&self, peaks: &[Vec<(f64, f64)>], gain: f64, noise: f64) -> f64 {
        let var0 = noise * noise + 1.0 / 12.0;
        let two_pi = 2.0 * std::f64::consts::PI;
        let mut terms: Vec<f64> = Vec::new();
        self.samples
            .iter()
            .zip(peaks)
            .map(|((s, _), p)| {
                terms.clear();
                terms.extend(p.iter().map(|&(v, within)| {
                    let var = var0 + gain * gain * within;
                    -0.5 * (two_pi * var).ln() - (s.peak - gain * v).powi(2) / (2.0 * var)
                }));
                let top = terms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let sum: f64 = terms.iter().map(|t| (t - top).exp()).sum();
                top + (sum / p.len() as f64).ln()
            })
            .sum()
    }

    /// The read noise (DN) of maximum likelihood for a model and gain, for the scores. The moment
    /// estimate of `evaluate` (the residual variance beyond the position scatter) is quick enough
    /// for selection, but where the scatter dominates it can miss by a factor of several, and a
    /// noise off by a factor of two costs a score more than the effect being scored.
    fn ml_noise(&self, model: &PixelModel, gain: f64) -> f64 {
        let peaks = self.peaks(model);
        // Over ln(noise), from the floor to 64x it.
        let ln_noise = maximise(
            |ln_noise| self.log_likelihood(&peaks, gain, ln_noise.exp()),
            (NOISE_MIN_DN.ln(), (64.0 * NOISE_MIN_DN).ln()),
            18,
        );
        ln_noise.exp()
    }

    /// Mean negative log-likelihood of these samples under a model fitted elsewhere.
    fn score(&self, model: &PixelModel, gain: f64, noise: f64) -> f64 {
        let peaks = self.peaks(model);
        -self.log_likelihood(&peaks, gain, noise) / self.samples.len() as f64
    }
}

/// Maximises the likelihood over one parameter ([`maximise`]).
fn optimise(data: &Data, model: &PixelModel, kind: Kind) -> PixelModel {
    let mut m = *model;
    let Some((lo, hi)) = kind.range() else {
        kind.set(&mut m, 0.0);
        return m;
    };
    let at = |x: f64| {
        let mut t = m;
        kind.set(&mut t, x);
        data.evaluate(&t).log_l
    };
    let best = maximise(at, (lo, hi), 24);
    kind.set(&mut m, best);
    m
}

/// Parameters of a model: gain and noise, one per effect, two for a fill factor (its
/// straddling and its value).
fn n_params(chosen: &[Kind]) -> usize {
    2 + chosen
        .iter()
        .map(|k| if *k == Kind::FillFactor { 2 } else { 1 })
        .sum::<usize>()
}

fn bic(log_l: f64, k: usize, n: usize) -> f64 {
    -2.0 * log_l + k as f64 * (n as f64).ln()
}

/// Best-subset selection: every combination of effects is fitted (coordinate ascent, started
/// from its best-fitting subset with one effect fewer) and the one of least BIC plus
/// [`BIC_MIN`] per effect is kept. A greedy forward search took the single effect that mimics a
/// pair best and could not get out: straddling with clipping read as a fill factor and a
/// pedestal. A fill factor brings straddling with it, so the two never pair.
fn select(data: &Data) -> (PixelModel, Vec<Kind>) {
    let n = data.samples.len();
    let kinds_of = |mask: usize| -> Vec<Kind> {
        (0..ALL.len())
            .filter(|b| mask & (1 << b) != 0)
            .map(|b| ALL[b])
            .collect()
    };
    let valid = |mask: usize| {
        let k = kinds_of(mask);
        !(k.contains(&Kind::FillFactor) && k.contains(&Kind::PixelStraddle))
    };
    let mut masks: Vec<usize> = (0..1usize << ALL.len()).filter(|&m| valid(m)).collect();
    masks.sort_by_key(|m| m.count_ones());
    // Per subset: its fitted model and log-likelihood.
    let mut fitted: Vec<Option<(PixelModel, f64)>> = vec![None; 1 << ALL.len()];
    fitted[0] = Some((PixelModel::PAPER, data.evaluate(&PixelModel::PAPER).log_l));
    let penalised =
        |kinds: &[Kind], log_l: f64| bic(log_l, n_params(kinds), n) + BIC_MIN * kinds.len() as f64;
    let mut best = (0usize, penalised(&[], fitted[0].expect("fitted").1));
    for &mask in masks.iter().filter(|&&m| m != 0) {
        let kinds = kinds_of(mask);
        // The parent (this subset less one effect) that fits best, and the effect it lacks.
        let (parent, added) = (0..ALL.len())
            .filter(|b| mask & (1 << b) != 0)
            .filter_map(|b| fitted[mask & !(1 << b)].map(|(m, l)| (m, l, ALL[b])))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(m, _, k)| (m, k))
            .expect("a subset with one effect fewer is fitted first");
        let mut m = optimise(data, &parent, added);
        // Re-optimise what was already in, one coordinate pass.
        for &c in kinds.iter().filter(|&&c| c != added) {
            m = optimise(data, &m, c);
        }
        let log_l = data.evaluate(&m).log_l;
        fitted[mask] = Some((m, log_l));
        let score = penalised(&kinds, log_l);
        if score < best.1 {
            best = (mask, score);
        }
    }
    let mut chosen = kinds_of(best.0);
    let mut model = fitted[best.0].expect("fitted").0;
    if chosen.contains(&Kind::FillFactor) && model.fill_factor >= FILL_FACTOR_RESOLVED_BELOW {
        chosen.retain(|c| *c != Kind::FillFactor);
        chosen.push(Kind::PixelStraddle);
        model.fill_factor = 1.0;
        for &c in chosen.clone().iter() {
            model = optimise(data, &model, c);
        }
    }
    (model, chosen)
}

/// The BIC of `model` without `kind` (its parameter back at the paper's value, refitted rest).
fn bic_without(data: &Data, model: &PixelModel, chosen: &[Kind], kind: Kind) -> f64 {
    let mut m = *model;
    match kind {
        Kind::PixelStraddle => m.random_position = false,
        // A fill factor brought its straddling with it (two parameters): both go, unless
        // `pixel_straddle` was chosen on its own.
        Kind::FillFactor => {
            m.fill_factor = 1.0;
            m.random_position = chosen.contains(&Kind::PixelStraddle);
        }
        Kind::DefocusBlur => m.blur_px_at_1m = 0.0,
        Kind::Saturation => m.saturation_level = f64::INFINITY,
        Kind::AmbientOffset => m.ambient_offset = 0.0,
    }
    let rest: Vec<Kind> = chosen.iter().copied().filter(|c| *c != kind).collect();
    for &c in &rest {
        m = optimise(data, &m, c);
    }
    bic(data.evaluate(&m).log_l, n_params(&rest), data.samples.len())
}

fn check(samples: &[PeakSample], max_value: f64) -> Result<(), AuditError> {
    for (i, s) in samples.iter().enumerate() {
        let row = i + 2;
        if !(s.distance_m.is_finite() && s.distance_m > 0.0) {
            return Err(AuditError::new(
                "measured",
                format!("row {row}: distance_m = {} must be positive", s.distance_m),
            ));
        }
        if !(s.peak.is_finite() && s.peak >= 0.0) {
            return Err(AuditError::new(
                "measured",
                format!("row {row}: peak = {} must be a value >= 0", s.peak),
            ));
        }
        if s.peak > max_value {
            return Err(AuditError::new(
                "measured",
                format!(
                    "row {row}: peak = {} is above the largest value of the stated bit depth ({max_value}); fix bit_depth or the data",
                    s.peak
                ),
            ));
        }
        if i > 0 && s.distance_m < samples[i - 1].distance_m {
            return Err(AuditError::new(
                "measured",
                format!(
                    "row {row}: distance_m = {} after {}: rows must be in increasing distance (repeats allowed)",
                    s.distance_m,
                    samples[i - 1].distance_m
                ),
            ));
        }
    }
    let distinct = samples
        .windows(2)
        .filter(|w| w[1].distance_m > w[0].distance_m)
        .count()
        + 1;
    if samples.len() < MIN_SAMPLES || distinct < MIN_DISTANCES {
        return Err(AuditError::new(
            "measured",
            format!(
                "has {} values at {distinct} distances; an audit needs at least {MIN_SAMPLES} values at {MIN_DISTANCES} distances",
                samples.len()
            ),
        ));
    }
    Ok(())
}

fn params(kind: Kind, m: &PixelModel) -> serde_json::Value {
    match kind {
        Kind::PixelStraddle => json!({}),
        Kind::FillFactor => json!({"fill_factor": m.fill_factor}),
        Kind::DefocusBlur => json!({"blur_px_at_1m": m.blur_px_at_1m}),
        Kind::Saturation => json!({"level": m.saturation_level}),
        Kind::AmbientOffset => json!({"offset": m.ambient_offset}),
    }
}

fn evidence(kind: Kind, m: &PixelModel, d_bic: f64, crossover_m: f64) -> String {
    match kind {
        Kind::PixelStraddle => format!(
            "past the crossover ({crossover_m:.1} m) the brightest pixel falls below min(1, S_I) and scatters as a spot \
             landing at random sub-pixel positions predicts (BIC lower by {d_bic:.0}): the spot straddles pixels"
        ),
        Kind::FillFactor => format!(
            "small spots lose light between pixels' sensitive areas (BIC lower by {d_bic:.0}): fill factor about {:.2}",
            m.fill_factor
        ),
        Kind::DefocusBlur => format!(
            "near LEDs the plateau droops as a blur of sd {:.1} px / d[m] predicts (BIC lower by {d_bic:.0}): \
             focus at infinity defocuses near transmitters",
            m.blur_px_at_1m
        ),
        Kind::Saturation => format!(
            "the near-field plateau is flat at {:.2} of the level the far field extrapolates to (BIC lower by {d_bic:.0}): \
             the sensor clips; lower the exposure or gain",
            m.saturation_level
        ),
        Kind::AmbientOffset => format!(
            "far values level off at a pedestal of {:.3} of the plateau instead of falling as 1/d^2 (BIC lower by {d_bic:.0}): \
             ambient light or a black-level offset",
            m.ambient_offset
        ),
    }
}

/// The held-out half of a curve as the audit splits it: odd samples in distance order (the audit
/// fits on the even ones).
fn held_out<'a>(all: &Data<'a>) -> Data<'a> {
    split(all, 1)
}

fn split<'a>(all: &Data<'a>, parity: usize) -> Data<'a> {
    Data {
        samples: all
            .samples
            .iter()
            .enumerate()
            .filter(|(i, _)| i % 2 == parity)
            .map(|(_, s)| *s)
            .collect(),
    }
}

/// Mean negative log-likelihood (nats) of the held-out half of `samples` under a given model,
/// gain (DN) and noise (DN), the audit's measure. Scored with the model that generated the data
/// it is the entropy reference that turns the audit's held-out scores into KLs (the blind bench).
pub fn held_out_nll(
    camera: &Camera,
    led: &Led,
    samples: &[PeakSample],
    model: &PixelModel,
    gain: f64,
    noise: f64,
) -> f64 {
    let area = |d: f64| pixel_illumination(camera, led, LinkAngles::default(), d).projected_area_px;
    let all = Data {
        samples: samples.iter().map(|s| (s, area(s.distance_m))).collect(),
    };
    held_out(&all).score(model, gain, noise)
}

/// Audits a measured peak-vs-distance curve. `max_value`: the largest value the bit depth allows.
pub fn audit_illumination(
    camera: &Camera,
    led: &Led,
    samples: &[PeakSample],
    max_value: f64,
) -> Result<AuditReport, AuditError> {
    check(samples, max_value)?;
    // The illumination job's range: beyond the focal length (a real image), at most 100 km.
    for (i, s) in samples.iter().enumerate() {
        let d = s.distance_m;
        if d <= camera.focal_length_mm * 1e-3 || d > 100_000.0 {
            return Err(AuditError::new(
                "measured",
                format!(
                    "row {}: distance_m = {d} must exceed the focal length ({} mm) for a real \
                     image and be at most 100000 m",
                    i + 2,
                    camera.focal_length_mm
                ),
            ));
        }
    }
    let area = |d: f64| pixel_illumination(camera, led, LinkAngles::default(), d).projected_area_px;
    let all = Data {
        samples: samples.iter().map(|s| (s, area(s.distance_m))).collect(),
    };
    let n = samples.len();
    let (model, chosen) = select(&all);
    let fit = all.evaluate(&model);
    let base = all.evaluate(&PixelModel::PAPER);
    let final_bic = bic(fit.log_l, n_params(&chosen), n);
    let crossover = crate::physics::illumination::crossover_distance_m(camera, led);
    let cap = n as f64 / (n as f64 + 1.0);
    let mut findings: Vec<Finding> = chosen
        .iter()
        .map(|&k| {
            let d_bic = bic_without(&all, &model, &chosen, k) - final_bic;
            Finding {
                effect: k.name(),
                confidence: (1.0 / (1.0 + (-d_bic / 2.0).exp())).min(cap),
                params: params(k, &model),
                evidence: evidence(k, &model, d_bic, crossover),
                z: d_bic.max(0.0).sqrt(),
                // A likelihood ratio of the whole curve, not a simulated null's z.
                z_sd: 0.0,
                signature: None,
            }
        })
        .collect();
    super::sort_findings(&mut findings);

    // Unexplained: distances whose mean residual the final model cannot account for.
    let mut unexplained = Vec::new();
    let mut i = 0;
    let mut worst: Option<(f64, f64)> = None;
    while i < n {
        let d = samples[i].distance_m;
        let j = (i..n).find(|&j| samples[j].distance_m != d).unwrap_or(n);
        let (m, sd) = model.peak_moments(area(d), d);
        let var = fit.noise.powi(2) + (fit.gain * sd).powi(2) + 1.0 / 12.0;
        let r: f64 = samples[i..j]
            .iter()
            .map(|s| s.peak - fit.gain * m)
            .sum::<f64>()
            / (j - i) as f64;
        let z = r / (var / (j - i) as f64).sqrt();
        if worst.is_none_or(|(_, wz)| z.abs() > wz.abs()) {
            worst = Some((d, z));
        }
        i = j;
    }
    if let Some((d, z)) = worst.filter(|(_, z)| z.abs() > 5.0 + (n as f64).ln().sqrt()) {
        unexplained.push(Unexplained {
            signature: "curve_residual",
            z: z.abs(),
            z_sd: 0.0,
            evidence: format!(
                "at {d:.1} m the measured peak sits {z:.1} sd {} the best catalogued model: \
                 a cause outside the catalogue (a tilted LED, a changing exposure, a second source)",
                if z > 0.0 { "above" } else { "below" }
            ),
        });
    }

    // Held out: fit on even-indexed samples, score odd.
    let (train, test) = (split(&all, 0), held_out(&all));
    let (held_model, _) = select(&train);
    // Scores: each model with its least-squares gain and its noise of maximum likelihood.
    let scored = |fitted_on: &Data, scored_on: &Data, model: &PixelModel| {
        let gain = fitted_on.evaluate(model).gain;
        scored_on.score(model, gain, fitted_on.ml_noise(model, gain))
    };
    let hb = scored(&train, &test, &PixelModel::PAPER);
    let he = scored(&train, &test, &held_model);
    let (b_nll, e_nll) = (
        scored(&all, &all, &PixelModel::PAPER),
        scored(&all, &all, &model),
    );
    let bits = std::f64::consts::LN_2;
    let verdict = if findings.is_empty() && unexplained.is_empty() {
        Verdict::Consistent
    } else {
        Verdict::Discrepant
    };
    let figure_data = illumination_figure_data(samples, &model, fit.gain, &area);
    Ok(AuditReport {
        verdict,
        findings,
        unexplained,
        kl: KlSummary {
            baseline_nats: b_nll,
            extended_nats: e_nll,
            held_out_baseline_nats: hb,
            held_out_extended_nats: he,
            baseline_paper: b_nll / bits,
            extended_paper: e_nll / bits,
            held_out_baseline_paper: hb / bits,
            held_out_extended_paper: he / bits,
            sampling_floor: None,
            marginal: None,
            spectral: None,
        },
        details: json!({
            "samples": n,
            "measure": "mean negative log-likelihood per sample (nats; _paper in bits)",
            "crossover_distance_m": crossover,
            "baseline": {"gain": base.gain, "noise": base.noise},
            "extended": {"gain": fit.gain, "noise": fit.noise, "model": model},
            "plateau_value": fit.gain,
        }),
        figure_data,
    })
}

/// Points of the model curves on the figure's distance grid.
const CURVE_POINTS: usize = 120;

/// The baseline (`rows`) and extended (`extended_rows`) model curves, relative to the signal
/// plateau, over the measured distances, and the measured values divided by the extended
/// model's fitted gain (`measured`).
fn illumination_figure_data(
    samples: &[PeakSample],
    model: &PixelModel,
    gain: f64,
    area: &dyn Fn(f64) -> f64,
) -> serde_json::Map<String, serde_json::Value> {
    let (lo, hi) = (
        samples.first().map_or(1.0, |s| s.distance_m),
        samples.last().map_or(1.0, |s| s.distance_m),
    );
    let grid: Vec<f64> = (0..CURVE_POINTS)
        .map(|i| lo + (hi - lo) * i as f64 / (CURVE_POINTS - 1) as f64)
        .collect();
    let curve = |m: &PixelModel| -> Vec<serde_json::Value> {
        grid.iter()
            .map(|&d| {
                let a = area(d);
                let (mean, sd) = m.peak_moments(a, d);
                json!({"distance_m": d, "projected_area_px": a, "normalized_peak": mean, "peak_sd": sd})
            })
            .collect()
    };
    let measured: Vec<serde_json::Value> = samples
        .iter()
        .map(|s| {
            json!({
                "distance_m": s.distance_m,
                "peak": s.peak,
                "normalized_peak": if gain > 0.0 { s.peak / gain } else { f64::NAN },
            })
        })
        .collect();
    let mut out = serde_json::Map::new();
    out.insert("rows".into(), json!(curve(&PixelModel::PAPER)));
    out.insert("extended_rows".into(), json!(curve(model)));
    out.insert("measured".into(), json!(measured));
    out
}
