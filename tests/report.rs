//! Figures of every job kind parse as SVG and carry their labelled axes and key numbers; the
//! pages and CSV; shards merged equal one run; design answers match hand calculations.

use occsim::jobs::shard::{merge, run_shard, Shard};
use occsim::jobs::{execute, JobContext, LocalFiles};
use occsim::progress::Progress;
use occsim::report::{figure, figure_names, figures, sweep_csv};
use occsim::spec::{parse_job, JobSpec};
use serde_json::{json, Value};

fn run(spec: Value) -> Value {
    let progress = Progress::new();
    let ctx = JobContext {
        sources: &LocalFiles,
        progress: &progress,
    };
    execute(&parse_job(&spec).expect("valid spec"), &ctx).expect("job runs")
}

/// Parses the SVG and returns the text of all its `<text>` elements, joined by spaces with
/// runs of whitespace collapsed, so a long note wrapped onto lines reads as one.
fn svg_text(svg: &str) -> String {
    let doc = roxmltree::Document::parse(svg).expect("figure parses as XML");
    assert_eq!(doc.root_element().tag_name().name(), "svg");
    doc.descendants()
        .filter(|n| n.tag_name().name() == "text")
        .map(|n| n.text().unwrap_or(""))
        .collect::<Vec<_>>()
        .join(" ")
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
}

fn texts(kind: &str, result: &Value) -> Vec<(String, String)> {
    figures(kind, result)
        .into_iter()
        .map(|f| (f.name, svg_text(&f.svg)))
        .collect()
}

fn has(text: &str, needles: &[&str]) {
    for n in needles {
        assert!(text.contains(n), "missing {n:?} in:\n{text}");
    }
}

fn sci(x: f64) -> String {
    format!("{x:.2e}")
}

#[test]
fn simulate_figures_show_the_joint_density_cross_sections_and_variances() {
    let r = run(json!({"kind": "simulate", "include_flows": true,
        "scenario": {"link": "v2v", "frames": 2000}}));
    let t = texts("simulate", &r);
    let names: Vec<&str> = t.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["joint_density", "flow_series"]);
    let var_du = r["stats"]["du"]["variance_px2"].as_f64().unwrap();
    let var_dv = r["stats"]["dv"]["variance_px2"].as_f64().unwrap();
    has(
        &t[0].1,
        &[
            "Joint density of per-frame motion (du, dv): v2v, 30 km/h",
            "du (px/frame)",
            "dv (px/frame)",
            "density (1/px)",
            "joint density (1/px²)",
            "1999 pairs on 0.1 px bins",
            &format!("du cross-section: var = {} px²", sci(var_du)),
            &format!("dv cross-section: var = {} px²", sci(var_dv)),
        ],
    );
    has(
        &t[1].1,
        &["frame pair k", "flow (px/frame)", "1999 frame pairs"],
    );
}

#[test]
fn track_figures_come_from_the_flows_and_skip_missing_estimates() {
    let r = json!({"kind": "track", "flows": {
        "du": [0.1, null, -0.2, 0.05, 0.3], "dv": [0.0, 0.1, null, -0.1, 0.2]},
        "stats": {"du": {"variance_px2": 0.04}, "dv": {"variance_px2": 0.015}}});
    let t = texts("track", &r);
    assert_eq!(t.len(), 2);
    has(
        &t[0].1,
        &["3 pairs on 0.1 px bins", "var du = 4.00e-2 px²", "(track)"],
    );
    has(&t[1].1, &["2 missing estimates (null) not drawn"]);
}

#[test]
fn sweep_figures_draw_one_line_per_link_against_speed() {
    let r = run(
        json!({"kind": "sweep", "base": {"link": "i2v", "frames": 300},
        "axes": {"speed_kmh": [20, 60, 100], "link": ["i2v", "v2i", "v2v"]}}),
    );
    let t = texts("sweep", &r);
    let names: Vec<&str> = t.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["variance", "exceedance", "mean"]);
    for (_, text) in &t {
        has(
            text,
            &[
                "speed_kmh (km/h)",
                "i2v",
                "v2i",
                "v2v",
                "9 points over speed_kmh (3 values) x link (3 values)",
            ],
        );
    }
    has(&t[0].1, &["du variance (px²)", "dv variance (px²)"]);
    has(&t[1].1, &["P(|du| >= 1 px or |dv| >= 1 px)", "10 %"]);
    let csv = sweep_csv(&r);
    assert_eq!(csv.lines().count(), 1 + 9);
    assert!(csv.starts_with("index,speed_kmh,link,pairs,"));
    assert!(!t[0].1.contains("not drawn on the log scale"));
    // On-axis v2v without vibration has no motion at all: the log scale says what it leaves out.
    let r = run(
        json!({"kind": "sweep", "base": {"link": "v2v", "frames": 300},
        "axes": {"speed_kmh": [20, 60], "vibration": [{}, {"camera": null, "transmitter": null}]}}),
    );
    let t = texts("sweep", &r);
    assert_eq!(t[0].0, "variance");
    has(
        &t[0].1,
        &["2 point(s) with du variance (px²) = 0 are not drawn on the log scale"],
    );
}

