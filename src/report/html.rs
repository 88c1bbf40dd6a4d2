//! Self-contained HTML pages: one per job (`GET /v1/jobs/{id}/report`) and the job list (`/`).
//! No external hosts: styles are inline, figures are linked relative to the report
//! (`figures/{name}.svg` under the service), so the pages work with no internet.

use std::fmt::Write;

use serde_json::Value;

use super::plot::{sci, tick};

/// A link shown on a job page, e.g. ("result JSON", "result"), relative to the report's URL.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Link {
    pub label: String,
    pub href: String,
}

/// What a job page shows. `result_json` may be partial while the job runs (a sweep's finished
/// points): the page then shows what is done so far.
#[derive(Debug, Clone)]
pub struct JobPageInput<'a> {
    pub id: &'a str,
    pub kind: &'a str,
    pub status: &'a str,
    /// Fraction done, 0..=1.
    pub progress: f64,
    pub spec_json: &'a Value,
    pub result_json: Option<&'a Value>,
    pub error: Option<&'a str>,
    /// Figure names (see [`super::figure_names`]), linked as `{figures_href}{name}.svg`.
    pub figure_names: &'a [String],
    /// Where the figures are relative to the page: `figures/` under `/v1/jobs/{id}/report`,
    /// empty for a page written beside its SVG files (`occsim run --figures DIR`).
    pub figures_href: &'a str,
    pub links: &'a [Link],
}

/// One row of the job list.
#[derive(Debug, Clone)]
pub struct IndexRow {
    pub id: String,
    pub kind: String,
    pub status: String,
    pub progress: f64,
    pub created_at: String,
}

/// The filters the list was made with (echoed in the form); `None` means all.
#[derive(Debug, Clone, Default)]
pub struct IndexFilters {
    pub status: Option<String>,
    pub kind: Option<String>,
}

/// Escapes text for HTML element content and attribute values.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// Percent-encodes a path segment (a figure name or job id) for an href.
fn url_segment(s: &str) -> String {
    s.bytes()
        .map(|b| match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'_' | b'.' | b'~' => {
                (b as char).to_string()
            }
            _ => format!("%{b:02X}"),
        })
        .collect()
}

const STYLE: &str = "body{font-family:sans-serif;margin:1.5em auto;max-width:1320px;color:#222;padding:0 1em}\
h1{font-size:1.5em}h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid #ddd}\
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ccc;padding:.25em .6em;text-align:right}\
th{background:#f3f3f3}td.l,th.l{text-align:left}pre{background:#f6f6f6;padding:.8em;overflow:auto;max-height:28em}\
.status{font-weight:bold}.succeeded{color:#1a7f37}.failed,.cancelled{color:#b42318}.running,.queued{color:#9a6700}\
figure{margin:1em 0}figure img{max-width:100%;border:1px solid #eee}.err{background:#fdecea;padding:.6em}\
form{margin:1em 0}";

fn page(title: &str, refresh_s: Option<u32>, body: &str) -> String {
    let refresh = refresh_s
        .map(|s| format!("<meta http-equiv=\"refresh\" content=\"{s}\">"))
        .unwrap_or_default();
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">{refresh}\
         <title>{}</title><style>{STYLE}</style></head><body>\n{body}\n</body></html>\n",
        escape(title)
    )
}

fn is_live(status: &str) -> bool {
    matches!(status, "queued" | "running")
}

fn progress_pct(p: f64) -> f64 {
    if p.is_finite() {
        (p.clamp(0.0, 1.0) * 100.0).round()
    } else {
        0.0
    }
}

fn number(v: &Value) -> String {
    match v.as_f64() {
        Some(x) if x != 0.0 && (x.abs() < 0.1 || x.abs() >= 1e5) => sci(x),
        Some(x) => tick(x),
        None => match v {
            Value::Null => "n/a".to_string(),
            Value::String(s) => s.clone(),
            other => other.to_string(),
        },
    }
}

