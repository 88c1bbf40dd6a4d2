//! The audit, blind: hidden effects must be named and fitted, clean data must pass, bad input
//! must be refused by name. The small CI version of `benches/audit_blind.rs` (same generator).

use occsim::audit::blind::{
    flow_case, measured_case, params_within_tolerance, pixel_case, pixel_case_of, FlowCase, Hidden,
    HiddenPixel, PIXEL_NOISE_DN,
};
use occsim::audit::illumination::held_out_nll;
use occsim::audit::model::{simulate, Effect, ImageAxis, Measurement};
use occsim::audit::{
    audit_flows, audit_illumination, z_threshold, AuditReport, FlowAuditOptions, Verdict,
};
use occsim::jobs::{execute, JobContext, JobError, LocalFiles};
use occsim::measure::csv::PeakSample;
use occsim::measure::sampling::Gyro;
use occsim::physics::motion::Flows;
use occsim::physics::pixel_aperture::PixelModel;
use occsim::progress::Progress;
use occsim::spec::parse_job;
use serde_json::json;

/// The audit of a blind case with the default options.
fn audit_blind(c: &FlowCase) -> AuditReport {
    audit_flows(
        &c.nominal,
        &c.measured,
        FlowAuditOptions::default(),
        &Progress::new(),
    )
    .unwrap()
}

/// Whether the audit sent a line above the 1-60 Hz band to `unexplained`.
fn reports_a_line_above_the_band(r: &AuditReport) -> bool {
    r.unexplained
        .iter()
        .any(|u| u.signature.starts_with("line_above_band"))
}

fn rel(a: f64, b: f64) -> f64 {
    (a / b - 1.0).abs()
}

#[test]
fn hidden_flow_effects_are_named_fitted_and_improve_the_held_out_fit() {
    for hidden in Hidden::EFFECTS {
        for (case, quantised) in [(0, false), (1, true)] {
            let c = flow_case(hidden, 1000 * hidden as u64 + case, quantised).unwrap();
            let truth = c.truth.clone().unwrap();
            let r = audit_blind(&c);
            let top = r
                .findings
                .first()
                .unwrap_or_else(|| panic!("{hidden:?} case {case}: no finding"));
            assert_eq!(top.effect, truth.name(), "{hidden:?} case {case}");
            // Kicks and broadband excesses lift the band above 60 Hz alike: no line there.
            assert!(
                !reports_a_line_above_the_band(&r),
                "{hidden:?} case {case}: {:?}",
                r.unexplained
            );
            assert!(
                params_within_tolerance(&truth, &top.params),
                "{hidden:?} case {case}: {truth:?} vs {}",
                top.params
            );
            // Confident where z clears its threshold by two of its standard errors; nearer,
            // the confidence falls towards a half and the evidence says why.
            let threshold = z_threshold(truth.fitted_parameters(), c.measured.du.len());
            // Never surer than M null simulations can make it: M / (M + 1).
            let m = FlowAuditOptions::default().null_simulations as f64;
            assert!(
                top.confidence <= m / (m + 1.0) + 1e-12,
                "{}",
                top.confidence
            );
            if top.z - threshold > 2.0 * top.z_sd {
                assert!(
                    top.confidence > 0.9,
                    "{hidden:?} case {case}: confidence {} at z = {} +- {}",
                    top.confidence,
                    top.z,
                    top.z_sd
                );
            } else {
                // Phi(2) = 0.977 of the cap at most; at least half of it above the threshold.
                assert!(top.confidence > 0.5 * 0.96 && top.confidence < 0.977 * 0.96);
                assert!(
                    top.evidence.contains("within two of its standard errors"),
                    "{}",
                    top.evidence
                );
            }
            assert_eq!(r.verdict, Verdict::Discrepant);
            // A mode changes only the histogram's shape, below the KL's sampling floor
            // (docs/audit_results.md), and a body resonance or a road waviness not even that (their
            // flows are Gaussian, as the calibrated baseline's are); every other effect must improve the held-out fit,
            // and an offset or impulses by the 30 % (met in >= 90 % of the blind cases), as
            // these two speed exponents do (-0.30 and 1.87; blind: 70 %, exponents near 0 gain less).
            let gain = 1.0 - r.kl.held_out_extended_nats / r.kl.held_out_baseline_nats;
            let spectral_only = matches!(
                hidden,
                Hidden::VibrationMode | Hidden::BodyResonance | Hidden::RoadWaviness
            );
            let least = match hidden {
                _ if spectral_only => f64::NEG_INFINITY,
                Hidden::TransmitterOffset | Hidden::RoadImpulses | Hidden::SpeedAmplitude => 0.3,
                _ => 0.0,
            };
            assert!(
                gain > least,
                "{hidden:?} case {case}: gain {gain:.3}, {:?}",
                r.kl
            );
            // Above each model's simulated sampling floor an offset, impulses and these roll cases
            // gain 30 % (blind: 100 %, 100 %, 85 % with the rest at the floor). A mode's or a
            // resonance's histogram sits at its floor; the gain is in the spectral shape (blind:
            // 100 % and 95 %).
            let floor = r.kl.sampling_floor.unwrap();
            let sd = floor.held_out_baseline.sd_nats;
            assert!(
                sd.is_finite() && sd > 0.0,
                "{hidden:?} case {case}: {floor:?}"
            );
            if spectral_only {
                let spectral = r.kl.spectral.unwrap();
                assert!(
                    spectral.held_out_extended_nats <= 0.7 * spectral.held_out_baseline_nats,
                    "{hidden:?} case {case}: {spectral:?}"
                );
            } else {
                let above_b = r.kl.held_out_baseline_nats - floor.held_out_baseline.mean_nats;
                let above_e = r.kl.held_out_extended_nats - floor.held_out_extended.mean_nats;
                assert!(
                    above_b > 2.0 * sd && above_e.max(0.0) <= 0.7 * above_b,
                    "{hidden:?} case {case}: {:?}",
                    r.kl
                );
            }
            // The 1-D KLs point at the axis an impulse or a mode is on.
            if let Effect::RoadImpulses { axis, .. } | Effect::VibrationMode { axis, .. } = truth {
                let m = r.kl.marginal.unwrap();
                let (on, off) = match axis {
                    ImageAxis::U => (m.du, m.dv),
                    ImageAxis::V => (m.dv, m.du),
                };
                assert!(
                    on.baseline_nats > off.baseline_nats,
                    "{hidden:?} case {case}: {m:?}"
                );
            }
        }
    }
}

#[test]
fn a_hidden_road_waviness_is_named_fitted_and_not_taken_for_a_peak() {
    // Four cases per grid, steeper and flatter roads. Blind (benchmark, 20 per grid): named and
    // slope within 0.25 in 95 % on both grids (rms error 0.08 and 0.10), held-out spectral gain
    // >= 30 % in 85 %.
    let (mut within, mut spectral_gain, mut audits) = (0, 0, 0);
    for quantised in [false, true] {
        for case in 0..4 {
            let c = flow_case(
                Hidden::RoadWaviness,
                1000 * Hidden::RoadWaviness as u64 + case,
                quantised,
            )
            .unwrap();
            let truth = c.truth.clone().unwrap();
            let r = audit_blind(&c);
            let top = &r.findings[0];
            assert_eq!(top.effect, "road_waviness", "case {case}: {:?}", r.findings);
            // A steeper road's excess at low frequencies is not a mode or a band.
            assert!(
                r.findings
                    .iter()
                    .all(|f| f.effect != "vibration_mode" && f.effect != "body_resonance"),
                "case {case}: {:?}",
                r.findings
            );
            assert!(
                top.evidence.contains("set road_waviness to"),
                "{}",
                top.evidence
            );
            within += params_within_tolerance(&truth, &top.params) as u32;
            let sp = r.kl.spectral.unwrap();
            spectral_gain += (sp.held_out_extended_nats <= 0.7 * sp.held_out_baseline_nats) as u32;
            audits += 1;
        }
    }
    assert!(
        within * 8 >= 7 * audits,
        "{within} of {audits} within tolerance"
    );
    assert!(
        spectral_gain * 8 >= 7 * audits,
        "{spectral_gain} of {audits} gain 30 %"
    );
}

