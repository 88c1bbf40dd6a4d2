//! The models an audit compares: the nominal scenario, calibrated to the data (the baseline),
//! plus catalogued effects (the extended model); and their simulation at split seeds.

use serde_json::{json, Value};

use super::signatures::BAND_HI_HZ;
use super::AuditError;
use crate::measure::sampling::{through_gyro, Gyro, HALF_POWER_FRACTION};
use crate::physics::motion::{analytic_flows, nominal_depth_m, Flows};
use crate::physics::scenario::{Link, Scenario};
use crate::physics::vibration::{
    AxisParams, Dof, RotationAxis, RotationImpulses, RotationMode, RotationResonance,
    TranslationAxis, TranslationImpulses, TranslationMode, TranslationResonance, Vehicle,
};

/// An image axis: u (columns, right) or v (rows, down).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageAxis {
    U,
    V,
}

impl ImageAxis {
    pub fn name(self) -> &'static str {
        match self {
            ImageAxis::U => "u",
            ImageAxis::V => "v",
        }
    }

    pub fn flows(self, f: &Flows) -> &[f64] {
        match self {
            ImageAxis::U => &f.du,
            ImageAxis::V => &f.dv,
        }
    }
}

/// A catalogued effect with its fitted parameters (names and units as in CONVENTIONS.md).
#[derive(Debug, Clone, PartialEq)]
pub enum Effect {
    /// The transmitter's lateral offset at t = 0, camera frame (x right, y down).
    TransmitterOffset { x_m: f64, y_m: f64 },
    /// A sinusoidal vibration of the image position of amplitude `amplitude_px`.
    VibrationMode {
        freq_hz: f64,
        amplitude_px: f64,
        axis: ImageAxis,
    },
    /// Camera roll about the optical axis, an OU process of stationary rms `rms_mrad`.
    CameraRoll { rms_mrad: f64 },
    /// Kicks of the image position of `amplitude_px` (random sign) at `rate_hz` on average.
    RoadImpulses {
        rate_hz: f64,
        amplitude_px: f64,
        axis: ImageAxis,
    },
    /// A road-excited body resonance of the image position, stationary rms `rms_px`; with the
    /// fit's standard errors of frequency and damping (reported, not simulated; 0 when given).
    BodyResonance {
        freq_hz: f64,
        damping_ratio: f64,
        rms_px: f64,
        axis: ImageAxis,
        freq_hz_sd: f64,
        damping_ratio_sd: f64,
    },
    /// The road term's displacement spectrum falls as f^-waviness above its corner (2 in the
    /// paper's model) on every degree of freedom that moves this image axis.
    RoadWaviness { waviness: f64, axis: ImageAxis },
    /// Where the speed varies, the road term of every degree of freedom that moves this image
    /// axis grows as speed^exponent (0.5 in occsim's road model, a Brownian road).
    SpeedAmplitude { exponent: f64, axis: ImageAxis },
}

