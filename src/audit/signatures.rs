//! Residual signatures: statistics of a flow series that the calibrated baseline predicts,
//! computed the same way on the data and on every null simulation.
//!
//! Every statistic works on residual flows: the data minus the noise-free motion of the model
//! (the drift of its transmitter offset), minus the fitted 1/z^2 drift for links whose distance
//! closes. Spectra are taken after removing a quadratic trend, so a drift never looks like a
//! low-frequency peak.

use super::model::{ImageAxis, Model};
use super::AuditError;
use crate::physics::motion::{analytic_flows, Flows};
use crate::physics::scenario::Scenario;
use crate::physics::vibration::Vibration;
use crate::stats::spectrum::{welch, Spectrum};
use crate::stats::tail::{ln_f_upper_tail, ln_tail_of_maximum, trigamma, z_of_ln_tail};

/// Lowest frequency searched for peaks and shape: below it a 5 s record has too few cycles.
pub const BAND_LO_HZ: f64 = 1.0;
/// Highest: vehicle vibration lies below ~20 Hz; 60 Hz leaves room for mounts and engines.
pub const BAND_HI_HZ: f64 = 60.0;
/// Flows beyond this many robust sds (1.4826 MAD) from the median count as tail events.
pub const TAIL_SDS: f64 = 5.0;

/// The noise-free motion of a model, per flow pair.
#[derive(Debug, Clone)]
pub struct Geometry {
    /// Flows of the model without vibration (the drift of its offset).
    pub drift: Flows,
    /// d(u)/d(x offset) per flow pair: f (1/z_(k+1) - 1/z_k), px per metre; zero if the
    /// distance does not change. The same for v and the y offset.
    pub drift_per_m: Vec<f64>,
    /// Image position relative to the principal point, mid pair, px.
    pub u_rel_px: Vec<f64>,
    pub v_rel_px: Vec<f64>,
    pub closes: bool,
}

impl Geometry {
    pub fn of(nominal: &Scenario, model: &Model) -> Result<Self, AuditError> {
        let mut s = model.scenario(nominal);
        s.vibration = Vibration::default();
        let (track, drift) = analytic_flows(&s).map_err(|e| {
            AuditError::new("scenario", format!("the model leaves its domain: {e}"))
        })?;
        let f = s.camera.focal_px();
        let (cx, cy) = s.camera.principal_point_px();
        let mid = |x: &[f64], c: f64| -> Vec<f64> {
            x.windows(2).map(|w| (w[0] + w[1]) / 2.0 - c).collect()
        };
        Ok(Self {
            drift,
            drift_per_m: track
                .depth_m
                .windows(2)
                .map(|w| f * (1.0 / w[1] - 1.0 / w[0]))
                .collect(),
            u_rel_px: mid(&track.u_px, cx),
            v_rel_px: mid(&track.v_px, cy),
            closes: s.link.closes_distance(),
        })
    }
}

/// The spectral peak of one axis against the null mean spectrum.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    /// max over the band of ln(PSD / null mean PSD).
    pub log_ratio: f64,
    pub freq_hz: f64,
}

/// Every statistic of one series over a range of flow pairs.
#[derive(Debug, Clone)]
pub struct Stats {
    /// Offset (m) the 1/z^2 drift regression adds to the model's; NaN if the distance is fixed.
    pub offset_m: [f64; 2],
    /// The same regression with an intercept (the steady drift [`Stats::mean_px`] beside it):
    /// the offset a record with a steady drift reads (`transmitter_offset`), noisier than
    /// `offset_m` because 1 and 1/z^2 are alike over a record.
    pub steady_offset_m: [f64; 2],
    /// Correlation of chunk means of the flow with the drift regressor (evidence only).
    pub drift_r: [f64; 2],
    /// The steady mean flow beyond the model's geometry, px per frame: the intercept of the
    /// regression on [1, drift] (without it, a steady 0.05 px read as 0.018 px and an offset).
    pub mean_px: [f64; 2],
    /// The straight-line trend over the record beside the drift fit (px per frame, end minus
    /// start; [`straight_line_regressor`]): an offset's 1/z^2 drift cannot make it. NaN if the
    /// distance is fixed.
    pub line_px: [f64; 2],
    /// Tail events (runs of flows beyond [`TAIL_SDS`]) per axis, their mean size (summed
    /// excursion of a run) and the robust sd, px.
    pub tail_count: [f64; 2],
    pub tail_mean_abs_px: [f64; 2],
    pub robust_sd_px: [f64; 2],
    /// Residual flows after the drift fit (what spectra and modes are fitted on).
    pub residual: Flows,
    pub psd: [Spectrum; 2],
}

