//! Figures of the pixel illumination model (`illumination`, `illumination_audit`): the
//! normalised brightest pixel and the projected LED area S_I against distance (Fig. 14).

use serde_json::Value;

use super::plot::{color, num, sci, text, tick, xy_figure, Series, Style, XyChart};

fn rows<'a>(result: &'a Value, field: &str) -> Vec<&'a Value> {
    result
        .get(field)
        .and_then(Value::as_array)
        .map(|a| a.iter().collect())
        .unwrap_or_default()
}

fn curve(rows: &[&Value], y: &str) -> Vec<(f64, f64)> {
    let mut pts: Vec<(f64, f64)> = rows
        .iter()
        .filter_map(|r| Some((num(r, &["distance_m"])?, num(r, &[y])?)))
        .collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    pts
}

/// Measured points as normalised peaks. Raw `peak` values are divided by their mean nearer
/// than the crossover (the plateau the model normalises by), or by their maximum without one.
fn measured(result: &Value, crossover_m: Option<f64>) -> (Vec<(f64, f64)>, Option<String>) {
    let rs = rows(result, "measured");
    let normalised = curve(&rs, "normalized_peak");
    if !normalised.is_empty() {
        return (normalised, None);
    }
    let raw = curve(&rs, "peak");
    if raw.is_empty() {
        return (raw, None);
    }
    let near: Vec<f64> = raw
        .iter()
        .filter(|(d, _)| crossover_m.is_some_and(|c| *d < c))
        .map(|p| p.1)
        .collect();
    let (scale, how) = if near.is_empty() {
        (raw.iter().fold(0.0f64, |m, p| m.max(p.1)), "their maximum")
    } else {
        (
            near.iter().sum::<f64>() / near.len() as f64,
            "their mean nearer than the crossover",
        )
    };
    if !(scale > 0.0 && scale.is_finite()) {
        return (Vec::new(), None);
    }
    (
        raw.iter().map(|&(d, p)| (d, p / scale)).collect(),
        Some(format!("measured peaks divided by {how} ({})", sci(scale))),
    )
}

fn model_notes(result: &Value) -> Vec<String> {
    let mut first = Vec::new();
    if let Some(d) = num(result, &["led", "diameter_mm"]) {
        first.push(format!("LED {} mm", tick(d)));
    }
    if let Some(a) = num(result, &["led", "half_angle_deg"]) {
        first.push(format!("half angle {} deg", tick(a)));
    }
    if let Some(m) = num(result, &["lambertian_order"]) {
        first.push(format!("Lambertian order m = {m:.3}"));
    }
    if let (Some(f), Some(p)) = (
        num(result, &["camera", "focal_length_mm"]),
        num(result, &["camera", "pixel_pitch_um"]),
    ) {
        first.push(format!("f = {} mm, pixel pitch {} µm", tick(f), tick(p)));
    }
    let mut notes = Vec::new();
    if !first.is_empty() {
        notes.push(first.join(" · "));
    }
    if let Some(m) = result.get("pixel_model").filter(|m| m.is_object()) {
        let mut parts = vec![if m["random_position"] == Value::Bool(false) {
            "spot centred on a pixel".to_string()
        } else {
            "spot at a random sub-pixel position".to_string()
        }];
        // Only what differs from the paper's pixel (a clip level of null is none).
        for (field, name, paper) in [
            ("fill_factor", "fill factor", 1.0),
            ("blur_px_at_1m", "blur (px at 1 m)", 0.0),
            ("saturation_level", "clip level", f64::INFINITY),
            ("ambient_offset", "pedestal", 0.0),
        ] {
            if let Some(x) = num(m, &[field]).filter(|&x| x != paper) {
                parts.push(format!("{name} {}", tick(x)));
            }
        }
        notes.push(format!("extended pixel model: {}", parts.join(", ")));
    }
    if let Some(c) = crossover(result) {
        notes.push(format!("S_I = 1 px at {c:.2} m: nearer, the brightest pixel is flat; farther, it falls as 1/d²"));
    }
    if let Some(v) = text(result, &["verdict"]) {
        let top = result
            .pointer("/findings/0")
            .and_then(|f| Some((text(f, &["effect"])?, num(f, &["confidence"]))))
            .map(|(e, c)| {
                format!(
                    "; top finding: {e} (confidence {})",
                    c.map_or("n/a".into(), tick)
                )
            })
            .unwrap_or_default();
        notes.push(format!("audit verdict: {v}{top}"));
    }
    notes
}

