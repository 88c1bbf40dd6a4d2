//! The paper's binary stages, each a small pure function on a row-major mask: threshold,
//! opening then closing with a square structuring element, connected components (8-connected),
//! and selection of the transmitter among the bright regions.

/// The paper's threshold, 200 of 255, scaled to the bit depth's full scale.
pub fn default_threshold(bit_depth: u32) -> u16 {
    let full = ((1u32 << bit_depth) - 1) as f64;
    (200.0 / 255.0 * full).round() as u16
}

pub fn threshold(frame: &[u16], level: u16) -> Vec<bool> {
    frame.iter().map(|&p| p >= level).collect()
}

/// Square structuring element of side 2 r + 1 (r = 1: the 3 x 3 square).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Square {
    pub radius_px: usize,
}

/// One pass of a separable min (erode) or max (dilate) filter; outside the image counts as
/// background for dilation and as foreground for erosion (so borders do not erode objects).
fn morph(mask: &[bool], w: usize, h: usize, se: Square, dilate: bool) -> Vec<bool> {
    let r = se.radius_px;
    let pass = |src: &[bool], along_rows: bool| -> Vec<bool> {
        let mut out = vec![false; src.len()];
        for y in 0..h {
            for x in 0..w {
                let (c, n) = if along_rows { (x, w) } else { (y, h) };
                let lo = c.saturating_sub(r);
                let hi = (c + r).min(n - 1);
                let at = |k: usize| {
                    if along_rows {
                        src[y * w + k]
                    } else {
                        src[k * w + x]
                    }
                };
                out[y * w + x] = if dilate {
                    (lo..=hi).any(at)
                } else {
                    (lo..=hi).all(at)
                };
            }
        }
        out
    };
    pass(&pass(mask, true), false)
}

pub fn erode(mask: &[bool], w: usize, h: usize, se: Square) -> Vec<bool> {
    morph(mask, w, h, se, false)
}

pub fn dilate(mask: &[bool], w: usize, h: usize, se: Square) -> Vec<bool> {
    morph(mask, w, h, se, true)
}

/// Opening (removes specks smaller than the element) then closing (fills small gaps, e.g.
/// between the LEDs of an array), as in the paper.
pub fn open_close(mask: &[bool], w: usize, h: usize, se: Square) -> Vec<bool> {
    let opened = dilate(&erode(mask, w, h, se), w, h, se);
    erode(&dilate(&opened, w, h, se), w, h, se)
}

/// A connected bright region.
#[derive(Debug, Clone, PartialEq)]
pub struct Component {
    pub area_px: usize,
    /// Bounding box, inclusive: columns x0..=x1, rows y0..=y1.
    pub x0: usize,
    pub y0: usize,
    pub x1: usize,
    pub y1: usize,
    pub centroid_u_px: f64,
    pub centroid_v_px: f64,
    /// Row-major pixel indices.
    pub pixels: Vec<usize>,
}

impl Component {
    pub fn touches_border(&self, w: usize, h: usize) -> bool {
        self.x0 == 0 || self.y0 == 0 || self.x1 + 1 == w || self.y1 + 1 == h
    }
}

/// 8-connected components, in raster order of their first pixel.
pub fn components(mask: &[bool], w: usize, h: usize) -> Vec<Component> {
    let mut label = vec![false; mask.len()];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for start in 0..mask.len() {
        if !mask[start] || label[start] {
            continue;
        }
        label[start] = true;
        stack.push(start);
        let mut c = Component {
            area_px: 0,
            x0: usize::MAX,
            y0: usize::MAX,
            x1: 0,
            y1: 0,
            centroid_u_px: 0.0,
            centroid_v_px: 0.0,
            pixels: Vec::new(),
        };
        while let Some(i) = stack.pop() {
            let (x, y) = (i % w, i / w);
            c.pixels.push(i);
            c.x0 = c.x0.min(x);
            c.x1 = c.x1.max(x);
            c.y0 = c.y0.min(y);
            c.y1 = c.y1.max(y);
            c.centroid_u_px += x as f64;
            c.centroid_v_px += y as f64;
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                    if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                        continue;
                    }
                    let j = ny as usize * w + nx as usize;
                    if mask[j] && !label[j] {
                        label[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        c.area_px = c.pixels.len();
        c.centroid_u_px /= c.area_px as f64;
        c.centroid_v_px /= c.area_px as f64;
        out.push(c);
    }
    out
}

/// Pearson correlation of a luminance series with an on/off chip sequence (repeated).
pub fn blink_correlation(luminance: &[f64], chips: &[bool]) -> f64 {
    let n = luminance.len();
    if n < 2 || chips.is_empty() {
        return f64::NAN;
    }
    let code: Vec<f64> = (0..n)
        .map(|k| chips[k % chips.len()] as u8 as f64)
        .collect();
    let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
    let (ml, mc) = (mean(&luminance[..n]), mean(&code));
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (l, c) in luminance[..n].iter().zip(&code) {
        sxy += (l - ml) * (c - mc);
        sxx += (l - ml).powi(2);
        syy += (c - mc).powi(2);
    }
    sxy / (sxx * syy).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn threshold_scales_with_bit_depth() {
        assert_eq!(default_threshold(8), 200);
        assert_eq!(default_threshold(12), 3212);
    }

    #[test]
    fn opening_removes_specks_and_closing_bridges_gaps() {
        let (w, h) = (12, 7);
        let mut m = vec![false; w * h];
        m[w + 1] = true; // an isolated speck
        for y in 2..6 {
            for x in 3..10 {
                m[y * w + x] = x != 6; // a block split by a one-column gap
            }
        }
        let out = open_close(&m, w, h, Square { radius_px: 1 });
        assert!(!out[w + 1]);
        let comps = components(&out, w, h);
        assert_eq!(comps.len(), 1, "{comps:?}");
        assert!(out[3 * w + 6], "the gap is closed");
    }

    #[test]
    fn components_are_8_connected_with_bounding_boxes() {
        let (w, h) = (5, 4);
        let mut m = vec![false; w * h];
        for i in [0, 6, 12, 4, 9] {
            m[i] = true;
        }
        let c = components(&m, w, h);
        assert_eq!(c.len(), 2);
        assert_eq!((c[0].area_px, c[0].x0, c[0].x1, c[0].y1), (3, 0, 2, 2));
        assert_eq!((c[1].x0, c[1].y0, c[1].y1), (4, 0, 1));
        assert!(c[1].touches_border(w, h));
    }

    #[test]
    fn blink_correlation_finds_the_barker_code() {
        let chips = crate::measure::render::BARKER_11;
        let lit: Vec<f64> = (0..22)
            .map(|k| if chips[k % 11] { 200.0 } else { 10.0 })
            .collect();
        let steady = vec![180.0; 22];
        assert!((blink_correlation(&lit, &chips) - 1.0).abs() < 1e-12);
        assert!(blink_correlation(&steady, &chips).is_nan());
    }
}
