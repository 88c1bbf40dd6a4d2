//! Renders a scenario's frames as a camera would record them, inside a window (ROI) of the
//! full image: only the pixels that matter are computed.
//!
//! Each LED is a square emitter of the LED's area (side d sqrt(pi)/2, projected by f / z)
//! blurred by a Gaussian PSF and integrated in closed form over each pixel's sensitive area
//! (a centred square covering `fill_factor` of the pixel), so sub-pixel motion is rendered
//! without supersampling error. A lit pixel reads `plateau_dn` x the Lambertian factor
//! cos^m(phi) when fully covered, whatever the distance (a resolved source's image irradiance
//! does not fall with distance; the total does, through the area, as in Section V of the
//! paper). Then sky background, a sun disk and street lights (static), shot and read noise
//! (seeded per frame: the same frames on any thread count), quantisation and saturation at
//! the bit depth's full scale.
//!
//! An LED array is drawn on a regular grid of the projected pitch about its projected centre
//! (perspective across the array and camera roll are below 0.02 px at the paper's distances).

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::physics::illumination::lambertian_order;
use crate::physics::motion::Pose;
use crate::physics::scenario::{Scenario, Transmitter};

/// The 11-chip Barker code the paper's transmitter sends as a header, one chip per frame.
pub const BARKER_11: [bool; 11] = [
    true, true, true, false, false, false, true, false, false, true, false,
];

/// A bright disk (the sun) in the frame, px.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SunDisk {
    pub u_px: f64,
    pub v_px: f64,
    pub radius_px: f64,
}

/// How frames are rendered. Every field has a default (`RenderOptions::default`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct RenderOptions {
    /// 8, 12 or 16.
    pub bit_depth: u32,
    /// Value of a fully covered pixel of a lit LED seen on axis, as a fraction of full scale.
    pub plateau_fraction: f64,
    /// Gaussian PSF standard deviation (optics + defocus), px.
    pub blur_sigma_px: f64,
    /// Sensitive fraction of each pixel's area (0..1].
    pub fill_factor: f64,
    /// Background level, fraction of full scale.
    pub sky_fraction: f64,
    pub sun: Option<SunDisk>,
    /// Static lamps (u, v) px, drawn as saturated 3 px spots.
    pub street_lights_px: Vec<[f64; 2]>,
    /// Shot noise: variance = this x signal (DN), i.e. the gain in DN per electron.
    pub shot_noise_dn_per_e: f64,
    pub read_noise_dn: f64,
    /// On/off chip per frame, repeating; absent: always on.
    pub blink: Option<Vec<bool>>,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            bit_depth: 8,
            plateau_fraction: 200.0 / 255.0,
            blur_sigma_px: 0.8,
            fill_factor: 1.0,
            sky_fraction: 6.0 / 255.0,
            sun: None,
            street_lights_px: Vec::new(),
            shot_noise_dn_per_e: 0.05,
            read_noise_dn: 1.0,
            blink: None,
        }
    }
}

impl RenderOptions {
    pub fn full_scale(&self) -> f64 {
        ((1u32 << self.bit_depth) - 1) as f64
    }

    /// Is the transmitter lit in frame k?
    pub fn lit(&self, frame: usize) -> bool {
        match &self.blink {
            Some(chips) if !chips.is_empty() => chips[frame % chips.len()],
            _ => true,
        }
    }
}

/// Antiderivative of the standard normal CDF: G'(t) = Phi(t).
fn big_g(t: f64) -> f64 {
    let phi = 0.5 * libm::erfc(-t / std::f64::consts::SQRT_2);
    t * phi + (-0.5 * t * t).exp() / (2.0 * std::f64::consts::PI).sqrt()
}

/// Integral over [x0, x1] of a unit-height box of `side` centred at `c`, blurred by a unit-area
/// Gaussian of `sigma`.
fn box_gauss_integral(x0: f64, x1: f64, c: f64, side: f64, sigma: f64) -> f64 {
    let (a, b) = (c - 0.5 * side, c + 0.5 * side);
    if sigma <= 0.0 {
        let overlap = |lo: f64, hi: f64| (hi.min(b) - lo.max(a)).max(0.0);
        return overlap(x0, x1);
    }
    let s = sigma;
    s * (big_g((x1 - a) / s) - big_g((x0 - a) / s) - big_g((x1 - b) / s) + big_g((x0 - b) / s))
}

