//! The blind audit benchmark: hides each catalogued effect in otherwise baseline data (the
//! generator of `occsim::audit::blind`), runs the audit blind and prints detection rates,
//! parameter errors, held-out KL gains, the consistent rate on clean data and the time per
//! audit on one thread. `cargo bench --bench audit_blind -- [cases per effect, default 20] [flows|illumination]
//! [effects=RoadWaviness,Nothing] [gyro=104.4]` (`effects=` keeps only the named flow effects;
//! `gyro=` measures every case's flows with a gyro of that rate, as an IMU would, and audits
//! them through its chain; `frames=` records that many frames instead of 5000; `link=v2v` draws
//! the cases on the v2v default, whose 30 m spacing does not change with the record's length).

use std::time::Instant;

use occsim::audit::blind::{
    damping_within, measured_case_on, params_within_tolerance, pixel_case, pixel_case_of, Hidden,
    HiddenPixel, PIXEL_NOISE_DN,
};
use occsim::audit::illumination::held_out_nll;
use occsim::audit::model::{
    calibrate, detect_resolution_px, simulate, split_seed, Effect, Measurement,
};
use occsim::audit::KL_SIMULATIONS;
use occsim::audit::{audit_flows, audit_illumination, FlowAuditOptions, Verdict};
use occsim::measure::sampling::Gyro;
use occsim::physics::motion::Flows;
use occsim::physics::pixel_aperture::PixelModel;
use occsim::progress::Progress;
use occsim::stats::kl_flows;
use rand::{Rng, SeedableRng};

fn rel(a: f64, b: f64) -> f64 {
    (a / b - 1.0).abs()
}

/// CPU time of the calling thread (Linux schedstat), s: the machine is shared, so wall time
/// alone overstates what one audit costs on one core. NaN where unavailable.
fn thread_cpu_s() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|t| t.split_whitespace().next()?.parse::<f64>().ok())
        .map_or(f64::NAN, |ns| ns * 1e-9)
}

/// The audit's calibration seeds (`FlowAuditOptions::default`: 4 split from the scenario seed).
fn calibration_seeds(case: &occsim::audit::blind::FlowCase) -> Vec<u64> {
    (0..4).map(|i| split_seed(case.nominal.seed, i)).collect()
}

