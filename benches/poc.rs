//! Accuracy and speed of occsim's POC, single thread, on the peer benchmark's scenes rendered
//! by this bench (same physics as `../shared/bench/poc_peer.py`: area-integrated emitters,
//! Gaussian PSF 0.8 px, 6 DN background, peak 200 DN, shot variance 0.05 x signal, read noise
//! 1 DN, shifts uniform in +-1.5 px as a reflected random walk) and on frames the peer script
//! dumped (`--peer DIR` with DIR/frames.npy and DIR/truth.csv), plus the end-to-end tracking of
//! a 5000-frame 512x1024 8-bit record streamed from a file (`--e2e`).
//!
//!     cargo bench --bench poc                 # own scenes
//!     cargo bench --bench poc -- --peer DIR   # the peer's dumped frames
//!     cargo bench --bench poc -- --e2e        # the 5000-frame record (writes 2.6 GB to /tmp)
//!     cargo bench --bench poc -- --only "array 64x64"   # own scenes whose label matches
//!     cargo bench --bench poc -- --peer DIR --only continuous   # without paper_grid
//!
//! Pairs/s counts each frame transformed once (frames stream: each frame's spectrum serves two
//! pairs), reading the 8-bit pixels included; RMSE is over both axes, as the peer reports it.

use std::time::Instant;

use occsim::measure::frames::FrameSource;
use occsim::measure::npy::{write_npy, NpyReader};
use occsim::measure::poc::{Poc, PocConfig};
use occsim::measure::render::pixel_profiles;
use occsim::measure::track::{track, TrackOptions};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

const PSF_SIGMA: f64 = 0.8;
const MAX_STEP: f64 = 1.5;

struct Sequence {
    w: usize,
    h: usize,
    frames: Vec<Vec<u16>>,
    du: Vec<f64>,
    dv: Vec<f64>,
}

/// The peer's scenes: "blob" (3 px square LED + 8 % halo of sigma 3 px) or "array" (32 x 32
/// LEDs, 15 mm pitch, 5 mm LEDs, f = 35 mm, 10 um pixels, at the distance that makes the array
/// span 55 % of the ROI, 20..100 m; +-5 % fixed LED non-uniformity).
fn sequence(scene: &str, w: usize, h: usize, n: usize, seed: u64) -> Sequence {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (d, n_led) = (
        (32.0 * 35e-3 * 15e-3 / (0.55 * w.min(h) as f64 * 1e-5)).clamp(20.0, 100.0),
        32usize,
    );
    let pitch = 35e-3 * 15e-3 / (d * 1e-5);
    let led_side = 35e-3 * 5e-3 * (std::f64::consts::PI / 4.0).sqrt() / (d * 1e-5);
    let amp: Vec<f64> = (0..n_led * n_led)
        .map(|_| 1.0 + 0.05 * (2.0 * rng.gen::<f64>() - 1.0))
        .collect();
    let extent = if scene == "blob" {
        1.5 + 9.0
    } else {
        0.5 * pitch * (n_led as f64 - 1.0) + 0.5 * led_side + 3.0 * PSF_SIGMA
    };
    let render = |x: f64, y: f64| -> Vec<f64> {
        if scene == "blob" {
            let core = |side: f64, sigma: f64| {
                let px = pixel_profiles(w, &[x], side, sigma).remove(0);
                let py = pixel_profiles(h, &[y], side, sigma).remove(0);
                (px, py)
            };
            let (cx, cy) = core(3.0, PSF_SIGMA);
            let (hx, hy) = core(0.0, 3.0);
            let mut img = vec![0.0; w * h];
            for r in 0..h {
                for c in 0..w {
                    img[r * w + c] = 0.92 * cx[c] * cy[r] + 0.08 * 9.0 * hx[c] * hy[r];
                }
            }
            img
        } else {
            let k: Vec<f64> = (0..n_led)
                .map(|i| i as f64 - 0.5 * (n_led as f64 - 1.0))
                .collect();
            let px = pixel_profiles(
                w,
                &k.iter().map(|k| x + k * pitch).collect::<Vec<_>>(),
                led_side,
                PSF_SIGMA,
            );
            let py = pixel_profiles(
                h,
                &k.iter().map(|k| y + k * pitch).collect::<Vec<_>>(),
                led_side,
                PSF_SIGMA,
            );
            // img = Py^T A Px
            let mut ax = vec![0.0; n_led * w];
            for i in 0..n_led {
                for j in 0..n_led {
                    let a = amp[i * n_led + j];
                    for c in 0..w {
                        ax[i * w + c] += a * px[j][c];
                    }
                }
            }
            let mut img = vec![0.0; w * h];
            for i in 0..n_led {
                for r in 0..h {
                    let f = py[i][r];
                    if f == 0.0 {
                        continue;
                    }
                    for c in 0..w {
                        img[r * w + c] += f * ax[i * w + c];
                    }
                }
            }
            img
        }
    };
    let (cx0, cy0) = (0.5 * (w as f64 - 1.0), 0.5 * (h as f64 - 1.0));
    let room = |size: usize| {
        (0.5 * size as f64 - extent - MAX_STEP - 1.0)
            .max(0.0)
            .min((0.08 * size as f64).max(2.0))
    };
    let (rx, ry) = (room(w), room(h));
    let mut pos = vec![(
        cx0 + rng.gen_range(-0.5..0.5),
        cy0 + rng.gen_range(-0.5..0.5),
    )];
    let (mut du, mut dv) = (Vec::new(), Vec::new());
    for _ in 1..n {
        let (x, y) = *pos.last().unwrap();
        let mut step = |p: f64, c0: f64, room: f64| {
            let s: f64 = rng.gen_range(-MAX_STEP..MAX_STEP);
            if (p + s - c0).abs() > room {
                -s
            } else {
                s
            }
        };
        let (sx, sy) = (step(x, cx0, rx), step(y, cy0, ry));
        du.push(sx);
        dv.push(sy);
        pos.push((x + sx, y + sy));
    }
    let first = render(pos[0].0, pos[0].1);
    let scale = 200.0 / first.iter().cloned().fold(0.0, f64::max);
    let frames = pos
        .iter()
        .map(|&(x, y)| {
            render(x, y)
                .iter()
                .map(|&s| {
                    let s = (s * scale).max(0.0);
                    let n1: f64 = rng.sample(StandardNormal);
                    let n2: f64 = rng.sample(StandardNormal);
                    (6.0 + s + (0.05 * s).sqrt() * n1 + n2)
                        .round()
                        .clamp(0.0, 255.0) as u16
                })
                .collect()
        })
        .collect();
    Sequence {
        w,
        h,
        frames,
        du,
        dv,
    }
}

