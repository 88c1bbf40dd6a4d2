//! Frames in, flows out: find the transmitter, then follow it with POC inside a window (ROI)
//! sized from the motion model.
//!
//! Detection (when no ROI is given) runs the paper's binary stages on the first frames:
//! threshold, opening then closing, connected components; regions that touch the border or
//! are larger than a quarter of the frame (a sun disk, the sky) are discarded; with a known
//! blink sequence the region whose luminance best correlates with it is the transmitter,
//! otherwise the brightest (largest summed luminance) region is. The window is the region's
//! bounding box grown by the motion margin on each side.
//!
//! Tracking: POC between the same window of consecutive frames; the window follows the
//! transmitter by whole pixels when it has drifted by more than half the margin (the new
//! window's frame is transformed again, so each pair is measured in one window). A frame
//! whose window holds no pixel at the threshold is "off" (blinking): both its pairs get no
//! estimate (NaN).

use super::binary::{
    blink_correlation, components, default_threshold, open_close, threshold, Square,
};
use super::frames::{FrameError, FrameSource};
use super::poc::{Poc, PocConfig, Shift};
use super::render::Roi;
use crate::physics::motion::Flows;

/// Least correlation of a region's luminance with the blink chips for it to be the transmitter:
/// a region that does not blink correlates with an 11-chip code by chance with an sd of about
/// 1 / sqrt(10) = 0.32, so 0.8 is about 3 sds (Fisher z); a lit-and-dark LED gives nearly 1.
pub const MIN_BLINK_CORRELATION: f64 = 0.8;
/// Largest tracking window (pixels): 2048 x 2048, about 160 MB of phase-correlation buffers.
/// A whole large frame (no pixel at the threshold) or a huge roi is refused, not allocated.
pub const POC_WINDOW_PIXELS_MAX: usize = 1 << 22;

#[derive(Debug, Clone, PartialEq)]
pub struct TrackOptions {
    /// A fixed window; `None`: detect the transmitter.
    pub roi: Option<Roi>,
    /// Detection threshold; `None`: 200 of 255 scaled to the bit depth.
    pub threshold: Option<u16>,
    pub structuring_element: Square,
    /// Largest per-frame displacement the motion model expects, px.
    pub max_flow_px: f64,
    /// The transmitter's known on/off sequence, one chip per frame.
    pub blink: Option<Vec<bool>>,
    pub poc: PocConfig,
}

impl Default for TrackOptions {
    fn default() -> Self {
        Self {
            roi: None,
            threshold: None,
            structuring_element: Square { radius_px: 1 },
            max_flow_px: 3.0,
            blink: None,
            poc: PocConfig::default(),
        }
    }
}

/// Why a record cannot be tracked; `field` says which input is at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrackError {
    #[error(transparent)]
    Read(#[from] FrameError),
    #[error("{message}")]
    Input {
        field: &'static str,
        message: String,
    },
}

fn input(field: &'static str, message: String) -> TrackError {
    TrackError::Input { field, message }
}

#[derive(Debug, Clone, PartialEq)]
pub struct TrackResult {
    pub flows: Flows,
    /// The window of the first pair.
    pub roi: Roi,
    pub warnings: Vec<String>,
    /// Under a blink sequence: the runs of pairs with no estimate of their own (the transmitter
    /// off inside them), each measured as one displacement between the lit frames at its ends.
    pub bridges: Vec<Bridge>,
    /// Under a blink sequence: the first and the last frame the transmitter was lit in (None:
    /// never).
    pub first_lit_frame: Option<usize>,
    pub last_lit_frame: Option<usize>,
}

/// Pairs in the longest run a cyclic chip sequence's off chips leave between lit frames (its
/// longest run of off chips, plus one): 4 for Barker 11. 0 when no chip is lit.
pub fn longest_bridge_pairs(chips: &[bool]) -> usize {
    if !chips.iter().any(|&c| c) {
        return 0;
    }
    let n = chips.len();
    let start = chips.iter().position(|&c| c).expect("a lit chip");
    let (mut longest, mut run) = (0, 0);
    for i in 1..=n {
        if chips[(start + i) % n] {
            longest = longest.max(run);
            run = 0;
        } else {
            run += 1;
        }
    }
    longest + 1
}