fn median(x: &mut [f64]) -> f64 {
    x.sort_by(f64::total_cmp);
    let n = x.len();
    if n % 2 == 1 {
        x[n / 2]
    } else {
        (x[n / 2 - 1] + x[n / 2]) / 2.0
    }
}

fn pearson(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx).powi(2);
        syy += (b - my).powi(2);
    }
    sxy / (sxx * syy).sqrt()
}

/// Half-width of the moving average the roll estimator's high-pass subtracts: 21 frames keep
/// 95 % of white power and pass 3 Hz and 10 Hz (at 1000 fps) at 0.6 % and 7 %.
pub const HIGH_PASS_HALF_WIDTH: usize = 10;

/// x minus its centred moving average over 2w + 1 samples (shortened at the ends).
pub fn high_pass(x: &[f64]) -> Vec<f64> {
    let w = HIGH_PASS_HALF_WIDTH;
    let mut prefix = vec![0.0; x.len() + 1];
    for (k, v) in x.iter().enumerate() {
        prefix[k + 1] = prefix[k] + v;
    }
    (0..x.len())
        .map(|k| {
            let (lo, hi) = (k.saturating_sub(w), (k + w + 1).min(x.len()));
            x[k] - (prefix[hi] - prefix[lo]) / (hi - lo) as f64
        })
        .collect()
}

