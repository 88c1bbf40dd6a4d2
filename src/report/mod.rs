//! Results a person can look at: SVG figures of every job kind, the HTML job and index pages,
//! and the CSV export of sweeps. Pure: JSON results in, strings out; the CLI and the service
//! decide where they go.
//!
//! Figures are drawn with plotters' SVG backend, which writes text as `<text>` elements (no
//! system fonts needed). A figure whose data is absent from a result is skipped, never an
//! error: [`figures`] returns only what the result can show, and [`figure_names`] lists those
//! names (what a 404 for an unknown figure should offer).
//!
//! Result fields read beyond the contract (all optional):
//! - `audit`: `histograms` {`measured`, `baseline`, `extended`}, each {`du`, `dv`} histograms
//!   in the `{first_center_px, counts}` form; each finding's `signature` {`title`, `x_label`,
//!   `y_label`, `x`, `y`, optional `model` (a second curve on the same x), optional `mark_x`
//!   (the value that decided, e.g. the found peak frequency), optional `log_y`}.
//!   Optional `model_label` and `y_series_label` name the two curves. A flow audit emits
//!   `histograms` (measured, one simulation of the calibrated baseline and of the extended
//!   model) and a `signature` for `vibration_mode`, `body_resonance` and `road_waviness`
//!   (Welch spectrum, null mean, and marked the mode's frequency or the band's natural
//!   frequency) and
//!   `transmitter_offset` (mean flow against the 1/z² regressor, fitted line) findings.
//! - `illumination_audit` (and `illumination`): `rows` (the baseline model, as in
//!   `illumination`), `extended_rows` (the extended model, same shape) and `measured`, a list
//!   of {`distance_m`, `normalized_peak` or `peak`}; the crossover distance is read from the
//!   top level or from `details`. An illumination audit emits all three.

mod audit;
mod csv;
mod design;
mod flows;
mod html;
mod illumination;
mod plot;
mod sweep;

use serde_json::Value;

pub use csv::{illumination_csv, result_csv, sweep_csv, CSV_KINDS};
pub use html::{escape, html_page, index_page, IndexFilters, IndexRow, JobPageInput, Link};

/// One rendered figure: `name` is what `figures/{name}.svg` serves.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Figure {
    pub name: String,
    pub svg: String,
}

type Renderer = fn(&Value) -> Option<String>;

/// Every figure a kind can have, in display order; which of them a result has depends on its data.
fn renderers(kind: &str) -> &'static [(&'static str, Renderer)] {
    match kind {
        "simulate" | "track" => &[
            ("joint_density", flows::joint_density),
            ("flow_series", flows::flow_series),
        ],
        "sweep" => &[
            ("variance", sweep::variance),
            ("exceedance", sweep::exceedance),
            ("mean", sweep::mean),
        ],
        "illumination" | "illumination_audit" => &[
            ("brightest_pixel", illumination::brightest_pixel),
            ("projected_area", illumination::projected_area),
        ],
        "design" => &[
            ("window", design::window),
            ("frame_rate", design::frame_rate),
        ],
        "audit" => &[
            ("histograms", audit::histograms),
            ("signature", audit::signature),
        ],
        _ => &[],
    }
}

/// Renders one renderer, treating a panic inside the plotting library as "no figure": a bad
/// number in a result must cost a figure, never the process serving it.
fn render(renderer: Renderer, result: &Value) -> Option<String> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| renderer(result)))
        .ok()
        .flatten()
}

/// All figures `result` (of job kind `kind`) has data for.
pub fn figures(kind: &str, result: &Value) -> Vec<Figure> {
    renderers(kind)
        .iter()
        .filter_map(|(name, r)| {
            render(*r, result).map(|svg| Figure {
                name: name.to_string(),
                svg,
            })
        })
        .collect()
}

/// One figure by name; `None` when the kind has no such figure or the result lacks its data.
pub fn figure(kind: &str, result: &Value, name: &str) -> Option<Figure> {
    let (_, r) = renderers(kind).iter().find(|(n, _)| *n == name)?;
    render(*r, result).map(|svg| Figure {
        name: name.to_string(),
        svg,
    })
}

/// Names of the figures `result` has (for links, and for the 404 of an unknown name).
pub fn figure_names(kind: &str, result: &Value) -> Vec<String> {
    figures(kind, result).into_iter().map(|f| f.name).collect()
}