/// Adds to `out[i]` (pixel `first + i`) the pixel integrals of boxes centred at `centres`,
/// normalised so a fully covered pixel gets 1 per box.
fn add_profile(out: &mut [f64], first: i64, centres: &[f64], side: f64, sigma: f64, aperture: f64) {
    let reach = 0.5 * side + 5.0 * sigma + 1.0;
    for &c in centres {
        let lo = ((c - reach).floor() as i64 - first).max(0) as usize;
        let hi = (((c + reach).ceil() as i64 - first + 1).max(0) as usize).min(out.len());
        for (i, o) in out.iter_mut().enumerate().take(hi).skip(lo) {
            let x = (first + i as i64) as f64;
            *o += box_gauss_integral(x - 0.5 * aperture, x + 0.5 * aperture, c, side, sigma)
                / aperture;
        }
    }
}

/// A noiseless float image (`width x height`) of one square emitter of `side` px at (u, v),
/// blurred by `sigma` px, of `peak` value when fully covered; for tests and benches.
pub fn spot_image(
    width: usize,
    height: usize,
    u_px: f64,
    v_px: f64,
    side_px: f64,
    sigma_px: f64,
    peak: f64,
) -> Vec<f32> {
    let (px, py) = (
        pixel_profiles(width, &[u_px], side_px, sigma_px),
        pixel_profiles(height, &[v_px], side_px, sigma_px),
    );
    let mut img = Vec::with_capacity(width * height);
    for y in &py[0] {
        img.extend(px[0].iter().map(|x| (peak * x * y) as f32));
    }
    img
}

/// Per emitter, the pixel integrals (pixels 0..n) of a box of `side_px` centred at each of
/// `centres_px`, blurred by `sigma_px`: the separable factors of an image of many emitters.
pub fn pixel_profiles(n: usize, centres_px: &[f64], side_px: f64, sigma_px: f64) -> Vec<Vec<f64>> {
    centres_px
        .iter()
        .map(|&c| {
            let mut p = vec![0.0; n];
            add_profile(&mut p, 0, &[c], side_px, sigma_px, 1.0);
            p
        })
        .collect()
}

/// A window of the image: top-left pixel and size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[schema(as = ResolvedRoi)]
pub struct Roi {
    pub x_px: usize,
    pub y_px: usize,
    pub width_px: usize,
    pub height_px: usize,
}

/// Where one emitter group is imaged: separable grids of centres with one side and gain.
struct Group {
    u_px: Vec<f64>,
    v_px: Vec<f64>,
    side_px: f64,
    gain: f64,
}

/// The transmitter's image in one pose: one separable group per LED array or headlight.
fn groups(s: &Scenario, pose: &Pose) -> Vec<Group> {
    let f = s.camera.focal_px();
    let project = |offset: Vector3<f64>| {
        let p = pose.to_camera(offset);
        let (u, v) = s.camera.project(&p).unwrap_or((f64::NAN, f64::NAN));
        (u, v, p)
    };
    let lambert = |p: Vector3<f64>, half_angle_deg: f64| {
        let cos_phi = (p.z / p.norm()).clamp(0.0, 1.0);
        cos_phi.powf(lambertian_order(half_angle_deg))
    };
    let side =
        |diameter_mm: f64, z: f64| f * diameter_mm * 1e-3 * std::f64::consts::PI.sqrt() / 2.0 / z;
    match s.transmitter {
        Transmitter::Array {
            rows,
            cols,
            pitch_mm,
            diameter_mm,
            half_angle_deg,
        } => {
            let (u, v, p) = project(Vector3::zeros());
            let pitch_px = f * pitch_mm * 1e-3 / p.z;
            let grid = |n: u32, c: f64| -> Vec<f64> {
                (0..n)
                    .map(|i| c + (i as f64 - (n as f64 - 1.0) / 2.0) * pitch_px)
                    .collect()
            };
            vec![Group {
                u_px: grid(cols, u),
                v_px: grid(rows, v),
                side_px: side(diameter_mm, p.z),
                gain: lambert(p, half_angle_deg),
            }]
        }
        Transmitter::Led {
            diameter_mm,
            half_angle_deg,
        } => {
            let (u, v, p) = project(Vector3::zeros());
            vec![Group {
                u_px: vec![u],
                v_px: vec![v],
                side_px: side(diameter_mm, p.z),
                gain: lambert(p, half_angle_deg),
            }]
        }
        Transmitter::Headlight {
            spacing_m,
            diameter_mm,
            half_angle_deg,
        } => {
            // Spacing 0 is one lamp (docs/model.md), not two drawn on top of each other.
            let lamps: &[f64] = if spacing_m == 0.0 {
                &[0.0]
            } else {
                &[-0.5, 0.5]
            };
            lamps
                .iter()
                .map(|k| {
                    let (u, v, p) = project(Vector3::new(k * spacing_m, 0.0, 0.0));
                    Group {
                        u_px: vec![u],
                        v_px: vec![v],
                        side_px: side(diameter_mm, p.z),
                        gain: lambert(p, half_angle_deg),
                    }
                })
                .collect()
        }
    }
}