/// A steady drift is no offset: it is sized as itself (a regression without an intercept read
/// 0.05 px as 0.018 px plus an offset), and a straight-line trend, which 1/z^2 cannot make, is
/// not sized as an offset either (it was, at 1.7 m).
#[test]
fn a_steady_drift_and_a_straight_line_trend_are_not_taken_for_an_offset() {
    let c = flow_case(Hidden::Nothing, 95, false).unwrap();
    let n = c.measured.du.len();
    let audit = |add: &dyn Fn(usize) -> f64| {
        let mut measured = c.measured.clone();
        measured
            .du
            .iter_mut()
            .enumerate()
            .for_each(|(k, v)| *v += add(k));
        audit_flows(
            &c.nominal,
            &measured,
            FlowAuditOptions::default(),
            &Progress::new(),
        )
        .unwrap()
    };
    for (what, add) in [
        ("steady", &(|_| 0.05) as &dyn Fn(usize) -> f64),
        ("line", &|k| 0.1 * k as f64 / n as f64),
    ] {
        let r = audit(add);
        assert!(
            r.findings.iter().all(|f| f.effect != "transmitter_offset"),
            "{what}: {:?}",
            r.findings
        );
        let signature = if what == "steady" {
            "mean_flow_u"
        } else {
            "mean_flow_trend"
        };
        let u = r
            .unexplained
            .iter()
            .find(|u| u.signature == signature)
            .unwrap_or_else(|| panic!("{what}: {:?}", r.unexplained));
        // The size said: 0.05 px (the steady drift), 0.1 px from start to end (the line).
        let (said, size) = if what == "steady" {
            ("a steady mean du of ", 0.05)
        } else {
            ("along a straight line in time (", 0.1)
        };
        let at = u
            .evidence
            .find(said)
            .unwrap_or_else(|| panic!("{what}: {}", u.evidence));
        let rest = &u.evidence[at + said.len()..];
        let value: f64 = rest[..rest.find(' ').unwrap()].parse().unwrap();
        assert!((value / size - 1.0).abs() < 0.2, "{what}: {}", u.evidence);
    }
}

#[test]
fn clean_data_is_consistent_and_the_audit_is_deterministic() {
    for case in 0..3 {
        let c = flow_case(Hidden::Nothing, 90 + case, case == 2).unwrap();
        let r = audit_blind(&c);
        assert_eq!(
            r.verdict,
            Verdict::Consistent,
            "case {case}: {:?} {:?}",
            r.findings,
            r.unexplained
        );
        assert_eq!(r.kl.extended_nats, r.kl.baseline_nats);
        // Data from the model itself score its sampling floor, within its spread.
        let floor = r.kl.sampling_floor.unwrap().baseline;
        assert!(
            floor.mean_nats > 0.0
                && floor.sd_nats > 0.0
                && (r.kl.baseline_nats - floor.mean_nats).abs() <= 3.0 * floor.sd_nats,
            "case {case}: KL {} floor {floor:?}",
            r.kl.baseline_nats
        );
    }
    let c = flow_case(Hidden::RoadImpulses, 5, false).unwrap();
    let run = |threads| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let r = audit_blind(&c);
            serde_json::to_string(&r).unwrap()
        })
    };
    assert_eq!(run(1), run(2));
}

/// A line above the 1-60 Hz band the catalogue fits (an engine order at 110 Hz, 0.3 px per
/// frame in flow) was absorbed by the road term and the record called consistent: it is now
/// named in `unexplained`, with its frequency, and blamed on no catalogued effect.
#[test]
fn a_line_above_the_catalogues_band_is_unexplained_not_absorbed() {
    let mut c = flow_case(Hidden::Nothing, 91, false).unwrap();
    let w = 2.0 * std::f64::consts::PI * 110.0 / c.nominal.fps;
    let amplitude_px = 0.3 / (2.0 * (w / 2.0).sin());
    for (k, du) in c.measured.du.iter_mut().enumerate() {
        let at = |j: usize| amplitude_px * (w * j as f64 + 0.7).cos();
        *du += at(k + 1) - at(k);
    }
    let r = audit_blind(&c);
    assert_eq!(r.verdict, Verdict::Discrepant);
    assert!(r.findings.is_empty(), "{:?}", r.findings);
    let line = r
        .unexplained
        .iter()
        .find(|u| u.signature == "line_above_band_u")
        .unwrap_or_else(|| panic!("{:?}", r.unexplained));
    assert!(line.evidence.contains("110."), "{}", line.evidence);
    assert!(
        !r.unexplained
            .iter()
            .any(|u| u.signature == "line_above_band_v"),
        "{:?}",
        r.unexplained
    );
    // The same record without the line stays consistent (as in the test above, case 1).
    let clean = audit_blind(&flow_case(Hidden::Nothing, 91, false).unwrap());
    assert_eq!(
        clean.verdict,
        Verdict::Consistent,
        "{:?}",
        clean.unexplained
    );
}

/// What is no line above the band is not reported as one: white tracking noise, whose flow
/// spectrum rises towards the Nyquist frequency, and a smoothed record, whose spectrum falls
/// (both fired against the range's median, at 442 Hz and 60.5 Hz), and a mode just above
/// 60 Hz, which the band's own fit claims (it was reported again as a line at 62.5 Hz).
#[test]
fn a_slope_or_a_mode_fitted_in_the_band_is_no_line_above_it() {
    use rand::SeedableRng;
    use rand_distr::Distribution;
    let no_line = |r: &AuditReport, what: &str| {
        assert!(
            !reports_a_line_above_the_band(r),
            "{what}: {:?}",
            r.unexplained
        );
    };
    let mut noisy = flow_case(Hidden::Nothing, 92, false).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
    let normal = rand_distr::Normal::new(0.0, 0.3).unwrap();
    for flows in [&mut noisy.measured.du, &mut noisy.measured.dv] {
        let position: Vec<f64> = (0..=flows.len()).map(|_| normal.sample(&mut rng)).collect();
        for (k, x) in flows.iter_mut().enumerate() {
            *x += position[k + 1] - position[k];
        }
    }
    no_line(&audit_blind(&noisy), "white tracking noise");
    let mut smoothed = flow_case(Hidden::Nothing, 92, false).unwrap();
    for flows in [&mut smoothed.measured.du, &mut smoothed.measured.dv] {
        let x = flows.clone();
        for k in 1..x.len() - 1 {
            flows[k] = 0.25 * x[k - 1] + 0.5 * x[k] + 0.25 * x[k + 1];
        }
    }
    no_line(&audit_blind(&smoothed), "smoothed");
    let mut mode = flow_case(Hidden::Nothing, 92, false).unwrap();
    let w = 2.0 * std::f64::consts::PI * 61.0 / mode.nominal.fps;
    for (k, du) in mode.measured.du.iter_mut().enumerate() {
        let at = |j: usize| (w * j as f64 + 0.3).cos();
        *du += at(k + 1) - at(k);
    }
    let r = audit_blind(&mode);
    assert_eq!(
        r.findings.first().map(|f| f.effect),
        Some("vibration_mode"),
        "{:?}",
        r.findings
    );
    no_line(&r, "a 61 Hz mode");
}

