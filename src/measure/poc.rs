//! Phase-only correlation (POC) and cross-correlation shift estimation between consecutive
//! frames, at sub-pixel accuracy.
//!
//! Sign convention (CONVENTIONS.md): u = column (right), v = row (down). The estimate for the
//! pair (k, k+1) is the displacement (du, dv) of the content from frame k to frame k+1, i.e.
//! frame_(k+1)(u, v) ~ frame_k(u - du, v - dv). With F_k the 2-D DFT of frame k the weighted
//! cross spectrum R = W conj(F_k) F_(k+1) ~ W |F_k|^2 exp(-2 pi i (f_u du / width + f_v dv /
//! height)), so its inverse DFT peaks at (du, dv).
//!
//! FFT normalisation: forward scaled by 1 / sqrt(pixels) (so squared cross-spectrum
//! magnitudes of 16-bit full frames stay inside f32), inverse unnormalised (only the argmax
//! and the shape of the peak matter).
//!
//! Two sub-pixel estimators:
//! - [`Subpixel::Continuous`] (default): the weighted cross spectrum is the exact
//!   band-limited (DFT-interpolated) correlation surface c(d) = Re sum R exp(2 pi i f.d); start
//!   at the integer peak and climb c(d) with Newton steps on its analytic gradient and Hessian.
//!   With the cross-correlation weighting (W = 1) this is the maximum-likelihood shift for
//!   white noise, with no grid and no peak-model error.
//! - [`Subpixel::PaperGrid`]: the paper's procedure: phase-only spectrum (W = 1 / |F_k F_(k+1)|),
//!   integer peak, then a 0.1 px grid search of the sinc (Dirichlet-kernel) peak model over the
//!   3 x 3 neighbourhood, as Yamazato et al. (after Takita et al.) did.
//!
//! Only the non-negative horizontal frequencies are kept (the frames are real, so the other
//! half is the complex conjugate): rows go through real-to-complex FFTs (`realfft`), a
//! transpose in cache-sized strips, then complex FFTs along the columns. Spectra are reused:
//! each frame is transformed once even though it takes part in two pairs. All buffers are
//! allocated in [`Poc::new`]; pushing a frame allocates nothing.

use std::f64::consts::PI;
use std::sync::Arc;

use realfft::{RealFftPlanner, RealToComplex};
use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Subpixel {
    #[default]
    Continuous,
    PaperGrid,
}

/// Spatial window applied (after removing the mean) before the FFT.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Window {
    /// None: right when the content sits inside the ROI on a flat background (the tracker's
    /// case), where a window would only pull the estimate towards zero.
    #[default]
    None,
    /// Periodic Hann: for content that runs across the ROI border.
    Hann,
}

/// Spectral weighting of the cross spectrum.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case", tag = "type")]
pub enum Weighting {
    /// W = 1: plain cross-correlation; the signal's own spectrum is the low-pass weight.
    #[default]
    CrossCorrelation,
    /// W = G(f) / |conj(F_k) F_(k+1)|: phase only with a Gaussian low-pass G of standard
    /// deviation `sigma_cycles_per_px` (none when absent).
    PhaseOnly { sigma_cycles_per_px: Option<f64> },
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PocConfig {
    pub subpixel: Subpixel,
    pub window: Window,
    pub weighting: Weighting,
    /// Search the integer peak only within this many pixels of zero shift on each axis:
    /// bounds the search inside the motion model's reach so a periodic LED array cannot alias
    /// to a neighbouring pitch. `None`: the whole plane.
    pub max_shift_px: Option<f64>,
}

impl Default for PocConfig {
    fn default() -> Self {
        Self {
            subpixel: Subpixel::Continuous,
            window: Window::None,
            weighting: Weighting::CrossCorrelation,
            max_shift_px: None,
        }
    }
}

impl PocConfig {
    /// The paper's POC: phase only, grid-searched sinc peak.
    pub fn paper() -> Self {
        Self {
            subpixel: Subpixel::PaperGrid,
            window: Window::Hann,
            weighting: Weighting::PhaseOnly {
                sigma_cycles_per_px: None,
            },
            max_shift_px: None,
        }
    }
}

/// One displacement estimate, px per frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shift {
    pub du_px: f64,
    pub dv_px: f64,
    /// Height of the normalised correlation peak (0..1; near 1 for a clean match).
    pub peak: f64,
}