#[test]
fn illumination_figures_mark_the_crossover() {
    let r = run(json!({"kind": "illumination", "distances_m": [1, 5, 10, 15, 16, 20, 30]}));
    let t = texts("illumination", &r);
    assert_eq!(t.len(), 2);
    has(
        &t[0].1,
        &[
            "distance d (m)",
            "brightest pixel / near-field plateau",
            "S_I = 1 at 15.51 m",
            "Lambertian order m = 6.496",
            "LED 5 mm",
        ],
    );
    has(&t[1].1, &["projected LED area S_I (px)", "one pixel"]);
    assert!(!t[0].1.contains("extended"));
    // With the extended pixel model the figure draws it and says its options.
    let r = run(
        json!({"kind": "illumination", "distances_m": [1, 5, 10, 15, 16, 20, 30],
        "pixel_model": {"fill_factor": 0.5, "blur_px_at_1m": 2}}),
    );
    let t = texts("illumination", &r);
    has(
        &t[0].1,
        &[
            "extended pixel model: mean over spot positions",
            "extended pixel model: mean ± sd",
            "extended pixel model: spot at a random sub-pixel position, fill factor 0.5, blur (px at 1 m) 2",
        ],
    );
}

#[test]
fn illumination_audit_figures_add_measured_points_and_the_extended_model() {
    let rows = |k: f64| -> Value {
        (1..=30)
            .map(|d| {
                let d = d as f64;
                let s = (15.51f64 / d).powi(2);
                json!({"distance_m": d, "projected_area_px": s, "normalized_peak": (k * s).min(1.0)})
            })
            .collect()
    };
    let r = json!({"kind": "illumination_audit", "verdict": "discrepant", "crossover_distance_m": 15.51,
        "findings": [{"effect": "pixel_straddle", "confidence": 0.9, "params": {}, "evidence": "scatter beyond 15 m"}],
        "rows": rows(1.0), "extended_rows": rows(0.6),
        "measured": [{"distance_m": 5, "peak": 200}, {"distance_m": 10, "peak": 210}, {"distance_m": 20, "peak": 90}]});
    let t = texts("illumination_audit", &r);
    has(
        &t[0].1,
        &[
            "measured",
            "extended model",
            "audit verdict: discrepant; top finding: pixel_straddle (confidence 0.9)",
            "measured peaks divided by their mean nearer than the crossover (2.05e2)",
        ],
    );
}

#[test]
fn audit_figures_compare_histograms_and_show_the_deciding_signature() {
    let h = |c: Vec<u64>| json!({"du": {"first_center_px": -0.2, "counts": c}, "dv": {"first_center_px": -0.1, "counts": [1, 4, 1]}});
    let r = json!({"kind": "audit", "verdict": "discrepant",
        "histograms": {"measured": h(vec![1, 3, 5, 3, 1]), "baseline": h(vec![2, 3, 3, 3, 2]), "extended": h(vec![1, 3, 6, 3, 1])},
        "kl": {"baseline_nats": 0.25, "extended_nats": 0.01, "held_out_baseline_nats": 0.3, "held_out_extended_nats": 0.02,
            "sampling_floor": {"baseline": {"mean_nats": 0.05, "sd_nats": 0.01}, "extended": {"mean_nats": 0.05, "sd_nats": 0.01},
                "held_out_baseline": {"mean_nats": 0.06, "sd_nats": 0.01}, "held_out_extended": {"mean_nats": 0.07, "sd_nats": 0.02}},
            "marginal": {"du": {"baseline_nats": 0.2, "extended_nats": 0.01, "held_out_baseline_nats": 0.2, "held_out_extended_nats": 0.01},
                "dv": {"baseline_nats": 0.003, "extended_nats": 0.002, "held_out_baseline_nats": 0.003, "held_out_extended_nats": 0.002}}},
        "findings": [{"effect": "vibration_mode", "confidence": 0.95, "params": {"freq_hz": 12.5, "amplitude_px": 0.1, "axis": "dv"},
            "evidence": "a peak at 12.5 Hz in the dv spectrum the baseline lacks",
            "signature": {"title": "dv spectrum", "x_label": "frequency (Hz)", "y_label": "PSD (px²/Hz)", "log_y": true,
                "x": [1, 5, 10, 12.5, 15, 20], "y": [1e-5, 1e-5, 2e-5, 3e-3, 2e-5, 1e-5], "mark_x": 12.5}}],
        "unexplained": []});
    let t = texts("audit", &r);
    assert_eq!(t.len(), 2);
    has(&t[0].1, &["measured", "baseline", "extended", "du (px/frame)", "verdict: discrepant",
        "KL(measured || baseline) = 2.50e-1 nats, || extended = 1.00e-2 nats; held out: 3.00e-1 and 2.00e-2 nats",
        "1-D KL, du: baseline 2.00e-1 and extended 1.00e-2 nats; dv: 3.00e-3 and 2.00e-3",
        "joint KL's floor, held out: a record of the baseline itself scores 6.00e-2 +- 1.00e-2 nats and of the extended model 7.00e-2 +- 2.00e-2",
        "top finding: vibration_mode (confidence 0.95) freq_hz = 12.5, amplitude_px = 0.1, axis = dv"]);
    has(
        &t[1].1,
        &[
            "dv spectrum",
            "frequency (Hz)",
            "PSD (px²/Hz)",
            "found at 12.5",
            "a peak at 12.5 Hz",
        ],
    );
}

