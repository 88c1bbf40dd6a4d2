//! `road_waviness` {waviness, axis}: the road-driven motion's spectrum falls with another slope
//! than the model's. ISO 8608 describes a road profile by a displacement PSD ~ n^-w (waviness w,
//! 2 for its classes; measured roads spread about it), and a suspension's roll-off steepens
//! what the body sees. Seen as a tilt of ln(PSD_data / PSD_model) against ln f over the search
//! band (`signatures::shape_slope`, the bins next to the strongest peak left out).
//!
//! The fit is indirect inference: the waviness w at which simulations of the model with w on every
//! degree of freedom that moves the axis, calibrated to the data's variances as every model is
//! (so a grid's rounding flattens their spectra as much as the data's), tilt on average as the
//! data do (the same seeds at every w). Flows of a road of slope w go as f^(2 - w) above the
//! corner, so the first guess is w_nominal - tilt; the model's modes and corner flatten the
//! measured tilt, so two secant steps on simulated tilts follow, from a second simulated point
//! 0.3 towards the nominal slope (the baseline's own null, of other seeds and the OU generator,
//! enters only the first guess).

use std::ops::Range;

use rayon::prelude::*;

use super::flows::{Candidate, Evidence};
use super::model::{road_waviness_of, simulate, split_seed, Effect, ImageAxis, Measurement};
use super::signatures::{null_moments, peak, shape_slope, stats, Geometry, Stats, BAND_LO_HZ};
use super::AuditError;
use crate::physics::scenario::Scenario;
use crate::spec::scenario::limits::WAVINESS;
use crate::stats::optimise::{secant_match, Monotone};
use crate::stats::spectrum::Spectrum;

pub const SIGNATURES: [&str; 2] = ["spectral_shape_u", "spectral_shape_v"];
/// Simulations behind each simulated mean tilt.
const PROBE_SEEDS: u64 = 8;
/// Distance of the secant's second point from the first guess, towards the nominal slope.
const ANCHOR_STEP: f64 = 0.3;
/// Secant steps after the first guess.
const SECANT_STEPS: usize = 2;

/// Seeds of the probe simulations (split off the nominal seed, apart from the null's).
pub fn probe_seeds(nominal: &Scenario) -> Vec<u64> {
    (0..PROBE_SEEDS)
        .map(|i| split_seed(nominal.seed, 3000 + i))
        .collect()
}

/// The scenario of the model with a road waviness on one axis, calibrated to the data over the
/// probe's range.
pub type ModelAt<'a> = dyn Fn(&Effect) -> Result<Scenario, AuditError> + Sync + 'a;

/// How a tilt is measured: against the baseline null's mean spectrum over a range of flow pairs,
/// with the bins next to the data's peak left out; and how simulations of a waviness are made.
pub struct TiltProbe<'a> {
    pub nominal: &'a Scenario,
    pub model_at: &'a ModelAt<'a>,
    pub geometry: &'a Geometry,
    pub range: Range<usize>,
    /// The baseline null's mean Welch spectrum over `range`.
    pub reference: Vec<f64>,
    pub peak_hz: f64,
    pub axis: ImageAxis,
    pub seeds: &'a [u64],
    pub measurement: Measurement<'a>,
    pub band_hi_hz: f64,
    pub fps: f64,
}

impl<'a> TiltProbe<'a> {
    /// The probe of `axis` for the data's statistics `data` against the baseline's null
    /// statistics `null` (both over `range`).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        nominal: &'a Scenario,
        model_at: &'a ModelAt<'a>,
        geometry: &'a Geometry,
        range: Range<usize>,
        data: &Stats,
        null: &[Stats],
        axis: ImageAxis,
        seeds: &'a [u64],
        measurement: Measurement<'a>,
    ) -> Self {
        let i = axis as usize;
        let fps = nominal.fps;
        let bins = data.psd[i].psd.len();
        let reference: Vec<f64> = (0..bins)
            .map(|k| null.iter().map(|s| s.psd[i].psd[k]).sum::<f64>() / null.len() as f64)
            .collect();
        let band_hi_hz = measurement.band_hi_hz(fps);
        let peak_hz = peak(&data.psd[i], &reference, band_hi_hz).freq_hz;
        Self {
            nominal,
            model_at,
            geometry,
            range,
            reference,
            peak_hz,
            axis,
            seeds,
            measurement,
            band_hi_hz,
            fps,
        }
    }

    pub fn tilt(&self, psd: &Spectrum) -> f64 {
        shape_slope(psd, &self.reference, self.band_hi_hz, self.peak_hz)
    }

    /// The tilt of one of the `runs` null series the reference averages, against the mean of
    /// the others (leave one out, as the data's tilt is read against a mean it is not in).
    fn tilt_of_member(&self, psd: &Spectrum, runs: usize) -> f64 {
        let m = runs as f64;
        let others: Vec<f64> = self
            .reference
            .iter()
            .zip(&psd.psd)
            .map(|(r, p)| ((m * r - p) / (m - 1.0)).max(0.0))
            .collect();
        shape_slope(psd, &others, self.band_hi_hz, self.peak_hz)
    }

    /// The mean tilt of simulations of the model with road waviness `w` on the axis.
    fn mean_tilt_at(&self, w: f64) -> Result<f64, AuditError> {
        let s = (self.model_at)(&Effect::RoadWaviness {
            waviness: w,
            axis: self.axis,
        })?;
        let tilts: Vec<f64> = super::in_order(
            self.seeds
                .par_iter()
                .map(|&seed| {
                    let flows = simulate(&s, seed, self.measurement)?;
                    let st = stats(&flows, self.range.clone(), self.geometry, self.fps);
                    Ok(self.tilt(&st.psd[self.axis as usize]))
                })
                .collect(),
        )?;
        Ok(tilts.iter().sum::<f64>() / tilts.len() as f64)
    }

    /// The waviness whose simulations tilt as `measured` does (the data's tilt; `null_tilt`
    /// the baseline null's mean). None when the simulated tilt does not respond to w (an axis
    /// whose road term the calibration takes away). Every secant point is simulated with the
    /// probe's seeds and generator; the baseline's null enters only the first guess.
    pub fn fit(&self, measured: f64, null_tilt: f64) -> Result<Option<f64>, AuditError> {
        let (lo, hi) = (WAVINESS.lo, WAVINESS.hi);
        let nominal_w = road_waviness_of(self.nominal, self.axis);
        let guess = (nominal_w - (measured - null_tilt)).clamp(lo, hi);
        let toward_nominal = if guess > nominal_w { -1.0 } else { 1.0 };
        let anchor = (guess + toward_nominal * ANCHOR_STEP).clamp(lo, hi);
        // A steeper road tilts the flow spectrum down.
        secant_match(
            measured,
            guess,
            anchor,
            (lo, hi),
            SECANT_STEPS,
            Monotone::Falling,
            |w| self.mean_tilt_at(w),
        )
    }
}

