//! Pages and files a person looks at: a job's HTML report, its SVG figures, a sweep's or an
//! illumination job's CSV,
//! and the index of recent jobs at `/`. The drawing is [`crate::report`]'s (pure); this
//! module loads the job, picks the status code and the content type.
//!
//! Links are relative, so the pages work behind any prefix and with no internet: the report
//! at `/v1/jobs/{id}/report` links `result`, `result.csv` (sweeps, illumination) and
//! `figures/NAME.svg`.

use std::collections::HashMap;

use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use serde_json::Value;
use utoipa_axum::{router::OpenApiRouter, routes};

use super::error::{Error, ErrorBody, Result};
use super::extract::{parse_id, QueryParams, ResourceId};
use super::jobs::parse_list_filter;
use super::AppState;
use crate::report::{self, IndexFilters, IndexRow, JobPageInput, Link};
use crate::store::jobs::{JobRow, JobStatus};
use crate::store::rfc3339;

const HTML: &str = "text/html; charset=utf-8";
const SVG: &str = "image/svg+xml";
const CSV: &str = "text/csv; charset=utf-8";

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(get_report))
        .routes(routes!(get_result_csv))
        .routes(routes!(index))
        // The router cannot match a parameter with a suffix (`{name}.svg`): it takes the whole
        // segment and the handler strips `.svg`. The document lists the path as
        // `/v1/jobs/{id}/figures/{name}.svg` (see `openapi::ApiDoc`).
        .route(
            "/v1/jobs/{id}/figures/{file}",
            axum::routing::get(get_figure),
        )
}

/// A job with what its pages need: the row, the spec, the result once it succeeded (for a
/// sweep still running or stopped, the points finished so far; see [`partial_sweep`]).
struct Loaded {
    row: JobRow,
    spec: Value,
    result: Option<Value>,
}

async fn load(state: &AppState, id: &str) -> Result<Loaded> {
    let store = &state.queue.store;
    let not_found = || Error::NotFound {
        what: "job",
        id: id.to_string(),
    };
    let row = store.job(id).await?.ok_or_else(not_found)?;
    let spec = store.job_spec(id).await?.ok_or_else(not_found)?;
    let result = store.job_result(id).await?.and_then(|(_, r)| r);
    let parse = |text: &str, what: &str| {
        serde_json::from_str::<Value>(text)
            .map_err(|e| Error::Internal(anyhow::anyhow!("stored {what} of job {id}: {e}")))
    };
    let spec = parse(&spec, "spec")?;
    let mut result = result.as_deref().map(|r| parse(r, "result")).transpose()?;
    if result.is_none() && row.kind == "sweep" {
        let points = store.sweep_points(id).await?;
        if !points.is_empty() {
            let points = points
                .iter()
                .map(|p| parse(&p.result, "sweep point"))
                .collect::<Result<Vec<_>>>()?;
            result = Some(partial_sweep(&spec, points, row.points_total));
        }
    }
    Ok(Loaded { spec, result, row })
}

/// The result of a sweep that has not finished, made of its stored points: the shape of a
/// finished sweep's result plus `partial` {`points_done`, `points_total`}, so the report, the
/// figures and the CSV show what is done so far.
fn partial_sweep(spec: &Value, points: Vec<Value>, points_total: Option<i64>) -> Value {
    serde_json::json!({
        "kind": "sweep",
        "axes": spec.get("axes").cloned().unwrap_or(Value::Null),
        "partial": {"points_done": points.len(), "points_total": points_total},
        "points": points,
    })
}

/// Plotting is CPU work: off the async threads.
async fn blocking<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> Result<T> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| Error::Internal(anyhow::anyhow!("render task: {e}")))
}

fn no_result(row: &JobRow, what: &str) -> Error {
    // A sweep shows its finished points while it runs (or after it stopped): none are yet.
    let when = if row.kind == "sweep" && matches!(row.status.as_str(), "queued" | "running") {
        "once its first point is done (they are drawn while it runs)"
    } else {
        "once it succeeded"
    };
    Error::Conflict(format!(
        "job {} is {}; {what} exist {when}",
        row.id, row.status
    ))
}