impl Effect {
    pub fn name(&self) -> &'static str {
        match self {
            Effect::TransmitterOffset { .. } => "transmitter_offset",
            Effect::VibrationMode { .. } => "vibration_mode",
            Effect::CameraRoll { .. } => "camera_roll",
            Effect::RoadImpulses { .. } => "road_impulses",
            Effect::BodyResonance { .. } => "body_resonance",
            Effect::RoadWaviness { .. } => "road_waviness",
            Effect::SpeedAmplitude { .. } => "speed_amplitude",
        }
    }

    /// Continuous parameters fitted (what the selection penalty counts).
    pub fn fitted_parameters(&self) -> usize {
        match self {
            Effect::TransmitterOffset { .. } => 2,
            Effect::VibrationMode { .. } => 2,
            Effect::CameraRoll { .. } => 1,
            Effect::RoadImpulses { .. } => 2,
            Effect::BodyResonance { .. } => 3,
            Effect::RoadWaviness { .. } => 1,
            Effect::SpeedAmplitude { .. } => 1,
        }
    }

    pub fn params(&self) -> Value {
        match *self {
            Effect::TransmitterOffset { x_m, y_m } => json!({"x_m": x_m, "y_m": y_m}),
            Effect::VibrationMode {
                freq_hz,
                amplitude_px,
                axis,
            } => json!({"freq_hz": freq_hz, "amplitude_px": amplitude_px, "axis": axis.name()}),
            Effect::CameraRoll { rms_mrad } => json!({"rms_mrad": rms_mrad}),
            Effect::RoadWaviness { waviness, axis } => {
                json!({"waviness": waviness, "axis": axis.name()})
            }
            Effect::SpeedAmplitude { exponent, axis } => {
                json!({"exponent": exponent, "axis": axis.name()})
            }
            Effect::RoadImpulses {
                rate_hz,
                amplitude_px,
                axis,
            } => json!({"rate_hz": rate_hz, "amplitude_px": amplitude_px, "axis": axis.name()}),
            Effect::BodyResonance {
                freq_hz,
                damping_ratio,
                rms_px,
                axis,
                freq_hz_sd,
                damping_ratio_sd,
            } => json!({
                "freq_hz": freq_hz, "damping_ratio": damping_ratio, "rms_px": rms_px, "axis": axis.name(),
                "freq_hz_sd": freq_hz_sd, "damping_ratio_sd": damping_ratio_sd,
            }),
        }
    }

    /// Writes the effect into a scenario (the physics it stands for).
    pub fn apply(&self, s: &mut Scenario) {
        let f_px = s.camera.focal_px();
        // A fixed camera (v2i) cannot carry posture effects: they go to the transmitter's body,
        // converted to metres at the record's mid distance.
        let camera_moves = s.link != Link::V2i;
        let mid_depth_m = nominal_depth_m(s, s.duration_s() / 2.0);
        let mrad = |px: f64| px / f_px * 1e3;
        let mm = |px: f64| px * mid_depth_m / f_px * 1e3;
        match *self {
            Effect::TransmitterOffset { x_m, y_m } => s.led_offset_m = [x_m, y_m],
            Effect::RoadWaviness { waviness, axis } => {
                for (vehicle, dof) in axis_dofs(axis) {
                    *s.vibration.vehicle_mut(vehicle).road_waviness_mut(dof) = Some(waviness);
                }
            }
            Effect::SpeedAmplitude { exponent, axis } => {
                for (vehicle, dof) in axis_dofs(axis) {
                    *s.vibration
                        .vehicle_mut(vehicle)
                        .road_speed_exponent_mut(dof) = Some(exponent);
                }
            }
            Effect::CameraRoll { rms_mrad } => {
                let tau_s = s.vibration.camera.roll.road_time_constant_s;
                let r = roll_road_coefficient(s.fps, s.speed_mps(), rms_mrad, tau_s);
                s.vibration.camera.roll.road_mrad_per_sqrt_m = r;
            }
            Effect::VibrationMode {
                freq_hz,
                amplitude_px,
                axis,
            } => match image_axis_dof(s, axis, camera_moves) {
                AxisDof::Posture(a) => a.modes.push(RotationMode {
                    freq_hz,
                    amplitude_mrad: mrad(amplitude_px),
                    phase_deg: None,
                }),
                AxisDof::Translation(a) => a.modes.push(TranslationMode {
                    freq_hz,
                    amplitude_mm: mm(amplitude_px),
                    phase_deg: None,
                }),
            },
            Effect::RoadImpulses {
                rate_hz,
                amplitude_px,
                axis,
            } => match image_axis_dof(s, axis, camera_moves) {
                AxisDof::Posture(a) => {
                    a.impulses = Some(RotationImpulses {
                        rate_hz,
                        amplitude_mrad: mrad(amplitude_px),
                    })
                }
                AxisDof::Translation(a) => {
                    a.impulses = Some(TranslationImpulses {
                        rate_hz,
                        amplitude_mm: mm(amplitude_px),
                    })
                }
            },
            Effect::BodyResonance {
                freq_hz,
                damping_ratio,
                rms_px,
                axis,
                ..
            } => match image_axis_dof(s, axis, camera_moves) {
                AxisDof::Posture(a) => {
                    a.resonance = Some(RotationResonance {
                        freq_hz,
                        damping_ratio,
                        rms_mrad: mrad(rms_px),
                    })
                }
                AxisDof::Translation(a) => {
                    a.resonance = Some(TranslationResonance {
                        freq_hz,
                        damping_ratio,
                        rms_mm: mm(rms_px),
                    })
                }
            },
        }
    }
}