/// Removes the least-squares quadratic in the sample index.
pub fn detrend_quadratic(x: &[f64]) -> Vec<f64> {
    let n = x.len();
    let t: Vec<f64> = (0..n)
        .map(|k| 2.0 * k as f64 / (n - 1).max(1) as f64 - 1.0)
        .collect();
    // Orthogonal basis 1, t, t^2 - mean(t^2) is close enough to orthogonal on a uniform grid
    // that three projections (with Gram-Schmidt) give the LS fit.
    let mut basis: Vec<Vec<f64>> = vec![vec![1.0; n], t.clone(), t.iter().map(|v| v * v).collect()];
    for i in 0..basis.len() {
        for j in 0..i {
            let (bi, bj) = (basis[i].clone(), &basis[j]);
            let c = dot(&bi, bj) / dot(bj, bj);
            basis[i] = bi.iter().zip(bj).map(|(a, b)| a - c * b).collect();
        }
    }
    let mut r = x.to_vec();
    for b in &basis {
        let c = dot(&r, b) / dot(b, b);
        r.iter_mut().zip(b).for_each(|(v, bv)| *v -= c * bv);
    }
    r
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Welch segment for a series of `n` samples: 1024 (about 1 Hz at 1000 fps) when there are
/// at least 4 segments' worth, else the largest power of two giving 4.
pub fn segment_len(n: usize) -> usize {
    let mut seg = 1024;
    while seg > 32 && seg * 4 > n {
        seg /= 2;
    }
    seg
}

/// Computes every statistic of `flows[range]` against `geometry`.
pub fn stats(flows: &Flows, range: std::ops::Range<usize>, geometry: &Geometry, fps: f64) -> Stats {
    let g = &geometry.drift_per_m[range.clone()];
    let g_centred = centred(g);
    let (gg, gg_centred) = (dot(g, g), dot(&g_centred, &g_centred));
    let fits = geometry.closes && gg_centred > 0.0;
    let line = if fits {
        straight_line_regressor(g)
    } else {
        Vec::new()
    };
    let ll = dot(&line, &line);
    let mut offset_m = [f64::NAN; 2];
    let mut steady_offset_m = [f64::NAN; 2];
    let mut drift_r = [f64::NAN; 2];
    let mut mean_px = [0.0; 2];
    let mut line_px = [f64::NAN; 2];
    let mut residual = Flows::default();
    for (i, axis) in [ImageAxis::U, ImageAxis::V].into_iter().enumerate() {
        let mut r: Vec<f64> = axis.flows(flows)[range.clone()]
            .iter()
            .zip(&axis.flows(&geometry.drift)[range.clone()])
            .map(|(x, d)| x - d)
            .collect();
        let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
        if fits {
            let slope = dot(&r, g) / gg;
            offset_m[i] = slope;
            // With an intercept, a steady drift (a curve, a relative speed) is the mean's.
            let steady_slope = dot(&r, &g_centred) / gg_centred;
            steady_offset_m[i] = steady_slope;
            mean_px[i] = mean(&r) - steady_slope * mean(g);
            // The shape of what the model's own drift leaves: with a nominal offset the raw flows
            // follow 1/z^2 whatever the extra trend is.
            drift_r[i] = chunk_correlation(&r, g);
            if ll > 0.0 {
                line_px[i] = dot(&r, &line) / ll * r.len() as f64;
            }
            r.iter_mut().zip(g).for_each(|(v, gk)| *v -= slope * gk);
        } else {
            mean_px[i] = mean(&r);
        }
        match axis {
            ImageAxis::U => residual.du = r,
            ImageAxis::V => residual.dv = r,
        }
    }
    let mut tail_count = [0.0; 2];
    let mut tail_mean_abs_px = [0.0; 2];
    let mut robust_sd_px = [0.0; 2];
    for (i, x) in [&residual.du, &residual.dv].into_iter().enumerate() {
        let (med, sd, threshold) = tail_rule(x);
        let events = tail_events(x, med, threshold);
        tail_count[i] = events.len() as f64;
        tail_mean_abs_px[i] = if events.is_empty() {
            0.0
        } else {
            events.iter().sum::<f64>() / events.len() as f64
        };
        robust_sd_px[i] = sd;
    }
    let seg = segment_len(residual.du.len());
    let psd = [
        welch(&detrend_quadratic(&residual.du), fps, seg),
        welch(&detrend_quadratic(&residual.dv), fps, seg),
    ];
    Stats {
        offset_m,
        steady_offset_m,
        drift_r,
        mean_px,
        line_px,
        tail_count,
        tail_mean_abs_px,
        robust_sd_px,
        residual,
        psd,
    }
}

/// The roll increments' variance (rad^2 per frame) from residual flows of an image at (a, b)
/// px from the principal point (per pair). Roll: du = -b dgamma, dv = a dgamma, so
/// E[du dv] = -a b var(dgamma). The body modes of du and dv share frequencies (3 and 10 Hz) and
/// their random phases would make a cross-moment of their own, so both are high-passed first;
/// the roll increments are white and keep 1 - 1/(2w + 1) of their cross-power, which is divided
/// out. NaN on the axis (a b = 0 throughout), where roll leaves no first-order trace.
pub fn roll_step_var_rad2(residual: &Flows, a: &[f64], b: &[f64]) -> f64 {
    let (hu, hv) = (high_pass(&residual.du), high_pass(&residual.dv));
    let (mut num, mut den) = (0.0, 0.0);
    for k in 0..a.len() {
        let ab = a[k] * b[k];
        num += -ab * hu[k] * hv[k];
        den += ab * ab;
    }
    den *= 1.0 - 1.0 / (2 * HIGH_PASS_HALF_WIDTH + 1) as f64;
    if den > 0.0 {
        num / den
    } else {
        f64::NAN
    }
}

/// The tail rule: (median, robust sd = 1.4826 MAD, threshold) of a series; a flow further than
/// the threshold from the median is a tail event.
pub fn tail_rule(x: &[f64]) -> (f64, f64, f64) {
    let med = median(&mut x.to_vec());
    let mut dev: Vec<f64> = x.iter().map(|y| (y - med).abs()).collect();
    let sd = 1.4826 * median(&mut dev);
    (med, sd, tail_threshold(sd))
}

/// The tail threshold for a robust sd: [`TAIL_SDS`] of them, and at least 0.3 px (on a 0.1 px
/// grid a tiny MAD rounds to 0: never let the threshold fall below a step).
pub fn tail_threshold(robust_sd_px: f64) -> f64 {
    (TAIL_SDS * robust_sd_px).max(0.3)
}

/// Sizes of the tail events of `x`: a run of consecutive flows further than `threshold` from
/// `centre` is one event, its size the run's summed excursion. A bump spread over several
/// frames (or a source that interpolates, as an IMU resampled to the frame rate does) is one
/// kick, not several independent ones.
pub fn tail_events(x: &[f64], centre: f64, threshold: f64) -> Vec<f64> {
    let mut events: Vec<f64> = Vec::new();
    let mut in_run = false;
    for y in x {
        let d = (y - centre).abs();
        match (d > threshold, in_run) {
            (true, true) => *events.last_mut().expect("in a run") += d,
            (true, false) => events.push(d),
            _ => {}
        }
        in_run = d > threshold;
    }
    events
}

/// Variance of the flows within the tail rule's threshold: the core a handful of impulse kicks
/// leaves alone.
pub fn core_variance(x: &[f64]) -> f64 {
    let (med, _, threshold) = tail_rule(x);
    let core: Vec<f64> = x
        .iter()
        .copied()
        .filter(|y| (y - med).abs() <= threshold)
        .collect();
    super::model::variance(&core)
}

/// Length of the windows whose variances the stationarity signature compares (s): long enough
/// for a variance, short enough that a change of road or speed within a 5 s record shows.
pub const VARIANCE_WINDOW_S: f64 = 0.5;

/// Windows of [`VARIANCE_WINDOW_S`] in `n` flows at `fps`: at least 4, at most 100.
pub fn variance_windows(n: usize, fps: f64) -> usize {
    ((n as f64 / (VARIANCE_WINDOW_S * fps)) as usize).clamp(4, 100)
}

/// Core variances ([`core_variance`]: each about its own mean, kicks left out) of `windows`
/// equal consecutive windows of `x` (a remainder at the end is left out).
pub fn window_variances(x: &[f64], windows: usize) -> Vec<f64> {
    let len = x.len() / windows.max(1);
    if len < 2 {
        return Vec::new();
    }
    x.chunks_exact(len)
        .take(windows)
        .map(core_variance)
        .collect()
}

/// How much the variance of `x` changes over the record: the sd of the natural log of its
/// window variances. A stationary model's flows keep it near its sampling spread; a change of
/// road surface, speed or driving raises it. Variances are floored at 1e-6 of the whole
/// record's, so a window of flows all rounded to zero stays finite.
pub fn variance_spread(x: &[f64], windows: usize) -> f64 {
    let logs = log_window_variances(x, windows);
    if logs.len() < 2 {
        return 0.0;
    }
    super::model::variance(&logs).sqrt()
}

/// ln of [`window_variances`], each floored at 1e-6 of the whole record's variance so a window of
/// flows all rounded to zero stays finite.
pub fn log_window_variances(x: &[f64], windows: usize) -> Vec<f64> {
    let floor = (super::model::variance(x) * 1e-6).max(1e-300);
    window_variances(x, windows)
        .iter()
        .map(|v| v.max(floor).ln())
        .collect()
}

/// Correlation of ten chunk means of the flow with those of the drift regressor.
/// `x` minus its mean.
pub fn centred(x: &[f64]) -> Vec<f64> {
    let m = x.iter().sum::<f64>() / x.len().max(1) as f64;
    x.iter().map(|v| v - m).collect()
}

/// The frame index with its projection on [1, g] removed (g the 1/z^2 drift regressor), per
/// frame of the record: the regression's coefficient on it is the straight-line trend of the
/// mean flow that neither a steady drift nor an offset explains.
pub fn straight_line_regressor(g: &[f64]) -> Vec<f64> {
    let t = centred(&(0..g.len()).map(|k| k as f64).collect::<Vec<_>>());
    let g = centred(g);
    let gg = dot(&g, &g);
    let along = if gg > 0.0 { dot(&t, &g) / gg } else { 0.0 };
    t.iter().zip(&g).map(|(tk, gk)| tk - along * gk).collect()
}

fn chunk_correlation(x: &[f64], g: &[f64]) -> f64 {
    let chunks = 10.min(x.len());
    let size = x.len() / chunks;
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    let (mx, mg): (Vec<f64>, Vec<f64>) = (0..chunks)
        .map(|c| {
            let r = c * size..(c + 1) * size;
            (mean(&x[r.clone()]), mean(&g[r]))
        })
        .unzip();
    pearson(&mx, &mg)
}

/// Indices of the spectrum's bins inside the search band, [`BAND_LO_HZ`] to `hi_hz`
/// ([`super::model::Measurement::band_hi_hz`]).
pub fn band(s: &Spectrum, hi_hz: f64) -> Vec<usize> {
    (0..s.freq_hz.len())
        .filter(|&k| s.freq_hz[k] >= BAND_LO_HZ && s.freq_hz[k] <= hi_hz)
        .collect()
}

/// ln(PSD / null mean PSD) at bin `k` (a null mean of 0 read as 1e-300).
pub fn log_ratio(psd: &Spectrum, null_mean: &[f64], k: usize) -> f64 {
    (psd.psd[k] / null_mean[k].max(1e-300)).ln()
}

/// The strongest excess of `psd` over `null_mean` in the band.
pub fn peak(psd: &Spectrum, null_mean: &[f64], hi_hz: f64) -> Peak {
    band(psd, hi_hz)
        .into_iter()
        .map(|k| Peak {
            log_ratio: log_ratio(psd, null_mean, k),
            freq_hz: psd.freq_hz[k],
        })
        .fold(
            Peak {
                log_ratio: f64::NEG_INFINITY,
                freq_hz: f64::NAN,
            },
            |m, p| if p.log_ratio > m.log_ratio { p } else { m },
        )
}

/// What chance makes of a band's largest ln(PSD / null mean PSD). A Welch bin is its spectrum
/// times a chi-square over its degrees of freedom `dof` (set by the segments and their overlap,
/// alike in every bin of the band), so a bin of the data over the mean of `runs` null runs is
/// F(dof, runs dof), and [`PeakNull::z`] reads the largest of `bins` such bins as the largest
/// of independent ones (adjacent Hann bins are correlated, so that errs on the side of a smaller
/// z). The maximum's tail is heavier than a normal's: z-scored against the null runs' maxima as
/// if normal, a 5 s record's chance peak read 5 sds with probability 3-4e-5, not 2.9e-7.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeakNull {
    pub dof: f64,
    pub bins: usize,
    pub runs: usize,
}

