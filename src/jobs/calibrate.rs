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
use crate::physics::motion::analytic_flows;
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

fn variances(s: &Scenario) -> Result<(f64, f64), JobError> {
    let flows = scenario_flows(s, "scenario")?;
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
        let (_, flows) = analytic_flows(&with(k_u, k_v)).map_err(|e| {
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
        Ok((
            Moments::of(&flows.du).variance_px2,
            Moments::of(&flows.dv).variance_px2,
        ))
    };
    let (a_u, a_v) = variances(&with(0.0, 0.0))?;
    let (mut k2_u, mut k2_v) = (1.0, 1.0);
    let mut sims = 1;
    let mut achieved = variances(&with(1.0, 1.0))?;
    const MAX_SIMULATIONS: usize = 24;
    while sims < MAX_SIMULATIONS {
        sims += 1;
        let rel = |v: f64, t: f64| (v / t - 1.0).abs();
        if rel(achieved.0, target.du_variance_px2) < 1e-6
            && rel(achieved.1, target.dv_variance_px2) < 1e-6
        {
            break;
        }
        k2_u = next_k2(a_u, k2_u, achieved.0, target.du_variance_px2);
        k2_v = next_k2(a_v, k2_v, achieved.1, target.dv_variance_px2);
        achieved = scaled_variances(k2_u.sqrt(), k2_v.sqrt())?;
        ctx.progress
            .checkpoint(sims as f64 / MAX_SIMULATIONS as f64)?;
    }
    let (k_u, k_v) = (k2_u.sqrt(), k2_v.sqrt());
    let fitted = with(k_u, k_v);
    let flows = scenario_flows(&fitted, "scenario")?;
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
        },
        scenario: fitted,
        kl,
    })
}