/// Moments of du and dv as a table (simulate, track, and a sweep's points share the shape).
fn stats_table(out: &mut String, stats: &Value) {
    let fields = [
        ("mean_px", "mean (px)"),
        ("variance_px2", "variance (px²)"),
        ("std_px", "std (px)"),
        ("max_abs_px", "max |.| (px)"),
    ];
    out.push_str("<table><tr><th class=\"l\"></th>");
    for (_, h) in fields {
        let _ = write!(out, "<th>{h}</th>");
    }
    out.push_str("</tr>");
    for axis in ["du", "dv"] {
        let _ = write!(out, "<tr><th class=\"l\">{axis}</th>");
        for (f, _) in fields {
            let v = stats
                .get(axis)
                .and_then(|s| s.get(f))
                .unwrap_or(&Value::Null);
            let _ = write!(out, "<td>{}</td>", escape(&number(v)));
        }
        out.push_str("</tr>");
    }
    out.push_str("</table>");
}

/// Scalar fields of an object as a two-column table (the generic key numbers of any kind).
fn scalars_table(out: &mut String, obj: &Value, skip: &[&str]) {
    let Some(map) = obj.as_object() else { return };
    let rows: Vec<(&String, &Value)> = map
        .iter()
        .filter(|(k, v)| !skip.contains(&k.as_str()) && !v.is_object() && !v.is_array())
        .collect();
    if rows.is_empty() {
        return;
    }
    out.push_str("<table>");
    for (k, v) in rows {
        let _ = write!(
            out,
            "<tr><th class=\"l\">{}</th><td class=\"l\">{}</td></tr>",
            escape(k),
            escape(&number(v))
        );
    }
    out.push_str("</table>");
}

/// Most rows a page lists inline; the CSV and JSON links carry the rest.
const TABLE_ROWS_MAX: usize = 200;

fn sweep_points(out: &mut String, result: &Value, spec: &Value) {
    let Some(points) = result.get("points").and_then(Value::as_array) else {
        return;
    };
    let axes: Vec<String> = result
        .get("axes")
        .and_then(Value::as_object)
        .map(|a| a.keys().cloned().collect())
        .unwrap_or_default();
    let total = result
        .pointer("/shard/total_points")
        .and_then(Value::as_u64)
        .or_else(|| {
            let axes = spec.get("axes")?.as_object()?;
            axes.values()
                .map(|v| v.as_array().map(|a| a.len() as u64))
                .product::<Option<u64>>()
        });
    let _ = write!(out, "<p>{} points done", points.len());
    if let Some(t) = total {
        let _ = write!(out, " of {t}");
    }
    out.push_str(".</p><table><tr><th>index</th>");
    for a in &axes {
        let _ = write!(out, "<th>{}</th>", escape(a));
    }
    out.push_str("<th>var du (px²)</th><th>var dv (px²)</th><th>P(exceed 1 px)</th></tr>");
    for p in points.iter().take(TABLE_ROWS_MAX) {
        let get = |path: &str| escape(&number(p.pointer(path).unwrap_or(&Value::Null)));
        let _ = write!(out, "<tr><td>{}</td>", get("/index"));
        for a in &axes {
            let _ = write!(
                out,
                "<td>{}</td>",
                escape(&number(p.get(a).unwrap_or(&Value::Null)))
            );
        }
        let _ = write!(
            out,
            "<td>{}</td><td>{}</td><td>{}</td></tr>",
            get("/stats/du/variance_px2"),
            get("/stats/dv/variance_px2"),
            get("/p_exceed_1px")
        );
    }
    out.push_str("</table>");
    if points.len() > TABLE_ROWS_MAX {
        let _ = write!(
            out,
            "<p>First {TABLE_ROWS_MAX} points shown; the CSV has all of them.</p>"
        );
    }
}

