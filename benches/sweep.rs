//! The target: a 1,000-point analytic sweep on 2 cores in under 10 s.
//! `cargo bench --bench sweep` prints the wall time in-process and through the service (one
//! POST to a real server with 2 workers, polled until it succeeded, then its CSV fetched);
//! docs/figures.md records them.

use std::time::Instant;

use occsim::jobs::{execute, JobContext, LocalFiles};
use occsim::progress::Progress;
use occsim::report::sweep_csv;
use occsim::spec::parse_job;
use serde_json::json;

fn main() {
    // 10 speeds x 100 seeds of the i2v default (5000 frames at 1000 fps each): 1,000 points.
    let speeds: Vec<f64> = (1..=10).map(|i| 4.0 * i as f64).collect();
    let seeds: Vec<u64> = (1..=100).collect();
    let spec_json = json!({"kind": "sweep", "base": {"link": "i2v"},
        "axes": {"speed_kmh": speeds, "seed": seeds}});
    let spec = parse_job(&spec_json).expect("valid sweep");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("a rayon pool");
    let progress = Progress::new();
    let ctx = JobContext {
        sources: &LocalFiles,
        progress: &progress,
    };
    let mut times_s = Vec::new();
    for _ in 0..3 {
        let start = Instant::now();
        let result = pool
            .install(|| execute(&spec, &ctx))
            .expect("the sweep runs");
        times_s.push(start.elapsed().as_secs_f64());
        let rows = sweep_csv(&result).lines().count() - 1;
        assert_eq!(rows, 1000, "one CSV row per point");
    }
    times_s.sort_by(f64::total_cmp);
    println!(
        "sweep of 1000 analytic points (5000 frames each) on 2 threads: best {:.2} s, median {:.2} s, worst {:.2} s (target < 10 s)",
        times_s[0], times_s[1], times_s[2]
    );

    let times_s: Vec<f64> = (0..3).map(|_| through_service(&spec_json)).collect();
    println!(
        "the same sweep through the service (POST, 2 workers, poll every 50 ms, GET result.csv): {}",
        times_s
            .iter()
            .map(|t| format!("{t:.2} s"))
            .collect::<Vec<_>>()
            .join(", ")
    );
}

/// Seconds from the POST to the sweep's CSV in hand, on a fresh server and database.
fn through_service(spec: &serde_json::Value) -> f64 {
    let runtime = tokio::runtime::Runtime::new().expect("a tokio runtime");
    runtime.block_on(async {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let args = occsim::config::ServeArgs {
            addr: "127.0.0.1:0".parse().expect("an address"),
            db: dir.path().join("bench.db"),
            data_dir: None,
            workers: Some(2),
            max_queued: 10_000,
            max_attempts: 3,
            lease_s: 15.0,
            shutdown_grace_s: 5.0,
            max_body_bytes: 1 << 20,
            max_upload_bytes: 1 << 20,
            max_job_frames: 50_000_000,
        };
        let config = occsim::config::Config::from_args(args, None).expect("a config");
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("a port");
        let base = format!("http://{}", listener.local_addr().expect("an address"));
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(occsim::service::serve(listener, config, async {
            let _ = stopped.await;
        }));
        let client = reqwest::Client::new();
        while client.get(format!("{base}/healthz")).send().await.is_err() {
            tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        }
        let start = Instant::now();
        let submitted: serde_json::Value = client
            .post(format!("{base}/v1/jobs"))
            .json(spec)
            .send()
            .await
            .expect("the POST")
            .json()
            .await
            .expect("a JSON answer");
        let id = submitted["id"].as_str().expect("a job id").to_string();
        loop {
            let job: serde_json::Value = client
                .get(format!("{base}/v1/jobs/{id}"))
                .send()
                .await
                .expect("the GET")
                .json()
                .await
                .expect("a JSON answer");
            match job["status"].as_str() {
                Some("succeeded") => break,
                Some("queued" | "running") => {}
                _ => panic!("the sweep did not succeed: {job}"),
            }
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        }
        let csv = client
            .get(format!("{base}/v1/jobs/{id}/result.csv"))
            .send()
            .await
            .expect("the CSV")
            .text()
            .await
            .expect("CSV text");
        let elapsed_s = start.elapsed().as_secs_f64();
        assert_eq!(csv.lines().count() - 1, 1000, "one CSV row per point");
        let _ = stop.send(());
        let _ = server.await;
        elapsed_s
    })
}
