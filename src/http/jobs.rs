//! `/v1/jobs`: submit, status, result, list, cancel, and a sweep's finished points.

use axum::extract::{DefaultBodyLimit, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Serialize;
use utoipa_axum::{router::OpenApiRouter, routes};

use super::error::{Error, ErrorBody, ErrorDetail, Result};
use super::extract::{ApiJson, QueryParams, ResourceId};
use super::AppState;
use crate::spec::JOB_KINDS;
use crate::store::jobs::{Cursor, JobRow, JobStatus, ListFilter, SortKey, FIGURES};
use crate::store::{parse_rfc3339, rfc3339};

pub fn router(max_body_bytes: usize) -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(submit_job, list_jobs))
        .routes(routes!(get_job))
        .routes(routes!(get_result))
        .routes(routes!(get_points))
        .routes(routes!(cancel_job))
        .layer(DefaultBodyLimit::max(max_body_bytes))
}

/// The request body of `POST /v1/jobs`: one schema per job kind, picked by `kind`, derived
/// from the DTOs `spec::parse_job` reads (`spec::schema`). The handler takes raw JSON and the
/// parser validates it, naming the offending field.
pub struct JobSpecBody;

impl utoipa::PartialSchema for JobSpecBody {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        one_of_by_kind(&crate::spec::schema::KIND_SCHEMAS)
            .description(Some(
                "A job spec (the same JSON as `occsim run` takes); `kind` picks the job. Data \
                 sources are `{\"dataset\": \"<id>\"}` of an upload; the server refuses \
                 `{\"file\": ...}`. Units are in field names.",
            ))
            .examples([serde_json::json!({
                "kind": "simulate",
                "scenario": {"link": "i2v", "speed_kmh": 30, "frames": 500, "seed": 1},
                "method": "analytic"
            })])
            .into()
    }
}

/// The body of `GET /v1/jobs/{id}/result`: one schema per job kind, picked by `kind`, derived
/// from the result types the jobs serialise (`jobs::schema`).
pub struct JobResultBody;

impl utoipa::PartialSchema for JobResultBody {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        one_of_by_kind(&crate::jobs::schema::KIND_RESULTS)
            .description(Some(
                "A succeeded job's result; `kind` is the job's kind. Units are in field names; a \
                 number that is not finite (a variance of one sample, no clipping) is null.",
            ))
            .into()
    }
}

/// A `oneOf` of the named component schemas, one per job kind, with `kind` as discriminator.
fn one_of_by_kind(kinds: &[(&str, &str)]) -> utoipa::openapi::schema::OneOfBuilder {
    use utoipa::openapi::schema::{Discriminator, OneOfBuilder};
    let mut discriminator = Discriminator::new("kind");
    let mut one_of = OneOfBuilder::new();
    for (kind, name) in kinds {
        let reference = format!("#/components/schemas/{name}");
        discriminator
            .mapping
            .insert((*kind).into(), reference.clone());
        one_of = one_of.item(utoipa::openapi::Ref::new(reference));
    }
    one_of.discriminator(Some(discriminator))
}

impl utoipa::ToSchema for JobResultBody {
    fn schemas(
        out: &mut Vec<(
            String,
            utoipa::openapi::RefOr<utoipa::openapi::schema::Schema>,
        )>,
    ) {
        crate::jobs::schema::add_schemas(out);
    }
}

impl utoipa::ToSchema for JobSpecBody {
    fn schemas(
        out: &mut Vec<(
            String,
            utoipa::openapi::RefOr<utoipa::openapi::schema::Schema>,
        )>,
    ) {
        crate::spec::schema::add_schemas(out);
    }
}

#[derive(Serialize, utoipa::ToSchema)]
pub struct Submitted {
    pub id: String,
    pub status: JobStatus,
    pub kind: String,
}

/// Result figures copied into columns (absent when the result has none).
#[derive(Serialize, utoipa::ToSchema)]
pub struct Figures {
    pub kl_nats: Option<f64>,
    pub du_variance_px2: Option<f64>,
    pub dv_variance_px2: Option<f64>,
    pub p_exceed_1px: Option<f64>,
}

