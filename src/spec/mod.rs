//! The wire format of every job kind (the same JSON over HTTP and in `occsim run`) and its
//! validation into resolved specs. The only module that knows field names of the wire format.
//!
//! Parse, don't validate: `parse_job` turns JSON into a [`JobSpec`] whose scenarios are fully
//! resolved, or a [`SpecError`] naming the field.

pub mod design;
pub mod error;
pub mod scenario;
pub mod schema;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};
use serde_json::Value;

pub use error::{from_value, join, Range, SpecError};
pub use scenario::{parse_scenario, ScenarioDto};

use crate::audit::FlowAuditOptions;
use crate::measure::sampling::Gyro;
use crate::physics::camera::Camera;
use crate::physics::illumination::{Led, LinkAngles};
use crate::physics::pixel_aperture::PixelModel;
use crate::physics::scenario::Scenario;
use crate::physics::vibration::{Dof, Vehicle};

/// Every job kind of the contract; those this build does not run are refused by name.
pub const JOB_KINDS: [&str; 8] = [
    "simulate",
    "sweep",
    "illumination",
    "track",
    "calibrate",
    "audit",
    "illumination_audit",
    "design",
];

/// Where measured data comes from. `file` only in `occsim run`; the server only takes datasets.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    File(PathBuf),
    Dataset(String),
}

/// Measured data: `{"dataset": "<id>"}` of an upload (`{"file": "path"}` only in `occsim run`).
#[derive(Debug, Clone, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[schema(as = DataSource)]
#[serde(deny_unknown_fields)]
struct SourceDto {
    file: Option<String>,
    dataset: Option<String>,
}

fn parse_source(value: &Value, path: &str) -> Result<Source, SpecError> {
    let dto: SourceDto = from_value(value, path)?;
    match (dto.file, dto.dataset) {
        (Some(f), None) if !f.is_empty() => Ok(Source::File(PathBuf::from(f))),
        (None, Some(d)) if !d.is_empty() => Ok(Source::Dataset(d)),
        _ => Err(SpecError::new(
            path,
            "must be exactly one of {\"file\": \"path\"} or {\"dataset\": \"id\"}",
        )),
    }
}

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

#[derive(Debug, Clone)]
pub struct IlluminationSpec {
    pub camera: Camera,
    pub led: Led,
    pub angles: LinkAngles,
    pub distances_m: Vec<f64>,
    /// The extended pixel model (straddle, fill factor, blur, clip, pedestal), when asked for.
    pub pixel_model: Option<PixelModel>,
}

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

/// `track`: frames in, flows out (see `measure::track`).
#[derive(Debug, Clone)]
pub struct TrackSpec {
    pub frames: Source,
    /// The frame rate; when not given, the file's own (a Photron header's record rate), else
    /// 1000 fps with a warning.
    pub fps: Option<f64>,
    pub roi: Option<crate::measure::render::Roi>,
    /// A scenario to compare the measured flows with (KL).
    pub scenario: Option<Scenario>,
    pub threshold: Option<u16>,
    pub subpixel: crate::measure::poc::Subpixel,
    /// The transmitter's on/off chips, one per frame ("11100010010" for the Barker header).
    pub blink: Option<Vec<bool>>,
}

#[derive(Debug, Clone)]
pub struct AuditSpec {
    pub scenario: Scenario,
    /// True when the spec fixed `scenario.frames` (the measured series must then match it).
    pub frames_given: bool,
    /// True when the spec set `scenario.speed_kmh`; else a measured speed's mean stands in.
    pub speed_given: bool,
    pub measured: AuditMeasured,
    pub options: FlowAuditOptions<'static>,
}

/// What an audit measures: a flow series (CSV `frame,du,dv`), or frames that `track` turns
/// into one first (`{"frames": source, "roi", "threshold", "subpixel", "blink", "fps"}`).
#[derive(Debug, Clone)]
pub enum AuditMeasured {
    Flows(Source),
    Frames(Box<TrackSpec>),
}

