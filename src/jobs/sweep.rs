//! `sweep`: one scenario field (or several) varied over a grid; points run in parallel on the
//! rayon pool the caller installed. Each point keeps the base seed (common random numbers, so
//! neighbouring points differ by the swept field, not by noise) unless `seed` is an axis.
//! Points are collected in grid order, so results do not depend on the thread count.
//!
//! A [`PointLog`] makes a sweep resumable: every finished point is handed to it as it
//! completes, and a later run of the same job starts from the points it already holds. A
//! point depends only on its own scenario, so a resumed sweep equals an uninterrupted one.

use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::simulate::scenario_flows;
use super::{JobContext, JobError};
use crate::spec::{SpecError, SweepPoint, SweepSpec};
use crate::stats::{flow_stats, FlowStats};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct PointResult {
    pub index: usize,
    /// The axis values of this point, by axis name.
    #[serde(flatten)]
    pub values: serde_json::Map<String, Value>,
    pub pairs: usize,
    pub stats: FlowStats,
    /// Null when no pair is finite.
    #[schema(nullable)]
    #[serde(deserialize_with = "crate::stats::moments::nan_if_null")]
    pub p_exceed_1px: f64,
}

#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct SweepResult {
    pub kind: &'static str,
    pub axes: serde_json::Map<String, Value>,
    pub points: Vec<PointResult>,
}

/// A sweep result (as JSON) split into its JSON without `points` and the number of points:
/// the service stores the points one by one as they finish, and the rest once.
pub fn without_points(mut result: Value) -> (String, usize) {
    let points = result
        .as_object_mut()
        .and_then(|o| o.shift_remove("points"))
        .and_then(|p| p.as_array().map(Vec::len))
        .unwrap_or(0);
    (result.to_string(), points)
}

/// A sweep result's JSON from [`without_points`]'s `head` and the points' JSON in index
/// order: the same bytes as serialising the whole result (`points` is its last field).
pub fn with_points<'a>(head: &str, points: impl Iterator<Item = &'a str>) -> String {
    let open = head.strip_suffix('}').unwrap_or(head);
    let mut out = String::with_capacity(head.len() + 64);
    out.push_str(open);
    if open != "{" {
        out.push(',');
    }
    out.push_str("\"points\":[");
    for (i, p) in points.enumerate() {
        if i > 0 {
            out.push(',');
        }
        out.push_str(p);
    }
    out.push_str("]}");
    out
}

pub fn run_point(
    index: usize,
    point: &SweepPoint,
    axes: &[(String, Vec<serde_json::Value>)],
) -> Result<PointResult, JobError> {
    let flows = scenario_flows(&point.scenario, "base").map_err(|e| match e {
        // Name what the user wrote, as the checks at submit do: the axis value that set the
        // field (`axes.k[i]`), else the base field; and the point by its axis values.
        JobError::Invalid(s) => {
            let rest = s.field.strip_prefix("base.").unwrap_or(&s.field);
            let axis = point.values.keys().find(|k| {
                rest == k.as_str()
                    || rest.starts_with(&format!("{k}."))
                    || rest.starts_with(&format!("{k}["))
            });
            let field = axis.map_or_else(
                || s.field.clone(),
                |k| {
                    let value = axes
                        .iter()
                        .find(|(name, _)| name == k)
                        .and_then(|(_, list)| {
                            list.iter().position(|v| Some(v) == point.values.get(k))
                        });
                    value.map_or_else(|| format!("axes.{k}"), |i| format!("axes.{k}[{i}]"))
                },
            );
            JobError::Invalid(SpecError::new(
                field,
                format!(
                    "at point {index} ({}): {}",
                    serde_json::Value::Object(point.values.clone()),
                    s.message
                ),
            ))
        }
        other => other,
    })?;
    let (stats, p_exceed_1px) = flow_stats(&flows.du, &flows.dv);
    Ok(PointResult {
        index,
        values: point.values.clone(),
        pairs: flows.du.len(),
        stats,
        p_exceed_1px,
    })
}

/// Keeps a sweep's finished points across runs of one job (the service stores them in its
/// database; `occsim run` keeps none).
pub trait PointLog: Sync {
    /// Points an earlier run of this job finished.
    fn finished(&self) -> Vec<PointResult>;
    /// Called from the worker threads as each new point finishes.
    fn record(&self, point: &PointResult);
}

/// Runs the points whose indices are given (all of them for a whole sweep, a slice for a shard).
pub fn run_indices(
    spec: &SweepSpec,
    indices: &[usize],
    ctx: &JobContext,
) -> Result<Vec<PointResult>, JobError> {
    run_logged(spec, indices, ctx, &mut Vec::new(), None)
}