/// Every degree of freedom of either vehicle that moves `axis` (the road shakes them all).
fn axis_dofs(axis: ImageAxis) -> impl Iterator<Item = (Vehicle, Dof)> {
    let want = match axis {
        ImageAxis::U => 'u',
        ImageAxis::V => 'v',
    };
    [Vehicle::Camera, Vehicle::Transmitter]
        .into_iter()
        .flat_map(|v| Dof::ALL.into_iter().map(move |d| (v, d)))
        .filter(move |(_, d)| d.image_axis() == Some(want))
}

/// The road spectrum's slope a scenario gives `axis`: that of its first degree of freedom with
/// a road term (2, the OU road, if it sets none).
pub fn road_waviness_of(s: &Scenario, axis: ImageAxis) -> f64 {
    road_params_of(s, axis)
        .and_then(|p| p.road_waviness)
        .unwrap_or(2.0)
}

/// The parameters of the first degree of freedom with a road term that moves `axis` (effects on
/// the road write every such one alike); None if the axis has no road.
pub fn road_params_of(s: &Scenario, axis: ImageAxis) -> Option<AxisParams> {
    axis_dofs(axis)
        .map(|(v, d)| s.vibration.vehicle(v).params(d))
        .find(|p| p.road > 0.0)
}

/// The degree of freedom an effect on one image axis is written to.
enum AxisDof<'a> {
    Posture(&'a mut RotationAxis),
    Translation(&'a mut TranslationAxis),
}

/// Camera yaw (u) or pitch (v) when the camera moves; else the transmitter's x (u) or y (v).
fn image_axis_dof(s: &mut Scenario, axis: ImageAxis, camera_moves: bool) -> AxisDof<'_> {
    let (cam, tx) = (&mut s.vibration.camera, &mut s.vibration.transmitter);
    match (camera_moves, axis) {
        (true, ImageAxis::U) => AxisDof::Posture(&mut cam.yaw),
        (true, ImageAxis::V) => AxisDof::Posture(&mut cam.pitch),
        (false, ImageAxis::U) => AxisDof::Translation(&mut tx.x),
        (false, ImageAxis::V) => AxisDof::Translation(&mut tx.y),
    }
}

/// Road coefficient (mrad per sqrt(m)) of an OU roll process with stationary rms `rms_mrad`:
/// step variance r^2 v dt, stationary variance step / (1 - rho^2) (see `physics::vibration`).
pub fn roll_road_coefficient(fps: f64, speed_mps: f64, rms_mrad: f64, time_constant_s: f64) -> f64 {
    let dt = 1.0 / fps;
    let rho = (-dt / time_constant_s).exp();
    let step_var = rms_mrad * rms_mrad * (1.0 - rho * rho);
    (step_var / (speed_mps.max(1e-9) * dt)).sqrt()
}

/// Stationary roll rms (mrad) whose per-frame increment has variance `step_var_rad2`: for a
/// stationary OU of variance s^2 and lag-one correlation rho, var(g_(k+1) - g_k) = 2 s^2 (1 - rho);
/// rho = exp(-1 / (fps tau)), tau the roll's `road_time_constant_s`.
pub fn roll_rms_mrad(fps: f64, step_var_rad2: f64, time_constant_s: f64) -> f64 {
    let rho = (-1.0 / fps / time_constant_s).exp();
    (step_var_rad2.max(0.0) / (2.0 * (1.0 - rho))).sqrt() * 1e3
}

/// The degrees of freedom calibration scales: every vibrating one that moves an image axis.
pub fn fit_axes(s: &Scenario) -> Vec<(Vehicle, Dof)> {
    let mut axes = Vec::new();
    for vehicle in [Vehicle::Camera, Vehicle::Transmitter] {
        for dof in Dof::ALL {
            if dof.image_axis().is_some() && !s.vibration.vehicle(vehicle).is_still(dof) {
                axes.push((vehicle, dof));
            }
        }
    }
    axes
}

/// A model: the nominal scenario with its vibration scaled per image axis, then effects applied.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    pub scale_u: f64,
    pub scale_v: f64,
    pub effects: Vec<Effect>,
}

impl Model {
    pub fn baseline() -> Self {
        Self {
            scale_u: 1.0,
            scale_v: 1.0,
            effects: Vec::new(),
        }
    }