#[test]
fn figures_degrade_to_nothing_on_missing_or_odd_data() {
    let odd = [
        json!(null),
        json!({}),
        json!({"histogram": {"joint": {"counts": [[]], "du_first_center_px": 0, "dv_first_center_px": 0}}}),
        json!({"histogram": {"joint": {"counts": [[1e308, 1e308], [1e308]], "du_first_center_px": 1e300, "dv_first_center_px": -1e300}}}),
        json!({"flows": {"du": [], "dv": []}}),
        json!({"axes": {"speed_kmh": [1]}, "points": [{"speed_kmh": 1, "stats": {"du": {"variance_px2": -1}}}]}),
        json!({"axes": {"link": ["i2v"]}, "points": [{"link": "i2v"}]}),
        json!({"rows": [{"distance_m": 1, "normalized_peak": "x", "projected_area_px": 0}]}),
        json!({"measured": [{"distance_m": 1, "peak": 0}]}),
        json!({"histograms": {"measured": {"du": {"first_center_px": 0, "counts": []}}}}),
        json!({"findings": [{"signature": {"x": [1, 2], "y": [null, null]}}]}),
    ];
    for kind in [
        "simulate",
        "track",
        "sweep",
        "illumination",
        "illumination_audit",
        "audit",
        "calibrate",
        "design",
        "nonsense",
    ] {
        for r in &odd {
            for f in figures(kind, r) {
                svg_text(&f.svg);
            }
        }
        assert!(figure(kind, &json!({}), "no_such_figure").is_none());
    }
    assert!(figure_names("simulate", &json!({})).is_empty());
}

fn sweep_spec() -> Value {
    json!({"kind": "sweep", "base": {"link": "i2v", "frames": 200},
        "axes": {"speed_kmh": [20, 40, 60, 80, 100, 120, 140], "link": ["i2v", "v2v"]}})
}

#[test]
fn shards_merged_equal_one_run() {
    let spec = sweep_spec();
    let whole = serde_json::to_string_pretty(&run(spec.clone())).unwrap();
    let JobSpec::Sweep(sweep) = parse_job(&spec).unwrap() else {
        unreachable!()
    };
    let progress = Progress::new();
    let ctx = JobContext {
        sources: &LocalFiles,
        progress: &progress,
    };
    for count in [1, 3, 14, 20] {
        // Shard results go through text, as files between machines do, in reverse order.
        let shards: Vec<Value> = (0..count)
            .rev()
            .map(|index| {
                let r = run_shard(&sweep, Shard { index, count }, &ctx).unwrap();
                serde_json::from_str(&serde_json::to_string_pretty(&r).unwrap()).unwrap()
            })
            .collect();
        let merged = serde_json::to_string_pretty(&merge(&shards).unwrap()).unwrap();
        assert_eq!(merged, whole, "{count} shards");
        // One shard short, one twice.
        if count > 1 {
            let err = merge(&shards[1..]).unwrap_err();
            assert!(err.contains("missing shard(s)"), "{err}");
            let mut twice = shards.clone();
            twice[1] = twice[0].clone();
            assert!(merge(&twice).unwrap_err().contains("given twice"));
        }
    }
    // Shards of another sweep do not merge.
    let mut other = sweep_spec();
    other["base"]["frames"] = json!(201);
    let JobSpec::Sweep(other) = parse_job(&other).unwrap() else {
        unreachable!()
    };
    let a = serde_json::to_value(run_shard(&sweep, Shard { index: 0, count: 2 }, &ctx).unwrap())
        .unwrap();
    let b = serde_json::to_value(run_shard(&other, Shard { index: 1, count: 2 }, &ctx).unwrap())
        .unwrap();
    let refused = merge(&[a, b]).unwrap_err();
    assert!(refused.contains("not shards of one sweep"), "{refused}");
    // Both sides are named alike: which shard of which sweep.
    assert!(
        refused.contains("but result 0 is shard 0/2 of a "),
        "{refused}"
    );
    assert!(merge(&[run(json!({"kind": "illumination"}))])
        .unwrap_err()
        .contains("not a sweep"));
}

