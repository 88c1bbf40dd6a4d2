//! `speed_amplitude` {exponent, axis}: the road-driven motion grows with the speed as v^exponent
//! where the model's grows as sqrt(v) (a Brownian road; `physics::vibration`). Only a record
//! whose speed varies can show it, so it needs the measured speed (`speed_kmh` column of the
//! flow CSV). An ISO 8608 road of waviness w seen at a fixed temporal frequency grows as
//! v^((w - 1) / 2); a suspension's nonlinearity, or engine and drivetrain vibration that follow
//! the speed, give other exponents.
//!
//! Signature: the slope of ln(window variance) of an axis's residual flows against ln(window
//! mean speed), windows of [`WINDOW_S`]. Its null is the calibrated model's (which drives the
//! measured speeds with exponent 0.5), and it is also held against the record's own scatter about
//! the regression line: a record whose variance wanders for other reasons (steering, a change of
//! road) has a slope with a large standard error, and then speed is not named as the cause. A
//! variance that drifts one way while the speed ramps one way cannot be told from the speed by
//! any test on that record: only a speed that goes up and down separates them.
//!
//! The fit is indirect inference, as for `road_waviness`: the exponent at which simulations of
//! the model with it, calibrated to the data's variances, have on average the data's slope
//! (a first guess from the slope's sensitivity, then two secant steps on simulated slopes).

use std::ops::Range;

use rayon::prelude::*;

use super::flows::{Candidate, Evidence};
use super::model::{simulate, split_seed, Effect, ImageAxis, Measurement};
use super::road_waviness::ModelAt;
use super::signatures::{log_window_variances, null_moments, stats, Geometry, Stats};
use super::{significant_digits, AuditError, Z_CLAIM};
use crate::physics::scenario::Scenario;
use crate::physics::vibration::ROAD_SPEED_EXPONENT;
use crate::spec::scenario::limits::SPEED_EXPONENT;
use crate::stats::optimise::{secant_match, Monotone};

pub const SIGNATURES: [&str; 2] = ["speed_variance_u", "speed_variance_v"];
/// Length of the windows (s): 20 in a 5 s record, each long enough for its variance.
pub const WINDOW_S: f64 = 0.25;
/// Fewest windows a slope is measured over.
pub const MIN_WINDOWS: usize = 8;
/// Fewest flow pairs in a window (a frame rate below 64 fps leaves too few for a variance).
pub const MIN_WINDOW_PAIRS: f64 = 16.0;
/// Least sd of ln(window speed) for a slope to be measured: a speed that varies by less than
/// about 5 % cannot show how the motion grows with it.
pub const MIN_LN_SPEED_SD: f64 = 0.05;
/// Simulations behind each simulated mean slope.
const PROBE_SEEDS: u64 = 8;
/// d(slope)/d(exponent) for the first guess: 2 if the road carried all the variance (a
/// variance goes as v^(2 exponent)); the model's modes carry some, so the first guess is short
/// and the secant corrects it.
const FIRST_GUESS_SENSITIVITY: f64 = 2.0;
/// Distance of the secant's second point from the first guess, towards the nominal exponent.
const ANCHOR_STEP: f64 = 0.3;
const SECANT_STEPS: usize = 2;

/// The windows' ln(mean speed) over a range of flow pairs, centred; None when the record has no
/// measured speed, too few windows, or a speed too steady to show the slope.
#[derive(Debug, Clone)]
pub struct SpeedRegressor {
    windows: usize,
    /// ln(window mean speed) minus its mean.
    x: Vec<f64>,
    sxx: f64,
}

impl SpeedRegressor {
    pub fn of(nominal: &Scenario, range: Range<usize>) -> Option<Self> {
        let profile = nominal.speed_profile_mps.as_deref()?;
        let speeds = profile.get(range)?;
        if WINDOW_S * nominal.fps < MIN_WINDOW_PAIRS {
            return None;
        }
        let windows = (speeds.len() as f64 / (WINDOW_S * nominal.fps)) as usize;
        if windows < MIN_WINDOWS {
            return None;
        }
        let len = speeds.len() / windows;
        let ln_v: Vec<f64> = speeds
            .chunks_exact(len)
            .take(windows)
            .map(|w| (w.iter().sum::<f64>() / len as f64).ln())
            .collect();
        let mean = ln_v.iter().sum::<f64>() / windows as f64;
        let x: Vec<f64> = ln_v.iter().map(|v| v - mean).collect();
        let sxx: f64 = x.iter().map(|v| v * v).sum();
        let sd = (sxx / (windows as f64 - 1.0)).sqrt();
        (sd >= MIN_LN_SPEED_SD).then_some(Self { windows, x, sxx })
    }

