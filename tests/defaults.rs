//! The calibrated defaults: they reproduce the paper's simulated variances, the calibration
//! examples reproduce them, and the speed sweep shows the paper's Figs. 10-11 trends.

use occsim::jobs::{execute, JobContext, LocalFiles};
use occsim::physics::defaults::{self, paper_simulated_variances_px2};
use occsim::physics::motion::analytic_flows;
use occsim::physics::scenario::Link;
use occsim::progress::Progress;
use occsim::spec::parse_job_str;
use occsim::stats::flow_stats;
use serde_json::Value;

fn run(spec: &str) -> Value {
    let job = parse_job_str(spec).unwrap_or_else(|e| panic!("{e}"));
    execute(
        &job,
        &JobContext {
            sources: &LocalFiles,
            progress: &Progress::new(),
        },
    )
    .unwrap()
}

/// At the calibration seed the defaults give the paper's variances to 0.1 % (they were
/// calibrated there): dropping a mode (about a tenth of the variance) or a body translation
/// (about 1 %) fails here; other seeds spread by the draw (next test).
#[test]
fn defaults_reproduce_the_papers_simulated_variances_at_the_calibration_seed() {
    for link in Link::ALL {
        let (_, flows) = analytic_flows(&defaults::scenario(link)).unwrap();
        let (stats, _) = flow_stats(&flows.du, &flows.dv);
        let (want_u, want_v) = paper_simulated_variances_px2(link);
        for (got, want, axis) in [
            (stats.du.variance_px2, want_u, "du"),
            (stats.dv.variance_px2, want_v, "dv"),
        ] {
            assert!(
                (got / want - 1.0).abs() <= 1e-3,
                "{link:?} var {axis}: {got} vs paper {want}"
            );
        }
        assert!(
            stats.du.mean_px.abs() < 0.02 && stats.dv.mean_px.abs() < 0.02,
            "{link:?} means should be ~0"
        );
    }
}

#[test]
fn defaults_hold_across_seeds() {
    // Not only the calibration seed: the model, not the noise draw, carries the variances.
    // In v2v the two cars' 3 Hz and 10 Hz body modes (and the camera's posture modes) share
    // frequencies, so their random relative phases interfere: its spread across seeds is wider.
    for link in Link::ALL {
        let tolerance = if link == Link::V2v { 0.35 } else { 0.20 };
        for seed in [2, 3, 4] {
            let mut s = defaults::scenario(link);
            s.seed = seed;
            let (_, flows) = analytic_flows(&s).unwrap();
            let (stats, _) = flow_stats(&flows.du, &flows.dv);
            let (want_u, want_v) = paper_simulated_variances_px2(link);
            assert!(
                (stats.du.variance_px2 / want_u - 1.0).abs() <= tolerance,
                "{link:?} seed {seed} du"
            );
            assert!(
                (stats.dv.variance_px2 / want_v - 1.0).abs() <= tolerance,
                "{link:?} seed {seed} dv"
            );
        }
    }
}

