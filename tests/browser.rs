//! The pages people look at, in a real browser with no internet: headless Chromium (Debian's
//! `chromium`) renders `/docs` (Swagger UI from the binary, reading `/openapi.json`) and a
//! job's report page, against a real server on 127.0.0.1.
//!
//! Without Chromium the tests say so and pass, unless `OCCSIM_REQUIRE_BROWSER=1` (which
//! `.ci/run` sets after installing it): then a missing browser fails them.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::TestApp;
use serde_json::json;

fn chromium() -> Option<PathBuf> {
    let found = ["chromium", "chromium-browser", "google-chrome"]
        .iter()
        .map(|name| Path::new("/usr/bin").join(name))
        .find(|p| p.exists());
    if found.is_none() {
        assert!(
            std::env::var("OCCSIM_REQUIRE_BROWSER").as_deref() != Ok("1"),
            "OCCSIM_REQUIRE_BROWSER=1 but no chromium in /usr/bin"
        );
        eprintln!("chromium not installed: browser check skipped");
    }
    found
}

/// Runs headless Chromium on `url` with `mode` (`--dump-dom` or `--screenshot=...`), with the
/// flags that keep it off the network (this machine has none) and a fresh profile.
fn headless(browser: &Path, profile: &Path, mode: &[String], url: &str) -> String {
    let out = Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            // Let the page's scripts run (Swagger UI fetches and renders the document).
            "--virtual-time-budget=10000",
            "--window-size=1320,1800",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(mode)
        .arg(url)
        .output()
        .expect("chromium starts");
    assert!(
        out.status.success(),
        "chromium failed on {url}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[tokio::test(flavor = "multi_thread")]
async fn docs_render_offline_and_a_report_page_renders_with_its_figures() {
    let Some(browser) = chromium() else { return };
    let app = TestApp::spawn().await;
    let profile = tempfile::tempdir().unwrap();

    // Swagger UI builds the operation list in the page only after its scripts loaded from
    // the server and it fetched and parsed /openapi.json: the raw HTML has none of it.
    let dom = {
        let (browser, profile, url) = (
            browser.clone(),
            profile.path().to_path_buf(),
            format!("{}/docs/", app.base),
        );
        tokio::task::spawn_blocking(move || {
            headless(&browser, &profile, &["--dump-dom".into()], &url)
        })
        .await
        .unwrap()
    };
    assert!(dom.contains("opblock"), "Swagger UI did not render: {dom}");
    for path in ["/v1/jobs", "/v1/datasets", "/v1/jobs/{id}/points"] {
        assert!(dom.contains(path), "/docs does not list {path}");
    }

    let id = app
        .submit_ok(&json!({"kind": "simulate",
            "scenario": {"link": "i2v", "frames": 1000, "seed": 7}}))
        .await;
    let job = app.wait_done(&id).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let shot = profile.path().join("report.png");
    let url = format!("{}/v1/jobs/{id}/report", app.base);
    let dom = {
        let (browser, profile, shot, url) = (
            browser.clone(),
            profile.path().to_path_buf(),
            shot.clone(),
            url.clone(),
        );
        tokio::task::spawn_blocking(move || {
            let dom = headless(&browser, &profile, &["--dump-dom".into()], &url);
            headless(
                &browser,
                &profile,
                &[format!("--screenshot={}", shot.display())],
                &url,
            );
            dom
        })
        .await
        .unwrap()
    };
    assert!(dom.contains("Key numbers"), "{dom}");
    assert!(dom.contains("figures/joint_density.svg"), "{dom}");
    // The figure is an <img> the browser fetched from the server: only a drawn heatmap and
    // its coloured cross-sections fill this many strongly coloured pixels (text, links and
    // the progress bar of a page without them come to a few thousand).
    let coloured = coloured_pixels(&shot);
    assert!(
        coloured > 20_000,
        "only {coloured} coloured pixels: figures not drawn?"
    );
    app.shutdown().await;
}

/// Pixels of the PNG at `path` whose channels differ by more than 100 (colour, not grey).
fn coloured_pixels(path: &Path) -> usize {
    let decoder = png::Decoder::new(std::fs::File::open(path).expect("the screenshot"));
    let mut reader = decoder.read_info().expect("a PNG");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("a PNG frame");
    let channels = info.color_type.samples();
    assert!(
        channels >= 3,
        "a colour screenshot, got {:?}",
        info.color_type
    );
    buf[..info.buffer_size()]
        .chunks(channels)
        .filter(|px| {
            let (lo, hi) = (px[..3].iter().min().unwrap(), px[..3].iter().max().unwrap());
            hi - lo > 100
        })
        .count()
}