    pub fn with_effects(effects: Vec<Effect>) -> Self {
        Self {
            effects,
            ..Self::baseline()
        }
    }

    pub fn scenario(&self, nominal: &Scenario) -> Scenario {
        let mut s = nominal.clone();
        for (vehicle, dof) in fit_axes(nominal) {
            let k = if dof.image_axis() == Some('u') {
                self.scale_u
            } else {
                self.scale_v
            };
            s.vibration.vehicle_mut(vehicle).scale(dof, k);
        }
        for e in &self.effects {
            e.apply(&mut s);
        }
        s
    }
}

/// Seeds split from the scenario seed (SplitMix64), one per simulation, independent of threads.
pub fn split_seed(seed: u64, index: u64) -> u64 {
    let mut z = seed
        .wrapping_add(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(index.wrapping_mul(0xBF58_476D_1CE4_E5B9));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Rounds to the data's resolution (the POC's 0.1 px grid, say); 0 leaves values as they are.
pub fn quantise(x: &mut [f64], resolution_px: f64) {
    if resolution_px > 0.0 {
        x.iter_mut()
            .for_each(|v| *v = (*v / resolution_px).round() * resolution_px);
    }
}

/// The grid the data lives on: 0.1 px if every value is a multiple of 0.1 (as the paper's POC
/// gave), else 0 (continuous). Pairs in `bridged` spans (a displacement spread over several
/// pairs) are left out.
pub fn detect_resolution_px(f: &Flows, bridged: &[std::ops::Range<usize>]) -> f64 {
    let on_grid = |x: &f64| ((x * 10.0) - (x * 10.0).round()).abs() < 1e-6;
    // One mask, so a long record of many short spans costs one pass.
    let mut in_span = vec![false; f.du.len()];
    for r in bridged {
        let end = r.end.min(in_span.len());
        in_span[r.start.min(end)..end]
            .iter_mut()
            .for_each(|b| *b = true);
    }
    let own = |k: &usize| !in_span[*k];
    let values = (0..f.du.len()).filter(own).flat_map(|k| [f.du[k], f.dv[k]]);
    if values.clone().all(|x| on_grid(&x)) && values.count() > 0 {
        0.1
    } else {
        0.0
    }
}

/// How the measured flows were made, so that every simulation the audit compares with them is
/// made alike.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement<'a> {
    /// The grid the flows are rounded to (0: continuous).
    pub resolution_px: f64,
    /// The flows come from a gyro's rates, sampled, integrated and interpolated to the frame
    /// times (an IMU's; [`through_gyro`]); None: measured at every frame.
    pub gyro: Option<Gyro>,
    /// Spans of flow pairs measured as one displacement (a blinking transmitter was off between
    /// their ends: the tracker correlated the frames on either side), each reported as the
    /// span's displacement, rounded once, spread evenly over its pairs. Empty: every pair was
    /// measured on its own.
    pub bridged: &'a [std::ops::Range<usize>],
}

