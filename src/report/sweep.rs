//! Figures of sweeps: a result quantity against the swept axis, one line per value of the other
//! axes (per link, for the paper's Figs. 10-11).

use std::collections::BTreeMap;

use serde_json::Value;

use super::plot::{color, headed, num, sci, svg, tick, Series, Style, XyChart};

/// The x axis of a sweep's figures: `speed_kmh` when swept, else the first all-numeric axis.
fn x_axis(result: &Value) -> Option<String> {
    let axes = result.get("axes")?.as_object()?;
    let numeric = |name: &str| {
        axes.get(name)
            .and_then(Value::as_array)
            .is_some_and(|vals| !vals.is_empty() && vals.iter().all(Value::is_number))
    };
    if numeric("speed_kmh") {
        return Some("speed_kmh".to_string());
    }
    axes.keys().find(|k| numeric(k)).cloned()
}

fn unit_of(axis: &str) -> String {
    const UNITS: [(&str, &str); 10] = [
        ("_kmh", "km/h"),
        ("_hz", "Hz"),
        ("_mm", "mm"),
        ("_um", "µm"),
        ("_deg", "deg"),
        ("_rad", "rad"),
        ("_px", "px"),
        ("_s", "s"),
        ("_m", "m"),
        ("fps", "frames/s"),
    ];
    UNITS
        .iter()
        .find(|(suffix, _)| axis.ends_with(suffix))
        .map(|(_, u)| format!("{axis} ({u})"))
        .unwrap_or_else(|| axis.to_string())
}

fn value_label(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// Points grouped by the values of every axis but `x`: group label -> (x, point).
fn groups<'a>(result: &'a Value, x: &str) -> Option<BTreeMap<String, Vec<(f64, &'a Value)>>> {
    let axes = result.get("axes")?.as_object()?;
    let others: Vec<&String> = axes.keys().filter(|k| k.as_str() != x).collect();
    let mut out: BTreeMap<String, Vec<(f64, &Value)>> = BTreeMap::new();
    for p in result.get("points")?.as_array()? {
        let Some(xv) = num(p, &[x]) else { continue };
        let label = others
            .iter()
            .map(|k| {
                let v = p.get(k.as_str()).map(value_label).unwrap_or_default();
                if others.len() == 1 && k.as_str() == "link" {
                    v
                } else {
                    format!("{k} = {v}")
                }
            })
            .collect::<Vec<_>>()
            .join(", ");
        out.entry(label).or_default().push((xv, p));
    }
    for pts in out.values_mut() {
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    (!out.is_empty()).then_some(out)
}

fn lines(
    groups: &BTreeMap<String, Vec<(f64, &Value)>>,
    y: impl Fn(&Value) -> Option<f64>,
) -> Vec<Series> {
    groups
        .iter()
        .enumerate()
        .map(|(i, (label, pts))| Series {
            label: if label.is_empty() {
                "all points".to_string()
            } else {
                label.clone()
            },
            points: pts
                .iter()
                .filter_map(|(x, p)| y(p).map(|y| (*x, y)))
                .collect(),
            style: Style::Line,
            color: color(i),
        })
        .collect()
}

fn count_note(result: &Value) -> String {
    let n = result
        .get("points")
        .and_then(Value::as_array)
        .map_or(0, Vec::len);
    let axes = result
        .get("axes")
        .and_then(Value::as_object)
        .map(|a| {
            a.iter()
                .map(|(k, v)| format!("{k} ({} values)", v.as_array().map_or(0, Vec::len)))
                .collect::<Vec<_>>()
                .join(" x ")
        })
        .unwrap_or_default();
    let mut s = format!("{n} points over {axes}");
    if let Some(total) = num(result, &["shard", "total_points"]) {
        s.push_str(&format!(" (a shard of a {total}-point sweep)"));
    }
    s
}

/// The extreme of one quantity over all points, with where it happens.
fn extreme_note(
    groups: &BTreeMap<String, Vec<(f64, &Value)>>,
    x: &str,
    what: &str,
    y: impl Fn(&Value) -> Option<f64>,
) -> Option<String> {
    let y = &y;
    let (label, xv, yv) = groups
        .iter()
        .flat_map(|(l, pts)| pts.iter().filter_map(move |(xv, p)| Some((l, *xv, y(p)?))))
        .max_by(|a, b| a.2.total_cmp(&b.2))?;
    let at = if label.is_empty() {
        String::new()
    } else {
        format!("{label}, ")
    };
    Some(format!(
        "largest {what}: {} at {at}{x} = {}",
        sci(yv),
        tick(xv)
    ))
}

/// Two panels side by side: du and dv of one quantity.
fn du_dv_figure(
    result: &Value,
    title: &str,
    field: &str,
    y_label: &str,
    log_y: bool,
) -> Option<String> {
    let x = x_axis(result)?;
    let g = groups(result, &x)?;
    let get = |axis: &'static str| move |p: &Value| num(p, &["stats", axis, field]);
    let mut notes = vec![count_note(result)];
    for axis in ["du", "dv"] {
        if let Some(n) = extreme_note(&g, &x, &format!("{axis} {y_label}"), get(axis)) {
            notes.push(n);
        }
        // A log axis cannot show zero (a point without motion on this axis): say so.
        let off_scale = g
            .values()
            .flatten()
            .filter(|(_, p)| get(axis)(p).is_some_and(|v| v <= 0.0))
            .count();
        if log_y && off_scale > 0 {
            notes.push(format!(
                "{off_scale} point(s) with {axis} {y_label} = 0 are not drawn on the log scale"
            ));
        }
    }
    let panel = |axis: &'static str| XyChart {
        x_label: unit_of(&x),
        y_label: format!("{axis} {y_label}"),
        series: lines(&g, get(axis)),
        log_y,
        ..Default::default()
    };
    let (du, dv) = (panel("du"), panel("dv"));
    svg((1280, 560), |root| {
        let body = headed(root, title, &notes)?;
        let (left, right) = body.split_horizontally(640);
        du.draw(&left)?;
        dv.draw(&right)
    })
}

/// Variance of du and dv against the swept axis (Fig. 10), log scale.
pub fn variance(result: &Value) -> Option<String> {
    du_dv_figure(
        result,
        "Variance of the per-frame motion against the swept axis",
        "variance_px2",
        "variance (px²)",
        true,
    )
}

/// Mean of du and dv against the swept axis.
pub fn mean(result: &Value) -> Option<String> {
    du_dv_figure(
        result,
        "Mean per-frame motion against the swept axis",
        "mean_px",
        "mean (px/frame)",
        false,
    )
}

/// P(|du| >= 1 or |dv| >= 1) against the swept axis (Fig. 11).
pub fn exceedance(result: &Value) -> Option<String> {
    let x = x_axis(result)?;
    let g = groups(result, &x)?;
    let get = |p: &Value| num(p, &["p_exceed_1px"]);
    let mut notes = vec![count_note(result)];
    notes.extend(extreme_note(&g, &x, "P(exceed 1 px)", get));
    let chart = XyChart {
        x_label: unit_of(&x),
        y_label: "P(|du| >= 1 px or |dv| >= 1 px)".to_string(),
        series: lines(&g, get),
        h_marks: vec![(0.1, "10 % (the paper's worst case stays below)".to_string())],
        ..Default::default()
    };
    super::plot::xy_figure(
        "Probability that the per-frame motion reaches one pixel",
        &notes,
        &chart,
    )
}