fn evidence_text(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Array(items) => items
            .iter()
            .map(|i| i.as_str().map_or(i.to_string(), str::to_string))
            .collect::<Vec<_>>()
            .join(" "),
        Value::Null => String::new(),
        other => other.to_string(),
    }
}

fn audit_findings(out: &mut String, result: &Value) {
    if let Some(v) = result.get("verdict").and_then(Value::as_str) {
        let _ = write!(out, "<p>Verdict: <b>{}</b></p>", escape(v));
    }
    if let Some(m) = measurement_note(&result["details"]) {
        let _ = write!(out, "<p>{}</p>", escape(&m));
    }
    if let Some(findings) = result.get("findings").and_then(Value::as_array) {
        out.push_str("<h2>Findings</h2><ol>");
        for f in findings {
            let effect = f.get("effect").and_then(Value::as_str).unwrap_or("?");
            let conf = f.get("confidence").map(number).unwrap_or_default();
            let params = f.get("params").map(Value::to_string).unwrap_or_default();
            let evidence = f.get("evidence").map(evidence_text).unwrap_or_default();
            let _ = write!(
                out,
                "<li><b>{}</b> (confidence {}) <code>{}</code><br>{}</li>",
                escape(effect),
                escape(&conf),
                escape(&params),
                escape(&evidence)
            );
        }
        out.push_str("</ol>");
    }
    if let Some(u) = result.get("unexplained").and_then(Value::as_array) {
        if !u.is_empty() {
            out.push_str("<h2>Unexplained</h2><ul>");
            for item in u {
                let _ = write!(out, "<li>{}</li>", escape(&evidence_text(item)));
            }
            out.push_str("</ul>");
        }
    }
    if let Some(kl) = result.get("kl") {
        out.push_str("<h2>KL divergence</h2>");
        scalars_table(out, kl, &[]);
    }
}

/// How a flow audit's data were measured and compared: the grid, a gyro's chain, the band.
fn measurement_note(details: &Value) -> Option<String> {
    let band = details.get("band_hz")?.as_array()?;
    let (lo, hi) = (band.first()?.as_f64()?, band.get(1)?.as_f64()?);
    let grid = match details.get("resolution_px").and_then(Value::as_f64) {
        Some(r) if r > 0.0 => format!("flows on a {r} px grid"),
        _ => "continuous flows".to_string(),
    };
    let how = match details.get("gyro").filter(|g| g.is_object()) {
        Some(g) => format!(
            "{grid} from a gyro at {} Hz (one LSB = {} px per frame): every simulation went \
             through the same chain (sampled, rounded rates, trapezoid, interpolation)",
            number(&g["sample_rate_hz"]),
            number(&g["resolution_px"])
        ),
        None => format!("{grid}, measured at every frame"),
    };
    Some(format!(
        "Measurement: {how}; spectra searched over {lo:.1}-{hi:.1} Hz."
    ))
}

fn design_answer(out: &mut String, result: &Value) {
    if let Some(s) = result.get("answer").and_then(Value::as_str) {
        let _ = write!(out, "<p><b>{}</b></p>", escape(s));
    }
    if let Some(s) = result.get("reason").and_then(Value::as_str) {
        let _ = write!(out, "<p>Why: {}</p>", escape(s));
    }
    scalars_table(out, result, &["kind", "answer", "reason"]);
    if let Some(assumptions) = result.get("assumptions").and_then(Value::as_array) {
        out.push_str("<p>Model assumptions:</p><ul>");
        for s in assumptions {
            let _ = write!(out, "<li>{}</li>", escape(&evidence_text(s)));
        }
        out.push_str("</ul>");
    }
}

