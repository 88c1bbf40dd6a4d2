//! The pages and files for people over a real socket: job reports, SVG figures, a sweep's
//! CSV and the index at `/`.

mod common;

use std::time::{Duration, Instant};

use common::{simulate_spec, TestApp};
use reqwest::StatusCode;
use serde_json::{json, Value};

fn content_type(r: &common::Reply) -> &str {
    r.headers
        .get("content-type")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
}

fn assert_no_external_host(html: &str) {
    for needle in ["http://", "https://", "src=\"//", "href=\"//"] {
        assert!(!html.contains(needle), "page references '{needle}': {html}");
    }
}

fn small_sweep() -> Value {
    json!({"kind": "sweep", "base": {"link": "v2v", "frames": 500, "seed": 1},
           "axes": {"speed_kmh": [20, 40], "link": ["i2v", "v2v"]}})
}

/// A sweep long enough to be caught queued or running (cancelled at the end of the test).
fn slow_sweep() -> Value {
    let seeds: Vec<u64> = (1..=4000).collect();
    json!({"kind": "sweep", "base": {"link": "v2v", "frames": 1000}, "axes": {"seed": seeds}})
}

/// What a relative link on the report page resolves to, as a path for `TestApp::get`.
fn resolve(report_path: &str, href: &str) -> String {
    let base = reqwest::Url::parse(&format!("http://h{report_path}")).unwrap();
    base.join(href).unwrap().path().to_string()
}

#[tokio::test]
async fn a_simulate_report_links_its_figures_and_serves_them_as_svg() {
    let app = TestApp::spawn().await;
    let id = app.submit_ok(&simulate_spec(3)).await;
    assert_eq!(app.wait_done(&id).await["status"], "succeeded");

    let report_path = format!("/v1/jobs/{id}/report");
    let page = app.get(&report_path).await;
    assert_eq!(page.status, StatusCode::OK, "{}", page.text);
    assert!(
        content_type(&page).starts_with("text/html"),
        "{:?}",
        page.headers
    );
    let html = &page.text;
    assert!(html.contains("succeeded"), "{html}");
    assert!(html.contains("Status"), "{html}");
    assert!(html.contains(&id));
    assert!(
        html.contains("href=\"figures/joint_density.svg\""),
        "{html}"
    );
    assert!(html.contains("href=\"result\""), "{html}");
    assert!(
        !html.contains("result.csv"),
        "a simulate has no CSV: {html}"
    );
    assert_no_external_host(html);

    // The links resolve relative to the report's URL.
    let figure_path = resolve(&report_path, "figures/joint_density.svg");
    assert_eq!(
        figure_path,
        format!("/v1/jobs/{id}/figures/joint_density.svg")
    );
    assert_eq!(
        resolve(&report_path, "result"),
        format!("/v1/jobs/{id}/result")
    );
    let svg = app.get(&figure_path).await;
    assert_eq!(svg.status, StatusCode::OK, "{}", svg.text);
    assert_eq!(content_type(&svg), "image/svg+xml");
    let text = svg.text.trim_start();
    assert!(
        text.starts_with("<svg") || text.starts_with("<?xml"),
        "{text:.200}"
    );
    assert!(text.contains("</svg>"));
    let doc = roxmltree::Document::parse(text).expect("the figure is well-formed XML");
    assert_eq!(doc.root_element().tag_name().name(), "svg");
    assert_eq!(
        app.get(&resolve(&report_path, "result")).await.status,
        StatusCode::OK
    );
}

