//! `calibrate`: scale the vibration so the simulated flow variances match a target (numbers,
//! or the variances of a measured flow series).
//!
//! The degrees of freedom in `fit_axes` that move du (x, yaw) share one scale k_u, those that
//! move dv (y, pitch) one scale k_v; modes and road term of an axis scale together, so the
//! spectral shape of the model is kept and only its size is fitted. The variance is close to
//! a + b k^2 (a from the axes not fitted), so a secant iteration on k^2 converges in a few
//! simulations; the seed is fixed, so the fit is exact for that seed. A measured record on a
//! grid is matched by simulations rounded to it, whose variance moves in steps: the search
//! brackets the target and stops at the step it falls in (`fit.relative_error_*` says how close).

use serde::Serialize;

use super::simulate::scenario_flows;
use super::{load_flows, JobContext, JobError};
use crate::audit::model::{detect_resolution_px, quantise};
use crate::physics::motion::{analytic_flows, Flows};
use crate::physics::scenario::Scenario;
use crate::physics::vibration::{Dof, Vehicle, Vibration};
use crate::spec::{
    CalibrateSpec, CalibrationTarget, SpecError, VarianceTarget, CALIBRATE_MIN_FLOWS,
};
use crate::stats::{flow_stats, kl_flows, FlowStats, Kl, Moments};

#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
#[schema(as = CalibrationScale)]
pub struct Scale {
    pub du: f64,
    pub dv: f64,
}

#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
#[schema(as = CalibrationFit)]
pub struct Fit {
    pub target: VarianceTarget,
    pub achieved: FlowStats,
    pub relative_error_du: f64,
    pub relative_error_dv: f64,
    pub simulations: usize,
    /// The grid the measured flows lie on (0.1 px, as the paper's POC reported them), to which
    /// the simulations were rounded before their variances (and `achieved`) were taken; 0:
    /// continuous, or targets given as numbers.
    pub resolution_px: f64,
}

#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct CalibrateResult {
    pub kind: &'static str,
    /// The fitted vibration: pass it as `scenario.vibration` to reuse it.
    pub vibration: Vibration,
    /// Multipliers applied to the starting amplitudes of the fitted axes.
    pub scale: Scale,
    pub fit_axes: Vec<String>,
    pub fit: Fit,
    pub scenario: Scenario,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kl: Option<Kl>,
}

fn scaled(base: &Vibration, axes: &[(Vehicle, Dof)], k_u: f64, k_v: f64) -> Vibration {
    let mut v = base.clone();
    for &(vehicle, dof) in axes {
        let k = if dof.image_axis() == Some('u') {
            k_u
        } else {
            k_v
        };
        v.vehicle_mut(vehicle).scale(dof, k);
    }
    v
}

/// Simulated flows as measured flows on a grid of `resolution_px` (0: continuous) report them.
fn round_to(flows: &mut Flows, resolution_px: f64) {
    quantise(&mut flows.du, resolution_px);
    quantise(&mut flows.dv, resolution_px);
}

fn variances(s: &Scenario, resolution_px: f64) -> Result<(f64, f64), JobError> {
    let mut flows = scenario_flows(s, "scenario")?;
    round_to(&mut flows, resolution_px);
    Ok((
        Moments::of(&flows.du).variance_px2,
        Moments::of(&flows.dv).variance_px2,
    ))
}

/// Largest relative error of a fitted variance: past it the calibration fails naming why.
const MAX_RELATIVE_ERROR: f64 = 0.01;

/// Solves var(k) = target for k >= 0 given var(0) = a and a secant in k^2.
fn next_k2(a: f64, k2: f64, var_at_k2: f64, target: f64) -> f64 {
    let b = (var_at_k2 - a) / k2;
    if b <= 0.0 {
        return k2;
    }
    ((target - a) / b).max(0.0)
}

