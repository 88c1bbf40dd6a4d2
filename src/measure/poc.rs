//! Phase-only correlation (POC) and cross-correlation shift estimation between consecutive
//! frames, at sub-pixel accuracy.
//!
//! Sign convention (CONVENTIONS.md): u = column (right), v = row (down). The estimate for the
//! pair (k, k+1) is the displacement (du, dv) of the content from frame k to frame k+1, i.e.
//! frame_(k+1)(u, v) ~ frame_k(u - du, v - dv). With F_k the 2-D DFT of frame k the weighted
//! cross spectrum R = W conj(F_k) F_(k+1) ~ W |F_k|^2 exp(-2 pi i (f_u du / width + f_v dv /
//! height)), so its inverse DFT peaks at (du, dv).
//!
//! FFT normalisation: forward unnormalised, inverse unnormalised (only the argmax and the shape
//! of the peak matter).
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
//! half is the complex conjugate); spectra are reused: each frame is transformed once even
//! though it takes part in two pairs. All buffers are allocated in [`Poc::new`].

use std::f64::consts::PI;
use std::sync::Arc;

use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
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
    fwd_row: Arc<dyn Fft<f32>>,
    fwd_col: Arc<dyn Fft<f32>>,
    inv_row: Arc<dyn Fft<f32>>,
    inv_col: Arc<dyn Fft<f32>>,
    scratch: Vec<Complex32>,
    window: Vec<f32>,
    /// Rows of the image (height x width), also the inverse's output plane.
    rows: Vec<Complex32>,
    /// Half spectra, transposed: index f_u * height + f_v.
    prev: Vec<Complex32>,
    cur: Vec<Complex32>,
    cross: Vec<Complex32>,
    work: Vec<Complex32>,
    has_prev: bool,
    /// Signed frequencies, cycles per image, of each storage index.
    freq_u: Vec<f64>,
    freq_v: Vec<f64>,
    /// Per-row phasors of the Newton sums (length height).
    phasor_v: Vec<(f64, f64)>,
    /// The cross-spectrum bins that carry weight, row by row: (f_u index, start, end) into
    /// `bins` of (f_v index, value). Bins below 1e-5 of the strongest change c(d) by far less
    /// than the noise and are skipped, which makes large frames cheap.
    rows_used: Vec<(usize, usize, usize)>,
    bins: Vec<(usize, Complex32)>,
    /// exp(2 pi i m / n) for m in 0..n, per axis: phasors at integer shifts without trig.
    twiddle_u: Vec<(f64, f64)>,
    twiddle_v: Vec<(f64, f64)>,
    /// c(d) at the integer shifts |du|, |dv| <= grid_radius, row-major by dv.
    grid: Vec<f64>,
    grid_radius: i64,
    grid_phasor_u: Vec<(f64, f64)>,
    grid_phasor_v: Vec<(f64, f64)>,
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