#[test]
fn a_record_whose_variance_changes_is_said_to_be_non_stationary_and_not_blamed_on_an_effect() {
    // Clean data whose second half moves twice as much (a rougher road from mid-record).
    let c = flow_case(Hidden::Nothing, 93, false).unwrap();
    let mut measured = c.measured.clone();
    let half = measured.du.len() / 2;
    for x in [&mut measured.du, &mut measured.dv] {
        let mean = x.iter().sum::<f64>() / x.len() as f64;
        x[half..]
            .iter_mut()
            .for_each(|v| *v = mean + 2.0 * (*v - mean));
    }
    let r = audit_flows(
        &c.nominal,
        &measured,
        FlowAuditOptions::default(),
        &Progress::new(),
    )
    .unwrap();
    for axis in ["u", "v"] {
        let u = r
            .unexplained
            .iter()
            .find(|u| u.signature == format!("variance_change_{axis}"))
            .unwrap_or_else(|| panic!("{axis}: {:?}", r.unexplained));
        assert!(u.z > 5.0, "{axis}: {}", u.evidence);
        // The second half's variance is 4 times the first's, and the evidence says so.
        assert!(u.evidence.contains("the second half 4."), "{}", u.evidence);
    }
    assert_eq!(r.verdict, Verdict::Discrepant);
    assert!(r.findings.is_empty(), "{:?}", r.findings);
}

#[test]
fn a_variance_that_steps_while_the_speed_ramps_is_not_blamed_on_the_speed() {
    // Clean data at a measured speed ramp whose second half moves twice as much: the variance
    // correlates with the speed, but it changes in one step, not as a power of the speed.
    let c = flow_case(Hidden::NothingAtVaryingSpeed, 94, false).unwrap();
    let mut measured = c.measured.clone();
    let half = measured.du.len() / 2;
    for x in [&mut measured.du, &mut measured.dv] {
        x[half..].iter_mut().for_each(|v| *v *= 2.0);
    }
    let r = audit_flows(
        &c.nominal,
        &measured,
        FlowAuditOptions::default(),
        &Progress::new(),
    )
    .unwrap();
    assert!(
        r.findings.iter().all(|f| f.effect != "speed_amplitude"),
        "{:?}",
        r.findings
    );
    let speed = r
        .unexplained
        .iter()
        .find(|u| u.signature.starts_with("speed_variance"))
        .unwrap_or_else(|| panic!("{:?}", r.unexplained));
    assert!(
        speed.evidence.contains("not as a power"),
        "{}",
        speed.evidence
    );
}

#[test]
fn clean_data_at_a_measured_varying_speed_is_consistent() {
    // The model's own road grows as sqrt(speed): a record whose speed ramps from 15-25 to
    // 35-45 km/h claims nothing (blind, 20 per grid: consistent in 100 %).
    for case in 0..2 {
        let c = flow_case(Hidden::NothingAtVaryingSpeed, 95 + case, case == 1).unwrap();
        let r = audit_blind(&c);
        assert_eq!(
            r.verdict,
            Verdict::Consistent,
            "case {case}: {:?} {:?}",
            r.findings,
            r.unexplained
        );
    }
}

/// A blind case whose flows a 104.4 Hz gyro measured (the comma2k19 IMU's chain), and the
/// options that say so.
fn through_imu(hidden: Hidden, case_seed: u64) -> (FlowCase, FlowAuditOptions<'static>) {
    let gyro = Some(Gyro {
        sample_rate_hz: 104.4,
        resolution_px: 0.0,
    });
    let m = Measurement {
        gyro,
        ..Default::default()
    };
    let options = FlowAuditOptions {
        gyro,
        ..FlowAuditOptions::default()
    };
    (measured_case(hidden, case_seed, m).unwrap(), options)
}

#[test]
fn flows_from_a_slow_gyro_are_audited_through_its_chain() {
    // The model's own flows, measured by a 104.4 Hz gyro: audited as a camera's they look like a
    // steep road (nothing survives above the gyro's Nyquist frequency, and the chain is a
    // low-pass below it); audited through the chain they are the model's.
    for case in 0..3 {
        let (c, options) = through_imu(Hidden::Nothing, 70 + case);
        let r = audit_flows(&c.nominal, &c.measured, options, &Progress::new()).unwrap();
        assert_eq!(
            r.verdict,
            Verdict::Consistent,
            "case {case}: {:?} {:?}",
            r.findings,
            r.unexplained
        );
        let as_camera = audit_blind(&c);
        // A steeper road claimed, or a tilt downwards ("tilts as f^-...") too steep for any.
        let steeper = |axis: &str| {
            as_camera.findings.iter().any(|f| {
                f.effect == "road_waviness"
                    && f.params["axis"] == axis
                    && f.params["waviness"].as_f64().unwrap() > 2.5
            }) || as_camera.unexplained.iter().any(|u| {
                u.signature == format!("spectral_shape_{axis}")
                    && u.evidence.contains("tilts as f^-")
            })
        };
        assert!(
            steeper("u") && steeper("v"),
            "case {case}: {:?} {:?}",
            as_camera.findings,
            as_camera.unexplained
        );
    }
    // A mode inside the chain's band is still named and fitted (behind a 104.4 Hz gyro only
    // what stands well above the model's in-band level shows: `cargo bench --bench audit_blind
    // -- 20 flows gyro=104.4`, docs/audit_results.md); one above the band's 23.1 Hz is not
    // looked for, so not claimed.
    for (case, freq_hz) in [(0, 12.0), (1, 12.0), (2, 30.0)] {
        let (clean, options) = through_imu(Hidden::Nothing, 60 + case);
        let truth = Effect::VibrationMode {
            freq_hz,
            amplitude_px: 0.4 / (2.0 * (std::f64::consts::PI * freq_hz / clean.nominal.fps).sin()),
            axis: [ImageAxis::U, ImageAxis::V][case as usize % 2],
        };
        let mut actual = clean.nominal.clone();
        truth.apply(&mut actual);
        let m = Measurement {
            gyro: options.gyro,
            ..Default::default()
        };
        let measured = simulate(&actual, 7 + case, m).unwrap();
        let r = audit_flows(&clean.nominal, &measured, options, &Progress::new()).unwrap();
        if freq_hz > 23.1 {
            assert!(
                r.findings
                    .iter()
                    .all(|f| f.params["freq_hz"].as_f64().is_none_or(|f| f < 23.2)),
                "case {case}: {:?}",
                r.findings
            );
            continue;
        }
        let top = r.findings.first().expect("a finding");
        assert_eq!(
            top.effect, "vibration_mode",
            "case {case}: {:?}",
            r.findings
        );
        assert!(
            params_within_tolerance(&truth, &top.params),
            "case {case}: {truth:?} vs {}",
            top.params
        );
    }
}

#[test]
fn on_the_v2v_link_a_mode_and_roll_reach_the_held_out_kl_gain() {
    // The same blind ranges against v2v's smaller motion: a mode or roll carries more of the
    // flows, and the joint histogram shows it (blind, 20 per grid: 100 % each at 5 s).
    use occsim::audit::blind::measured_case_on;
    use occsim::physics::scenario::Link;
    for hidden in [Hidden::VibrationMode, Hidden::CameraRoll] {
        let c = measured_case_on(
            hidden,
            1000 * hidden as u64,
            Measurement::default(),
            5000,
            Link::V2v,
        )
        .unwrap();
        let truth = c.truth.clone().unwrap();
        let r = audit_blind(&c);
        assert_eq!(r.findings[0].effect, truth.name(), "{hidden:?}");
        let gain = 1.0 - r.kl.held_out_extended_nats / r.kl.held_out_baseline_nats;
        assert!(gain >= 0.3, "{hidden:?}: gain {gain:.3}");
    }
}