/// One axis's search for var(k^2) = target: the secant of [`next_k2`] until the trials bracket
/// the target (growing k^2 fourfold where the secant does not move it up), then the secant
/// between the bracket's ends, bisecting instead when the same end moved twice running (so a
/// one-sided approach cannot stall). Continuous flows' variance is close to linear in k^2, and
/// the first secant all but lands; flows rounded to a grid are not (a V2I du of 0.023 px sd
/// rounds mostly to 0: a small vibration gives a variance of 0, and a secant through it no
/// slope), and there the secant alone can overshoot without end or stand still.
struct Search {
    a: f64,
    target: f64,
    /// The largest k^2 below the target and the smallest at or above it, with their variances.
    below: Option<(f64, f64)>,
    above: Option<(f64, f64)>,
    /// The trial closest to the target (relative error, k^2).
    best: (f64, f64),
    /// Whether the last trial fell below the target.
    last_below: Option<bool>,
    /// The bracket's relative width in k^2 at which the search stops.
    bracket_tolerance: f64,
}

impl Search {
    /// Where a search stops: the variance within this of the target.
    const TOLERANCE: f64 = 1e-6;

    /// `on_grid`: the variances are of rounded flows, which move in steps; the search also stops
    /// once the bracket is 1e-4 of k^2 wide (the target falls inside a step, and no k^2 between
    /// meets it; the scale is then known to 5e-5, far inside the record's sampling error).
    fn new(a: f64, target: f64, on_grid: bool) -> Self {
        Self {
            a,
            target,
            bracket_tolerance: if on_grid { 1e-4 } else { 0.0 },
            // var(0): below the target, or the answer is k = 0.
            below: (a < target).then_some((0.0, a)),
            above: None,
            best: (f64::INFINITY, 1.0),
            last_below: None,
        }
    }

    fn relative_error(&self, var: f64) -> f64 {
        (var / self.target - 1.0).abs()
    }

    /// Records a trial.
    fn record(&mut self, k2: f64, var: f64) {
        let error = self.relative_error(var);
        if error < self.best.0 {
            self.best = (error, k2);
        }
        let below = var < self.target;
        if below {
            if self.below.is_none_or(|b| k2 > b.0) {
                self.below = Some((k2, var));
            }
        } else if self.above.is_none_or(|b| k2 < b.0) {
            self.above = Some((k2, var));
        }
        self.last_below = Some(below);
    }

    fn done(&self) -> bool {
        let narrow = match (self.below, self.above) {
            (Some(lo), Some(hi)) => hi.0 - lo.0 <= self.bracket_tolerance * hi.0,
            // Nothing below the target: the fitted axes are off and still too much.
            (None, Some(hi)) => hi.0 == 0.0,
            _ => false,
        };
        self.best.0 < Self::TOLERANCE || narrow
    }

    /// The next k^2 to try after the trial (k2, var), recorded.
    fn propose(&self, k2: f64, var: f64, same_end_again: bool) -> f64 {
        match (self.below, self.above) {
            (Some(lo), Some(hi)) if same_end_again || hi.1 <= lo.1 => (lo.0 + hi.0) / 2.0,
            (Some(lo), Some(hi)) => lo.0 + (self.target - lo.1) * (hi.0 - lo.0) / (hi.1 - lo.1),
            (_, None) => {
                let secant = next_k2(self.a, k2, var, self.target);
                if secant > k2 {
                    secant
                } else {
                    4.0 * k2
                }
            }
            (None, Some(_)) => next_k2(self.a, k2, var, self.target),
        }
    }

    /// Records the trial (k2, var) and proposes the next k^2.
    fn next(&mut self, k2: f64, var: f64) -> f64 {
        let same_end_again = self.last_below == Some(var < self.target);
        self.record(k2, var);
        self.propose(k2, var, same_end_again)
    }
}

