//! kill -9 of a real `occsim serve` process with jobs running, then a restart on the same
//! database: every job completes exactly once, with the result of an uninterrupted run.

use std::net::TcpListener;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use occsim::jobs::{execute, JobContext, LocalFiles};
use occsim::progress::Progress;
use serde_json::{json, Value};

struct Server {
    child: Child,
    base: String,
}

fn start(dir: &Path, run: u32) -> Server {
    // Ask the OS for a free port, then hand it to the server.
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let log = std::fs::File::create(dir.join(format!("server-{run}.log"))).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_occsim"))
        .args([
            "serve",
            "--addr",
            &format!("127.0.0.1:{port}"),
            "--workers",
            "2",
            "--lease-s",
            "2",
        ])
        .arg("--db")
        .arg(dir.join("crash.db"))
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .unwrap();
    Server {
        child,
        base: format!("http://127.0.0.1:{port}"),
    }
}

/// The servers' logs so far, for a failure's message: the temporary directory that holds
/// them is deleted when the test ends. The access log's lines are left out: the test's polls
/// would bury the jobs' own lines.
fn server_logs(dir: &Path) -> String {
    let mut logs = String::new();
    for run in 1..=3 {
        if let Ok(text) = std::fs::read_to_string(dir.join(format!("server-{run}.log"))) {
            let lines: Vec<&str> = text
                .lines()
                .filter(|l| !l.contains("occsim::http: request status="))
                .collect();
            let tail = &lines[lines.len().saturating_sub(60)..];
            logs.push_str(&format!(
                "\n--- server run {run} (last {} lines)\n",
                tail.len()
            ));
            logs.push_str(&tail.join("\n"));
        }
    }
    logs
}

async fn get(client: &reqwest::Client, url: String) -> Option<Value> {
    let resp = client.get(url).send().await.ok()?;
    resp.json().await.ok()
}

/// The body of a GET that must succeed.
async fn text(client: &reqwest::Client, url: String) -> String {
    client.get(url).send().await.unwrap().text().await.unwrap()
}