pub struct Poc {
    config: PocConfig,
    width: usize,
    height: usize,
    /// Kept horizontal frequencies 0..=width/2.
    half: usize,
    fwd_row: Arc<dyn RealToComplex<f32>>,
    fwd_col: Arc<dyn Fft<f32>>,
    inv_row: Arc<dyn Fft<f32>>,
    inv_col: Arc<dyn Fft<f32>>,
    scratch: Vec<Complex32>,
    row_scratch: Vec<Complex32>,
    /// Per-pixel factor applied after removing the mean: the Hann window (none: `scale`)
    /// times `scale`.
    window: Option<Vec<f32>>,
    /// 1 / sqrt(pixels): keeps squared cross-spectrum magnitudes of 16-bit full frames in f32.
    scale: f32,
    /// One row of the mean-free frame: the real FFT's input (which it overwrites).
    line: Vec<f32>,
    /// The full complex plane: the correlation surface of the unbounded search.
    rows: Vec<Complex32>,
    /// Half spectra, transposed: index f_u * height + f_v.
    prev: Vec<Complex32>,
    cur: Vec<Complex32>,
    /// Their power spectra |F|^2, for the pruning bound.
    power_prev: Vec<f32>,
    power_cur: Vec<f32>,
    /// Row spectra before the transpose; the unbounded search's cross spectrum.
    work: Vec<Complex32>,
    has_prev: bool,
    /// Signed frequencies, cycles per image, of each storage index.
    freq_u: Vec<f64>,
    freq_v: Vec<f64>,
    /// exp(i 2 pi f d / n) per storage index at the current Newton point.
    phasor_u: Vec<(f64, f64)>,
    phasor_v: Vec<[f32; 2]>,
    /// The cross-spectrum bins that carry weight, row by row: (f_u index, start, end) into
    /// the `bin_*` arrays (f_v index, signed f_v, value). Bins below 1e-5 of the strongest
    /// change c(d) by far less than the noise and are skipped, which makes large frames cheap.
    rows_used: Vec<(usize, usize, usize)>,
    /// Largest squared magnitude per block of `BLOCK_BINS` consecutive bins.
    block_max: Vec<f32>,
    bin_kv: Vec<u32>,
    bin_fv: Vec<f32>,
    bin_re: Vec<f32>,
    bin_im: Vec<f32>,
    /// c(d) at the integer shifts |du|, |dv| <= grid_radius, row-major by dv.
    grid: Vec<f64>,
    grid_radius: i64,
    /// The bounded search's radius (`None`: search the whole plane) and its phasor tables
    /// exp(2 pi i k d / n) for the grid's shifts d: by f_v index then shift, and by shift
    /// then f_u index.
    bound: Option<i64>,
    grid_phasor_v: Vec<[f32; 2]>,
    grid_phasor_u: Vec<(f64, f64)>,
    lowpass: Vec<f32>,
}

/// Signed frequency of DFT index k of an n-point transform; the Nyquist bin maps to 0 weight.
fn signed_freq(k: usize, n: usize) -> f64 {
    if 2 * k < n {
        k as f64
    } else {
        k as f64 - n as f64
    }
}

fn is_nyquist(k: usize, n: usize) -> bool {
    n.is_multiple_of(2) && 2 * k == n
}

/// exp(2 pi i m / n) for m in 0..n.
fn twiddles(n: usize) -> Vec<(f64, f64)> {
    (0..n)
        .map(|m| (2.0 * PI * m as f64 / n as f64).sin_cos())
        .map(|(s, c)| (c, s))
        .collect()
}

/// Rows per strip of the forward transform (16 rows of 513 bins: 66 kB).
const STRIP_ROWS: usize = 16;

/// Bins per block of the pruning bound.
const BLOCK_BINS: usize = 8;

impl Poc {
    /// Plans the FFTs and allocates every buffer for `width x height` px ROIs.
    pub fn new(width: usize, height: usize, config: PocConfig) -> Self {
        assert!(width >= 4 && height >= 4, "POC needs at least 4 x 4 px");
        let mut planner = FftPlanner::<f32>::new();
        let fwd_row = RealFftPlanner::<f32>::new().plan_fft_forward(width);
        let fwd_col = planner.plan_fft_forward(height);
        let inv_row = planner.plan_fft_inverse(width);
        let inv_col = planner.plan_fft_inverse(height);
        let scratch_len = [&fwd_col, &inv_row, &inv_col]
            .iter()
            .map(|f| f.get_inplace_scratch_len())
            .max()
            .unwrap_or(0);
        let half = width / 2 + 1;
        let scale = 1.0 / ((width * height) as f64).sqrt();
        let hann = |i: usize, n: usize| 0.5 - 0.5 * (2.0 * PI * i as f64 / n as f64).cos();
        let window = match config.window {
            Window::None => None,
            Window::Hann => Some(
                (0..width * height)
                    .map(|i| (scale * hann(i % width, width) * hann(i / width, height)) as f32)
                    .collect(),
            ),
        };
        let freq_u: Vec<f64> = (0..half).map(|k| signed_freq(k, width)).collect();
        let freq_v: Vec<f64> = (0..height).map(|k| signed_freq(k, height)).collect();
        let lowpass = (0..half * height)
            .map(|i| {
                let (ku, kv) = (i / height, i % height);
                if is_nyquist(ku, width) || is_nyquist(kv, height) || (ku == 0 && kv == 0) {
                    return 0.0;
                }
                match config.weighting {
                    Weighting::PhaseOnly {
                        sigma_cycles_per_px: Some(s),
                    } => {
                        let (fu, fv) = (freq_u[ku] / width as f64, freq_v[kv] / height as f64);
                        (-(fu * fu + fv * fv) / (2.0 * s * s)).exp() as f32
                    }
                    _ => 1.0,
                }
            })
            .collect();
        // A small search bound: evaluate c(d) at the integer shifts directly from the kept
        // bins instead of inverting the whole plane.
        let bound = config
            .max_shift_px
            .map(|b| b.ceil().max(0.0) as i64)
            .filter(|&b| b <= 4 && 2 * (b + 2) < width.min(height) as i64);
        let (mut grid_phasor_u, mut grid_phasor_v) = (Vec::new(), Vec::new());
        if let Some(b) = bound {
            let r = b + 1;
            let (tu, tv) = (twiddles(width), twiddles(height));
            let (w, h) = (width as i64, height as i64);
            grid_phasor_v = (0..h)
                .flat_map(|k| (-r..=r).map(move |d| (k * d).rem_euclid(h) as usize))
                .map(|m| [tv[m].0 as f32, tv[m].1 as f32])
                .collect();
            grid_phasor_u = (-r..=r)
                .flat_map(|d| (0..half as i64).map(move |k| (k * d).rem_euclid(w) as usize))
                .map(|m| tu[m])
                .collect();
        }
        let zero = Complex32::new(0.0, 0.0);
        Self {
            config,
            width,
            height,
            half,
            scratch: vec![zero; scratch_len],
            row_scratch: fwd_row.make_scratch_vec(),
            fwd_row,
            fwd_col,
            inv_row,
            inv_col,
            window,
            scale: scale as f32,
            line: vec![0.0; width],
            rows: vec![zero; width * height],
            prev: vec![zero; half * height],
            cur: vec![zero; half * height],
            power_prev: vec![0.0; half * height],
            power_cur: vec![0.0; half * height],
            work: vec![zero; half * height],
            has_prev: false,
            freq_u,
            freq_v,
            phasor_u: vec![(0.0, 0.0); half],
            phasor_v: vec![[0.0; 2]; height],
            rows_used: Vec::with_capacity(half),
            block_max: vec![0.0; (half * height).div_ceil(BLOCK_BINS)],
            bin_kv: Vec::with_capacity(half * height),
            bin_fv: Vec::with_capacity(half * height),
            bin_re: Vec::with_capacity(half * height),
            bin_im: Vec::with_capacity(half * height),
            grid: Vec::with_capacity(121),
            grid_radius: 0,
            bound,
            grid_phasor_u,
            grid_phasor_v,
            lowpass,
        }
    }

    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Forgets the previous frame (the next push starts a new pair).
    pub fn reset(&mut self) {
        self.has_prev = false;
    }