pub fn run(spec: &CalibrateSpec, ctx: &JobContext) -> Result<CalibrateResult, JobError> {
    let mut scenario = spec.scenario.clone();
    let (target, measured) = match &spec.target {
        CalibrationTarget::Variances(t) => (*t, None),
        CalibrationTarget::Measured(src) => {
            let m = load_flows(ctx, src, "measured", scenario.fps)?;
            let max_pairs = crate::spec::scenario::limits::FRAMES_MAX as usize - 1;
            if m.du.len() > max_pairs {
                return Err(SpecError::new(
                    "measured",
                    format!(
                        "has {} flow pairs; a calibration takes at most {max_pairs} (the \
                         scenario's frame limit): calibrate on a part of the record",
                        m.du.len()
                    ),
                )
                .into());
            }
            let frames = m.du.len() as u32 + 1;
            if spec.frames_given && frames != scenario.frames {
                return Err(SpecError::new(
                    "scenario.frames",
                    format!(
                        "is {} but the measured series has {} flows ({} frames)",
                        scenario.frames,
                        m.du.len(),
                        frames
                    ),
                )
                .into());
            }
            if m.du.len() < CALIBRATE_MIN_FLOWS {
                return Err(SpecError::new(
                    "measured",
                    format!(
                        "needs at least {CALIBRATE_MIN_FLOWS} flows to fit variances, has {}",
                        m.du.len()
                    ),
                )
                .into());
            }
            scenario.frames = frames;
            // The record's length sets the motion: its geometry is checked now.
            crate::spec::scenario::check_geometry(&scenario, "scenario")?;
            let (stats, _) = flow_stats(&m.du, &m.dv);
            for (name, moments) in [("du", &stats.du), ("dv", &stats.dv)] {
                if moments.variance_px2.is_nan() || moments.variance_px2 <= 0.0 {
                    return Err(SpecError::new(
                        "measured",
                        format!(
                            "{name} does not vary (its {} finite flows are all {} px): no \
                             vibration amplitude fits a record without motion",
                            moments.count, moments.mean_px
                        ),
                    )
                    .into());
                }
            }
            (
                VarianceTarget {
                    du_variance_px2: stats.du.variance_px2,
                    dv_variance_px2: stats.dv.variance_px2,
                },
                Some(m),
            )
        }
    };
    // Measured flows on a grid (the paper's POC gave 0.1 px) are matched by simulations
    // rounded to it: the rounding's variance is not the motion's.
    let resolution_px = measured
        .as_ref()
        .map_or(0.0, |m| detect_resolution_px(m, &[]));
    let moves = |axis: char| {
        spec.fit_axes.iter().any(|(v, d)| {
            d.image_axis() == Some(axis) && !scenario.vibration.vehicle(*v).is_still(*d)
        })
    };
    for (axis, name) in [('u', "du"), ('v', "dv")] {
        if !moves(axis) {
            return Err(SpecError::new(
                "fit_axes",
                format!("no vibrating degree of freedom among fit_axes moves {name}; add one (e.g. camera.{}) or give the scenario a vibration on it", if axis == 'u' { "yaw" } else { "pitch" }),
            )
            .into());
        }
    }
    let base = scenario.vibration.clone();
    let with = |k_u: f64, k_v: f64| {
        let mut s = scenario.clone();
        s.vibration = scaled(&base, &spec.fit_axes, k_u, k_v);
        s
    };
    // Past the given amplitudes, leaving the model's domain is the target's fault, not the
    // scenario's: say which scaling did it.
    let target_field = if measured.is_some() {
        "measured"
    } else {
        "target"
    };
    let scaled_variances = |k_u: f64, k_v: f64| -> Result<(f64, f64), JobError> {
        let (_, mut flows) = analytic_flows(&with(k_u, k_v)).map_err(|e| {
            SpecError::new(
                target_field,
                format!(
                    "no vibration in the model's domain reaches these variances: with the du \
                     amplitudes x{} and the dv amplitudes x{}, {e}",
                    crate::audit::significant_digits(k_u, 3),
                    crate::audit::significant_digits(k_v, 3),
                ),
            )
        })?;
        round_to(&mut flows, resolution_px);
        Ok((
            Moments::of(&flows.du).variance_px2,
            Moments::of(&flows.dv).variance_px2,
        ))
    };
    let (a_u, a_v) = variances(&with(0.0, 0.0), resolution_px)?;
    let mut search = [
        Search::new(a_u, target.du_variance_px2, resolution_px > 0.0),
        Search::new(a_v, target.dv_variance_px2, resolution_px > 0.0),
    ];
    let mut k2 = [1.0, 1.0];
    let mut achieved = variances(&with(1.0, 1.0), resolution_px)?;
    let mut sims = 2;
    const MAX_SIMULATIONS: usize = 24;
    loop {
        let var = [achieved.0, achieved.1];
        // An axis that is done keeps its k^2 (its trials go on being recorded, the other
        // axis's scale moving its variance a little).
        for i in 0..2 {
            if search[i].done() {
                search[i].record(k2[i], var[i]);
            } else {
                k2[i] = search[i].next(k2[i], var[i]);
            }
        }
        if search.iter().all(Search::done) || sims >= MAX_SIMULATIONS {
            break;
        }
        achieved = scaled_variances(k2[0].sqrt(), k2[1].sqrt())?;
        sims += 1;
        ctx.progress
            .checkpoint(sims as f64 / MAX_SIMULATIONS as f64)?;
    }
    // The closest trial of each axis (on a grid the target may fall inside a step).
    let (k_u, k_v) = (search[0].best.1.sqrt(), search[1].best.1.sqrt());
    for (axis, s) in ["du", "dv"].iter().zip(&search) {
        if s.best.0 > MAX_RELATIVE_ERROR {
            let a = s.a / s.target - 1.0;
            let why = if a >= 0.0 {
                format!(
                    "the degrees of freedom outside fit_axes already give {} % more {axis} \
                     variance than the target: fit them too, or lower them",
                    crate::audit::significant_digits(100.0 * a, 3)
                )
            } else {
                format!(
                    "the closest fit misses it by {} % (simulations rounded to a {resolution_px} \
                     px grid move in steps; a record that hardly leaves the grid's zero cannot \
                     be matched)",
                    crate::audit::significant_digits(100.0 * s.best.0, 3)
                )
            };
            return Err(SpecError::new(
                target_field,
                format!("no scale of fit_axes reaches the {axis} variance: {why}"),
            )
            .into());
        }
    }
    let fitted = with(k_u, k_v);
    let mut flows = scenario_flows(&fitted, "scenario")?;
    round_to(&mut flows, resolution_px);
    let (stats, _) = flow_stats(&flows.du, &flows.dv);
    let kl = measured
        .as_ref()
        .map(|m| kl_flows((&m.du, &m.dv), (&flows.du, &flows.dv)));
    Ok(CalibrateResult {
        kind: "calibrate",
        vibration: fitted.vibration.clone(),
        scale: Scale { du: k_u, dv: k_v },
        fit_axes: spec
            .fit_axes
            .iter()
            .map(|(v, d)| {
                format!(
                    "{}.{}",
                    if *v == Vehicle::Camera {
                        "camera"
                    } else {
                        "transmitter"
                    },
                    d.name()
                )
            })
            .collect(),
        fit: Fit {
            target,
            achieved: stats,
            relative_error_du: stats.du.variance_px2 / target.du_variance_px2 - 1.0,
            relative_error_dv: stats.dv.variance_px2 / target.dv_variance_px2 - 1.0,
            // The trials and the fitted model's run.
            simulations: sims + 1,
            resolution_px,
        },
        scenario: fitted,
        kl,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// var = k^6 (k2^3): steeper in k^2 than the secant through var(0) can follow, as a
    /// rounded variance is where the flows hardly leave the grid's zero.
    fn steep(k2: f64) -> f64 {
        k2.powi(3)
    }

    #[test]
    fn the_bracketed_secant_converges_where_the_secant_alone_oscillates() {
        let target = 8.0; // at k2 = 2
        let mut k2 = 1.0;
        for _ in 0..24 {
            k2 = next_k2(0.0, k2, steep(k2), target);
        }
        assert!((k2 - 2.0).abs() > 0.5, "the plain secant settled at {k2}");
        let mut search = Search::new(0.0, target, false);
        let mut k2 = 1.0;
        for _ in 0..24 {
            k2 = search.next(k2, steep(k2));
        }
        search.next(k2, steep(k2));
        assert!(search.relative_error(steep(search.best.1)) < 1e-6);
        assert!((search.best.1 - 2.0).abs() < 1e-6, "{}", search.best.1);
    }
}
