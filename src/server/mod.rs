//! The REST service (axum on tokio): launch training runs and follow them live, sample from them,
//! run batch jobs, and a dashboard. State is passed explicitly in [`AppState`]; handlers are thin
//! over `storage` (the database) and `executor` (the threads that train and score).

mod error;
mod events;
mod executor;
mod jobs;
mod runs;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::{header, Method};
use axum::middleware::{self, Next};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::Deserialize;
use tokio::sync::broadcast;
use utoipa::OpenApi;

pub use error::ApiError;
use error::ApiQuery;
use executor::Executor;

use crate::storage::{RunStatus, Store};

/// How the server runs (`fragflow serve`).
#[derive(Debug, Clone)]
pub struct ServeConfig {
    pub addr: SocketAddr,
    pub db: PathBuf,
    pub data_dir: PathBuf,
    /// Runs and jobs executing at once; the rest queue.
    pub max_concurrent_runs: usize,
    /// Runs queued or running at most (more are refused with 429).
    pub max_queued_runs: usize,
    /// Required as `Authorization: Bearer` on mutating requests when set.
    pub token: Option<String>,
    /// The sEH proxy weights (resolved by the caller).
    pub proxy: PathBuf,
    pub checkpoint_every: usize,
    /// Largest request body, bytes.
    pub max_body_bytes: usize,
}

/// What every handler gets.
#[derive(Clone)]
pub struct AppState {
    pub store: Store,
    pub config: Arc<ServeConfig>,
    executor: Arc<Executor>,
    /// Run ids with new events in the database.
    events: broadcast::Sender<i64>,
}

#[derive(OpenApi)]
#[openapi(
    info(
        title = "fragflow",
        description = "Fragment-based molecule generation: trajectory balance vs decoupled PCL-SQL, as a service."
    ),
    paths(
        runs::create,
        runs::list,
        runs::get,
        runs::stop,
        runs::resume,
        runs::sample,
        runs::modes,
        runs::metrics,
        runs::molecules,
        runs::molecules_csv,
        events::stream_events,
        jobs::create,
        jobs::get,
        jobs::results,
        health
    ),
    components(schemas(
        error::ErrorBody,
        runs::RunRequest,
        runs::ResumeRequest,
        runs::SampleRequest,
        jobs::JobRequest,
        crate::storage::RunRow,
        crate::storage::RunStatus,
        crate::storage::MoleculeRow,
        crate::storage::ModeRow,
        crate::storage::JobRow,
        crate::storage::JobStatus
    ))
)]
struct ApiDoc;

/// The router over a state (the integration tests serve it on a random port).
pub fn router(state: AppState) -> Router {
    let limit = state.config.max_body_bytes;
    Router::new()
        .route("/", get(dashboard))
        .route("/api/health", get(health))
        .route("/api/openapi.json", get(openapi))
        .route("/api/docs", get(docs))
        .route("/api/depict", get(depict))
        .route("/api/runs", post(runs::create).get(runs::list))
        .route("/api/runs/{id}", get(runs::get))
        .route("/api/runs/{id}/stop", post(runs::stop))
        .route("/api/runs/{id}/resume", post(runs::resume))
        .route("/api/runs/{id}/sample", post(runs::sample))
        .route("/api/runs/{id}/events", get(events::stream_events))
        .route("/api/runs/{id}/modes", get(runs::modes))
        .route("/api/runs/{id}/metrics", get(runs::metrics))
        .route("/api/runs/{id}/molecules", get(runs::molecules))
        .route("/api/runs/{id}/molecules.csv", get(runs::molecules_csv))
        .route("/api/jobs", post(jobs::create))
        .route("/api/jobs/{id}", get(jobs::get))
        .route("/api/jobs/{id}/results", get(jobs::results))
        .fallback(|| async { ApiError::not_found("no such endpoint") })
        .layer(middleware::from_fn_with_state(state.clone(), authorize))
        .layer(DefaultBodyLimit::max(limit))
        .with_state(state)
}

