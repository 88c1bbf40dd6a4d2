//! Figures of flow audits: measured vs baseline vs extended histograms, and the residual
//! signature that decided the top finding (a spectrum with its peak, a mean against 1/z², ...).

use serde_json::Value;

use super::plot::{
    color, density_steps, headed, histogram_bins, num, numbers, sci, svg, text, tick, xy_figure,
    Series, Style, XyChart,
};

fn kl_notes(result: &Value) -> Vec<String> {
    let mut notes = Vec::new();
    if let Some(v) = text(result, &["verdict"]) {
        notes.push(format!("verdict: {v}"));
    }
    // Doubts about the input (a speed column in another unit, frames that could not be used).
    for path in [&["warnings"][..], &["tracked", "warnings"]] {
        let list = path.iter().try_fold(result, |v, k| v.get(*k));
        for w in list.and_then(Value::as_array).into_iter().flatten() {
            if let Some(w) = w.as_str() {
                notes.push(format!("warning: {w}"));
            }
        }
    }
    let kl = |k: &str| num(result, &["kl", k]);
    if let (Some(b), Some(e)) = (kl("baseline_nats"), kl("extended_nats")) {
        let mut s = format!(
            "KL(measured || baseline) = {} nats, || extended = {} nats",
            sci(b),
            sci(e)
        );
        if let (Some(hb), Some(he)) = (kl("held_out_baseline_nats"), kl("held_out_extended_nats")) {
            s.push_str(&format!("; held out: {} and {} nats", sci(hb), sci(he)));
        }
        notes.push(s);
    }
    let marginal = |axis: &str, k: &str| num(result, &["kl", "marginal", axis, k]);
    if let (Some(bu), Some(eu), Some(bv), Some(ev)) = (
        marginal("du", "baseline_nats"),
        marginal("du", "extended_nats"),
        marginal("dv", "baseline_nats"),
        marginal("dv", "extended_nats"),
    ) {
        notes.push(format!(
            "1-D KL, du: baseline {} and extended {} nats; dv: {} and {}",
            sci(bu),
            sci(eu),
            sci(bv),
            sci(ev)
        ));
    }
    let floor = |k: &str| {
        num(result, &["kl", "sampling_floor", k, "mean_nats"])
            .zip(num(result, &["kl", "sampling_floor", k, "sd_nats"]))
    };
    if let (Some((b, b_sd)), Some((e, e_sd))) =
        (floor("held_out_baseline"), floor("held_out_extended"))
    {
        notes.push(format!(
            "joint KL's floor, held out: a record of the baseline itself scores {} +- {} nats and \
             of the extended model {} +- {}; a KL within about two sds of its floor is a misfit \
             this record cannot show",
            sci(b),
            sci(b_sd),
            sci(e),
            sci(e_sd)
        ));
    }
    notes
}

fn finding_note(f: &Value) -> Option<String> {
    let effect = text(f, &["effect"])?;
    let confidence = num(f, &["confidence"]).map_or("n/a".to_string(), tick);
    let params = f
        .get("params")
        .and_then(Value::as_object)
        .map(|p| {
            p.iter()
                .map(|(k, v)| match v.as_f64() {
                    Some(x) => format!("{k} = {}", tick(x)),
                    None => format!("{k} = {}", v.as_str().map_or(v.to_string(), str::to_string)),
                })
                .collect::<Vec<_>>()
                .join(", ")
        })
        .unwrap_or_default();
    Some(format!("{effect} (confidence {confidence}) {params}"))
}

/// Measured, baseline and extended histograms of du and dv, as densities.
pub fn histograms(result: &Value) -> Option<String> {
    let h = result.get("histograms")?;
    let sources = [
        ("measured", Style::Points),
        ("baseline", Style::Line),
        ("extended", Style::Dashed),
    ];
    let panel = |axis: &str| XyChart {
        x_label: format!("{axis} (px/frame)"),
        y_label: "density (1/px)".to_string(),
        series: sources
            .iter()
            .enumerate()
            .filter_map(|(i, (name, style))| {
                let bins = histogram_bins(h.get(*name)?.get(axis)?)?;
                let points = if *style == Style::Points {
                    // Measured as dots at bin centres, so both model lines stay visible.
                    let total: f64 = bins.iter().map(|b| b.1).sum();
                    if total > 0.0 {
                        bins.iter()
                            .map(|&(c, n)| (c, n / (total * crate::stats::BIN_PX)))
                            .collect()
                    } else {
                        Vec::new()
                    }
                } else {
                    density_steps(&bins)
                };
                Some(Series {
                    label: name.to_string(),
                    points,
                    style: *style,
                    color: color(i),
                })
            })
            .collect(),
        ..Default::default()
    };
    let (du, dv) = (panel("du"), panel("dv"));
    if du.series.is_empty() && dv.series.is_empty() {
        return None;
    }
    let mut notes = kl_notes(result);
    notes.extend(
        result
            .pointer("/findings/0")
            .and_then(finding_note)
            .map(|n| format!("top finding: {n}")),
    );
    svg((1280, 560), |root| {
        let body = headed(
            root,
            "Audit: measured vs baseline vs extended model",
            &notes,
        )?;
        let (left, right) = body.split_horizontally(640);
        // A panel without data is left blank rather than losing the other one.
        let _ = du.draw(&left);
        let _ = dv.draw(&right);
        Ok(())
    })
}

/// The residual signature of the most confident finding that carries one.
pub fn signature(result: &Value) -> Option<String> {
    let findings = result.get("findings")?.as_array()?;
    let (finding, sig) = findings
        .iter()
        .find_map(|f| Some((f, f.get("signature")?)))?;
    let x = numbers(sig.get("x")?)?;
    let y = numbers(sig.get("y")?)?;
    let mut series = vec![Series {
        label: text(sig, &["y_series_label"])
            .unwrap_or("measured residual")
            .to_string(),
        points: x.iter().copied().zip(y).collect(),
        style: Style::Line,
        color: color(1),
    }];
    if let Some(model) = sig.get("model").and_then(numbers) {
        series.push(Series {
            label: text(sig, &["model_label"])
                .unwrap_or("fitted effect")
                .to_string(),
            points: x.iter().copied().zip(model).collect(),
            style: Style::Dashed,
            color: color(2),
        });
    }
    let v_marks = num(sig, &["mark_x"])
        .map(|m| vec![(m, format!("found at {}", tick(m)))])
        .unwrap_or_default();
    let mut notes = kl_notes(result);
    notes.extend(finding_note(finding));
    if let Some(e) = text(finding, &["evidence"]) {
        notes.push(e.to_string());
    }
    let chart = XyChart {
        x_label: text(sig, &["x_label"]).unwrap_or("x").to_string(),
        y_label: text(sig, &["y_label"]).unwrap_or("residual").to_string(),
        series,
        v_marks,
        log_y: sig.get("log_y").and_then(Value::as_bool).unwrap_or(false),
        ..Default::default()
    };
    let title = text(sig, &["title"]).unwrap_or("Residual signature of the top finding");
    xy_figure(title, &notes, &chart)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The figures' notes repeat the audit's warnings, its own and its tracking's.
    #[test]
    fn an_audits_warnings_are_in_its_notes() {
        let result = serde_json::json!({
            "verdict": "consistent",
            "warnings": ["measured speed_kmh: in m/s?"],
            "tracked": {"warnings": ["the first 3 frames are unlit"]},
        });
        let notes = kl_notes(&result);
        assert_eq!(
            notes,
            vec![
                "verdict: consistent",
                "warning: measured speed_kmh: in m/s?",
                "warning: the first 3 frames are unlit",
            ]
        );
    }
}
