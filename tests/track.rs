//! The `track` job end to end through the same `execute` the CLI runs.

use std::path::Path;

use occsim::jobs::{execute, JobContext, JobError, LocalFiles};
use occsim::measure::npy::write_npy;
use occsim::measure::render::spot_image;
use occsim::progress::Progress;
use occsim::spec::parse_job_str;
use serde_json::Value;

fn run(spec: &str) -> Result<Value, JobError> {
    let spec = parse_job_str(spec).map_err(JobError::Invalid)?;
    execute(
        &spec,
        &JobContext {
            sources: &LocalFiles,
            progress: &Progress::new(),
        },
    )
}

/// `got` is an invalid-spec error at `field` whose message says `says`.
fn refused(got: Result<Value, JobError>, field: &str, says: &str) {
    match got {
        Err(JobError::Invalid(e)) => assert!(e.field == field && e.message.contains(says), "{e}"),
        other => panic!("want an error at {field}, got {other:?}"),
    }
}

fn series(v: &Value, axis: &str) -> Vec<Option<f64>> {
    v["flows"][axis]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64())
        .collect()
}

#[test]
fn npy_spot_moving_right_and_up_is_tracked() {
    // The contract check's case: 32x32x20, a Gaussian-ish spot moving +0.3, -0.2 px/frame.
    let frames: Vec<Vec<u16>> = (0..20)
        .map(|k| {
            spot_image(
                32,
                32,
                14.0 + 0.3 * k as f64,
                17.0 - 0.2 * k as f64,
                2.0,
                1.2,
                220.0,
            )
            .iter()
            .map(|&p| (p + 20.0).round() as u16)
            .collect()
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.npy");
    std::fs::write(&path, write_npy(32, 32, 8, &frames)).unwrap();
    let v = run(&format!(
        r#"{{"kind":"track","frames":{{"file":"{}"}},"fps":1000.0}}"#,
        path.display()
    ))
    .unwrap();
    let (du, dv) = (series(&v, "du"), series(&v, "dv"));
    assert_eq!(du.len(), 19);
    for (u, w) in du.iter().zip(&dv) {
        assert!(
            (u.unwrap() - 0.3).abs() < 0.01 && (w.unwrap() + 0.2).abs() < 0.01,
            "{u:?} {w:?}"
        );
    }
    assert!((v["stats"]["du"]["mean_px"].as_f64().unwrap() - 0.3).abs() < 0.005);
    assert!(v["histogram"]["du"]["counts"].is_array());
}

#[test]
fn ball_12bit_falls_about_2_7_px_per_frame_in_its_roi() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/photron/ball_12bit.cihx");
    let v = run(&format!(
        r#"{{"kind":"track","frames":{{"file":"{}"}},"fps":30000.0,"roi":{{"x_px":96,"y_px":16,"width_px":160,"height_px":224}}}}"#,
        file.display()
    ))
    .unwrap();
    let dv = series(&v, "dv");
    assert_eq!(dv.len(), 14);
    // Independent check: the dark-pixel centroid (plain Python, < 1500 DN above the floor)
    // moves from row 108.08 to 145.13 over 14 pairs: 2.646 px/frame.
    let mean = v["stats"]["dv"]["mean_px"].as_f64().unwrap();
    assert!((mean - 2.646).abs() < 0.03, "{mean}");
    assert!(v["stats"]["du"]["mean_px"].as_f64().unwrap().abs() < 0.05);
}

/// Without `fps` a Photron record runs at its header's record rate; a scenario at another
/// rate or length is named in the warnings, and a file with no rate of its own says 1000 fps
/// was assumed.
#[test]
fn a_track_takes_the_files_frame_rate_and_warns_of_a_scenario_that_differs() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/photron/ball_12bit.cihx");
    let roi = r#""roi":{"x_px":96,"y_px":16,"width_px":160,"height_px":224}"#;
    let v = run(&format!(
        r#"{{"kind":"track","frames":{{"file":"{}"}},{roi},"scenario":{{"link":"i2v"}}}}"#,
        file.display()
    ))
    .unwrap();
    assert_eq!(v["fps"], 30000.0);
    let warnings = v["warnings"].to_string();
    assert!(
        warnings.contains("scenario.fps is 1000 but the frames run at 30000 fps"),
        "{warnings}"
    );
    assert!(warnings.contains("the file holds 15 frames"), "{warnings}");
    let told = run(&format!(
        r#"{{"kind":"track","frames":{{"file":"{}"}},{roi},"fps":1000}}"#,
        file.display()
    ))
    .unwrap();
    assert_eq!(told["fps"], 1000.0);
    assert!(
        told["warnings"]
            .to_string()
            .contains("recorded at 30000 fps"),
        "{}",
        told["warnings"]
    );

    let spot = |k: usize| -> Vec<u16> {
        spot_image(32, 32, 14.0 + 0.3 * k as f64, 17.0, 2.0, 1.2, 220.0)
            .iter()
            .map(|&p| (p + 20.0).round() as u16)
            .collect()
    };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.npy");
    std::fs::write(&path, write_npy(32, 32, 8, &[spot(0), spot(1), spot(2)])).unwrap();
    let v = run(&format!(
        r#"{{"kind":"track","frames":{{"file":"{}"}}}}"#,
        path.display()
    ))
    .unwrap();
    assert_eq!(v["fps"], 1000.0);
    assert!(
        v["warnings"].to_string().contains("1000 fps assumed"),
        "{}",
        v["warnings"]
    );
}