#[test]
fn hidden_pixel_effects_are_named_and_fitted() {
    for hidden in HiddenPixel::EFFECTS {
        let c = pixel_case(hidden, 7000 + hidden as u64);
        let r = audit_illumination(&c.camera, &c.led, &c.samples, 255.0).unwrap();
        let top = r
            .findings
            .first()
            .unwrap_or_else(|| panic!("{hidden:?}: no finding"));
        assert_eq!(top.effect, hidden.name(), "{:?}", r.findings);
        let p = |k: &str| top.params[k].as_f64().unwrap();
        let t = &c.truth;
        match hidden {
            HiddenPixel::FillFactor => assert!((p("fill_factor") - t.fill_factor).abs() <= 0.1),
            HiddenPixel::DefocusBlur => assert!(rel(p("blur_px_at_1m"), t.blur_px_at_1m) <= 0.3),
            HiddenPixel::Saturation => assert!((p("level") - t.saturation_level).abs() <= 0.1),
            HiddenPixel::AmbientOffset => assert!((p("offset") - t.ambient_offset).abs() <= 0.05),
            _ => {}
        }
        // The held-out scores are mean negative log-likelihoods; minus the generating model's own
        // score they are KLs, and the extended model's is at least 30 % below the baseline's.
        let truth = held_out_nll(
            &c.camera,
            &c.led,
            &c.samples,
            &c.generating_model(),
            c.plateau_dn,
            PIXEL_NOISE_DN,
        );
        let (kl_base, kl_ext) = (
            r.kl.held_out_baseline_nats - truth,
            r.kl.held_out_extended_nats - truth,
        );
        assert!(
            kl_base > 0.0 && kl_ext <= 0.7 * kl_base,
            "{hidden:?}: KL baseline {kl_base}, extended {kl_ext}"
        );
    }
    for case in 0..2 {
        let c = pixel_case(HiddenPixel::Nothing, 8000 + case);
        let r = audit_illumination(&c.camera, &c.led, &c.samples, 255.0).unwrap();
        assert_eq!(r.verdict, Verdict::Consistent, "{:?}", r.findings);
    }
}

/// A small spot straddles whatever else the sensor does: clipping or a pedestal beside it are
/// both named, with their levels (a greedy search read the first as a fill factor and a pedestal).
#[test]
fn straddling_beside_clipping_or_a_pedestal_names_both() {
    use rand::SeedableRng;
    let straddling = PixelModel {
        random_position: true,
        ..PixelModel::PAPER
    };
    let cases = [
        (
            PixelModel {
                saturation_level: 0.7,
                ..straddling
            },
            "saturation",
        ),
        (
            PixelModel {
                ambient_offset: 0.15,
                ..straddling
            },
            "ambient_offset",
        ),
    ];
    for (truth, other) in cases {
        for seed in [2, 4] {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let c = pixel_case_of(truth, 200.0, &mut rng);
            let r = audit_illumination(&c.camera, &c.led, &c.samples, 255.0).unwrap();
            let named: Vec<&str> = r.findings.iter().map(|f| f.effect).collect();
            assert!(
                named.contains(&"pixel_straddle") && named.contains(&other),
                "{other}, seed {seed}: {named:?}"
            );
            let f = r.findings.iter().find(|f| f.effect == other).unwrap();
            match other {
                "saturation" => assert!((f.params["level"].as_f64().unwrap() - 0.7).abs() <= 0.1),
                _ => assert!((f.params["offset"].as_f64().unwrap() - 0.15).abs() <= 0.05),
            }
        }
    }
}

#[test]
fn bad_flows_are_refused_by_name() {
    let c = flow_case(Hidden::Nothing, 1, false).unwrap();
    let opts = FlowAuditOptions::default();
    let p = Progress::new();
    let mut nan = c.measured.clone();
    nan.dv[17] = f64::NAN;
    assert_eq!(
        audit_flows(&c.nominal, &nan, opts, &p).unwrap_err().field,
        "measured.dv[17]"
    );
    let short = Flows {
        du: c.measured.du[..100].to_vec(),
        dv: c.measured.dv[..100].to_vec(),
    };
    let mut s = c.nominal.clone();
    s.frames = 101;
    let e = audit_flows(&s, &short, opts, &p).unwrap_err();
    assert!(
        e.field == "measured" && e.message.contains("at least 256"),
        "{e}"
    );
    let mut s = c.nominal.clone();
    s.frames = 4000;
    assert_eq!(
        audit_flows(&s, &c.measured, opts, &p).unwrap_err().field,
        "scenario.frames"
    );
    // A measured speed of the wrong length, or one that stops, is refused by name.
    let pairs = c.measured.du.len();
    let mut s = c.nominal.clone();
    s.speed_profile_mps = Some(vec![8.0; pairs - 1].into());
    assert_eq!(
        audit_flows(&s, &c.measured, opts, &p).unwrap_err().field,
        "measured.speed_kmh"
    );
    let mut stop = vec![8.0; pairs];
    stop[40] = 0.0;
    s.speed_profile_mps = Some(stop.into());
    assert_eq!(
        audit_flows(&s, &c.measured, opts, &p).unwrap_err().field,
        "measured.speed_kmh[40]"
    );
    // A record a hundred times too large (mm for px, say): the model calibrated to it carries
    // the light out of the image, and the record, not the scenario, is named.
    let scaled = Flows {
        du: c.measured.du.iter().map(|x| 100.0 * x).collect(),
        dv: c.measured.dv.clone(),
    };
    let e = audit_flows(&c.nominal, &scaled, opts, &p).unwrap_err();
    assert!(
        e.field == "measured" && e.message.contains("check the record's units"),
        "{e}"
    );
}

/// An audit 60 m from the light of the flows in `csv`, refused naming `measured` and the
/// distance it needs.
fn refused_at_60_m(csv: &std::path::Path, needs: &str) {
    let e = run_job(
        json!({"kind": "audit", "scenario": {"link": "i2v", "distance_m": 60},
                           "measured": {"file": csv}}),
    )
    .unwrap_err();
    assert!(
        matches!(e, JobError::Invalid(ref s) if s.field == "measured"
            && s.message.contains(&format!("greater than {needs}"))),
        "{e}"
    );
}

#[test]
fn a_measured_speed_that_reaches_the_light_is_refused_naming_the_measurement() {
    let dir = tempfile::tempdir().unwrap();
    let c = flow_case(Hidden::Nothing, 2, false).unwrap();
    let flows = dir.path().join("sped.csv");
    let mut text = String::from("frame,du,dv,speed_kmh\n");
    for (k, (u, v)) in c.measured.du.iter().zip(&c.measured.dv).enumerate() {
        text += &format!("{k},{u},{v},60\n");
    }
    std::fs::write(&flows, text).unwrap();
    // 5 s at 60 km/h drive 83 m; the nominal 30 km/h would drive 42.
    refused_at_60_m(&flows, "84.4");
    // Far enough, it runs, and the result says at what speed.
    let out = run_job(
        json!({"kind": "audit", "scenario": {"link": "i2v", "distance_m": 120,
                                                          "seed": c.nominal.seed},
                             "measured": {"file": flows}}),
    )
    .unwrap();
    let mean = out["details"]["speed_kmh"]["mean"].as_f64().unwrap();
    assert!((mean - 60.0).abs() < 1e-9, "{mean}");

    // No speed column: 10 s at the nominal 30 km/h drive 83.3 m, past the light too (the
    // spec alone, at its default 5000 frames, stops short of it).
    let long = dir.path().join("long.csv");
    let mut text = String::from("frame,du,dv\n");
    for k in 0..2 * c.measured.du.len() {
        let i = k % c.measured.du.len();
        text += &format!("{k},{},{}\n", c.measured.du[i], c.measured.dv[i]);
    }
    std::fs::write(&long, text).unwrap();
    refused_at_60_m(&long, "84.4");
}

