//! A real server on 127.0.0.1:0 with its own temporary database, and one method per endpoint.
#![allow(dead_code)] // each test binary uses a different part of the helper

use std::path::PathBuf;
use std::time::{Duration, Instant};

use occsim::config::{Config, ServeArgs};
use reqwest::{Method, StatusCode};
use serde_json::{json, Value};

pub struct TestApp {
    pub base: String,
    pub client: reqwest::Client,
    pub token: Option<String>,
    pub dir: tempfile::TempDir,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    server: Option<tokio::task::JoinHandle<anyhow::Result<()>>>,
}

/// The server's settings for tests: small limits so tests can reach them.
pub fn test_args(dir: &std::path::Path) -> ServeArgs {
    ServeArgs {
        addr: "127.0.0.1:0".parse().unwrap(),
        db: dir.join("test.db"),
        data_dir: None,
        workers: Some(2),
        max_queued: 10_000,
        max_attempts: 3,
        lease_s: 5.0,
        shutdown_grace_s: 5.0,
        max_body_bytes: 64 * 1024,
        max_upload_bytes: 4 << 20,
        max_job_frames: 5_000_000,
    }
}

pub struct Reply {
    pub status: StatusCode,
    pub headers: reqwest::header::HeaderMap,
    pub body: Value,
    pub text: String,
}

impl Reply {
    /// Asserts a 422 whose error names `field` and whose text says `says`.
    #[allow(dead_code)] // not every test binary that shares this module refuses a spec
    pub fn assert_unprocessable(&self, field: &str, says: &str) {
        assert_eq!(
            self.status,
            StatusCode::UNPROCESSABLE_ENTITY,
            "{}",
            self.text
        );
        assert_eq!(self.field(), field, "{}", self.text);
        assert!(self.text.contains(says), "{}", self.text);
    }

    /// The `error.field` of an error body.
    pub fn field(&self) -> &str {
        self.body["error"]["field"]
            .as_str()
            .unwrap_or("<no error.field>")
    }
}

impl TestApp {
    pub async fn spawn() -> Self {
        Self::spawn_with(|_| {}, None).await
    }

    pub async fn spawn_with(tune: impl FnOnce(&mut ServeArgs), token: Option<&str>) -> Self {
        Self::spawn_in(tempfile::tempdir().unwrap(), tune, token).await
    }