#[test]
fn bad_track_inputs_name_the_field() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/photron/ball_12bit.cihx");
    let outside = format!(
        r#"{{"kind":"track","frames":{{"file":"{}"}},"roi":{{"x_px":300,"y_px":0,"width_px":160,"height_px":20}}}}"#,
        file.display()
    );
    match run(&outside) {
        Err(JobError::Invalid(e)) => assert_eq!(e.field, "roi", "{e}"),
        other => panic!("{other:?}"),
    }
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty.npy");
    std::fs::write(&empty, write_npy(8, 8, 8, &[])).unwrap();
    let track_file = |path: &Path| {
        run(&format!(
            r#"{{"kind":"track","frames":{{"file":"{}"}}}}"#,
            path.display()
        ))
    };
    refused(track_file(&empty), "frames", "zero frames");
    // A path that is not there is said to be missing, whatever its name ends in.
    for missing in ["no_such_dir", "no_such_dir/", "frame_0001.png"] {
        refused(
            track_file(&dir.path().join(missing)),
            "frames",
            "no such file or directory",
        );
    }
    // A dark frame too large for phase correlation as a whole: refused, not allocated.
    let dark = dir.path().join("dark.npy");
    let (h, w) = (1024, 4200);
    std::fs::write(
        &dark,
        write_npy(w, h, 8, &[vec![0u16; h * w], vec![0u16; h * w]]),
    )
    .unwrap();
    refused(track_file(&dark), "roi", "4200 x 1024 px");
    match run(r#"{"kind":"track","fps":1000}"#) {
        Err(JobError::Invalid(e)) => assert_eq!(e.field, "frames"),
        other => panic!("{other:?}"),
    }
    // A bad chip is named by its place, counted in characters from 0.
    for (chips, says) in [
        ("10a", "chip 2 (counted from 0) is 'a'"),
        ("1é0", "chip 1 (counted from 0) is 'é'"),
    ] {
        refused(
            run(&format!(
                r#"{{"kind":"track","frames":{{"file":"x.npy"}},"blink":"{chips}"}}"#
            )),
            "blink",
            says,
        );
    }
}