/// The bounding box (u0, v0, u1, v1) px of the transmitter's image in a pose, blur included.
pub fn footprint_px(s: &Scenario, pose: &Pose, blur_sigma_px: f64) -> [f64; 4] {
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for g in groups(s, pose) {
        let r = 0.5 * g.side_px + 3.0 * blur_sigma_px;
        for &u in &g.u_px {
            b[0] = b[0].min(u - r);
            b[2] = b[2].max(u + r);
        }
        for &v in &g.v_px {
            b[1] = b[1].min(v - r);
            b[3] = b[3].max(v + r);
        }
    }
    b
}

/// Renders frame `frame` (pose `pose`) inside `roi`, as `bit_depth` integers.
pub fn render_frame(
    s: &Scenario,
    opts: &RenderOptions,
    pose: &Pose,
    frame: usize,
    roi: Roi,
    out: &mut Vec<u16>,
) {
    let (w, h) = (roi.width_px, roi.height_px);
    let full = opts.full_scale();
    let plateau = opts.plateau_fraction * full;
    let aperture = opts.fill_factor.clamp(1e-6, 1.0).sqrt();
    let mut signal = vec![opts.sky_fraction * full; w * h];
    let mut px = vec![0.0; w];
    let mut py = vec![0.0; h];
    let mut add_separable = |signal: &mut [f64], us: &[f64], vs: &[f64], side: f64, amp: f64| {
        px.iter_mut().for_each(|p| *p = 0.0);
        py.iter_mut().for_each(|p| *p = 0.0);
        add_profile(
            &mut px,
            roi.x_px as i64,
            us,
            side,
            opts.blur_sigma_px,
            aperture,
        );
        add_profile(
            &mut py,
            roi.y_px as i64,
            vs,
            side,
            opts.blur_sigma_px,
            aperture,
        );
        for (y, &fy) in py.iter().enumerate() {
            if fy == 0.0 {
                continue;
            }
            for (x, &fx) in px.iter().enumerate() {
                signal[y * w + x] += amp * fx * fy;
            }
        }
    };
    if opts.lit(frame) {
        for g in groups(s, pose) {
            add_separable(&mut signal, &g.u_px, &g.v_px, g.side_px, plateau * g.gain);
        }
    }
    for &[u, v] in &opts.street_lights_px {
        add_separable(&mut signal, &[u], &[v], 3.0, 2.0 * full);
    }
    if let Some(sun) = opts.sun {
        // 4 x 4 samples per pixel: the disk is static, its edge need not be exact.
        for y in 0..h {
            for x in 0..w {
                let mut covered = 0;
                for sy in 0..4 {
                    for sx in 0..4 {
                        let du = (roi.x_px + x) as f64 - 0.375 + 0.25 * sx as f64 - sun.u_px;
                        let dv = (roi.y_px + y) as f64 - 0.375 + 0.25 * sy as f64 - sun.v_px;
                        covered += (du * du + dv * dv <= sun.radius_px * sun.radius_px) as u32;
                    }
                }
                signal[y * w + x] += 2.0 * full * covered as f64 / 16.0;
            }
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed ^ 0x5EED_F4A3);
    rng.set_stream(frame as u64);
    out.clear();
    out.extend(signal.iter().map(|&e| {
        let sd = (opts.shot_noise_dn_per_e * e.max(0.0) + opts.read_noise_dn.powi(2)).sqrt();
        let n: f64 = StandardNormal.sample(&mut rng);
        (e + sd * n).round().clamp(0.0, full) as u16
    }));
}

/// Largest render window (pixels) of the `image` method: its POC holds two complex f64 planes
/// of this size per thread. A transmitter whose image needs more is for `analytic`.
pub const MAX_RENDER_WINDOW_PX: usize = 2048 * 2048;

/// Frame pairs rendered between two calls of `checkpoint`: about a second of a 1000 fps record.
const PAIRS_PER_CHECKPOINT: usize = 256;

/// Why the `image` method stopped.
#[derive(Debug)]
pub enum ImageFlowsError {
    Motion(crate::physics::motion::MotionError),
    /// The render window the transmitter needs, (width, height) px, exceeds
    /// [`MAX_RENDER_WINDOW_PX`].
    WindowTooLarge(usize, usize),
    /// `checkpoint` said stop (the job was cancelled).
    Stopped,
}

/// The `image` method: renders each frame pair of the scenario in one window around the
/// transmitter and measures its flow with POC (`poc`). The window is placed from the motion
/// model (the analytic image position of the pair's first frame, rounded) and sized to hold
/// the transmitter plus the largest modelled step; rendering stays in that window. Pairs with
/// an unlit frame (blinking) give NaN. Returns the analytic track as well, for comparison.
/// `checkpoint(fraction of pairs done)` is called every [`PAIRS_PER_CHECKPOINT`] pairs; false
/// stops the rendering. The pairs are the same whatever the chunking or the thread count.
pub fn image_flows(
    s: &Scenario,
    opts: &RenderOptions,
    poc: crate::measure::poc::PocConfig,
    checkpoint: impl Fn(f64) -> bool,
) -> Result<(crate::physics::motion::Flows, crate::physics::motion::Flows), ImageFlowsError> {
    use crate::physics::motion::{image_track, poses, Flows};
    use rayon::prelude::*;
    let vib = s
        .vibration
        .sample(s.seed, s.frames as usize, s.fps, s.speed());
    let poses = poses(s, &vib);
    let track = image_track(s, &poses).map_err(ImageFlowsError::Motion)?;
    let analytic = track.flows();
    let max_step = analytic
        .du
        .iter()
        .chain(&analytic.dv)
        .fold(0.0f64, |m, x| m.max(x.abs()));
    let extent = |p: &Pose| {
        let b = footprint_px(s, p, opts.blur_sigma_px);
        (b[2] - b[0]).max(b[3] - b[1])
    };
    let span = poses.iter().map(extent).fold(0.0f64, f64::max);
    let (fw, fh) = (s.camera.width_px as usize, s.camera.height_px as usize);
    let size = |limit: usize| -> usize {
        let want = (span + 2.0 * (max_step + 3.0)).ceil() as usize;
        (want.max(16).next_multiple_of(8)).min(limit)
    };
    let (rw, rh) = (size(fw), size(fh));
    if rw * rh > MAX_RENDER_WINDOW_PX {
        return Err(ImageFlowsError::WindowTooLarge(rw, rh));
    }
    let config = crate::measure::poc::PocConfig {
        max_shift_px: Some(max_step + 1.0),
        ..poc
    };
    let n_pairs = poses.len().saturating_sub(1);
    let mut pairs: Vec<(f64, f64)> = Vec::with_capacity(n_pairs);
    for start in (0..n_pairs).step_by(PAIRS_PER_CHECKPOINT) {
        if !checkpoint(start as f64 / n_pairs as f64) {
            return Err(ImageFlowsError::Stopped);
        }
        let end = (start + PAIRS_PER_CHECKPOINT).min(n_pairs);
        pairs.par_extend((start..end).into_par_iter().map_init(
            || (crate::measure::poc::Poc::new(rw, rh, config), Vec::new()),
            |(poc, buf), k| {
                if !opts.lit(k) || !opts.lit(k + 1) {
                    return (f64::NAN, f64::NAN);
                }
                let place = |c: f64, size: usize, n: usize| {
                    (c.round() - (size / 2) as f64).clamp(0.0, (n - size) as f64) as usize
                };
                let roi = Roi {
                    x_px: place(track.u_px[k], rw, fw),
                    y_px: place(track.v_px[k], rh, fh),
                    width_px: rw,
                    height_px: rh,
                };
                poc.reset();
                let mut shift = None;
                for j in [k, k + 1] {
                    render_frame(s, opts, &poses[j], j, roi, buf);
                    shift = poc.push_roi(buf, rw, 0, 0);
                }
                shift.map_or((f64::NAN, f64::NAN), |s| (s.du_px, s.dv_px))
            },
        ));
    }
    let measured = Flows {
        du: pairs.iter().map(|p| p.0).collect(),
        dv: pairs.iter().map(|p| p.1).collect(),
    };
    Ok((measured, analytic))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper_i2v(frames: u32) -> Scenario {
        let mut s = crate::physics::defaults::scenario(crate::physics::scenario::Link::I2v);
        s.frames = frames;
        s
    }

    #[test]
    fn the_image_method_stops_when_told_and_the_same_pairs_come_whatever_the_chunking() {
        let s = paper_i2v(600);
        let opts = RenderOptions::default();
        let poc = crate::measure::poc::PocConfig::default();
        let calls = std::cell::Cell::new(0);
        let (flows, _) = image_flows(&s, &opts, poc, |done| {
            assert!((0.0..1.0).contains(&done));
            calls.set(calls.get() + 1);
            true
        })
        .unwrap();
        // 599 pairs in chunks of 256: three checkpoints.
        assert_eq!(calls.get(), 3);
        assert_eq!(flows.du.len(), 599);
        let stopped = image_flows(&s, &opts, poc, |done| done < 0.4);
        assert!(matches!(stopped, Err(ImageFlowsError::Stopped)));
        // The first 256 pairs of a shorter record are the same pairs.
        let (short, _) = image_flows(&paper_i2v(257), &opts, poc, |_| true).unwrap();
        assert_eq!(short.du[..], flows.du[..256]);
    }

    #[test]
    fn a_transmitter_image_too_big_to_render_is_refused_before_rendering() {
        let mut s = paper_i2v(2);
        s.distance_m = 2.0;
        s.camera.focal_length_mm = 1000.0;
        s.camera.width_px = 16_384;
        s.camera.height_px = 16_384;
        let r = image_flows(
            &s,
            &RenderOptions::default(),
            crate::measure::poc::PocConfig::default(),
            |_| panic!("nothing is rendered"),
        );
        assert!(
            matches!(r, Err(ImageFlowsError::WindowTooLarge(w, h)) if w * h > MAX_RENDER_WINDOW_PX)
        );
    }

    #[test]
    fn a_headlight_pair_of_spacing_zero_is_one_lamp() {
        let mut s = crate::physics::defaults::scenario(crate::physics::scenario::Link::V2i);
        let Transmitter::Headlight { spacing_m, .. } = &mut s.transmitter else {
            panic!("v2i's transmitter is a headlight pair")
        };
        *spacing_m = 0.0;
        let pose = Pose {
            rotation: nalgebra::Rotation3::identity(),
            relative_m: nalgebra::Vector3::new(0.0, 0.0, 30.0),
        };
        assert_eq!(groups(&s, &pose).len(), 1);
    }

    #[test]
    fn pixel_integrals_conserve_the_emitters_area() {
        let mut p = vec![0.0; 40];
        add_profile(&mut p, 0, &[17.3], 4.2, 0.3, 1.0);
        assert!((p.iter().sum::<f64>() - 4.2).abs() < 1e-9);
        // A pixel deep inside the box is fully covered.
        assert!((p[17] - 1.0).abs() < 1e-3);
    }

    #[test]
    fn fill_factor_keeps_the_plateau_and_sharpens_straddling() {
        let mut full = vec![0.0; 10];
        let mut sparse = vec![0.0; 10];
        add_profile(&mut full, 0, &[4.5], 0.2, 0.0, 1.0);
        add_profile(&mut sparse, 0, &[4.5], 0.2, 0.0, 0.5f64.sqrt());
        add_profile(&mut sparse, 0, &[7.0], 0.2, 0.0, 0.5f64.sqrt());
        // A 0.2 px emitter on the border of pixels 4 and 5 lights each fully filled pixel by
        // 0.1; with half the area sensitive it falls in the gap between them.
        assert!((full[4] - 0.1).abs() < 1e-12 && (full[5] - 0.1).abs() < 1e-12);
        assert!(sparse[4] == 0.0 && sparse[5] == 0.0);
        // On a pixel's centre it is seen, brighter per sensitive area.
        assert!((sparse[7] - 0.2 / 0.5f64.sqrt()).abs() < 1e-12);
    }
}