struct Score {
    rmse_px: f64,
    max_px: f64,
    pairs_per_s: f64,
}

fn score(seq: &Sequence, config: PocConfig, min_time_s: f64) -> Score {
    let mut poc = Poc::new(seq.w, seq.h, config);
    let mut est = Vec::with_capacity(seq.du.len());
    for f in &seq.frames {
        if let Some(s) = poc.push_roi(f, seq.w, 0, 0) {
            est.push((s.du_px, s.dv_px));
        }
    }
    assert_eq!(est.len(), seq.du.len(), "every pair must give an estimate");
    let (mut sq, mut max) = (0.0f64, 0.0f64);
    for ((u, v), (tu, tv)) in est.iter().zip(seq.du.iter().zip(&seq.dv)) {
        sq += (u - tu).powi(2) + (v - tv).powi(2);
        max = max.max((u - tu).abs()).max((v - tv).abs());
    }
    let (mut pairs, start) = (0usize, Instant::now());
    while start.elapsed().as_secs_f64() < min_time_s || pairs == 0 {
        poc.reset();
        for f in &seq.frames {
            std::hint::black_box(poc.push_roi(f, seq.w, 0, 0));
        }
        pairs += seq.frames.len() - 1;
    }
    Score {
        rmse_px: (sq / (2 * est.len()) as f64).sqrt(),
        max_px: max,
        pairs_per_s: pairs as f64 / start.elapsed().as_secs_f64(),
    }
}

fn report(label: &str, method: &str, s: &Score) {
    println!(
        "{label:26} {method:11} rmse {:.4} px  max {:.3} px  {:9.0} pairs/s",
        s.rmse_px, s.max_px, s.pairs_per_s
    );
}

fn bounded() -> PocConfig {
    PocConfig {
        max_shift_px: Some(2.0),
        ..Default::default()
    }
}

fn paper() -> PocConfig {
    PocConfig {
        max_shift_px: Some(2.0),
        ..PocConfig::paper()
    }
}

/// Own scenes; `only` keeps those whose label contains it (e.g. "array 64x64").
fn own(only: Option<&str>) {
    for (scene, w, h, n, seed) in [
        ("array", 64, 64, 1001, 1),
        ("blob", 32, 32, 1001, 2),
        ("array", 32, 32, 1001, 3),
        ("blob", 64, 64, 1001, 4),
        ("array", 128, 128, 201, 5),
        ("array", 1024, 512, 101, 6),
        ("blob", 1024, 512, 101, 7),
    ] {
        let label = format!("own {scene} {h}x{w}");
        if only.is_some_and(|o| !label.contains(o)) {
            continue;
        }
        let seq = sequence(scene, w, h, n, seed);
        report(&label, "continuous", &score(&seq, bounded(), 0.5));
        report(&label, "paper_grid", &score(&seq, paper(), 0.2));
    }
}

fn read_truth(path: &str) -> (Vec<f64>, Vec<f64>) {
    let f = std::io::BufReader::new(std::fs::File::open(path).expect("truth.csv"));
    let flows = occsim::measure::csv::read_flows(f, path).expect("a frame,du,dv CSV");
    (flows.du, flows.dv)
}