impl Measurement<'_> {
    /// Continuous values through the same sampler: what the variance calibration works on.
    pub fn continuous(self) -> Self {
        Self {
            resolution_px: 0.0,
            gyro: self.gyro.map(Gyro::continuous),
            ..self
        }
    }

    /// The highest frequency the spectral signatures look at: [`BAND_HI_HZ`], below 0.45 of the
    /// frame rate and below the half-power frequency of a slower gyro's chain.
    pub fn band_hi_hz(&self, fps: f64) -> f64 {
        let gyro_hz = self.gyro_half_power_hz(fps).unwrap_or(f64::INFINITY);
        BAND_HI_HZ.min(0.45 * fps).min(gyro_hz)
    }

    /// The frequencies above the search band the record still resolves (up to 0.45 of the frame
    /// rate, and the gyro's half-power frequency): where a line is looked for that the catalogue
    /// does not fit ([`crate::audit::signatures::line_above_band`]). None when under 10 Hz wide.
    pub fn above_band_hz(&self, fps: f64) -> Option<(f64, f64)> {
        let gyro_hz = self.gyro_half_power_hz(fps).unwrap_or(f64::INFINITY);
        let top_hz = (0.45 * fps).min(gyro_hz);
        (top_hz >= BAND_HI_HZ + 10.0).then_some((BAND_HI_HZ, top_hz))
    }

    /// The half-power frequency of a gyro's chain; None for flows measured at every frame.
    pub fn gyro_half_power_hz(&self, fps: f64) -> Option<f64> {
        self.gyro
            .map(|g| g.sample_rate_hz)
            .filter(|&r| r < fps)
            .map(|r| HALF_POWER_FRACTION * r)
    }

    /// The fraction of a sinusoid's amplitude at `f_hz` in the flows this measurement reports
    /// (a gyro's chain; 1 for a camera): fitted amplitudes are divided by it, so an effect
    /// states the motion, not what the gyro made of it.
    pub fn amplitude_response(&self, f_hz: f64, fps: f64) -> f64 {
        self.gyro
            .filter(|g| g.sample_rate_hz < fps)
            .map_or(1.0, |g| g.amplitude_response(f_hz))
    }

    /// Simulated flows as this measurement reports them: sampled, then rounded.
    pub fn apply(&self, flows: &mut Flows, fps: f64) {
        if let Some(gyro) = self.gyro {
            flows.du = through_gyro(&flows.du, fps, gyro);
            flows.dv = through_gyro(&flows.dv, fps, gyro);
        }
        for x in [&mut flows.du, &mut flows.dv] {
            self.round(x);
        }
    }

    /// What this measurement does to one axis's flows after any gyro's chain: each bridged span
    /// reported as its displacement, rounded once, spread evenly; every other pair rounded on
    /// its own.
    fn round(&self, x: &mut [f64]) {
        let spans = bridge(x, self.bridged, self.resolution_px);
        quantise_outside(x, &spans, self.resolution_px);
    }
}

/// Replaces each span of `x` by its sum, rounded to `resolution_px`, spread evenly over the
/// span (what a tracker reports for pairs it measured as one displacement); returns a mask of
/// the pairs so set.
pub fn bridge(x: &mut [f64], spans: &[std::ops::Range<usize>], resolution_px: f64) -> Vec<bool> {
    let mut bridged = vec![false; if spans.is_empty() { 0 } else { x.len() }];
    let n = x.len();
    for span in spans.iter().filter(|r| r.end <= n && !r.is_empty()) {
        let mut total = [x[span.clone()].iter().sum::<f64>()];
        quantise(&mut total, resolution_px);
        let each = total[0] / span.len() as f64;
        x[span.clone()].iter_mut().for_each(|v| *v = each);
        bridged[span.clone()].iter_mut().for_each(|b| *b = true);
    }
    bridged
}

/// [`quantise`] of the values whose `bridged` mask is unset (an empty mask: all of them).
fn quantise_outside(x: &mut [f64], bridged: &[bool], resolution_px: f64) {
    if resolution_px > 0.0 {
        for (k, v) in x.iter_mut().enumerate() {
            if !bridged.get(k).copied().unwrap_or(false) {
                *v = (*v / resolution_px).round() * resolution_px;
            }
        }
    }
}

/// What [`simulate`]'s error adds after the domain error; a caller that knows the cause better
/// (`audit::flows`: a record too large for the scenario) takes it off.
pub(crate) const DOMAIN_HINT: &str = "; check distance_m, led_offset_m and speed_kmh";

/// One simulated flow series of `s` at `seed`, as `measurement` reports it.
pub fn simulate(s: &Scenario, seed: u64, measurement: Measurement) -> Result<Flows, AuditError> {
    let mut s = s.clone();
    s.seed = seed;
    let (_, mut flows) = analytic_flows(&s).map_err(|e| {
        AuditError::new(
            "scenario",
            format!("the model leaves its domain: {e}{DOMAIN_HINT}"),
        )
    })?;
    measurement.apply(&mut flows, s.fps);
    Ok(flows)
}

/// Variance of a slice (divide by n - 1).
pub fn variance(x: &[f64]) -> f64 {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0)
}

fn covariance(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    x.iter()
        .zip(y)
        .map(|(a, b)| (a - mx) * (b - my))
        .sum::<f64>()
        / (n - 1.0)
}

