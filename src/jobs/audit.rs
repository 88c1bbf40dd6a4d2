//! `audit`: the nominal scenario against measured flows (see [`crate::audit`]). The flows
//! come from a flow CSV (file or dataset) or from frames, tracked first exactly as the `track`
//! job does.

use serde::Serialize;

use super::{load_flow_series, JobContext, JobError};
use crate::audit::{audit_flows, AuditError, AuditReport};
use crate::measure::render::Roi;
use crate::physics::motion::Flows;
use crate::spec::{AuditMeasured, AuditSpec, SpecError};

#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct AuditResult {
    pub kind: &'static str,
    #[serde(flatten)]
    pub report: AuditReport,
    /// What the audit doubts about its input without refusing it (a measured speed column
    /// that reads like m/s or mph); empty when nothing is doubtful.
    pub warnings: Vec<String>,
    /// When the measured data were frames: how they were tracked.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tracked: Option<Tracked>,
}

/// The tracking that turned an audit's frames into its flow series.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct Tracked {
    pub frames: usize,
    pub width_px: usize,
    pub height_px: usize,
    pub bit_depth: u32,
    /// The window of the first pair (given, or found by detection).
    pub roi: Roi,
    pub warnings: Vec<String>,
    /// Flow pairs in runs the transmitter was off inside (blinking), each run measured as one
    /// displacement spread evenly over its pairs, and every simulation reported alike; 0
    /// without a blink sequence.
    pub bridged_pairs: usize,
    /// The first frame audited (0, or a blinking record's first lit frame) ...
    pub first_audited_frame: usize,
    /// ... and the scenario's distance there, m (`scenario.distance_m` less the distance
    /// driven to it on a closing link).
    pub distance_m: f64,
}

/// Audit errors are the data's fault: they name a field (or a row) and map to exit 2 / 4xx.
pub fn invalid(e: AuditError) -> JobError {
    if e.message == "cancelled" && e.field.is_empty() {
        return JobError::Cancelled;
    }
    JobError::Invalid(SpecError::new(e.field, e.message))
}

/// Runs an audit on flows already at hand, with the speed measured over each pair if known.
/// The audit of `measured` (with its speed over each pair, if measured; `bridged`: runs of
/// pairs measured as one displacement, see [`crate::audit::model::Measurement::bridged`]).
pub fn run_on(
    spec: &AuditSpec,
    measured: &Flows,
    speed_kmh: Option<&[f64]>,
    bridged: &[std::ops::Range<usize>],
    ctx: &JobContext,
) -> Result<AuditResult, JobError> {
    let mut scenario = spec.scenario.clone();
    let warnings = match speed_kmh {
        Some(v) if spec.speed_given => speed_unit_warnings(spec.scenario.speed_kmh, v),
        _ => Vec::new(),
    };
    if let Some(v) = speed_kmh {
        // The nominal speed is the road's reference: the measured mean unless the spec set it.
        if !spec.speed_given && !v.is_empty() {
            scenario.speed_kmh = v.iter().sum::<f64>() / v.len() as f64;
        }
        scenario.speed_profile_mps = Some(v.iter().map(|kmh| kmh / 3.6).collect());
    }
    fit_record(
        spec.frames_given,
        &mut scenario,
        measured.du.len(),
        speed_kmh,
    )?;
    let options = crate::audit::FlowAuditOptions {
        bridged,
        ..spec.options
    };
    let report = audit_flows(&scenario, measured, options, ctx.progress).map_err(invalid)?;
    Ok(AuditResult {
        kind: "audit",
        report,
        warnings,
        tracked: None,
    })
}

/// Units a speed column is sometimes written in by mistake, as (name, km/h per unit).
const SPEED_UNITS: [(&str, f64); 2] = [("m/s", 3.6), ("mph", 1.609_344)];

/// A warning when the measured `speed_kmh` column's mean is the scenario's speed in another
/// unit (within 10 %): the column is read as km/h, as its name says, and a column in m/s would
/// drive every simulation 3.6 times too slowly. Only with a stated `scenario.speed_kmh`, the
/// one reference the record has.
fn speed_unit_warnings(scenario_kmh: f64, column_kmh: &[f64]) -> Vec<String> {
    if column_kmh.is_empty() {
        return Vec::new();
    }
    let mean = column_kmh.iter().sum::<f64>() / column_kmh.len() as f64;
    SPEED_UNITS
        .iter()
        .filter(|(_, kmh_per_unit)| (mean * kmh_per_unit / scenario_kmh - 1.0).abs() < 0.1)
        .map(|(unit, kmh_per_unit)| {
            format!(
                "measured speed_kmh: its mean, {mean:.1}, reads as scenario.speed_kmh \
                 ({scenario_kmh} km/h) in {unit} ({mean:.1} {unit} = {:.1} km/h); the column is \
                 read as km/h, so if it is in {unit} every simulation was driven \
                 {kmh_per_unit:.2} times too slowly: convert the column to km/h",
                mean * kmh_per_unit,
            )
        })
        .collect()
}

