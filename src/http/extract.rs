//! Extractors whose failures keep the API's error shape (axum's own answer in plain text).

use axum::body::Bytes;
use axum::extract::rejection::{PathRejection, QueryRejection};
use axum::extract::{FromRequest, FromRequestParts, Path, Query, Request};
use axum::http::{header, request::Parts, StatusCode};
use serde_json::Value;
use std::collections::HashMap;

use super::error::Error;
use super::AppState;

/// A JSON body: `Content-Type: application/json`, at most the configured size, valid JSON.
/// Yields the raw value; the spec parser then names the offending field.
pub struct ApiJson(pub Value);

impl FromRequest<AppState> for ApiJson {
    type Rejection = Error;

    async fn from_request(req: Request, state: &AppState) -> Result<Self, Error> {
        let content_type = req
            .headers()
            .get(header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok())
            .unwrap_or("")
            .to_string();
        let mime = content_type
            .split(';')
            .next()
            .unwrap_or("")
            .trim()
            .to_ascii_lowercase();
        if mime != "application/json" && !mime.ends_with("+json") {
            return Err(Error::UnsupportedMediaType(format!(
                "send the body as JSON with `Content-Type: application/json`, got '{content_type}'"
            )));
        }
        let limit = state.queue.config.max_body_bytes;
        let bytes = Bytes::from_request(req, state).await.map_err(|r| {
            if r.status() == StatusCode::PAYLOAD_TOO_LARGE {
                Error::TooLarge { limit }
            } else {
                Error::bad_request("unreadable_body", "", r.body_text())
            }
        })?;
        let value = crate::spec::json::parse_strict(&bytes)
            .map_err(|e| Error::bad_request("invalid_json", "", crate::spec::json::describe(&e)))?;
        Ok(ApiJson(value))
    }
}

/// The `{id}` path parameter of a resource: 32 hex digits as the server makes them.
pub struct ResourceId(pub String);

impl<S: Send + Sync> FromRequestParts<S> for ResourceId {
    type Rejection = Error;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Error> {
        let Path(id): Path<String> = Path::from_request_parts(parts, state)
            .await
            .map_err(|e: PathRejection| Error::bad_request("invalid_id", "id", e.body_text()))?;
        parse_id(&id).map(ResourceId)
    }
}

/// Checks a resource id (32 hex digits) and returns it in lower case.
pub fn parse_id(id: &str) -> Result<String, Error> {
    if id.len() != 32 || !id.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(Error::bad_request(
            "invalid_id",
            "id",
            format!("an id is 32 hexadecimal digits, got '{}'", truncate(id, 80)),
        ));
    }
    Ok(id.to_ascii_lowercase())
}

/// Query parameters as plain strings; handlers parse each and name it when it is wrong.
pub struct QueryParams(pub HashMap<String, String>);

impl<S: Send + Sync> FromRequestParts<S> for QueryParams {
    type Rejection = Error;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Error> {
        let Query(pairs) = Query::<Vec<(String, String)>>::from_request_parts(parts, state)
            .await
            .map_err(|e: QueryRejection| Error::bad_request("invalid_query", "", e.body_text()))?;
        let mut map = HashMap::with_capacity(pairs.len());
        for (name, value) in pairs {
            // Not silently the last one: a list filters by one value of each parameter.
            if map.contains_key(&name) {
                return Err(Error::bad_request(
                    "invalid_query",
                    &name,
                    format!("`{name}` is given more than once; give each parameter once"),
                ));
            }
            map.insert(name, value);
        }
        Ok(QueryParams(map))
    }
}

/// A list's `limit` query parameter: a page of 1 to 1000 items.
pub fn page_limit(value: &str) -> Result<i64, Error> {
    value
        .parse::<i64>()
        .ok()
        .filter(|n| (1..=1000).contains(n))
        .ok_or_else(|| {
            Error::bad_request(
                "invalid_query",
                "limit",
                format!(
                    "must be an integer in [1, 1000]; got '{}'",
                    truncate(value, 60)
                ),
            )
        })
}

pub fn truncate(s: &str, max: usize) -> &str {
    match s.char_indices().nth(max) {
        Some((i, _)) => &s[..i],
        None => s,
    }
}
