//! The pages (dashboard, API docs) and their scripts and styles, embedded in the binary, and the
//! RDKit depictions they show. Pages and depictions carry a Content-Security-Policy: the pages run
//! only their own script files (no inline script, so no injected markup can run), and an SVG, even
//! opened by itself, runs nothing.

use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use serde::Deserialize;

use super::error::{ApiError, ApiQuery, ErrorBody};
use super::state::AppState;

/// This resource's routes: `/`, `/assets/{file}`, `/api/docs`, `/api/depict`.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/", get(dashboard))
        .route("/assets/{file}", get(asset))
        .route("/api/docs", get(docs))
        .route("/api/depict", get(depict))
}

/// The pages' policy: scripts, styles, images and requests from this server only (`blob:`: the
/// dashboard fetches depictions itself, one at a time on its own connection, and shows them from
/// memory; `data:`: the icon is written in the page, so the browser's own fetch of it cannot open
/// a connection beside the page's queue; an image runs no script).
const PAGE_POLICY: &str = "default-src 'none'; script-src 'self'; style-src 'self'; \
    img-src 'self' blob: data:; connect-src 'self'; base-uri 'none'; form-action 'none'; \
    frame-ancestors 'none'";
/// A depiction's policy: RDKit's inline styles, nothing else.
const SVG_POLICY: &str = "default-src 'none'; style-src 'unsafe-inline'; sandbox";

fn page(html: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            (header::CONTENT_SECURITY_POLICY, PAGE_POLICY),
        ],
        html,
    )
        .into_response()
}

pub async fn dashboard() -> Response {
    page(include_str!("../../web/pages/dashboard.html"))
}

pub async fn docs() -> Response {
    page(include_str!("../../web/pages/docs.html"))
}

/// The pages' scripts and styles.
pub async fn asset(Path(file): Path<String>) -> Result<Response, ApiError> {
    let (kind, body) = match file.as_str() {
        // uPlot (the charts, from the npm registry: web/package-lock.json) and the dashboard's own
        // code, one script and one style sheet: the page loads on two connections.
        "dashboard.js" => (
            "text/javascript; charset=utf-8",
            concat!(
                include_str!("../../web/node_modules/uplot/dist/uPlot.iife.min.js"),
                "\n",
                include_str!("../../web/pages/dashboard.js")
            ),
        ),
        "dashboard.css" => (
            "text/css; charset=utf-8",
            concat!(
                include_str!("../../web/node_modules/uplot/dist/uPlot.min.css"),
                "\n",
                include_str!("../../web/pages/dashboard.css")
            ),
        ),
        "docs.js" => (
            "text/javascript; charset=utf-8",
            include_str!("../../web/pages/docs.js"),
        ),
        _ => return Err(ApiError::not_found(format!("no asset {file:?}"))),
    };
    Ok(([(header::CONTENT_TYPE, kind)], body).into_response())
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct DepictQuery {
    /// One whole SMILES (at most 500 characters and 150 heavy atoms by default: `serve
    /// --max-smiles-chars`, `--max-heavy-atoms`; the document states the default).
    #[param(min_length = 1, max_length = 500)]
    smiles: String,
}

/// An RDKit SVG depiction of a molecule.
#[utoipa::path(get, path = "/api/depict", tag = "service", params(DepictQuery),
    responses(
        (status = 200, content_type = "image/svg+xml", body = String, description = "The depiction"),
        (status = 400, body = ErrorBody, description = "Not one valid SMILES, or a parameter missing or unknown")))]
pub async fn depict(
    State(s): State<AppState>,
    ApiQuery(q): ApiQuery<DepictQuery>,
) -> Result<Response, ApiError> {
    let limits = s.config.input.limits;
    let svg = tokio::task::spawn_blocking(move || {
        crate::chem::Molecule::from_input_smiles(&q.smiles, &limits).map(|m| m.to_svg(240, 180))
    })
    .await
    .map_err(ApiError::internal)?
    .map_err(|e| ApiError::bad_request(e.to_string()))?;
    Ok((
        [
            (header::CONTENT_TYPE, "image/svg+xml"),
            (header::CONTENT_SECURITY_POLICY, SVG_POLICY),
        ],
        svg,
    )
        .into_response())
}