#[test]
fn calibration_examples_reproduce_the_default_constants() {
    use defaults::calibrated::*;
    let read = |name: &str| {
        std::fs::read_to_string(format!("{}/examples/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
    };
    let road = |r: &Value, vehicle: &str, dof: &str, field: &str| {
        r["vibration"][vehicle][dof][field].as_f64().unwrap()
    };
    let close = |got: f64, want: f64, what: &str| {
        assert!(
            (got / want - 1.0).abs() < 1e-3,
            "{what}: calibrated {got}, constant {want}"
        )
    };

    let v2i = run(&read("calibrate_v2i.json"));
    close(
        road(&v2i, "transmitter", "x", "road_mm_per_sqrt_m"),
        BODY_X_MM_PER_SQRT_M,
        "body x",
    );
    close(
        road(&v2i, "transmitter", "y", "road_mm_per_sqrt_m"),
        BODY_Y_MM_PER_SQRT_M,
        "body y",
    );
    let i2v = run(&read("calibrate_i2v.json"));
    close(
        road(&i2v, "camera", "pitch", "road_mrad_per_sqrt_m"),
        I2V_PITCH_MRAD_PER_SQRT_M,
        "i2v pitch",
    );
    close(
        road(&i2v, "camera", "yaw", "road_mrad_per_sqrt_m"),
        I2V_YAW_MRAD_PER_SQRT_M,
        "i2v yaw",
    );
    let v2v = run(&read("calibrate_v2v.json"));
    close(
        road(&v2v, "camera", "pitch", "road_mrad_per_sqrt_m"),
        V2V_PITCH_MRAD_PER_SQRT_M,
        "v2v pitch",
    );
    close(
        road(&v2v, "camera", "yaw", "road_mrad_per_sqrt_m"),
        V2V_YAW_MRAD_PER_SQRT_M,
        "v2v yaw",
    );
    for r in [&v2i, &i2v, &v2v] {
        assert!(r["fit"]["relative_error_du"].as_f64().unwrap().abs() < 1e-4);
        assert!(r["fit"]["relative_error_dv"].as_f64().unwrap().abs() < 1e-4);
    }
}

#[test]
fn speed_sweep_shows_the_papers_trends() {
    let spec = std::fs::read_to_string(format!(
        "{}/examples/paper_fig10_11_speed_sweep.json",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let r = run(&spec);
    let points = r["points"].as_array().unwrap();
    let series = |link: &str, f: &dyn Fn(&Value) -> f64| -> Vec<(f64, f64)> {
        let mut v: Vec<(f64, f64)> = points
            .iter()
            .filter(|p| p["link"] == link)
            .map(|p| (p["speed_kmh"].as_f64().unwrap(), f(p)))
            .collect();
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        v
    };
    let var_dv = |p: &Value| p["stats"]["dv"]["variance_px2"].as_f64().unwrap();
    let p_exceed = |p: &Value| p["p_exceed_1px"].as_f64().unwrap();
    let (i2v, v2v, v2i) = (
        series("i2v", &var_dv),
        series("v2v", &var_dv),
        series("v2i", &var_dv),
    );
    assert_eq!(i2v.len(), 9);
    for s in [&i2v, &v2v, &v2i] {
        assert!(
            s.windows(2).all(|w| w[1].1 > w[0].1),
            "var dv must grow with speed: {s:?}"
        );
    }
    for k in 0..9 {
        assert!(
            i2v[k].1 > v2v[k].1 && v2v[k].1 > v2i[k].1,
            "I2V > V2V > V2I at {} km/h",
            i2v[k].0
        );
    }
    // V2V (constant spacing) grows less than I2V.
    assert!(v2v[8].1 - v2v[0].1 < i2v[8].1 - i2v[0].1);
    for link in ["i2v", "v2v", "v2i"] {
        let p = series(link, &p_exceed);
        assert!(
            p.windows(2).all(|w| w[1].1 >= w[0].1),
            "{link} exceedance must not fall with speed: {p:?}"
        );
    }
    let p_i2v = series("i2v", &p_exceed);
    assert!(p_i2v[8].1 > p_i2v[0].1, "I2V exceedance rises");
    assert!(
        p_i2v[8].1 > 0.01 && p_i2v[8].1 < 0.10,
        "I2V at 100 km/h: {}",
        p_i2v[8].1
    );
}

#[test]
fn results_are_bit_identical_with_one_and_two_threads() {
    let spec = r#"{"kind":"sweep","base":{"link":"v2v","frames":2000,"seed":9},
                   "axes":{"link":["i2v","v2i","v2v"],"speed_kmh":[20,50,80]}}"#;
    let on = |threads: usize, spec: &str| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| serde_json::to_string(&run(spec)).unwrap())
    };
    assert_eq!(on(1, spec), on(2, spec));
    let sim = r#"{"kind":"simulate","scenario":{"link":"i2v","seed":5},"include_flows":true}"#;
    assert_eq!(on(1, sim), on(2, sim));
    // The image method renders and measures its pairs in parallel chunks.
    let image = r#"{"kind":"simulate","method":"image","scenario":{"link":"i2v","seed":5,
                    "frames":400,"distance_m":50},"include_flows":true}"#;
    assert_eq!(on(1, image), on(2, image));
}
