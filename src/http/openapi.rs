//! The OpenAPI 3.1 document, generated from the routes themselves (`OpenApiRouter` +
//! `routes!`), so the served spec, `occsim openapi` and `openapi/openapi.json` cannot drift
//! from the code.

use utoipa::openapi::security::{Http, HttpAuthScheme, SecurityScheme};
use utoipa::{Modify, OpenApi};
use utoipa_axum::router::OpenApiRouter;

use super::{datasets, health, jobs, report, AppState};

#[derive(OpenApi)]
#[openapi(
    info(
        title = "occsim",
        description = "Channel simulator for image-sensor visible light communication: submit \
            job specs (simulate, sweep, illumination, calibrate, ...), poll them, read results. \
            Units are in field names (`_m`, `_px`, `_deg`, ...). Errors are \
            `{\"error\": {\"code\", \"message\", \"field\"}}`. When the server has a token \
            (`OCCSIM_TOKEN`), POST and DELETE need `Authorization: Bearer <token>`."
    ),
    tags(
        (name = "jobs", description = "Submit, poll, list and cancel jobs; read results"),
        (name = "datasets", description = "Measured data that specs name as {\"dataset\": id}"),
        (name = "reports", description = "Pages and files for people: job reports, figures, CSV, the job index"),
        (name = "service", description = "Health and metrics"),
    ),
    // Routed by hand (a parameter with a suffix), so listed here rather than by `routes!`.
    paths(report::get_figure),
    modifiers(&BearerAuth)
)]
struct ApiDoc;

struct BearerAuth;

impl Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(Http::new(HttpAuthScheme::Bearer)),
        );
    }
}

/// Every documented route, with the body limits of `max_body_bytes` (JSON) and
/// `max_upload_bytes` (datasets).
pub fn routes(max_body_bytes: usize, max_upload_bytes: usize) -> OpenApiRouter<AppState> {
    OpenApiRouter::with_openapi(ApiDoc::openapi())
        .merge(jobs::router(max_body_bytes))
        .merge(datasets::router(max_upload_bytes))
        .merge(report::router())
        .merge(health::router())
}

/// The document as the server serves it.
pub fn document() -> utoipa::openapi::OpenApi {
    with_busy_responses(routes(0, 0).split_for_parts().1)
}

/// Adds the 429 of a database too busy to answer in time (`busy`, with `Retry-After`) to every
/// operation that reads or writes the store and does not document a 429 already; `/healthz`
/// answers 503 instead.
pub fn with_busy_responses(mut api: utoipa::openapi::OpenApi) -> utoipa::openapi::OpenApi {
    use utoipa::openapi::{ContentBuilder, Ref, ResponseBuilder};
    let busy = ResponseBuilder::new()
        .description("Database busy (`busy`); nothing was done; see Retry-After")
        .content(
            "application/json",
            ContentBuilder::new()
                .schema(Some(Ref::from_schema_name("ErrorBody")))
                .build(),
        )
        .build();
    for (path, item) in api.paths.paths.iter_mut() {
        if path == "/healthz" {
            continue;
        }
        let operations = [
            &mut item.get,
            &mut item.post,
            &mut item.put,
            &mut item.patch,
            &mut item.delete,
        ];
        for operation in operations.into_iter().flatten() {
            operation
                .responses
                .responses
                .entry("429".to_string())
                .or_insert_with(|| busy.clone().into());
        }
    }
    api
}

/// The document as pretty JSON, the form kept in `openapi/openapi.json`.
pub fn document_json() -> String {
    // The document is plain data: serialising it cannot fail.
    let mut text = document()
        .to_pretty_json()
        .expect("the OpenAPI document serialises");
    text.push('\n');
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every operation on the store documents the busy 429; the health check answers 503.
    #[test]
    fn every_store_operation_documents_the_busy_answer() {
        let api = document();
        let mut checked = 0;
        for (path, item) in &api.paths.paths {
            let operations = [&item.get, &item.post, &item.put, &item.patch, &item.delete];
            for operation in operations.into_iter().flatten() {
                let has_429 = operation.responses.responses.contains_key("429");
                assert_eq!(has_429, path != "/healthz", "{path}");
                checked += 1;
            }
        }
        assert!(checked > 10, "{checked} operations");
    }
}
