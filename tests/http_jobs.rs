//! The job service over a real socket: every built kind end to end, datasets, lists, cancel,
//! concurrency, back-pressure, auth, shutdown, metrics, docs and the OpenAPI document.

mod common;

use std::collections::HashSet;
use std::time::{Duration, Instant};

use common::{flows_csv, simulate_spec, TestApp};
use occsim::jobs::{execute, JobContext, LocalFiles};
use occsim::progress::Progress;
use reqwest::StatusCode;
use serde_json::{json, Value};

/// What `occsim run` computes for the same spec, as JSON text: the service must send the
/// same bytes (compared as text: parsing floats back is not exact without serde_json's
/// `float_roundtrip`).
fn computed_in_process(spec: &Value) -> String {
    let parsed = occsim::spec::parse_job(spec).unwrap();
    execute(
        &parsed,
        &JobContext {
            sources: &LocalFiles,
            progress: &Progress::new(),
        },
    )
    .unwrap()
    .to_string()
}

/// A sweep long enough to be caught running (it checks for cancel between points).
fn slow_sweep() -> Value {
    let seeds: Vec<u64> = (1..=4000).collect();
    json!({"kind": "sweep", "base": {"link": "v2v", "frames": 1000}, "axes": {"seed": seeds}})
}

async fn wait_status(app: &TestApp, id: &str, status: &str) {
    let deadline = Instant::now() + Duration::from_secs(30);
    while app.job(id).await.body["status"] != status {
        assert!(Instant::now() < deadline, "job {id} never became {status}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

#[tokio::test]
async fn every_built_kind_runs_to_the_result_occsim_run_gives() {
    let app = TestApp::spawn().await;
    let cam = json!({"focal_length_mm": 35, "pixel_pitch_um": 10, "width_px": 1024, "height_px": 512, "f_number": 16});
    let specs = [
        simulate_spec(1),
        json!({"kind": "sweep", "base": {"link": "v2v", "frames": 500, "seed": 1},
               "axes": {"speed_kmh": [20, 40], "link": ["i2v", "v2v"]}}),
        // One flow per point: its variances are null, and its stored points still read.
        json!({"kind": "sweep", "base": {"link": "v2v", "frames": 2}, "axes": {"seed": [1, 2]}}),
        json!({"kind": "illumination", "camera": cam, "led": {"diameter_mm": 5, "half_angle_deg": 26},
               "distances_m": [10, 20]}),
        json!({"kind": "calibrate", "scenario": {"link": "v2v", "frames": 500},
               "target": {"du_variance_px2": 0.02, "dv_variance_px2": 0.05}}),
    ];
    let mut ids = Vec::new();
    for spec in &specs {
        ids.push(app.submit_ok(spec).await);
    }
    for (spec, id) in specs.iter().zip(&ids) {
        let job = app.wait_done(id).await;
        assert_eq!(job["status"], "succeeded", "{job}");
        assert_eq!(job["kind"], spec["kind"]);
        assert_eq!(job["progress"], 1.0);
        assert_eq!(job["attempts"], 1);
        for t in ["created_at", "started_at", "finished_at"] {
            assert!(job[t].as_str().unwrap().ends_with('Z'), "{t}: {job}");
        }
        let result = app.result(id).await;
        assert_eq!(result.status, StatusCode::OK);
        assert_eq!(
            result.text,
            computed_in_process(spec),
            "kind {}",
            spec["kind"]
        );
    }
    // A sweep's stored points are its result's points, each with the run that computed it.
    for (sweep, count) in [(1, 4), (2, 2)] {
        let points = app.get(&format!("/v1/jobs/{}/points", ids[sweep])).await;
        assert_eq!(points.status, StatusCode::OK, "{}", points.text);
        let result_points = app.result(&ids[sweep]).await.body["points"].clone();
        assert_eq!(points.body["points_done"], count);
        for (stored, point) in points.body["points"]
            .as_array()
            .unwrap()
            .iter()
            .zip(result_points.as_array().unwrap())
        {
            let mut stored = stored.clone();
            let attempt = stored.as_object_mut().unwrap().remove("attempt");
            assert_eq!(attempt, Some(json!(1)));
            assert_eq!(&stored, point);
        }
    }
    let one_flow = app.result(&ids[2]).await.body;
    assert_eq!(
        one_flow["points"][0]["stats"]["du"]["variance_px2"],
        Value::Null
    );
    // Key figures of a simulate are copied out of its result.
    let job = app.job(&ids[0]).await.body;
    let result = app.result(&ids[0]).await.body;
    assert_eq!(
        job["figures"]["du_variance_px2"],
        result["stats"]["du"]["variance_px2"]
    );
    assert_eq!(job["figures"]["p_exceed_1px"], result["p_exceed_1px"]);
    assert_eq!(job["figures"]["kl_nats"], Value::Null);
}

/// An audit simulates its record many times: its cost counts against the frame limit.
#[tokio::test]
async fn an_audit_of_a_dataset_counts_its_simulations_against_the_frame_limit() {
    let app = TestApp::spawn_with(|a| a.max_job_frames = 100_000, None).await;
    let up = app.upload(&[("file", "flows.csv", flows_csv(499))]).await;
    let id = up.body["id"].as_str().unwrap().to_string();
    let spec = |nulls: u64| {
        json!({"kind": "audit", "scenario": {"link": "i2v", "seed": 1},
               "measured": {"dataset": id}, "null_simulations": nulls})
    };
    // 500 frames x (4 + 160) runs fit in 100 000; x (200 + 160) do not.
    assert_eq!(app.submit(&spec(4)).await.status, StatusCode::ACCEPTED);
    let big = app.submit(&spec(200)).await;
    assert_eq!(big.status, StatusCode::UNPROCESSABLE_ENTITY, "{}", big.text);
    assert_eq!(big.field(), "measured");
    assert!(big.text.contains("180000 frames"), "{}", big.text);
    // Frames it would track count as their record: 1000 frames x (4 + 160) runs.
    let frames = app.upload(&[("file", "f.npy", npy_u8(1000, 4, 4))]).await;
    assert_eq!(frames.status, StatusCode::CREATED, "{}", frames.text);
    let fid = frames.body["id"].as_str().unwrap();
    let tracked = app
        .submit(&json!({"kind": "audit", "scenario": {"link": "i2v"},
                        "measured": {"frames": {"dataset": fid}}, "null_simulations": 4}))
        .await;
    tracked.assert_unprocessable("measured.frames", "164000 frames");
    // So does a calibration to a measured series: 5000 frames x 24 fits.
    let long = app.upload(&[("file", "long.csv", flows_csv(4999))]).await;
    let lid = long.body["id"].as_str().unwrap();
    let calibrate = app
        .submit(&json!({"kind": "calibrate", "scenario": {"link": "i2v"},
                        "measured": {"dataset": lid}}))
        .await;
    calibrate.assert_unprocessable("measured", "120000 frames");
}

/// What a job would refuse at run time for its dataset's size is refused at submit, naming
/// the field: an audit's record too short for its statistics, frames too few to track, a roi
/// outside the frames.
#[tokio::test]
async fn a_dataset_too_small_for_its_job_is_refused_at_submit() {
    let app = TestApp::spawn().await;
    let short = app.upload(&[("file", "short.csv", flows_csv(100))]).await;
    let sid = short.body["id"].as_str().unwrap();
    let audit = app
        .submit(
            &json!({"kind": "audit", "scenario": {"link": "i2v"}, "measured": {"dataset": sid}}),
        )
        .await;
    audit.assert_unprocessable(
        "measured",
        "holds 100 flow pairs; an audit needs at least 256",
    );

    let one = app.upload(&[("file", "one.npy", npy_u8(1, 32, 32))]).await;
    let oid = one.body["id"].as_str().unwrap();
    let track = app
        .submit(&json!({"kind": "track", "frames": {"dataset": oid}}))
        .await;
    track.assert_unprocessable("frames", "tracking needs at least two");

    let frames = app.upload(&[("file", "f.npy", npy_u8(300, 32, 32))]).await;
    let fid = frames.body["id"].as_str().unwrap();
    let roi = json!({"x_px": 100, "y_px": 100, "width_px": 10, "height_px": 10});
    let outside = app
        .submit(&json!({"kind": "track", "frames": {"dataset": fid}, "roi": roi}))
        .await;
    outside.assert_unprocessable("roi", "frames are 32 x 32 px");
    let in_audit = app
        .submit(&json!({"kind": "audit", "scenario": {"link": "i2v"},
                        "measured": {"frames": {"dataset": fid}, "roi": roi}}))
        .await;
    assert_eq!(
        in_audit.status,
        StatusCode::UNPROCESSABLE_ENTITY,
        "{}",
        in_audit.text
    );
    assert_eq!(in_audit.field(), "measured.roi");
}

/// A stored flow series' length is known at submit, so the record's geometry over it is
/// checked there: a record that drives the camera into the light, one whose transmitter leaves
/// the image, or a `scenario.frames` that does not match are refused before the 202, naming
/// the field, with the message the job would have failed with.
#[tokio::test]
async fn an_audit_geometry_over_a_stored_records_length_is_refused_at_submit() {
    let app = TestApp::spawn().await;
    // 8 s of flows, where the scenario's own default is 5 s (5000 frames): what the spec
    // alone passes, the record's length does not.
    let upload = app.upload(&[("file", "long.csv", flows_csv(8000))]).await;
    let id = upload.body["id"].as_str().unwrap();
    let audit = |scenario: serde_json::Value| {
        json!({"kind": "audit", "scenario": scenario, "measured": {"dataset": id},
               "null_simulations": 4})
    };
    // 8 s at 30 km/h drives 66.7 m: from the default 60 m the camera reaches the light.
    let into = app.submit(&audit(json!({"link": "i2v"}))).await;
    into.assert_unprocessable("measured", "comes within");
    assert!(
        into.text.contains(&format!("dataset '{id}'")),
        "{}",
        into.text
    );
    assert!(into.text.contains("greater than"), "{}", into.text);
    // 3 m right of the axis from 80 m: on the image at 38 m (5 s), off it at 13 m (8 s).
    let leaves = app
        .submit(&audit(
            json!({"link": "i2v", "distance_m": 80, "led_offset_m": [3.0, 0.0]}),
        ))
        .await;
    leaves.assert_unprocessable("scenario.led_offset_m", "leaves the image");
    let frames = app
        .submit(&audit(
            json!({"link": "i2v", "distance_m": 80, "frames": 1000}),
        ))
        .await;
    frames.assert_unprocessable("scenario.frames", "8000 flow pairs");
    // The same record from 80 m on the axis queues.
    let fits = app
        .submit(&audit(json!({"link": "i2v", "distance_m": 80})))
        .await;
    assert_eq!(fits.status, StatusCode::ACCEPTED, "{}", fits.text);
}

/// A geometry that puts the light outside the image without any vibration is refused at
/// submit, for a scenario and for a sweep's point, instead of queueing a job that must fail.
#[tokio::test]
async fn a_transmitter_outside_the_image_is_refused_at_submit() {
    let app = TestApp::spawn().await;
    let simulate = app
        .submit(&json!({"kind": "simulate", "scenario": {"link": "i2v", "led_offset_m": [30, 0]}}))
        .await;
    simulate.assert_unprocessable("scenario.led_offset_m", "leaves the image at frame 0");
    // A client path under a field the kind does not have is refused as that unknown field.
    app.submit(&json!({"kind": "illumination", "note": {"file": "/etc/passwd"}}))
        .await
        .assert_unprocessable("note", "unknown field `note`");
    let sweep = app
        .submit(
            &json!({"kind": "sweep", "base": {"link": "i2v", "led_offset_m": [3, 0]},
                        "axes": {"distance_m": [100, 60]}}),
        )
        .await;
    sweep.assert_unprocessable("base.led_offset_m", "at point 1 (");
    let listed = app.get("/v1/jobs").await;
    assert_eq!(listed.body["items"], json!([]), "nothing was queued");
}

#[tokio::test]
async fn measured_flows_come_from_an_uploaded_dataset() {
    let app = TestApp::spawn().await;
    let up = app.upload(&[("file", "flows.csv", flows_csv(499))]).await;
    assert_eq!(up.status, StatusCode::CREATED, "{}", up.text);
    let id = up.body["id"].as_str().unwrap().to_string();
    assert_eq!(up.body["format"], "csv");
    assert_eq!(up.body["details"]["rows"], 499);
    assert_eq!(up.body["details"]["speed_kmh"], false);
    // A measured speed column is read on upload, and a bad speed is refused with its row.
    let with_speed = |bad_row: Option<usize>| -> Vec<u8> {
        let mut s = String::from("frame,du,dv,speed_kmh\n");
        for k in 0..300 {
            let kmh = if Some(k) == bad_row {
                -1.0
            } else {
                30.0 + 0.05 * k as f64
            };
            s.push_str(&format!("{k},{:.4},0.01,{kmh}\n", 0.1 * (k as f64).sin()));
        }
        s.into_bytes()
    };
    let sped = app.upload(&[("file", "sped.csv", with_speed(None))]).await;
    assert_eq!(sped.status, StatusCode::CREATED, "{}", sped.text);
    assert_eq!(sped.body["details"]["speed_kmh"], true);
    let bad = app
        .upload(&[("file", "bad.csv", with_speed(Some(7)))])
        .await;
    assert_eq!(bad.status, StatusCode::UNPROCESSABLE_ENTITY, "{}", bad.text);
    assert!(
        bad.text.contains("row 9: speed_kmh must be in (0, 300]"),
        "{}",
        bad.text
    );
    let meta = app.dataset(&id).await;
    assert_eq!(meta.status, StatusCode::OK);
    assert_eq!(meta.body["filename"], "flows.csv");
    // A flow series named where a peak curve is read is refused at submit, naming the field.
    let wrong = app
        .submit(&json!({"kind": "illumination_audit", "measured": {"dataset": id}}))
        .await;
    assert_eq!(
        wrong.status,
        StatusCode::UNPROCESSABLE_ENTITY,
        "{}",
        wrong.text
    );
    assert_eq!(wrong.field(), "measured");
    assert!(wrong.text.contains("holds a flow series"), "{}", wrong.text);

    let spec = json!({"kind": "simulate", "scenario": {"link": "v2v", "frames": 500, "seed": 2},
                      "measured": {"dataset": id}});
    let job_id = app.submit_ok(&spec).await;
    let job = app.wait_done(&job_id).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let result = app.result(&job_id).await;
    let kl = result.body["kl"]["kl_nats"].as_f64().unwrap();
    assert_eq!(job["figures"]["kl_nats"].as_f64(), Some(kl));

    // The same spec with the file given directly, as `occsim run` takes it.
    let file = app.dir.path().join("same.csv");
    std::fs::write(&file, flows_csv(499)).unwrap();
    let mut local = spec.clone();
    local["measured"] = json!({"file": file});
    assert!(
        result.text == computed_in_process(&local),
        "differs from occsim run"
    );

    // Photron pairs and .npy stacks are stored too; bad files are refused naming the part.
    let npy = npy_u8(2, 4, 4);
    let up = app.upload(&[("file", "frames.npy", npy)]).await;
    assert_eq!(up.status, StatusCode::CREATED, "{}", up.text);
    assert_eq!(up.body["details"]["shape"], json!([2, 4, 4]));
    // The upload is checked by the jobs' own reader: a short file is refused, naming it.
    let mut short = npy_u8(2, 4, 4);
    short.pop();
    let up = app.upload(&[("file", "frames.npy", short)]).await;
    assert_eq!(up.status, StatusCode::UNPROCESSABLE_ENTITY, "{}", up.text);
    assert!(up.text.contains("the .npy"), "{}", up.text);
    // A real Photron pair: the .cihx starts with a binary preamble before its XML.
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/photron");
    let read = |f: &str| std::fs::read(data.join(f)).unwrap();
    let up = app
        .upload(&[
            ("header", "ball_12bit.cihx", read("ball_12bit.cihx")),
            ("raw", "ball_12bit.mraw", read("ball_12bit.mraw")),
        ])
        .await;
    assert_eq!(up.status, StatusCode::CREATED, "{}", up.text);
    assert_eq!(up.body["format"], "photron");
    assert_eq!(up.body["details"]["storage_bits"], 12);
    // A header the reader cannot parse, or an .mraw shorter than a frame, is refused.
    let up = app
        .upload(&[
            ("header", "run.cihx", b"<cih></cih>".to_vec()),
            ("raw", "run.mraw", vec![0; 64]),
        ])
        .await;
    assert_eq!(up.status, StatusCode::UNPROCESSABLE_ENTITY, "{}", up.text);
    assert_eq!(up.field(), "file");
    let up = app
        .upload(&[
            ("header", "ball_12bit.cihx", read("ball_12bit.cihx")),
            ("raw", "ball_12bit.mraw", vec![0; 64]),
        ])
        .await;
    assert_eq!(up.status, StatusCode::UNPROCESSABLE_ENTITY, "{}", up.text);
    assert!(
        up.text.contains("ball_12bit.mraw: truncated"),
        "{}",
        up.text
    );
    // So is one that holds a frame but fewer than the header promises.
    let mut fewer = read("ball_12bit.mraw");
    fewer.truncate(fewer.len() / 2);
    let up = app
        .upload(&[
            ("header", "ball_12bit.cihx", read("ball_12bit.cihx")),
            ("raw", "ball_12bit.mraw", fewer),
        ])
        .await;
    assert_eq!(up.status, StatusCode::UNPROCESSABLE_ENTITY, "{}", up.text);
    assert!(
        up.text.contains("truncated: the header promises"),
        "{}",
        up.text
    );
    let bad = app
        .upload(&[("file", "flows.csv", b"a,b\n1,2\n".to_vec())])
        .await;
    assert_eq!(bad.status, StatusCode::UNPROCESSABLE_ENTITY, "{}", bad.text);
    assert_eq!(bad.field(), "file");

    assert_eq!(app.delete_dataset(&id).await.status, StatusCode::NO_CONTENT);
    assert_eq!(app.dataset(&id).await.status, StatusCode::NOT_FOUND);
    let gone = app.submit(&spec).await;
    assert_eq!(gone.status, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(gone.field(), "measured");
}

fn npy_u8(t: usize, h: usize, w: usize) -> Vec<u8> {
    let mut header =
        format!("{{'descr': '|u1', 'fortran_order': False, 'shape': ({t}, {h}, {w}), }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend((header.len() as u16).to_le_bytes());
    out.extend(header.as_bytes());
    out.extend(std::iter::repeat_n(7u8, t * h * w));
    out
}

#[tokio::test]
async fn datasets_are_listed_newest_first_filtered_and_paged() {
    let app = TestApp::spawn_with(|a| a.workers = Some(1), None).await;
    let mut csv_ids = Vec::new();
    for rows in [300, 310, 320] {
        let up = app.upload(&[("file", "flows.csv", flows_csv(rows))]).await;
        assert_eq!(up.status, StatusCode::CREATED, "{}", up.text);
        csv_ids.push(up.body["id"].as_str().unwrap().to_string());
        // Listed by when each was stored; a pause keeps their milliseconds apart.
        tokio::time::sleep(Duration::from_millis(3)).await;
    }
    let npy = app.upload(&[("file", "clip.npy", npy_u8(3, 8, 8))]).await;
    assert_eq!(npy.status, StatusCode::CREATED, "{}", npy.text);
    let npy_id = npy.body["id"].as_str().unwrap().to_string();
    let ids = |page: &Value| -> Vec<String> {
        page["items"]
            .as_array()
            .unwrap()
            .iter()
            .map(|d| d["id"].as_str().unwrap().to_string())
            .collect()
    };
    let all = app.get("/v1/datasets").await;
    assert_eq!(all.status, StatusCode::OK, "{}", all.text);
    let newest_first = [
        npy_id.clone(),
        csv_ids[2].clone(),
        csv_ids[1].clone(),
        csv_ids[0].clone(),
    ];
    assert_eq!(ids(&all.body), newest_first);
    assert!(all.body["next_cursor"].is_null());
    // What the upload check read is listed, and never the server's path.
    assert_eq!(all.body["items"][1]["details"]["rows"], 320);
    assert!(
        !all.text.contains(&app.dir.path().display().to_string()),
        "{}",
        all.text
    );

    let csv = app.get("/v1/datasets?format=csv").await;
    assert_eq!(ids(&csv.body), newest_first[1..]);
    let first = app.get("/v1/datasets?format=csv&limit=2").await;
    assert_eq!(ids(&first.body), newest_first[1..3]);
    let cursor = first.body["next_cursor"].as_str().unwrap().to_string();
    let second = app
        .get(&format!("/v1/datasets?format=csv&limit=2&cursor={cursor}"))
        .await;
    assert_eq!(ids(&second.body), newest_first[3..]);
    assert!(second.body["next_cursor"].is_null());

    // A deleted dataset leaves the list.
    assert_eq!(
        app.delete_dataset(&csv_ids[1]).await.status,
        StatusCode::NO_CONTENT
    );
    let after = app.get("/v1/datasets?format=csv").await;
    assert_eq!(ids(&after.body), [csv_ids[2].clone(), csv_ids[0].clone()]);

    // A dataset an unfinished job reads cannot be deleted: 409 with the count, until the job
    // is done. One worker, busy with a slow sweep, keeps the reading job queued.
    let reader = json!({"kind": "simulate", "scenario": {"link": "v2v", "frames": 300},
                        "measured": {"dataset": csv_ids[0]}});
    let slow = app.submit_ok(&slow_sweep()).await;
    wait_status(&app, &slow, "running").await;
    let queued = app.submit_ok(&reader).await;
    let busy = app.delete_dataset(&csv_ids[0]).await;
    assert_eq!(busy.status, StatusCode::CONFLICT, "{}", busy.text);
    assert!(
        busy.text.contains("is read by 1 queued or running job(s)"),
        "{}",
        busy.text
    );
    assert_eq!(app.dataset(&csv_ids[0]).await.status, StatusCode::OK);
    app.cancel(&queued).await;
    app.cancel(&slow).await;
    wait_status(&app, &queued, "cancelled").await;
    let freed = app.delete_dataset(&csv_ids[0]).await;
    assert_eq!(freed.status, StatusCode::NO_CONTENT, "{}", freed.text);
    let after = app.get("/v1/datasets?format=csv").await;
    assert_eq!(ids(&after.body), [csv_ids[2].clone()]);

    for (query, field) in [
        ("format=mp4", "format"),
        ("limit=0", "limit"),
        ("limit=1001", "limit"),
        ("cursor=nope", "cursor"),
        ("cursor=12_nope", "cursor"),
        ("status=queued", "status"),
        ("format=csv&format=npy", "format"),
    ] {
        let r = app.get(&format!("/v1/datasets?{query}")).await;
        assert_eq!(r.status, StatusCode::BAD_REQUEST, "{query}: {}", r.text);
        assert_eq!(r.body["error"]["field"], field, "{query}: {}", r.text);
    }
}

#[tokio::test]
async fn lists_filter_sort_and_page() {
    let app = TestApp::spawn().await;
    let mut simulate_ids = HashSet::new();
    for seed in 0..5 {
        simulate_ids.insert(app.submit_ok(&simulate_spec(seed)).await);
    }
    let illum = app
        .submit_ok(&json!({"kind": "illumination", "distances_m": [5, 10]}))
        .await;
    for id in simulate_ids.iter().chain([&illum]) {
        assert_eq!(app.wait_done(id).await["status"], "succeeded");
    }

    let page = app.list("kind=simulate&status=succeeded").await;
    assert_eq!(page.status, StatusCode::OK, "{}", page.text);
    let got: HashSet<String> = ids_of(&page.body);
    assert_eq!(got, simulate_ids);
    assert_eq!(
        ids_of(&app.list("kind=illumination").await.body),
        HashSet::from([illum.clone()])
    );
    assert!(ids_of(&app.list("status=queued").await.body).is_empty());

    // Pages of two, newest first, cover every job exactly once.
    let mut seen = Vec::new();
    let mut query = "limit=2".to_string();
    loop {
        let page = app.list(&query).await.body;
        seen.extend(
            page["items"]
                .as_array()
                .unwrap()
                .iter()
                .map(|j| j["id"].as_str().unwrap().to_string()),
        );
        match page["next_cursor"].as_str() {
            Some(c) => query = format!("limit=2&cursor={c}"),
            None => break,
        }
    }
    assert_eq!(seen.len(), 6);
    assert_eq!(seen.iter().collect::<HashSet<_>>().len(), 6);
    assert_eq!(seen[0], illum, "newest first");

    // Sorted by a key figure, ascending, paged; jobs without the figure are left out.
    let mut values = Vec::new();
    let mut query = "sort=du_variance_px2&limit=2".to_string();
    loop {
        let page = app.list(&query).await.body;
        values.extend(
            page["items"]
                .as_array()
                .unwrap()
                .iter()
                .map(|j| j["figures"]["du_variance_px2"].as_f64().unwrap()),
        );
        match page["next_cursor"].as_str() {
            Some(c) => query = format!("sort=du_variance_px2&limit=2&cursor={c}"),
            None => break,
        }
    }
    assert_eq!(values.len(), 5);
    assert!(values.windows(2).all(|w| w[0] <= w[1]), "{values:?}");
    let median = values[2];
    let low = app
        .list(&format!("du_variance_px2_max={median}"))
        .await
        .body;
    assert_eq!(low["items"].as_array().unwrap().len(), 3);

    // Created-time window.
    assert!(ids_of(&app.list("created_after=2999-01-01T00:00:00Z").await.body).is_empty());
    assert_eq!(
        ids_of(
            &app.list("created_after=2000-01-01T00:00:00Z&created_before=2999-01-01T00:00:00Z")
                .await
                .body
        )
        .len(),
        6
    );
}

fn ids_of(page: &Value) -> HashSet<String> {
    page["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_str().unwrap().to_string())
        .collect()
}

#[tokio::test]
async fn cancel_stops_running_and_queued_jobs() {
    let app = TestApp::spawn_with(|a| a.workers = Some(1), None).await;
    let running = app.submit_ok(&slow_sweep()).await;
    let queued = app.submit_ok(&simulate_spec(1)).await;
    wait_status(&app, &running, "running").await;

    let r = app.cancel(&queued).await;
    assert_eq!(r.status, StatusCode::ACCEPTED, "{}", r.text);
    assert_eq!(r.body["status"], "cancelled");

    let asked = Instant::now();
    let r = app.cancel(&running).await;
    assert_eq!(r.status, StatusCode::ACCEPTED);
    assert_eq!(r.body["cancel_requested"], true);
    let job = app.wait_done(&running).await;
    assert_eq!(job["status"], "cancelled", "{job}");
    assert!(
        asked.elapsed() < Duration::from_secs(3),
        "cancel took {:?}",
        asked.elapsed()
    );
    assert_eq!(app.result(&running).await.status, StatusCode::CONFLICT);

    // A finished job cannot be cancelled; an unknown one is not found.
    let done = app.submit_ok(&simulate_spec(2)).await;
    assert_eq!(app.wait_done(&done).await["status"], "succeeded");
    assert_eq!(app.cancel(&done).await.status, StatusCode::CONFLICT);
    let unknown = app.cancel(&"0".repeat(32)).await;
    assert_eq!(unknown.status, StatusCode::NOT_FOUND);
}

/// A job claimed while the pool is busy with another job's models is cancelled at once, not
/// when a pool thread frees up (before, it waited for the other sweep to finish).
#[tokio::test]
async fn a_claimed_job_waiting_for_the_pool_is_cancelled_at_once() {
    let app = TestApp::spawn_with(|a| a.workers = Some(2), None).await;
    let first = app.submit_ok(&slow_sweep()).await;
    wait_status(&app, &first, "running").await;
    let second = app.submit_ok(&slow_sweep()).await;
    wait_status(&app, &second, "running").await;
    let r = app.cancel(&second).await;
    assert_eq!(r.status, StatusCode::ACCEPTED, "{}", r.text);
    assert_eq!(app.wait_done(&second).await["status"], "cancelled");
    assert_eq!(app.job(&first).await.body["status"], "running");
    app.cancel(&first).await;
    assert_eq!(app.wait_done(&first).await["status"], "cancelled");
}

/// A running job is cancelled within a few progress intervals while another job runs on the
/// same pool. Before, a pool thread of the cancelled sweep, waiting on its own points, had
/// stolen a share of the other sweep's and the job stayed `running` until that sweep ended.
#[tokio::test]
async fn a_running_job_is_cancelled_at_once_beside_another() {
    let app = TestApp::spawn_with(
        |a| {
            a.workers = Some(2);
            a.max_job_frames = 100_000_000;
        },
        None,
    )
    .await;
    let seeds: Vec<u64> = (1..=3000).collect();
    let sweep = json!({"kind": "sweep", "base": {"link": "v2v", "frames": 20000},
                       "axes": {"seed": seeds}});
    let first = app.submit_ok(&sweep).await;
    wait_status(&app, &first, "running").await;
    let second = app.submit_ok(&sweep).await;
    wait_status(&app, &second, "running").await;
    tokio::time::sleep(Duration::from_secs(2)).await;
    let asked = Instant::now();
    let r = app.cancel(&first).await;
    assert_eq!(r.status, StatusCode::ACCEPTED, "{}", r.text);
    assert_eq!(app.wait_done(&first).await["status"], "cancelled");
    assert!(
        asked.elapsed() < Duration::from_secs(3),
        "cancel took {:?}",
        asked.elapsed()
    );
    assert_eq!(app.job(&second).await.body["status"], "running");
    app.cancel(&second).await;
    assert_eq!(app.wait_done(&second).await["status"], "cancelled");
}

#[tokio::test]
async fn concurrent_submissions_are_neither_lost_nor_duplicated() {
    let app = std::sync::Arc::new(TestApp::spawn().await);
    let mut tasks = tokio::task::JoinSet::new();
    for seed in 0..200 {
        let app = app.clone();
        tasks.spawn(async move { app.submit_ok(&simulate_spec(seed)).await });
    }
    let mut ids = HashSet::new();
    while let Some(id) = tasks.join_next().await {
        assert!(ids.insert(id.unwrap()), "duplicate id");
    }
    assert_eq!(ids.len(), 200);
    let listed = ids_of(&app.list("limit=1000").await.body);
    assert_eq!(listed, ids);
    for id in &ids {
        let job = app.wait_done(id).await;
        assert_eq!(job["status"], "succeeded");
        assert_eq!(job["attempts"], 1, "each job ran exactly once: {job}");
    }
}

#[tokio::test]
async fn a_full_queue_answers_429_with_retry_after() {
    let app = TestApp::spawn_with(
        |a| {
            a.workers = Some(1);
            a.max_queued = 2;
        },
        None,
    )
    .await;
    let running = app.submit_ok(&slow_sweep()).await;
    wait_status(&app, &running, "running").await;
    app.submit_ok(&simulate_spec(1)).await;
    app.submit_ok(&simulate_spec(2)).await;
    let full = app.submit(&simulate_spec(3)).await;
    assert_eq!(full.status, StatusCode::TOO_MANY_REQUESTS, "{}", full.text);
    assert!(full.headers.contains_key("retry-after"));
    assert_eq!(full.body["error"]["code"], "queue_full");
    app.cancel(&running).await;
}

#[tokio::test]
async fn a_token_guards_every_mutating_endpoint() {
    let app = TestApp::spawn_with(|_| {}, Some("s3cret")).await;
    let id = app.submit_ok(&simulate_spec(1)).await; // the helper sends the token
    let anonymous = reqwest::Client::new();
    let wrong = [
        anonymous
            .post(format!("{}/v1/jobs", app.base))
            .json(&simulate_spec(1)),
        anonymous.post(format!("{}/v1/jobs/{id}/cancel", app.base)),
        anonymous.delete(format!("{}/v1/datasets/{id}", app.base)),
        anonymous
            .post(format!("{}/v1/datasets", app.base))
            .bearer_auth("s3cret!"),
        anonymous
            .post(format!("{}/v1/jobs", app.base))
            .bearer_auth("s3cre")
            .json(&simulate_spec(1)),
    ];
    for req in wrong {
        let resp = req.send().await.unwrap();
        assert_eq!(resp.status(), StatusCode::UNAUTHORIZED);
        // RFC 6750: a 401 says which scheme it wants.
        assert_eq!(
            resp.headers()
                .get("www-authenticate")
                .and_then(|v| v.to_str().ok()),
            Some("Bearer")
        );
        let body: Value = resp.json().await.unwrap();
        assert_eq!(body["error"]["code"], "unauthorized");
    }
    // Reading needs no token.
    let read = anonymous
        .get(format!("{}/v1/jobs/{id}", app.base))
        .send()
        .await
        .unwrap();
    assert_eq!(read.status(), StatusCode::OK);
    // The scheme's case does not matter (RFC 9110); the token's does.
    for (header, status) in [
        ("bearer s3cret", StatusCode::ACCEPTED),
        ("BEARER s3cret", StatusCode::ACCEPTED),
        ("Bearer S3CRET", StatusCode::UNAUTHORIZED),
        ("Basic s3cret", StatusCode::UNAUTHORIZED),
        ("s3cret", StatusCode::UNAUTHORIZED),
    ] {
        let resp = anonymous
            .post(format!("{}/v1/jobs", app.base))
            .header("authorization", header)
            .json(&simulate_spec(1))
            .send()
            .await
            .unwrap();
        assert_eq!(resp.status(), status, "{header}");
    }
}

#[tokio::test]
async fn shutdown_requeues_running_jobs_and_a_restart_finishes_them() {
    let app = TestApp::spawn_with(
        |a| {
            a.workers = Some(1);
            a.shutdown_grace_s = 0.0;
        },
        None,
    )
    .await;
    let spec = json!({"kind": "sweep", "base": {"link": "v2v", "frames": 500}, "axes": {"seed": (1..=1500).collect::<Vec<u64>>()}});
    let id = app.submit_ok(&spec).await;
    wait_status(&app, &id, "running").await;
    let dir = app.shutdown().await;

    let app = TestApp::spawn_in(dir, |a| a.workers = Some(2), None).await;
    let job = app.wait_done(&id).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(
        job["attempts"], 1,
        "an orderly stop does not count as an attempt"
    );
    assert!(app.result(&id).await.text == computed_in_process(&spec));
}

#[tokio::test]
async fn a_restart_removes_upload_directories_no_dataset_names() {
    let dir = TestApp::spawn().await.shutdown().await;
    let datasets = dir.path().join("datasets");
    let now_ms = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_millis() as u64;
    let id_at = |ms: u64, tail: u64| format!("{ms:012x}{tail:020x}");
    let day_ago = now_ms - 86_400_000;
    let a_day_ago = std::time::SystemTime::now() - Duration::from_secs(86_400);
    // Each entry: its directory (or file), whether it is left as it was a day ago, kept.
    let make = |path: &std::path::Path, is_dir: bool, age_it: bool| {
        let file = if is_dir {
            std::fs::create_dir_all(path).unwrap();
            path.join("data.csv")
        } else {
            path.to_path_buf()
        };
        std::fs::write(&file, "frame,du,dv\n").unwrap();
        if age_it {
            std::fs::File::options()
                .write(true)
                .open(&file)
                .unwrap()
                .set_modified(a_day_ago)
                .unwrap();
            if is_dir {
                std::fs::File::open(path)
                    .unwrap()
                    .set_modified(a_day_ago)
                    .unwrap();
            }
        }
    };
    // What a kill -9 mid-upload leaves: a directory named as an id, with no dataset row.
    let orphan = datasets.join(id_at(day_ago, 1));
    make(&orphan, true, true);
    // An old id whose files changed just now: an upload another server is still writing.
    let writing = datasets.join(id_at(day_ago, 2));
    make(&writing, true, false);
    // A fresh id, not ours to judge yet.
    let young = datasets.join(id_at(now_ms, 3));
    make(&young, true, true);
    // Not named as one of our ids, or not a directory: not ours to remove.
    let upper = datasets.join(id_at(day_ago, 4).to_uppercase());
    make(&upper, true, true);
    let other = datasets.join("notes");
    make(&other, true, true);
    let file = datasets.join(id_at(day_ago, 5));
    make(&file, false, true);
    // A dataset a day old: its row names it.
    let kept_id = id_at(day_ago, 6);
    let kept = datasets.join(&kept_id);
    make(&kept, true, true);
    let store = occsim::store::Store::open(&dir.path().join("test.db"))
        .await
        .unwrap();
    let row = occsim::store::datasets::new_row(
        kept_id.clone(),
        "csv",
        "flows.csv".into(),
        12,
        kept.join("data.csv").display().to_string(),
        json!({"rows": 0}),
    );
    store.insert_dataset(&row).await.unwrap();
    drop(store);

    let app = TestApp::spawn_in(dir, |_| {}, None).await;
    assert!(!orphan.exists(), "the old orphan is removed");
    for (path, why) in [
        (&writing, "an upload still being written is kept"),
        (&young, "a fresh upload is kept"),
        (&upper, "a name new_id never writes is kept"),
        (&other, "a directory not named as an id is kept"),
        (&file, "a file is kept"),
        (&kept, "a dataset's directory is kept"),
    ] {
        assert!(path.exists(), "{why}: {}", path.display());
    }
    assert_eq!(app.dataset(&kept_id).await.status, StatusCode::OK);
}

/// Two databases in one folder share the default data directory (`datasets/`): the second
/// refuses to start, naming the directory, instead of taking the first one's uploads for its
/// own left-overs; with its own `--data-dir` it starts, and the first's uploads are intact.
#[tokio::test]
async fn a_second_database_never_takes_the_first_ones_uploads() {
    let app = TestApp::spawn().await;
    let up = app.upload(&[("file", "flows.csv", flows_csv(300))]).await;
    let id = up.body["id"].as_str().unwrap().to_string();
    let dir = app.shutdown().await;
    let serve_other = |data_dir: Option<std::path::PathBuf>| {
        let mut args = common::test_args(dir.path());
        args.db = dir.path().join("other.db");
        args.data_dir = data_dir;
        let config = occsim::config::Config::from_args(args, None).unwrap();
        async move {
            let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
            occsim::service::serve(listener, config, async {}).await
        }
    };
    let refused = serve_other(None).await.unwrap_err().to_string();
    assert!(
        refused.contains("holds the uploads of another database")
            && refused.contains("test.db")
            && refused.contains("give")
            && refused.contains("its own --data-dir"),
        "{refused}"
    );
    serve_other(Some(dir.path().join("other-datasets")))
        .await
        .expect("its own data directory");

    // A copy of the database has its id but another path: it starts, and removes nothing.
    let datasets = dir.path().join("datasets");
    let day_ago_ms = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_millis() as u64
        - 86_400_000;
    let orphan = datasets.join(format!("{day_ago_ms:012x}{:020x}", 7));
    std::fs::create_dir_all(&orphan).unwrap();
    let a_day_ago = std::time::SystemTime::now() - Duration::from_secs(86_400);
    let file = orphan.join("data.csv");
    std::fs::write(&file, "frame,du,dv\n").unwrap();
    for path in [&file, &orphan] {
        std::fs::File::open(path)
            .unwrap()
            .set_modified(a_day_ago)
            .unwrap();
    }
    for ext in ["", "-wal", "-shm"] {
        let from = dir.path().join(format!("test.db{ext}"));
        if from.exists() {
            std::fs::copy(&from, dir.path().join(format!("copy.db{ext}"))).unwrap();
        }
    }
    {
        let mut args = common::test_args(dir.path());
        args.db = dir.path().join("copy.db");
        let config = occsim::config::Config::from_args(args, None).unwrap();
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        occsim::service::serve(listener, config, async {})
            .await
            .expect("a copy starts");
    }
    assert!(orphan.exists(), "a copy of the database removes no upload");

    let app = TestApp::spawn_in(dir, |_| {}, None).await;
    assert!(
        !orphan.exists(),
        "the database itself removes its left-over"
    );
    assert_eq!(app.dataset(&id).await.status, StatusCode::OK);
    let job = app
        .submit_ok(&json!({"kind": "calibrate", "scenario": {"link": "i2v"},
                          "measured": {"dataset": id}}))
        .await;
    let done = app.wait_done(&job).await;
    assert_eq!(done["status"], "succeeded", "{done}");
}

#[tokio::test]
async fn metrics_count_jobs_by_status() {
    let app = TestApp::spawn().await;
    let id = app.submit_ok(&simulate_spec(1)).await;
    app.wait_done(&id).await;
    let m = app.get("/metrics").await;
    assert_eq!(m.status, StatusCode::OK);
    assert!(
        m.text.contains("occsim_jobs{status=\"succeeded\"} 1"),
        "{}",
        m.text
    );
    assert!(m.text.contains("occsim_queue_depth 0"));
    assert!(m.text.contains("occsim_job_duration_seconds_count 1"));
    let h = app.get("/healthz").await;
    assert_eq!(h.body["status"], "ok");
}

#[tokio::test]
async fn docs_render_from_local_assets_only() {
    let app = TestApp::spawn().await;
    let page = app.get("/docs/").await;
    assert_eq!(page.status, StatusCode::OK);
    assert!(page.text.contains("swagger-ui"), "{}", page.text);
    let init = app.get("/docs/swagger-initializer.js").await;
    assert_eq!(init.status, StatusCode::OK);
    assert!(init.text.contains("/openapi.json"), "{}", init.text);
    for (name, text) in [("index", &page.text), ("initializer", &init.text)] {
        for attr in ["src=\"", "href=\"", "url: \"", "url: '"] {
            for link in text.split(attr).skip(1) {
                let target = link.split(['"', '\'']).next().unwrap_or("");
                assert!(
                    !target.contains("//"),
                    "{name} references an external host: {target}"
                );
            }
        }
    }
    // Every asset the page names is served by the binary itself.
    for asset in [
        "swagger-ui.css",
        "swagger-ui-bundle.js",
        "swagger-ui-standalone-preset.js",
    ] {
        assert_eq!(
            app.get(&format!("/docs/{asset}")).await.status,
            StatusCode::OK,
            "{asset}"
        );
    }
    assert_eq!(
        app.get("/docs").await.status,
        StatusCode::OK,
        "redirect to /docs/ followed"
    );
}

#[tokio::test]
async fn served_openapi_matches_the_code_and_the_repo_copy() {
    let app = TestApp::spawn().await;
    let served = app.get("/openapi.json").await;
    assert_eq!(served.status, StatusCode::OK);
    let generated = occsim::http::openapi::document_json();
    let generated_value: Value = serde_json::from_str(&generated).unwrap();
    assert_eq!(served.body, generated_value);
    assert!(served.body["openapi"].as_str().unwrap().starts_with("3.1"));
    for path in [
        "/v1/jobs",
        "/v1/jobs/{id}",
        "/v1/jobs/{id}/result",
        "/v1/jobs/{id}/cancel",
        "/v1/datasets",
        "/v1/datasets/{id}",
        "/healthz",
        "/metrics",
    ] {
        assert!(
            served.body["paths"].get(path).is_some(),
            "{path} undocumented"
        );
    }
    let repo =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/openapi/openapi.json"))
            .unwrap_or_default();
    assert!(
        repo == generated,
        "openapi/openapi.json differs from the document the code generates; regenerate it with\n    \
         cargo run -- openapi > openapi/openapi.json"
    );
}
