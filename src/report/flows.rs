//! Figures of flow results (`simulate`, `track`): the joint density of (du, dv) on the 0.1 px
//! bins with its two cross-sections (the paper's Figs. 3-5 and 7-9), and the flow series.

use plotters::prelude::*;
use serde_json::Value;

use super::plot::{
    color, histogram_moments, num, numbers, sci, svg, text, tick, Area, DrawResult, Series, Style,
    XyChart, FONT,
};
use crate::stats::{Histogram2d, BIN_PX};

/// Counts of the joint histogram, `counts[row = dv bin][col = du bin]`.
struct Joint {
    du_first_px: f64,
    dv_first_px: f64,
    counts: Vec<Vec<f64>>,
}

impl Joint {
    /// From `histogram.joint`, or from `flows` (a track result may carry only the series).
    fn of(result: &Value) -> Option<Self> {
        if let Some(j) = result.pointer("/histogram/joint") {
            let rows = j.get("counts")?.as_array()?;
            let counts: Vec<Vec<f64>> = rows
                .iter()
                .map(|r| {
                    r.as_array()
                        .map(|cells| {
                            cells
                                .iter()
                                .map(|c| {
                                    c.as_f64().filter(|c| c.is_finite()).unwrap_or(0.0).max(0.0)
                                })
                                .collect()
                        })
                        .unwrap_or_default()
                })
                .collect();
            let joint = Self {
                du_first_px: num(j, &["du_first_center_px"])?,
                dv_first_px: num(j, &["dv_first_center_px"])?,
                counts,
            };
            return (joint.total() > 0.0).then_some(joint);
        }
        let du = numbers(result.pointer("/flows/du")?)?;
        let dv = numbers(result.pointer("/flows/dv")?)?;
        let h = Histogram2d::from_samples(&du, &dv);
        let joint = Self {
            du_first_px: h.du_first_center_px,
            dv_first_px: h.dv_first_center_px,
            counts: h
                .counts
                .iter()
                .map(|r| r.iter().map(|&c| c as f64).collect())
                .collect(),
        };
        (joint.total() > 0.0).then_some(joint)
    }

    fn total(&self) -> f64 {
        let t: f64 = self.counts.iter().flatten().sum();
        // Absurd counts (overflowing to infinity) leave nothing sensible to normalise.
        if t.is_finite() {
            t
        } else {
            0.0
        }
    }

    fn cols(&self) -> usize {
        self.counts.iter().map(Vec::len).max().unwrap_or(0)
    }

    /// Marginal counts of du (column sums) and dv (row sums).
    fn marginals(&self) -> (Vec<f64>, Vec<f64>) {
        let mut du = vec![0.0; self.cols()];
        for row in &self.counts {
            for (j, c) in row.iter().enumerate() {
                du[j] += c;
            }
        }
        let dv = self.counts.iter().map(|r| r.iter().sum()).collect();
        (du, dv)
    }
}

/// Bin index range holding all but a 0.05 % tail on each side: a few wild pairs (a lost track)
/// must not shrink the body of the density to a dot.
fn window(marginal: &[f64]) -> (usize, usize) {
    const MAX_BINS: usize = 120;
    let n = marginal.len();
    if n <= MAX_BINS {
        return (0, n.saturating_sub(1));
    }
    let total: f64 = marginal.iter().sum();
    let tail = total * 5e-4;
    let mut cum = 0.0;
    let lo = marginal
        .iter()
        .position(|c| {
            cum += c;
            cum > tail
        })
        .unwrap_or(0);
    cum = 0.0;
    let hi = n
        - 1
        - marginal
            .iter()
            .rev()
            .position(|c| {
                cum += c;
                cum > tail
            })
            .unwrap_or(0);
    (lo, hi.max(lo))
}

fn moments_note(result: &Value, axis: &str, bins: &[(f64, f64)]) -> (f64, f64) {
    let (m, v) = histogram_moments(bins);
    (
        num(result, &["stats", axis, "mean_px"]).unwrap_or(m),
        num(result, &["stats", axis, "variance_px2"]).unwrap_or(v),
    )
}