#[derive(Serialize, utoipa::ToSchema)]
pub struct Job {
    pub id: String,
    pub kind: String,
    pub status: JobStatus,
    /// Fraction done, 0..1.
    pub progress: f64,
    /// Runs started so far (more than one after the server died while it ran).
    pub attempts: i64,
    pub cancel_requested: bool,
    /// RFC 3339 UTC.
    pub created_at: String,
    /// Start of the latest run.
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    /// Why the job failed or was cancelled.
    pub error: Option<ErrorDetail>,
    pub figures: Figures,
    /// Sweeps: points finished and stored (they survive a restart), once a run started.
    pub points_done: Option<i64>,
    /// Sweeps: all points, once a run started.
    pub points_total: Option<i64>,
}

impl From<JobRow> for Job {
    fn from(r: JobRow) -> Self {
        let status = r.status();
        let error = r.error_code.clone().map(|code| ErrorDetail {
            code,
            message: r.error_message.clone().unwrap_or_default(),
            field: r.error_field.clone().unwrap_or_default(),
        });
        Job {
            figures: Figures {
                kl_nats: r.kl_nats,
                du_variance_px2: r.du_variance_px2,
                dv_variance_px2: r.dv_variance_px2,
                p_exceed_1px: r.p_exceed_1px,
            },
            points_done: r.points_done,
            points_total: r.points_total,
            id: r.id,
            kind: r.kind,
            status,
            progress: r.progress,
            attempts: r.attempts,
            cancel_requested: r.cancel_requested,
            created_at: rfc3339(r.created_at),
            started_at: r.started_at.map(rfc3339),
            finished_at: r.finished_at.map(rfc3339),
            error,
        }
    }
}

#[derive(Serialize, utoipa::ToSchema)]
pub struct JobPage {
    pub items: Vec<Job>,
    /// Pass as `cursor` for the next page; null on the last page.
    pub next_cursor: Option<String>,
}

/// Submit a job; it is queued and computed by the worker pool.
#[utoipa::path(post, path = "/v1/jobs", tag = "jobs",
    request_body(content = JobSpecBody, content_type = "application/json"),
    responses(
        (status = 202, description = "Queued", body = Submitted,
         headers(("Location" = String, description = "The job's URL"))),
        (status = 400, description = "Malformed JSON", body = ErrorBody),
        (status = 401, description = "Token missing or wrong", body = ErrorBody),
        (status = 413, description = "Body too large", body = ErrorBody),
        (status = 415, description = "Not JSON", body = ErrorBody),
        (status = 422, description = "Invalid spec; `field` names what is wrong", body = ErrorBody),
        (status = 429, description = "Queue full (`queue_full`) or database busy (`busy`); nothing was stored; see Retry-After", body = ErrorBody),
    ),
    security((), ("bearer" = [])))]
pub async fn submit_job(State(state): State<AppState>, ApiJson(spec): ApiJson) -> Result<Response> {
    let (id, kind) = state.queue.submit(spec).await?;
    tracing::info!(job_id = %id, kind, "job queued");
    let location = format!("/v1/jobs/{id}");
    let body = Submitted {
        id,
        status: JobStatus::Queued,
        kind: kind.to_string(),
    };
    Ok((
        StatusCode::ACCEPTED,
        [(header::LOCATION, location)],
        Json(body),
    )
        .into_response())
}

/// A job's status, progress, timestamps, attempts and error.
#[utoipa::path(get, path = "/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses((status = 200, body = Job), (status = 400, body = ErrorBody), (status = 404, body = ErrorBody)))]
pub async fn get_job(
    State(state): State<AppState>,
    ResourceId(id): ResourceId,
) -> Result<Json<Job>> {
    let row = state.queue.store.job(&id).await?;
    row.map(|r| Json(r.into()))
        .ok_or(Error::NotFound { what: "job", id })
}

/// The result JSON of a succeeded job (its shape depends on the kind).
#[utoipa::path(get, path = "/v1/jobs/{id}/result", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 200, description = "The result", body = JobResultBody),
        (status = 404, body = ErrorBody),
        (status = 409, description = "Not succeeded (yet)", body = ErrorBody)))]
pub async fn get_result(
    State(state): State<AppState>,
    ResourceId(id): ResourceId,
) -> Result<Response> {
    match state.queue.store.job_result(&id).await? {
        None => Err(Error::NotFound { what: "job", id }),
        Some((_, Some(result))) => {
            Ok(([(header::CONTENT_TYPE, "application/json")], result).into_response())
        }
        Some((status, None)) => Err(Error::Conflict(format!(
            "job {id} is {status}; a result exists once it succeeded"
        ))),
    }
}

/// A sweep's finished points so far.
#[derive(Serialize, utoipa::ToSchema)]
pub struct SweepPoints {
    pub id: String,
    pub status: JobStatus,
    /// Null before the sweep's first run started.
    pub points_total: Option<i64>,
    pub points_done: usize,
    /// In index order.
    pub points: Vec<StoredPoint>,
}

