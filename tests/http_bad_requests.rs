//! Bad input gets a 4xx in the error shape naming what is wrong, never a 5xx: a table of
//! hand-picked cases, then seeded random specs.

mod common;

use common::{simulate_spec, TestApp};
use rand::{Rng, SeedableRng};
use reqwest::{Method, StatusCode};
use serde_json::{json, Value};

/// (method, path, content type, body, expected status, expected error.field)
type Case = (
    &'static str,
    String,
    Option<&'static str>,
    Vec<u8>,
    u16,
    &'static str,
);

fn spec(v: Value) -> Vec<u8> {
    v.to_string().into_bytes()
}

fn cases() -> Vec<Case> {
    let json_ct = Some("application/json");
    let jobs = || "/v1/jobs".to_string();
    let zeros = "0".repeat(32);
    let sim = |scenario: Value| spec(json!({"kind": "simulate", "scenario": scenario}));
    vec![
        ("POST", jobs(), json_ct, b"{".to_vec(), 400, ""),
        ("POST", jobs(), json_ct, Vec::new(), 400, ""),
        (
            "POST",
            jobs(),
            json_ct,
            b"{\"kind\": \"simulate\",}".to_vec(),
            400,
            "",
        ),
        // A key given twice is refused, not read as its last value.
        (
            "POST",
            jobs(),
            json_ct,
            br#"{"kind": "simulate", "scenario": {"link": "i2v", "speed_kmh": 30, "speed_kmh": 40}}"#
                .to_vec(),
            400,
            "",
        ),
        (
            "POST",
            jobs(),
            Some("text/plain"),
            spec(simulate_spec(1)),
            415,
            "",
        ),
        ("POST", jobs(), None, spec(simulate_spec(1)), 415, ""),
        (
            "POST",
            jobs(),
            Some("application/x-www-form-urlencoded"),
            b"kind=simulate".to_vec(),
            415,
            "",
        ),
        ("POST", jobs(), json_ct, b"[]".to_vec(), 422, ""),
        ("POST", jobs(), json_ct, b"\"simulate\"".to_vec(), 422, ""),
        ("POST", jobs(), json_ct, spec(json!({})), 422, "kind"),
        (
            "POST",
            jobs(),
            json_ct,
            spec(json!({"kind": 5})),
            422,
            "kind",
        ),
        (
            "POST",
            jobs(),
            json_ct,
            spec(json!({"kind": "teleport"})),
            422,
            "kind",
        ),
        (
            "POST",
            jobs(),
            json_ct,
            sim(json!({"link": "i2v", "speed_kmh": -5})),
            422,
            "scenario.speed_kmh",
        ),
        (
            "POST",
            jobs(),
            json_ct,
            sim(json!({"link": "i2v", "speed_kmh": "fast"})),
            422,
            "scenario.speed_kmh",
        ),
        (
            "POST",
            jobs(),
            json_ct,
            sim(json!({"link": "i2v", "bogus": 1})),
            422,
            "scenario.bogus",
        ),
        (
            "POST",
            jobs(),
            json_ct,
            sim(json!({"link": "i2v", "frames": 1})),
            422,
            "scenario.frames",
        ),
        (
            "POST",
            jobs(),
            json_ct,
            sim(json!({"link": "i2v", "frames": 1_000_000_000u64})),
            422,
            "scenario.frames",
        ),
        (
            "POST",
            jobs(),
            json_ct,
            sim(json!({"link": "x2y"})),
            422,
            "scenario.link",
        ),
        (
            "POST",
            jobs(),
            json_ct,
            spec(json!({"kind": "simulate", "scenario": {"link": "i2v"}, "colour": "red"})),
            422,
            "colour",
        ),
        (
            "POST",
            jobs(),
            json_ct,
            spec(json!({"kind": "simulate", "scenario": {"link": "i2v"}, "method": "raytrace"})),
            422,
            "method",
        ),
        (
            "POST",
            jobs(),
            json_ct,
            spec(
                json!({"kind": "simulate", "scenario": {"link": "i2v"}, "measured": {"file": "/etc/passwd"}}),
            ),
            422,
            "measured",
        ),
        (
            "POST",
            jobs(),
            json_ct,
            spec(
                json!({"kind": "simulate", "scenario": {"link": "i2v"}, "measured": {"dataset": "nope"}}),
            ),
            422,
            "measured",
        ),
        (
            "POST",
            jobs(),
            json_ct,
            spec(json!({"kind": "sweep", "base": {"link": "v2v"}, "axes": {}})),
            422,
            "axes",
        ),
        (
            "POST",
            jobs(),
            json_ct,
            spec(json!({"kind": "sweep", "base": {"link": "v2v"}, "axes": {"speed_kmh": []}})),
            422,
            "axes.speed_kmh",
        ),
        (
            "POST",
            jobs(),
            json_ct,
            spec(
                json!({"kind": "sweep", "base": {"link": "v2v"}, "axes": {"speed_kmh": [20, -1]}}),
            ),
            422,
            "axes.speed_kmh[1]",
        ),
        (
            "POST",
            jobs(),
            json_ct,
            spec(json!({"kind": "sweep", "base": 3, "axes": {"seed": [1]}})),
            422,
            "base",
        ),
        (
            "POST",
            jobs(),
            json_ct,
            spec(
                json!({"kind": "sweep", "base": {"link": "v2v", "frames": 100_000},
            "axes": {"seed": (0..100).collect::<Vec<u32>>()}}),
            ),
            422,
            "axes",
        ),
        (
            "POST",
            jobs(),
            json_ct,
            spec(json!({"kind": "illumination", "distances_m": []})),
            422,
            "distances_m",
        ),
        (
            "POST",
            jobs(),
            json_ct,
            spec(json!({"kind": "illumination", "distances_m": [-1]})),
            422,
            "distances_m[0]",
        ),
        (
            "POST",
            jobs(),
            json_ct,
            spec(json!({"kind": "calibrate", "scenario": {"link": "v2v"}})),
            422,
            "target",
        ),
        (
            "POST",
            jobs(),
            json_ct,
            format!(
                "{{\"kind\": \"simulate\", \"pad\": \"{}\"}}",
                "x".repeat(70_000)
            )
            .into_bytes(),
            413,
            "",
        ),
        // A parameter given twice is refused, not read as its last value.
        (
            "GET",
            "/v1/jobs?status=succeeded&status=failed".into(),
            None,
            Vec::new(),
            400,
            "status",
        ),
        (
            "GET",
            "/v1/jobs/not-an-id".into(),
            None,
            Vec::new(),
            400,
            "id",
        ),
        (
            "GET",
            format!("/v1/jobs/{zeros}"),
            None,
            Vec::new(),
            404,
            "id",
        ),
        (
            "GET",
            format!("/v1/jobs/{zeros}/result"),
            None,
            Vec::new(),
            404,
            "id",
        ),
        (
            "POST",
            format!("/v1/jobs/{zeros}/cancel"),
            None,
            Vec::new(),
            404,
            "id",
        ),
        (
            "GET",
            "/v1/jobs?status=done".into(),
            None,
            Vec::new(),
            400,
            "status",
        ),
        (
            "GET",
            "/v1/jobs?kind=teleport".into(),
            None,
            Vec::new(),
            400,
            "kind",
        ),
        (
            "GET",
            "/v1/jobs?limit=0".into(),
            None,
            Vec::new(),
            400,
            "limit",
        ),
        (
            "GET",
            "/v1/jobs?limit=abc".into(),
            None,
            Vec::new(),
            400,
            "limit",
        ),
        (
            "GET",
            "/v1/jobs?sort=colour".into(),
            None,
            Vec::new(),
            400,
            "sort",
        ),
        (
            "GET",
            "/v1/jobs?order=up".into(),
            None,
            Vec::new(),
            400,
            "order",
        ),
        (
            "GET",
            "/v1/jobs?created_after=yesterday".into(),
            None,
            Vec::new(),
            400,
            "created_after",
        ),
        (
            "GET",
            "/v1/jobs?cursor=zzz".into(),
            None,
            Vec::new(),
            400,
            "cursor",
        ),
        (
            "GET",
            "/v1/jobs?kl_nats_min=abc".into(),
            None,
            Vec::new(),
            400,
            "kl_nats_min",
        ),
        (
            "GET",
            "/v1/jobs?bogus=1".into(),
            None,
            Vec::new(),
            400,
            "bogus",
        ),
        (
            "POST",
            "/v1/datasets".into(),
            json_ct,
            b"{}".to_vec(),
            415,
            "",
        ),
        (
            "GET",
            format!("/v1/datasets/{zeros}"),
            None,
            Vec::new(),
            404,
            "id",
        ),
        (
            "DELETE",
            "/v1/datasets/..%2F..%2Fetc".into(),
            None,
            Vec::new(),
            400,
            "id",
        ),
        ("GET", "/v1/nothing".into(), None, Vec::new(), 404, ""),
        ("DELETE", "/v1/jobs".into(), None, Vec::new(), 405, ""),
    ]
}