impl PeakNull {
    /// From each null run's band of ln(PSD / mean PSD of the other runs), `log_ratios[run][bin]`:
    /// `dof` solves psi_1(dof / 2) + psi_1((runs - 1) dof / 2) = the median bin's variance over
    /// the runs. Bins where the model has a sinusoidal mode vary less (a line of fixed amplitude
    /// is no chi-square), hence the median. Two things put `dof` low, on the side of a smaller z:
    /// the runs share their denominators (each run's is the others' mean), so their variance is
    /// about runs / (runs - 1) of one run's (`dof` about 4 % low at 24 runs, a reviewer's
    /// simulation), and the estimate is taken one standard error low (about 5 % at 24 runs and
    /// 60 bins), since an uncertain `dof` makes a heavier tail. Measured, the two together read
    /// chance peaks about as often as a normal says (docs/audit.md; the median alone, without
    /// the allowance, read z > 2.5 in 0.9 % of clean 5 s records, not 0.6 %). Bins with a
    /// non-finite ratio (an empty null bin) are left out; none left, or no spread at all, leaves
    /// `dof` NaN, and so the peak's z.
    pub fn of(log_ratios: &[Vec<f64>]) -> Self {
        let runs = log_ratios.len();
        let bins = log_ratios.first().map_or(0, Vec::len);
        let none = Self {
            dof: f64::NAN,
            bins,
            runs,
        };
        if runs < 3 || bins == 0 {
            return none;
        }
        let mut variances: Vec<f64> = (0..bins)
            .map(|b| log_ratios.iter().map(|r| r[b]).collect::<Vec<f64>>())
            .filter(|column| column.iter().all(|v| v.is_finite()))
            .map(|column| super::model::variance(&column))
            .collect();
        if variances.is_empty() {
            return none;
        }
        // The median of a sample variance over k = runs - 1 degrees of freedom is about
        // (1 - 2 / 9k)^3 of its mean (Wilson-Hilferty).
        let k = (runs - 1) as f64;
        let var = median(&mut variances) / (1.0 - 2.0 / (9.0 * k)).powi(3);
        if !(var > 0.0 && var.is_finite()) {
            return none;
        }
        let estimate = dof_of_log_ratio_variance(var, k);
        // A median's standard error is 1.2533 sd / sqrt(n); a sample variance's relative sd is
        // sqrt(2 / k).
        let relative_se = 1.2533 * (2.0 / k).sqrt() / (bins as f64).sqrt();
        Self {
            dof: estimate / (1.0 + relative_se),
            bins,
            runs,
        }
    }

