//! Sweeps past one machine: shard I of N computes a deterministic contiguous slice of the
//! points, and [`merge`] joins the shards' results into the result an unsharded run prints.
//!
//! Shard I (0-based) of N holds the points [floor(I P / N), floor((I + 1) P / N)) of a P-point
//! sweep, so every point is in exactly one shard and shard sizes differ by at most one. Each
//! shard result records `shard` {`index`, `count`, `total_points`, `fingerprint`}; the
//! fingerprint hashes the resolved points so shards of different specs are never merged.

use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::sweep::{axes_json, run_indices, SweepResult};
use super::{JobContext, JobError};
use crate::spec::SweepSpec;

/// Kubernetes Indexed Jobs give each pod its index in this variable.
pub const INDEX_ENV: &str = "JOB_COMPLETION_INDEX";

/// Most shards one sweep may be cut into.
pub const SHARDS_MAX: usize = 100_000;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

/// Parses `I/N`. When `env_index` (the value of [`INDEX_ENV`]) is given it is the index, as a
/// Kubernetes Indexed Job provides; the I written in the flag is then only a placeholder.
pub fn parse_shard(arg: &str, env_index: Option<&str>) -> Result<Shard, String> {
    let usage = "expected --shard I/N with 0 <= I < N, e.g. --shard 0/4";
    let (i, n) = arg
        .split_once('/')
        .ok_or_else(|| format!("--shard '{arg}': {usage}"))?;
    let count: usize = n
        .trim()
        .parse()
        .map_err(|_| format!("--shard '{arg}': N = '{n}' is not a whole number; {usage}"))?;
    if count == 0 || count > SHARDS_MAX {
        return Err(format!(
            "--shard '{arg}': N must be in [1, {SHARDS_MAX}], got {count}"
        ));
    }
    let index: usize = match env_index {
        Some(e) => e.trim().parse().map_err(|_| {
            format!("{INDEX_ENV} = '{e}' is not a whole number (it sets the shard index)")
        })?,
        None => i
            .trim()
            .parse()
            .map_err(|_| format!("--shard '{arg}': I = '{i}' is not a whole number; {usage}"))?,
    };
    if index >= count {
        let from = if env_index.is_some() {
            INDEX_ENV
        } else {
            "--shard"
        };
        return Err(format!(
            "shard index {index} (from {from}) must be below the shard count {count}"
        ));
    }
    Ok(Shard { index, count })
}

