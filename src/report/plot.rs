//! The few chart shapes every figure is made of, drawn with plotters' SVG backend, and the
//! helpers that make any JSON numbers safe to plot (finite, non-empty ranges).

use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::Value;

pub type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;
pub type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// Tableau-10 colours: distinguishable, and the same colour per series in every figure.
pub const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

pub fn color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

pub const FONT: &str = "sans-serif";

/// Renders a figure of `size` px into an SVG string; `None` if drawing failed.
pub fn svg(size: (u32, u32), draw: impl FnOnce(&Area) -> DrawResult) -> Option<String> {
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, size).into_drawing_area();
        root.fill(&WHITE).ok()?;
        draw(&root).ok()?;
        root.present().ok()?;
    }
    Some(out)
}

/// Draws a title and lines of key numbers at the top of `area`; returns the area below them.
pub fn headed<'a>(
    area: &Area<'a>,
    title: &str,
    notes: &[String],
) -> Result<Area<'a>, Box<dyn std::error::Error>> {
    // (x, line): a wrapped note's continuation lines stand indented (SVG collapses spaces).
    let lines: Vec<(i32, String)> = notes
        .iter()
        .flat_map(|n| {
            wrapped(n, NOTE_CHARS)
                .into_iter()
                .enumerate()
                .map(|(i, line)| (if i == 0 { 14 } else { 34 }, line))
        })
        .collect();
    let head_px = 30 + 17 * lines.len() as u32;
    let (top, rest) = area.split_vertically(head_px);
    top.draw(&Text::new(
        title.to_string(),
        (10, 6),
        (FONT, 20).into_font().color(&BLACK),
    ))?;
    for (i, (x, line)) in lines.into_iter().enumerate() {
        top.draw(&Text::new(
            line,
            (x, 30 + 17 * i as i32),
            (FONT, 14).into_font().color(&RGBColor(60, 60, 60)),
        ))?;
    }
    Ok(rest)
}

/// Characters of a note's line: about what 14 px type fits across a 900 px figure.
const NOTE_CHARS: usize = 120;

/// `text` broken at spaces into lines of at most `width` characters (a longer word stands on
/// its own line).
fn wrapped(text: &str, width: usize) -> Vec<String> {
    let mut lines = Vec::new();
    let mut line = String::new();
    for word in text.split(' ') {
        if !line.is_empty() && line.chars().count() + 1 + word.chars().count() > width {
            lines.push(std::mem::take(&mut line));
        } else if !line.is_empty() {
            line.push(' ');
        }
        line.push_str(word);
    }
    lines.push(line);
    lines
}

/// Scientific notation with three significant digits (`4.57e-2`), `n/a` for a missing number.
pub fn sci(x: f64) -> String {
    if !x.is_finite() {
        "n/a".to_string()
    } else if x == 0.0 {
        "0".to_string()
    } else {
        format!("{x:.2e}")
    }
}

/// A short tick label: plain decimals for moderate magnitudes, scientific otherwise.
pub fn tick(x: f64) -> String {
    let a = x.abs();
    // Ticks computed as lo + i * step land a rounding error off zero (-2.2e-16).
    if a < 1e-12 {
        "0".to_string()
    } else if (1e-2..1e4).contains(&a) {
        let s = format!("{x:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{x:.1e}")
    }
}

/// Three significant digits (`31.6`, `0.00316`): ticks of a log axis fall between decades.
pub fn tick3(x: f64) -> String {
    let a = x.abs();
    if !(1e-2..1e4).contains(&a) {
        return tick(x);
    }
    let decimals = (2 - a.log10().floor() as i32).max(0) as usize;
    let s = format!("{x:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// A finite, non-empty plotting range around `values` with a little room on both sides.
pub fn span(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .into_iter()
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
    if !lo.is_finite() {
        return None;
    }
    let width = hi - lo;
    let pad = if width > 0.0 {
        width * 0.05
    } else {
        lo.abs().max(1.0) * 0.1
    };
    let (lo, hi) = (lo - pad, hi + pad);
    (lo.is_finite() && hi.is_finite() && hi > lo).then_some((lo, hi))
}

pub fn num(v: &Value, path: &[&str]) -> Option<f64> {
    let mut cur = v;
    for p in path {
        cur = cur.get(p)?;
    }
    cur.as_f64().filter(|x| x.is_finite())
}

pub fn text<'v>(v: &'v Value, path: &[&str]) -> Option<&'v str> {
    let mut cur = v;
    for p in path {
        cur = cur.get(p)?;
    }
    cur.as_str()
}