/// Mutating requests need the bearer token when the server has one.
async fn authorize(State(s): State<AppState>, req: Request, next: Next) -> Response {
    let mutating = !matches!(*req.method(), Method::GET | Method::HEAD | Method::OPTIONS);
    if let (true, Some(token)) = (mutating, &s.config.token) {
        let given = req
            .headers()
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "));
        if given != Some(token.as_str()) {
            return ApiError::unauthorized().into_response();
        }
    }
    next.run(req).await
}

#[utoipa::path(get, path = "/api/health", responses((status = 200, body = Object)))]
async fn health(State(s): State<AppState>) -> Result<Json<serde_json::Value>, ApiError> {
    let runs = s.store.runs().await?.len();
    Ok(Json(serde_json::json!({
        "status": "ok",
        "version": env!("CARGO_PKG_VERSION"),
        "runs": runs,
    })))
}

async fn openapi() -> Json<utoipa::openapi::OpenApi> {
    Json(ApiDoc::openapi())
}

async fn docs() -> Html<&'static str> {
    Html(include_str!("../../assets/docs.html"))
}

async fn dashboard() -> Html<&'static str> {
    Html(include_str!("../../assets/dashboard.html"))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct DepictQuery {
    smiles: String,
}

/// An RDKit SVG depiction of a molecule.
async fn depict(ApiQuery(q): ApiQuery<DepictQuery>) -> Result<Response, ApiError> {
    if q.smiles.len() > 1000 {
        return Err(ApiError::bad_request("SMILES longer than 1000 characters"));
    }
    let svg = tokio::task::spawn_blocking(move || {
        crate::chem::Molecule::from_smiles(&q.smiles).map(|m| m.to_svg(240, 180))
    })
    .await
    .map_err(ApiError::internal)?
    .map_err(|e| ApiError::bad_request(e.to_string()))?;
    Ok(([(header::CONTENT_TYPE, "image/svg+xml")], svg).into_response())
}

/// Opens the database, continues what a previous process left unfinished, and serves until SIGINT
/// or SIGTERM; then every run checkpoints and is marked `interrupted`.
pub async fn serve(config: ServeConfig, ready: impl FnOnce(SocketAddr)) -> anyhow::Result<()> {
    use anyhow::Context;
    std::fs::create_dir_all(&config.data_dir)
        .with_context(|| format!("creating {}", config.data_dir.display()))?;
    if let Some(parent) = config.db.parent() {
        std::fs::create_dir_all(parent).ok();
    }
    let store = Store::open(&config.db)
        .await
        .with_context(|| format!("opening the database {}", config.db.display()))?;
    let (events, _) = broadcast::channel(1024);
    let executor = Executor::new(
        store.clone(),
        config.max_concurrent_runs,
        config.proxy.clone(),
        config.checkpoint_every,
        events.clone(),
    );
    for run in store.runs().await? {
        if matches!(
            run.status,
            RunStatus::Queued | RunStatus::Running | RunStatus::Interrupted
        ) {
            tracing::info!("continuing run {} from step {}", run.id, run.step);
            executor.launch(run);
        }
    }
    for job in store.unfinished_jobs().await? {
        tracing::info!("continuing job {} ({}/{})", job.id, job.done, job.total);
        executor.launch_job(job, config.data_dir.clone());
    }
    let listener = tokio::net::TcpListener::bind(config.addr)
        .await
        .with_context(|| format!("binding {}", config.addr))?;
    let addr = listener.local_addr()?;
    let state = AppState {
        store,
        config: Arc::new(config),
        executor: executor.clone(),
        events,
    };
    ready(addr);
    axum::serve(listener, router(state))
        .with_graceful_shutdown(shutdown_signal())
        .await?;
    tracing::info!("shutting down: checkpointing the runs");
    tokio::task::spawn_blocking(move || executor.shutdown()).await?;
    Ok(())
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
}