/// Scales for which the model's flow variances over `range` match the data's there.
///
/// The flows are linear in the vibration amplitudes to first order (small angles), so with the
/// fitted axes off (F0) and at scale 1 (F1) the flows at scale k are F0 + k (F1 - F0) and the
/// variance is a quadratic in k, solved exactly; two simulations per seed, no iteration. A
/// gyro's chain is linear too (unrounded, as it is used here), so the same holds behind one.
///
/// An axis carrying road impulses is matched on its core variance instead (flows within the
/// tail rule of `signatures`, model and data alike): the kicks' variance is set by a Poisson
/// count of a handful of events, and matching the total would let the record's count rescale
/// the whole Gaussian road term. The core is monotone in k; solved by bisection on the same
/// F0 + k (F1 - F0).
///
/// Data on a grid (the paper's 0.1 px POC) are matched by F0 + k (F1 - F0) rounded as the data
/// were, also by bisection: the grid's rounding is not linear, and matching continuous
/// simulations to rounded data would miss by its variance (2 % of an i2v flow's, and for a V2I
/// flow of 0.023 px sd, which rounds mostly to 0, 20 % the other way).
pub fn calibrate(
    nominal: &Scenario,
    effects: &[Effect],
    measured: &Flows,
    range: std::ops::Range<usize>,
    seeds: &[u64],
    measurement: Measurement,
) -> Result<Model, AuditError> {
    let at = |k: f64| Model {
        scale_u: k,
        scale_v: k,
        effects: effects.to_vec(),
    };
    let (s0, s1) = (at(0.0).scenario(nominal), at(1.0).scenario(nominal));
    let mut runs = Vec::with_capacity(seeds.len());
    for &seed in seeds {
        let m = measurement.continuous();
        runs.push((simulate(&s0, seed, m)?, simulate(&s1, seed, m)?));
    }
    let scale = |axis: ImageAxis| {
        // Per seed: the whole series at scale 0 and its change per unit of scale.
        let parts: Vec<(&[f64], Vec<f64>)> = runs
            .iter()
            .map(|(f0, f1)| {
                let x0 = axis.flows(f0);
                let d = axis.flows(f1).iter().zip(x0).map(|(a, b)| a - b).collect();
                (x0, d)
            })
            .collect();
        let data = &axis.flows(measured)[range.clone()];
        let kicked = effects
            .iter()
            .any(|e| matches!(e, Effect::RoadImpulses { axis: a, .. } if *a == axis));
        let spread = |x: &[f64]| {
            if kicked {
                super::signatures::core_variance(x)
            } else {
                variance(x)
            }
        };
        let target = spread(data);
        let scale = if measurement.resolution_px > 0.0 {
            // Data on a grid are matched by simulations rounded to it: rounding adds about
            // grid^2 / 12 where the flows spread over many cells, and takes variance away where
            // they do not (a V2I flow of 0.023 px sd rounds mostly to 0).
            solve_monotone(&parts, target, |x| {
                let mut x = x.to_vec();
                measurement.round(&mut x);
                spread(&x[range.clone()])
            })
        } else if kicked {
            solve_monotone(&parts, target, |x| spread(&x[range.clone()]))
        } else {
            let sliced: Vec<(&[f64], Vec<f64>)> = parts
                .iter()
                .map(|(x0, d)| (&x0[range.clone()], d[range.clone()].to_vec()))
                .collect();
            Some(solve_variance(&sliced, target))
        };
        scale.ok_or_else(|| {
            AuditError::new(
                "measured",
                format!(
                    "no scale of the nominal vibration reaches the record's d{} spread of {} \
                     px^2, even a million times the nominal amplitudes: give the scenario a \
                     vibration on that axis",
                    axis.name(),
                    super::significant_digits(target, 3)
                ),
            )
        })
    };
    Ok(Model {
        scale_u: scale(ImageAxis::U)?,
        scale_v: scale(ImageAxis::V)?,
        effects: effects.to_vec(),
    })
}

/// The k >= 0 at which the mean over seeds of var(x0 + k d) is `target` (exact quadratic).
fn solve_variance(parts: &[(&[f64], Vec<f64>)], target: f64) -> f64 {
    let n = parts.len() as f64;
    let mut q = [0.0; 3];
    for (x0, d) in parts {
        q[0] += variance(d);
        q[1] += 2.0 * covariance(x0, d);
        q[2] += variance(x0);
    }
    let (a, b, c) = (q[0] / n, q[1] / n, q[2] / n - target);
    if a <= 0.0 {
        return 1.0;
    }
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return 0.0;
    }
    ((-b + disc.sqrt()) / (2.0 * a)).max(0.0)
}