/// A list of numbers where `null` (a missing estimate) becomes NaN.
pub fn numbers(v: &Value) -> Option<Vec<f64>> {
    v.as_array()
        .map(|a| a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect())
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    Line,
    Dashed,
    Points,
}

#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub style: Style,
    pub color: RGBColor,
}

/// An x-y chart: lines and points, optional log y, optional vertical markers.
#[derive(Debug, Clone, Default)]
pub struct XyChart {
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// Plot log10(y) and label ticks with y: for quantities spanning decades.
    pub log_y: bool,
    /// The same for x.
    pub log_x: bool,
    /// Vertical marker lines: (x, legend label).
    pub v_marks: Vec<(f64, String)>,
    /// Horizontal marker lines: (y, legend label).
    pub h_marks: Vec<(f64, String)>,
}

/// The plotted coordinate: log10 on a log axis (non-positive values are not drawn).
fn axis_of(log: bool, v: f64) -> f64 {
    match (log, v > 0.0) {
        (false, _) => v,
        (true, true) => v.log10(),
        (true, false) => f64::NAN,
    }
}

impl XyChart {
    fn y_of(&self, y: f64) -> f64 {
        axis_of(self.log_y, y)
    }

    fn x_of(&self, x: f64) -> f64 {
        axis_of(self.log_x, x)
    }

    /// Draws the chart into `area`; fails (no figure) when there is nothing finite to draw.
    pub fn draw(&self, area: &Area) -> DrawResult {
        let pts = |s: &Series| -> Vec<(f64, f64)> {
            s.points
                .iter()
                .map(|&(x, y)| (self.x_of(x), self.y_of(y)))
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect()
        };
        let all: Vec<(f64, f64)> = self.series.iter().flat_map(pts).collect();
        let (x0, x1) = span(
            all.iter()
                .map(|p| p.0)
                .chain(self.v_marks.iter().map(|m| self.x_of(m.0))),
        )
        .ok_or("no finite x")?;
        let (y0, y1) = span(
            all.iter()
                .map(|p| p.1)
                .chain(self.h_marks.iter().map(|m| self.y_of(m.0))),
        )
        .ok_or("no finite y")?;
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(75)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        let fmt = |log: bool| {
            move |v: &f64| {
                if log {
                    tick3(10f64.powf(*v))
                } else {
                    tick(*v)
                }
            }
        };
        let (x_fmt, y_fmt) = (fmt(self.log_x), fmt(self.log_y));
        chart
            .configure_mesh()
            .x_desc(self.x_label.as_str())
            .y_desc(self.y_label.as_str())
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt)
            .axis_desc_style((FONT, 15))
            .label_style((FONT, 12))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        for s in &self.series {
            let p = pts(s);
            let c = s.color;
            match s.style {
                Style::Line => {
                    chart
                        .draw_series(LineSeries::new(p, c.stroke_width(2)))?
                        .label(s.label.as_str())
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                        });
                }
                Style::Dashed => {
                    chart
                        .draw_series(DashedLineSeries::new(p, 6, 4, c.stroke_width(2)))?
                        .label(s.label.as_str())
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(1))
                        });
                }
                Style::Points => {
                    chart
                        .draw_series(p.into_iter().map(|q| Circle::new(q, 3, c.filled())))?
                        .label(s.label.as_str())
                        .legend(move |(x, y)| Circle::new((x + 10, y), 3, c.filled()));
                }
            }
        }
        let grey = RGBColor(110, 110, 110);
        for (x, label) in &self.v_marks {
            let x = &self.x_of(*x);
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(*x, y0), (*x, y1)],
                    4,
                    4,
                    grey.stroke_width(1),
                ))?
                .label(label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], grey));
        }
        for (y, label) in &self.h_marks {
            let y = self.y_of(*y);
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(x0, y), (x1, y)],
                    2,
                    3,
                    grey.stroke_width(1),
                ))?
                .label(label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], grey));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(180, 180, 180))
            .label_font((FONT, 13))
            .draw()?;
        Ok(())
    }
}