#[test]
fn bad_curves_are_refused_by_row() {
    let c = pixel_case(HiddenPixel::Nothing, 3);
    let mut swapped = c.samples.clone();
    swapped.swap(10, 20);
    let e = audit_illumination(&c.camera, &c.led, &swapped, 255.0).unwrap_err();
    assert!(
        e.message.starts_with("row 13:") && e.message.contains("increasing"),
        "{e}"
    );
    let mut negative = c.samples.clone();
    negative[0] = PeakSample {
        distance_m: -1.0,
        peak: 10.0,
    };
    let e = audit_illumination(&c.camera, &c.led, &negative, 255.0).unwrap_err();
    assert!(
        e.message
            .starts_with("row 2: distance_m = -1 must be positive"),
        "{e}"
    );
    let e = audit_illumination(&c.camera, &c.led, &c.samples, 127.0).unwrap_err();
    assert!(e.message.contains("bit depth"), "{e}");
}

#[test]
fn a_record_without_motion_and_an_unreachable_target_are_refused_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let still = dir.path().join("still.csv");
    let mut text = String::from("frame,du,dv\n");
    for k in 1..600 {
        text += &format!("{k},{},0\n", 0.1 * (k % 3) as f64);
    }
    std::fs::write(&still, text).unwrap();
    let invalid = |spec: serde_json::Value| match run_job(spec.clone()) {
        Err(JobError::Invalid(e)) => e,
        other => panic!("{spec}: {other:?}"),
    };
    let e =
        invalid(json!({"kind": "audit", "scenario": {"link": "i2v"}, "measured": {"file": still}}));
    assert_eq!(e.field, "measured.dv", "{e}");
    assert!(e.message.contains("every flow is 0 px"), "{e}");
    let e = invalid(
        json!({"kind": "calibrate", "scenario": {"link": "i2v"}, "measured": {"file": still}}),
    );
    assert_eq!(e.field, "measured", "{e}");
    assert!(e.message.contains("dv does not vary"), "{e}");
    // Variances the model reaches only by vibrating into the transmitter: the target's fault.
    let e = invalid(
        json!({"kind": "calibrate", "scenario": {"link": "i2v", "frames": 600},
        "target": {"du_variance_px2": 1e6, "dv_variance_px2": 1e6}}),
    );
    assert_eq!(e.field, "target", "{e}");
    assert!(
        e.message.contains("no vibration in the model's domain"),
        "{e}"
    );
    // A variance below what the axes not fitted give alone (v2v: both cars' bodies move du).
    let e = invalid(
        json!({"kind": "calibrate", "scenario": {"link": "v2v", "frames": 600},
        "target": {"du_variance_px2": 1e-9, "dv_variance_px2": 0.01},
        "fit_axes": ["camera.pitch", "camera.yaw"]}),
    );
    assert_eq!(e.field, "target", "{e}");
    assert!(e.message.contains("outside fit_axes already give"), "{e}");
}