/// The crossover distance: top level (`illumination`) or in `details` (`illumination_audit`).
fn crossover(result: &Value) -> Option<f64> {
    num(result, &["crossover_distance_m"])
        .or_else(|| num(result, &["details", "crossover_distance_m"]))
}

fn crossover_mark(result: &Value) -> Vec<(f64, String)> {
    crossover(result)
        .map(|c| vec![(c, format!("S_I = 1 at {c:.2} m"))])
        .unwrap_or_default()
}

/// The normalised brightest pixel against distance: model, extended model, measured points.
pub fn brightest_pixel(result: &Value) -> Option<String> {
    let crossover = crossover(result);
    let model = curve(&rows(result, "rows"), "normalized_peak");
    // An audit's fitted model, or an illumination job's `pixel_model`: its mean over spot
    // positions, with a band of one sd either side.
    let audit_extended = curve(&rows(result, "extended_rows"), "normalized_peak");
    let job_rows = rows(result, "rows");
    let (extended, spread) = if audit_extended.is_empty() {
        let mean = curve(&job_rows, "extended_peak_mean");
        let sd = curve(&job_rows, "extended_peak_sd");
        let band = |sign: f64| -> Vec<(f64, f64)> {
            mean.iter()
                .zip(&sd)
                .map(|(&(d, m), &(_, s))| (d, m + sign * s))
                .collect()
        };
        let spread = (!sd.is_empty()).then(|| (band(1.0), band(-1.0)));
        (mean, spread)
    } else {
        (audit_extended, None)
    };
    let (points, scale_note) = measured(result, crossover);
    let mut series = Vec::new();
    if !model.is_empty() {
        series.push(Series {
            label: "model: min(1, S_I)".to_string(),
            points: model,
            style: Style::Line,
            color: color(0),
        });
    }
    if !extended.is_empty() {
        series.push(Series {
            label: if spread.is_some() {
                "extended pixel model: mean over spot positions".to_string()
            } else {
                "extended model".to_string()
            },
            points: extended,
            style: Style::Dashed,
            color: color(2),
        });
    }
    if let Some((above, below)) = spread {
        series.push(Series {
            label: "extended pixel model: mean ± sd".to_string(),
            points: above.into_iter().chain(below).collect(),
            style: Style::Points,
            color: color(3),
        });
    }
    if !points.is_empty() {
        series.push(Series {
            label: "measured".to_string(),
            points,
            style: Style::Points,
            color: color(1),
        });
    }
    if series.is_empty() {
        return None;
    }
    let mut notes = model_notes(result);
    notes.extend(scale_note);
    let chart = XyChart {
        x_label: "distance d (m)".to_string(),
        y_label: "brightest pixel / near-field plateau".to_string(),
        series,
        v_marks: crossover_mark(result),
        ..Default::default()
    };
    xy_figure("Brightest pixel against distance", &notes, &chart)
}

/// The projected LED area S_I against distance, log scale, with the one-pixel line.
pub fn projected_area(result: &Value) -> Option<String> {
    let model = curve(&rows(result, "rows"), "projected_area_px");
    if model.is_empty() {
        return None;
    }
    let chart = XyChart {
        x_label: "distance d (m)".to_string(),
        y_label: "projected LED area S_I (px)".to_string(),
        series: vec![Series {
            label: "S_I = f² S / (σ² d²)".to_string(),
            points: model,
            style: Style::Line,
            color: color(0),
        }],
        log_y: true,
        v_marks: crossover_mark(result),
        h_marks: vec![(1.0, "one pixel".to_string())],
        ..Default::default()
    };
    xy_figure(
        "Projected LED area S_I against distance",
        &model_notes(result),
        &chart,
    )
}