fn main() {
    let cases: u64 = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(20);
    // `flows` or `illumination` runs only that part.
    let only: Option<String> = std::env::args()
        .skip(1)
        .find(|a| a == "flows" || a == "illumination");
    let effects: Option<Vec<String>> = std::env::args().skip(1).find_map(|a| {
        a.strip_prefix("effects=")
            .map(|l| l.split(',').map(String::from).collect())
    });
    let gyro: Option<Gyro> = std::env::args().skip(1).find_map(|a| {
        a.strip_prefix("gyro=").map(|r| Gyro {
            sample_rate_hz: r.parse().expect("gyro=<sample rate in Hz>"),
            resolution_px: 0.0,
        })
    });
    let frames: u32 = std::env::args()
        .skip(1)
        .find_map(|a| {
            a.strip_prefix("frames=")
                .map(|n| n.parse().expect("frames=<count>"))
        })
        .unwrap_or(
            occsim::physics::defaults::scenario(occsim::physics::scenario::Link::I2v).frames,
        );
    // `link=v2v` draws the same cases on the v2v default (30 m spacing at any length).
    let link = match std::env::args()
        .skip(1)
        .find_map(|a| a.strip_prefix("link=").map(String::from))
    {
        Some(l) if l == "v2v" => occsim::physics::scenario::Link::V2v,
        Some(l) if l == "i2v" => occsim::physics::scenario::Link::I2v,
        Some(l) => panic!("link=i2v|v2v, got {l}"),
        None => occsim::physics::scenario::Link::I2v,
    };
    let measurement = |quantised: bool| Measurement {
        resolution_px: if quantised { 0.1 } else { 0.0 },
        gyro,
        bridged: &[],
    };
    let null_simulations: usize = std::env::args()
        .skip(1)
        .find_map(|a| {
            a.strip_prefix("nulls=")
                .map(|n| n.parse().expect("nulls=<count>"))
        })
        .unwrap_or(FlowAuditOptions::default().null_simulations);
    let options = FlowAuditOptions {
        gyro,
        null_simulations,
        ..FlowAuditOptions::default()
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let progress = Progress::new();
    pool.install(|| {
        for quantised in [false, true].into_iter().filter(|_| only.as_deref() != Some("illumination")) {
            println!("== flows ({})", if quantised { "quantised to 0.1 px" } else { "continuous" });
            for hidden in Hidden::EFFECTS.into_iter().chain(Hidden::CLEAN).filter(|h| {
                effects.as_ref().is_none_or(|l| l.contains(&format!("{h:?}")))
            }) {
                let (mut named, mut params, mut gain, mut consistent) = (0, 0, 0, 0);
                // Cases reporting a line above the band, which no hidden effect puts there.
                let mut lines_above = 0;
                let mut gains = Vec::new();
                let mut floored_gains = Vec::new();
                let mut true_gains = Vec::new();
                let mut spectral_gains = Vec::new();
                let mut marginal_gains = Vec::new();
                let mut seconds = Vec::new();
                let mut cpu_seconds = Vec::new();
                let mut band = [0u32; 4];
                let mut band_sd = Vec::new();
                let mut waviness_errors: Vec<f64> = Vec::new();
                for c in 0..cases {
                    let case = measured_case_on(hidden, 1000 * hidden as u64 + c, measurement(quantised), frames, link).expect("case");
                    let (t, cpu) = (Instant::now(), thread_cpu_s());
                    let r = audit_flows(&case.nominal, &case.measured, options, &progress)
                        .expect("audit");
                    seconds.push(t.elapsed().as_secs_f64());
                    cpu_seconds.push(thread_cpu_s() - cpu);
                    consistent += (r.verdict == Verdict::Consistent) as u32;
                    lines_above += r
                        .unexplained
                        .iter()
                        .any(|u| u.signature.starts_with("line_above_band"))
                        as u32;
                    if let Some(truth) = &case.truth {
                        let top = r.findings.first();
                        if top.is_some_and(|f| f.effect == truth.name()) {
                            named += 1;
                        }
                        if let Some(f) = r.findings.iter().find(|f| f.effect == truth.name()) {
                            params += params_within_tolerance(truth, &f.params) as u32;
                            // A band's parameters one by one, and the damping's two criteria.
                            if let Effect::BodyResonance { freq_hz, damping_ratio, rms_px, .. } = *truth {
                                let p = |k: &str| f.params[k].as_f64().unwrap_or(f64::NAN);
                                band[0] += (rel(p("freq_hz"), freq_hz) <= 0.1) as u32;
                                band[1] += (rel(p("damping_ratio"), damping_ratio) <= 0.3) as u32;
                                band[2] += damping_within(p("damping_ratio"), damping_ratio, p("damping_ratio_sd")) as u32;
                                band[3] += (rel(p("rms_px"), rms_px) <= 0.3) as u32;
                                band_sd.push(p("damping_ratio_sd") / p("damping_ratio"));
                            }
                            if let Effect::RoadWaviness { waviness, .. } = *truth {
                                waviness_errors.push(f.params["waviness"].as_f64().unwrap_or(f64::NAN) - waviness);
                            }
                            if let Effect::SpeedAmplitude { exponent, .. } = *truth {
                                waviness_errors.push(f.params["exponent"].as_f64().unwrap_or(f64::NAN) - exponent);
                            }
                        }
                        let g = 1.0 - r.kl.held_out_extended_nats / r.kl.held_out_baseline_nats;
                        gains.push(g);
                        gain += (g >= 0.3) as u32;
                        // In addition (not the acceptance): the same gain in the divergence of
                        // the spectral shapes, which sees what a histogram cannot.
                        let m = r.kl.marginal.expect("flow audits score the marginals");
                        marginal_gains.push(1.0 - (m.du.held_out_extended_nats + m.dv.held_out_extended_nats)
                            / (m.du.held_out_baseline_nats + m.dv.held_out_baseline_nats));
                        let sp = r.kl.spectral.expect("flow audits score spectra");
                        spectral_gains.push(1.0 - sp.held_out_extended_nats / sp.held_out_baseline_nats);
                        // In addition (not the acceptance): the gain above each model's simulated
                        // sampling floor (what a record of the model itself scores). A baseline
                        // within two sds of its floor is a misfit the histogram cannot show: no gain.
                        let fl = r.kl.sampling_floor.expect("flow audits simulate the floor");
                        let above_b = r.kl.held_out_baseline_nats - fl.held_out_baseline.mean_nats;
                        let above_e = (r.kl.held_out_extended_nats - fl.held_out_extended.mean_nats).max(0.0);
                        let shown = above_b > 2.0 * fl.held_out_baseline.sd_nats;
                        floored_gains.push(if shown { 1.0 - above_e / above_b } else { f64::NAN });
                        let half = case.measured.du.len() / 2;
                        let held = (&case.measured.du[half..], &case.measured.dv[half..]);
                        // The true effect, calibrated on the first half like the audit's own
                        // refit and scored the same way: what the figure allows at best.
                        let true_ext = calibrate(&case.nominal, std::slice::from_ref(truth), &case.measured, 0..half, &calibration_seeds(&case), measurement(false)).expect("calibrate");
                        let s = true_ext.scenario(&case.nominal);
                        let res = Measurement { resolution_px: detect_resolution_px(&case.measured, &[]), gyro, bridged: &[] };
                        let mut pooled = Flows::default();
                        for i in 0..KL_SIMULATIONS {
                            let f = simulate(&s, split_seed(case.nominal.seed, 3000 + i as u64), res).expect("simulate");
                            pooled.du.extend_from_slice(&f.du[half..]);
                            pooled.dv.extend_from_slice(&f.dv[half..]);
                        }
                        let true_kl = kl_flows(held, (&pooled.du, &pooled.dv)).kl_nats;
                        true_gains.push(1.0 - true_kl / r.kl.held_out_baseline_nats);
                        if g < 0.3 {
                            println!("   held-out KL gain {:.1} % in case {c}: truth {truth:?}", 100.0 * g);
                        }
                        if top.is_none_or(|f| f.effect != truth.name()) || !params_within_tolerance(truth, &top.unwrap().params) {
                            println!("   miss case {c}: truth {:?} findings {}", truth, serde_json::to_string(&r.findings.iter().map(|f| (f.effect, f.z, &f.params)).collect::<Vec<_>>()).unwrap());
                        }
                    } else if r.verdict != Verdict::Consistent {
                        println!("   false alarm case {c}: {} / {}", serde_json::to_string(&r.findings.iter().map(|f| (f.effect, f.z)).collect::<Vec<_>>()).unwrap(), serde_json::to_string(&r.unexplained.iter().map(|u| (u.signature, u.z)).collect::<Vec<_>>()).unwrap());
                    }
                }
                let pct = |k: u32| 100.0 * k as f64 / cases as f64;
                seconds.sort_by(f64::total_cmp);
                cpu_seconds.sort_by(f64::total_cmp);
                let median = |x: &mut Vec<f64>| if x.is_empty() { f64::NAN } else {
                    x.sort_by(f64::total_cmp);
                    x[x.len() / 2]
                };
                let floored_pass = floored_gains.iter().filter(|g| **g >= 0.3).count() as u32;
                let at_floor = floored_gains.iter().filter(|g| g.is_nan()).count() as u32;
                let median_gain = median(&mut gains);
                let true_pass = true_gains.iter().filter(|g| **g >= 0.3).count() as u32;
                let median_true = median(&mut true_gains);
                let marginal_pass = marginal_gains.iter().filter(|g| **g >= 0.3).count() as u32;
                let median_marginal = median(&mut marginal_gains);
                let spectral_pass = spectral_gains.iter().filter(|g| **g >= 0.3).count() as u32;
                let median_spectral = median(&mut spectral_gains);
                if hidden == Hidden::BodyResonance {
                    println!(
                        "{:<18} freq +-10 % in {:>5.1} %, damping +-30 % in {:>5.1} % (within 30 % or 2 reported sd, at most 60 %: {:>5.1} %; median reported sd {:>5.1} % of the value), rms +-30 % in {:>5.1} %",
                        format!("{hidden:?}"), pct(band[0]), pct(band[1]), pct(band[2]), 100.0 * median(&mut band_sd), pct(band[3])
                    );
                }
                if matches!(hidden, Hidden::RoadWaviness | Hidden::SpeedAmplitude) {
                    let rms = (waviness_errors.iter().map(|e| e * e).sum::<f64>() / waviness_errors.len().max(1) as f64).sqrt();
                    let mean = waviness_errors.iter().sum::<f64>() / waviness_errors.len().max(1) as f64;
                    println!(
                        "{:<18} waviness or exponent error (fitted - true) over {} found: mean {mean:+.3}, rms {rms:.3}",
                        format!("{hidden:?}"), waviness_errors.len()
                    );
                }
                if !Hidden::CLEAN.contains(&hidden) {
                    println!(
                        "{:<18} held-out spectral-shape gain >= 30 % in {:>5.1} % (median {:>5.1} %); 1-D KL (du + dv) gain >= 30 % in {:>5.1} % (median {:>5.1} %)",
                        format!("{hidden:?}"), pct(spectral_pass), 100.0 * median_spectral, pct(marginal_pass), 100.0 * median_marginal
                    );
                }
                println!(
                    "{:<18} named {:>5.1} %  params {:>5.1} %  held-out KL gain >= 30 % in {:>5.1} % (median gain {:>5.1} %; above the sampling floor >= 30 % in {:>5.1} %, baseline within 2 sd of its floor in {:>5.1} %; true effect: >= 30 % in {:>5.1} %, median {:>5.1} %)  consistent {:>5.1} %  audit s median {:.3} max {:.3} (cpu median {:.3} max {:.3})",
                    format!("{hidden:?}"), pct(named), pct(params), pct(gain), 100.0 * median_gain, pct(floored_pass), pct(at_floor), pct(true_pass), 100.0 * median_true, pct(consistent), seconds[seconds.len() / 2], seconds[seconds.len() - 1],
                    cpu_seconds[cpu_seconds.len() / 2], cpu_seconds[cpu_seconds.len() - 1]
                );
                println!(
                    "{:<18} a line above the band (unexplained) in {:>5.1} %",
                    format!("{hidden:?}"),
                    pct(lines_above)
                );
            }
        }
        if only.as_deref() == Some("flows") {
            return;
        }
        println!("== illumination");
        for hidden in HiddenPixel::EFFECTS.into_iter().chain([HiddenPixel::Nothing]) {
            let (mut named, mut params, mut consistent) = (0, 0, 0);
            let mut gains = Vec::new();
            for c in 0..cases {
                let case = pixel_case(hidden, 5000 + 100 * hidden as u64 + c);
                let r = audit_illumination(&case.camera, &case.led, &case.samples, 255.0).expect("audit");
                consistent += (r.verdict == Verdict::Consistent) as u32;
                let top = r.findings.first();
                let ok_name = top.is_some_and(|f| f.effect == hidden.name());
                named += ok_name as u32;
                let t = &case.truth;
                let p = |k: &str| top.and_then(|f| f.params[k].as_f64()).unwrap_or(f64::NAN);
                let ok_params = ok_name && match hidden {
                    HiddenPixel::FillFactor => (p("fill_factor") - t.fill_factor).abs() <= 0.1,
                    HiddenPixel::DefocusBlur => rel(p("blur_px_at_1m"), t.blur_px_at_1m) <= 0.3,
                    HiddenPixel::Saturation => (p("level") - t.saturation_level).abs() <= 0.1,
                    HiddenPixel::AmbientOffset => (p("offset") - t.ambient_offset).abs() <= 0.05,
                    _ => true,
                };
                params += ok_params as u32;
                // Held-out KL: the audit's held-out scores are mean negative log-likelihoods;
                // minus the generator's own score of the same samples they are KLs.
                let truth_nll = held_out_nll(&case.camera, &case.led, &case.samples, &case.generating_model(), case.plateau_dn, PIXEL_NOISE_DN);
                let kl_base = r.kl.held_out_baseline_nats - truth_nll;
                let kl_ext = (r.kl.held_out_extended_nats - truth_nll).max(0.0);
                if hidden != HiddenPixel::Nothing {
                    let g = if kl_base > 0.0 { 1.0 - kl_ext / kl_base } else { f64::NAN };
                    if g.is_nan() || g < 0.3 {
                        println!("   held-out KL gain {:.1} % in case {c}: KL baseline {kl_base:.4}, extended {kl_ext:.4} nats; truth {t:?}, plateau {:.0} DN", 100.0 * g, case.plateau_dn);
                    }
                    gains.push(g);
                }
                if hidden != HiddenPixel::Nothing && !ok_params {
                    println!("   miss case {c}: truth {:?} findings {}", t, serde_json::to_string(&r.findings.iter().map(|f| (f.effect, f.confidence, &f.params)).collect::<Vec<_>>()).unwrap());
                }
                if hidden == HiddenPixel::Nothing && r.verdict != Verdict::Consistent {
                    println!("   false alarm case {c}: {}", serde_json::to_string(&r.findings.iter().map(|f| (f.effect, f.confidence, &f.params)).collect::<Vec<_>>()).unwrap());
                }
            }
            let pct = |k: u32| 100.0 * k as f64 / cases as f64;
            let gain_pass = gains.iter().filter(|g| **g >= 0.3).count() as u32;
            gains.sort_by(f64::total_cmp);
            let median_gain = gains.get(gains.len() / 2).copied().unwrap_or(f64::NAN);
            println!("{:<18} named {:>5.1} %  params {:>5.1} %  held-out KL gain >= 30 % in {:>5.1} % (median {:>5.1} %)  consistent {:>5.1} %", hidden.name(), pct(named), pct(params), pct(gain_pass), 100.0 * median_gain, pct(consistent));
        }
        // Straddling with another effect: a small spot always straddles, whatever else the
        // sensor does. Both must be named (in any order), the other's level within tolerance.
        println!("== illumination, straddling combined");
        for other in [HiddenPixel::Saturation, HiddenPixel::AmbientOffset] {
            let (mut both, mut params, mut extra) = (0, 0, 0);
            for c in 0..cases {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9000 + 100 * other as u64 + c);
                let mut truth = PixelModel { random_position: true, ..PixelModel::PAPER };
                match other {
                    HiddenPixel::Saturation => truth.saturation_level = rng.gen_range(0.5..0.85),
                    _ => truth.ambient_offset = rng.gen_range(0.05..0.3),
                }
                let plateau_dn = rng.gen_range(150.0..220.0);
                let case = pixel_case_of(truth, plateau_dn, &mut rng);
                let r = audit_illumination(&case.camera, &case.led, &case.samples, 255.0).expect("audit");
                let named: Vec<&str> = r.findings.iter().map(|f| f.effect).collect();
                let ok = named.contains(&"pixel_straddle") && named.contains(&other.name());
                both += ok as u32;
                let f = r.findings.iter().find(|f| f.effect == other.name());
                let p = |k: &str| f.and_then(|f| f.params[k].as_f64()).unwrap_or(f64::NAN);
                let ok_params = ok && match other {
                    HiddenPixel::Saturation => (p("level") - truth.saturation_level).abs() <= 0.1,
                    _ => (p("offset") - truth.ambient_offset).abs() <= 0.05,
                };
                params += ok_params as u32;
                extra += (named.len() > 2) as u32;
                if !ok_params || named.len() > 2 {
                    println!("   case {c}: truth {truth:?} findings {}", serde_json::to_string(&r.findings.iter().map(|f| (f.effect, f.confidence, &f.params)).collect::<Vec<_>>()).unwrap());
                }
            }
            let pct = |k: u32| 100.0 * k as f64 / cases as f64;
            println!("pixel_straddle + {:<15} both named {:>5.1} %  params {:>5.1} %  an effect more {:>5.1} %", other.name(), pct(both), pct(params), pct(extra));
        }
    });
}