impl Poc {
    /// Plans the FFTs and allocates every buffer for `width x height` px ROIs.
    pub fn new(width: usize, height: usize, config: PocConfig) -> Self {
        assert!(width >= 4 && height >= 4, "POC needs at least 4 x 4 px");
        let mut planner = FftPlanner::<f32>::new();
        let fwd_row = planner.plan_fft_forward(width);
        let fwd_col = planner.plan_fft_forward(height);
        let inv_row = planner.plan_fft_inverse(width);
        let inv_col = planner.plan_fft_inverse(height);
        let scratch_len = [&fwd_row, &fwd_col, &inv_row, &inv_col]
            .iter()
            .map(|f| f.get_inplace_scratch_len())
            .max()
            .unwrap_or(0);
        let half = width / 2 + 1;
        let hann = |i: usize, n: usize| 0.5 - 0.5 * (2.0 * PI * i as f64 / n as f64).cos();
        let window = (0..width * height)
            .map(|i| match config.window {
                Window::None => 1.0,
                Window::Hann => (hann(i % width, width) * hann(i / width, height)) as f32,
            })
            .collect();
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
        let zero = Complex32::new(0.0, 0.0);
        Self {
            config,
            width,
            height,
            half,
            fwd_row,
            fwd_col,
            inv_row,
            inv_col,
            scratch: vec![zero; scratch_len],
            window,
            rows: vec![zero; width * height],
            prev: vec![zero; half * height],
            cur: vec![zero; half * height],
            cross: vec![zero; half * height],
            work: vec![zero; half * height],
            has_prev: false,
            freq_u,
            freq_v,
            phasor_v: vec![(0.0, 0.0); height],
            twiddle_u: (0..width)
                .map(|m| (2.0 * PI * m as f64 / width as f64).sin_cos())
                .map(|(s, c)| (c, s))
                .collect(),
            twiddle_v: (0..height)
                .map(|m| (2.0 * PI * m as f64 / height as f64).sin_cos())
                .map(|(s, c)| (c, s))
                .collect(),
            grid: Vec::with_capacity(121),
            grid_radius: 0,
            grid_phasor_u: Vec::new(),
            grid_phasor_v: Vec::new(),
            rows_used: Vec::with_capacity(half),
            bins: Vec::with_capacity(half * height),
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
        self.push_with(|x, y| frame[y * w + x])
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
        self.push_with(|x, y| frame[(y0 + y) * frame_width + x0 + x] as f32)
    }

    /// The shift between two frames, independent of any earlier push.
    pub fn estimate(&mut self, a: &[f32], b: &[f32]) -> Option<Shift> {
        self.reset();
        self.push(a);
        self.push(b)
    }

    fn push_with(&mut self, pixel: impl Fn(usize, usize) -> f32) -> Option<Shift> {
        std::mem::swap(&mut self.prev, &mut self.cur);
        let flat = self.transform(pixel);
        let had_prev = std::mem::replace(&mut self.has_prev, true);
        if !had_prev || flat {
            return None;
        }
        self.correlate()
    }

    /// Windowed, mean-free forward 2-D DFT of one frame into `cur`; true when it is flat.
    fn transform(&mut self, pixel: impl Fn(usize, usize) -> f32) -> bool {
        let (w, h) = (self.width, self.height);
        let mut sum = 0.0f64;
        for y in 0..h {
            for x in 0..w {
                sum += pixel(x, y) as f64;
            }
        }
        let mean = (sum / (w * h) as f64) as f32;
        let mut energy = 0.0f32;
        for y in 0..h {
            for x in 0..w {
                let v = (pixel(x, y) - mean) * self.window[y * w + x];
                energy += v * v;
                self.rows[y * w + x] = Complex32::new(v, 0.0);
            }
        }
        self.fwd_row
            .process_with_scratch(&mut self.rows, &mut self.scratch);
        for ku in 0..self.half {
            for y in 0..h {
                self.cur[ku * h + y] = self.rows[y * w + ku];
            }
        }
        self.fwd_col
            .process_with_scratch(&mut self.cur, &mut self.scratch);
        energy == 0.0
    }

    fn correlate(&mut self) -> Option<Shift> {
        let phase_only = matches!(self.config.weighting, Weighting::PhaseOnly { .. });
        let mut norm = 0.0f64;
        for i in 0..self.cross.len() {
            let c = self.prev[i].conj() * self.cur[i];
            let c = if phase_only {
                let m = c.norm();
                if m > 1e-20 {
                    c / m
                } else {
                    Complex32::new(0.0, 0.0)
                }
            } else {
                c
            };
            let c = c * self.lowpass[i];
            norm += if i < self.height { 1.0 } else { 2.0 } * c.norm() as f64;
            self.cross[i] = c;
        }
        if norm <= 0.0 {
            return None;
        }
        self.prune();
        // A small search bound: evaluate c(d) at the integer shifts directly from the kept
        // bins instead of inverting the whole plane.
        let bound = self
            .config
            .max_shift_px
            .map(|b| b.ceil().max(0.0) as i64)
            .filter(|&b| b <= 4 && 2 * (b + 2) < self.width.min(self.height) as i64);
        let (iu, iv) = match bound {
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
        let (du, dv) = match self.config.subpixel {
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
                (iu as f64 + a, iv as f64 + b)
            }
        };
        let peak = self.surface(du, dv) / norm;
        Some(Shift {
            du_px: du,
            dv_px: dv,
            peak,
        })
    }

    /// Inverse DFT of the cross spectrum into `rows` (real part = correlation plane) and its
    /// argmax within the search bound, as signed shifts.
    fn integer_peak(&mut self) -> (i64, i64) {
        let (w, h) = (self.width, self.height);
        // The inverse along v runs on a copy so `cross` stays for the sub-pixel step.
        self.work.copy_from_slice(&self.cross);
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

    /// c(d), its gradient and Hessian, from the half spectrum.
    fn surface_derivatives(&mut self, du: f64, dv: f64) -> (f64, [f64; 2], [f64; 3]) {
        let (w, h) = (self.width as f64, self.height as f64);
        let (au, av) = (2.0 * PI / w, 2.0 * PI / h);
        for (k, p) in self.phasor_v.iter_mut().enumerate() {
            let t = av * self.freq_v[k] * dv;
            *p = (t.cos(), t.sin());
        }
        // S_pq = sum c(f_u) f_u^p f_v^q R exp(i theta).
        let mut s = [[0.0f64; 2]; 6]; // 00, 10, 01, 20, 02, 11 as (re, im)
        for &(ku, start, end) in &self.rows_used {
            let (mut t0, mut t1, mut t2) = ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0));
            for &(kv, c) in &self.bins[start..end] {
                let (pc, ps) = self.phasor_v[kv];
                let fv = self.freq_v[kv];
                let (re, im) = (c.re as f64, c.im as f64);
                let (zr, zi) = (re * pc - im * ps, re * ps + im * pc);
                t0.0 += zr;
                t0.1 += zi;
                t1.0 += fv * zr;
                t1.1 += fv * zi;
                t2.0 += fv * fv * zr;
                t2.1 += fv * fv * zi;
            }
            let fu = self.freq_u[ku];
            let weight = if ku == 0 { 1.0 } else { 2.0 };
            let t = au * fu * du;
            let (ec, es) = (weight * t.cos(), weight * t.sin());
            let mul = |(a, b): (f64, f64)| (a * ec - b * es, a * es + b * ec);
            let (z0, z1, z2) = (mul(t0), mul(t1), mul(t2));
            let add = |acc: &mut [f64; 2], (a, b): (f64, f64), k: f64| {
                acc[0] += k * a;
                acc[1] += k * b;
            };
            add(&mut s[0], z0, 1.0);
            add(&mut s[1], z0, fu);
            add(&mut s[2], z1, 1.0);
            add(&mut s[3], z0, fu * fu);
            add(&mut s[4], z2, 1.0);
            add(&mut s[5], z1, fu);
        }
        let value = s[0][0];
        let grad = [-au * s[1][1], -av * s[2][1]];
        let hess = [-au * au * s[3][0], -av * av * s[4][0], -au * av * s[5][0]];
        (value, grad, hess)
    }