/// A one-panel figure: title, key numbers, chart.
pub fn xy_figure(title: &str, notes: &[String], chart: &XyChart) -> Option<String> {
    svg((900, 560), |root| {
        let body = headed(root, title, notes)?;
        chart.draw(&body)
    })
}

/// A histogram `{first_center_px, counts}` as (bin centre px, count) pairs.
pub fn histogram_bins(h: &Value) -> Option<Vec<(f64, f64)>> {
    let first = num(h, &["first_center_px"])?;
    let counts = h.get("counts")?.as_array()?;
    let bin_px = crate::stats::BIN_PX;
    let bins: Vec<(f64, f64)> = counts
        .iter()
        .enumerate()
        .map(|(i, c)| {
            (
                first + i as f64 * bin_px,
                c.as_f64().unwrap_or(0.0).max(0.0),
            )
        })
        .collect();
    (!bins.is_empty()).then_some(bins)
}

/// Counts to a probability density per px (sum of density x bin width = 1), drawn as steps.
pub fn density_steps(bins: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let bin_px = crate::stats::BIN_PX;
    let total: f64 = bins.iter().map(|b| b.1).sum();
    if total <= 0.0 {
        return Vec::new();
    }
    let mut out = Vec::with_capacity(bins.len() * 2 + 2);
    for &(c, n) in bins {
        let d = n / (total * bin_px);
        out.push((c - bin_px / 2.0, d));
        out.push((c + bin_px / 2.0, d));
    }
    // Close the outline on the axis at both ends.
    if let (Some(&(a, _)), Some(&(b, _))) = (out.first(), out.last()) {
        out.insert(0, (a, 0.0));
        out.push((b, 0.0));
    }
    out
}

/// Mean and unbiased variance of a histogram (bin centres), for when a result has no stats.
pub fn histogram_moments(bins: &[(f64, f64)]) -> (f64, f64) {
    let n: f64 = bins.iter().map(|b| b.1).sum();
    if n < 2.0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = bins.iter().map(|b| b.0 * b.1).sum::<f64>() / n;
    let var = bins.iter().map(|b| (b.0 - mean).powi(2) * b.1).sum::<f64>() / (n - 1.0);
    (mean, var)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_notes_wrap_at_spaces() {
        assert_eq!(wrapped("short note", 120), vec!["short note"]);
        let lines = wrapped("aaa bbb ccc ddd", 8);
        assert_eq!(lines, vec!["aaa bbb", "ccc ddd"]);
        assert_eq!(
            wrapped("averyveryverylongword x", 8),
            vec!["averyveryverylongword", "x"]
        );
    }

    #[test]
    fn spans_are_finite_and_non_empty() {
        assert_eq!(span([f64::NAN, f64::INFINITY]), None);
        let (a, b) = span([2.0, 2.0]).unwrap();
        assert!(a < 2.0 && b > 2.0);
        let (a, b) = span([0.0, 10.0, f64::NAN]).unwrap();
        assert!((a + 0.5).abs() < 1e-12 && (b - 10.5).abs() < 1e-12);
        assert_eq!(span([f64::MAX, -f64::MAX]), None);
    }

    #[test]
    fn numbers_print_short() {
        assert_eq!(sci(4.57e-2), "4.57e-2");
        assert_eq!(sci(f64::NAN), "n/a");
        assert_eq!(tick(0.25), "0.25");
        assert_eq!(tick(15.0), "15");
        assert_eq!(tick(1e-4), "1.0e-4");
        assert_eq!(tick3(31.6227), "31.6");
        assert_eq!(tick3(316.227), "316");
        assert_eq!(tick3(0.0316227), "0.0316");
        assert_eq!(tick3(100.0), "100");
    }

    #[test]
    fn density_integrates_to_one() {
        let d = density_steps(&[(0.0, 3.0), (0.1, 1.0)]);
        // The outline is piecewise constant, so the trapezoid rule is exact.
        let area: f64 = d
            .windows(2)
            .map(|w| (w[1].0 - w[0].0) * (w[0].1 + w[1].1) / 2.0)
            .sum();
        assert!((area - 1.0).abs() < 1e-12, "{d:?}");
        assert!((d[1].1 - 7.5).abs() < 1e-12, "{d:?}");
    }
}
