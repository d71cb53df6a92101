//! The sEH proxy weights the service scores with, and `/api/proxy`: the service starts without them
//! (a machine that cannot reach the published file), says so in `/api/health` and on the dashboard,
//! answers 503 to what needs them, and takes them by upload without a restart.

use std::path::PathBuf;
use std::sync::RwLock;

use axum::extract::State;
use axum::Json;
use serde::Serialize;

use super::error::{ApiError, ErrorBody, RawBody};
use super::AppState;
use crate::models::{install_weights, ProxyError};

/// Where the weights stand, as anyone may see it: the file's name, never where on the server's
/// disk it is (`/api/health` and `GET /api/proxy` need no token).
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
#[serde(tag = "status", rename_all = "lowercase")]
pub enum ProxyStatus {
    /// Found (given, cached, downloaded or installed): the weights file's name.
    Ready { file: String },
    /// Not found: why, and what an operator can do.
    Missing { reason: String, fix: String },
}

/// What an operator can do about missing weights, in every message that reports them.
pub const FIX: &str = "upload the original best_params.pkl.gz (or bengio2021flow_proxy.safetensors) \
    with `POST /api/proxy` (Content-Type: application/octet-stream), or run `fragflow proxy install \
    FILE` and upload or restart, or restart with --proxy PATH";

/// The weights' state, shared by the handlers and the executor.
#[derive(Debug)]
pub struct ProxyWeights {
    /// The weights' path, or why there are none.
    state: RwLock<Result<PathBuf, String>>,
    /// The original's path in the cache (`locate_weights`' cache); installs go beside it.
    cache: PathBuf,
}

impl ProxyWeights {
    /// `found` is the outcome of looking for the weights at start.
    pub fn new(found: Result<PathBuf, String>, cache: PathBuf) -> Self {
        ProxyWeights {
            state: RwLock::new(found),
            cache,
        }
    }

    pub fn status(&self) -> ProxyStatus {
        match &*self.state.read().expect("not poisoned") {
            Ok(path) => ProxyStatus::Ready {
                file: path
                    .file_name()
                    .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
            },
            Err(reason) => ProxyStatus::Missing {
                reason: reason.clone(),
                fix: FIX.into(),
            },
        }
    }

    /// The weights file, or why there is none (a 503 naming the fix).
    pub fn path(&self) -> Result<PathBuf, ApiError> {
        match &*self.state.read().expect("not poisoned") {
            Ok(path) => Ok(path.clone()),
            Err(reason) => Err(ApiError::unavailable(
                "proxy_missing",
                format!("the sEH proxy weights are not installed ({reason}); {FIX}"),
            )),
        }
    }

    /// Checks and installs uploaded weights into the cache, and uses them from now on.
    pub fn install(&self, bytes: &[u8]) -> Result<PathBuf, ProxyError> {
        let installed = install_weights(bytes, &self.cache)?;
        let path = installed.path().to_owned();
        *self.state.write().expect("not poisoned") = Ok(path.clone());
        Ok(path)
    }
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
            super::continue_unfinished(&s).await?;
            Ok(Json(s.proxy.status()))
        }
        Err(e @ ProxyError::UnknownFile { .. }) => Err(ApiError::bad_request(e.to_string())),
        Err(e) => Err(ApiError::internal(e)),
    }
}