    fn surface(&mut self, du: f64, dv: f64) -> f64 {
        self.surface_derivatives(du, dv).0
    }

    /// c(d) on the integer grid |du|, |dv| <= b + 1 (one ring beyond the search for the
    /// sub-pixel neighbourhood) and its argmax within |d| <= b.
    fn grid_peak(&mut self, b: i64) -> (i64, i64) {
        let r = b + 1;
        let n = (2 * r + 1) as usize;
        let (w, h) = (self.width as i64, self.height as i64);
        self.grid_radius = r;
        self.grid.clear();
        self.grid.resize(n * n, 0.0);
        // Phasor tables exp(2 pi i k d / n) for each shift d of the grid, built once per size.
        if self.grid_phasor_v.len() != n * self.height {
            self.grid_phasor_v = (-r..=r)
                .flat_map(|d| (0..h).map(move |k| (k * d).rem_euclid(h) as usize))
                .map(|m| self.twiddle_v[m])
                .collect();
            self.grid_phasor_u = (-r..=r)
                .flat_map(|d| (0..self.half as i64).map(move |k| (k * d).rem_euclid(w) as usize))
                .map(|m| self.twiddle_u[m])
                .collect();
        }
        for &(ku, start, end) in &self.rows_used {
            let weight = if ku == 0 { 1.0 } else { 2.0 };
            for j in 0..n {
                let (mut tr, mut ti) = (0.0f64, 0.0f64);
                let table = &self.grid_phasor_v[j * self.height..(j + 1) * self.height];
                for &(kv, c) in &self.bins[start..end] {
                    let (pc, ps) = table[kv];
                    let (re, im) = (c.re as f64, c.im as f64);
                    tr += re * pc - im * ps;
                    ti += re * ps + im * pc;
                }
                for i in 0..n {
                    let (ec, es) = self.grid_phasor_u[i * self.half + ku];
                    self.grid[j * n + i] += weight * (tr * ec - ti * es);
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

    /// Lists the bins of `cross` that carry weight (see `rows_used`).
    fn prune(&mut self) {
        let strongest = self.cross.iter().fold(0.0f32, |m, c| m.max(c.norm_sqr()));
        let floor = strongest * 1e-10; // (1e-5)^2 on squared magnitudes
        self.rows_used.clear();
        self.bins.clear();
        for ku in 0..self.half {
            let start = self.bins.len();
            let row = &self.cross[ku * self.height..(ku + 1) * self.height];
            for (kv, c) in row.iter().enumerate() {
                if c.norm_sqr() > floor {
                    self.bins.push((kv, *c));
                }
            }
            if self.bins.len() > start {
                self.rows_used.push((ku, start, self.bins.len()));
            }
        }
    }

    /// Newton ascent of c(d) from the integer peak; falls back to the best point reached when
    /// the surface is not concave there (a flat or noisy plane).
    fn newton(&mut self, u0: f64, v0: f64) -> (f64, f64) {
        let (mut u, mut v) = (u0, v0);
        for _ in 0..6 {
            let (_, g, [huu, hvv, huv]) = self.surface_derivatives(u, v);
            let det = huu * hvv - huv * huv;
            if !(huu < 0.0 && det > 0.0) {
                break;
            }
            let su = -(hvv * g[0] - huv * g[1]) / det;
            let sv = -(huu * g[1] - huv * g[0]) / det;
            // Damped: never jump further than half a pixel from where the peak was found.
            u = (u + su).clamp(u0 - 0.75, u0 + 0.75);
            v = (v + sv).clamp(v0 - 0.75, v0 + 0.75);
            if su.abs() < 1e-4 && sv.abs() < 1e-4 {
                break;
            }
        }
        (u, v)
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
        let got = poc.surface(du, dv);
        assert!(
            (got - want).abs() < 1e-3 * want.abs().max(1.0),
            "{got} vs {want}"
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
            assert!((got - want).abs() <= 0.15, "{got} vs {want}");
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