    /// Starts a server on the database in `dir` (a restart when one ran there before).
    pub async fn spawn_in(
        dir: tempfile::TempDir,
        tune: impl FnOnce(&mut ServeArgs),
        token: Option<&str>,
    ) -> Self {
        let mut args = test_args(dir.path());
        tune(&mut args);
        let config = Config::from_args(args, token.map(str::to_string)).unwrap();
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let base = format!("http://{}", listener.local_addr().unwrap());
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(occsim::service::serve(listener, config, async {
            let _ = stopped.await;
        }));
        let app = TestApp {
            base,
            client: reqwest::Client::new(),
            token: token.map(str::to_string),
            dir,
            stop: Some(stop),
            server: Some(server),
        };
        // The listener is bound already; wait only for the store and router to be up.
        let deadline = Instant::now() + Duration::from_secs(10);
        while app.get("/healthz").await.status != StatusCode::OK {
            assert!(Instant::now() < deadline, "server did not come up");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        app
    }

    /// Orderly shutdown, as on SIGTERM; returns the database folder once the server and
    /// the workers stopped.
    pub async fn shutdown(mut self) -> tempfile::TempDir {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(server) = self.server.take() {
            server.await.unwrap().unwrap();
        }
        self.dir
    }

    pub async fn request(&self, method: Method, path: &str, body: Option<Value>) -> Reply {
        let mut req = self.client.request(method, format!("{}{path}", self.base));
        if let Some(b) = body {
            req = req.json(&b);
        }
        self.send(req).await
    }

    pub async fn send(&self, mut req: reqwest::RequestBuilder) -> Reply {
        if let Some(t) = &self.token {
            req = req.bearer_auth(t);
        }
        let resp = req.send().await.expect("request reaches the server");
        let status = resp.status();
        let headers = resp.headers().clone();
        let text = resp.text().await.unwrap();
        let body = serde_json::from_str(&text).unwrap_or(Value::Null);
        Reply {
            status,
            headers,
            body,
            text,
        }
    }

    pub async fn get(&self, path: &str) -> Reply {
        self.request(Method::GET, path, None).await
    }

    pub async fn submit(&self, spec: &Value) -> Reply {
        self.request(Method::POST, "/v1/jobs", Some(spec.clone()))
            .await
    }

    /// Submits and returns the id, asserting the 202 contract.
    pub async fn submit_ok(&self, spec: &Value) -> String {
        let r = self.submit(spec).await;
        assert_eq!(r.status, StatusCode::ACCEPTED, "{}", r.text);
        let id = r.body["id"].as_str().unwrap().to_string();
        assert_eq!(r.body["status"], "queued");
        assert_eq!(r.headers["location"], format!("/v1/jobs/{id}").as_str());
        id
    }

    pub async fn job(&self, id: &str) -> Reply {
        self.get(&format!("/v1/jobs/{id}")).await
    }

    pub async fn result(&self, id: &str) -> Reply {
        self.get(&format!("/v1/jobs/{id}/result")).await
    }

    pub async fn list(&self, query: &str) -> Reply {
        self.get(&format!("/v1/jobs?{query}")).await
    }

    pub async fn cancel(&self, id: &str) -> Reply {
        self.request(Method::POST, &format!("/v1/jobs/{id}/cancel"), None)
            .await
    }

    /// Uploads files as one multipart form: (part name, file name, bytes).
    pub async fn upload(&self, files: &[(&str, &str, Vec<u8>)]) -> Reply {
        let mut form = reqwest::multipart::Form::new();
        for (name, filename, bytes) in files {
            let part =
                reqwest::multipart::Part::bytes(bytes.clone()).file_name(filename.to_string());
            form = form.part(name.to_string(), part);
        }
        let req = self
            .client
            .post(format!("{}/v1/datasets", self.base))
            .multipart(form);
        self.send(req).await
    }

    pub async fn dataset(&self, id: &str) -> Reply {
        self.get(&format!("/v1/datasets/{id}")).await
    }

    pub async fn delete_dataset(&self, id: &str) -> Reply {
        self.request(Method::DELETE, &format!("/v1/datasets/{id}"), None)
            .await
    }

    /// Polls until the job is in a terminal state; returns its status body.
    pub async fn wait_done(&self, id: &str) -> Value {
        wait_done(self, id, Duration::from_secs(60)).await
    }

    pub fn db_path(&self) -> PathBuf {
        self.dir.path().join("test.db")
    }
}

pub async fn wait_done(app: &TestApp, id: &str, timeout: Duration) -> Value {
    let deadline = Instant::now() + timeout;
    loop {
        let r = app.job(id).await;
        assert_eq!(r.status, StatusCode::OK, "{}", r.text);
        if matches!(
            r.body["status"].as_str(),
            Some("succeeded" | "failed" | "cancelled")
        ) {
            return r.body;
        }
        assert!(
            Instant::now() < deadline,
            "job {id} did not finish: {}",
            r.text
        );
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
}

/// A small simulate spec (fast), distinct per seed.
pub fn simulate_spec(seed: u64) -> Value {
    json!({"kind": "simulate", "scenario": {"link": "i2v", "speed_kmh": 30, "frames": 500, "seed": seed}, "method": "analytic"})
}

/// A flow series CSV of `n` pairs.
pub fn flows_csv(n: usize) -> Vec<u8> {
    let mut s = String::from("frame,du,dv\n");
    for k in 0..n {
        let x = (k as f64 * 0.7).sin();
        s.push_str(&format!(
            "{k},{:.4},{:.4}\n",
            0.1 * x,
            0.2 * (k as f64 * 1.3).cos()
        ));
    }
    s.into_bytes()
}