async fn wait_healthy(client: &reqwest::Client, base: &str) {
    let deadline = Instant::now() + Duration::from_secs(20);
    while get(client, format!("{base}/healthz")).await.is_none() {
        assert!(Instant::now() < deadline, "server did not come up");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

fn spec(seed_offset: u64) -> Value {
    let seeds: Vec<u64> = (seed_offset..seed_offset + 5000).collect();
    json!({"kind": "sweep", "base": {"link": "v2v", "frames": 1000}, "axes": {"seed": seeds}})
}

#[tokio::test]
async fn kill_9_with_running_jobs_then_restart_completes_each_job_once() {
    let dir = tempfile::tempdir().unwrap();
    let client = reqwest::Client::new();
    let mut server = start(dir.path(), 1);
    wait_healthy(&client, &server.base).await;

    let specs: Vec<Value> = (0..5).map(|i| spec(i * 10_000)).collect();
    let mut ids = Vec::new();
    for s in &specs {
        let resp = client
            .post(format!("{}/v1/jobs", server.base))
            .json(s)
            .send()
            .await
            .unwrap();
        let status = resp.status();
        let body: Value = resp.json().await.unwrap();
        assert_eq!(status, 202, "{body}{}", server_logs(dir.path()));
        ids.push(body["id"].as_str().unwrap().to_string());
    }
    let deadline = Instant::now() + Duration::from_secs(30);
    let running = loop {
        let page = get(&client, format!("{}/v1/jobs?status=running", server.base))
            .await
            .unwrap();
        let items = page["items"].as_array().unwrap().clone();
        // Both workers hold a job (the rayon pool may give one of them every core first),
        // and the kill lands mid-run: started, far from done.
        let progress: Vec<f64> = items
            .iter()
            .map(|j| j["progress"].as_f64().unwrap_or(0.0))
            .collect();
        if items.len() == 2
            && progress.iter().any(|p| *p > 0.0)
            && progress.iter().all(|p| *p < 0.5)
        {
            break items
                .iter()
                .map(|j| j["id"].as_str().unwrap().to_string())
                .collect::<Vec<_>>();
        }
        assert!(
            Instant::now() < deadline,
            "jobs never ran: {page}{}",
            server_logs(dir.path())
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    server.child.kill().unwrap(); // SIGKILL
    server.child.wait().unwrap();

    let mut server = start(dir.path(), 2);
    wait_healthy(&client, &server.base).await;
    let deadline = Instant::now() + Duration::from_secs(90);
    for (id, s) in ids.iter().zip(&specs) {
        let job = loop {
            let job = get(&client, format!("{}/v1/jobs/{id}", server.base))
                .await
                .unwrap();
            if matches!(
                job["status"].as_str(),
                Some("succeeded" | "failed" | "cancelled")
            ) {
                break job;
            }
            assert!(
                Instant::now() < deadline,
                "job {id} did not finish: {job}{}",
                server_logs(dir.path())
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        };
        assert_eq!(job["status"], "succeeded", "{job}");
        let attempts = job["attempts"].as_i64().unwrap();
        if running.contains(id) {
            assert!(attempts >= 2, "a killed run is re-run: {job}");
        } else {
            assert_eq!(attempts, 1, "{job}");
        }
        // Compared as text: the server sends the bytes it stored.
        let result = text(&client, format!("{}/v1/jobs/{id}/result", server.base)).await;
        let parsed = occsim::spec::parse_job(s).unwrap();
        let uninterrupted = execute(
            &parsed,
            &JobContext {
                sources: &LocalFiles,
                progress: &Progress::new(),
            },
        )
        .unwrap()
        .to_string();
        let at = result
            .bytes()
            .zip(uninterrupted.bytes())
            .position(|(a, b)| a != b)
            .unwrap_or(0);
        assert!(
            result == uninterrupted,
            "job {id}: the result differs from an uninterrupted run at byte {at}: {} vs {}",
            &result[at.saturating_sub(100).min(result.len())..(at + 100).min(result.len())],
            &uninterrupted[at.saturating_sub(100).min(uninterrupted.len())
                ..(at + 100).min(uninterrupted.len())],
        );
    }
    let all = get(&client, format!("{}/v1/jobs?limit=1000", server.base))
        .await
        .unwrap();
    assert_eq!(
        all["items"].as_array().unwrap().len(),
        ids.len(),
        "no job lost or duplicated"
    );
    server.child.kill().unwrap();
    server.child.wait().unwrap();
}

/// The sweep for teams: 1,000 analytic points (10 speeds x 100 seeds of the i2v
/// default, 5000 frames each).
fn thousand_point_sweep() -> Value {
    let speeds: Vec<f64> = (1..=10).map(|i| 4.0 * i as f64).collect();
    let seeds: Vec<u64> = (1..=100).collect();
    json!({"kind": "sweep", "base": {"link": "i2v"}, "axes": {"speed_kmh": speeds, "seed": seeds}})
}

#[tokio::test]
async fn a_sweep_killed_halfway_resumes_without_recomputing_its_finished_points() {
    let dir = tempfile::tempdir().unwrap();
    let client = reqwest::Client::new();
    let mut server = start(dir.path(), 1);
    wait_healthy(&client, &server.base).await;
    let spec = thousand_point_sweep();
    let resp = client
        .post(format!("{}/v1/jobs", server.base))
        .json(&spec)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 202, "{}", server_logs(dir.path()));
    let id = resp.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();

    // While it runs: per-point progress, and the finished points readable as JSON, CSV and
    // on the report page.
    let deadline = Instant::now() + Duration::from_secs(60);
    let stored_before_kill: Vec<u64> = loop {
        let job = get(&client, format!("{}/v1/jobs/{id}", server.base))
            .await
            .unwrap();
        let done = job["points_done"].as_i64().unwrap_or(0);
        assert_ne!(
            job["status"], "succeeded",
            "the sweep ended before the kill: {job}"
        );
        if done >= 150 {
            assert_eq!(job["status"], "running", "{job}");
            assert_eq!(job["points_total"], 1000, "{job}");
            let csv = client
                .get(format!("{}/v1/jobs/{id}/result.csv", server.base))
                .send()
                .await
                .unwrap();
            assert_eq!(
                csv.status(),
                200,
                "a running sweep's CSV has its points so far"
            );
            let rows = csv.text().await.unwrap().lines().count() - 1;
            assert!(
                rows as i64 >= done && rows < 1000,
                "{rows} rows, {done} done"
            );
            let page = text(&client, format!("{}/v1/jobs/{id}/report", server.base)).await;
            assert!(page.contains("points done of 1000"), "{page}");
            let points = get(&client, format!("{}/v1/jobs/{id}/points", server.base))
                .await
                .unwrap();
            let indices: Vec<u64> = points["points"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| {
                    assert_eq!(p["attempt"], 1, "{p}");
                    p["index"].as_u64().unwrap()
                })
                .collect();
            assert!(indices.len() < 1000, "the kill must land halfway");
            break indices;
        }
        assert!(
            Instant::now() < deadline,
            "the sweep stored no points: {job}{}",
            server_logs(dir.path())
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    server.child.kill().unwrap(); // SIGKILL, mid-sweep
    server.child.wait().unwrap();

    let mut server = start(dir.path(), 2);
    wait_healthy(&client, &server.base).await;
    let deadline = Instant::now() + Duration::from_secs(120);
    let job = loop {
        let job = get(&client, format!("{}/v1/jobs/{id}", server.base))
            .await
            .unwrap();
        if job["status"] != "queued" && job["status"] != "running" {
            break job;
        }
        assert!(
            Instant::now() < deadline,
            "the sweep did not finish: {job}{}",
            server_logs(dir.path())
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["attempts"], 2, "{job}");
    assert_eq!(job["points_done"], 1000, "{job}");

    // No finished point was lost or computed again: each point stored before the kill still
    // carries the first run's attempt, and the second run computed only the rest.
    let points = get(&client, format!("{}/v1/jobs/{id}/points", server.base))
        .await
        .unwrap();
    let points = points["points"].as_array().unwrap();
    assert_eq!(points.len(), 1000);
    for (i, p) in points.iter().enumerate() {
        assert_eq!(p["index"], i as u64, "points in index order");
        if stored_before_kill.contains(&(i as u64)) {
            assert_eq!(p["attempt"], 1, "point {i} was computed again: {p}");
        }
    }
    let resumed = points.iter().filter(|p| p["attempt"] == 2).count();
    assert!(
        resumed > 0 && resumed <= 1000 - stored_before_kill.len(),
        "{resumed} points computed after the restart, {} before",
        stored_before_kill.len()
    );

    let csv = text(&client, format!("{}/v1/jobs/{id}/result.csv", server.base)).await;
    assert_eq!(
        csv.lines().count(),
        1 + 1000,
        "a header and one row per point"
    );
    let result = text(&client, format!("{}/v1/jobs/{id}/result", server.base)).await;
    let uninterrupted = execute(
        &occsim::spec::parse_job(&spec).unwrap(),
        &JobContext {
            sources: &LocalFiles,
            progress: &Progress::new(),
        },
    )
    .unwrap()
    .to_string();
    assert!(
        result == uninterrupted,
        "the resumed sweep differs from an uninterrupted run"
    );
    server.child.kill().unwrap();
    server.child.wait().unwrap();
}