/// The k >= 0 at which the mean over seeds of `spread(x0 + k d)` is `target`, for a spread
/// that grows with k (a core variance, a variance after rounding), by bisection. None when no
/// k up to 2^20 reaches it. As [`solve_variance`], 1 when nothing scales (d all zero).
fn solve_monotone(
    parts: &[(&[f64], Vec<f64>)],
    target: f64,
    spread: impl Fn(&[f64]) -> f64,
) -> Option<f64> {
    if parts.iter().all(|(_, d)| d.iter().all(|&v| v == 0.0)) {
        return Some(1.0);
    }
    let mean_spread = |k: f64| {
        parts
            .iter()
            .map(|(x0, d)| {
                let x: Vec<f64> = x0.iter().zip(d).map(|(a, b)| a + k * b).collect();
                spread(&x)
            })
            .sum::<f64>()
            / parts.len() as f64
    };
    if mean_spread(0.0) >= target {
        return Some(0.0);
    }
    const K_MAX: f64 = 1048576.0;
    let mut hi = 2.0;
    while mean_spread(hi) < target {
        if hi >= K_MAX {
            return None;
        }
        hi *= 2.0;
    }
    let mut lo = 0.0;
    // 2^-24 of the bracket (of 64, as for any root below it, else relative): far below the
    // calibration's sampling error.
    let halvings = 24 + (hi / 64.0).log2().max(0.0) as usize;
    for _ in 0..halvings {
        let mid = (lo + hi) / 2.0;
        if mean_spread(mid) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some((lo + hi) / 2.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_roll_rms_read_from_its_increments_is_the_simulated_rms() {
        use crate::physics::vibration::Dof;
        // At 30 fps the OU's increments carry 2 s^2 (1 - rho) = 0.57 s^2, where s^2 (1 - rho^2)
        // would read 0.49 s^2 and an rms 8 % high.
        // A roll with its own time constant (1 s) is read with it: with the default's the rms
        // read 0.32 of the truth at 1000 fps.
        let default_s = crate::physics::vibration::DEFAULT_ROAD_TIME_CONSTANT_S;
        for (fps, tau_s) in [(30.0, default_s), (1000.0, default_s), (1000.0, 1.0)] {
            let mut s = crate::physics::defaults::scenario(crate::physics::scenario::Link::I2v);
            s.vibration = Default::default();
            s.vibration.camera.roll.road_time_constant_s = tau_s;
            s.fps = fps;
            Effect::CameraRoll { rms_mrad: 4.0 }.apply(&mut s);
            let frames = 400_000;
            let series = s.vibration.sample(7, frames, fps, s.speed_mps());
            let roll = &series.camera[Dof::Roll as usize];
            let steps: Vec<f64> = roll.windows(2).map(|w| w[1] - w[0]).collect();
            let var = steps.iter().map(|d| d * d).sum::<f64>() / steps.len() as f64;
            let rms = roll_rms_mrad(fps, var, tau_s);
            assert!((rms / 4.0 - 1.0).abs() < 0.02, "{fps} fps: {rms} mrad");
        }
    }

    #[test]
    fn flows_on_a_grid_are_calibrated_against_simulations_rounded_alike() {
        use crate::physics::scenario::Link;
        // Each record calibrated twice: as measured continuously, and rounded to 0.1 px as the
        // paper's POC reported it. The grid-aware scales must equal the continuous ones up to
        // the rounding's own noise; matching rounded data with continuous simulations missed by
        // the rounding's variance. i2v spreads over many cells; v2i's du (0.023 px sd) and
        // v2v's du (0.08 px sd) hardly leave zero.
        let grid = Measurement {
            resolution_px: 0.1,
            ..Default::default()
        };
        let continuous = Measurement::default();
        for (link, aware_max, unaware_min) in [
            (Link::I2v, 0.01, 0.005),
            (Link::V2i, 0.04, 0.08),
            (Link::V2v, 0.02, 0.04),
        ] {
            let nominal = crate::physics::defaults::scenario(link);
            let (mut aware, mut unaware) = ([0.0f64; 2], [0.0f64; 2]);
            for record_seed in 0..8 {
                let seeds: Vec<u64> = (0..4).map(|i| split_seed(11 + record_seed, i)).collect();
                let clean = simulate(&nominal, 1000 + record_seed, continuous).unwrap();
                let mut rounded = clean.clone();
                grid.apply(&mut rounded, nominal.fps);
                let n = clean.du.len();
                let fit = |data: &Flows, m: Measurement| {
                    let model = calibrate(&nominal, &[], data, 0..n, &seeds, m).unwrap();
                    [model.scale_u, model.scale_v]
                };
                let truth = fit(&clean, continuous);
                let (on_grid, off_grid) = (fit(&rounded, grid), fit(&rounded, continuous));
                for i in 0..2 {
                    aware[i] = aware[i].max((on_grid[i] / truth[i] - 1.0).abs());
                    unaware[i] = unaware[i].max((off_grid[i] / truth[i] - 1.0).abs());
                }
            }
            assert!(aware.iter().all(|&e| e < aware_max), "{link:?}: {aware:?}");
            assert!(unaware[0] > unaware_min, "{link:?}: {unaware:?}");
        }
    }

    #[test]
    fn a_grid_calibration_reaches_scales_far_past_the_nominal() {
        use crate::physics::scenario::Link;
        use crate::physics::vibration::{Dof, Vehicle};
        // A nominal vibration a hundredth of the record's: every simulation rounds to 0 at
        // scale 1, and the scale is found a hundred times out (it stopped at 64 once).
        let truth = crate::physics::defaults::scenario(Link::V2i);
        let mut small = truth.clone();
        for dof in [Dof::X, Dof::Y] {
            small
                .vibration
                .vehicle_mut(Vehicle::Transmitter)
                .scale(dof, 0.01);
        }
        let grid = Measurement {
            resolution_px: 0.1,
            ..Default::default()
        };
        let measured = simulate(&truth, 5, grid).unwrap();
        let n = measured.du.len();
        let seeds = [5];
        let fitted = calibrate(&small, &[], &measured, 0..n, &seeds, grid).unwrap();
        for k in [fitted.scale_u, fitted.scale_v] {
            assert!((k / 100.0 - 1.0).abs() < 0.02, "{fitted:?}");
        }
        // An axis the nominal does not vibrate at all keeps its scale, on the grid as off it.
        let mut still = truth.clone();
        still
            .vibration
            .vehicle_mut(Vehicle::Transmitter)
            .scale(Dof::Y, 0.0);
        let on_grid = calibrate(&still, &[], &measured, 0..n, &seeds, grid).unwrap();
        let off_grid = calibrate(&still, &[], &measured, 0..n, &seeds, Measurement::default());
        assert_eq!(on_grid.scale_v, off_grid.unwrap().scale_v);
    }

    #[test]
    fn bridged_spans_report_their_displacement_rounded_once_and_spread_evenly() {
        let mut f = Flows {
            du: vec![0.12, 0.04, 0.04, 0.05, 0.31],
            dv: vec![0.0; 5],
        };
        let span = 1..4;
        let m = Measurement {
            resolution_px: 0.1,
            bridged: std::slice::from_ref(&span),
            ..Default::default()
        };
        m.apply(&mut f, 1000.0);
        // Pairs 1-3 carry 0.13 px together: rounded once to 0.1, a third each; the others
        // are rounded one by one.
        for (got, want) in f.du.iter().zip([0.1, 0.1 / 3.0, 0.1 / 3.0, 0.1 / 3.0, 0.3]) {
            assert!((got - want).abs() < 1e-12, "{:?}", f.du);
        }
        let data = Flows {
            du: f.du.clone(),
            dv: vec![0.0; 5],
        };
        assert_eq!(
            detect_resolution_px(&data, std::slice::from_ref(&span)),
            0.1
        );
        assert_eq!(detect_resolution_px(&data, &[]), 0.0);
    }

    #[test]
    fn split_seeds_differ_and_quantise_rounds_to_the_grid() {
        assert_ne!(split_seed(1, 0), split_seed(1, 1));
        assert_ne!(split_seed(1, 0), split_seed(2, 0));
        let mut x = vec![0.04, 0.06, -0.149, 1.234];
        quantise(&mut x, 0.1);
        for (got, want) in x.iter().zip([0.0, 0.1, -0.1, 1.2]) {
            assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        }
        let f = Flows {
            du: x.clone(),
            dv: x,
        };
        assert_eq!(detect_resolution_px(&f, &[]), 0.1);
    }
}