/// A run of flow pairs measured as one displacement: the transmitter was off in the frames
/// inside it, so the lit frames at its ends were correlated directly (each in the window as it
/// stood then, the windows' offset added back; the search bound is the per-pair one times the
/// longest run the blink sequence makes). A dark run longer than the sequence's is not the code
/// (an occlusion, a dropout): it is not bridged.
#[derive(Debug, Clone, PartialEq)]
pub struct Bridge {
    pub pairs: std::ops::Range<usize>,
    pub du_px: f64,
    pub dv_px: f64,
}

/// The pixels of `roi` in a frame of `frame_width` px rows, row-major.
fn window_pixels(frame: &[u16], frame_width: usize, roi: Roi) -> Vec<f32> {
    (roi.y_px..roi.y_px + roi.height_px)
        .flat_map(|y| {
            let start = y * frame_width + roi.x_px;
            frame[start..start + roi.width_px].iter().map(|&p| p as f32)
        })
        .collect()
}

/// The transmitter's displacement in the frame from a correlation of two windows' pixels
/// (`then`'s, earlier; `now`'s): its shift within the windows plus how far the window moved.
fn frame_displacement(s: Shift, then: Roi, now: Roi) -> (f64, f64) {
    (
        s.du_px + now.x_px as f64 - then.x_px as f64,
        s.dv_px + now.y_px as f64 - then.y_px as f64,
    )
}

/// Grows an inclusive box by `margin` px, clipped to the frame.
fn window_around(
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
    margin: usize,
    w: usize,
    h: usize,
) -> Roi {
    let (a, b) = (x0.saturating_sub(margin), y0.saturating_sub(margin));
    let (c, d) = ((x1 + margin).min(w - 1), (y1 + margin).min(h - 1));
    Roi {
        x_px: a,
        y_px: b,
        width_px: (c - a + 1).max(4.min(w)),
        height_px: (d - b + 1).max(4.min(h)),
    }
}

/// Tracks the transmitter through every frame of `src`.
pub fn track(
    src: &mut dyn FrameSource,
    opts: &TrackOptions,
    mut progress: impl FnMut(f64) -> bool,
) -> Result<TrackResult, TrackError> {
    let info = src.info();
    let (w, h) = (info.width_px, info.height_px);
    if info.frames < 2 {
        return Err(input(
            "frames",
            format!("{} frame(s): tracking needs at least two", info.frames),
        ));
    }
    if w < 4 || h < 4 {
        return Err(input(
            "frames",
            format!("frames of {w} x {h} px are smaller than 4 x 4"),
        ));
    }
    let level = opts
        .threshold
        .unwrap_or_else(|| default_threshold(info.bit_depth));
    let margin = (opts.max_flow_px.ceil() as usize + 2).max(3);
    let mut warnings = Vec::new();
    let mut frame = Vec::with_capacity(info.pixels());
    let mut next = |frame: &mut Vec<u16>, k: usize, rows| -> Result<(), TrackError> {
        if !src.next_frame_rows(frame, rows)? {
            return Err(input(
                "frames",
                format!(
                    "the record ended at frame {k} of the {} its header promises",
                    info.frames
                ),
            ));
        }
        if frame.len() != info.pixels() {
            return Err(input("frames", format!("frame {k} is not {w} x {h} px")));
        }
        Ok(())
    };
    next(&mut frame, 0, 0..h)?;
    // Detection looks at the first frames when a blink sequence must be matched.
    let detect_frames = opts.blink.as_ref().map_or(1, |c| c.len().min(info.frames));
    let mut held: Vec<Vec<u16>> = vec![frame.clone()];
    while held.len() < detect_frames {
        next(&mut frame, held.len(), 0..h)?;
        held.push(frame.clone());
    }
    let (mut roi, follow) = first_window(&held, w, h, level, opts, &mut warnings)?;
    let first_roi = roi;
    // The motion model bounds the POC search (a pixel of slack): no aliasing to an LED pitch,
    // and the bounded search skips the inverse FFT.
    let config = PocConfig {
        max_shift_px: opts.poc.max_shift_px.or(Some(opts.max_flow_px + 1.0)),
        ..opts.poc
    };
    let mut poc = Poc::new(roi.width_px, roi.height_px, config);
    let check_lit = opts.blink.is_some();
    let lit = |f: &[u16], r: Roi| -> bool {
        (r.y_px..r.y_px + r.height_px).any(|y| {
            f[y * w + r.x_px..y * w + r.x_px + r.width_px]
                .iter()
                .any(|&p| p >= level)
        })
    };
    let mut flows = Flows {
        du: Vec::with_capacity(info.frames - 1),
        dv: Vec::with_capacity(info.frames - 1),
    };
    // Sub-pixel drift of the transmitter since the window was last placed.
    let (mut drift_u, mut drift_v) = (0.0f64, 0.0f64);
    let mut prev_on = true;
    let mut bridger = Bridger::new(opts.blink.as_deref().map_or(0, longest_bridge_pairs));
    // Only the band of rows the window can reach in this frame is decoded (seekable readers
    // skip the rest): the window's rows plus the farthest one move can take it.
    let reach = margin + config.max_shift_px.map_or(h, |b| b.ceil() as usize + 1);
    for k in 0..info.frames {
        let band = roi.y_px.saturating_sub(reach)..(roi.y_px + roi.height_px + reach).min(h);
        if k < held.len() {
            frame.clone_from(&held[k]);
        } else {
            next(&mut frame, k, band.clone())?;
        }
        let on = !check_lit || lit(&frame, roi);
        let shift = if on {
            poc.push_roi(&frame, w, roi.x_px, roi.y_px)
        } else {
            None
        };
        if k > 0 {
            let (du, dv) = match (on && prev_on, shift) {
                (true, Some(s)) => (s.du_px, s.dv_px),
                _ => (f64::NAN, f64::NAN),
            };
            flows.du.push(du);
            flows.dv.push(dv);
            if du.is_finite() {
                drift_u += du;
                drift_v += dv;
            }
            if on && !prev_on {
                if let Some((du_px, dv_px)) =
                    bridger.relit(k, &frame, w, roi, config, &mut warnings)
                {
                    drift_u += du_px;
                    drift_v += dv_px;
                }
            }
        }
        if !on {
            poc.reset();
        }
        prev_on = on;
        if follow && (drift_u.abs() > margin as f64 / 2.0 || drift_v.abs() > margin as f64 / 2.0) {
            let moved = moved_window(roi, (drift_u, drift_v), &band, w, h);
            drift_u -= moved.x_px as f64 - roi.x_px as f64;
            drift_v -= moved.y_px as f64 - roi.y_px as f64;
            roi = moved;
            poc.reset();
            if on {
                poc.push_roi(&frame, w, roi.x_px, roi.y_px);
            }
        }
        if on && check_lit {
            bridger.lit(k, &frame, w, roi);
        }
        if k % 64 == 0 && !progress(k as f64 / info.frames as f64) {
            return Err(input("frames", "cancelled".into()));
        }
    }
    if flows.du.iter().all(|d| d.is_nan()) {
        warnings.push("no frame pair gave an estimate (flat or unlit frames)".into());
    }
    Ok(TrackResult {
        flows,
        roi: first_roi,
        warnings,
        first_lit_frame: bridger.first_lit_frame,
        last_lit_frame: bridger.last_lit.map(|(k, _)| k),
        bridges: bridger.bridges,
    })
}