/// The paper's V2I flows (0.023 px sd on du) rounded to its POC's 0.1 px grid are mostly 0: their
/// variance is a fifth below the motion's. A calibration to such a record must round its
/// simulations alike: at the record's own seed it then finds the record's own vibration (scale
/// 1), where matching continuous simulations found 0.89 on du and 1.10 on dv.
#[test]
fn calibrating_to_flows_on_the_paper_grid_rounds_the_simulations_alike() {
    let dir = tempfile::tempdir().unwrap();
    let data = run_job(json!({"kind": "simulate", "include_flows": true,
        "scenario": {"link": "v2i", "seed": 5}}))
    .unwrap();
    let round = |v: &serde_json::Value| (v.as_f64().unwrap() * 10.0).round() / 10.0;
    let mut text = String::from("frame,du,dv\n");
    let (du, dv) = (&data["flows"]["du"], &data["flows"]["dv"]);
    for k in 0..du.as_array().unwrap().len() {
        text += &format!("{k},{:.1},{:.1}\n", round(&du[k]), round(&dv[k]));
    }
    let flows = dir.path().join("v2i_grid.csv");
    std::fs::write(&flows, text).unwrap();
    let r = run_job(
        json!({"kind": "calibrate", "scenario": {"link": "v2i", "seed": 5},
        "measured": {"file": flows}}),
    )
    .unwrap();
    assert_eq!(r["fit"]["resolution_px"], 0.1);
    for axis in ["du", "dv"] {
        let scale = r["scale"][axis].as_f64().unwrap();
        assert!((scale - 1.0).abs() < 0.01, "{axis}: scale {scale}");
        let error = r["fit"][format!("relative_error_{axis}")].as_f64().unwrap();
        assert!(error.abs() < 1e-3, "{axis}: {error}");
    }
    // Started from a hundredth of the calibration example's amplitudes, whose simulation rounds
    // to 0 everywhere: the search still finds the default's road coefficients (the secant
    // through two zero variances stood still at scale 1 once).
    let mut spec: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(format!(
            "{}/examples/calibrate_v2i.json",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap(),
    )
    .unwrap();
    for axis in ["x", "y"] {
        let v = &mut spec["scenario"]["vibration"]["transmitter"][axis];
        for m in v["modes"].as_array_mut().unwrap() {
            m["amplitude_mm"] = json!(m["amplitude_mm"].as_f64().unwrap() * 0.01);
        }
        v["road_mm_per_sqrt_m"] = json!(0.01);
    }
    spec["scenario"]["seed"] = json!(5);
    spec.as_object_mut().unwrap().remove("target");
    spec["measured"] = json!({"file": flows});
    let r = run_job(spec).unwrap();
    for (axis, dof, want) in [("du", "x", 2.17525), ("dv", "y", 4.07696)] {
        let road = r["vibration"]["transmitter"][dof]["road_mm_per_sqrt_m"]
            .as_f64()
            .unwrap();
        assert!(
            (road / want - 1.0).abs() < 0.01,
            "{axis}: {road} for {want}"
        );
    }
}

/// A light whose image ends the record a few px inside the edge, where the experimenters
/// believe it on the axis: the fitted offset's runs may leave the image. The audit still
/// answers: a refit it cannot run is scored as the whole record's fit (and says so), an
/// extension it cannot run at all is reported, not claimed.
#[test]
fn an_offset_that_carries_the_light_out_of_the_image_in_some_runs_still_gets_an_audit() {
    let dir = tempfile::tempdir().unwrap();
    let audit = |seed: u64| {
        let data = run_job(json!({"kind": "simulate", "include_flows": true,
            "scenario": {"link": "i2v", "seed": seed, "led_offset_m": [2.6, 0]}}))
        .unwrap();
        let mut text = String::from("frame,du,dv\n");
        let (du, dv) = (&data["flows"]["du"], &data["flows"]["dv"]);
        for k in 0..du.as_array().unwrap().len() {
            text += &format!("{},{},{}\n", k + 1, du[k], dv[k]);
        }
        let flows = dir.path().join(format!("edge{seed}.csv"));
        std::fs::write(&flows, text).unwrap();
        run_job(
            json!({"kind": "audit", "scenario": {"link": "i2v", "seed": 7},
            "measured": {"file": flows}}),
        )
        .unwrap()
    };
    let refit_outside = audit(1);
    assert_eq!(refit_outside["findings"][0]["effect"], "transmitter_offset");
    assert_eq!(refit_outside["details"]["held_out_fit"], "whole_record");
    // Calibrated, the extension ran; some of its 32 KL runs did not (the audit failed before).
    let outside = audit(2);
    assert!(
        outside["findings"].as_array().unwrap().is_empty(),
        "{}",
        outside["findings"]
    );
    assert_eq!(outside["unexplained"][0]["signature"], "model_domain");
    assert!(outside["unexplained"][0]["evidence"]
        .as_str()
        .unwrap()
        .contains("takes the model out of its domain"));
}

fn run_job(spec: serde_json::Value) -> Result<serde_json::Value, JobError> {
    let spec = parse_job(&spec).map_err(JobError::Invalid)?;
    execute(
        &spec,
        &JobContext {
            sources: &LocalFiles,
            progress: &Progress::new(),
        },
    )
}

/// The record, not the scenario's default 5000 frames, sets how far the motion runs: an
/// offset that stays in the image over a 1000-frame record is audited, and the same offset
/// over a record long enough to carry it out is refused naming it. Calibrations alike.
#[test]
fn the_records_length_sets_the_geometry_checked() {
    let dir = tempfile::tempdir().unwrap();
    let c = flow_case(Hidden::Nothing, 2, false).unwrap();
    let write = |pairs: usize| {
        let path = dir.path().join(format!("flows-{pairs}.csv"));
        let mut text = String::from("frame,du,dv\n");
        for k in 0..pairs {
            text += &format!("{k},{},{}\n", c.measured.du[k], c.measured.dv[k]);
        }
        std::fs::write(&path, text).unwrap();
        path.display().to_string()
    };
    let (short, long) = (write(999), write(4999));
    let scenario = json!({"link": "i2v", "led_offset_m": [0, -2]});
    for kind in ["audit", "calibrate"] {
        let spec = |file: &str| {
            let mut spec = json!({"kind": kind, "scenario": scenario, "measured": {"file": file}});
            if kind == "audit" {
                spec["null_simulations"] = json!(8);
            }
            spec
        };
        run_job(spec(&short)).unwrap_or_else(|e| panic!("{kind}: {e}"));
        match run_job(spec(&long)) {
            Err(JobError::Invalid(e)) => {
                assert_eq!(e.field, "scenario.led_offset_m", "{kind}: {e}");
                assert!(e.message.contains("leaves the image"), "{kind}: {e}");
            }
            other => panic!("{kind}: {other:?}"),
        }
    }
}

#[test]
fn jobs_read_files_and_name_the_offending_field() {
    let dir = tempfile::tempdir().unwrap();
    let c = flow_case(Hidden::TransmitterOffset, 11, true).unwrap();
    let flows = dir.path().join("flows.csv");
    let mut text = String::from("frame,du,dv\n");
    for (k, (u, v)) in c.measured.du.iter().zip(&c.measured.dv).enumerate() {
        text += &format!("{k},{u:.1},{v:.1}\n");
    }
    std::fs::write(&flows, text).unwrap();
    let out = run_job(json!({"kind": "audit", "scenario": {"link": "i2v", "seed": c.nominal.seed}, "measured": {"file": flows}})).unwrap();
    assert_eq!(out["verdict"], "discrepant");
    assert_eq!(out["findings"][0]["effect"], "transmitter_offset");
    for f in [
        "baseline_nats",
        "extended_nats",
        "held_out_baseline_nats",
        "held_out_extended_nats",
    ] {
        assert!(out["kl"][f].is_number(), "{f}");
    }
    let e = run_job(json!({"kind": "audit", "scenario": {"link": "i2v", "frames": 3000}, "measured": {"file": flows}})).unwrap_err();
    assert!(
        matches!(e, JobError::Invalid(ref s) if s.field == "scenario.frames"),
        "{e}"
    );
    let e = run_job(json!({"kind": "audit", "scenario": {"link": "i2v"}, "measured": {"file": flows}, "null_simulations": 2})).unwrap_err();
    assert!(
        matches!(e, JobError::Invalid(ref s) if s.field == "null_simulations"),
        "{e}"
    );
    let rate = "gyro.sample_rate_hz";
    let lsb = "gyro.resolution_rad_s";
    for (gyro, field) in [
        (json!({"sample_rate_hz": 5000}), rate),
        (json!({"sample_rate_hz": 5}), rate),
        (json!({"sample_rate_hz": 0}), rate),
        (
            json!({"sample_rate_hz": 104.4, "resolution_rad_s": -1}),
            lsb,
        ),
        (
            json!({"sample_rate_hz": 104.4, "resolution_rad_s": 0.5}),
            lsb,
        ),
        // So fine a quantum would overflow the rounding: refused, not rounded by.
        (
            json!({"sample_rate_hz": 104.4, "resolution_rad_s": 1e-320}),
            lsb,
        ),
        (json!({"rate_hz": 104.4}), "gyro.rate_hz"),
    ] {
        let e = run_job(json!({"kind": "audit", "scenario": {"link": "i2v"}, "measured": {"file": flows}, "gyro": gyro})).unwrap_err();
        assert!(
            matches!(e, JobError::Invalid(ref s) if s.field == field),
            "{gyro}: {e}"
        );
    }
    let e = run_job(json!({"kind": "audit", "scenario": {"link": "i2v"},
        "measured": {"frames": {"file": "tests/data/photron/ball_12bit.cihx"}},
        "gyro": {"sample_rate_hz": 100}}))
    .unwrap_err();
    assert!(
        matches!(e, JobError::Invalid(ref s) if s.field == "gyro"),
        "{e}"
    );

    let curve = dir.path().join("peaks.csv");
    let p = pixel_case(HiddenPixel::Saturation, 2);
    let mut text = String::from("distance_m,peak\n");
    for s in &p.samples {
        text += &format!("{},{}\n", s.distance_m, s.peak);
    }
    std::fs::write(&curve, &text).unwrap();
    let out = run_job(json!({"kind": "illumination_audit", "measured": {"file": curve}})).unwrap();
    assert_eq!(out["findings"][0]["effect"], "saturation");
    let e =
        run_job(json!({"kind": "illumination_audit", "measured": {"file": curve}, "bit_depth": 6}))
            .unwrap_err();
    assert!(
        matches!(e, JobError::Invalid(ref s) if s.field == "measured" && s.message.contains("row")),
        "{e}"
    );
    let e = run_job(json!({"kind": "simulate", "scenario": {"link": "i2v", "vibration": {"camera": {"pitch": {"impulses": {"rate_hz": 900, "amplitude_mrad": 1}}}}}})).unwrap_err();
    assert!(
        matches!(e, JobError::Invalid(ref s) if s.field == "scenario.vibration.camera.pitch.impulses.rate_hz"),
        "{e}"
    );
    let e = run_job(json!({"kind": "simulate", "scenario": {"link": "i2v", "vibration": {"camera": {"yaw": {"resonance": {"freq_hz": 2, "damping_ratio": 1.5, "rms_mrad": 1}}}}}})).unwrap_err();
    assert!(
        matches!(e, JobError::Invalid(ref s) if s.field == "scenario.vibration.camera.yaw.resonance.damping_ratio"),
        "{e}"
    );
    let e = run_job(json!({"kind": "simulate", "scenario": {"link": "i2v", "vibration": {"camera": {"pitch": {"road_waviness": 9}}}}})).unwrap_err();
    assert!(
        matches!(e, JobError::Invalid(ref s) if s.field == "scenario.vibration.camera.pitch.road_waviness"),
        "{e}"
    );
    // A resonance the spec names is simulated: flows change, and the same seed repeats them.
    let spec = json!({"kind": "simulate", "scenario": {"link": "i2v", "vibration": {"camera": {"yaw": {"resonance": {"freq_hz": 2, "damping_ratio": 0.3, "rms_mrad": 1}}}}}});
    let (plain, with) = (
        run_job(json!({"kind": "simulate", "scenario": {"link": "i2v"}})).unwrap(),
        run_job(spec.clone()).unwrap(),
    );
    // du gains about the resonance's flow variance: (f_px 1 mrad)^2 times the flow/position
    // ratio squared; a 5 s record holds only ~6 independent samples of a 1.2 Hz band, so within
    // a factor of 3.
    let du_var = |r: &serde_json::Value| r["stats"]["du"]["variance_px2"].as_f64().unwrap();
    let f_px = occsim::physics::camera::Camera::default().focal_px();
    let ratio = occsim::audit::body_resonance::flow_rms_per_position_rms(2.0, 0.3, 1000.0);
    let expected = (f_px * 1e-3 * ratio).powi(2);
    let added = du_var(&with) - du_var(&plain);
    assert!(
        added > expected / 3.0 && added < 3.0 * expected,
        "{added} vs {expected}"
    );
    // Yaw moves v only to second order (the projection couples the axes slightly).
    let dv_var = |r: &serde_json::Value| r["stats"]["dv"]["variance_px2"].as_f64().unwrap();
    assert!(rel(dv_var(&with), dv_var(&plain)) < 1e-3);
    assert_eq!(with["stats"], run_job(spec).unwrap()["stats"]);
    let ext = run_job(json!({"kind": "illumination", "distances_m": [5, 20], "pixel_model": {"fill_factor": 0.5}})).unwrap();
    assert!(ext["rows"][1]["extended_peak_sd"].as_f64().unwrap() > 0.0);
    let _ = ImageAxis::U;
}

/// A flat LED seen 60 deg off its axis images at half its area when `led_foreshortening` says so:
/// the crossover comes sqrt(1/2) nearer (15.51 -> 10.97 m) and the near-field pixel is twice as
/// bright as the paper's at that angle; the result says which model ran.
#[test]
fn the_illumination_job_foreshortens_a_flat_led_when_asked() {
    let at = |foreshortening: bool| {
        run_job(
            json!({"kind": "illumination", "distances_m": [5], "irradiance_angle_deg": 60,
                       "led_foreshortening": foreshortening}),
        )
        .unwrap()
    };
    let (paper, flat) = (at(false), at(true));
    assert_eq!(flat["led_foreshortening"], true);
    assert_eq!(flat["irradiance_angle_deg"], 60.0);
    let crossover = |r: &serde_json::Value| r["crossover_distance_m"].as_f64().unwrap();
    assert!((crossover(&paper) - 15.509).abs() < 1e-3);
    assert!((crossover(&flat) - 10.966).abs() < 1e-3);
    let pixel = |r: &serde_json::Value| r["rows"][0]["dc_gain_pixel"].as_f64().unwrap();
    assert!((pixel(&flat) / pixel(&paper) - 2.0).abs() < 1e-9);
}

/// The audit of one dashcam IMU window (docs/real_data.md), through the IMU's gyro chain unless
/// `as_camera`.
fn audit_dashcam(window: u32, as_camera: bool) -> serde_json::Value {
    let mut spec: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(format!("examples/audit_comma2k19_{window}s.json")).unwrap(),
    )
    .unwrap();
    assert!(spec["gyro"].is_object());
    if as_camera {
        spec.as_object_mut().unwrap().remove("gyro");
    }
    run_job(spec).unwrap()
}

