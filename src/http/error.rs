//! The one error type of the HTTP API. Every failure leaves as
//! `{"error": {"code", "message", "field"}}`; a 500 is logged in full and sent generic.

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Serialize;

use crate::jobs::queue::SubmitError;
use crate::spec::SpecError;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The request is malformed (bad JSON, a bad query parameter).
    #[error("{message}")]
    BadRequest {
        code: &'static str,
        message: String,
        field: String,
    },
    /// Well-formed but invalid: a spec field out of range, an unknown kind or dataset.
    #[error(transparent)]
    Invalid(SpecError),
    #[error("no {what} with id '{id}'")]
    NotFound { what: &'static str, id: String },
    #[error("{0}")]
    NoRoute(String),
    /// A sub-resource that does not exist for this job (a figure name, a CSV of a non-sweep);
    /// `field` names the path parameter at fault.
    #[error("{message}")]
    Missing {
        message: String,
        field: &'static str,
    },
    #[error("{0}")]
    Conflict(String),
    #[error(
        "this endpoint needs an `Authorization: Bearer <token>` header with the server's token"
    )]
    Unauthorized,
    #[error("the request body is larger than the limit of {limit} bytes")]
    TooLarge { limit: usize },
    #[error("{0}")]
    UnsupportedMediaType(String),
    #[error("{0}")]
    MethodNotAllowed(String),
    /// Back-pressure: nothing was done; come back after `retry_after_s`. `code` is
    /// `queue_full`, or `busy` when the database did not answer in time.
    #[error("{message}")]
    Busy {
        code: &'static str,
        message: String,
        retry_after_s: u64,
    },
    #[error(transparent)]
    Internal(#[from] anyhow::Error),
}

/// The error body: `{"error": {...}}`.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct ErrorBody {
    pub error: ErrorDetail,
}

#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct ErrorDetail {
    /// Machine-readable: `invalid_json`, `invalid_spec`, `not_found`, `queue_full`, `busy`, ...
    pub code: String,
    /// What is wrong and what is allowed.
    pub message: String,
    /// The offending field (`scenario.speed_kmh`, `axes.link[1]`, a query parameter);
    /// empty when the whole request is at fault.
    pub field: String,
}

impl Error {
    pub fn bad_request(code: &'static str, field: &str, message: impl Into<String>) -> Self {
        Error::BadRequest {
            code,
            message: message.into(),
            field: field.to_string(),
        }
    }

    pub fn status_code(&self) -> StatusCode {
        match self {
            Error::BadRequest { .. } => StatusCode::BAD_REQUEST,
            Error::Invalid(_) => StatusCode::UNPROCESSABLE_ENTITY,
            Error::NotFound { .. } | Error::NoRoute(_) | Error::Missing { .. } => {
                StatusCode::NOT_FOUND
            }
            Error::Conflict(_) => StatusCode::CONFLICT,
            Error::Unauthorized => StatusCode::UNAUTHORIZED,
            Error::TooLarge { .. } => StatusCode::PAYLOAD_TOO_LARGE,
            Error::UnsupportedMediaType(_) => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            Error::MethodNotAllowed(_) => StatusCode::METHOD_NOT_ALLOWED,
            Error::Busy { .. } => StatusCode::TOO_MANY_REQUESTS,
            Error::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    fn detail(&self) -> ErrorDetail {
        let (code, field) = match self {
            Error::BadRequest { code, field, .. } => (*code, field.clone()),
            Error::Invalid(e) => ("invalid_spec", e.field.clone()),
            Error::NotFound { .. } => ("not_found", "id".to_string()),
            Error::NoRoute(_) => ("no_route", String::new()),
            Error::Missing { field, .. } => ("not_found", field.to_string()),
            Error::Conflict(_) => ("conflict", String::new()),
            Error::Unauthorized => ("unauthorized", String::new()),
            Error::TooLarge { .. } => ("body_too_large", String::new()),
            Error::UnsupportedMediaType(_) => ("unsupported_media_type", String::new()),
            Error::MethodNotAllowed(_) => ("method_not_allowed", String::new()),
            Error::Busy { code, .. } => (*code, String::new()),
            Error::Internal(_) => ("internal", String::new()),
        };
        let message = match self {
            Error::Invalid(e) => e.message.clone(),
            Error::Internal(_) => "internal server error; the server log has the details".into(),
            other => other.to_string(),
        };
        ErrorDetail {
            code: code.to_string(),
            message,
            field,
        }
    }
}

impl From<sqlx::Error> for Error {
    fn from(e: sqlx::Error) -> Self {
        // A database too busy to answer in time did nothing (its transaction rolled back):
        // the client may simply retry, which a 500 would not tell it.
        if crate::store::is_busy(&e) {
            tracing::warn!(error = %e, "the database is busy; asking the client to retry");
            return Error::Busy {
                code: "busy",
                message: "the database is busy and did nothing with this request; retry later"
                    .into(),
                retry_after_s: 1,
            };
        }
        Error::Internal(anyhow::Error::new(e).context("database"))
    }
}

impl From<SubmitError> for Error {
    fn from(e: SubmitError) -> Self {
        match e {
            SubmitError::Invalid(s) => Error::Invalid(s),
            SubmitError::QueueFull(n) => Error::Busy {
                code: "queue_full",
                message: format!("the queue is full ({n} jobs queued); retry later"),
                retry_after_s: 5,
            },
            SubmitError::Store(e) => e.into(),
        }
    }
}

impl IntoResponse for Error {
    fn into_response(self) -> Response {
        if let Error::Internal(e) = &self {
            tracing::error!(error = ?e, "internal error");
        }
        let status = self.status_code();
        let mut response = (
            status,
            Json(ErrorBody {
                error: self.detail(),
            }),
        )
            .into_response();
        match &self {
            Error::Busy { retry_after_s, .. } => {
                response
                    .headers_mut()
                    .insert(header::RETRY_AFTER, HeaderValue::from(*retry_after_s));
            }
            Error::Unauthorized => {
                response
                    .headers_mut()
                    .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
            }
            _ => {}
        }
        response
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::*;

    /// A database that did not answer in time is a 429 the client may retry, not a 500.
    #[test]
    fn a_busy_database_asks_the_client_to_retry() {
        let response = Error::from(sqlx::Error::PoolTimedOut).into_response();
        assert_eq!(response.status(), StatusCode::TOO_MANY_REQUESTS);
        assert_eq!(response.headers()[header::RETRY_AFTER], "1");
        let other = Error::from(sqlx::Error::RowNotFound).into_response();
        assert_eq!(other.status(), StatusCode::INTERNAL_SERVER_ERROR);
    }
}