    /// Adds the next frame (`width * height` px, row-major) and returns the shift from the
    /// previous one; `None` for the first frame or when either frame is flat.
    pub fn push(&mut self, frame: &[f32]) -> Option<Shift> {
        assert_eq!(frame.len(), self.width * self.height);
        let w = self.width;
        self.push_with(|y, line, k| {
            for (d, &s) in line.iter_mut().zip(&frame[y * w..(y + 1) * w]) {
                *d = s * k;
            }
        })
    }

    /// As [`Poc::push`], reading the ROI with top-left (x0, y0) from a larger frame of
    /// `frame_width` px rows (no copy).
    pub fn push_roi(
        &mut self,
        frame: &[u16],
        frame_width: usize,
        x0: usize,
        y0: usize,
    ) -> Option<Shift> {
        assert!(x0 + self.width <= frame_width);
        assert!((y0 + self.height) * frame_width <= frame.len());
        let w = self.width;
        self.push_with(|y, line, k| {
            let start = (y0 + y) * frame_width + x0;
            for (d, &s) in line.iter_mut().zip(&frame[start..start + w]) {
                *d = s as f32 * k;
            }
        })
    }

    /// The shift between two frames, independent of any earlier push.
    pub fn estimate(&mut self, a: &[f32], b: &[f32]) -> Option<Shift> {
        self.reset();
        self.push(a);
        self.push(b)
    }

    fn push_with(&mut self, fill: impl Fn(usize, &mut [f32], f32)) -> Option<Shift> {
        std::mem::swap(&mut self.prev, &mut self.cur);
        std::mem::swap(&mut self.power_prev, &mut self.power_cur);
        let flat = self.transform(fill);
        let had_prev = std::mem::replace(&mut self.has_prev, true);
        if !had_prev || flat {
            return None;
        }
        self.correlate()
    }

    /// Forward 2-D DFT (scaled by `scale`) of one frame into `cur`: rows by real FFTs,
    /// transposed strip by strip, then the columns; true when the frame is flat (`cur` is
    /// then zero, so the next pair gives no estimate either). `fill(y, line, k)` writes row y
    /// of the frame times k. With a window the mean goes first (the window would leak it into
    /// every bin); without one the mean only sets the DC bin, which carries no weight, so it
    /// stays.
    fn transform(&mut self, fill: impl Fn(usize, &mut [f32], f32)) -> bool {
        let (w, h, half) = (self.width, self.height, self.half);
        let mean = match self.window {
            Some(_) => {
                let mut sum = 0.0f64;
                for y in 0..h {
                    fill(y, &mut self.line, 1.0);
                    sum += self.line.iter().map(|&p| p as f64).sum::<f64>();
                }
                (sum / (w * h) as f64) as f32
            }
            None => 0.0,
        };
        let (mut flat, mut first) = (true, None);
        // Strips of rows: their spectra stay in cache while being transposed into `cur`.
        for y0 in (0..h).step_by(STRIP_ROWS) {
            let rows = STRIP_ROWS.min(h - y0);
            for r in 0..rows {
                let y = y0 + r;
                let factor = if self.window.is_some() {
                    1.0
                } else {
                    self.scale
                };
                fill(y, &mut self.line, factor);
                if flat {
                    // Stops at the first pixel that differs: free on any real frame.
                    let f = *first.get_or_insert(self.line[0]);
                    flat = self.line.iter().all(|&p| p == f);
                }
                if let Some(win) = &self.window {
                    for (p, &f) in self.line.iter_mut().zip(&win[y * w..(y + 1) * w]) {
                        *p = (*p - mean) * f;
                    }
                }
                self.fwd_row
                    .process_with_scratch(
                        &mut self.line,
                        &mut self.work[r * half..(r + 1) * half],
                        &mut self.row_scratch,
                    )
                    .expect("buffer lengths follow the plan");
            }
            let strip = &self.work[..rows * half];
            for (ku, column) in self.cur.chunks_exact_mut(h).enumerate() {
                for (out, row) in column[y0..y0 + rows]
                    .iter_mut()
                    .zip(strip.chunks_exact(half))
                {
                    *out = row[ku];
                }
            }
        }
        if flat {
            self.cur.fill(Complex32::new(0.0, 0.0));
            self.power_cur.fill(0.0);
            return true;
        }
        self.fwd_col
            .process_with_scratch(&mut self.cur, &mut self.scratch);
        for (p, c) in self.power_cur.iter_mut().zip(&self.cur) {
            *p = c.norm_sqr();
        }
        false
    }