fn key_numbers(out: &mut String, kind: &str, result: &Value, spec: &Value) {
    match kind {
        "simulate" | "track" => {
            if let Some(stats) = result.get("stats") {
                stats_table(out, stats);
            }
            scalars_table(out, result, &["kind", "method"]);
            if let Some(kl) = result.get("kl") {
                out.push_str("<p>KL divergence, measured vs simulated:</p>");
                scalars_table(out, kl, &[]);
            }
        }
        "sweep" => sweep_points(out, result, spec),
        "audit" | "illumination_audit" => audit_findings(out, result),
        "design" => design_answer(out, result),
        _ => scalars_table(out, result, &["kind"]),
    }
}

/// The report page of one job.
pub fn html_page(input: &JobPageInput) -> String {
    let mut b = String::new();
    let _ = write!(
        b,
        "<h1>occsim job <code>{}</code>: {}</h1>",
        escape(input.id),
        escape(input.kind)
    );
    let status = escape(input.status);
    let pct = progress_pct(input.progress);
    let _ = write!(
        b,
        "<p>Status: <span class=\"status {status}\">{status}</span> \
         <progress max=\"100\" value=\"{pct}\">{pct} %</progress> {pct} % done</p>"
    );
    if is_live(input.status) {
        b.push_str("<p>The job is still running: this page shows what is done so far and reloads every 5 s.</p>");
    }
    if let Some(e) = input.error {
        let _ = write!(b, "<p class=\"err\">Error: {}</p>", escape(e));
    }
    if !input.links.is_empty() {
        b.push_str("<p>");
        let links: Vec<String> = input
            .links
            .iter()
            .map(|l| format!("<a href=\"{}\">{}</a>", escape(&l.href), escape(&l.label)))
            .collect();
        b.push_str(&links.join(" · "));
        b.push_str("</p>");
    }
    match input.result_json {
        Some(result) => {
            b.push_str("<h2>Key numbers</h2>");
            key_numbers(&mut b, input.kind, result, input.spec_json);
        }
        None if is_live(input.status) => b.push_str("<p>No result yet.</p>"),
        None => {}
    }
    if !input.figure_names.is_empty() {
        b.push_str("<h2>Figures</h2>");
        for name in input.figure_names {
            let href = format!("{}{}.svg", input.figures_href, url_segment(name));
            let _ = write!(
                b,
                "<figure><a href=\"{h}\"><img src=\"{h}\" alt=\"figure {n}\"></a><figcaption>{n}</figcaption></figure>",
                h = escape(&href),
                n = escape(name)
            );
        }
    }
    b.push_str("<h2>Spec</h2><pre>");
    b.push_str(&escape(
        &serde_json::to_string_pretty(input.spec_json).unwrap_or_default(),
    ));
    b.push_str("</pre>");
    page(
        &format!("occsim job {} ({})", input.id, input.kind),
        is_live(input.status).then_some(5),
        &b,
    )
}