fn f(r: &Value, k: &str) -> f64 {
    r[k].as_f64().unwrap_or_else(|| panic!("{k} in {r}"))
}

#[test]
fn design_area_answers_match_hand_calculations() {
    // The paper: 5 mm LED, f = 35 mm, 10 um pixels: S_I = 1 at 15.5 m.
    // D = 2 d sqrt(k / pi) / f_px = 2 * 15.5 * 0.5642 / 3500 = 4.997 mm.
    let r = run(json!({"kind": "design", "question": "led_diameter", "target_distance_m": 15.5}));
    assert!((f(&r, "led_diameter_mm") - 4.997).abs() < 1e-3, "{r}");
    assert!((f(&r, "reach_distance_m") - 15.5).abs() < 1e-9);
    assert_eq!(r["reachable"], json!(true));
    // The 5 mm LED reaches exactly 15.51 m: f = sigma d sqrt(k / S) = 35.0 mm at 15.51 m.
    let r = run(json!({"kind": "design", "question": "focal_length", "target_distance_m": 15.51}));
    assert!((f(&r, "focal_length_mm") - 35.0).abs() < 0.01, "{r}");
    // S_I >= 2 px at 15.5 m: sigma = f sqrt(S) / (d sqrt 2) = 0.035 * 4.4311e-3 / (15.5 * 1.4142) = 7.075 um.
    let r = run(
        json!({"kind": "design", "question": "pixel_pitch", "target_distance_m": 15.5, "min_projected_area_px": 2}),
    );
    assert!((f(&r, "pixel_pitch_um") - 7.075).abs() < 1e-3, "{r}");
    // Unreachable within the bounds: say so and why.
    let r = run(
        json!({"kind": "design", "question": "pixel_pitch", "target_distance_m": 15.5, "pixel_pitch_range_um": [11, 20]}),
    );
    assert_eq!(r["reachable"], json!(false));
    assert!(r["pixel_pitch_um"].is_null());
    assert!(
        r["reason"]
            .as_str()
            .unwrap()
            .contains("at most 10.0058 um; the smallest available is 11 um"),
        "{r}"
    );
    assert!(r["assumptions"].as_array().unwrap().len() >= 4);
}

#[test]
fn design_motion_answers_agree_with_the_simulated_flows() {
    let scenario = json!({"link": "i2v", "frames": 1000});
    let sim = run(json!({"kind": "simulate", "scenario": scenario}));
    let max = f(&sim["stats"]["du"], "max_abs_px").max(f(&sim["stats"]["dv"], "max_abs_px"));
    // p = 1: the window holds every pair, so its half-width is the largest |flow|.
    let w = run(
        json!({"kind": "design", "question": "tracking_window", "scenario": scenario, "probability": 1.0}),
    );
    assert_eq!(f(&w, "half_width_px"), max);
    assert_eq!(f(&w, "window_side_px"), 2.0 * max.ceil() + 1.0);
    let w90 = run(
        json!({"kind": "design", "question": "tracking_window", "scenario": scenario, "probability": 0.9}),
    );
    assert!(f(&w90, "half_width_px") < max);

    let spec = |bound: f64, top: f64| {
        json!({"kind": "design", "question": "frame_rate",
        "scenario": {"link": "v2i", "frames": 500}, "probability": 0.95, "max_motion_px": bound, "fps_range_hz": [100, top]})
    };
    let r = run(spec(0.01, 20000.0));
    assert_eq!(r["reachable"], json!(true), "{r}");
    assert!(f(&r, "half_width_px") <= 0.01);
    assert!(f(&r, "half_width_px_at_min_fps") > 0.01);
    let fps = f(&r, "fps");
    assert!(fps > 1000.0 && fps < 20000.0, "{r}");
    let t = texts("design", &r);
    has(
        &t[0].1,
        &[
            "frame rate (frames/s)",
            "per-frame motion quantile (px)",
            "bound: 0.01 px",
            &format!("answer: {} fps", fps),
        ],
    );
    let r = run(spec(1e-5, 2000.0));
    assert_eq!(r["reachable"], json!(false));
    assert!(r["reason"].as_str().unwrap().contains("At 2000 fps"), "{r}");
}