    /// The weighted cross-spectrum bin W conj(a) b, with lowpass g.
    fn cross_bin(phase_only: bool, a: Complex32, b: Complex32, g: f32) -> Complex32 {
        let c = a.conj() * b;
        if !phase_only {
            return c * g;
        }
        let m = c.norm_sqr().sqrt();
        if m > 1e-20 {
            c * (g / m)
        } else {
            Complex32::new(0.0, 0.0)
        }
    }

    /// The largest squared magnitude of the weighted cross spectrum, |R|^2 = |F_k|^2
    /// |F_(k+1)|^2 g^2 (phase only: g^2), from the frames' power spectra; fills `block_max`
    /// with it per block of `BLOCK_BINS` consecutive bins, so `prune` skips the empty blocks.
    fn strongest(&mut self, phase_only: bool) -> f32 {
        let max = |m: f32, v: f32| if v > m { v } else { m };
        let bins = self
            .power_prev
            .chunks(BLOCK_BINS)
            .zip(self.power_cur.chunks(BLOCK_BINS))
            .zip(self.lowpass.chunks(BLOCK_BINS));
        let mut top = 0.0f32;
        for (out, ((a, b), g)) in self.block_max.iter_mut().zip(bins) {
            *out = a.iter().zip(b).zip(g).fold(0.0, |m, ((&a, &b), &g)| {
                max(m, if phase_only { g * g } else { a * b * (g * g) })
            });
            top = max(top, *out);
        }
        top
    }

    fn correlate(&mut self) -> Option<Shift> {
        let phase_only = matches!(self.config.weighting, Weighting::PhaseOnly { .. });
        let strongest = self.strongest(phase_only);
        if !strongest.is_finite() || strongest <= 0.0 {
            return None;
        }
        let norm = self.prune(strongest, phase_only);
        if norm <= 0.0 {
            return None;
        }
        let (iu, iv) = match self.bound {
            Some(b) => self.grid_peak(b),
            None => {
                self.grid_radius = -1;
                self.integer_peak()
            }
        };
        let peak_at = |s: &Self, du: i64, dv: i64| -> f64 {
            let r = s.grid_radius;
            if r >= 0 {
                let n = (2 * r + 1) as usize;
                s.grid[(dv + r) as usize * n + (du + r) as usize]
            } else {
                let x = du.rem_euclid(s.width as i64) as usize;
                let y = dv.rem_euclid(s.height as i64) as usize;
                s.rows[y * s.width + x].re as f64
            }
        };
        let (du, dv, top) = match self.config.subpixel {
            Subpixel::Continuous => {
                // Start from a three-point parabola through the plane: close enough to the
                // top for Newton to be inside the concave part even on a fine LED pitch.
                let parabola = |m: f64, c: f64, p: f64| {
                    let den = m - 2.0 * c + p;
                    if den < 0.0 {
                        (0.5 * (m - p) / den).clamp(-0.5, 0.5)
                    } else {
                        0.0
                    }
                };
                let c = peak_at(self, iu, iv);
                let ou = parabola(peak_at(self, iu - 1, iv), c, peak_at(self, iu + 1, iv));
                let ov = parabola(peak_at(self, iu, iv - 1), c, peak_at(self, iu, iv + 1));
                self.newton(iu as f64 + ou, iv as f64 + ov)
            }
            Subpixel::PaperGrid => {
                let mut near = [[0.0; 3]; 3];
                for (j, row) in near.iter_mut().enumerate() {
                    for (i, v) in row.iter_mut().enumerate() {
                        *v = peak_at(self, iu + i as i64 - 1, iv + j as i64 - 1);
                    }
                }
                let (a, b) = paper_grid_fit(&near, self.width, self.height);
                let (du, dv) = (iu as f64 + a, iv as f64 + b);
                (du, dv, self.surface(du, dv))
            }
        };
        Some(Shift {
            du_px: du,
            dv_px: dv,
            peak: top / norm,
        })
    }

    /// Inverse DFT of the cross spectrum into `rows` (real part = correlation plane) and its
    /// argmax within the search bound, as signed shifts.
    fn integer_peak(&mut self) -> (i64, i64) {
        let (w, h) = (self.width, self.height);
        let phase_only = matches!(self.config.weighting, Weighting::PhaseOnly { .. });
        for (((r, &a), &b), &g) in self
            .work
            .iter_mut()
            .zip(&self.prev)
            .zip(&self.cur)
            .zip(&self.lowpass)
        {
            *r = Self::cross_bin(phase_only, a, b, g);
        }
        self.inv_col
            .process_with_scratch(&mut self.work, &mut self.scratch);
        for y in 0..h {
            for ku in 0..w {
                self.rows[y * w + ku] = if ku < self.half {
                    self.work[ku * h + y]
                } else {
                    self.work[(w - ku) * h + y].conj()
                };
            }
        }
        self.inv_row
            .process_with_scratch(&mut self.rows, &mut self.scratch);
        let bound = |n: usize| -> i64 {
            let whole = (n as i64 - 1) / 2;
            match self.config.max_shift_px {
                Some(b) => (b.ceil() as i64).clamp(0, whole),
                None => whole,
            }
        };
        let (bu, bv) = (bound(w), bound(h));
        let mut best = (f32::NEG_INFINITY, 0, 0);
        for dv in -bv..=bv {
            let y = dv.rem_euclid(h as i64) as usize;
            for du in -bu..=bu {
                let x = du.rem_euclid(w as i64) as usize;
                let v = self.rows[y * w + x].re;
                if v > best.0 {
                    best = (v, du, dv);
                }
            }
        }
        (best.1, best.2)
    }