#[tokio::test]
async fn an_unknown_figure_is_a_404_naming_the_available_ones() {
    let app = TestApp::spawn().await;
    let id = app.submit_ok(&simulate_spec(4)).await;
    assert_eq!(app.wait_done(&id).await["status"], "succeeded");

    let r = app.get(&format!("/v1/jobs/{id}/figures/foo.svg")).await;
    assert_eq!(r.status, StatusCode::NOT_FOUND, "{}", r.text);
    assert_eq!(r.body["error"]["code"], "not_found");
    assert_eq!(r.field(), "name");
    let message = r.body["error"]["message"].as_str().unwrap();
    assert!(message.contains("'foo'"), "{message}");
    assert!(message.contains("simulate"), "{message}");
    assert!(message.contains("available: joint_density"), "{message}");

    // Without the .svg suffix, likewise.
    let r = app
        .get(&format!("/v1/jobs/{id}/figures/joint_density"))
        .await;
    assert_eq!(r.status, StatusCode::NOT_FOUND, "{}", r.text);
    assert!(r.body["error"]["message"]
        .as_str()
        .unwrap()
        .contains("joint_density"));

    // An unknown job and a malformed id, in the error shape.
    let unknown = "0123456789abcdef0123456789abcdef";
    for path in [
        format!("/v1/jobs/{unknown}/figures/joint_density.svg"),
        format!("/v1/jobs/{unknown}/report"),
        format!("/v1/jobs/{unknown}/result.csv"),
    ] {
        let r = app.get(&path).await;
        assert_eq!(r.status, StatusCode::NOT_FOUND, "{path}: {}", r.text);
        assert_eq!(r.body["error"]["code"], "not_found", "{path}");
        assert_eq!(r.field(), "id", "{path}");
    }
    let r = app.get("/v1/jobs/nope/figures/joint_density.svg").await;
    assert_eq!(r.status, StatusCode::BAD_REQUEST, "{}", r.text);
    assert_eq!(r.field(), "id");

    // A simulate has no CSV: 404 saying CSV is for sweeps.
    let r = app.get(&format!("/v1/jobs/{id}/result.csv")).await;
    assert_eq!(r.status, StatusCode::NOT_FOUND, "{}", r.text);
    assert!(
        r.body["error"]["message"]
            .as_str()
            .unwrap()
            .contains("sweeps"),
        "{}",
        r.text
    );
}

#[tokio::test]
async fn a_sweep_result_csv_has_a_header_and_one_row_per_point() {
    let app = TestApp::spawn().await;
    let id = app.submit_ok(&small_sweep()).await;
    assert_eq!(app.wait_done(&id).await["status"], "succeeded");
    let points = app.result(&id).await.body["points"]
        .as_array()
        .unwrap()
        .len();
    assert_eq!(points, 4);

    let r = app.get(&format!("/v1/jobs/{id}/result.csv")).await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    assert!(content_type(&r).starts_with("text/csv"), "{:?}", r.headers);
    let lines: Vec<&str> = r.text.lines().filter(|l| !l.is_empty()).collect();
    assert_eq!(lines.len(), points + 1, "{}", r.text);
    let header: Vec<&str> = lines[0].split(',').collect();
    for column in ["index", "speed_kmh", "link", "p_exceed_1px"] {
        assert!(header.contains(&column), "{column} missing: {}", lines[0]);
    }
    for row in &lines[1..] {
        assert_eq!(row.split(',').count(), header.len(), "{row}");
    }

    // The sweep's report links the CSV and its figures.
    let page = app.get(&format!("/v1/jobs/{id}/report")).await;
    assert_eq!(page.status, StatusCode::OK);
    assert!(page.text.contains("href=\"result.csv\""), "{}", page.text);
    assert!(page.text.contains("href=\"figures/"), "{}", page.text);
    assert_no_external_host(&page.text);

    // An illumination job's rows, one per distance, as `occsim run --csv` writes them.
    let spec = json!({"kind": "illumination", "distances_m": [2, 10, 20]});
    let id = app.submit_ok(&spec).await;
    assert_eq!(app.wait_done(&id).await["status"], "succeeded");
    let r = app.get(&format!("/v1/jobs/{id}/result.csv")).await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    let result = app.result(&id).await.body;
    assert_eq!(
        r.text,
        occsim::report::illumination_csv(&result),
        "the CSV is the result's rows"
    );
    assert!(
        r.text.starts_with("distance_m,projected_area_px,"),
        "{}",
        r.text
    );
    assert_eq!(r.text.lines().count(), 4);
    let page = app.get(&format!("/v1/jobs/{id}/report")).await;
    assert!(page.text.contains("href=\"result.csv\""), "{}", page.text);
}