    /// Slope of ln(window core variance) of `flows` (the range's) on ln(window speed), its
    /// standard error from the scatter about the line (the larger of the ordinary one and
    /// Newey-West's, so windows whose scatter wanders together do not make the slope
    /// look sharper than it is), and that scatter's mean square.
    pub fn slope(&self, flows: &[f64]) -> Slope {
        let y = log_window_variances(flows, self.windows);
        if y.len() != self.windows {
            return Slope {
                per_ln_speed: f64::NAN,
                se: f64::NAN,
                scatter: f64::NAN,
            };
        }
        let my = y.iter().sum::<f64>() / y.len() as f64;
        let b = self
            .x
            .iter()
            .zip(&y)
            .map(|(x, y)| x * (y - my))
            .sum::<f64>()
            / self.sxx;
        let rss: f64 = self
            .x
            .iter()
            .zip(&y)
            .map(|(x, y)| (y - my - b * x).powi(2))
            .sum();
        let scatter = rss / (self.windows as f64 - 2.0);
        let ols_var = scatter / self.sxx;
        let score: Vec<f64> = self
            .x
            .iter()
            .zip(&y)
            .map(|(x, y)| x * (y - my - b * x))
            .collect();
        let k = self.windows as f64;
        let mut hac = score.iter().map(|s| s * s).sum::<f64>();
        // Newey and West's rule for the lags, floor(4 (K / 100)^(2/9)): 2 for the 20 windows of a
        // 5 s record, 4 for 200; Bartlett weights.
        let lags = (4.0 * (k / 100.0).powf(2.0 / 9.0)).floor() as usize;
        for lag in 1..=lags.min(self.windows - 1) {
            let weight = 1.0 - lag as f64 / (lags as f64 + 1.0);
            let cross: f64 = score.windows(lag + 1).map(|w| w[0] * w[lag]).sum();
            hac += 2.0 * weight * cross;
        }
        // Small-sample factor k / (k - 2), as the ordinary error's degrees of freedom.
        let hac_var = hac * k / (k - 2.0) / (self.sxx * self.sxx);
        Slope {
            per_ln_speed: b,
            se: ols_var.max(hac_var).sqrt(),
            scatter,
        }
    }
}

/// A regression of ln(window variance) on ln(window speed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slope {
    pub per_ln_speed: f64,
    pub se: f64,
    /// Mean square of ln(variance) about the line.
    pub scatter: f64,
}

/// The speed exponent a scenario gives `axis` (its first degree of freedom with a road term).
pub fn speed_exponent_of(s: &Scenario, axis: ImageAxis) -> f64 {
    super::model::road_params_of(s, axis)
        .and_then(|p| p.road_speed_exponent)
        .unwrap_or(ROAD_SPEED_EXPONENT)
}

fn probe_seeds(nominal: &Scenario) -> Vec<u64> {
    (0..PROBE_SEEDS)
        .map(|i| split_seed(nominal.seed, 4000 + i))
        .collect()
}

/// How simulations of an exponent are made and their slope measured.
struct Probe<'a> {
    nominal: &'a Scenario,
    model_at: &'a ModelAt<'a>,
    geometry: &'a Geometry,
    range: Range<usize>,
    regressor: &'a SpeedRegressor,
    axis: ImageAxis,
    seeds: Vec<u64>,
    measurement: Measurement<'a>,
}

impl Probe<'_> {
    fn mean_slope_at(&self, exponent: f64) -> Result<f64, AuditError> {
        let s = (self.model_at)(&Effect::SpeedAmplitude {
            exponent,
            axis: self.axis,
        })?;
        let slopes: Vec<f64> = super::in_order(
            self.seeds
                .par_iter()
                .map(|&seed| {
                    let flows = simulate(&s, seed, self.measurement)?;
                    let st = stats(&flows, self.range.clone(), self.geometry, self.nominal.fps);
                    Ok(self
                        .regressor
                        .slope(self.axis.flows(&st.residual))
                        .per_ln_speed)
                })
                .collect(),
        )?;
        Ok(slopes.iter().sum::<f64>() / slopes.len() as f64)
    }

    /// The exponent whose simulations have the data's slope `measured` (`null_slope`: the
    /// baseline null's mean). None when the simulated slope does not respond to the exponent
    /// (an axis whose road term the calibration takes away).
    fn fit(&self, measured: f64, null_slope: f64) -> Result<Option<f64>, AuditError> {
        let (lo, hi) = (SPEED_EXPONENT.lo, SPEED_EXPONENT.hi);
        let nominal_q = speed_exponent_of(self.nominal, self.axis);
        let guess = (nominal_q + (measured - null_slope) / FIRST_GUESS_SENSITIVITY).clamp(lo, hi);
        let toward_nominal = if guess > nominal_q { -1.0 } else { 1.0 };
        let anchor = (guess + toward_nominal * ANCHOR_STEP).clamp(lo, hi);
        // More growth with speed steepens the slope.
        secant_match(
            measured,
            guess,
            anchor,
            (lo, hi),
            SECANT_STEPS,
            Monotone::Rising,
            |q| self.mean_slope_at(q),
        )
    }
}

