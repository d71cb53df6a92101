//! `/api/health`: whether the service answers, and what it can do.

use axum::extract::State;
use axum::routing::get;
use axum::{Json, Router};
use serde::Serialize;

use super::error::{self, ApiError, ApiQuery, NoQuery};
use super::state::AppState;
use crate::execution::ProxyStatus;

/// `GET /api/health`.
pub fn router() -> Router<AppState> {
    Router::new().route("/api/health", get(health))
}

/// `/api/health`: the service answers; how many runs it holds; whether it can score.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct Health {
    /// Always `ok` when the service answers.
    pub status: String,
    pub version: String,
    pub runs: i64,
    /// Where runs, jobs and samples compute: `cpu`, or `cuda:N` (`serve --device`).
    pub device: String,
    /// The sEH proxy weights: ready, or missing with the reason and the fix.
    pub proxy: ProxyStatus,
    /// Whether this process executes runs and jobs (false with `serve --no-execute`: the fleet's
    /// workers do, with their own weights; this process still needs weights to sample).
    pub executes: bool,
}

#[utoipa::path(get, path = "/api/health", tag = "service",
    responses(
        (status = 200, body = Health, description = "The service is up (see `proxy` for whether it can score)"),
        (status = 400, body = error::ErrorBody, description = "Unknown parameter")))]
pub async fn health(
    State(s): State<AppState>,
    ApiQuery(_no_query): ApiQuery<NoQuery>,
) -> Result<Json<Health>, ApiError> {
    Ok(Json(Health {
        status: "ok".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        runs: s.store.count_runs(&Default::default()).await?,
        device: crate::device::device_name(s.config.device),
        proxy: s.proxy.status(),
        executes: s.config.execute,
    }))
}