impl Shard {
    /// The point indices of this shard of a `total`-point sweep.
    pub fn range(&self, total: usize) -> std::ops::Range<usize> {
        let at = |i: usize| (i as u128 * total as u128 / self.count as u128) as usize;
        at(self.index)..at(self.index + 1)
    }
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardInfo {
    pub index: usize,
    pub count: usize,
    pub total_points: usize,
    /// FNV-1a 64 of the resolved points, hex: equal for shards of the same sweep.
    pub fingerprint: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct ShardResult {
    #[serde(flatten)]
    pub sweep: SweepResult,
    pub shard: ShardInfo,
}

/// A stable hash of what the sweep computes (every point's axis values and resolved scenario).
pub fn fingerprint(spec: &SweepSpec) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for p in &spec.points {
        let text = serde_json::to_string(&(&p.values, &p.scenario)).unwrap_or_default();
        for b in text.bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    format!("{h:016x}")
}

pub fn run_shard(
    spec: &SweepSpec,
    shard: Shard,
    ctx: &JobContext,
) -> Result<ShardResult, JobError> {
    let total = spec.points.len();
    let indices: Vec<usize> = shard.range(total).collect();
    let points = run_indices(spec, &indices, ctx)?;
    ctx.progress.set(1.0);
    Ok(ShardResult {
        sweep: SweepResult {
            kind: "sweep",
            axes: axes_json(spec),
            points,
        },
        shard: ShardInfo {
            index: shard.index,
            count: shard.count,
            total_points: total,
            fingerprint: fingerprint(spec),
        },
    })
}

/// Joins shard results (any order) into the unsharded result: `{kind, axes, points}` with the
/// points in index order. Fails, saying which, on results that are not shards of one sweep,
/// duplicated or missing shards, or points that do not add up.
pub fn merge(results: &[Value]) -> Result<Value, String> {
    if results.is_empty() {
        return Err("no shard results given".to_string());
    }
    let mut infos = Vec::with_capacity(results.len());
    for (k, r) in results.iter().enumerate() {
        if r.get("kind").and_then(Value::as_str) != Some("sweep") {
            return Err(format!("result {k}: not a sweep result"));
        }
        let info: ShardInfo = r
            .get("shard")
            .cloned()
            .ok_or_else(|| format!("result {k}: has no `shard` field (not from --shard)"))
            .and_then(|s| {
                serde_json::from_value(s).map_err(|e| format!("result {k}: bad `shard` field: {e}"))
            })?;
        infos.push(info);
    }
    let first = &infos[0];
    for (k, (info, r)) in infos.iter().zip(results).enumerate() {
        if (info.count, info.total_points, &info.fingerprint)
            != (first.count, first.total_points, &first.fingerprint)
            || r.get("axes") != results[0].get("axes")
        {
            return Err(format!(
                "result {k} is shard {}/{} of a {}-point sweep with fingerprint {}, \
                 but result 0 is shard {}/{} of a {}-point sweep with fingerprint {}: not \
                 shards of one sweep",
                info.index,
                info.count,
                info.total_points,
                info.fingerprint,
                first.index,
                first.count,
                first.total_points,
                first.fingerprint
            ));
        }
    }
    let mut seen = vec![false; first.count];
    for info in &infos {
        if info.index >= first.count {
            return Err(format!(
                "shard index {} is not below its count {}",
                info.index, first.count
            ));
        }
        if std::mem::replace(&mut seen[info.index], true) {
            return Err(format!("shard {}/{} given twice", info.index, first.count));
        }
    }
    let missing: Vec<String> = seen
        .iter()
        .enumerate()
        .filter(|(_, s)| !**s)
        .map(|(i, _)| i.to_string())
        .collect();
    if !missing.is_empty() {
        return Err(format!(
            "missing shard(s) {} of {}",
            missing.join(", "),
            first.count
        ));
    }
    // Sized by what the files hold, not by what their `shard` fields claim.
    let mut points: Vec<(u64, &Value)> = Vec::new();
    for (k, r) in results.iter().enumerate() {
        let ps = r
            .get("points")
            .and_then(Value::as_array)
            .ok_or_else(|| format!("result {k}: has no `points` list"))?;
        for p in ps {
            let i = p
                .get("index")
                .and_then(Value::as_u64)
                .ok_or_else(|| format!("result {k}: a point has no `index`"))?;
            points.push((i, p));
        }
    }
    points.sort_by_key(|p| p.0);
    for (want, (got, _)) in points.iter().enumerate() {
        if *got != want as u64 {
            let what = if *got < want as u64 {
                "given twice"
            } else {
                "missing"
            };
            let i = if *got < want as u64 {
                *got
            } else {
                want as u64
            };
            return Err(format!("point {i} is {what} in the shard results"));
        }
    }
    if points.len() != first.total_points {
        return Err(format!(
            "the shards hold {} points; the sweep has {} (point {} onwards missing)",
            points.len(),
            first.total_points,
            points.len()
        ));
    }
    // The same fields, in the same order, as an unsharded `SweepResult`.
    let mut out = serde_json::Map::new();
    out.insert("kind".into(), Value::from("sweep"));
    out.insert(
        "axes".into(),
        results[0].get("axes").cloned().unwrap_or(Value::Null),
    );
    out.insert(
        "points".into(),
        Value::Array(points.into_iter().map(|(_, p)| p.clone()).collect()),
    );
    Ok(Value::Object(out))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_cover_every_point_once() {
        for total in [0, 1, 5, 7, 1000] {
            for count in [1, 2, 3, 7, 16] {
                let mut covered = Vec::new();
                for index in 0..count {
                    let r = Shard { index, count }.range(total);
                    assert!(r.len() <= total / count + 1);
                    covered.extend(r);
                }
                assert_eq!(covered, (0..total).collect::<Vec<_>>(), "{total} / {count}");
            }
        }
    }

    #[test]
    fn shard_flags_parse_and_explain_mistakes() {
        assert_eq!(parse_shard("1/4", None), Ok(Shard { index: 1, count: 4 }));
        assert_eq!(
            parse_shard("0/4", Some("3")),
            Ok(Shard { index: 3, count: 4 })
        );
        assert!(parse_shard("4/4", None)
            .unwrap_err()
            .contains("below the shard count 4"));
        assert!(parse_shard("0/4", Some("9"))
            .unwrap_err()
            .contains(INDEX_ENV));
        assert!(parse_shard("0/4", Some("x"))
            .unwrap_err()
            .contains(INDEX_ENV));
        assert!(parse_shard("1", None).unwrap_err().contains("I/N"));
        assert!(parse_shard("1/0", None).unwrap_err().contains("N must be"));
        assert!(parse_shard("a/2", None).unwrap_err().contains("I = 'a'"));
    }
}
