//! `simulate` and `sweep`: one scenario, or scenario fields varied over a grid.

use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::error::{from_value, join, Range, SpecError};
use super::scenario::ScenarioDto;
use super::{parse_scenario, parse_source, Source, SourceDto};
use crate::physics::scenario::Scenario;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Flows from the exact projection of the transmitter's reference point.
    Analytic,
    /// Render the frames (`measure::render`) and measure them with POC.
    Image,
}

#[derive(Debug, Clone)]
pub struct SimulateSpec {
    pub scenario: Scenario,
    /// How `method: image` renders frames (defaults when not given).
    pub render: crate::measure::render::RenderOptions,
    pub method: Method,
    pub measured: Option<Source>,
    pub include_flows: bool,
}

#[derive(Debug, Clone)]
pub struct SweepPoint {
    /// The axis values of this point, in axis order.
    pub values: serde_json::Map<String, Value>,
    pub scenario: Scenario,
}

#[derive(Debug, Clone)]
pub struct SweepSpec {
    pub axes: Vec<(String, Vec<Value>)>,
    pub points: Vec<SweepPoint>,
}

/// `simulate`: flows of one scenario, their statistics and histograms; KL against measured
/// flows when given.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct SimulateDto {
    #[allow(dead_code)]
    kind: String,
    #[schema(value_type = ScenarioDto)]
    scenario: Value,
    /// `analytic` (default) or `image` (render frames and measure them with POC).
    method: Option<Method>,
    /// Measured flows (CSV `frame,du,dv`) to compare with.
    #[schema(value_type = Option<SourceDto>)]
    measured: Option<Value>,
    include_flows: Option<bool>,
    /// How `method: image` renders frames (every field has a default).
    #[schema(value_type = Option<crate::measure::render::RenderOptions>)]
    render: Option<Value>,
}

pub(super) fn parse_render(
    value: &Value,
    path: &str,
) -> Result<crate::measure::render::RenderOptions, SpecError> {
    let r: crate::measure::render::RenderOptions = from_value(value, path)?;
    if !matches!(r.bit_depth, 8 | 12 | 16) {
        return Err(SpecError::new(
            join(path, "bit_depth"),
            format!("unsupported bit depth {}: one of 8, 12, 16", r.bit_depth),
        ));
    }
    Range::open_closed(0.0, 1.0).check(&join(path, "fill_factor"), r.fill_factor)?;
    Range::closed(0.0, 10.0).check(&join(path, "plateau_fraction"), r.plateau_fraction)?;
    Range::closed(0.0, 1.0).check(&join(path, "sky_fraction"), r.sky_fraction)?;
    Range::closed(0.0, 20.0).check(&join(path, "blur_sigma_px"), r.blur_sigma_px)?;
    Range::closed(0.0, 100.0).check(&join(path, "shot_noise_dn_per_e"), r.shot_noise_dn_per_e)?;
    Range::closed(0.0, 1000.0).check(&join(path, "read_noise_dn"), r.read_noise_dn)?;
    Ok(r)
}

pub(super) fn parse_simulate(value: &Value) -> Result<SimulateSpec, SpecError> {
    let dto: SimulateDto = from_value(value, "")?;
    let method = dto.method.unwrap_or(Method::Analytic);
    let render = match (&dto.render, method) {
        (Some(_), Method::Analytic) => {
            return Err(SpecError::new(
                "render",
                "render options need method 'image'",
            ))
        }
        (Some(r), Method::Image) => parse_render(r, "render")?,
        (None, _) => Default::default(),
    };
    Ok(SimulateSpec {
        render,
        scenario: parse_scenario(&dto.scenario, "scenario")?,
        method,
        measured: dto
            .measured
            .as_ref()
            .map(|m| parse_source(m, "measured"))
            .transpose()?,
        include_flows: dto.include_flows.unwrap_or(false),
    })
}

/// Most points one sweep may have.
pub const SWEEP_POINTS_MAX: usize = 100_000;
/// Most bytes of spec (base plus axis values, as JSON) all the points of a sweep may copy.
pub const SWEEP_POINT_BYTES_MAX: usize = 64_000_000;

/// `sweep`: scenario fields varied over a grid, one point per combination.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct SweepDto {
    #[allow(dead_code)]
    kind: String,
    /// A scenario; fields that are axes may be left out.
    #[schema(value_type = Object)]
    base: Value,
    /// Field name (dotted for nested ones, e.g. `camera.focal_length_mm`) -> list of values;
    /// not `transmitter` fields (the analytic model the points run follows the transmitter's
    /// reference point, so they would give identical points).
    #[schema(value_type = Object)]
    axes: serde_json::Map<String, Value>,
}