/// Gives `scenario` the record's length (`pairs` flow pairs, unless the spec fixed its frames)
/// and checks the record's geometry over it: the camera clear of the light, the transmitter
/// on the image.
fn fit_record(
    frames_given: bool,
    scenario: &mut crate::physics::scenario::Scenario,
    pairs: usize,
    speed_kmh: Option<&[f64]>,
) -> Result<(), JobError> {
    if !frames_given {
        let max_pairs = crate::spec::scenario::limits::FRAMES_MAX as usize - 1;
        if pairs > max_pairs {
            return Err(JobError::Invalid(SpecError::new(
                "measured",
                format!(
                    "has {pairs} flow pairs; an audit takes at most {max_pairs} (the \
                     scenario's frame limit): audit a part of the record"
                ),
            )));
        }
        scenario.frames = pairs as u32 + 1;
    }
    stays_clear_of_the_light(scenario, speed_kmh)?;
    if let Some(leaves) = crate::physics::motion::frame_leaving_image(scenario) {
        return Err(JobError::Invalid(SpecError::new(
            "scenario.led_offset_m",
            format!(
                "{leaves} without vibration, driving the record's {} frames; move the \
                 transmitter nearer the axis, or audit a shorter part of the record",
                scenario.frames
            ),
        )));
    }
    Ok(())
}

/// What [`run_on`] refuses for the record's geometry, checked before the data are read: the
/// service knows a stored flow series' length. A series with a `speed_kmh` column is driven at
/// its measured speed, known only once read, so only its length is checked here.
pub fn check_record(spec: &AuditSpec, pairs: usize, has_speed: bool) -> Result<(), SpecError> {
    let frames = spec.scenario.frames as usize;
    if spec.frames_given && pairs + 1 != frames {
        return Err(SpecError::new(
            "scenario.frames",
            format!(
                "is {frames} but the measured series has {pairs} flow pairs ({} frames)",
                pairs + 1
            ),
        ));
    }
    let max_pairs = crate::spec::scenario::limits::FRAMES_MAX as usize - 1;
    if has_speed && (spec.frames_given || pairs <= max_pairs) {
        return Ok(()); // driven at the measured speed: the geometry waits for the data
    }
    let mut scenario = spec.scenario.clone();
    match fit_record(spec.frames_given, &mut scenario, pairs, None) {
        Ok(()) => Ok(()),
        Err(JobError::Invalid(e)) => Err(e),
        Err(e) => Err(SpecError::new("measured", e.to_string())),
    }
}

/// The record, driven at the measured speed (or the scenario's), must stay more than
/// [`MIN_DEPTH_M`] from the light: else an error naming `measured` and the distance needed.
fn stays_clear_of_the_light(
    scenario: &crate::physics::scenario::Scenario,
    speed_kmh: Option<&[f64]>,
) -> Result<(), JobError> {
    use crate::physics::motion::{distance_clear_of_m, frame_reaching_transmitter, MIN_DEPTH_M};
    let Some(frame) = frame_reaching_transmitter(scenario) else {
        return Ok(());
    };
    let (travel_m, at) = match speed_kmh {
        Some(v) => (
            v.iter().sum::<f64>() / 3.6 / scenario.fps,
            "at the measured speed (the speed_kmh column)".to_string(),
        ),
        None => (
            scenario.speed_mps() * scenario.duration_s(),
            format!("at scenario.speed_kmh {}", scenario.speed_kmh),
        ),
    };
    Err(JobError::Invalid(SpecError::new(
        "measured",
        format!(
            "{at} the camera comes within {MIN_DEPTH_M} m of the light at frame {frame}: the \
             record's {} frames drive {travel_m:.1} m; make scenario.distance_m greater than \
             {:.1}",
            scenario.frames,
            distance_clear_of_m(travel_m)
        ),
    )))
}

