//! `track`: frames in (`.npy`, Photron, PNG/PGM folder), flows out.

use serde::Deserialize;
use serde_json::Value;

use super::error::{from_value, join, Range, SpecError};
use super::scenario::ScenarioDto;
use super::schema;
use super::{parse_scenario, parse_source, Source, SourceDto};
use crate::physics::scenario::Scenario;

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

/// Parses an on/off chip string such as "11100010010".
pub(super) fn parse_chips(text: &str, path: &str) -> Result<Vec<bool>, SpecError> {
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
pub(super) struct RoiDto {
    x_px: u32,
    y_px: u32,
    width_px: u32,
    height_px: u32,
}

/// `track`: frames in (`.npy`, Photron, PNG/PGM folder), flows out.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct TrackDto {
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

pub(super) fn parse_track(value: &Value) -> Result<TrackSpec, SpecError> {
    parse_track_at(value, "")
}

/// A track spec at `path` (the top level, or an audit's `measured`).
pub(super) fn parse_track_at(value: &Value, path: &str) -> Result<TrackSpec, SpecError> {
    let dto: TrackDto = from_value(value, path).map_err(|mut e| {
        // Inside an audit the job's own `kind` and `scenario` are not offered (see below).
        if !path.is_empty() {
            e.message = e
                .message
                .replace("`kind`, ", "")
                .replace("`scenario`, ", "");
        }
        e
    })?;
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