/// The first field on a dotted path (`camera.focal_length_mm`) that `base` gives as something
/// other than an object, which setting the path would overwrite: `("camera", [35, 10])`.
fn not_an_object_on<'b>(base: &'b Value, path: &str) -> Option<(String, &'b Value)> {
    let parts: Vec<&str> = path.split('.').collect();
    let mut cur = base;
    for (i, part) in parts[..parts.len() - 1].iter().enumerate() {
        match cur.get(part) {
            Some(next) if next.is_object() => cur = next,
            Some(next) => return Some((parts[..=i].join("."), next)),
            None => return None,
        }
    }
    None
}

/// Sets a dotted field path (`camera.focal_length_mm`) in a JSON object.
fn set_path(target: &mut Value, path: &str, value: Value) {
    let mut cur = target;
    let parts: Vec<&str> = path.split('.').collect();
    for (i, part) in parts.iter().enumerate() {
        if !cur.is_object() {
            *cur = Value::Object(Default::default());
        }
        let obj = cur.as_object_mut().expect("made an object above");
        if i + 1 == parts.len() {
            obj.insert(part.to_string(), value);
            return;
        }
        cur = obj
            .entry(part.to_string())
            .or_insert_with(|| Value::Object(Default::default()));
    }
}

pub(super) fn parse_sweep(value: &Value) -> Result<SweepSpec, SpecError> {
    let dto: SweepDto = from_value(value, "")?;
    if !dto.base.is_object() {
        return Err(SpecError::new("base", "must be a scenario object"));
    }
    if dto.axes.is_empty() {
        return Err(SpecError::new(
            "axes",
            "needs at least one axis: field name -> list of values",
        ));
    }
    let mut axes = Vec::new();
    let mut total: usize = 1;
    for (name, vals) in &dto.axes {
        let field = format!("axes.{name}");
        let list = vals
            .as_array()
            .ok_or_else(|| SpecError::new(&field, "must be a list of values"))?;
        if list.is_empty() {
            return Err(SpecError::new(&field, "must list at least one value"));
        }
        if name.is_empty() || name.split('.').any(|p| p.is_empty()) {
            return Err(SpecError::new(&field, "is not a scenario field name"));
        }
        if let Some((at, given)) = not_an_object_on(&dto.base, name) {
            return Err(SpecError::new(
                format!("base.{at}"),
                format!(
                    "must be a JSON object for the axis {name} to set a field in, got {}",
                    super::json::type_name(given)
                ),
            ));
        }
        // Sweep points run the analytic model, which follows the transmitter's reference
        // point: its type, size and layout would give identical points.
        if name == "transmitter" || name.starts_with("transmitter.") {
            return Err(SpecError::new(
                &field,
                "a sweep runs the analytic model, which follows the transmitter's reference \
                 point: its type, size and layout shape only rendered frames, so every point \
                 would be the same (compare them with simulate jobs of method 'image')",
            ));
        }
        total = total.saturating_mul(list.len());
        axes.push((name.clone(), list.clone()));
    }
    if total > SWEEP_POINTS_MAX {
        // Past usize the product is only known as a power of ten.
        let count = if total == usize::MAX {
            let log10: f64 = axes.iter().map(|(_, l)| (l.len() as f64).log10()).sum();
            format!("about 1e{} points", log10.floor())
        } else {
            format!("{total} points")
        };
        return Err(SpecError::new(
            "axes",
            format!("the axes make {count}; at most {SWEEP_POINTS_MAX}"),
        ));
    }
    // Every point holds its own copy of the base and of its axis values: bound what that costs
    // before building them (a few large vibration patches times many seeds would take gigabytes).
    let point_bytes = total
        .saturating_mul(dto.base.to_string().len())
        .saturating_add(
            axes.iter()
                .map(|(_, list)| {
                    let bytes: usize = list.iter().map(|v| v.to_string().len()).sum();
                    bytes.saturating_mul(total / list.len())
                })
                .fold(0usize, usize::saturating_add),
        );
    if point_bytes > SWEEP_POINT_BYTES_MAX {
        return Err(SpecError::new(
            "axes",
            format!(
                "the {total} points, each a copy of base with its axis values, come to {} MB of \
                 spec; at most {} MB: sweep fewer points, or smaller values (what does not change \
                 belongs in base, once)",
                point_bytes / 1_000_000,
                SWEEP_POINT_BYTES_MAX / 1_000_000
            ),
        ));
    }
    let mut points = Vec::with_capacity(total);
    for index in 0..total {
        let mut scenario = dto.base.clone();
        let mut values = serde_json::Map::new();
        let mut rest = index;
        // The last axis varies fastest.
        let mut picks = vec![0; axes.len()];
        for (a, (_, list)) in axes.iter().enumerate().rev() {
            picks[a] = rest % list.len();
            rest /= list.len();
        }
        for ((name, list), &i) in axes.iter().zip(&picks) {
            set_path(&mut scenario, name, list[i].clone());
            values.insert(name.clone(), list[i].clone());
        }
        let resolved = parse_scenario(&scenario, "base").map_err(|e| {
            // Name the axis value when the failing field is a swept one.
            let swept = axes.iter().zip(&picks).find(|((name, _), _)| {
                e.field == format!("base.{name}")
                    || e.field.starts_with(&format!("base.{name}."))
                    || e.field.starts_with(&format!("base.{name}["))
            });
            match swept {
                // An axis that is no scenario field is the axis's fault, not its value's.
                Some(((name, _), _))
                    if e.field == format!("base.{name}")
                        && e.message.starts_with("unknown field") =>
                {
                    SpecError::new(
                        format!("axes.{name}"),
                        format!("is not a scenario field: {}", e.message),
                    )
                }
                Some(((name, _), &i)) => {
                    SpecError::new(format!("axes.{name}[{i}]"), e.message.clone())
                }
                // A base field fails at this point through a swept one (an offset leaving
                // the image at a swept distance): say which point.
                None => SpecError::new(
                    e.field.clone(),
                    format!(
                        "at point {index} ({}): {}",
                        serde_json::Value::Object(values.clone()),
                        e.message
                    ),
                ),
            }
        })?;
        points.push(SweepPoint {
            values,
            scenario: resolved,
        });
    }
    Ok(SweepSpec { axes, points })
}