/// The window of the first pair and whether it follows the transmitter: the given roi (fixed),
/// else the detected transmitter's, else the whole frame (fixed, with a warning).
fn first_window(
    held: &[Vec<u16>],
    w: usize,
    h: usize,
    level: u16,
    opts: &TrackOptions,
    warnings: &mut Vec<String>,
) -> Result<(Roi, bool), TrackError> {
    let (roi, follow) = match opts.roi {
        Some(r) => {
            if r.width_px < 4
                || r.height_px < 4
                || r.x_px + r.width_px > w
                || r.y_px + r.height_px > h
            {
                return Err(input(
                    "roi",
                    format!(
                        "x_px {} + width_px {} and y_px {} + height_px {} must lie inside the {w} x {h} px frame, at least 4 x 4 px",
                        r.x_px, r.width_px, r.y_px, r.height_px
                    ),
                ));
            }
            (r, false)
        }
        None => match detect(held, w, h, level, opts)? {
            Some(r) => (r, true),
            None => {
                warnings.push(format!(
                    "no pixel of frame 0 reaches the threshold {level}: tracked the whole frame (give roi to choose a region)"
                ));
                (
                    Roi {
                        x_px: 0,
                        y_px: 0,
                        width_px: w,
                        height_px: h,
                    },
                    false,
                )
            }
        },
    };
    if roi.width_px * roi.height_px > POC_WINDOW_PIXELS_MAX {
        return Err(input(
            "roi",
            format!(
                "the tracking window would be {} x {} px, more than the {POC_WINDOW_PIXELS_MAX} \
                 pixels phase correlation takes (its buffers hold about 40 bytes a pixel): give \
                 a roi around the transmitter{}",
                roi.width_px,
                roi.height_px,
                if opts.roi.is_none() {
                    " or a threshold its image reaches"
                } else {
                    ""
                }
            ),
        ));
    }
    Ok((roi, follow))
}