fn subject(result: &Value) -> String {
    let link = text(result, &["scenario", "link"]);
    let speed = num(result, &["scenario", "speed_kmh"]);
    match (link, speed) {
        (Some(l), Some(s)) => format!(": {l}, {} km/h", tick(s)),
        (Some(l), None) => format!(": {l}"),
        _ => match text(result, &["kind"]) {
            Some(k) => format!(" ({k})"),
            None => String::new(),
        },
    }
}

/// The joint density heatmap with the du and dv cross-sections and their variances.
pub fn joint_density(result: &Value) -> Option<String> {
    let joint = Joint::of(result)?;
    let total = joint.total();
    let (du_m, dv_m) = joint.marginals();
    let (c0, c1) = window(&du_m);
    let (r0, r1) = window(&dv_m);
    let du_bins: Vec<(f64, f64)> = du_m
        .iter()
        .enumerate()
        .map(|(j, &c)| (joint.du_first_px + j as f64 * BIN_PX, c))
        .collect();
    let dv_bins: Vec<(f64, f64)> = dv_m
        .iter()
        .enumerate()
        .map(|(i, &c)| (joint.dv_first_px + i as f64 * BIN_PX, c))
        .collect();
    let (du_mean, du_var) = moments_note(result, "du", &du_bins);
    let (dv_mean, dv_var) = moments_note(result, "dv", &dv_bins);
    let shown: f64 = joint.counts[r0..=r1]
        .iter()
        .map(|r| r.iter().skip(c0).take(c1 + 1 - c0).sum::<f64>())
        .sum();
    let mut notes = vec![
        format!(
            "{} pairs on 0.1 px bins · var du = {} px² · var dv = {} px² · mean du = {} px · mean dv = {} px",
            total,
            sci(du_var),
            sci(dv_var),
            sci(du_mean),
            sci(dv_mean)
        ),
    ];
    if let Some(p) = num(result, &["p_exceed_1px"]) {
        notes.push(format!("P(|du| >= 1 px or |dv| >= 1 px) = {}", sci(p)));
    }
    if shown < total {
        notes.push(format!(
            "{} pairs lie outside the plotted window",
            total - shown
        ));
    }
    let title = format!(
        "Joint density of per-frame motion (du, dv){}",
        subject(result)
    );
    let peak_density =
        joint.counts.iter().flatten().fold(0.0f64, |m, &c| m.max(c)) / (total * BIN_PX * BIN_PX);
    svg((1280, 620), |root| {
        let body = super::plot::headed(root, &title, &notes)?;
        let (left, right) = body.split_horizontally(560);
        let (map, bar) = left.split_horizontally(480);
        draw_heatmap(&map, &joint, (c0, c1), (r0, r1), peak_density)?;
        draw_colour_bar(&bar, peak_density)?;
        let (top, bottom) = right.split_vertically(right.dim_in_pixel().1 / 2);
        cross_section(&top, "du", &du_bins[c0..=c1], du_var, 0)?;
        cross_section(&bottom, "dv", &dv_bins[r0..=r1], dv_var, 1)
    })
}

fn draw_heatmap(
    area: &Area,
    joint: &Joint,
    (c0, c1): (usize, usize),
    (r0, r1): (usize, usize),
    peak_density: f64,
) -> DrawResult {
    let half = BIN_PX / 2.0;
    let u = |j: usize| joint.du_first_px + j as f64 * BIN_PX;
    let v = |i: usize| joint.dv_first_px + i as f64 * BIN_PX;
    let mut chart = ChartBuilder::on(area)
        .margin(12)
        .caption("joint density (1/px²)", (FONT, 15))
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(u(c0) - half..u(c1) + half, v(r0) - half..v(r1) + half)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("du (px/frame)")
        .y_desc("dv (px/frame)")
        .x_label_formatter(&|x| tick(*x))
        .y_label_formatter(&|y| tick(*y))
        .axis_desc_style((FONT, 15))
        .label_style((FONT, 12))
        .draw()?;
    let total = joint.total();
    let cells = (r0..=r1).flat_map(|i| {
        let row = &joint.counts[i];
        (c0..=c1.min(row.len().saturating_sub(1)))
            .filter(move |&j| row.get(j).is_some_and(|&c| c > 0.0))
            .map(move |j| (i, j, row[j]))
    });
    chart.draw_series(cells.map(|(i, j, c)| {
        let density = c / (total * BIN_PX * BIN_PX);
        let fill = viridis(density / peak_density);
        Rectangle::new(
            [(u(j) - half, v(i) - half), (u(j) + half, v(i) + half)],
            fill.filled(),
        )
    }))?;
    Ok(())
}