/// The tilt signature of one axis; when it stands out, the waviness that explains it.
pub fn assess(ev: &Evidence, axis: ImageAxis, model_at: &ModelAt) -> Result<Candidate, AuditError> {
    let i = axis as usize;
    let n = ev.data.residual.du.len();
    let seeds = probe_seeds(ev.nominal);
    let probe = TiltProbe::new(
        ev.nominal,
        model_at,
        ev.geometry,
        0..n,
        ev.data,
        ev.null,
        axis,
        &seeds,
        ev.measurement,
    );
    let null: Vec<f64> = ev
        .null
        .iter()
        .map(|s| probe.tilt_of_member(&s.psd[i], ev.null.len()))
        .collect();
    let (m, sd) = null_moments(&null, 1e-3);
    let d = probe.tilt(&ev.data.psd[i]);
    let z = ((d - m) / sd).abs();
    let tilt = format!(
        "the d{} spectrum tilts as f^{d:.2} against {} between {BAND_LO_HZ} and {:.1} Hz (z = {z:.1})",
        axis.name(),
        ev.against,
        ev.band_hi_hz,
    );
    // A NaN tilt (a degenerate axis) does not stand out either.
    if !z.is_finite() || z <= super::Z_CLAIM {
        return Ok(Candidate {
            signature: SIGNATURES[i],
            effect: None,
            z,
            evidence: format!("{tilt}: within the model's own spread"),
        });
    }
    let Some(waviness) = probe.fit(d, m)? else {
        return Ok(Candidate {
            signature: SIGNATURES[i],
            effect: None,
            z,
            evidence: format!(
                "{tilt}: but no road slope changes this axis's simulated spectrum (the calibration \
                 leaves it no road term), so the catalogue has no cause for it"
            ),
        });
    };
    let nominal_w = road_waviness_of(ev.nominal, axis);
    let at_bound = waviness <= WAVINESS.lo || waviness >= WAVINESS.hi;
    if at_bound {
        // No road of the spec's range tilts this far: the shape has another cause.
        return Ok(Candidate {
            signature: SIGNATURES[i],
            effect: None,
            z,
            evidence: format!(
                "{tilt}: beyond what any road waviness in [{}, {}] gives, so the catalogue has no cause for it \
                 (a suspension transfer function or a filter in the measurement chain would)",
                WAVINESS.lo, WAVINESS.hi
            ),
        });
    }
    Ok(Candidate {
        signature: SIGNATURES[i],
        effect: Some(Effect::RoadWaviness { waviness, axis }),
        z,
        evidence: format!(
            "{tilt}: the road-driven motion's spectrum falls as f^-{waviness:.2} where the model's falls as \
             f^-{nominal_w:.2} (an ISO 8608 road of another waviness, or the suspension's roll-off); \
             set road_waviness to {waviness:.2} on the axes that move {}",
            axis.name()
        ),
    })
}

/// Refits the waviness on a part of the record: `data` and `null` (the baseline null's
/// statistics) over `range`, `model_at` calibrating on that part.
#[allow(clippy::too_many_arguments)]
pub fn refit(
    model_at: &ModelAt,
    geometry: &Geometry,
    range: Range<usize>,
    data: &Stats,
    null: &[Stats],
    axis: ImageAxis,
    nominal: &Scenario,
    measurement: Measurement,
) -> Result<Effect, AuditError> {
    let i = axis as usize;
    let seeds = probe_seeds(nominal);
    let probe = TiltProbe::new(
        nominal,
        model_at,
        geometry,
        range,
        data,
        null,
        axis,
        &seeds,
        measurement,
    );
    let null_tilts: Vec<f64> = null
        .iter()
        .map(|s| probe.tilt_of_member(&s.psd[i], null.len()))
        .collect();
    let (m, _) = null_moments(&null_tilts, 1e-3);
    match probe.fit(probe.tilt(&data.psd[i]), m)? {
        Some(waviness) => Ok(Effect::RoadWaviness { waviness, axis }),
        None => Err(AuditError::new(
            "measured",
            "the first part's spectrum does not respond to the road waviness",
        )),
    }
}