/// A figure of a job as SVG. `name` is one of the names the job's report lists; they depend
/// on the kind and on what the result holds (simulate and track: `joint_density`,
/// `flow_series`; sweep: `variance`, `exceedance`, `mean`; illumination and
/// illumination_audit: `brightest_pixel`, `projected_area`; audit: `histograms`,
/// `signature`; design: `window`, `frame_rate`).
#[utoipa::path(get, path = "/v1/jobs/{id}/figures/{name}.svg", tag = "reports",
    params(
        ("id" = String, Path, description = "Job id"),
        ("name" = String, Path, description = "Figure name, e.g. `joint_density`"),
    ),
    responses(
        (status = 200, description = "The figure", content_type = "image/svg+xml", body = String),
        (status = 400, description = "Malformed id", body = ErrorBody),
        (status = 404, description = "No such job, or no such figure for it (the message lists the available ones; `field` is `name`)", body = ErrorBody),
        (status = 409, description = "The job has no result yet (or failed); a sweep draws its finished points while it runs", body = ErrorBody)))]
pub async fn get_figure(
    State(state): State<AppState>,
    Path((id, file)): Path<(String, String)>,
) -> Result<Response> {
    let id = parse_id(&id)?;
    let job = load(&state, &id).await?;
    let Some(result) = job.result else {
        return Err(no_result(&job.row, "figures"));
    };
    let kind = job.row.kind.clone();
    let name = file.strip_suffix(".svg").map(str::to_string);
    let (found, available) = blocking({
        let (kind, name) = (kind.clone(), name.clone());
        move || match name
            .as_deref()
            .and_then(|n| report::figure(&kind, &result, n))
        {
            Some(f) => (Some(f.svg), Vec::new()),
            None => (None, report::figure_names(&kind, &result)),
        }
    })
    .await?;
    match found {
        Some(svg) => Ok(([(header::CONTENT_TYPE, SVG)], svg).into_response()),
        None => {
            let available = if available.is_empty() {
                "none".to_string()
            } else {
                available.join(", ")
            };
            let shown = super::extract::truncate(&file, 60);
            let message = match name {
                Some(n) => format!(
                    "no figure '{}' for {} job; available: {available}",
                    super::extract::truncate(&n, 60),
                    crate::jobs::a_kind(&kind)
                ),
                None => format!("figure URLs end in .svg, got '{shown}'; available: {available}"),
            };
            Err(Error::Missing {
                message,
                field: "name",
            })
        }
    }
}

/// The job's HTML report: status and progress, the error of a failed job, key numbers and
/// figures once it succeeded, the spec, and relative links to the result JSON and (sweeps)
/// CSV. Self-contained (inline style, no external host); a queued or running job's page
/// reloads every 5 s.
#[utoipa::path(get, path = "/v1/jobs/{id}/report", tag = "reports",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 200, description = "The report page", content_type = "text/html", body = String),
        (status = 400, description = "Malformed id", body = ErrorBody),
        (status = 404, description = "No such job", body = ErrorBody)))]
pub async fn get_report(
    State(state): State<AppState>,
    ResourceId(id): ResourceId,
) -> Result<Response> {
    let job = load(&state, &id).await?;
    let html = blocking(move || {
        let Loaded { row, spec, result } = job;
        let names = result
            .as_ref()
            .map(|r| report::figure_names(&row.kind, r))
            .unwrap_or_default();
        let link = |label: &str, href: String| Link {
            label: label.into(),
            href,
        };
        let mut links = vec![
            link("all jobs", "../../../".into()),
            link("status JSON", format!("../{}", row.id)),
        ];
        if result.is_some() {
            links.push(link("result JSON", "result".into()));
            if report::CSV_KINDS.contains(&row.kind.as_str()) {
                links.push(link("result CSV", "result.csv".into()));
            }
        }
        let error = row.error_code.as_ref().map(|code| {
            let message = row.error_message.as_deref().unwrap_or("");
            match row.error_field.as_deref() {
                Some(f) if !f.is_empty() => format!("{code} ({f}): {message}"),
                _ => format!("{code}: {message}"),
            }
        });
        report::html_page(&JobPageInput {
            id: &row.id,
            kind: &row.kind,
            status: &row.status,
            progress: row.progress,
            spec_json: &spec,
            result_json: result.as_ref(),
            error: error.as_deref(),
            figure_names: &names,
            figures_href: "figures/",
            links: &links,
        })
    })
    .await?;
    Ok(([(header::CONTENT_TYPE, HTML)], html).into_response())
}