#[cfg(test)]
mod tests {
    use super::super::parse_job;
    use super::*;

    /// What the model cannot carry is refused by field, not dropped: a transmitter's posture
    /// (the light is a point), and a road term on a roadside mount (it is not driven).
    #[test]
    fn motion_the_model_cannot_carry_is_refused_by_field() {
        let refused = |link: &str, vibration: Value| {
            let spec = serde_json::json!({"kind": "simulate", "scenario": {"link": link, "vibration": vibration}});
            parse_job(&spec).unwrap_err()
        };
        let e = refused(
            "v2i",
            serde_json::json!({"transmitter": {"pitch": {"road_mrad_per_sqrt_m": 50}}}),
        );
        assert_eq!(
            e.field,
            "scenario.vibration.transmitter.pitch.road_mrad_per_sqrt_m"
        );
        assert!(
            e.message
                .starts_with("a transmitter's posture does not move its image"),
            "{e}"
        );
        let e = refused(
            "i2v",
            serde_json::json!({"transmitter": {"yaw": {"modes": [{"freq_hz": 2, "amplitude_mrad": 1}]}}}),
        );
        assert_eq!(e.field, "scenario.vibration.transmitter.yaw.modes");
        let e = refused(
            "i2v",
            serde_json::json!({"transmitter": {"x": {"road_mm_per_sqrt_m": 5}}}),
        );
        assert_eq!(
            e.field,
            "scenario.vibration.transmitter.x.road_mm_per_sqrt_m"
        );
        assert!(
            e.message
                .starts_with("the transmitter of the i2v link stands by the road"),
            "{e}"
        );
        let e = refused(
            "v2i",
            serde_json::json!({"camera": {"y": {"impulses": {"rate_hz": 2, "amplitude_mm": 1}}}}),
        );
        assert_eq!(e.field, "scenario.vibration.camera.y.impulses");
        // A mount's sway as modes, and the moving vehicle's road, are the model's.
        for (link, vibration) in [
            (
                "i2v",
                serde_json::json!({"transmitter": {"x": {"modes": [{"freq_hz": 1.5, "amplitude_mm": 2}]}}}),
            ),
            (
                "v2i",
                serde_json::json!({"transmitter": {"x": {"road_mm_per_sqrt_m": 5}}}),
            ),
        ] {
            let spec = serde_json::json!({"kind": "simulate", "scenario": {"link": link, "vibration": vibration}});
            assert!(parse_job(&spec).is_ok(), "{link} {vibration}");
        }
    }

    #[test]
    fn a_sweep_that_would_copy_too_much_spec_into_its_points_is_refused() {
        let modes: Vec<Value> = (0..64)
            .map(|i| serde_json::json!({"freq_hz": 1.0 + i as f64 * 0.37, "amplitude_mrad": 0.001}))
            .collect();
        let seeds: Vec<Value> = (0..30_000).map(Value::from).collect();
        let spec = serde_json::json!({
            "kind": "sweep",
            "base": {"link": "i2v", "vibration": {"camera": {"pitch": {"modes": modes}}}},
            "axes": {"seed": seeds},
        });
        let e = parse_job(&spec).unwrap_err();
        assert_eq!(e.field, "axes", "{e}");
        assert!(e.message.contains("30000 points"), "{e}");
    }

    #[test]
    fn a_sweep_too_large_to_count_is_refused_with_its_order_of_magnitude() {
        let ten: Vec<Value> = (0..10).map(Value::from).collect();
        let axes: serde_json::Map<String, Value> = (0..24)
            .map(|i| (format!("camera.axis{i}"), Value::from(ten.clone())))
            .collect();
        let spec = serde_json::json!({"kind": "sweep", "base": {"link": "i2v"}, "axes": axes});
        let e = parse_job(&spec).unwrap_err();
        assert_eq!(e.field, "axes", "{e}");
        assert!(e.message.contains("about 1e24 points"), "{e}");
    }
}
