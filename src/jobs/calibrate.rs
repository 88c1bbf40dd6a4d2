//! `calibrate`: scale the vibration so the simulated flow variances match a target (numbers,
//! or the variances of a measured flow series).
//!
//! The degrees of freedom in `fit_axes` that move du (x, yaw) share one scale k_u, those that
//! move dv (y, pitch) one scale k_v; modes and road term of an axis scale together, so the
//! spectral shape of the model is kept and only its size is fitted. The variance is close to
//! a + b k^2 (a from the axes not fitted), so a secant iteration on k^2 converges in a few
//! simulations; the seed is fixed, so the fit is exact for that seed.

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

/// Solves var(k) = target for k >= 0 given var(0) = a and a secant in k^2.
fn next_k2(a: f64, k2: f64, var_at_k2: f64, target: f64) -> f64 {
    let b = (var_at_k2 - a) / k2;
    if b <= 0.0 {
        return k2;
    }
    ((target - a) / b).max(0.0)
}

/// One axis's search for var(k^2) = target: the secant of [`next_k2`] until the trials bracket
/// the target, then the secant between the bracket's ends, bisecting when the same end moved
/// twice running (the Illinois cure for a one-sided approach). Continuous flows' variance is
/// close to linear in k^2, and the first secant all but lands; flows rounded to a grid are not
/// (a V2I du of 0.023 px sd rounds mostly to 0), and there the secant of `next_k2` alone can
/// overshoot without end.
struct Search {
    a: f64,
    target: f64,
    /// The largest k^2 below the target and the smallest above it, with their variances.
    below: Option<(f64, f64)>,
    above: Option<(f64, f64)>,
    /// The trial closest to the target (relative error, k^2).
    best: (f64, f64),
    /// Whether the last trial fell below the target.
    last_below: Option<bool>,
}

impl Search {
    fn new(a: f64, target: f64) -> Self {
        Self {
            a,
            target,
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

    /// Records the trial (k2, var) and proposes the next k^2.
    fn next(&mut self, k2: f64, var: f64) -> f64 {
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
        let same_end_again = self.last_below == Some(below);
        self.last_below = Some(below);
        match (self.below, self.above) {
            (Some(lo), Some(hi)) if same_end_again => (lo.0 + hi.0) / 2.0,
            (Some(lo), Some(hi)) if hi.1 > lo.1 => {
                lo.0 + (self.target - lo.1) * (hi.0 - lo.0) / (hi.1 - lo.1)
            }
            (Some(lo), Some(hi)) => (lo.0 + hi.0) / 2.0,
            _ => next_k2(self.a, k2, var, self.target),
        }
    }
}

pub fn run(spec: &CalibrateSpec, ctx: &JobContext) -> Result<CalibrateResult, JobError> {
    let mut scenario = spec.scenario.clone();
    let (target, measured) = match &spec.target {
        CalibrationTarget::Variances(t) => (*t, None),
        CalibrationTarget::Measured(src) => {
            let m = load_flows(ctx, src, "measured")?;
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
        Search::new(a_u, target.du_variance_px2),
        Search::new(a_v, target.dv_variance_px2),
    ];
    let (mut k2_u, mut k2_v) = (1.0, 1.0);
    let mut sims = 1;
    let mut achieved = variances(&with(1.0, 1.0), resolution_px)?;
    const MAX_SIMULATIONS: usize = 24;
    while sims < MAX_SIMULATIONS {
        sims += 1;
        if search[0].relative_error(achieved.0) < 1e-6
            && search[1].relative_error(achieved.1) < 1e-6
        {
            break;
        }
        k2_u = search[0].next(k2_u, achieved.0);
        k2_v = search[1].next(k2_v, achieved.1);
        achieved = scaled_variances(k2_u.sqrt(), k2_v.sqrt())?;
        ctx.progress
            .checkpoint(sims as f64 / MAX_SIMULATIONS as f64)?;
    }
    // Rounded variances move in steps, which a search may straddle without meeting the target:
    // the closest trial is kept.
    for (s, (k2, var)) in search
        .iter_mut()
        .zip([(k2_u, achieved.0), (k2_v, achieved.1)])
    {
        s.next(k2, var);
    }
    let (k_u, k_v) = (search[0].best.1.sqrt(), search[1].best.1.sqrt());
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
        let mut search = Search::new(0.0, target);
        let mut k2 = 1.0;
        for _ in 0..24 {
            k2 = search.next(k2, steep(k2));
        }
        search.next(k2, steep(k2));
        assert!(search.relative_error(steep(search.best.1)) < 1e-6);
        assert!((search.best.1 - 2.0).abs() < 1e-6, "{}", search.best.1);
    }
}