/// The window moved by the transmitter's drift in whole pixels, inside the frame and within
/// the decoded band of rows (a move stays inside it unless the window was pinned at a frame
/// edge while the drift grew; it then finishes on later frames).
fn moved_window(
    roi: Roi,
    (drift_u, drift_v): (f64, f64),
    band: &std::ops::Range<usize>,
    w: usize,
    h: usize,
) -> Roi {
    let move_by = |p: usize, d: f64, size: usize, n: usize| -> usize {
        (p as f64 + d.round()).clamp(0.0, (n - size) as f64) as usize
    };
    Roi {
        x_px: move_by(roi.x_px, drift_u, roi.width_px, w),
        y_px: move_by(roi.y_px, drift_v, roi.height_px, h)
            .clamp(band.start, band.end - roi.height_px),
        ..roi
    }
}

/// Under a blink sequence: the last lit frame, its window and that window's pixels, for bridging
/// the dark frames after it; one correlator for every bridge, bounded for the longest run the
/// code makes.
struct Bridger {
    longest_pairs: usize,
    last_lit: Option<(usize, Roi)>,
    first_lit_frame: Option<usize>,
    lit_pixels: Vec<f32>,
    poc: Option<Poc>,
    bridges: Vec<Bridge>,
}

impl Bridger {
    fn new(longest_pairs: usize) -> Self {
        Self {
            longest_pairs,
            last_lit: None,
            first_lit_frame: None,
            lit_pixels: Vec::new(),
            poc: None,
            bridges: Vec::new(),
        }
    }

    /// Frame `k` is lit, in `roi`.
    fn lit(&mut self, k: usize, frame: &[u16], w: usize, roi: Roi) {
        self.first_lit_frame.get_or_insert(k);
        self.last_lit = Some((k, roi));
        self.lit_pixels.clear();
        self.lit_pixels.extend(window_pixels(frame, w, roi));
    }

    /// Frame `k` is lit again after dark frames: the displacement since the last lit frame,
    /// recorded as a bridge over the pairs between them (None, with a warning, when the run is
    /// longer than the code leaves or the two frames do not correlate).
    fn relit(
        &mut self,
        k: usize,
        frame: &[u16],
        w: usize,
        roi: Roi,
        config: PocConfig,
        warnings: &mut Vec<String>,
    ) -> Option<(f64, f64)> {
        let (j, then) = self.last_lit?;
        let pairs = j..k;
        let longest_pairs = self.longest_pairs;
        let estimate = if pairs.len() <= longest_pairs {
            let poc = self.poc.get_or_insert_with(|| {
                let bound = config.max_shift_px.map(|b| b * longest_pairs as f64);
                Poc::new(
                    roi.width_px,
                    roi.height_px,
                    PocConfig {
                        max_shift_px: bound,
                        ..config
                    },
                )
            });
            poc.estimate(&self.lit_pixels, &window_pixels(frame, w, roi))
        } else {
            None
        };
        match estimate {
            Some(s) => {
                let (du_px, dv_px) = frame_displacement(s, then, roi);
                self.bridges.push(Bridge {
                    pairs,
                    du_px,
                    dv_px,
                });
                Some((du_px, dv_px))
            }
            None if pairs.len() > longest_pairs => {
                warnings.push(format!(
                    "unlit from frame {} to {}, longer than the blink sequence leaves it: \
                     pairs {j} to {} not bridged",
                    j + 1,
                    k - 1,
                    k - 1
                ));
                None
            }
            None => {
                warnings.push(format!(
                    "lit frames {j} and {k} could not be correlated: pairs {j} to {} not \
                     bridged",
                    k - 1
                ));
                None
            }
        }
    }
}