/// A sweep's points as CSV, one row per point after a header: `index`, one column per axis,
/// `pairs`, `du_`/`dv_` mean, variance, std and max |.|, `p_exceed_1px`. While the sweep runs
/// (or after it was cancelled or failed) the rows are the points finished so far. An
/// illumination job's: one row per distance (`distance_m`, `projected_area_px`,
/// `dc_gain_total`, `dc_gain_pixel`, `normalized_peak`, `magnification`, and the extended
/// pixel model's `extended_peak_mean`, `extended_peak_sd` when asked for). Another kind
/// answers 404 (its result is not a table; read `result`).
#[utoipa::path(get, path = "/v1/jobs/{id}/result.csv", tag = "reports",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 200, description = "The sweep's points or the illumination job's rows", content_type = "text/csv", body = String),
        (status = 400, description = "Malformed id", body = ErrorBody),
        (status = 404, description = "No such job, or the job is neither a sweep nor an illumination job", body = ErrorBody),
        (status = 409, description = "A sweep with no finished point yet, or an illumination job that has not succeeded", body = ErrorBody)))]
pub async fn get_result_csv(
    State(state): State<AppState>,
    ResourceId(id): ResourceId,
) -> Result<Response> {
    let job = load(&state, &id).await?;
    if !report::CSV_KINDS.contains(&job.row.kind.as_str()) {
        return Err(Error::Missing {
            message: format!(
                "result.csv is for sweeps and illumination jobs; job {id} is {} job: read its result JSON at /v1/jobs/{id}/result",
                crate::jobs::a_kind(&job.row.kind)
            ),
            field: "id",
        });
    }
    let what = if job.row.kind == "sweep" {
        "its points"
    } else {
        "its rows"
    };
    let Some(result) = job.result else {
        return Err(no_result(&job.row, what));
    };
    let kind = job.row.kind.clone();
    let csv = blocking(move || report::result_csv(&kind, &result).unwrap_or_default()).await?;
    Ok(([(header::CONTENT_TYPE, CSV)], csv).into_response())
}

/// The index page: the 100 most recent jobs, newest first, with links to their reports.
/// Filters as in `GET /v1/jobs` (`status`, `kind`, ...); an empty value means any.
#[utoipa::path(get, path = "/", tag = "reports",
    params(
        ("status" = Option<JobStatus>, Query, description = "Only jobs with this status"),
        ("kind" = Option<String>, Query, description = "Only jobs of this kind"),
    ),
    responses(
        (status = 200, description = "The job list", content_type = "text/html", body = String),
        (status = 400, description = "A bad filter; `field` names it", body = ErrorBody)))]
pub async fn index(
    State(state): State<AppState>,
    QueryParams(params): QueryParams,
) -> Result<Response> {
    // The page's form sends `status=&kind=` for "any".
    let params: HashMap<String, String> =
        params.into_iter().filter(|(_, v)| !v.is_empty()).collect();
    let filter = parse_list_filter(&params)?;
    let mut rows = state.queue.store.list_jobs(&filter).await?;
    rows.truncate((filter.limit - 1).max(0) as usize);
    let rows: Vec<IndexRow> = rows
        .into_iter()
        .map(|r| IndexRow {
            id: r.id,
            kind: r.kind,
            status: r.status,
            progress: r.progress,
            created_at: rfc3339(r.created_at),
        })
        .collect();
    let filters = IndexFilters {
        status: filter.status.map(|s| s.as_str().to_string()),
        kind: filter.kind.clone(),
    };
    let html = report::index_page(&rows, &filters);
    Ok(([(header::CONTENT_TYPE, HTML)], html).into_response())
}