    /// The normal-equivalent z of the data's peak (read against the mean of all the runs): the
    /// deviate whose upper tail is P(largest of `bins` bins > the peak).
    pub fn z(&self, peak: &Peak) -> f64 {
        if !self.dof.is_finite() || !peak.log_ratio.is_finite() {
            return f64::NAN;
        }
        let ln_q = ln_f_upper_tail(peak.log_ratio.exp(), self.dof, self.runs as f64 * self.dof);
        z_of_ln_tail(ln_tail_of_maximum(ln_q, self.bins))
    }
}

/// The `dof` whose ln F(dof, k dof) has variance `var`: psi_1(dof / 2) + psi_1(k dof / 2) falls
/// as `dof` grows, so bisect (in ln dof). At most 1e4: a Welch bin has about 1.9 per segment
/// (a 50,000-frame record about 180), and the incomplete beta function's continued fraction
/// stops converging near 3e4.
fn dof_of_log_ratio_variance(var: f64, k: f64) -> f64 {
    let (mut lo, mut hi) = (0.1f64, 1e4f64);
    for _ in 0..100 {
        let mid = (lo * hi).sqrt();
        if trigamma(mid / 2.0) + trigamma(k * mid / 2.0) > var {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (lo * hi).sqrt()
}

/// Bins either side of a line's own that may still carry it: a Hann window's main lobe spans
/// two bins each way.
const LINE_LOBE_BINS: usize = 2;
/// Bins either side, past the lobe, whose median is the local level a line stands above.
const LINE_LEVEL_BINS: usize = 8;

/// Above the search band, each bin's excess of ln(PSD / null mean) over its local level, the
/// median of ln(PSD / null mean) over the [`LINE_LEVEL_BINS`] bins each side beyond the bin's
/// main lobe, as (frequency, excess). A local level takes off a broadband excess (kicks, a
/// rougher road) and a smooth slope (white tracking noise rises as sin^2(pi f / fps) in flow;
/// smoothing or a slower sensor's chain falls off): only what is confined to a main lobe stands
/// out. The bins start 2.5 bins above `lo_hz`, so a mode in the band does not leak into them,
/// and leave out those within `reach_hz` + 2.5 bins of `in_band_peak_hz`, where the band's mode
/// fit may place (and has fitted) a line.
pub fn line_excesses(
    psd: &Spectrum,
    null_mean: &[f64],
    (lo_hz, hi_hz): (f64, f64),
    in_band_peak_hz: f64,
    reach_hz: f64,
) -> Vec<(f64, f64)> {
    let df = psd.bin_width_hz();
    let fitted_in_band = |f: f64| (f - in_band_peak_hz).abs() <= reach_hz + 2.5 * df;
    let ratios: Vec<f64> = (0..psd.psd.len())
        .map(|k| log_ratio(psd, null_mean, k))
        .collect();
    let start_hz = lo_hz + 2.5 * df;
    let reach = LINE_LOBE_BINS + LINE_LEVEL_BINS;
    (0..ratios.len())
        .filter(|&k| {
            let f = psd.freq_hz[k];
            f > start_hz && f <= hi_hz && !fitted_in_band(f) && ratios[k].is_finite()
        })
        .filter_map(|k| {
            let mut level: Vec<f64> = (k.saturating_sub(reach)..(k + reach + 1).min(ratios.len()))
                .filter(|&j| j.abs_diff(k) > LINE_LOBE_BINS && ratios[j].is_finite())
                .map(|j| ratios[j])
                .collect();
            (level.len() >= LINE_LEVEL_BINS)
                .then(|| (psd.freq_hz[k], ratios[k] - median(&mut level)))
        })
        .collect()
}

/// Slope of ln(PSD / null mean) against ln f over the band, leaving out the bins near the peak:
/// the spectral shape the model gets wrong (a road spectrum steeper or flatter than modelled).
pub fn shape_slope(psd: &Spectrum, null_mean: &[f64], hi_hz: f64, peak_hz: f64) -> f64 {
    let df = psd.bin_width_hz();
    let (xs, ys): (Vec<f64>, Vec<f64>) = band(psd, hi_hz)
        .into_iter()
        .filter(|&k| (psd.freq_hz[k] - peak_hz).abs() > 2.5 * df)
        .map(|k| {
            (
                psd.freq_hz[k].ln(),
                (psd.psd[k] / null_mean[k].max(1e-300)).ln(),
            )
        })
        .unzip();
    let n = xs.len() as f64;
    if n < 3.0 {
        return 0.0;
    }
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let sxy: f64 = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = xs.iter().map(|x| (x - mx).powi(2)).sum();
    sxy / sxx
}

/// Mean and sd of a null sample (sd floored so a constant null does not give infinite z).
pub fn null_moments(xs: &[f64], sd_floor: f64) -> (f64, f64) {
    let finite: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    let n = finite.len().max(1) as f64;
    let m = finite.iter().sum::<f64>() / n;
    let var = finite.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (m, var.sqrt().max(sd_floor))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quadratic_detrend_removes_a_parabola_exactly() {
        let x: Vec<f64> = (0..500)
            .map(|k| 0.3 + 0.01 * k as f64 - 2e-5 * (k * k) as f64)
            .collect();
        assert!(detrend_quadratic(&x).iter().all(|v| v.abs() < 1e-9));
    }

    #[test]
    fn the_drift_regression_recovers_an_offset_exactly_without_vibration() {
        use crate::audit::model::{simulate, Effect};
        use crate::physics::defaults;
        use crate::physics::scenario::Link;
        let mut nominal = defaults::scenario(Link::I2v);
        nominal.vibration = Vibration::default();
        let mut actual = nominal.clone();
        Effect::TransmitterOffset {
            x_m: 1.2,
            y_m: -0.4,
        }
        .apply(&mut actual);
        let flows = simulate(&actual, 1, Default::default()).unwrap();
        let g = Geometry::of(&nominal, &Model::baseline()).unwrap();
        let s = stats(&flows, 0..flows.du.len(), &g, nominal.fps);
        // The drift is exactly linear in the offset: f x (1/z_(k+1) - 1/z_k).
        assert!((s.offset_m[0] - 1.2).abs() < 1e-9, "{:?}", s.offset_m);
        assert!((s.offset_m[1] + 0.4).abs() < 1e-9, "{:?}", s.offset_m);
        assert!(s.drift_r[0] > 0.999);
    }

    #[test]
    fn the_drift_shape_is_read_from_what_the_nominal_offset_leaves() {
        use crate::audit::model::simulate;
        use crate::physics::defaults;
        use crate::physics::scenario::Link;
        // A nominal offset drifts as 1/z^2 itself; a trend that falls over the record is no
        // offset, however much the raw flows (nominal drift included) follow 1/z^2.
        let mut nominal = defaults::scenario(Link::I2v);
        nominal.vibration = Vibration::default();
        nominal.led_offset_m = [2.0, 1.0];
        let mut flows = simulate(&nominal, 1, Default::default()).unwrap();
        let n = flows.du.len();
        for (k, du) in flows.du.iter_mut().enumerate() {
            *du += 0.05 * (1.0 - k as f64 / n as f64);
        }
        let g = Geometry::of(&nominal, &Model::baseline()).unwrap();
        let s = stats(&flows, 0..n, &g, nominal.fps);
        assert!(s.drift_r[0] < -0.5, "{:?}", s.drift_r);
        assert!(chunk_correlation(&flows.du, &g.drift_per_m[..n]) > 0.9);
    }

    #[test]
    fn a_run_of_tail_flows_is_one_event() {
        let x = [0.0, 2.0, 0.0, 1.5, 1.5, -1.0, 0.1, -3.0];
        assert_eq!(tail_events(&x, 0.0, 0.5), vec![2.0, 4.0, 3.0]);
    }

    #[test]
    fn the_variance_spread_sees_a_variance_that_changes_and_not_a_steady_one() {
        // A deterministic broadband series: steady variance, then the same at 3x the variance.
        let steady: Vec<f64> = (0..4000)
            .map(|k| ((k * 7919) % 1000) as f64 / 1000.0 - 0.5)
            .collect();
        let windows = variance_windows(steady.len(), 1000.0);
        assert_eq!(windows, 8);
        assert!(variance_spread(&steady, windows) < 0.05);
        let changing: Vec<f64> = steady
            .iter()
            .enumerate()
            .map(|(k, v)| if k < 2000 { *v } else { v * 3f64.sqrt() })
            .collect();
        // Four windows at ln 1 and four at ln 3: sd = ln 3 / 2 * sqrt(8 / 7).
        let expected = 3f64.ln() / 2.0 * (8.0f64 / 7.0).sqrt();
        assert!((variance_spread(&changing, windows) - expected).abs() < 0.05);
        // Windows are at least 4, at most 100; a series of zeros stays finite.
        assert_eq!(variance_windows(256, 1000.0), 4);
        assert_eq!(variance_windows(1_000_000, 1000.0), 100);
        assert_eq!(variance_spread(&[0.0; 400], 4), 0.0);
    }

    #[test]
    fn segments_shrink_for_short_records() {
        assert_eq!(segment_len(4999), 1024);
        assert_eq!(segment_len(499), 64);
    }
}