/// The transmitter's window in the first frames, or `None` when no pixel passes the threshold.
fn detect(
    frames: &[Vec<u16>],
    w: usize,
    h: usize,
    level: u16,
    opts: &TrackOptions,
) -> Result<Option<Roi>, TrackError> {
    // Under a blink sequence the transmitter may be off in frame 0: detect on the brightest.
    let union: Vec<u16> = (0..w * h)
        .map(|i| frames.iter().map(|f| f[i]).max().unwrap_or(0))
        .collect();
    let mask = threshold(&union, level);
    if !mask.iter().any(|&b| b) {
        return Ok(None);
    }
    let cleaned = open_close(&mask, w, h, opts.structuring_element);
    // Opening may erase a transmitter smaller than the element: keep the raw mask then.
    let mask = if cleaned.iter().any(|&b| b) {
        cleaned
    } else {
        mask
    };
    let regions = components(&mask, w, h);
    let candidates: Vec<_> = regions
        .iter()
        .filter(|c| !c.touches_border(w, h) && c.area_px * 4 <= w * h)
        .collect();
    if candidates.is_empty() {
        return Err(input(
            "frames",
            format!("no transmitter: every region at the threshold {level} touches the frame border or covers over a quarter of it (a static source such as the sun); give roi"),
        ));
    }
    let luminance = |c: &super::binary::Component, f: &[u16]| -> f64 {
        c.pixels.iter().map(|&i| f[i] as f64).sum::<f64>()
    };
    let best = match &opts.blink {
        Some(chips) => {
            let (r, c) = candidates
                .iter()
                .map(|c| {
                    let series: Vec<f64> = frames.iter().map(|f| luminance(c, f)).collect();
                    (blink_correlation(&series, chips), c)
                })
                .filter(|(r, _)| r.is_finite())
                .max_by(|a, b| a.0.total_cmp(&b.0))
                .ok_or_else(|| {
                    input(
                        "blink",
                        "no region blinks: every bright region is steady over the blink sequence"
                            .into(),
                    )
                })?;
            if r < MIN_BLINK_CORRELATION {
                return Err(input(
                    "blink",
                    format!(
                        "no region blinks with the sequence: the best of {} bright regions \
                         correlates r = {r:.2} with it over the first {} frames (a transmitter \
                         sending it gives at least {MIN_BLINK_CORRELATION}); check the chips \
                         and that the record starts at the sequence's first chip",
                        candidates.len(),
                        frames.len()
                    ),
                ));
            }
            c
        }
        None => candidates
            .iter()
            .max_by(|a, b| luminance(a, &frames[0]).total_cmp(&luminance(b, &frames[0])))
            .expect("not empty"),
    };
    // The window holds the motion between two lit frames: a blinking transmitter's moves
    // over its code's longest dark run before the tracker sees it again. It grows past one
    // pair's margin at most halfway to any other bright region (whose light, or the faint halo
    // around it, would make the off frames look lit and pull the correlation towards zero)
    // and within what phase correlation takes.
    let margin_for = |flow_px: f64| ((flow_px.min((w + h) as f64)).ceil() as usize + 2).max(3) * 2;
    let one_pair = margin_for(opts.max_flow_px);
    let between_lit = opts.blink.as_deref().map_or(1, longest_bridge_pairs).max(1);
    let clearance = regions
        .iter()
        .filter(|o| !std::ptr::eq(*o, *best))
        .map(|o| box_gap_px(best, o) / 2)
        .min()
        .unwrap_or(usize::MAX);
    let wanted = margin_for(opts.max_flow_px * between_lit as f64).min(clearance);
    let window = |m| window_around(best.x0, best.y0, best.x1, best.y1, m, w, h);
    let grown = window(wanted.max(one_pair));
    Ok(Some(
        if grown.width_px * grown.height_px <= POC_WINDOW_PIXELS_MAX {
            grown
        } else {
            window(one_pair)
        },
    ))
}