/// Runs `indices`, skipping those already in `done` (which count towards progress), and
/// returns every point of `indices` in their order. New points go to `log` as they finish.
fn run_logged(
    spec: &SweepSpec,
    indices: &[usize],
    ctx: &JobContext,
    done: &mut Vec<PointResult>,
    log: Option<&dyn PointLog>,
) -> Result<Vec<PointResult>, JobError> {
    let mut have: std::collections::HashMap<usize, PointResult> =
        done.drain(..).map(|p| (p.index, p)).collect();
    let todo: Vec<usize> = indices
        .iter()
        .copied()
        .filter(|i| !have.contains_key(i))
        .collect();
    let finished = AtomicUsize::new(indices.len() - todo.len());
    let total = indices.len().max(1) as f64;
    ctx.progress
        .set(finished.load(Ordering::Relaxed) as f64 / total);
    // Every point runs (a failure does not stop the others, which the log keeps for a resubmit),
    // so the error reported is the lowest-indexed point's, whatever the thread count.
    let new: Vec<Result<PointResult, JobError>> = todo
        .par_iter()
        .map(|&i| {
            if ctx.progress.is_cancelled() {
                return Err(JobError::Cancelled);
            }
            let r = run_point(i, &spec.points[i], &spec.axes)?;
            if let Some(log) = log {
                log.record(&r);
            }
            let n = finished.fetch_add(1, Ordering::Relaxed) + 1;
            ctx.progress.set(n as f64 / total);
            Ok(r)
        })
        .collect();
    let new: Vec<PointResult> = new.into_iter().collect::<Result<_, _>>()?;
    have.extend(new.into_iter().map(|p| (p.index, p)));
    Ok(indices
        .iter()
        .map(|i| have.remove(i).expect("every index was run or logged"))
        .collect())
}

pub fn axes_json(spec: &SweepSpec) -> serde_json::Map<String, Value> {
    spec.axes
        .iter()
        .map(|(k, v)| (k.clone(), Value::Array(v.clone())))
        .collect()
}

pub fn run(spec: &SweepSpec, ctx: &JobContext) -> Result<SweepResult, JobError> {
    run_resumable(spec, ctx, None)
}

/// A whole sweep that starts from the points `log` already holds and records each new one.
/// Logged points that do not belong to this spec (an index past its end, or other axis
/// values) are ignored and recomputed.
pub fn run_resumable(
    spec: &SweepSpec,
    ctx: &JobContext,
    log: Option<&dyn PointLog>,
) -> Result<SweepResult, JobError> {
    let mut done: Vec<PointResult> = log
        .map(|l| l.finished())
        .unwrap_or_default()
        .into_iter()
        .filter(|p| {
            spec.points
                .get(p.index)
                .is_some_and(|sp| sp.values == p.values)
        })
        .collect();
    let all: Vec<usize> = (0..spec.points.len()).collect();
    Ok(SweepResult {
        kind: "sweep",
        axes: axes_json(spec),
        points: run_logged(spec, &all, ctx, &mut done, log)?,
    })
}

#[cfg(test)]
mod tests {
    use std::sync::Mutex;

    use super::*;
    use crate::jobs::LocalFiles;
    use crate::progress::Progress;
    use crate::spec::{parse_job, JobSpec};

    /// A log holding some points up front and collecting the new ones.
    struct MemoryLog {
        before: Vec<PointResult>,
        recorded: Mutex<Vec<usize>>,
    }

    impl PointLog for MemoryLog {
        fn finished(&self) -> Vec<PointResult> {
            self.before.clone()
        }
        fn record(&self, point: &PointResult) {
            self.recorded.lock().unwrap().push(point.index);
        }
    }

    fn spec() -> SweepSpec {
        let v = serde_json::json!({"kind": "sweep", "base": {"link": "v2i", "frames": 300},
            "axes": {"speed_kmh": [20, 40, 60, 80, 100], "link": ["i2v", "v2v"]}});
        match parse_job(&v).unwrap() {
            JobSpec::Sweep(s) => s,
            _ => unreachable!(),
        }
    }

    #[test]
    fn a_resumed_sweep_equals_an_uninterrupted_one_and_recomputes_nothing_logged() {
        let spec = spec();
        let progress = Progress::new();
        let ctx = JobContext {
            sources: &LocalFiles,
            progress: &progress,
        };
        let whole = run(&spec, &ctx).unwrap();
        // Points 1, 4 and 7 finished in an earlier run; one stale entry from another spec.
        let mut before: Vec<PointResult> = [1, 4, 7].map(|i| whole.points[i].clone()).to_vec();
        let mut stale = whole.points[2].clone();
        stale
            .values
            .insert("speed_kmh".into(), serde_json::json!(999));
        before.push(stale);
        let log = MemoryLog {
            before,
            recorded: Mutex::new(Vec::new()),
        };
        let resumed = run_resumable(&spec, &ctx, Some(&log)).unwrap();
        assert_eq!(resumed.points, whole.points);
        let mut recorded = log.recorded.into_inner().unwrap();
        recorded.sort_unstable();
        assert_eq!(recorded, vec![0, 2, 3, 5, 6, 8, 9]);
        assert_eq!(progress.fraction(), 1.0);
    }

    #[test]
    fn points_survive_a_json_round_trip_exactly() {
        let spec = spec();
        let progress = Progress::new();
        let ctx = JobContext {
            sources: &LocalFiles,
            progress: &progress,
        };
        for p in run(&spec, &ctx).unwrap().points {
            let text = serde_json::to_string(&p).unwrap();
            let back: PointResult = serde_json::from_str(&text).unwrap();
            assert_eq!(serde_json::to_string(&back).unwrap(), text);
            assert_eq!(back, p);
        }
    }

    #[test]
    fn a_result_joined_from_its_stored_points_is_the_whole_result_byte_for_byte() {
        let progress = Progress::new();
        let ctx = JobContext {
            sources: &LocalFiles,
            progress: &progress,
        };
        let result = run(&spec(), &ctx).unwrap();
        let points: Vec<String> = result
            .points
            .iter()
            .map(|p| serde_json::to_string(p).unwrap())
            .collect();
        let value = serde_json::to_value(&result).unwrap();
        let whole = value.to_string();
        let (head, n) = without_points(value);
        assert_eq!(n, 10);
        assert!(!head.contains("\"points\""));
        assert_eq!(with_points(&head, points.iter().map(String::as_str)), whole);
    }
}
