//! Figures of design answers: the tracking window's trade-off between size and probability,
//! and the per-frame motion against the frame rates the search tried.

use serde_json::Value;

use super::plot::{color, num, numbers, text, tick, xy_figure, Series, Style, XyChart};

fn pairs(x: &Value, y: &Value) -> Option<Vec<(f64, f64)>> {
    let pts: Vec<(f64, f64)> = numbers(x)?.into_iter().zip(numbers(y)?).collect();
    (!pts.is_empty()).then_some(pts)
}

fn notes(result: &Value) -> Vec<String> {
    let mut n: Vec<String> = text(result, &["answer"])
        .map(str::to_string)
        .into_iter()
        .collect();
    n.extend(text(result, &["reason"]).map(str::to_string));
    n
}

/// Probability that the square window of half-width w holds the per-frame motion, against w.
pub fn window(result: &Value) -> Option<String> {
    let c = result.get("window_curve")?;
    let pts = pairs(c.get("half_width_px")?, c.get("probability")?)?;
    let mut chart = XyChart {
        x_label: "window half-width w (px)".to_string(),
        y_label: "P(|du| <= w and |dv| <= w)".to_string(),
        series: vec![Series {
            label: "simulated per-frame motion".to_string(),
            points: pts,
            style: Style::Line,
            color: color(0),
        }],
        ..Default::default()
    };
    if let (Some(w), Some(p)) = (
        num(result, &["half_width_px"]),
        num(result, &["probability"]),
    ) {
        chart
            .v_marks
            .push((w, format!("answer: w = {} px", tick(w))));
        chart.h_marks.push((p, format!("asked: p = {}", tick(p))));
    }
    xy_figure(
        "Tracking window: size against probability",
        &notes(result),
        &chart,
    )
}

/// The per-frame motion quantile at each frame rate tried, with the bound.
pub fn frame_rate(result: &Value) -> Option<String> {
    let t = result.get("rates_tried")?;
    let pts = pairs(t.get("fps")?, t.get("half_width_px")?)?;
    let mut chart = XyChart {
        x_label: "frame rate (frames/s)".to_string(),
        y_label: "per-frame motion quantile (px)".to_string(),
        series: vec![Series {
            label: "rates tried".to_string(),
            points: pts,
            style: Style::Points,
            color: color(0),
        }],
        log_x: true,
        log_y: true,
        ..Default::default()
    };
    if let Some(b) = num(result, &["max_motion_px"]) {
        chart.h_marks.push((b, format!("bound: {} px", tick(b))));
    }
    if let Some(f) = num(result, &["fps"]) {
        chart.v_marks.push((f, format!("answer: {f:.0} fps")));
    }
    xy_figure(
        "Frame rate needed: per-frame motion against frame rate",
        &notes(result),
        &chart,
    )
}