#[derive(Debug, Clone)]
pub struct IlluminationAuditSpec {
    pub camera: Camera,
    pub led: Led,
    pub measured: Source,
    /// Bits per pixel value of the measured peaks (8 for the paper's camera).
    pub bit_depth: u32,
}

#[derive(Debug, Clone)]
pub enum JobSpec {
    Track(TrackSpec),
    Simulate(SimulateSpec),
    Sweep(SweepSpec),
    Illumination(IlluminationSpec),
    Calibrate(CalibrateSpec),
    Design(design::DesignSpec),
    Audit(AuditSpec),
    IlluminationAudit(IlluminationAuditSpec),
}

impl JobSpec {
    pub fn kind(&self) -> &'static str {
        match self {
            JobSpec::Track(_) => "track",
            JobSpec::Simulate(_) => "simulate",
            JobSpec::Sweep(_) => "sweep",
            JobSpec::Illumination(_) => "illumination",
            JobSpec::Calibrate(_) => "calibrate",
            JobSpec::Design(_) => "design",
            JobSpec::Audit(_) => "audit",
            JobSpec::IlluminationAudit(_) => "illumination_audit",
        }
    }
}

/// Parses a job spec from JSON text.
pub fn parse_job_str(text: &str) -> Result<JobSpec, SpecError> {
    let value: Value = serde_json::from_str(text).map_err(|e| {
        SpecError::new(
            "",
            format!(
                "invalid JSON at line {} column {}: {e}",
                e.line(),
                e.column()
            ),
        )
    })?;
    parse_job(&value)
}

/// Parses and validates a job spec.
pub fn parse_job(value: &Value) -> Result<JobSpec, SpecError> {
    let obj = value
        .as_object()
        .ok_or_else(|| SpecError::new("", "a job spec must be a JSON object"))?;
    let kind = match obj.get("kind") {
        Some(Value::String(k)) => k.as_str(),
        Some(other) => {
            return Err(SpecError::new(
                "kind",
                format!("must be a string, got {other}"),
            ))
        }
        None => {
            return Err(SpecError::new(
                "kind",
                format!("missing; one of {}", JOB_KINDS.join(", ")),
            ))
        }
    };
    match kind {
        "simulate" => parse_simulate(value).map(JobSpec::Simulate),
        "sweep" => parse_sweep(value).map(JobSpec::Sweep),
        "illumination" => parse_illumination(value).map(JobSpec::Illumination),
        "calibrate" => parse_calibrate(value).map(JobSpec::Calibrate),
        "design" => design::parse_design(value).map(JobSpec::Design),
        "track" => parse_track(value).map(JobSpec::Track),
        "audit" => parse_audit(value).map(JobSpec::Audit),
        "illumination_audit" => parse_illumination_audit(value).map(JobSpec::IlluminationAudit),
        k if JOB_KINDS.contains(&k) => Err(SpecError::new(
            "kind",
            format!("job kind '{k}' is not built in this version of occsim"),
        )),
        k => Err(SpecError::new(
            "kind",
            format!("unknown job kind '{k}'; one of {}", JOB_KINDS.join(", ")),
        )),
    }
}

/// `simulate`: flows of one scenario, their statistics and histograms; KL against measured
/// flows when given.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
struct SimulateDto {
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
    /// How `method: image` renders frames: `bit_depth`, `plateau_fraction`, `blur_sigma_px`,
    /// `fill_factor`, `sky_fraction`, `sun`, `street_lights_px`, `shot_noise_dn_per_e`,
    /// `read_noise_dn`, `blink`.
    #[schema(value_type = Option<Object>)]
    render: Option<Value>,
}

