//! CSV export of results made of rows (a sweep's points, an illumination job's distances), for
//! spreadsheets and pandas.

use serde_json::Value;

const STAT_FIELDS: [&str; 4] = ["mean_px", "variance_px2", "std_px", "max_abs_px"];

/// A CSV cell: numbers as JSON prints them (shortest round-trip), strings quoted when needed,
/// a missing value (`null`, NaN in the result) empty.
fn cell(v: Option<&Value>) -> String {
    match v {
        None | Some(Value::Null) => String::new(),
        Some(Value::String(s)) => quote(s),
        Some(Value::Number(n)) => n.to_string(),
        Some(other) => quote(&other.to_string()),
    }
}

fn quote(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The sweep's points as CSV: `index`, one column per axis (in axis order), `pairs`, then
/// `du_<stat>` and `dv_<stat>` for mean, variance, std and max |.|, then `p_exceed_1px`.
/// A result without points (another kind, a sweep not started) gives the header alone.
pub fn sweep_csv(result: &Value) -> String {
    let axes: Vec<&str> = result
        .get("axes")
        .and_then(Value::as_object)
        .map(|a| a.keys().map(String::as_str).collect())
        .unwrap_or_default();
    let mut header: Vec<String> = vec!["index".into()];
    header.extend(axes.iter().map(|a| quote(a)));
    header.push("pairs".into());
    for axis in ["du", "dv"] {
        header.extend(STAT_FIELDS.iter().map(|f| format!("{axis}_{f}")));
    }
    header.push("p_exceed_1px".into());
    let mut out = header.join(",");
    out.push('\n');
    let points = result
        .get("points")
        .and_then(Value::as_array)
        .map(Vec::as_slice)
        .unwrap_or_default();
    for p in points {
        let mut row = vec![cell(p.get("index"))];
        row.extend(axes.iter().map(|a| cell(p.get(*a))));
        row.push(cell(p.get("pairs")));
        for axis in ["du", "dv"] {
            row.extend(STAT_FIELDS.iter().map(|f| {
                cell(
                    p.get("stats")
                        .and_then(|s| s.get(axis))
                        .and_then(|s| s.get(f)),
                )
            }));
        }
        row.push(cell(p.get("p_exceed_1px")));
        out.push_str(&row.join(","));
        out.push('\n');
    }
    out
}

/// An illumination job's rows as CSV: `distance_m`, `projected_area_px`, `dc_gain_total`,
/// `dc_gain_pixel`, `normalized_peak`, `magnification`, and with a pixel model
/// `extended_peak_mean`, `extended_peak_sd`.
pub fn illumination_csv(result: &Value) -> String {
    let rows = result
        .get("rows")
        .and_then(Value::as_array)
        .map(Vec::as_slice)
        .unwrap_or_default();
    let mut columns = vec![
        "distance_m",
        "projected_area_px",
        "dc_gain_total",
        "dc_gain_pixel",
        "normalized_peak",
        "magnification",
    ];
    if rows.iter().any(|r| r.get("extended_peak_mean").is_some()) {
        columns.extend(["extended_peak_mean", "extended_peak_sd"]);
    }
    let mut out = columns.join(",");
    out.push('\n');
    for r in rows {
        let row: Vec<String> = columns.iter().map(|c| cell(r.get(*c))).collect();
        out.push_str(&row.join(","));
        out.push('\n');
    }
    out
}

/// The kinds whose results have a CSV form.
pub const CSV_KINDS: [&str; 2] = ["sweep", "illumination"];

/// The result as CSV, for the kinds in [`CSV_KINDS`]; None for another kind.
pub fn result_csv(kind: &str, result: &Value) -> Option<String> {
    match kind {
        "sweep" => Some(sweep_csv(result)),
        "illumination" => Some(illumination_csv(result)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn one_row_per_point_with_axis_columns() {
        let r = json!({
            "kind": "sweep",
            "axes": {"speed_kmh": [20, 30], "link": ["i2v"]},
            "points": [
                {"index": 0, "speed_kmh": 20, "link": "i2v", "pairs": 9,
                 "stats": {"du": {"mean_px": 0.0, "variance_px2": 1e-3, "std_px": 0.03, "max_abs_px": 0.1},
                           "dv": {"mean_px": null, "variance_px2": 2e-3, "std_px": 0.04, "max_abs_px": 0.2}},
                 "p_exceed_1px": 0.0},
                {"index": 1, "speed_kmh": 30, "link": "a,b", "pairs": 9, "stats": {}, "p_exceed_1px": 0.5}
            ]
        });
        let csv = sweep_csv(&r);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 3);
        assert_eq!(
            lines[0],
            "index,speed_kmh,link,pairs,du_mean_px,du_variance_px2,du_std_px,du_max_abs_px,\
             dv_mean_px,dv_variance_px2,dv_std_px,dv_max_abs_px,p_exceed_1px"
        );
        assert_eq!(
            lines[1],
            "0,20,i2v,9,0.0,0.001,0.03,0.1,,0.002,0.04,0.2,0.0"
        );
        assert_eq!(lines[2], "1,30,\"a,b\",9,,,,,,,,,0.5");
        assert_eq!(sweep_csv(&json!({"kind": "simulate"})).lines().count(), 1);
    }
}