async fn send(
    app: &TestApp,
    method: &str,
    path: &str,
    ct: Option<&str>,
    body: Vec<u8>,
) -> common::Reply {
    let method = Method::from_bytes(method.as_bytes()).unwrap();
    let mut req = app.client.request(method, format!("{}{path}", app.base));
    if let Some(ct) = ct {
        req = req.header("content-type", ct);
    }
    app.send(req.body(body)).await
}

#[tokio::test]
async fn a_table_of_bad_requests_gets_4xx_naming_the_field() {
    let app = TestApp::spawn().await;
    let cases = cases();
    assert!(cases.len() >= 30);
    let mut failures = Vec::new();
    for (method, path, ct, body, status, field) in cases {
        let r = send(&app, method, &path, ct, body).await;
        let shaped = ["code", "message", "field"]
            .iter()
            .all(|k| r.body["error"].get(k).is_some());
        if r.status.as_u16() != status || r.field() != field || !shaped {
            failures.push(format!(
                "{method} {path}: want {status} field '{field}', got {} {}",
                r.status, r.text
            ));
        }
    }
    // A part that is not a file occsim reads names the part.
    let r = app
        .upload(&[("flows", "flows.txt", b"frame,du,dv\n".to_vec())])
        .await;
    if r.status != StatusCode::UNPROCESSABLE_ENTITY || r.field() != "flows" {
        failures.push(format!("upload .txt: got {} {}", r.status, r.text));
    }
    // So does a second file of one kind, as every upload that is no dataset occsim reads: 422.
    let r = app
        .upload(&[
            (
                "a",
                "a.csv",
                b"frame,du,dv
"
                .to_vec(),
            ),
            (
                "b",
                "b.csv",
                b"frame,du,dv
"
                .to_vec(),
            ),
        ])
        .await;
    if r.status != StatusCode::UNPROCESSABLE_ENTITY || r.field() != "b" {
        failures.push(format!("upload two .csv: got {} {}", r.status, r.text));
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Random JSON, biased toward the values specs hold.
fn random_value(rng: &mut impl Rng, depth: u32) -> Value {
    match rng.gen_range(0..if depth > 2 { 6 } else { 8 }) {
        0 => Value::Null,
        1 => json!(rng.gen_bool(0.5)),
        2 => json!(rng.gen_range(-1e6..1e6)),
        3 => json!([-1, 0, 1, 2, 500, 1_000_000, u32::MAX as i64, i64::MAX][rng.gen_range(0..8)]),
        4 => json!(
            [
                "i2v",
                "v2v",
                "v2i",
                "",
                "analytic",
                "image",
                "array",
                "led",
                "camera.pitch",
                "\u{0}"
            ][rng.gen_range(0..10)]
        ),
        5 => json!(rng.gen_range(-1.0..1.0) * 10f64.powi(rng.gen_range(-300..300))),
        6 => Value::Array(
            (0..rng.gen_range(0..4))
                .map(|_| random_value(rng, depth + 1))
                .collect(),
        ),
        _ => {
            let keys = [
                "link",
                "speed_kmh",
                "frames",
                "seed",
                "distance_m",
                "file",
                "dataset",
                "camera",
                "width_px",
            ];
            Value::Object(
                (0..rng.gen_range(0..4))
                    .map(|_| {
                        (
                            keys[rng.gen_range(0..keys.len())].to_string(),
                            random_value(rng, depth + 1),
                        )
                    })
                    .collect(),
            )
        }
    }
}

/// Replaces, deletes or adds one field somewhere in `v`.
fn mutate(rng: &mut impl Rng, v: &mut Value) {
    match v {
        Value::Object(map) if !map.is_empty() && rng.gen_bool(0.7) => {
            let key = map.keys().nth(rng.gen_range(0..map.len())).unwrap().clone();
            match rng.gen_range(0..4) {
                0 => {
                    map.remove(&key);
                }
                1 => {
                    map.insert(key, random_value(rng, 0));
                }
                _ => mutate(rng, map.get_mut(&key).unwrap()),
            }
        }
        Value::Object(map) => {
            let keys = [
                "kind",
                "scenario",
                "vibration",
                "transmitter",
                "axes",
                "measured",
                "led_offset_m",
                "half_angle_deg",
                "junk",
            ];
            map.insert(
                keys[rng.gen_range(0..keys.len())].into(),
                random_value(rng, 0),
            );
        }
        Value::Array(items) if !items.is_empty() => {
            let i = rng.gen_range(0..items.len());
            mutate(rng, &mut items[i]);
        }
        other => *other = random_value(rng, 0),
    }
}

fn base_specs() -> Vec<Value> {
    vec![
        json!({"kind": "simulate", "scenario": {"link": "i2v", "speed_kmh": 30, "frames": 300, "seed": 1,
               "led_offset_m": [0.5, 0.2], "camera": {"focal_length_mm": 35, "width_px": 1024},
               "transmitter": {"type": "array", "rows": 32}}, "method": "analytic"}),
        json!({"kind": "sweep", "base": {"link": "v2v", "frames": 300}, "axes": {"speed_kmh": [20, 40], "link": ["i2v", "v2v"]}}),
        json!({"kind": "illumination", "camera": {"focal_length_mm": 35}, "led": {"diameter_mm": 5, "half_angle_deg": 26}, "distances_m": [10, 20]}),
        json!({"kind": "calibrate", "scenario": {"link": "v2v", "frames": 300}, "target": {"du_variance_px2": 0.02, "dv_variance_px2": 0.05}}),
    ]
}

/// Seeded random specs and queries: never a 5xx, every 4xx in the error shape. `OCCSIM_FUZZ_N`
/// raises the count (the CI run sends 1000).
#[tokio::test]
async fn random_specs_never_get_a_5xx() {
    let app = std::sync::Arc::new(
        TestApp::spawn_with(
            |a| {
                a.workers = Some(1);
                a.max_job_frames = 100_000;
            },
            None,
        )
        .await,
    );
    let n: usize = std::env::var("OCCSIM_FUZZ_N")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1000);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(20150101);
    let bases = base_specs();
    let mut requests = Vec::with_capacity(n);
    for i in 0..n {
        if i % 10 == 9 {
            // Random list queries.
            let params = [
                "status",
                "kind",
                "limit",
                "cursor",
                "sort",
                "order",
                "created_after",
                "kl_nats_min",
                "x",
            ];
            let values = [
                "queued",
                "simulate",
                "0",
                "5",
                "-1",
                "abc",
                "p_exceed_1px",
                "asc",
                "2026-01-01T00:00:00Z",
                "1e308",
                "%ZZ",
                "",
            ];
            let q: Vec<String> = (0..rng.gen_range(1..4))
                .map(|_| {
                    format!(
                        "{}={}",
                        params[rng.gen_range(0..params.len())],
                        values[rng.gen_range(0..values.len())]
                    )
                })
                .collect();
            requests.push((Method::GET, format!("/v1/jobs?{}", q.join("&")), None));
        } else {
            let mut spec = bases[rng.gen_range(0..bases.len())].clone();
            for _ in 0..rng.gen_range(1..4) {
                mutate(&mut rng, &mut spec);
            }
            requests.push((Method::POST, "/v1/jobs".to_string(), Some(spec)));
        }
    }
    let mut tasks = tokio::task::JoinSet::new();
    let mut failures = Vec::new();
    let mut statuses = std::collections::BTreeMap::<u16, usize>::new();
    for chunk in requests.chunks(16) {
        for (method, path, body) in chunk.iter().cloned() {
            let app = app.clone();
            tasks.spawn(async move {
                let r = app.request(method.clone(), &path, body.clone()).await;
                let shaped = r.status.is_success() || r.body["error"]["code"].is_string();
                let failure = (r.status.is_server_error() || !shaped).then(|| {
                    format!(
                        "{method} {path} {}: {} {}",
                        body.unwrap_or_default(),
                        r.status,
                        r.text
                    )
                });
                (r.status.as_u16(), failure)
            });
        }
        while let Some(outcome) = tasks.join_next().await {
            let (status, failure) = outcome.unwrap();
            *statuses.entry(status).or_default() += 1;
            failures.extend(failure);
        }
    }
    // The generator must reach both the accepting and the refusing paths to mean anything.
    for want in [200, 202, 400, 422] {
        assert!(statuses.contains_key(&want), "no {want} among {statuses:?}");
    }
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures.join("\n")
    );
}