/// A finished sweep point: as in the sweep result's `points`, plus the run that computed it.
#[derive(Serialize, utoipa::ToSchema)]
pub struct StoredPoint {
    #[serde(flatten)]
    pub point: crate::jobs::sweep::PointResult,
    /// The run that computed it (a run after a restart takes over the points of the runs
    /// before).
    pub attempt: i64,
}

/// A sweep's points finished so far, readable while it runs (they are stored as they
/// finish, and a run after a restart does not compute them again).
#[utoipa::path(get, path = "/v1/jobs/{id}/points", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 200, body = SweepPoints),
        (status = 400, body = ErrorBody),
        (status = 404, description = "No such job, or it is not a sweep", body = ErrorBody)))]
pub async fn get_points(
    State(state): State<AppState>,
    ResourceId(id): ResourceId,
) -> Result<Json<SweepPoints>> {
    let store = &state.queue.store;
    let row = store.job(&id).await?.ok_or_else(|| Error::NotFound {
        what: "job",
        id: id.clone(),
    })?;
    if row.kind != "sweep" {
        return Err(Error::Missing {
            message: format!(
                "points are for sweeps; job {id} is {} job: read its result at /v1/jobs/{id}/result",
                crate::jobs::a_kind(&row.kind)
            ),
            field: "id",
        });
    }
    let points = store
        .sweep_points(&id)
        .await?
        .into_iter()
        .map(|p| {
            let point = serde_json::from_str(&p.result)
                .map_err(|e| Error::Internal(anyhow::anyhow!("stored point of job {id}: {e}")))?;
            Ok(StoredPoint {
                point,
                attempt: p.attempt,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Json(SweepPoints {
        status: row.status(),
        points_total: row.points_total,
        points_done: points.len(),
        points,
        id,
    }))
}

/// Cancel a job: a queued one at once, a running one within a progress interval.
#[utoipa::path(post, path = "/v1/jobs/{id}/cancel", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 202, description = "Cancelled, or cancel requested", body = Job),
        (status = 404, body = ErrorBody),
        (status = 409, description = "Already succeeded or failed", body = ErrorBody)),
    security((), ("bearer" = [])))]
pub async fn cancel_job(
    State(state): State<AppState>,
    ResourceId(id): ResourceId,
) -> Result<Response> {
    let row = state.queue.store.request_cancel(&id).await?;
    let row = row.ok_or_else(|| Error::NotFound {
        what: "job",
        id: id.clone(),
    })?;
    match row.status() {
        JobStatus::Succeeded | JobStatus::Failed => Err(Error::Conflict(format!(
            "job {id} already {}; nothing to cancel",
            row.status
        ))),
        _ => {
            tracing::info!(job_id = %id, "cancel requested");
            Ok((StatusCode::ACCEPTED, Json(Job::from(row))).into_response())
        }
    }
}

/// List jobs, newest first by default; filter and sort by status, kind, creation time and the
/// result figures; page with `cursor`.
#[utoipa::path(get, path = "/v1/jobs", tag = "jobs",
    params(
        ("status" = Option<JobStatus>, Query, description = "Only jobs with this status"),
        ("kind" = Option<String>, Query, description = "Only jobs of this kind"),
        ("created_after" = Option<String>, Query, description = "RFC 3339; created at or after"),
        ("created_before" = Option<String>, Query, description = "RFC 3339; created before"),
        ("sort" = Option<String>, Query, description = "created (default) | kl_nats | du_variance_px2 | dv_variance_px2 | p_exceed_1px; a figure sort leaves out jobs without it"),
        ("order" = Option<String>, Query, description = "desc (default for created) | asc (default for figures)"),
        ("kl_nats_min" = Option<f64>, Query, description = "Likewise `_min`/`_max` for every figure"),
        ("kl_nats_max" = Option<f64>, Query),
        ("limit" = Option<i64>, Query, description = "1..=1000, default 100"),
        ("cursor" = Option<String>, Query, description = "`next_cursor` of the previous page"),
    ),
    responses((status = 200, body = JobPage), (status = 400, body = ErrorBody)))]