/// The speed signature of one axis; when it stands out, the exponent that explains it. None
/// when the record cannot show one (no measured speed, or too steady a speed).
pub fn assess(
    ev: &Evidence,
    axis: ImageAxis,
    model_at: &ModelAt,
) -> Result<Option<Candidate>, AuditError> {
    let n = ev.data.residual.du.len();
    let Some(regressor) = SpeedRegressor::of(ev.nominal, 0..n) else {
        return Ok(None);
    };
    let i = axis as usize;
    let null: Vec<Slope> = ev
        .null
        .iter()
        .map(|s| regressor.slope(axis.flows(&s.residual)))
        .collect();
    let (m, sd) = null_moments(
        &null.iter().map(|s| s.per_ln_speed).collect::<Vec<_>>(),
        1e-3,
    );
    let data = regressor.slope(axis.flows(&ev.data.residual));
    let d = data.per_ln_speed;
    let z_null = ((d - m) / sd).abs();
    let z_own = ((d - m) / data.se.max(1e-12)).abs();
    let z = z_null.min(z_own);
    // Lack of fit: the data's scatter about their line against the model's about its own. A
    // variance that follows a power of the speed scatters as the model's does.
    let ln_scatter: Vec<f64> = null.iter().map(|s| s.scatter.max(1e-300).ln()).collect();
    let (ms, sds) = null_moments(&ln_scatter, 1e-3);
    let z_lack = (data.scatter.max(1e-300).ln() - ms) / sds;
    let nominal_q = speed_exponent_of(ev.nominal, axis);
    let what = format!(
        "the d{} variance goes as speed^{} over {} windows of {WINDOW_S} s where {} goes \
         as speed^{} (z = {} against its spread, {} against the record's own scatter about the fit)",
        axis.name(),
        significant_digits(d, 2),
        regressor.windows,
        ev.against.replacen("model's", "model's variance", 1),
        significant_digits(m, 2),
        significant_digits(z_null, 3),
        significant_digits(z_own, 3),
    );
    let no_cause = |z: f64, evidence: String| Candidate {
        signature: SIGNATURES[i],
        effect: None,
        z,
        evidence,
    };
    if z.is_finite() && z > Z_CLAIM && z_lack > Z_CLAIM {
        return Ok(Some(no_cause(
            z,
            format!(
                "{what}: but the variance scatters about that line {}x as much as the model's \
                 does (z = {}): it changes with the speed, but not as a power of it (a change \
                 of road, load or driving that coincides with the speed's, or motion the model \
                 lacks)",
                significant_digits((data.scatter / ms.exp()).sqrt(), 2),
                significant_digits(z_lack, 3),
            ),
        )));
    }
    if !z.is_finite() || z <= Z_CLAIM {
        let why = if z_null > Z_CLAIM {
            "the variance changes beyond the model's spread, but no more in step with the \
             speed than the record's own scatter allows (steering, a change of road or load)"
        } else {
            "within the model's own spread"
        };
        return Ok(Some(no_cause(z, format!("{what}: {why}"))));
    }
    let probe = Probe {
        nominal: ev.nominal,
        model_at,
        geometry: ev.geometry,
        range: 0..n,
        regressor: &regressor,
        axis,
        seeds: probe_seeds(ev.nominal),
        measurement: ev.measurement,
    };
    // A probe the model cannot run (an exponent that makes the slowest stretch's road take the
    // light out of the image, say) is not a cause either.
    let fitted = match probe.fit(d, m) {
        Ok(fitted) => fitted,
        Err(e) => {
            return Ok(Some(no_cause(
                z,
                format!(
                    "{what}: but the model cannot run the exponents that would explain it ({}), \
                     so it is not claimed",
                    e.message
                ),
            )))
        }
    };
    let Some(exponent) = fitted else {
        return Ok(Some(no_cause(
            z,
            format!(
                "{what}: but no speed exponent changes this axis's simulated variance (the \
             calibration leaves it no road term), so the catalogue has no cause for it"
            ),
        )));
    };
    if exponent <= SPEED_EXPONENT.lo || exponent >= SPEED_EXPONENT.hi {
        return Ok(Some(no_cause(
            z,
            format!(
            "{what}: beyond what any speed exponent in [{}, {}] gives, so the catalogue has no \
             cause for it",
            SPEED_EXPONENT.lo, SPEED_EXPONENT.hi
        ),
        )));
    }
    Ok(Some(Candidate {
        signature: SIGNATURES[i],
        effect: Some(Effect::SpeedAmplitude { exponent, axis }),
        z,
        evidence: format!(
            "{what}: the road-driven motion grows as speed^{} where the model's grows as \
             speed^{nominal_q} (a road of another waviness, or vibration that follows the \
             engine); set road_speed_exponent to {} on the axes that move {}",
            significant_digits(exponent, 2),
            significant_digits(exponent, 2),
            axis.name()
        ),
    }))
}

