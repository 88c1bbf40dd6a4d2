//! `/healthz` and `/metrics` (Prometheus text format).

use std::fmt::Write;

use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::IntoResponse;
use axum::Json;
use serde::Serialize;
use utoipa_axum::{router::OpenApiRouter, routes};

use super::error::Result;
use super::AppState;
use crate::store::jobs::JobStatus;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(healthz))
        .routes(routes!(metrics))
}

#[derive(Serialize, utoipa::ToSchema)]
pub struct Health {
    /// `ok`, or `unavailable` when the database does not answer.
    pub status: String,
}

/// Liveness and readiness: the server answers and its database does.
#[utoipa::path(get, path = "/healthz", tag = "service",
    responses((status = 200, body = Health), (status = 503, body = Health)))]
pub async fn healthz(State(state): State<AppState>) -> (StatusCode, Json<Health>) {
    match sqlx::query("SELECT 1")
        .execute(&state.queue.store.pool)
        .await
    {
        Ok(_) => (
            StatusCode::OK,
            Json(Health {
                status: "ok".into(),
            }),
        ),
        Err(e) => {
            tracing::error!(error = %e, "health check: database does not answer");
            (
                StatusCode::SERVICE_UNAVAILABLE,
                Json(Health {
                    status: "unavailable".into(),
                }),
            )
        }
    }
}

/// Jobs by status, queue depth, worker count and job durations, in Prometheus text format.
#[utoipa::path(get, path = "/metrics", tag = "service",
    responses((status = 200, description = "Prometheus text exposition format", body = String, content_type = "text/plain")))]
pub async fn metrics(State(state): State<AppState>) -> Result<impl IntoResponse> {
    let m = state.queue.store.job_metrics().await?;
    let count = |s: JobStatus| {
        m.by_status
            .iter()
            .find(|(name, _)| name == s.as_str())
            .map_or(0, |(_, n)| *n)
    };
    let mut out = String::new();
    // Writing to a String cannot fail.
    let _ = writeln!(out, "# HELP occsim_jobs Jobs in the database by status.");
    let _ = writeln!(out, "# TYPE occsim_jobs gauge");
    for s in JobStatus::ALL {
        let _ = writeln!(out, "occsim_jobs{{status=\"{}\"}} {}", s.as_str(), count(s));
    }
    let _ = writeln!(out, "# HELP occsim_queue_depth Jobs waiting for a worker.");
    let _ = writeln!(out, "# TYPE occsim_queue_depth gauge");
    let _ = writeln!(out, "occsim_queue_depth {}", count(JobStatus::Queued));
    let _ = writeln!(
        out,
        "# HELP occsim_queue_capacity Most jobs the queue holds."
    );
    let _ = writeln!(out, "# TYPE occsim_queue_capacity gauge");
    let _ = writeln!(
        out,
        "occsim_queue_capacity {}",
        state.queue.config.max_queued
    );
    let _ = writeln!(out, "# HELP occsim_workers Jobs computed at once.");
    let _ = writeln!(out, "# TYPE occsim_workers gauge");
    let _ = writeln!(out, "occsim_workers {}", state.queue.config.workers);
    let _ = writeln!(
        out,
        "# HELP occsim_job_duration_seconds Run time of succeeded jobs (their last run)."
    );
    let _ = writeln!(out, "# TYPE occsim_job_duration_seconds histogram");
    for (le, n) in &m.duration_buckets {
        let _ = writeln!(out, "occsim_job_duration_seconds_bucket{{le=\"{le}\"}} {n}");
    }
    let _ = writeln!(
        out,
        "occsim_job_duration_seconds_bucket{{le=\"+Inf\"}} {}",
        m.duration_count
    );
    let _ = writeln!(out, "occsim_job_duration_seconds_sum {}", m.duration_sum_s);
    let _ = writeln!(
        out,
        "occsim_job_duration_seconds_count {}",
        m.duration_count
    );
    Ok((
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        out,
    ))
}