    /// Fills `phasor_u`, `phasor_v` with exp(i a f d) at the shift (du, dv): one sincos per
    /// axis and a recurrence over the frequencies (negative ones are conjugates).
    fn fill_phasors(&mut self, du: f64, dv: f64) {
        let (w, h) = (self.width, self.height);
        let (s, c) = (2.0 * PI * du / w as f64).sin_cos();
        let (mut pr, mut pi) = (1.0f64, 0.0f64);
        for (p, &f) in self.phasor_u.iter_mut().zip(&self.freq_u) {
            *p = if f < 0.0 { (pr, -pi) } else { (pr, pi) };
            (pr, pi) = (pr * c - pi * s, pr * s + pi * c);
        }
        let (s, c) = (2.0 * PI * dv / h as f64).sin_cos();
        let (mut pr, mut pi) = (1.0f64, 0.0f64);
        for m in 0..=h / 2 {
            if 2 * m < h {
                self.phasor_v[m] = [pr as f32, pi as f32];
            }
            if m > 0 {
                self.phasor_v[h - m] = [pr as f32, -pi as f32];
            }
            (pr, pi) = (pr * c - pi * s, pr * s + pi * c);
        }
    }

    /// c(d), its gradient and Hessian, from the kept bins of the half spectrum: per f_u row
    /// the sums over f_v run in f32, the rows add up in f64.
    fn surface_derivatives(&mut self, du: f64, dv: f64) -> (f64, [f64; 2], [f64; 3]) {
        let (au, av) = (2.0 * PI / self.width as f64, 2.0 * PI / self.height as f64);
        self.fill_phasors(du, dv);
        // Sums over the plane of: Re z, f_u Im z, f_v Im z, f_u^2 Re z, f_v^2 Re z, f_u f_v Re z
        // with z = R exp(i theta).
        let mut s = [0.0f64; 6];
        for &(ku, start, end) in &self.rows_used {
            // t = sum over f_v of (1, f_v, f_v^2) R exp(i av f_v dv), (re, im) pairs.
            let mut t = [0.0f32; 6];
            for i in start..end {
                let [pc, ps] = self.phasor_v[self.bin_kv[i] as usize];
                let (re, im, fv) = (self.bin_re[i], self.bin_im[i], self.bin_fv[i]);
                let (zr, zi) = (re * pc - im * ps, re * ps + im * pc);
                t[0] += zr;
                t[1] += zi;
                t[2] += fv * zr;
                t[3] += fv * zi;
                t[4] += fv * fv * zr;
                t[5] += fv * fv * zi;
            }
            let fu = self.freq_u[ku];
            let weight = if ku == 0 { 1.0 } else { 2.0 };
            let (ec, es) = self.phasor_u[ku];
            let re = |a: f32, b: f32| weight * (a as f64 * ec - b as f64 * es);
            let im = |a: f32, b: f32| weight * (a as f64 * es + b as f64 * ec);
            let (z0r, z0i) = (re(t[0], t[1]), im(t[0], t[1]));
            let (z1r, z1i) = (re(t[2], t[3]), im(t[2], t[3]));
            s[0] += z0r;
            s[1] += fu * z0i;
            s[2] += z1i;
            s[3] += fu * fu * z0r;
            s[4] += re(t[4], t[5]);
            s[5] += fu * z1r;
        }
        let grad = [-au * s[1], -av * s[2]];
        let hess = [-au * au * s[3], -av * av * s[4], -au * av * s[5]];
        (s[0], grad, hess)
    }

    fn surface(&mut self, du: f64, dv: f64) -> f64 {
        self.surface_derivatives(du, dv).0
    }

    /// c(d) on the integer grid |du|, |dv| <= b + 1 (one ring beyond the search for the
    /// sub-pixel neighbourhood) and its argmax within |d| <= b.
    fn grid_peak(&mut self, b: i64) -> (i64, i64) {
        let r = b + 1;
        let n = (2 * r + 1) as usize;
        self.grid_radius = r;
        self.grid.clear();
        self.grid.resize(n * n, 0.0);
        // Partial inverse DFT along f_v at the n shifts (f32), then along f_u (f64).
        let mut acc = [[0.0f32; 2]; 11];
        for &(ku, start, end) in &self.rows_used {
            acc[..n].fill([0.0; 2]);
            for i in start..end {
                let (re, im) = (self.bin_re[i], self.bin_im[i]);
                let k = self.bin_kv[i] as usize;
                for (a, &[pc, ps]) in acc[..n]
                    .iter_mut()
                    .zip(&self.grid_phasor_v[k * n..(k + 1) * n])
                {
                    a[0] += re * pc - im * ps;
                    a[1] += re * ps + im * pc;
                }
            }
            let weight = if ku == 0 { 1.0 } else { 2.0 };
            for (j, &[tr, ti]) in acc[..n].iter().enumerate() {
                for i in 0..n {
                    let (ec, es) = self.grid_phasor_u[i * self.half + ku];
                    self.grid[j * n + i] += weight * (tr as f64 * ec - ti as f64 * es);
                }
            }
        }
        let mut best = (f64::NEG_INFINITY, 0, 0);
        for dv in -b..=b {
            for du in -b..=b {
                let v = self.grid[(dv + r) as usize * n + (du + r) as usize];
                if v > best.0 {
                    best = (v, du, dv);
                }
            }
        }
        (best.1, best.2)
    }