#[test]
fn image_and_analytic_methods_agree() {
    // The paper's i2v case: the 32x32 array at 50 m, 30 km/h, 1000 fps.
    let base = r#""scenario":{"link":"i2v","speed_kmh":30,"frames":600,"seed":5,"distance_m":50},"include_flows":true"#;
    let a = run(&format!(
        r#"{{"kind":"simulate","method":"analytic",{base}}}"#
    ))
    .unwrap();
    let i = run(&format!(r#"{{"kind":"simulate","method":"image",{base}}}"#)).unwrap();
    for axis in ["du", "dv"] {
        let (ma, mi) = (
            a["stats"][axis]["mean_px"].as_f64().unwrap(),
            i["stats"][axis]["mean_px"].as_f64().unwrap(),
        );
        let (va, vi) = (
            a["stats"][axis]["variance_px2"].as_f64().unwrap(),
            i["stats"][axis]["variance_px2"].as_f64().unwrap(),
        );
        assert!((ma - mi).abs() <= 0.02, "{axis} means {ma} vs {mi}");
        assert!(
            (vi / va - 1.0).abs() <= 0.10,
            "{axis} variances {va} vs {vi}"
        );
        // Pair by pair, not only in distribution: a mirrored axis or a shifted pair would keep
        // the moments and fail here.
        let flows = |r: &Value| -> Vec<f64> {
            r["flows"][axis]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        };
        let (fa, fi) = (flows(&a), flows(&i));
        assert_eq!(fa.len(), fi.len());
        let n = fa.len() as f64;
        let rms = (fa
            .iter()
            .zip(&fi)
            .map(|(x, y)| (x - y).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / n;
        let (mx, my) = (mean(&fa), mean(&fi));
        let cov: f64 = fa.iter().zip(&fi).map(|(x, y)| (x - mx) * (y - my)).sum();
        let corr = cov / (va * vi).sqrt() / n;
        assert!(rms < 0.05, "{axis}: rms difference {rms} px");
        assert!(corr > 0.95, "{axis}: correlation {corr}");
    }
}

/// Frames of `scenario` rendered in full (the camera is small, so the frames are too), as an
/// 8-bit .npy in `dir`.
fn rendered_npy(dir: &Path, scenario: &Value) -> std::path::PathBuf {
    rendered_npy_with(
        dir,
        scenario,
        &occsim::measure::render::RenderOptions::default(),
    )
}

/// [`rendered_npy`] with other render options (a blink sequence).
fn rendered_npy_with(
    dir: &Path,
    scenario: &Value,
    options: &occsim::measure::render::RenderOptions,
) -> std::path::PathBuf {
    rendered_npy_dark_in(dir, scenario, options, 0..0)
}

/// [`rendered_npy_with`], with the frames in `dark` black (an occlusion).
fn rendered_npy_dark_in(
    dir: &Path,
    scenario: &Value,
    options: &occsim::measure::render::RenderOptions,
    dark: std::ops::Range<usize>,
) -> std::path::PathBuf {
    use occsim::measure::render::{render_frame, Roi};
    let s = occsim::spec::scenario::parse_scenario(scenario, "scenario").unwrap();
    let vib = s
        .vibration
        .sample(s.seed, s.frames as usize, s.fps, s.speed_mps());
    let poses = occsim::physics::motion::poses(&s, &vib);
    let (w, h) = (s.camera.width_px as usize, s.camera.height_px as usize);
    let roi = Roi {
        x_px: 0,
        y_px: 0,
        width_px: w,
        height_px: h,
    };
    let mut buf = Vec::new();
    let frames: Vec<Vec<u16>> = poses
        .iter()
        .enumerate()
        .map(|(k, pose)| {
            render_frame(&s, options, pose, k, roi, &mut buf);
            if dark.contains(&k) {
                buf.iter_mut().for_each(|p| *p = 0);
            }
            buf.clone()
        })
        .collect();
    let path = dir.join("frames.npy");
    std::fs::write(&path, write_npy(w, h, 8, &frames)).unwrap();
    path
}

#[test]
fn an_audit_of_frames_equals_the_audit_of_their_tracked_flows() {
    let scenario = serde_json::json!({"link": "i2v", "frames": 2000, "seed": 5,
        "camera": {"width_px": 96, "height_px": 96}});
    let dir = tempfile::tempdir().unwrap();
    let npy = rendered_npy(dir.path(), &scenario);

    // The same frames tracked by the `track` job, written as the flow CSV an audit reads.
    let tracked = run(&format!(
        r#"{{"kind":"track","frames":{{"file":"{}"}},"fps":1000.0}}"#,
        npy.display()
    ))
    .unwrap();
    let (du, dv) = (series(&tracked, "du"), series(&tracked, "dv"));
    let mut csv = String::from("frame,du,dv\n");
    for (k, (a, b)) in du.iter().zip(&dv).enumerate() {
        csv += &format!("{k},{},{}\n", a.unwrap(), b.unwrap());
    }
    let csv_path = dir.path().join("flows.csv");
    std::fs::write(&csv_path, csv).unwrap();

    let audit = |measured: Value| {
        let spec = serde_json::json!({"kind": "audit", "scenario": scenario, "measured": measured});
        run(&spec.to_string()).unwrap()
    };
    let from_flows = audit(serde_json::json!({"file": csv_path}));
    let mut from_frames = audit(serde_json::json!({"frames": {"file": npy}}));
    let how = from_frames
        .as_object_mut()
        .unwrap()
        .remove("tracked")
        .unwrap();
    assert_eq!(how["frames"], 2000, "{how}");
    assert_eq!(how["width_px"], 96, "{how}");
    assert_eq!(
        from_frames, from_flows,
        "tracking inside the audit changed its input"
    );
}

#[test]
fn an_audit_of_frames_names_bad_fields_under_measured() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = serde_json::json!({"link": "i2v", "frames": 50, "seed": 5,
        "camera": {"width_px": 96, "height_px": 96}});
    let npy = rendered_npy(dir.path(), &scenario);
    for (measured, field) in [
        (
            serde_json::json!({"frames": {"file": npy}, "scenario": {"link": "i2v"}}),
            "measured.scenario",
        ),
        (
            serde_json::json!({"frames": {"file": npy}, "roi": {"x_px": 0, "y_px": 0, "width_px": 2, "height_px": 8}}),
            "measured.roi",
        ),
        (
            serde_json::json!({"frames": {"file": "/nonexistent.npy"}}),
            "measured.frames",
        ),
        (
            serde_json::json!({"frames": {"file": npy}, "blink": "10x"}),
            "measured.blink",
        ),
    ] {
        let spec = serde_json::json!({"kind": "audit", "scenario": scenario, "measured": measured});
        match run(&spec.to_string()) {
            Err(JobError::Invalid(e)) => assert_eq!(e.field, field, "{e}"),
            other => panic!("want an invalid-spec error at {field}, got {other:?}"),
        }
    }
}

/// A 50 mm LED on a 96 x 96 px camera: a small image to render blinking records of.
fn led_on_a_small_camera(link: &str, frames: u32, seed: u64) -> Value {
    serde_json::json!({"link": link, "frames": frames, "seed": seed,
        "camera": {"width_px": 96, "height_px": 96},
        "transmitter": {"type": "led", "diameter_mm": 50}})
}

/// Render options sending Barker 11 from its chip `start` (a record that starts inside the
/// code when start > 0).
fn barker_11_from_chip(start: usize) -> occsim::measure::render::RenderOptions {
    use occsim::measure::render::BARKER_11;
    occsim::measure::render::RenderOptions {
        blink: Some((0..11).map(|i| BARKER_11[(i + start) % 11]).collect()),
        ..Default::default()
    }
}

#[test]
fn a_blinking_transmitter_is_audited_across_its_off_frames() {
    // The transmitter sends Barker 11 (lit in 5 frames of 11): the runs of off frames are
    // bridged by correlating the lit frames around them, and the audit reports every
    // simulation alike, so the record is audited whole.
    let scenario = led_on_a_small_camera("i2v", 2000, 5);
    let dir = tempfile::tempdir().unwrap();
    let options = barker_11_from_chip(0);
    let npy = rendered_npy_with(dir.path(), &scenario, &options);
    let chips = "11100010010";
    let tracked = run(&format!(
        r#"{{"kind":"track","frames":{{"file":"{}"}},"fps":1000.0,"blink":"{chips}","threshold":30}}"#,
        npy.display()
    ))
    .unwrap();
    // The bridges carry the analytic displacement over their pairs.
    let analytic = run(
        &serde_json::json!({"kind": "simulate", "scenario": scenario,
        "include_flows": true})
        .to_string(),
    )
    .unwrap();
    let truth = |axis: &str| -> Vec<f64> {
        analytic["flows"][axis]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let (tu, tv) = (truth("du"), truth("dv"));
    let bridged = tracked["bridged"].as_array().unwrap();
    assert!(bridged.len() > 400, "{} bridges", bridged.len());
    let mut worst: f64 = 0.0;
    for b in bridged {
        let (first, n) = (
            b["first_pair"].as_u64().unwrap() as usize,
            b["pairs"].as_u64().unwrap() as usize,
        );
        let want_u: f64 = tu[first..first + n].iter().sum();
        let want_v: f64 = tv[first..first + n].iter().sum();
        worst = worst
            .max((b["du_px"].as_f64().unwrap() - want_u).abs())
            .max((b["dv_px"].as_f64().unwrap() - want_v).abs());
    }
    assert!(
        worst < 0.2,
        "a bridge is {worst} px off the analytic displacement"
    );
    // The pairs a bridge spans have no estimate of their own: JSON null, on both axes.
    let (du, dv) = (series(&tracked, "du"), series(&tracked, "dv"));
    for b in bridged {
        let (first, n) = (
            b["first_pair"].as_u64().unwrap() as usize,
            b["pairs"].as_u64().unwrap() as usize,
        );
        assert!(
            du[first..first + n].iter().all(Option::is_none)
                && dv[first..first + n].iter().all(Option::is_none),
            "pairs {first}..{} hold estimates",
            first + n
        );
    }
    let estimated = du.iter().filter(|x| x.is_some()).count();
    assert!(
        estimated > 0 && estimated < du.len(),
        "{estimated} of {}",
        du.len()
    );

    // The audit takes the record's length from the frames (the last two pairs follow the last
    // lit frame, 1997, and are left out).
    let mut nominal = scenario.clone();
    nominal.as_object_mut().unwrap().remove("frames");
    let spec = serde_json::json!({"kind": "audit", "scenario": nominal,
        "measured": {"frames": {"file": npy}, "blink": chips, "threshold": 30}});
    let audit = run(&spec.to_string()).unwrap();
    let bridged_pairs: u64 = bridged.iter().map(|b| b["pairs"].as_u64().unwrap()).sum();
    assert_eq!(audit["tracked"]["bridged_pairs"], bridged_pairs);
    assert!(
        audit["tracked"]["warnings"][0]
            .as_str()
            .unwrap()
            .starts_with("the last 2 frame pairs follow the last lit frame (1997)"),
        "{}",
        audit["tracked"]
    );
    // Clean data, bridged like every simulation: nothing to claim.
    assert_eq!(audit["verdict"], "consistent", "{audit}");

    // A 20 Hz yaw mode the nominal scenario does not have, in the same blinking record.
    let mut modes = analytic["scenario"]["vibration"]["camera"]["yaw"]["modes"].clone();
    modes
        .as_array_mut()
        .unwrap()
        .push(serde_json::json!({"freq_hz": 20.0, "amplitude_mrad": 0.3}));
    let mut shaken = scenario.clone();
    shaken["vibration"] = serde_json::json!({"camera": {"yaw": {"modes": modes}}});
    let npy = rendered_npy_with(dir.path(), &shaken, &options);
    let spec = serde_json::json!({"kind": "audit", "scenario": nominal,
        "measured": {"frames": {"file": npy}, "blink": chips, "threshold": 30}});
    let audit = run(&spec.to_string()).unwrap();
    let top = &audit["findings"][0];
    assert_eq!(top["effect"], "vibration_mode", "{}", audit["findings"]);
    assert_eq!(top["params"]["axis"], "u");
    let f = top["params"]["freq_hz"].as_f64().unwrap();
    assert!((f - 20.0).abs() < 0.2, "{f} Hz");
    // 0.3 mrad of yaw is 1.05 px of image amplitude at f = 3500 px.
    let a = top["params"]["amplitude_px"].as_f64().unwrap();
    assert!((a / 1.05 - 1.0).abs() < 0.3, "{a} px");

    // A record that starts inside the code (its first three frames dark): audited from the
    // first lit frame, where the camera is 3 frames nearer.
    let npy = rendered_npy_with(dir.path(), &scenario, &barker_11_from_chip(3));
    let spec = serde_json::json!({"kind": "audit", "scenario": nominal,
        "measured": {"frames": {"file": npy}, "blink": "00010010111", "threshold": 30}});
    let audit = run(&spec.to_string()).unwrap();
    let warnings = audit["tracked"]["warnings"].to_string();
    assert!(
        warnings.contains("the first 3 frames are unlit"),
        "{warnings}"
    );
    assert_eq!(audit["tracked"]["first_audited_frame"], 3);
    let at_start_m = analytic["scenario"]["distance_m"].as_f64().unwrap();
    let speed_mps = analytic["scenario"]["speed_kmh"].as_f64().unwrap() / 3.6;
    let moved_m = at_start_m - audit["tracked"]["distance_m"].as_f64().unwrap();
    assert!(
        (moved_m - speed_mps * 0.003).abs() < 1e-9,
        "moved {moved_m} m"
    );
    assert_eq!(audit["verdict"], "consistent", "{audit}");
}

#[test]
fn a_blinking_record_longer_than_its_nominal_approach_is_refused_naming_the_distance() {
    // 6 s rendered from 60 m at 30 km/h, audited against a nominal 50 m: the spec alone (5 s)
    // stops short of the light, the record (to its last lit frame, 5998) does not.
    let scenario = led_on_a_small_camera("i2v", 6000, 9);
    let dir = tempfile::tempdir().unwrap();
    let npy = rendered_npy_with(dir.path(), &scenario, &barker_11_from_chip(3));
    let spec = serde_json::json!({"kind": "audit",
        "scenario": {"link": "i2v", "distance_m": 50.0,
                     "camera": {"width_px": 96, "height_px": 96},
                     "transmitter": {"type": "led", "diameter_mm": 50}},
        "measured": {"frames": {"file": npy}, "blink": "00010010111", "threshold": 30}});
    // 5999 frames from frame 0 drive 49.99 m: the light must be over 50.99 m away.
    refused(run(&spec.to_string()), "measured", "greater than 51.0");
}

#[test]
fn a_blinking_record_that_starts_unlit_on_a_v2v_link_keeps_its_spacing() {
    // v2v: both cars drive at one speed, so the spacing at the first lit frame is the spec's.
    let scenario = led_on_a_small_camera("v2v", 1000, 8);
    let dir = tempfile::tempdir().unwrap();
    let options = barker_11_from_chip(3);
    let npy = rendered_npy_with(dir.path(), &scenario, &options);
    let mut nominal = scenario.clone();
    nominal.as_object_mut().unwrap().remove("frames");
    let spec = serde_json::json!({"kind": "audit", "scenario": nominal,
        "measured": {"frames": {"file": npy}, "blink": "00010010111", "threshold": 30}});
    let audit = run(&spec.to_string()).unwrap();
    let tracked = &audit["tracked"];
    assert_eq!(tracked["first_audited_frame"], 3, "{tracked}");
    let spacing_m = occsim::spec::scenario::parse_scenario(&nominal, "scenario")
        .unwrap()
        .distance_m;
    assert_eq!(tracked["distance_m"].as_f64().unwrap(), spacing_m);
    assert!(
        tracked["warnings"]
            .to_string()
            .contains("the link keeps it"),
        "{tracked}"
    );

    // An occlusion of frames 500-519 cannot be bridged: the error counts frames as the file
    // does (the last lit frame before it is 498), not from the first audited frame.
    let npy = rendered_npy_dark_in(dir.path(), &scenario, &options, 500..520);
    let spec = serde_json::json!({"kind": "audit", "scenario": nominal,
        "measured": {"frames": {"file": npy}, "blink": "00010010111", "threshold": 30}});
    refused(
        run(&spec.to_string()),
        "measured.frames",
        "pair 498, frames 498 and 499",
    );
}

/// What is measured does not depend on the scenario it is compared with: a still scenario
/// neither narrows the search nor changes the flows, and the mismatch is said.
#[test]
fn the_scenario_compared_with_never_changes_the_tracked_flows() {
    let frames = r#"{"file": "tests/data/photron/ball_12bit.cihx"}"#;
    let alone = run(&format!(r#"{{"kind": "track", "frames": {frames}}}"#)).unwrap();
    let still = run(&format!(
        r#"{{"kind": "track", "frames": {frames},
            "scenario": {{"link": "v2i", "fps": 30000, "frames": 15, "vibration": {{}}}}}}"#
    ))
    .unwrap();
    assert_eq!(alone["roi"], still["roi"]);
    assert_eq!(series(&alone, "du"), series(&still, "du"));
    assert_eq!(series(&alone, "dv"), series(&still, "dv"));
    let warnings = still["warnings"].to_string();
    assert!(
        warnings.contains("the tracked flows reach 2.6"),
        "{warnings}"
    );
    assert!(
        warnings.contains("the scenario's at most 0.0"),
        "{warnings}"
    );
}

/// A folder of frames is read in name order with numbers as numbers: frame_2 before frame_10
/// (a plain text sort would put frame_10 second and turn the steady motion into jumps).
#[test]
fn a_folder_of_unpadded_frames_is_tracked_in_numeric_order() {
    let dir = tempfile::tempdir().unwrap();
    for k in 0..12 {
        let img: Vec<u16> = spot_image(32, 32, 12.0 + 0.4 * k as f64, 15.0, 2.0, 1.2, 200.0)
            .iter()
            .map(|&p| (p + 10.0).round() as u16)
            .collect();
        let pgm = occsim::measure::images::encode_pgm(32, 32, 255, &img);
        std::fs::write(dir.path().join(format!("frame_{}.pgm", k + 1)), pgm).unwrap();
    }
    let v = run(&format!(
        r#"{{"kind":"track","frames":{{"file":"{}"}},"fps":1000}}"#,
        dir.path().display()
    ))
    .unwrap();
    let du = series(&v, "du");
    assert_eq!(du.len(), 11);
    for u in &du {
        assert!((u.unwrap() - 0.4).abs() < 0.02, "{du:?}");
    }
}
