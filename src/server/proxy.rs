//! `/api/proxy`: whether the sEH proxy weights are installed, and their upload. The service starts
//! without them, says so in `/api/health` and on the dashboard, answers 503 to what needs them
//! (`From<WeightsMissing> for ApiError`), and takes them by upload without a restart.

use axum::extract::DefaultBodyLimit;
use axum::extract::State;
use axum::routing::get;
use axum::{Json, Router};

use super::config::MAX_UPLOAD_BYTES;
use super::error::{ApiError, ErrorBody, RawBody};
use super::state::AppState;
use crate::execution::ProxyStatus;
use crate::reward::ProxyError;

/// This resource's routes: `/api/proxy`.
pub fn router() -> Router<AppState> {
    Router::new().route(
        "/api/proxy",
        get(status)
            .post(upload)
            .layer(DefaultBodyLimit::max(MAX_UPLOAD_BYTES)),
    )
}

#[utoipa::path(get, path = "/api/proxy", tag = "proxy",
    responses((status = 200, body = ProxyStatus, description = "Whether the sEH proxy weights are installed")))]
pub async fn status(State(s): State<AppState>) -> Json<ProxyStatus> {
    Json(s.proxy.status())
}

/// Installs the sEH proxy weights from the request body: the original `best_params.pkl.gz` or its
/// safetensors conversion, checked by SHA-256 and read once. Queued and interrupted runs and jobs
/// start at once.
#[utoipa::path(post, path = "/api/proxy", tag = "proxy",
    request_body(content = Vec<u8>, content_type = "application/octet-stream",
        description = "The bytes of best_params.pkl.gz or bengio2021flow_proxy.safetensors"),
    responses(
        (status = 200, body = ProxyStatus, description = "Installed"),
        (status = 400, body = ErrorBody, description = "Not one of the two known files"),
        (status = 401, body = ErrorBody, description = "No or wrong bearer token"),
        (status = 413, body = ErrorBody, description = "Larger than any weights file"),
        (status = 415, body = ErrorBody, description = "Not application/octet-stream")))]
pub async fn upload(
    State(s): State<AppState>,
    headers: axum::http::HeaderMap,
    RawBody(body): RawBody,
) -> Result<Json<ProxyStatus>, ApiError> {
    let octets = headers
        .get(axum::http::header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.trim().eq_ignore_ascii_case("application/octet-stream"));
    if !octets {
        return Err(ApiError {
            status: axum::http::StatusCode::UNSUPPORTED_MEDIA_TYPE,
            error: "unsupported_media_type",
            detail: "send the weights file as the body with Content-Type: application/octet-stream"
                .into(),
        });
    }
    let proxy = s.proxy.clone();
    let installed = tokio::task::spawn_blocking(move || proxy.install(&body))
        .await
        .map_err(ApiError::internal)?;
    match installed {
        Ok(path) => {
            tracing::info!("installed the sEH proxy weights as {}", path.display());
            s.execution
                .continue_unfinished(&s.store, &s.proxy)
                .await
                .map_err(ApiError::internal)?;
            Ok(Json(s.proxy.status()))
        }
        Err(e @ ProxyError::UnknownFile { .. }) => Err(ApiError::bad_request(e.to_string())),
        Err(e) => Err(ApiError::internal(e)),
    }
}