#[test]
fn the_dashcam_imu_is_audited_through_its_gyro_chain() {
    for window in [5, 30, 50] {
        let out = audit_dashcam(window, false);
        let findings = out["findings"].as_array().unwrap();
        // No transmitter in these data, and no yaw road steeper than the model's once the chain
        // is modelled (as a camera's flows it read as f^-4.3, below).
        assert!(
            findings.iter().all(|f| f["effect"] != "transmitter_offset"
                && (f["effect"] != "road_waviness"
                    || f["params"]["waviness"].as_f64().unwrap() < 2.0)),
            "{window} s: {findings:?}"
        );
        // The slow posture wander trends against the 1/z^2 regressor beyond the model's null but
        // not beyond the record's own noise: unexplained, not an offset.
        let unexplained = out["unexplained"].as_array().unwrap();
        if window != 30 {
            assert!(
                unexplained
                    .iter()
                    .any(|u| u["signature"] == "mean_flow_trend"),
                "{window} s: {unexplained:?}"
            );
        }
        // The yaw's variance triples within each window (speed, steering): a stationary model
        // cannot follow that, and it is said, not blamed on an effect. In the first two
        // windows the pitch band's slow beats explain dv's changing variance.
        let non_stationary = |axis: &str| {
            unexplained
                .iter()
                .any(|u| u["signature"] == format!("variance_change_{axis}"))
        };
        assert!(non_stationary("u"), "{window} s: {unexplained:?}");
        // The measured speed (the CSV's speed_kmh) changes by 20-34 % in the first two windows,
        // but the yaw's variance does not follow a power of it: speed is not named.
        let speed_signature = out["details"]["signatures"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["signature"] == "speed_variance_u")
            .cloned();
        assert!(findings.iter().all(|f| f["effect"] != "speed_amplitude"));
        let first_kmh = out["details"]["speed_kmh"]["first"].as_f64().unwrap();
        let expected = [(5, 52.85), (30, 60.78), (50, 64.26)];
        let want = expected.iter().find(|(w, _)| *w == window).unwrap().1;
        assert!((first_kmh - want).abs() < 0.1, "{window} s: {first_kmh}");
        match window {
            50 => assert!(speed_signature.is_none(), "a steady speed shows no slope"),
            _ => {
                let s = speed_signature.unwrap_or_else(|| panic!("{window} s"));
                assert!(
                    s["z"].as_f64().unwrap() < 5.0
                        && s["evidence"]
                            .as_str()
                            .unwrap()
                            .contains("own scatter allows"),
                    "{window} s: {s}"
                );
            }
        }
        if window == 50 {
            continue; // No band on v stands out there (spectral_peak_v z 3.7-4.5 over seeds 1-8).
        }
        let pitch = findings
            .iter()
            .find(|f| f["effect"] == "body_resonance" && f["params"]["axis"] == "v");
        if window == 30 {
            // Read with the maximum's exact tail, the 30 s window's band (4.2x the model near
            // 1.56 Hz) stands at z = 4.5 at seed 1, below the 5.05 a band's three parameters
            // need (claimed at 1 of 8 seeds, docs/real_data.md; z-scored as a normal against the
            // null's maxima it read 5.4 and was claimed): so the dv variance change it would
            // explain is said to be unexplained.
            let z = out["details"]["signatures"]
                .as_array()
                .unwrap()
                .iter()
                .find(|s| s["signature"] == "spectral_peak_v")
                .and_then(|s| s["z"].as_f64())
                .unwrap();
            assert!(
                pitch.is_none() && (3.5..5.05).contains(&z),
                "{z}: {findings:?}"
            );
            assert!(non_stationary("v"), "{unexplained:?}");
            continue;
        }
        assert!(!non_stationary("v"), "{window} s: {unexplained:?}");
        // The body's pitch mode is a road-excited band near 1.6 Hz, damping about 0.18, the top
        // finding, standing clear of its threshold at every seed (z 8.6-9.7 over seeds 1-8,
        // docs/real_data.md), and it fixes the held-out spectrum.
        let pitch = pitch.unwrap_or_else(|| panic!("{window} s: {findings:?}"));
        assert_eq!(&findings[0], pitch, "{window} s: {findings:?}");
        let near = pitch["evidence"]
            .as_str()
            .unwrap()
            .contains("within two of its standard errors");
        assert!(!near, "{pitch}");
        let f = pitch["params"]["freq_hz"].as_f64().unwrap();
        let zeta = pitch["params"]["damping_ratio"].as_f64().unwrap();
        assert!(
            (1.0..2.0).contains(&f) && (0.1..0.4).contains(&zeta),
            "{window} s: {pitch}"
        );
        let sp = &out["kl"]["spectral"];
        let (b, e) = (
            sp["held_out_baseline_nats"].as_f64().unwrap(),
            sp["held_out_extended_nats"].as_f64().unwrap(),
        );
        assert!(e < 0.7 * b, "{window} s: {sp}");
    }
    // Audited as if a camera had measured it, the gyro chain's low-pass reads as a yaw road
    // far steeper than the model's f^-2.
    let out = audit_dashcam(5, true);
    let yaw = out["findings"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["effect"] == "road_waviness" && f["params"]["axis"] == "u")
        .cloned()
        .unwrap_or_else(|| panic!("{}", out["findings"]));
    let w = yaw["params"]["waviness"].as_f64().unwrap();
    assert!((3.5..5.5).contains(&w), "{yaw}");
}