/// The peer's dumped frames; `only == Some("continuous")` skips `paper_grid`.
fn peer(dir: &str, only: Option<&str>) {
    let path = format!("{dir}/frames.npy");
    let file = std::fs::File::open(&path).expect("frames.npy");
    let mut r = NpyReader::new(std::io::BufReader::new(file), &path).expect("an npy");
    let info = r.info();
    let mut frames = Vec::new();
    let mut buf = Vec::new();
    while r.next_frame(&mut buf).unwrap() {
        frames.push(buf.clone());
    }
    let (du, dv) = read_truth(&format!("{dir}/truth.csv"));
    let seq = Sequence {
        w: info.width_px,
        h: info.height_px,
        frames,
        du,
        dv,
    };
    let label = format!("peer {}x{}", info.height_px, info.width_px);
    report(&label, "continuous", &score(&seq, bounded(), 1.0));
    if only != Some("continuous") {
        report(&label, "paper_grid", &score(&seq, paper(), 0.3));
    }
}

fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("VmHWM")).and_then(|l| {
                l.split_whitespace()
                    .nth(1)
                    .and_then(|v| v.parse::<f64>().ok())
            })
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// A 5000-frame 512 x 1024 8-bit record of a drifting, vibrating LED spot on a noisy dark
/// background and a static street light (150 DN: below the threshold, so the threshold stage
/// discards it), written to a file, then detected and tracked from
/// the file in one pass.
fn e2e() {
    let (w, h, n) = (1024usize, 512usize, 5000usize);
    let path = std::env::temp_dir().join("occsim-e2e-5000x512x1024.npy");
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (mut u, mut v) = (400.0f64, 250.0f64);
    // The spot's step after frame k; slow enough on average (0.05 px/frame) to stay inside.
    let step = |k: usize| {
        (
            0.05 + 0.4 * (k as f64 * 0.07).sin(),
            0.3 * (k as f64 * 0.11).cos(),
        )
    };
    let truth: Vec<(f64, f64)> = (0..n - 1).map(step).collect();
    if !path.exists() || std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0) < (w * h * n) as u64
    {
        use std::io::Write;
        let noise: Vec<Vec<u8>> = (0..7)
            .map(|_| (0..w * h).map(|_| rng.gen_range(4u8..9)).collect())
            .collect();
        let header = write_npy(w, h, 8, &[]);
        let mut f = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
        let mut head = String::from_utf8(header[10..].to_vec()).unwrap();
        head = head.replace("(0, 512, 1024)", "(5000, 512, 1024)");
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend((head.len() as u16).to_le_bytes());
        bytes.extend(head.as_bytes());
        f.write_all(&bytes).unwrap();
        let mut frame = vec![0u8; w * h];
        for k in 0..n {
            frame.copy_from_slice(&noise[k % 7]);
            for (x0, y0, peak) in [(u, v, 230.0), (800.0, 100.0, 150.0)] {
                let px = pixel_profiles(w, &[x0], 3.0, PSF_SIGMA).remove(0);
                let py = pixel_profiles(h, &[y0], 3.0, PSF_SIGMA).remove(0);
                let (cx, cy) = (x0 as usize, y0 as usize);
                for r in cy - 6..cy + 7 {
                    for c in cx - 6..cx + 7 {
                        let s = peak * px[c] * py[r];
                        frame[r * w + c] = (frame[r * w + c] as f64 + s).round().min(255.0) as u8;
                    }
                }
            }
            f.write_all(&frame).unwrap();
            let (su, sv) = step(k);
            u += su;
            v += sv;
        }
        f.flush().unwrap();
    }
    let start = Instant::now();
    // The track job's own path: `open_frames`, then `track`.
    let mut src = occsim::measure::open::open_frames(&path).unwrap();
    let r = track(src.as_mut(), &TrackOptions::default(), |_| true).unwrap();
    let elapsed = start.elapsed().as_secs_f64();
    let ok = r.flows.du.iter().filter(|d| d.is_finite()).count();
    let rmse = {
        let sq: f64 = r
            .flows
            .du
            .iter()
            .zip(&r.flows.dv)
            .zip(&truth)
            .map(|((a, b), (tu, tv))| (a - tu).powi(2) + (b - tv).powi(2))
            .sum();
        (sq / (2 * r.flows.du.len()) as f64).sqrt()
    };
    println!(
        "e2e 5000 x 512x1024 u8 from file: {elapsed:.2} s ({:.0} frames/s), {ok} pairs estimated, rmse {rmse:.4} px, window {}x{}, peak RSS {:.0} MB",
        n as f64 / elapsed,
        r.roi.width_px,
        r.roi.height_px,
        peak_rss_mb()
    );
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let only = args
        .iter()
        .position(|a| a == "--only")
        .map(|i| args[i + 1].as_str());
    if let Some(i) = args.iter().position(|a| a == "--peer") {
        peer(&args[i + 1], only);
    } else if args.iter().any(|a| a == "--e2e") {
        e2e();
    } else {
        own(only);
    }
}