/// The list of recent jobs (`/`), with a filter form by status and kind (a GET to `/`).
pub fn index_page(rows: &[IndexRow], filters: &IndexFilters) -> String {
    let mut b = String::from("<h1>occsim jobs</h1><form method=\"get\" action=\"\">");
    let select = |b: &mut String, name: &str, options: &[&str], chosen: Option<&str>| {
        let _ = write!(
            b,
            "<label>{name} <select name=\"{name}\"><option value=\"\">any</option>"
        );
        for o in options {
            let sel = if chosen == Some(*o) { " selected" } else { "" };
            let _ = write!(b, "<option{sel}>{o}</option>");
        }
        b.push_str("</select></label> ");
    };
    select(
        &mut b,
        "status",
        &["queued", "running", "succeeded", "failed", "cancelled"],
        filters.status.as_deref(),
    );
    select(
        &mut b,
        "kind",
        &crate::spec::JOB_KINDS,
        filters.kind.as_deref(),
    );
    b.push_str("<button type=\"submit\">filter</button></form>");
    if rows.is_empty() {
        b.push_str("<p>No jobs match.</p>");
    } else {
        b.push_str("<table><tr><th class=\"l\">id</th><th class=\"l\">kind</th><th class=\"l\">status</th><th>progress</th><th class=\"l\">created</th><th class=\"l\"></th></tr>");
        for r in rows {
            let id = url_segment(&r.id);
            let status = escape(&r.status);
            let _ = write!(
                b,
                "<tr><td class=\"l\"><a href=\"v1/jobs/{id}/report\">{}</a></td><td class=\"l\">{}</td>\
                 <td class=\"l\"><span class=\"status {status}\">{status}</span></td><td>{} %</td><td class=\"l\">{}</td>\
                 <td class=\"l\"><a href=\"v1/jobs/{id}/result\">JSON</a></td></tr>",
                escape(&r.id),
                escape(&r.kind),
                progress_pct(r.progress),
                escape(&r.created_at)
            );
        }
        b.push_str("</table>");
    }
    page("occsim jobs", None, &b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_running_sweep_shows_progress_and_the_points_done() {
        let spec = json!({"kind": "sweep", "base": {"link": "i2v"}, "axes": {"speed_kmh": [20, 30, 40, 50]}});
        let result = json!({"kind": "sweep", "axes": {"speed_kmh": [20, 30, 40, 50]}, "points": [
            {"index": 0, "speed_kmh": 20, "stats": {"du": {"variance_px2": 0.01}, "dv": {"variance_px2": 0.02}}, "p_exceed_1px": 0.0}
        ]});
        let names = vec!["variance".to_string()];
        let links = vec![Link {
            label: "CSV".into(),
            href: "result.csv".into(),
        }];
        let html = html_page(&JobPageInput {
            id: "j<1>",
            kind: "sweep",
            status: "running",
            progress: 0.25,
            spec_json: &spec,
            result_json: Some(&result),
            error: None,
            figure_names: &names,
            figures_href: "figures/",
            links: &links,
        });
        assert!(html.contains("1 points done of 4"), "{html}");
        assert!(html.contains("value=\"25\""));
        assert!(html.contains("http-equiv=\"refresh\""));
        assert!(html.contains("src=\"figures/variance.svg\""));
        assert!(html.contains("href=\"result.csv\""));
        assert!(html.contains("j&lt;1&gt;") && !html.contains("j<1>"));
        assert!(!html.contains("http://") && !html.contains("https://"));
    }

    #[test]
    fn an_audit_page_says_how_the_flows_were_measured() {
        let gyro = json!({"gyro": {"sample_rate_hz": 104.4, "resolution_px": 0.00424},
            "resolution_px": 0.0, "band_hz": [1.0, 23.1246]});
        let note = measurement_note(&gyro).unwrap();
        assert!(
            note.contains("gyro at 104.4 Hz") && note.contains("1.0-23.1 Hz"),
            "{note}"
        );
        let camera = json!({"gyro": null, "resolution_px": 0.1, "band_hz": [1.0, 60.0]});
        let note = measurement_note(&camera).unwrap();
        assert!(
            note.contains("0.1 px grid") && note.contains("every frame") && !note.contains("gyro"),
            "{note}"
        );
        // Results from before the band was reported have no note.
        assert_eq!(measurement_note(&json!({"resolution_px": 0.0})), None);
    }

    #[test]
    fn the_index_lists_jobs_and_echoes_filters() {
        let rows = vec![IndexRow {
            id: "abc".into(),
            kind: "simulate".into(),
            status: "succeeded".into(),
            progress: 1.0,
            created_at: "2026-12-13T12:00:00Z".into(),
        }];
        let html = index_page(
            &rows,
            &IndexFilters {
                status: Some("succeeded".into()),
                kind: None,
            },
        );
        assert!(html.contains("href=\"v1/jobs/abc/report\""));
        assert!(html.contains("<option selected>succeeded</option>"));
        assert!(index_page(&[], &IndexFilters::default()).contains("No jobs match"));
    }
}