#[test]
fn design_specs_name_the_offending_field() {
    let err = |v: Value| parse_job(&v).unwrap_err().field;
    assert_eq!(
        err(json!({"kind": "design", "question": "led_diameter"})),
        "target_distance_m"
    );
    assert_eq!(
        err(
            json!({"kind": "design", "question": "tracking_window", "led": {}, "scenario": {"link": "i2v"}})
        ),
        "led"
    );
    assert_eq!(
        err(json!({"kind": "design", "question": "frame_rate", "scenario": {"link": "i2v"}})),
        "max_motion_px"
    );
    assert_eq!(
        err(
            json!({"kind": "design", "question": "frame_rate", "scenario": {"link": "i2v"}, "max_motion_px": 1, "fps_range_hz": [10, 100]})
        ),
        "fps_range_hz[0]"
    );
    assert_eq!(
        err(
            json!({"kind": "design", "question": "tracking_window", "scenario": {"link": "i2v"}, "probability": 0})
        ),
        "probability"
    );
    // The quantity solved for cannot be given as an input (it would be ignored).
    for (question, given) in [
        ("led_diameter", json!({"led": {"diameter_mm": 3}})),
        ("focal_length", json!({"camera": {"focal_length_mm": 50}})),
        ("pixel_pitch", json!({"camera": {"pixel_pitch_um": 5}})),
    ] {
        let mut spec = json!({"kind": "design", "question": question, "target_distance_m": 20});
        spec.as_object_mut()
            .unwrap()
            .extend(given.as_object().unwrap().clone());
        let e = parse_job(&spec).unwrap_err();
        let field = given
            .as_object()
            .unwrap()
            .iter()
            .next()
            .map(|(k, v)| format!("{k}.{}", v.as_object().unwrap().keys().next().unwrap()));
        assert_eq!(Some(e.field.clone()), field, "{e}");
        assert!(e.message.contains("solves for"), "{e}");
    }
    // A spot larger than the sensor (1024 x 512 px) is not a design target.
    let e = parse_job(&json!({"kind": "design", "question": "led_diameter",
        "target_distance_m": 5, "min_projected_area_px": 1e6}))
    .unwrap_err();
    assert_eq!(e.field, "min_projected_area_px", "{e}");
    assert!(e.message.contains("524288"), "{e}");
    assert_eq!(
        err(json!({"kind": "design", "question": "size"})),
        "question"
    );
}

/// Inputs that would give empty or off-sensor illumination numbers are refused by field.
#[test]
fn illumination_specs_refuse_what_no_camera_images() {
    let refused = |extra: Value| {
        let mut spec = json!({"kind": "illumination", "distances_m": [10]});
        spec.as_object_mut()
            .unwrap()
            .extend(extra.as_object().unwrap().clone());
        parse_job(&spec).unwrap_err()
    };
    for (extra, field) in [
        (
            json!({"camera": {"pixel_pitch_um": 1e-300}}),
            "camera.pixel_pitch_um",
        ),
        (
            json!({"camera": {"focal_length_mm": 0.01}}),
            "camera.focal_length_mm",
        ),
        (json!({"led": {"diameter_mm": 1e-300}}), "led.diameter_mm"),
    ] {
        let e = refused(extra);
        assert_eq!(e.field, field, "{e}");
    }
    // The paper's camera sees at most 9.29 deg off its axis (its half-diagonal).
    let e = refused(json!({"incidence_angle_deg": 30}));
    assert_eq!(e.field, "incidence_angle_deg", "{e}");
    assert!(e.message.contains("an incidence of 9.29 deg"), "{e}");
    assert!(parse_job(&json!({"kind": "illumination", "incidence_angle_deg": 9.2})).is_ok());
    // A pedestal below zero floors the pixel at zero, never below.
    let r = run(json!({"kind": "illumination", "distances_m": [40],
        "pixel_model": {"ambient_offset": -0.5}}));
    assert_eq!(r["rows"][0]["extended_peak_mean"], 0.0, "{r}");
}