fn parse_render(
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

/// Parses an on/off chip string such as "11100010010".
fn parse_chips(text: &str, path: &str) -> Result<Vec<bool>, SpecError> {
    let rule = "must be a string of 1 to 4096 chips '0' (off) and '1' (on), e.g. \"11100010010\"";
    if text.is_empty() || text.len() > 4096 {
        return Err(SpecError::new(path, rule));
    }
    if let Some((i, c)) = text
        .chars()
        .enumerate()
        .find(|(_, c)| *c != '0' && *c != '1')
    {
        return Err(SpecError::new(
            path,
            format!("{rule}; chip {i} (counted from 0) is {c:?}"),
        ));
    }
    Ok(text.chars().map(|c| c == '1').collect())
}

/// A window of the frames: top-left column and row, width and height, in pixels.
#[derive(Deserialize, utoipa::ToSchema)]
#[schema(as = Roi)]
#[serde(deny_unknown_fields)]
struct RoiDto {
    x_px: u32,
    y_px: u32,
    width_px: u32,
    height_px: u32,
}

/// `track`: frames in (`.npy`, Photron, PNG/PGM folder), flows out.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
struct TrackDto {
    /// Present at the top level; absent where tracking is part of another job (an audit's
    /// `measured`).
    kind: Option<String>,
    #[schema(value_type = Option<SourceDto>)]
    frames: Option<Value>,
    fps: Option<f64>,
    roi: Option<RoiDto>,
    /// A scenario to compare the tracked flows with.
    #[schema(value_type = Option<ScenarioDto>)]
    scenario: Option<Value>,
    /// Detection threshold in DN (default: from the frames).
    threshold: Option<u16>,
    #[schema(schema_with = schema::subpixel)]
    subpixel: Option<crate::measure::poc::Subpixel>,
    /// The transmitter's on/off chips, e.g. "11100010010" (a Barker code).
    blink: Option<String>,
}

fn parse_track(value: &Value) -> Result<TrackSpec, SpecError> {
    parse_track_at(value, "")
}

/// A track spec at `path` (the top level, or an audit's `measured`).
fn parse_track_at(value: &Value, path: &str) -> Result<TrackSpec, SpecError> {
    let dto: TrackDto = from_value(value, path)?;
    if !path.is_empty() {
        for (name, given) in [
            ("kind", dto.kind.is_some()),
            ("scenario", dto.scenario.is_some()),
        ] {
            if given {
                return Err(SpecError::new(
                    join(path, name),
                    "not allowed here: the frames are tracked for the job's own scenario",
                ));
            }
        }
    }
    let frames = dto.frames.as_ref().ok_or_else(|| {
        SpecError::new(
            join(path, "frames"),
            "missing; a frame source {\"file\": ...} or {\"dataset\": ...}",
        )
    })?;
    let fps = dto
        .fps
        .map(|f| Range::open_closed(0.0, 1e7).check(&join(path, "fps"), f))
        .transpose()?;
    let roi = dto.roi.map(|r| crate::measure::render::Roi {
        x_px: r.x_px as usize,
        y_px: r.y_px as usize,
        width_px: r.width_px as usize,
        height_px: r.height_px as usize,
    });
    if let Some(r) = roi {
        if r.width_px < 4 || r.height_px < 4 {
            return Err(SpecError::new(
                join(path, "roi"),
                "width_px and height_px must be at least 4",
            ));
        }
    }
    Ok(TrackSpec {
        frames: parse_source(frames, &join(path, "frames"))?,
        fps,
        roi,
        scenario: dto
            .scenario
            .as_ref()
            .map(|s| parse_scenario(s, "scenario"))
            .transpose()?,
        threshold: dto.threshold,
        subpixel: dto.subpixel.unwrap_or_default(),
        blink: dto
            .blink
            .as_deref()
            .map(|b| parse_chips(b, &join(path, "blink")))
            .transpose()?,
    })
}

fn parse_simulate(value: &Value) -> Result<SimulateSpec, SpecError> {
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
struct SweepDto {
    #[allow(dead_code)]
    kind: String,
    /// A scenario; fields that are axes may be left out.
    #[schema(value_type = Object)]
    base: Value,
    /// Field name (dotted for nested ones, e.g. `camera.focal_length_mm`) -> list of values.
    #[schema(value_type = Object)]
    axes: serde_json::Map<String, Value>,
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

fn parse_sweep(value: &Value) -> Result<SweepSpec, SpecError> {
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

#[derive(Deserialize, utoipa::ToSchema)]
#[schema(as = Led)]
#[serde(deny_unknown_fields)]
pub(crate) struct LedDto {
    pub(crate) diameter_mm: Option<f64>,
    pub(crate) half_angle_deg: Option<f64>,
}

/// `illumination`: the DC gain and the brightest pixel's value against distance (eqs. 25-26).
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
struct IlluminationDto {
    #[allow(dead_code)]
    kind: String,
    camera: Option<scenario::CameraDto>,
    led: Option<LedDto>,
    distances_m: Option<Vec<f64>>,
    irradiance_angle_deg: Option<f64>,
    incidence_angle_deg: Option<f64>,
    pixel_model: Option<PixelModelDto>,
}

/// The extended pixel model's options (see `physics::pixel_aperture`); levels are fractions of
/// the signal plateau.
#[derive(Deserialize, utoipa::ToSchema)]
#[schema(as = PixelModel)]
#[serde(deny_unknown_fields)]
struct PixelModelDto {
    random_position: Option<bool>,
    fill_factor: Option<f64>,
    blur_px_at_1m: Option<f64>,
    saturation_level: Option<f64>,
    ambient_offset: Option<f64>,
}

fn parse_pixel_model(dto: &PixelModelDto) -> Result<PixelModel, SpecError> {
    Ok(PixelModel {
        random_position: dto.random_position.unwrap_or(true),
        fill_factor: Range::open_closed(0.0, 1.0)
            .check("pixel_model.fill_factor", dto.fill_factor.unwrap_or(1.0))?,
        blur_px_at_1m: Range::closed(0.0, 10_000.0).check(
            "pixel_model.blur_px_at_1m",
            dto.blur_px_at_1m.unwrap_or(0.0),
        )?,
        saturation_level: match dto.saturation_level {
            Some(l) => Range::open_closed(0.0, 1e6).check("pixel_model.saturation_level", l)?,
            None => f64::INFINITY,
        },
        ambient_offset: Range::closed(-1.0, 1e6).check(
            "pixel_model.ambient_offset",
            dto.ambient_offset.unwrap_or(0.0),
        )?,
    })
}

pub const DISTANCES_MAX: usize = 100_000;

/// The LED of the illumination jobs; the paper's 5 mm, 26 deg LED by default.
fn parse_led(dto: Option<LedDto>) -> Result<Led, SpecError> {
    let dto = dto.unwrap_or(LedDto {
        diameter_mm: None,
        half_angle_deg: None,
    });
    Ok(Led {
        diameter_mm: scenario::limits::LENGTH_MM
            .check("led.diameter_mm", dto.diameter_mm.unwrap_or(5.0))?,
        half_angle_deg: scenario::limits::HALF_ANGLE_DEG
            .check("led.half_angle_deg", dto.half_angle_deg.unwrap_or(26.0))?,
    })
}

/// `audit`: what the model gets wrong in measured flows, why, and the gain of the fix.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
struct AuditDto {
    #[allow(dead_code)]
    kind: String,
    /// The nominal scenario, as the experimenters believe it.
    #[schema(value_type = ScenarioDto)]
    scenario: Value,
    /// Measured flows (`{"dataset": id}` of a CSV `frame,du,dv`), or frames to track:
    /// `{"frames": source, "roi", "threshold", "subpixel", "blink", "fps"}`.
    #[schema(value_type = Object)]
    measured: Value,
    null_simulations: Option<usize>,
    /// The measured flows come from a gyro (an IMU), not a camera. Absent: the flows were
    /// measured at every frame.
    gyro: Option<GyroDto>,
}

/// A gyro behind measured flows: its angular rates, low-passed at its Nyquist frequency (its
/// anti-alias filter, taken as ideal), sampled and rounded, integrated by the trapezoid rule and
/// interpolated linearly to the frame rate (`scripts/imu_to_flows.py`).
/// Every simulation the audit compares with the flows goes through the same chain, and its
/// spectra stop where the chain passes half the power (0.22 of the sample rate).
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
struct GyroDto {
    /// Hz, e.g. 104.4 (the comma2k19 IMU's); at most the scenario's fps.
    sample_rate_hz: f64,
    /// One LSB of the logged rates, rad/s (0.00121 for the comma2k19 IMU); absent or 0:
    /// continuous.
    resolution_rad_s: Option<f64>,
}

/// Most null simulations one audit may ask for.
pub const NULL_SIMULATIONS_MAX: usize = 1000;
/// Slowest gyro an audit accepts: its band (1 Hz to 0.22 of the rate) must hold a few Welch
/// bins.
pub const GYRO_SAMPLE_RATE_MIN_HZ: f64 = 20.0;
/// Coarsest gyro quantum an audit accepts (about 6 deg/s: beyond it no vehicle motion is
/// resolved).
pub const GYRO_RESOLUTION_MAX_RAD_S: f64 = 0.1;
/// Finest nonzero gyro quantum (about half a millionth of a degree per second, far below any
/// MEMS gyro's LSB; finer is taken for a typo, not rounded by).
pub const GYRO_RESOLUTION_MIN_RAD_S: f64 = 1e-8;

fn parse_audit(value: &Value) -> Result<AuditSpec, SpecError> {
    let dto: AuditDto = from_value(value, "")?;
    let mut options = FlowAuditOptions::default();
    if let Some(m) = dto.null_simulations {
        if !(4..=NULL_SIMULATIONS_MAX).contains(&m) {
            return Err(SpecError::new(
                "null_simulations",
                format!("must be in [4, {NULL_SIMULATIONS_MAX}], got {m}"),
            ));
        }
        options.null_simulations = m;
    }
    let scenario = parse_scenario(&dto.scenario, "scenario")?;
    if let Some(gyro) = &dto.gyro {
        let rate = gyro.sample_rate_hz;
        if !(GYRO_SAMPLE_RATE_MIN_HZ..=scenario.fps).contains(&rate) {
            return Err(SpecError::new(
                "gyro.sample_rate_hz",
                format!(
                    "must be in [{GYRO_SAMPLE_RATE_MIN_HZ}, scenario.fps = {}] Hz, got {}",
                    scenario.fps,
                    error::number(rate)
                ),
            ));
        }
        let lsb = gyro.resolution_rad_s.unwrap_or(0.0);
        if !(lsb == 0.0 || (GYRO_RESOLUTION_MIN_RAD_S..=GYRO_RESOLUTION_MAX_RAD_S).contains(&lsb)) {
            return Err(SpecError::new(
                "gyro.resolution_rad_s",
                format!(
                    "must be 0 (continuous) or in [{GYRO_RESOLUTION_MIN_RAD_S:e}, \
                     {GYRO_RESOLUTION_MAX_RAD_S}] rad/s, got {}",
                    error::number(lsb)
                ),
            ));
        }
        if dto.measured.get("frames").is_some() {
            return Err(SpecError::new(
                "gyro",
                "applies to flows derived from a gyro (an IMU), not to tracked frames",
            ));
        }
        // A rate of one LSB turns the camera by LSB / fps per frame: a flow of that times f.
        options.gyro = Some(Gyro {
            sample_rate_hz: rate,
            resolution_px: lsb * scenario.camera.focal_px() / scenario.fps,
        });
    }
    let measured = if dto.measured.get("frames").is_some() {
        let mut track = parse_track_at(&dto.measured, "measured")?;
        if track.fps.is_none() {
            track.fps = Some(scenario.fps);
        }
        AuditMeasured::Frames(Box::new(track))
    } else {
        AuditMeasured::Flows(parse_source(&dto.measured, "measured")?)
    };
    Ok(AuditSpec {
        scenario,
        frames_given: dto.scenario.get("frames").is_some(),
        speed_given: dto.scenario.get("speed_kmh").is_some(),
        measured,
        options,
    })
}

/// `illumination_audit`: measured brightest-pixel values against the pixel model.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
struct IlluminationAuditDto {
    #[allow(dead_code)]
    kind: String,
    camera: Option<scenario::CameraDto>,
    led: Option<LedDto>,
    /// CSV `distance_m,peak`.
    #[schema(value_type = SourceDto)]
    measured: Value,
    bit_depth: Option<u32>,
}

fn parse_illumination_audit(value: &Value) -> Result<IlluminationAuditSpec, SpecError> {
    let dto: IlluminationAuditDto = from_value(value, "")?;
    let bit_depth = dto.bit_depth.unwrap_or(8);
    if !(1..=32).contains(&bit_depth) {
        return Err(SpecError::new(
            "bit_depth",
            format!("must be in [1, 32], got {bit_depth}"),
        ));
    }
    Ok(IlluminationAuditSpec {
        camera: dto.camera.unwrap_or_default().resolve("camera")?,
        led: parse_led(dto.led)?,
        measured: parse_source(&dto.measured, "measured")?,
        bit_depth,
    })
}

fn parse_illumination(value: &Value) -> Result<IlluminationSpec, SpecError> {
    let dto: IlluminationDto = from_value(value, "")?;
    let camera = dto.camera.unwrap_or_default().resolve("camera")?;
    let led = parse_led(dto.led)?;
    let distances_m = dto
        .distances_m
        .unwrap_or_else(|| (2..=60).map(|i| i as f64 * 0.5).collect());
    if distances_m.is_empty() || distances_m.len() > DISTANCES_MAX {
        return Err(SpecError::new(
            "distances_m",
            format!(
                "must list 1 to {DISTANCES_MAX} distances, got {}",
                distances_m.len()
            ),
        ));
    }
    let range = Range::open_closed(0.0, 100_000.0);
    for (i, &d) in distances_m.iter().enumerate() {
        range.check(&format!("distances_m[{i}]"), d)?;
        if d <= camera.focal_length_mm * 1e-3 {
            return Err(SpecError::new(
                format!("distances_m[{i}]"),
                format!(
                    "must exceed the focal length ({} mm) for a real image, got {d} m",
                    camera.focal_length_mm
                ),
            ));
        }
    }
    let angle = Range::closed(0.0, 89.9);
    let angles = LinkAngles {
        irradiance_deg: angle.check(
            "irradiance_angle_deg",
            dto.irradiance_angle_deg.unwrap_or(0.0),
        )?,
        incidence_deg: angle.check(
            "incidence_angle_deg",
            dto.incidence_angle_deg.unwrap_or(0.0),
        )?,
    };
    Ok(IlluminationSpec {
        camera,
        led,
        angles,
        distances_m,
        pixel_model: dto
            .pixel_model
            .as_ref()
            .map(parse_pixel_model)
            .transpose()?,
    })
}

/// `calibrate`: vibration amplitudes scaled to target variances or to measured flows.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
struct CalibrateDto {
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

fn parse_calibrate(value: &Value) -> Result<CalibrateSpec, SpecError> {
    let dto: CalibrateDto = from_value(value, "")?;
    let scenario = parse_scenario(&dto.scenario, "scenario")?;
    let frames_given = dto.scenario.get("frames").is_some();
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
                let parsed = parse_axis_name(n).filter(|(_, d)| d.image_axis().is_some());
                parsed.ok_or_else(|| {
                    SpecError::new(
                        format!("fit_axes[{i}]"),
                        format!("'{n}' is not one of camera|transmitter . x|y|pitch|yaw"),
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

#[cfg(test)]
mod tests {
    use super::*;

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