    /// Lists the bins of the weighted cross spectrum that carry weight (see `rows_used`);
    /// `strongest` is the largest squared magnitude. Returns sum |R| over them (each f_u > 0
    /// row counted twice, for its conjugate half): the normalisation of `Shift::peak`.
    fn prune(&mut self, strongest: f32, phase_only: bool) -> f64 {
        let floor = strongest * 1e-10; // (1e-5)^2 on squared magnitudes
        self.rows_used.clear();
        self.bin_kv.clear();
        self.bin_fv.clear();
        self.bin_re.clear();
        self.bin_im.clear();
        let h = self.height;
        let mut norm = 0.0f64;
        for ku in 0..self.half {
            let start = self.bin_kv.len();
            let mut row_norm = 0.0f32;
            let row = ku * h..(ku + 1) * h;
            for j in row.start / BLOCK_BINS..row.end.div_ceil(BLOCK_BINS) {
                if self.block_max[j] <= floor {
                    continue;
                }
                let block = (j * BLOCK_BINS).max(row.start)..((j + 1) * BLOCK_BINS).min(row.end);
                for i in block {
                    let kv = i - row.start;
                    let g = self.lowpass[i];
                    let m2 = if phase_only {
                        g * g
                    } else {
                        self.power_prev[i] * self.power_cur[i] * (g * g)
                    };
                    let c = Self::cross_bin(phase_only, self.prev[i], self.cur[i], g);
                    if m2 > floor && (c.re != 0.0 || c.im != 0.0) {
                        self.bin_kv.push(kv as u32);
                        self.bin_fv.push(self.freq_v[kv] as f32);
                        self.bin_re.push(c.re);
                        self.bin_im.push(c.im);
                        row_norm += m2.sqrt();
                    }
                }
            }
            if self.bin_kv.len() > start {
                self.rows_used.push((ku, start, self.bin_kv.len()));
                norm += if ku == 0 { 1.0 } else { 2.0 } * row_norm as f64;
            }
        }
        norm
    }

    /// Newton ascent of c(d) from the integer peak; falls back to the best point reached when
    /// the surface is not concave there (a flat or noisy plane). Returns the point and c
    /// there (at convergence: c at the last evaluation, under 1e-4 px away, which differs
    /// only in second order).
    fn newton(&mut self, u0: f64, v0: f64) -> (f64, f64, f64) {
        let (mut u, mut v) = (u0, v0);
        for _ in 0..6 {
            let (c, g, [huu, hvv, huv]) = self.surface_derivatives(u, v);
            let det = huu * hvv - huv * huv;
            if !(huu < 0.0 && det > 0.0) {
                return (u, v, c);
            }
            let su = -(hvv * g[0] - huv * g[1]) / det;
            let sv = -(huu * g[1] - huv * g[0]) / det;
            // Damped: never jump further than 0.75 px from the start.
            u = (u + su).clamp(u0 - 0.75, u0 + 0.75);
            v = (v + sv).clamp(v0 - 0.75, v0 + 0.75);
            if su.abs() < 1e-4 && sv.abs() < 1e-4 {
                return (u, v, c);
            }
        }
        (u, v, self.surface(u, v))
    }
}

/// Dirichlet kernel: the POC peak of an n-point band-limited signal shifted by d.
fn dirichlet(x: f64, n: usize) -> f64 {
    let s = (PI * x / n as f64).sin();
    if s.abs() < 1e-12 {
        1.0
    } else {
        (PI * x).sin() / (n as f64 * s)
    }
}