/// Refits the exponent on a part of the record: `data` and `null` (the baseline null's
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
    let unfit = || {
        AuditError::new(
            "measured",
            "the first part's speed does not vary enough to refit the speed exponent",
        )
    };
    let regressor = SpeedRegressor::of(nominal, range.clone()).ok_or_else(unfit)?;
    let null_slopes: Vec<f64> = null
        .iter()
        .map(|s| regressor.slope(axis.flows(&s.residual)).per_ln_speed)
        .collect();
    let (m, _) = null_moments(&null_slopes, 1e-3);
    let d = regressor.slope(axis.flows(&data.residual)).per_ln_speed;
    let probe = Probe {
        nominal,
        model_at,
        geometry,
        range,
        regressor: &regressor,
        axis,
        seeds: probe_seeds(nominal),
        measurement,
    };
    let exponent = probe.fit(d, m)?.ok_or_else(unfit)?;
    if exponent <= SPEED_EXPONENT.lo || exponent >= SPEED_EXPONENT.hi {
        return Err(unfit());
    }
    Ok(Effect::SpeedAmplitude { exponent, axis })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::defaults;
    use crate::physics::scenario::Link;

    fn ramp(n: usize, from_kmh: f64, to_kmh: f64) -> std::sync::Arc<[f64]> {
        (0..n)
            .map(|k| (from_kmh + (to_kmh - from_kmh) * k as f64 / (n - 1) as f64) / 3.6)
            .collect()
    }

    #[test]
    fn the_slope_reads_a_variance_that_grows_as_a_power_of_the_speed() {
        let mut s = defaults::scenario(Link::I2v);
        let n = 5000;
        s.speed_profile_mps = Some(ramp(n, 20.0, 40.0));
        let r = SpeedRegressor::of(&s, 0..n).expect("a ramp from 20 to 40 km/h varies");
        // White flows of sd v^1.5: variance ~ v^3.
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
        let profile = s.speed_profile_mps.clone().unwrap();
        let flows: Vec<f64> = profile
            .iter()
            .map(|v| {
                v.powf(1.5) * rand::Rng::sample::<f64, _>(&mut rng, rand_distr::StandardNormal)
            })
            .collect();
        let Slope {
            per_ln_speed: b,
            se,
            ..
        } = r.slope(&flows);
        assert!((b - 3.0).abs() < 3.0 * se, "slope {b} +- {se}");
        assert!(se < 0.3, "{se}");
    }

    #[test]
    fn a_steady_speed_or_a_short_record_has_no_regressor() {
        let mut s = defaults::scenario(Link::I2v);
        assert!(SpeedRegressor::of(&s, 0..5000).is_none(), "no profile");
        s.speed_profile_mps = Some(ramp(5000, 30.0, 30.5));
        assert!(SpeedRegressor::of(&s, 0..5000).is_none(), "steady");
        s.speed_profile_mps = Some(ramp(1000, 20.0, 40.0));
        assert!(SpeedRegressor::of(&s, 0..1000).is_none(), "4 windows");
        // At 30 fps a 0.25 s window holds 7 pairs: too few for a variance, and no panic.
        s.fps = 30.0;
        s.speed_profile_mps = Some(ramp(5000, 20.0, 40.0));
        assert!(SpeedRegressor::of(&s, 0..5000).is_none(), "30 fps");
    }
}