pub async fn list_jobs(
    State(state): State<AppState>,
    QueryParams(params): QueryParams,
) -> Result<Json<JobPage>> {
    let filter = parse_list_filter(&params)?;
    let mut rows = state.queue.store.list_jobs(&filter).await?;
    let more = rows.len() as i64 > filter.limit - 1;
    if more {
        rows.truncate((filter.limit - 1) as usize);
    }
    let next_cursor = if more {
        rows.last().map(|r| match filter.sort {
            SortKey::Created => r.seq.to_string(),
            SortKey::Figure(column) => format!("{}_{}", r.figure(column).unwrap_or(0.0), r.seq),
        })
    } else {
        None
    };
    Ok(Json(JobPage {
        items: rows.into_iter().map(Job::from).collect(),
        next_cursor,
    }))
}

/// Parses the list query; `limit` in the filter is one more than the page, to see if more follow.
pub(crate) fn parse_list_filter(
    params: &std::collections::HashMap<String, String>,
) -> Result<ListFilter> {
    let bad = |field: &str, message: String| Error::bad_request("invalid_query", field, message);
    let number = |field: &str, text: &str| -> Result<f64> {
        text.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| bad(field, format!("must be a number, got '{text}'")))
    };
    let time = |field: &str, text: &str| -> Result<i64> {
        parse_rfc3339(text).ok_or_else(|| {
            bad(
                field,
                format!("must be an RFC 3339 time like 2026-01-31T12:00:00Z, got '{text}'"),
            )
        })
    };
    let mut filter = ListFilter {
        status: None,
        kind: None,
        created_after_ms: None,
        created_before_ms: None,
        figure_ranges: Vec::new(),
        sort: SortKey::Created,
        descending: true,
        after: None,
        limit: 101,
    };
    let mut order = None;
    let mut cursor = None;
    // Sorted, so the error for several bad parameters is always about the same one.
    let mut names: Vec<&String> = params.keys().collect();
    names.sort();
    for name in names {
        let value = params[name].as_str();
        match name.as_str() {
            "status" => {
                filter.status = Some(JobStatus::parse(value).ok_or_else(|| {
                    bad("status", format!("must be one of queued, running, succeeded, failed, cancelled; got '{value}'"))
                })?)
            }
            "kind" => {
                if !JOB_KINDS.contains(&value) {
                    return Err(bad("kind", format!("must be one of {}; got '{value}'", JOB_KINDS.join(", "))));
                }
                filter.kind = Some(value.to_string());
            }
            "created_after" => filter.created_after_ms = Some(time(name, value)?),
            "created_before" => filter.created_before_ms = Some(time(name, value)?),
            "sort" => {
                filter.sort = if value == "created" {
                    SortKey::Created
                } else {
                    SortKey::Figure(FIGURES.into_iter().find(|f| *f == value).ok_or_else(|| {
                        bad("sort", format!("must be created or one of {}; got '{value}'", FIGURES.join(", ")))
                    })?)
                }
            }
            "order" => {
                order = Some(match value {
                    "asc" => false,
                    "desc" => true,
                    _ => return Err(bad("order", format!("must be asc or desc; got '{value}'"))),
                })
            }
            "limit" => filter.limit = super::extract::page_limit(value)? + 1,
            "cursor" => cursor = Some(value),
            other => {
                let figure = FIGURES.into_iter().find_map(|f| {
                    if other == format!("{f}_min") {
                        Some((f, true))
                    } else if other == format!("{f}_max") {
                        Some((f, false))
                    } else {
                        None
                    }
                });
                match figure {
                    Some((f, is_min)) => {
                        let x = number(other, value)?;
                        let (lo, hi) = if is_min { (Some(x), None) } else { (None, Some(x)) };
                        filter.figure_ranges.push((f, lo, hi));
                    }
                    None => {
                        return Err(bad(
                            other,
                            format!("unknown query parameter '{}'", super::extract::truncate(other, 60)),
                        ))
                    }
                }
            }
        }
    }
    filter.descending = order.unwrap_or(filter.sort == SortKey::Created);
    if let Some(text) = cursor {
        let invalid = || {
            bad(
                "cursor",
                "is not a cursor this list returned with this sort".into(),
            )
        };
        filter.after = Some(match filter.sort {
            SortKey::Created => Cursor::Created {
                seq: text.parse().map_err(|_| invalid())?,
            },
            SortKey::Figure(_) => {
                let (value, seq) = text.rsplit_once('_').ok_or_else(invalid)?;
                Cursor::Figure {
                    value: value
                        .parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .ok_or_else(invalid)?,
                    seq: seq.parse().map_err(|_| invalid())?,
                }
            }
        });
    }
    Ok(filter)
}