#[tokio::test]
async fn the_index_lists_submitted_jobs_with_filters() {
    let app = TestApp::spawn().await;
    let sim = app.submit_ok(&simulate_spec(5)).await;
    let sweep = app.submit_ok(&small_sweep()).await;
    app.wait_done(&sim).await;
    app.wait_done(&sweep).await;

    let r = app.get("/").await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    assert!(content_type(&r).starts_with("text/html"));
    assert!(
        r.text.contains(&sim) && r.text.contains(&sweep),
        "{}",
        r.text
    );
    assert!(
        r.text.contains(&format!("href=\"v1/jobs/{sim}/report\"")),
        "{}",
        r.text
    );
    assert_no_external_host(&r.text);

    let r = app.get("/?kind=sweep&status=succeeded").await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    assert!(
        r.text.contains(&sweep) && !r.text.contains(&sim),
        "{}",
        r.text
    );
    // The form's "any" sends empty values.
    let r = app.get("/?status=&kind=").await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    assert!(r.text.contains(&sim) && r.text.contains(&sweep));
    let r = app.get("/?status=done").await;
    assert_eq!(r.status, StatusCode::BAD_REQUEST, "{}", r.text);
    assert_eq!(r.field(), "status");
}

#[tokio::test]
async fn a_report_of_an_unfinished_job_shows_its_status() {
    let app = TestApp::spawn_with(|a| a.workers = Some(1), None).await;
    let slow = app.submit_ok(&slow_sweep()).await;
    // Behind the slow one on the single worker: queued while the first runs.
    let queued = app.submit_ok(&simulate_spec(6)).await;

    let deadline = Instant::now() + Duration::from_secs(30);
    while app.job(&slow).await.body["status"] != "running" {
        assert!(Instant::now() < deadline, "the sweep never started");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    for id in [&slow, &queued] {
        let status = app.job(id).await.body["status"]
            .as_str()
            .unwrap()
            .to_string();
        let page = app.get(&format!("/v1/jobs/{id}/report")).await;
        assert_eq!(page.status, StatusCode::OK, "{}", page.text);
        assert!(page.text.contains("still running"), "{}", page.text);
        assert!(
            page.text.contains(&format!("class=\"status {status}\"")),
            "{status}: {}",
            page.text
        );
        assert!(page.text.contains("<progress"), "{}", page.text);
        assert!(
            !page.text.contains("figures/"),
            "no figures before a result: {}",
            page.text
        );
        assert_no_external_host(&page.text);

        // No result yet: figures and CSV answer 409 in the error shape.
        let r = app
            .get(&format!("/v1/jobs/{id}/figures/joint_density.svg"))
            .await;
        assert_eq!(r.status, StatusCode::CONFLICT, "{}", r.text);
        assert_eq!(r.body["error"]["code"], "conflict");
        // A sweep draws its points while it runs; another job once it succeeded.
        let when = if *id == slow {
            "once its first point is done"
        } else {
            "once it succeeded"
        };
        assert!(r.text.contains(when), "{}", r.text);
    }
    let r = app.get(&format!("/v1/jobs/{slow}/result.csv")).await;
    assert_eq!(r.status, StatusCode::CONFLICT, "{}", r.text);

    // A cancelled job's report still answers, without a result.
    app.cancel(&slow).await;
    app.cancel(&queued).await;
    let done = app.wait_done(&slow).await;
    assert_eq!(done["status"], "cancelled", "{done}");
    let page = app.get(&format!("/v1/jobs/{slow}/report")).await;
    assert_eq!(page.status, StatusCode::OK);
    assert!(page.text.contains("cancelled"), "{}", page.text);
}