#[test]
fn an_axis_with_road_impulses_is_calibrated_on_its_core() {
    // Matching the total variance let the record's Poisson count of kicks rescale the Gaussian
    // road term (0.79 for this case's first half, whose true scale is 1).
    use occsim::audit::model::{calibrate, split_seed};
    let c = flow_case(Hidden::RoadImpulses, 4001, false).unwrap();
    let truth = c.truth.clone().unwrap();
    let seeds: Vec<u64> = (0..4).map(|i| split_seed(c.nominal.seed, i)).collect();
    let half = c.measured.du.len() / 2;
    let m = calibrate(
        &c.nominal,
        &[truth],
        &c.measured,
        0..half,
        &seeds,
        Default::default(),
    )
    .unwrap();
    for k in [m.scale_u, m.scale_v] {
        assert!((k - 1.0).abs() < 0.1, "{m:?}");
    }
}

#[test]
fn impulses_on_an_axis_whose_road_grows_with_the_speed_are_both_named_and_refitted_on_the_first_half(
) {
    // A steep speed law puts a ramp's largest flows at its fast end; the impulses are re-tested
    // against the model with the fitted exponent, and the held-out refit counts the first half's
    // kicks against that model's first half (kicks come per metre driven, so the first half's
    // rate follows its speed).
    for (case, (from_kmh, to_kmh)) in [(20.0, 40.0), (40.0, 20.0)].into_iter().enumerate() {
        let mut nominal = occsim::physics::defaults::scenario(occsim::physics::scenario::Link::I2v);
        nominal.seed = 300 + case as u64;
        let pairs = nominal.frames as usize - 1;
        let ramp = |k: usize| from_kmh + (to_kmh - from_kmh) * k as f64 / (pairs - 1) as f64;
        nominal.speed_profile_mps = Some((0..pairs).map(|k| ramp(k) / 3.6).collect());
        nominal.distance_m += 20.0;
        let mut actual = nominal.clone();
        let axis = ImageAxis::V;
        Effect::SpeedAmplitude {
            exponent: 1.8,
            axis,
        }
        .apply(&mut actual);
        Effect::RoadImpulses {
            rate_hz: 6.0,
            amplitude_px: 3.0,
            axis,
        }
        .apply(&mut actual);
        let measured = simulate(&actual, 5000 + case as u64, Measurement::default()).unwrap();
        let r = audit_flows(
            &nominal,
            &measured,
            FlowAuditOptions::default(),
            &Progress::new(),
        )
        .unwrap();
        let named: Vec<&str> = r.findings.iter().map(|f| f.effect).collect();
        assert!(
            named.contains(&"road_impulses") && named.contains(&"speed_amplitude"),
            "case {case}: {named:?}"
        );
        let held = r.details["held_out_effects"].as_array().unwrap();
        let rate = held
            .iter()
            .find(|e| e["effect"] == "road_impulses")
            .map(|e| e["params"]["rate_hz"].as_f64().unwrap())
            .unwrap();
        // The first half's mean speed against the nominal (the record's mean, 30 km/h).
        let first_half_kmh = (ramp(0) + ramp(pairs / 2)) / 2.0;
        let expected = 6.0 * first_half_kmh / nominal.speed_kmh;
        assert!(
            (rate / expected - 1.0).abs() < 0.5,
            "case {case}: held-out rate {rate:.2} Hz, expected about {expected:.2}"
        );
    }
}

#[test]
fn the_illumination_audit_example_finds_the_fill_factor_its_curve_was_made_with() {
    // examples/peaks_synthetic_fill_factor.csv is `pixel_case(FillFactor, 5)` (docs/audit.md).
    let p = pixel_case(HiddenPixel::FillFactor, 5);
    let text = std::fs::read_to_string("examples/peaks_synthetic_fill_factor.csv").unwrap();
    let rows: Vec<&str> = text.lines().skip(1).collect();
    assert_eq!(rows.len(), p.samples.len());
    for (row, s) in rows.iter().zip(&p.samples) {
        assert_eq!(*row, format!("{},{}", s.distance_m, s.peak));
    }
    let spec = std::fs::read_to_string("examples/illumination_audit_synthetic.json").unwrap();
    let out = run_job(serde_json::from_str(&spec).unwrap()).unwrap();
    let top = &out["findings"][0];
    assert_eq!(top["effect"], "fill_factor", "{out}");
    let fitted = top["params"]["fill_factor"].as_f64().unwrap();
    assert!(
        (fitted - p.truth.fill_factor).abs() <= 0.1,
        "{fitted} vs {}",
        p.truth.fill_factor
    );
}

/// Roll couples du and dv in proportion to where the image is. A transmitter 2 m right and 1 m
/// up, audited against an on-axis nominal (which gives roll no lever at all), is found at its
/// offset, and the roll is read at the fitted offset's image position, within 30 %.
#[test]
fn roll_is_read_where_a_fitted_offset_puts_the_image() {
    let c = flow_case(
        Hidden::CameraRoll,
        1000 * Hidden::CameraRoll as u64 + 3,
        false,
    )
    .unwrap();
    let truth = c.truth.clone().unwrap();
    let Effect::CameraRoll { rms_mrad } = truth else {
        panic!("{truth:?}")
    };
    let mut on_axis = c.nominal.clone();
    on_axis.led_offset_m = [0.0, 0.0];
    let r = audit_flows(
        &on_axis,
        &c.measured,
        FlowAuditOptions::default(),
        &Progress::new(),
    )
    .unwrap();
    let named: Vec<&str> = r.findings.iter().map(|f| f.effect).collect();
    let offset = r
        .findings
        .iter()
        .find(|f| f.effect == "transmitter_offset")
        .unwrap_or_else(|| panic!("no offset in {named:?}"));
    let (x, y) = (
        offset.params["x_m"].as_f64().unwrap(),
        offset.params["y_m"].as_f64().unwrap(),
    );
    assert!(
        rel(x, 2.0) < 0.25 && rel(y, 1.0) < 0.25,
        "offset ({x}, {y})"
    );
    let roll = r
        .findings
        .iter()
        .find(|f| f.effect == "camera_roll")
        .unwrap_or_else(|| panic!("no roll in {named:?}"));
    let fitted = roll.params["rms_mrad"].as_f64().unwrap();
    assert!(
        rel(fitted, rms_mrad) < 0.3,
        "roll {fitted} mrad for {rms_mrad}"
    );
}