/// Viridis at t in [0, 1]; anything else (NaN included) is clamped, as the colour map asserts.
fn viridis(t: f64) -> RGBColor {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    ViridisRGB::get_color(t)
}

fn draw_colour_bar(area: &Area, peak_density: f64) -> DrawResult {
    const STEPS: usize = 48;
    let mut chart = ChartBuilder::on(area)
        .margin_top(40)
        .margin_bottom(57)
        .margin_left(4)
        .set_label_area_size(LabelAreaPosition::Right, 50)
        .build_cartesian_2d(0.0..1.0, 0.0..peak_density)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_label_formatter(&|y| tick(*y))
        .label_style((FONT, 11))
        .draw()?;
    let step = peak_density / STEPS as f64;
    chart.draw_series((0..STEPS).map(|k| {
        let y = k as f64 * step;
        let c = viridis((y + step / 2.0) / peak_density);
        Rectangle::new([(0.0, y), (1.0, y + step)], c.filled())
    }))?;
    Ok(())
}

fn cross_section(
    area: &Area,
    axis: &str,
    bins: &[(f64, f64)],
    variance_px2: f64,
    colour: usize,
) -> DrawResult {
    XyChart {
        x_label: format!("{axis} (px/frame)"),
        y_label: "density (1/px)".to_string(),
        series: vec![Series {
            label: format!("{axis} cross-section: var = {} px²", sci(variance_px2)),
            points: super::plot::density_steps(bins),
            style: Style::Line,
            color: color(colour),
        }],
        ..Default::default()
    }
    .draw(area)
}

/// Most points a series figure draws: a 5000-frame record stays whole, a million-frame one
/// is strided (the histogram figure carries the full statistics).
const SERIES_POINTS_MAX: usize = 5000;

/// du and dv against the frame pair index, when the result carries the flows.
pub fn flow_series(result: &Value) -> Option<String> {
    let du = numbers(result.pointer("/flows/du")?)?;
    let dv = numbers(result.pointer("/flows/dv")?)?;
    let stride = du.len().max(dv.len()).div_ceil(SERIES_POINTS_MAX).max(1);
    let pick = |xs: &[f64]| -> Vec<(f64, f64)> {
        xs.iter()
            .enumerate()
            .step_by(stride)
            .map(|(k, &x)| (k as f64, x))
            .collect()
    };
    let missing = du.iter().chain(&dv).filter(|x| !x.is_finite()).count();
    let mut notes = vec![format!("{} frame pairs", du.len())];
    if stride > 1 {
        notes.push(format!("every {stride}th pair drawn"));
    }
    if missing > 0 {
        notes.push(format!("{missing} missing estimates (null) not drawn"));
    }
    let chart = XyChart {
        x_label: "frame pair k".to_string(),
        y_label: "flow (px/frame)".to_string(),
        series: vec![
            Series {
                label: "du".to_string(),
                points: pick(&du),
                style: Style::Line,
                color: color(0),
            },
            Series {
                label: "dv".to_string(),
                points: pick(&dv),
                style: Style::Line,
                color: color(1),
            },
        ],
        ..Default::default()
    };
    super::plot::xy_figure(
        &format!("Per-frame motion{}", subject(result)),
        &notes,
        &chart,
    )
}