pub fn run(spec: &AuditSpec, ctx: &JobContext) -> Result<AuditResult, JobError> {
    match &spec.measured {
        AuditMeasured::Flows(source) => {
            let measured = load_flow_series(ctx, source, "measured", spec.scenario.fps)?;
            run_on(
                spec,
                &measured.flows,
                measured.speed_kmh.as_deref(),
                &[],
                ctx,
            )
        }
        AuditMeasured::Frames(track_spec) => {
            let t = super::track::run_at(track_spec, ctx, "measured")?;
            // A blinking transmitter's off frames: each run of pairs they leave without an
            // estimate was measured as one displacement, spread evenly over its pairs here and
            // in every simulation alike.
            let mut measured = Flows {
                du: t.flows.du,
                dv: t.flows.dv,
            };
            let mut spans: Vec<std::ops::Range<usize>> = t
                .bridged
                .iter()
                .map(|b| b.first_pair..b.first_pair + b.pairs)
                .collect();
            for (b, span) in t.bridged.iter().zip(&spans) {
                for k in span.clone() {
                    measured.du[k] = b.du_px / b.pairs as f64;
                    measured.dv[k] = b.dv_px / b.pairs as f64;
                }
            }
            // Unlit frames at the record's ends have no lit frame on one side to bridge to: the
            // record is audited from its first lit frame to its last (unless the spec fixed its
            // length). Pair k joins frames k and k + 1.
            let mut warnings = t.warnings;
            let n = measured.du.len();
            let (start, end) = match (t.first_lit_frame, t.last_lit_frame, spec.frames_given) {
                (Some(first), Some(last), false) if first < last.min(n) => (first, last.min(n)),
                _ => (0, n),
            };
            // A gap left would shift every later flow in time against the model: say where,
            // in the file's frame numbers.
            if let Some(k) =
                (start..end).find(|&k| !measured.du[k].is_finite() || !measured.dv[k].is_finite())
            {
                let gaps = (start..end)
                    .filter(|&k| !measured.du[k].is_finite())
                    .count();
                return Err(SpecError::new(
                    "measured.frames",
                    format!(
                        "tracking gave no estimate for {gaps} frame pairs (the first: pair {k}, \
                         frames {k} and {}); an audit needs an unbroken series (check the \
                         roi, the threshold, or a blink sequence: with one, runs of unlit \
                         frames between lit ones are bridged, and unlit frames at the \
                         record's ends are left out when scenario.frames is not given)",
                        k + 1
                    ),
                )
                .into());
            }
            if end < n {
                warnings.push(format!(
                    "the last {} frame pairs follow the last lit frame ({end}) and cannot be \
                     bridged: audited the record up to it",
                    n - end
                ));
            }
            measured.du.truncate(end);
            measured.dv.truncate(end);
            // The whole record to the last lit frame must stay clear of the light (checked
            // before the start moves, so the distance the error asks for is the spec's).
            if !spec.frames_given {
                let mut to_end = spec.scenario.clone();
                to_end.frames = end as u32 + 1;
                stays_clear_of_the_light(&to_end, None)?;
            }
            // A record that starts unlit (inside the code, or before the light is seen) starts
            // at its first lit frame, with the scenario where the camera is then.
            let mut spec = std::borrow::Cow::Borrowed(spec);
            if start > 0 {
                let s = &spec.scenario;
                let closes = s.link.closes_distance();
                let moved_m = if closes {
                    s.speed_mps() * start as f64 / s.fps
                } else {
                    0.0
                };
                let where_m = if closes {
                    format!("{moved_m:.2} m nearer the light than scenario.distance_m")
                } else {
                    "at the spacing of scenario.distance_m (the link keeps it)".to_string()
                };
                warnings.push(format!(
                    "the first {start} frames are unlit: audited from frame {start}, {where_m}"
                ));
                measured.du.drain(..start);
                measured.dv.drain(..start);
                for r in spans.iter_mut() {
                    *r = r.start - start..r.end - start;
                }
                spec.to_mut().scenario.distance_m -= moved_m;
            }
            let mut result = run_on(&spec, &measured, None, &spans, ctx)?;
            result.tracked = Some(Tracked {
                frames: t.frames,
                width_px: t.width_px,
                height_px: t.height_px,
                bit_depth: t.bit_depth,
                roi: t.roi,
                warnings,
                bridged_pairs: spans.iter().map(|r| r.len()).sum(),
                first_audited_frame: start,
                distance_m: spec.scenario.distance_m,
            });
            Ok(result)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A speed column whose mean is the stated speed in m/s or mph is doubted, named by its
    /// field; one in km/h, or far from either, is not.
    #[test]
    fn a_speed_column_in_another_unit_is_warned_of() {
        let column = |mean: f64| vec![mean * 0.95, mean * 1.05];
        let w = speed_unit_warnings(30.0, &column(30.0 / 3.6));
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].starts_with("measured speed_kmh: its mean, 8.3,"),
            "{}",
            w[0]
        );
        assert!(
            w[0].contains("in m/s") && w[0].contains("3.60 times too slowly"),
            "{}",
            w[0]
        );
        let w = speed_unit_warnings(100.0, &column(62.1));
        assert!(w.len() == 1 && w[0].contains("in mph"), "{w:?}");
        assert!(speed_unit_warnings(30.0, &column(31.0)).is_empty());
        assert!(speed_unit_warnings(30.0, &column(15.0)).is_empty());
        assert!(speed_unit_warnings(30.0, &[]).is_empty());
    }
}
