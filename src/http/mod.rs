//! The HTTP API (axum): one module per resource, the error type, the extractors that keep the
//! error shape, and the OpenAPI document with its offline `/docs` page.

pub mod datasets;
pub mod error;
pub mod extract;
pub mod health;
pub mod jobs;
pub mod openapi;
pub mod report;

use axum::extract::{Request, State};
use axum::http::{header, HeaderValue, Method};
use axum::middleware::{self, Next};
use axum::response::Response;
use axum::Router;
use subtle::ConstantTimeEq;
use tracing::Instrument;
use utoipa_swagger_ui::SwaggerUi;

use crate::jobs::queue::Queue;
use error::Error;

/// What every handler sees; cheap to clone (the queue holds only `Arc`s and the pool).
#[derive(Clone)]
pub struct AppState {
    pub queue: Queue,
}

/// The whole API as a router: the documented routes, `/openapi.json`, `/docs`, and the
/// middleware (request ids and logs, bearer auth, JSON 404/405).
pub fn app(state: AppState) -> Router {
    let config = &state.queue.config;
    let (router, api) =
        openapi::routes(config.max_body_bytes, config.max_upload_bytes).split_for_parts();
    router
        .merge(SwaggerUi::new("/docs").url("/openapi.json", openapi::with_busy_responses(api)))
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(middleware::from_fn_with_state(state.clone(), require_token))
        .layer(middleware::from_fn(request_span))
        .with_state(state)
}

async fn not_found(method: Method, uri: axum::http::Uri) -> Error {
    Error::NoRoute(format!("no endpoint {method} {}", uri.path()))
}

async fn method_not_allowed(method: Method, uri: axum::http::Uri) -> Error {
    Error::MethodNotAllowed(format!("{} does not take {method}", uri.path()))
}

/// Mutating requests need the server's bearer token when it has one. Compared in constant
/// time; the token never reaches a log line.
async fn require_token(
    State(state): State<AppState>,
    req: Request,
    next: Next,
) -> Result<Response, Error> {
    let mutating = !matches!(*req.method(), Method::GET | Method::HEAD | Method::OPTIONS);
    if let (true, Some(token)) = (mutating, state.queue.config.token.as_deref()) {
        let given = req
            .headers()
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            // The scheme is case-insensitive (RFC 9110, section 11.1).
            .and_then(|v| v.split_once(' '))
            .filter(|(scheme, _)| scheme.eq_ignore_ascii_case("bearer"))
            .map_or("", |(_, t)| t.trim_start());
        if !bool::from(given.as_bytes().ct_eq(token.as_bytes())) {
            return Err(Error::Unauthorized);
        }
    }
    Ok(next.run(req).await)
}

/// Gives every request an id (the client's `x-request-id` when it is sane), a span carrying
/// it, a log line with status and latency, and the id in the response.
async fn request_span(req: Request, next: Next) -> Response {
    let request_id = req
        .headers()
        .get("x-request-id")
        .and_then(|v| v.to_str().ok())
        .filter(|v| !v.is_empty() && v.len() <= 64 && v.bytes().all(|b| b.is_ascii_graphic()))
        .map(str::to_string)
        .unwrap_or_else(|| format!("{:016x}", rand::random::<u64>()));
    let span = tracing::info_span!(
        "request",
        request_id = %request_id,
        method = %req.method(),
        path = %req.uri().path(),
    );
    let started = std::time::Instant::now();
    let mut response = next.run(req).instrument(span.clone()).await;
    let status = response.status().as_u16();
    span.in_scope(|| {
        let latency_ms = started.elapsed().as_secs_f64() * 1e3;
        if status >= 500 {
            tracing::error!(status, latency_ms, "request failed");
        } else {
            tracing::info!(status, latency_ms, "request");
        }
    });
    if let Ok(v) = HeaderValue::from_str(&request_id) {
        response.headers_mut().insert("x-request-id", v);
    }
    response
}
