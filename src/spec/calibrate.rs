//! `calibrate`: vibration amplitudes scaled to target variances or to a measured series.

use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::error::{from_value, Range, SpecError};
use super::scenario::ScenarioDto;
use super::scenario::{check_geometry, parse_scenario_fields};
use super::{parse_source, Source, SourceDto};
use crate::physics::scenario::Scenario;
use crate::physics::vibration::{Dof, Vehicle};

/// Flow variances to calibrate to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct VarianceTarget {
    pub du_variance_px2: f64,
    pub dv_variance_px2: f64,
}

#[derive(Debug, Clone)]
pub enum CalibrationTarget {
    Variances(VarianceTarget),
    Measured(Source),
}

#[derive(Debug, Clone)]
pub struct CalibrateSpec {
    pub scenario: Scenario,
    /// True when the spec fixed `scenario.frames` (a measured series must then match it).
    pub frames_given: bool,
    pub target: CalibrationTarget,
    /// Degrees of freedom whose amplitudes are scaled; every vibrating one when not given.
    pub fit_axes: Vec<(Vehicle, Dof)>,
}

/// `calibrate`: vibration amplitudes scaled to target variances or to measured flows.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct CalibrateDto {
    #[allow(dead_code)]
    kind: String,
    #[schema(value_type = ScenarioDto)]
    scenario: Value,
    /// Either `target` or `measured`.
    #[schema(value_type = Option<VarianceTarget>)]
    target: Option<Value>,
    #[schema(value_type = Option<SourceDto>)]
    measured: Option<Value>,
    /// Degrees of freedom to scale, e.g. `camera.pitch` (default: every vibrating one).
    fit_axes: Option<Vec<String>>,
}

/// Parses `camera.pitch`-style names of vibration degrees of freedom.
pub fn parse_axis_name(name: &str) -> Option<(Vehicle, Dof)> {
    let (v, d) = name.split_once('.')?;
    let vehicle = match v {
        "camera" => Vehicle::Camera,
        "transmitter" => Vehicle::Transmitter,
        _ => return None,
    };
    let dof = Dof::ALL.into_iter().find(|dof| dof.name() == d)?;
    Some((vehicle, dof))
}

/// Fewer flows than this estimate no variance worth calibrating to.
pub const CALIBRATE_MIN_FLOWS: usize = 10;

pub(super) fn parse_calibrate(value: &Value) -> Result<CalibrateSpec, SpecError> {
    let dto: CalibrateDto = from_value(value, "")?;
    let scenario = parse_scenario_fields(&dto.scenario, "scenario")?;
    let frames_given = super::scenario::states(&dto.scenario, "frames");
    // A measured series sets the frames when the spec does not: the job checks the geometry
    // then.
    if frames_given || dto.measured.is_none() {
        check_geometry(&scenario, "scenario")?;
    }
    let target = match (&dto.target, &dto.measured) {
        (Some(t), None) => {
            let t: VarianceTarget = from_value(t, "target")?;
            let positive = Range::open_closed(0.0, 1e6);
            positive.check("target.du_variance_px2", t.du_variance_px2)?;
            positive.check("target.dv_variance_px2", t.dv_variance_px2)?;
            if scenario.frames as usize <= CALIBRATE_MIN_FLOWS {
                return Err(SpecError::new(
                    "scenario.frames",
                    format!(
                        "calibrating to variances needs at least {} frames ({CALIBRATE_MIN_FLOWS} \
                         flows) to estimate them, has {}",
                        CALIBRATE_MIN_FLOWS + 1,
                        scenario.frames
                    ),
                ));
            }
            CalibrationTarget::Variances(t)
        }
        (None, Some(m)) => CalibrationTarget::Measured(parse_source(m, "measured")?),
        _ => return Err(SpecError::new("target", "give exactly one of target {du_variance_px2, dv_variance_px2} or measured (a flow series)")),
    };
    let fit_axes = match dto.fit_axes {
        None => {
            let mut all = Vec::new();
            for vehicle in [Vehicle::Camera, Vehicle::Transmitter] {
                for dof in Dof::ALL {
                    if dof.image_axis().is_some()
                        && !scenario.vibration.vehicle(vehicle).is_still(dof)
                    {
                        all.push((vehicle, dof));
                    }
                }
            }
            all
        }
        Some(names) => names
            .iter()
            .enumerate()
            .map(|(i, n)| {
                // A transmitter's posture does not move its image (the scenario refuses it).
                let parsed = parse_axis_name(n).filter(|(v, d)| {
                    d.image_axis().is_some()
                        && !(*v == Vehicle::Transmitter && matches!(d, Dof::Pitch | Dof::Yaw))
                });
                parsed.ok_or_else(|| {
                    SpecError::new(
                        format!("fit_axes[{i}]"),
                        format!(
                            "'{n}' is not one of camera.x|y|pitch|yaw, transmitter.x|y (a \
                             transmitter's posture does not move its image)"
                        ),
                    )
                })
            })
            .collect::<Result<_, _>>()?,
    };
    Ok(CalibrateSpec {
        scenario,
        frames_given,
        target,
        fit_axes,
    })
}