/// The paper's sub-pixel step: the offset (0.1 px grid in [-0.5, 0.5] on each axis) whose
/// separable sinc peak model, scaled by its least-squares amplitude, best fits the 3 x 3
/// neighbourhood `near[dv + 1][du + 1]` of the integer peak.
pub fn paper_grid_fit(near: &[[f64; 3]; 3], width: usize, height: usize) -> (f64, f64) {
    let mut best = (f64::INFINITY, 0.0, 0.0);
    for a in -5..=5 {
        let du = a as f64 * 0.1;
        for b in -5..=5 {
            let dv = b as f64 * 0.1;
            let (mut mm, mut mr) = (0.0, 0.0);
            let mut model = [[0.0; 3]; 3];
            for j in 0..3 {
                for i in 0..3 {
                    let m = dirichlet(i as f64 - 1.0 - du, width)
                        * dirichlet(j as f64 - 1.0 - dv, height);
                    model[j][i] = m;
                    mm += m * m;
                    mr += m * near[j][i];
                }
            }
            let alpha = mr / mm;
            let mut err = 0.0;
            for j in 0..3 {
                for i in 0..3 {
                    err += (near[j][i] - alpha * model[j][i]).powi(2);
                }
            }
            if err < best.0 {
                best = (err, du, dv);
            }
        }
    }
    (best.1, best.2)
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::measure::render::spot_image;

    /// The obvious slow reference: the integer shift maximising the circular cross-correlation
    /// sum_x a(x) b(x + d) of the mean-free frames.
    fn naive_integer_shift(a: &[f32], b: &[f32], w: usize, h: usize) -> (i64, i64) {
        let mean = |f: &[f32]| f.iter().sum::<f32>() / f.len() as f32;
        let (ma, mb) = (mean(a), mean(b));
        let mut best = (f32::NEG_INFINITY, 0, 0);
        for dv in -(h as i64 / 2 - 1)..h as i64 / 2 {
            for du in -(w as i64 / 2 - 1)..w as i64 / 2 {
                let mut s = 0.0;
                for y in 0..h {
                    for x in 0..w {
                        let xs = (x as i64 + du).rem_euclid(w as i64) as usize;
                        let ys = (y as i64 + dv).rem_euclid(h as i64) as usize;
                        s += (a[y * w + x] - ma) * (b[ys * w + xs] - mb);
                    }
                }
                if s > best.0 {
                    best = (s, du, dv);
                }
            }
        }
        (best.1, best.2)
    }

    #[test]
    fn integer_peak_matches_naive_cross_correlation() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (w, h) = (12, 10);
        for _ in 0..20 {
            let a: Vec<f32> = (0..w * h).map(|_| rng.gen::<f32>()).collect();
            let (su, sv) = (rng.gen_range(-4..=4i64), rng.gen_range(-3..=3i64));
            // b(x) = a(x - s) circularly, plus a little noise.
            let b: Vec<f32> = (0..w * h)
                .map(|i| {
                    let (x, y) = ((i % w) as i64, (i / w) as i64);
                    let xs = (x - su).rem_euclid(w as i64) as usize;
                    let ys = (y - sv).rem_euclid(h as i64) as usize;
                    a[ys * w + xs] + 0.05 * rng.gen::<f32>()
                })
                .collect();
            let mut poc = Poc::new(w, h, PocConfig::default());
            let s = poc.estimate(&a, &b).unwrap();
            let naive = naive_integer_shift(&a, &b, w, h);
            assert_eq!(naive, (su, sv));
            assert_eq!((s.du_px.round() as i64, s.dv_px.round() as i64), naive);
        }
    }

    #[test]
    fn continuous_surface_matches_a_naive_dft_sum() {
        // c(d) from the half spectrum equals the full-plane sum of the naive DFT formula.
        let (w, h) = (8, 6);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let a: Vec<f32> = (0..w * h).map(|_| rng.gen::<f32>()).collect();
        let b: Vec<f32> = (0..w * h).map(|_| rng.gen::<f32>()).collect();
        let mut poc = Poc::new(w, h, PocConfig::default());
        poc.estimate(&a, &b).unwrap();
        let dft = |f: &[f32], ku: usize, kv: usize| {
            let m = f.iter().sum::<f32>() as f64 / f.len() as f64;
            let mut z = rustfft::num_complex::Complex64::new(0.0, 0.0);
            for y in 0..h {
                for x in 0..w {
                    let t = -2.0 * PI * (ku * x) as f64 / w as f64
                        - 2.0 * PI * (kv * y) as f64 / h as f64;
                    z += (f[y * w + x] as f64 - m)
                        * rustfft::num_complex::Complex64::from_polar(1.0, t);
                }
            }
            z
        };
        let (du, dv) = (0.37, -1.21);
        let mut want = 0.0;
        for kv in 0..h {
            for ku in 0..w {
                if ku == w / 2 || kv == h / 2 {
                    continue; // Nyquist bins carry no weight
                }
                let r = dft(&a, ku, kv).conj() * dft(&b, ku, kv);
                let t = 2.0
                    * PI
                    * (signed_freq(ku, w) * du / w as f64 + signed_freq(kv, h) * dv / h as f64);
                want += (r * rustfft::num_complex::Complex64::from_polar(1.0, t)).re;
            }
        }
        // The forward transform is scaled by 1 / sqrt(pixels), so R by 1 / pixels.
        let got = poc.surface(du, dv) * (w * h) as f64;
        assert!(
            (got - want).abs() < 1e-3 * want.abs().max(1.0),
            "{got} vs {want}"
        );
    }

    #[test]
    fn half_spectrum_matches_a_naive_dft() {
        // Without a window the mean stays in (it only sets the DC bin, of zero weight).
        // Odd width (realfft's odd path) and heights that leave a partial strip.
        for (w, h) in [(37, 20), (24, 33)] {
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            let a: Vec<f32> = (0..w * h).map(|_| rng.gen_range(0.0..255.0)).collect();
            let mut poc = Poc::new(w, h, PocConfig::default());
            assert!(poc.push(&a).is_none());
            let scale = 1.0 / ((w * h) as f64).sqrt();
            for ku in 0..w / 2 + 1 {
                for kv in 0..h {
                    let mut z = rustfft::num_complex::Complex64::new(0.0, 0.0);
                    for y in 0..h {
                        for x in 0..w {
                            let t = -2.0 * PI * (ku * x) as f64 / w as f64
                                - 2.0 * PI * (kv * y) as f64 / h as f64;
                            z += a[y * w + x] as f64
                                * rustfft::num_complex::Complex64::from_polar(scale, t);
                        }
                    }
                    let got = poc.cur[ku * h + kv];
                    let tol = 1e-5 * a.len() as f64 * 255.0 * scale;
                    assert!(
                        (got.re as f64 - z.re).abs() < tol && (got.im as f64 - z.im).abs() < tol,
                        "{w}x{h} bin ({ku}, {kv}): {got} vs {z}"
                    );
                }
            }
        }
    }

    #[test]
    fn bright_16_bit_full_frames_do_not_overflow() {
        // A 400 px square at 65,000 DN: unscaled, its squared cross-spectrum magnitudes
        // exceed f32.
        let (w, h) = (1024, 512);
        let square = |u: f64, v: f64| -> Vec<f32> {
            spot_image(w, h, u, v, 400.0, 1.0, 65_000.0)
                .into_iter()
                .map(|p| p.min(65_535.0))
                .collect()
        };
        let mut poc = Poc::new(
            w,
            h,
            PocConfig {
                max_shift_px: Some(2.0),
                ..Default::default()
            },
        );
        let s = poc
            .estimate(&square(500.0, 250.0), &square(500.6, 249.3))
            .unwrap();
        assert!(
            (s.du_px - 0.6).abs() < 0.01 && (s.dv_px + 0.7).abs() < 0.01,
            "{s:?}"
        );
    }

    #[test]
    fn sign_convention_content_moving_right_and_up_gives_positive_du_negative_dv() {
        let (w, h) = (32, 32);
        let a = spot_image(w, h, 15.2, 16.1, 3.0, 0.8, 200.0);
        let b = spot_image(w, h, 15.2 + 0.3, 16.1 - 0.2, 3.0, 0.8, 200.0);
        for config in [PocConfig::default(), PocConfig::paper()] {
            let s = Poc::new(w, h, config).estimate(&a, &b).unwrap();
            assert!(s.du_px > 0.15 && s.dv_px < -0.1, "{config:?}: {s:?}");
        }
        let s = Poc::new(w, h, PocConfig::default())
            .estimate(&a, &b)
            .unwrap();
        assert!(
            (s.du_px - 0.3).abs() < 1e-3 && (s.dv_px + 0.2).abs() < 1e-3,
            "{s:?}"
        );
        assert!(s.peak > 0.9);
    }

    #[test]
    fn small_spot_in_32px_roi_is_accurate_with_noise() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut poc = Poc::new(
            32,
            32,
            PocConfig {
                max_shift_px: Some(2.0),
                ..Default::default()
            },
        );
        let (mut sq, mut worst, n) = (0.0f64, 0.0f64, 200);
        for _ in 0..n {
            let side = rng.gen_range(2.0..4.0);
            let (u, v) = (rng.gen_range(14.0..17.0), rng.gen_range(14.0..17.0));
            let (du, dv) = (rng.gen_range(-1.5..1.5), rng.gen_range(-1.5..1.5));
            let noisy = |img: Vec<f32>, rng: &mut ChaCha8Rng| -> Vec<f32> {
                img.into_iter()
                    .map(|p| {
                        (p + 6.0 + rng.gen_range(-1.7f32..1.7))
                            .round()
                            .clamp(0.0, 255.0)
                    })
                    .collect()
            };
            let a = noisy(spot_image(32, 32, u, v, side, 0.8, 200.0), &mut rng);
            let b = noisy(
                spot_image(32, 32, u + du, v + dv, side, 0.8, 200.0),
                &mut rng,
            );
            let s = poc.estimate(&a, &b).unwrap();
            let e = (s.du_px - du).hypot(s.dv_px - dv);
            sq += (s.du_px - du).powi(2) + (s.dv_px - dv).powi(2);
            worst = worst.max(e);
        }
        let rmse = (sq / (2 * n) as f64).sqrt();
        assert!(rmse <= 0.015, "RMSE {rmse} px (per axis), worst {worst}");
    }

    #[test]
    fn paper_grid_lands_on_the_tenth_pixel_grid_near_the_truth() {
        let (w, h) = (64, 64);
        let a = spot_image(w, h, 30.0, 31.0, 3.0, 0.8, 200.0);
        let b = spot_image(w, h, 30.7, 30.6, 3.0, 0.8, 200.0);
        let s = Poc::new(w, h, PocConfig::paper()).estimate(&a, &b).unwrap();
        for (got, want) in [(s.du_px, 0.7), (s.dv_px, -0.4)] {
            assert!(
                ((got * 10.0).round() - got * 10.0).abs() < 1e-9,
                "{got} off the grid"
            );
            // The truth lies on the grid: the grid point found is the truth's, not a neighbour.
            assert!((got - want).abs() < 1e-9, "{got} vs {want}");
        }
    }

    #[test]
    fn bounded_grid_search_agrees_with_the_full_plane() {
        let (w, h) = (48, 40);
        for (du, dv) in [(0.37, -1.42), (-1.9, 0.8), (1.2, 1.6)] {
            let a = spot_image(w, h, 22.0, 19.5, 3.0, 0.8, 200.0);
            let b = spot_image(w, h, 22.0 + du, 19.5 + dv, 3.0, 0.8, 200.0);
            for sub in [Subpixel::Continuous, Subpixel::PaperGrid] {
                let full = PocConfig {
                    subpixel: sub,
                    ..Default::default()
                };
                let bounded = PocConfig {
                    max_shift_px: Some(2.0),
                    ..full
                };
                let x = Poc::new(w, h, full).estimate(&a, &b).unwrap();
                let y = Poc::new(w, h, bounded).estimate(&a, &b).unwrap();
                assert!(
                    (x.du_px - y.du_px).abs() < 1e-6 && (x.dv_px - y.dv_px).abs() < 1e-6,
                    "{sub:?} {x:?} {y:?}"
                );
                if sub == Subpixel::Continuous {
                    assert!(
                        (x.du_px - du).abs() < 1e-3 && (x.dv_px - dv).abs() < 1e-3,
                        "{x:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn flat_frames_give_no_estimate() {
        let mut poc = Poc::new(16, 16, PocConfig::default());
        assert!(poc.push(&[5.0; 256]).is_none());
        assert!(poc.push(&[5.0; 256]).is_none());
    }
}
