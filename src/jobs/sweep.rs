//! `sweep`: one scenario field (or several) varied over a grid; points run in parallel on the
//! rayon pool the caller installed. Each point keeps the base seed (common random numbers, so
//! neighbouring points differ by the swept field, not by noise) unless `seed` is an axis.
//! Points are collected in grid order, so results do not depend on the thread count.

use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;
use serde::Serialize;
use serde_json::Value;

use super::simulate::scenario_flows;
use super::{JobContext, JobError};
use crate::spec::{SpecError, SweepPoint, SweepSpec};
use crate::stats::{flow_stats, FlowStats};

#[derive(Debug, Clone, Serialize)]
pub struct PointResult {
    pub index: usize,
    /// The axis values of this point, by axis name.
    #[serde(flatten)]
    pub values: serde_json::Map<String, Value>,
    pub pairs: usize,
    pub stats: FlowStats,
    pub p_exceed_1px: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct SweepResult {
    pub kind: &'static str,
    pub axes: serde_json::Map<String, Value>,
    pub points: Vec<PointResult>,
}

pub fn run_point(index: usize, point: &SweepPoint) -> Result<PointResult, JobError> {
    let flows = scenario_flows(&point.scenario, "base").map_err(|e| match e {
        JobError::Invalid(s) => JobError::Invalid(SpecError::new(
            format!("points[{index}].{}", s.field),
            s.message,
        )),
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

/// Runs the points whose indices are given (all of them for a whole sweep, a slice for a shard).
pub fn run_indices(
    spec: &SweepSpec,
    indices: &[usize],
    ctx: &JobContext,
) -> Result<Vec<PointResult>, JobError> {
    let done = AtomicUsize::new(0);
    let total = indices.len().max(1) as f64;
    indices
        .par_iter()
        .map(|&i| {
            if ctx.progress.is_cancelled() {
                return Err(JobError::Cancelled);
            }
            let r = run_point(i, &spec.points[i])?;
            let n = done.fetch_add(1, Ordering::Relaxed) + 1;
            ctx.progress.set(n as f64 / total);
            Ok(r)
        })
        .collect()
}

pub fn axes_json(spec: &SweepSpec) -> serde_json::Map<String, Value> {
    spec.axes
        .iter()
        .map(|(k, v)| (k.clone(), Value::Array(v.clone())))
        .collect()
}

pub fn run(spec: &SweepSpec, ctx: &JobContext) -> Result<SweepResult, JobError> {
    let all: Vec<usize> = (0..spec.points.len()).collect();
    Ok(SweepResult {
        kind: "sweep",
        axes: axes_json(spec),
        points: run_indices(spec, &all, ctx)?,
    })
}