/// How far a window's margin around `a`'s box can grow before it reaches `b`'s box: the larger
/// of the column and row gaps between them (0 when they touch or overlap in both).
fn box_gap_px(a: &super::binary::Component, b: &super::binary::Component) -> usize {
    let gap = |a0: usize, a1: usize, b0: usize, b1: usize| {
        if b0 > a1 {
            b0 - a1 - 1
        } else if a0 > b1 {
            a0 - b1 - 1
        } else {
            0
        }
    };
    gap(a.x0, a.x1, b.x0, b.x1).max(gap(a.y0, a.y1, b.y0, b.y1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measure::frames::MemoryFrames;
    use crate::measure::render::{spot_image, BARKER_11};

    fn moving_spot(
        n: usize,
        w: usize,
        h: usize,
        step: (f64, f64),
        extra: Option<(f64, f64)>,
    ) -> MemoryFrames {
        let frames = (0..n)
            .map(|k| {
                let (u, v) = (20.0 + step.0 * k as f64, 30.0 + step.1 * k as f64);
                let mut img = spot_image(w, h, u, v, 4.0, 0.7, 250.0);
                if let Some((su, sv)) = extra {
                    let other = spot_image(w, h, su, sv, 4.0, 0.7, 250.0);
                    img.iter_mut().zip(other).for_each(|(a, b)| *a += b);
                }
                img.iter()
                    .map(|&p| (p + 5.0).round().min(255.0) as u16)
                    .collect()
            })
            .collect();
        MemoryFrames::new(w, h, 8, frames)
    }

    #[test]
    fn detects_and_follows_a_drifting_spot() {
        let mut src = moving_spot(40, 96, 64, (0.9, -0.35), None);
        let r = track(&mut src, &TrackOptions::default(), |_| true).unwrap();
        assert_eq!(r.flows.du.len(), 39);
        for (du, dv) in r.flows.du.iter().zip(&r.flows.dv) {
            assert!(
                (du - 0.9).abs() < 0.02 && (dv + 0.35).abs() < 0.02,
                "{du} {dv}"
            );
        }
        assert!(r.warnings.is_empty());
    }

    #[test]
    fn band_reads_from_a_file_give_the_flows_of_whole_frames() {
        // The .npy reader decodes only the window's band; the flows must not change.
        let (n, w, h) = (40, 96, 64);
        let mut whole = moving_spot(n, w, h, (0.9, 0.6), None);
        let mut frames = Vec::new();
        let mut buf = Vec::new();
        let mut copy = moving_spot(n, w, h, (0.9, 0.6), None);
        while copy.next_frame(&mut buf).unwrap() {
            frames.push(buf.clone());
        }
        let bytes = crate::measure::npy::write_npy(w, h, 8, &frames);
        let mut file =
            crate::measure::npy::NpyReader::new(std::io::Cursor::new(bytes), "x.npy").unwrap();
        let opts = TrackOptions::default();
        let a = track(&mut whole, &opts, |_| true).unwrap();
        let b = track(&mut file, &opts, |_| true).unwrap();
        assert_eq!(a, b);
        // The spot crossed rows 30..54: the window moved, so the band moved with it.
        assert!((b.flows.dv.iter().sum::<f64>() - 0.6 * 39.0).abs() < 0.1);
    }

    #[test]
    fn a_bridge_across_windows_that_moved_adds_the_move_back() {
        // The spot moves (+4.3, -2.6) px in the frame; the window moved (+3, -2) meanwhile,
        // so the correlation sees (+1.3, -0.6) and the move is added back.
        let (w, h) = (96, 64);
        let to_u16 = |img: Vec<f32>| -> Vec<u16> { img.iter().map(|&p| p as u16 + 5).collect() };
        let a = to_u16(spot_image(w, h, 30.0, 30.0, 4.0, 0.7, 250.0));
        let b = to_u16(spot_image(w, h, 34.3, 27.4, 4.0, 0.7, 250.0));
        let window = |x_px, y_px| Roi {
            x_px,
            y_px,
            width_px: 32,
            height_px: 32,
        };
        let (then, now) = (window(14, 14), window(17, 12));
        let mut poc = Poc::new(32, 32, PocConfig::default());
        let s = poc
            .estimate(&window_pixels(&a, w, then), &window_pixels(&b, w, now))
            .unwrap();
        assert!(
            (s.du_px - 1.3).abs() < 0.05 && (s.dv_px + 0.6).abs() < 0.05,
            "{s:?}"
        );
        let (du, dv) = frame_displacement(s, then, now);
        assert!(
            (du - 4.3).abs() < 0.05 && (dv + 2.6).abs() < 0.05,
            "{du} {dv}"
        );
    }

    #[test]
    fn the_longest_bridge_is_the_longest_cyclic_off_run_plus_one() {
        assert_eq!(longest_bridge_pairs(&BARKER_11), 4);
        // Off chips at both ends join across the cycle: 0 1 0 0 -> an off run of 3.
        assert_eq!(longest_bridge_pairs(&[false, true, false, false]), 4);
        assert_eq!(longest_bridge_pairs(&[true, true]), 1);
        assert_eq!(longest_bridge_pairs(&[false, false]), 0);
    }

    /// A steady lamp at (70, 20) and one drifting from (20, 30) by (0.2, 0.1) px a frame,
    /// sending Barker 11 and dark too in the frames `dark` picks; tracked with the code.
    fn track_blinking(dark: impl Fn(usize) -> bool) -> TrackResult {
        let mut src = moving_spot(22, 96, 64, (0.2, 0.1), Some((70.0, 20.0)));
        let mut frames = Vec::new();
        let mut buf = Vec::new();
        let mut k = 0;
        while src.next_frame(&mut buf).unwrap() {
            let mut f = buf.clone();
            if !BARKER_11[k % 11] || dark(k) {
                // Switch the drifting one off: keep only the steady lamp's half.
                for (i, p) in f.iter_mut().enumerate() {
                    if i % 96 < 45 {
                        *p = 5;
                    }
                }
            }
            frames.push(f);
            k += 1;
        }
        let mut src = MemoryFrames::new(96, 64, 8, frames);
        let opts = TrackOptions {
            blink: Some(BARKER_11.to_vec()),
            ..Default::default()
        };
        track(&mut src, &opts, |_| true).unwrap()
    }

    #[test]
    fn a_transmitter_that_speeds_up_stays_in_its_window_across_the_longest_dark_run() {
        // Slow while it is detected (0.2 px a frame over the first 11), then 2.6 px a frame
        // (the tracker told so): 10.4 px over Barker 11's longest run of 4 pairs, twice the
        // follow step's margin; the window must still hold it at the next lit frame.
        let (w, h) = (160, 64);
        let u_px = |k: usize| 20.0 + 0.2 * k.min(11) as f64 + 2.6 * k.saturating_sub(11) as f64;
        let frames: Vec<Vec<u16>> = (0..44)
            .map(|k| {
                let lit = BARKER_11[k % 11];
                spot_image(w, h, u_px(k), 30.0, 4.0, 0.7, if lit { 250.0 } else { 0.0 })
                    .iter()
                    .map(|&p| (p + 5.0).round().min(255.0) as u16)
                    .collect()
            })
            .collect();
        let opts = TrackOptions {
            blink: Some(BARKER_11.to_vec()),
            max_flow_px: 2.6,
            ..Default::default()
        };
        let r = track(&mut MemoryFrames::new(w, h, 8, frames), &opts, |_| true).unwrap();
        let spans: Vec<_> = r.bridges.iter().map(|b| b.pairs.clone()).collect();
        assert_eq!(spans.len(), 11, "{spans:?} {:?}", r.warnings);
        for b in &r.bridges {
            let want: f64 = b.pairs.clone().map(|k| u_px(k + 1) - u_px(k)).sum();
            assert!(
                (b.du_px - want).abs() < 0.1 && b.dv_px.abs() < 0.1,
                "{b:?} {want}"
            );
        }
    }

    #[test]
    fn the_window_grown_for_a_dark_run_stops_short_of_a_steady_lamp() {
        // A steady lamp 28 px to the right: the window Barker 11's longest run asks for (a
        // 28 px margin) would take it in, and its light would make every off frame look lit.
        let mut src = moving_spot(22, 96, 64, (-0.2, 0.1), Some((48.0, 30.0)));
        let mut frames = Vec::new();
        let mut buf = Vec::new();
        while src.next_frame(&mut buf).unwrap() {
            if !BARKER_11[frames.len() % 11] {
                for (i, p) in buf.iter_mut().enumerate() {
                    if i % 96 < 31 {
                        *p = 5;
                    }
                }
            }
            frames.push(buf.clone());
        }
        let opts = TrackOptions {
            blink: Some(BARKER_11.to_vec()),
            ..Default::default()
        };
        let r = track(&mut MemoryFrames::new(96, 64, 8, frames), &opts, |_| true).unwrap();
        assert!(
            r.roi.x_px + r.roi.width_px < 40,
            "stopped halfway: {:?}",
            r.roi
        );
        assert!(r.flows.du[2].is_nan(), "an off frame looked lit");
        let spans: Vec<_> = r.bridges.iter().map(|b| b.pairs.clone()).collect();
        assert_eq!(
            spans,
            vec![2..6, 6..9, 9..11, 13..17, 17..20],
            "{:?}",
            r.warnings
        );
        for b in &r.bridges {
            let n = b.pairs.len() as f64;
            assert!((b.du_px + 0.2 * n).abs() < 0.05, "{b:?}");
        }
    }

    #[test]
    fn a_blinking_spot_moving_farther_than_its_size_per_dark_run_is_not_detected() {
        // The limit docs/measure.md states: 2.9 px a frame breaks a 4 px spot's trail over
        // the code's first frames into pieces, none of which blinks with the code.
        let mut src = moving_spot(22, 128, 64, (2.9, 0.0), None);
        let mut frames = Vec::new();
        let mut buf = Vec::new();
        while src.next_frame(&mut buf).unwrap() {
            if !BARKER_11[frames.len() % 11] {
                buf.iter_mut().for_each(|p| *p = 5);
            }
            frames.push(buf.clone());
        }
        let opts = TrackOptions {
            blink: Some(BARKER_11.to_vec()),
            ..Default::default()
        };
        match track(&mut MemoryFrames::new(128, 64, 8, frames), &opts, |_| true) {
            Err(TrackError::Input { field, .. }) => assert_eq!(field, "blink"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_dark_run_longer_than_the_code_makes_is_not_bridged() {
        // Frames 11-13 dark as well: unlit from 10 to 16, 8 pairs where Barker 11 makes 4.
        let r = track_blinking(|k| (11..14).contains(&k));
        let spans: Vec<_> = r.bridges.iter().map(|b| b.pairs.clone()).collect();
        assert_eq!(spans, vec![2..6, 6..9, 17..20]);
        assert!(
            r.warnings
                .iter()
                .any(|w| w.starts_with("unlit from frame 10 to 16, longer than the blink")),
            "{:?}",
            r.warnings
        );
        assert_eq!((r.first_lit_frame, r.last_lit_frame), (Some(0), Some(20)));
    }

    #[test]
    fn blinking_transmitter_is_found_and_off_pairs_are_null() {
        let r = track_blinking(|_| false);
        assert!(r.roi.x_px < 30, "picked the blinking one: {:?}", r.roi);
        // Pair 0 (on, on) is measured; pair 2 (on, off) is not.
        assert!((r.flows.du[0] - 0.2).abs() < 0.02);
        assert!(r.flows.du[2].is_nan() && r.flows.du[3].is_nan());
        // Barker 11 is lit in frames 0-2, 6, 9 of every 11: the off runs are bridged from
        // the lit frames around them, each with the drift over its pairs.
        let spans: Vec<_> = r.bridges.iter().map(|b| b.pairs.clone()).collect();
        assert_eq!(spans, vec![2..6, 6..9, 9..11, 13..17, 17..20]);
        for b in &r.bridges {
            let n = b.pairs.len() as f64;
            assert!((b.du_px - 0.2 * n).abs() < 0.05, "{b:?}");
            assert!((b.dv_px - 0.1 * n).abs() < 0.05, "{b:?}");
        }
        // Every pair without an estimate of its own is in a bridge, but the last: the record
        // ends in an off frame (21), with no lit frame after it.
        let bridged = |k: usize| spans.iter().any(|r| r.contains(&k));
        assert!((0..20).all(|k| r.flows.du[k].is_finite() || bridged(k)));
        assert!(r.flows.du[20].is_nan() && !bridged(20));
    }

    #[test]
    fn a_blink_sequence_no_region_sends_is_an_error_naming_blink() {
        // The same two lamps, neither switched off: nothing sends the code.
        let mut src = moving_spot(22, 96, 64, (0.2, 0.1), Some((70.0, 20.0)));
        let opts = TrackOptions {
            blink: Some(BARKER_11.to_vec()),
            ..Default::default()
        };
        match track(&mut src, &opts, |_| true) {
            Err(TrackError::Input { field, message }) => {
                assert_eq!(field, "blink", "{message}");
                assert!(message.contains("correlates r ="), "{message}");
            }
            other => panic!("expected an error naming blink, got {other:?}"),
        }
    }

    #[test]
    fn bad_inputs_are_errors_naming_the_field() {
        let mut src = moving_spot(3, 32, 32, (0.1, 0.1), None);
        let opts = TrackOptions {
            roi: Some(Roi {
                x_px: 20,
                y_px: 0,
                width_px: 16,
                height_px: 8,
            }),
            ..Default::default()
        };
        match track(&mut src, &opts, |_| true) {
            Err(TrackError::Input { field: "roi", .. }) => {}
            other => panic!("{other:?}"),
        }
        let mut one = moving_spot(1, 32, 32, (0.1, 0.1), None);
        assert!(matches!(
            track(&mut one, &TrackOptions::default(), |_| true),
            Err(TrackError::Input {
                field: "frames",
                ..
            })
        ));
        // Nothing reaches the threshold: the whole frame is tracked, with a warning.
        let mut dim = MemoryFrames::new(32, 32, 8, vec![vec![3; 1024], vec![3; 1024]]);
        let r = track(&mut dim, &TrackOptions::default(), |_| true).unwrap();
        assert_eq!(r.warnings.len(), 2, "{:?}", r.warnings);
        assert!(r.flows.du[0].is_nan());
    }
}
