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
    routes(0, 0).split_for_parts().1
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
