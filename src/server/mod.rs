//! The REST service (axum on tokio): launch training runs and follow them live, sample from them,
//! run batch jobs, and a dashboard. State is passed explicitly in [`AppState`]; handlers are thin
//! over `storage` (the database) and `executor` (the threads that train and score).

mod compare;
mod error;
mod events;
mod execution;
mod executor;
mod export;
mod gallery;
mod jobs;
mod pages;
mod proxy;
mod run_cache;
mod run_data;
mod runs;
mod slots;
mod studies;
mod worker;

use std::future::IntoFuture;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::{header, HeaderValue, Method, StatusCode};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::Serialize;
use tokio::sync::{broadcast, Semaphore};
use tower_http::set_header::SetResponseHeaderLayer;
use utoipa::OpenApi;

pub use error::ApiError;
use error::{ApiQuery, NoQuery};
use execution::Execution;
pub use executor::{Capacity, WorkSettings};
use executor::{Executor, LeaseHolder};
pub use proxy::ProxyStatus;
use proxy::ProxyWeights;
use worker::Worker;
pub use worker::{work, WorkerConfig};

use crate::storage::{Database, Dialect, RunStatus, Store};

/// How the server runs (`fragflow serve`).
#[derive(Debug, Clone)]
pub struct ServeConfig {
    pub addr: SocketAddr,
    pub db: Database,
    pub data_dir: PathBuf,
    /// Training runs executing at once; the rest queue.
    pub max_concurrent_runs: usize,
    /// Score and evaluate jobs executing at once, on slots of their own.
    pub max_concurrent_jobs: usize,
    /// Runs queued or running at most (more are refused with 429).
    pub max_queued_runs: usize,
    /// libtorch's intra-op threads, process-wide (set once by `fragflow serve`; runs record it).
    pub threads: usize,
    /// Where runs, jobs and samples compute (`serve --device`).
    pub device: tch::Device,
    /// Required as `Authorization: Bearer` on mutating requests when set.
    pub token: Option<String>,
    /// The sEH proxy weights as found at start, or why none were.
    pub proxy: Result<PathBuf, String>,
    /// The original weights' path in the user's cache, where uploads are installed.
    pub proxy_cache: PathBuf,
    pub checkpoint_every: usize,
    /// Largest request body, bytes (a weights upload may be larger: `MAX_UPLOAD_BYTES`).
    pub max_body_bytes: usize,
    /// Whether this process executes runs and jobs (`serve --no-execute`: on PostgreSQL, workers do).
    pub execute: bool,
    /// How long a worker's claim on a run or job lasts without a heartbeat (PostgreSQL).
    pub lease: std::time::Duration,
    /// What one input molecule may cost (score jobs, depictions, the molecule view).
    pub input: crate::scoring::InputBounds,
}

/// How long a claim on a run or job lasts without a heartbeat, by default: long beside the
/// heartbeat (0.5 s) and a slow database write, short beside a run.
pub const DEFAULT_LEASE: std::time::Duration = std::time::Duration::from_secs(15);

/// Largest weights upload (the original file is 2.6 MB, its safetensors conversion 2.5 MB).
pub const MAX_UPLOAD_BYTES: usize = 16 << 20;
/// `POST /api/runs/{id}/sample` requests served at once (more get 429).
pub const MAX_CONCURRENT_SAMPLES: usize = 2;

/// The answer to a request that made something: `status` (201 made, 202 queued), `Location` its
/// URL and its JSON.
fn located<T: Serialize>(status: StatusCode, location: String, made: T) -> Response {
    (status, [(header::LOCATION, location)], Json(made)).into_response()
}

/// What every handler gets.
#[derive(Clone)]
pub struct AppState {
    pub store: Store,
    pub config: Arc<ServeConfig>,
    /// Where runs and jobs execute.
    execution: Execution,
    proxy: Arc<ProxyWeights>,
    /// Permits of the sample requests in flight.
    samplers: Arc<Semaphore>,
    /// Run ids with new events in the database.
    events: broadcast::Sender<i64>,
    /// Runs' parsed metrics, for the comparison.
    cache: Arc<run_cache::RunCache>,
    /// Becomes true when the server shuts down: every open event stream then ends at once.
    stopping: tokio::sync::watch::Receiver<bool>,
}

#[derive(OpenApi)]
#[openapi(
    info(
        title = "fragflow",
        description = "Fragment-based molecule generation: trajectory balance vs decoupled PCL-SQL, as a service. \
            Every error is a JSON `{error, detail}`. Mutating requests need `Authorization: Bearer <token>` \
            when the server has a token."
    ),
    paths(
        runs::create,
        runs::list,
        runs::get,
        runs::delete,
        runs::stop,
        runs::resume,
        runs::sample,
        run_data::modes,
        run_data::modes_csv,
        run_data::metrics,
        run_data::metrics_csv,
        run_data::molecules,
        run_data::molecules_csv,
        events::stream_events,
        events::stream_progress,
        jobs::create,
        jobs::list,
        jobs::get,
        jobs::results,
        jobs::cancel,
        jobs::delete,
        proxy::status,
        proxy::upload,
        studies::create,
        studies::list,
        studies::get,
        studies::report,
        compare::compare,
        compare::finals,
        gallery::modes,
        gallery::distributions,
        gallery::molecule,
        pages::depict,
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
        crate::storage::JobStatus,
        crate::train::Sample,
        crate::train::IterationMetrics,
        ProxyStatus,
        Health,
        events::StreamEvent,
        run_data::Order,
        jobs::Format,
        studies::StudyRequest,
        studies::StudyView,
        studies::StudySummary,
        crate::storage::StudyRow,
        compare::Comparison,
        compare::GroupRuns,
        compare::Chart,
        compare::GroupCurve,
        compare::BandColumns,
        compare::RunLine,
        compare::RunLatest,
        crate::study::report::GroupFinals,
        crate::study::report::Column,
        crate::study::report::XAxis,
        gallery::GroupModes,
        gallery::GalleryMode,
        gallery::GroupDistributions,
        gallery::MoleculeDetail,
        gallery::FoundBy,
        gallery::TreeFragment
    ))
)]
struct ApiDoc;

/// The router over a state (the integration tests serve it on a random port).
pub fn router(state: AppState) -> Router {
    let limit = state.config.max_body_bytes;
    Router::new()
        .route("/", get(pages::dashboard))
        .route("/assets/{file}", get(pages::asset))
        .route("/api/docs", get(pages::docs))
        .route("/api/health", get(health))
        .route("/api/openapi.json", get(openapi))
        .route("/api/depict", get(pages::depict))
        .route(
            "/api/proxy",
            get(proxy::status)
                .post(proxy::upload)
                .layer(DefaultBodyLimit::max(MAX_UPLOAD_BYTES)),
        )
        .route("/api/runs", post(runs::create).get(runs::list))
        .route("/api/runs/{id}", get(runs::get).delete(runs::delete))
        .route("/api/runs/{id}/stop", post(runs::stop))
        .route("/api/runs/{id}/resume", post(runs::resume))
        .route("/api/runs/{id}/sample", post(runs::sample))
        .route("/api/runs/{id}/events", get(events::stream_events))
        .route("/api/events", get(events::stream_progress))
        .route("/api/runs/{id}/modes", get(run_data::modes))
        .route("/api/runs/{id}/modes.csv", get(run_data::modes_csv))
        .route("/api/runs/{id}/metrics", get(run_data::metrics))
        .route("/api/runs/{id}/metrics.csv", get(run_data::metrics_csv))
        .route("/api/runs/{id}/molecules", get(run_data::molecules))
        .route("/api/runs/{id}/molecules.csv", get(run_data::molecules_csv))
        .route("/api/studies", post(studies::create).get(studies::list))
        .route("/api/studies/{id}", get(studies::get))
        .route("/api/studies/{id}/report.tar.gz", get(studies::report))
        .route("/api/compare", get(compare::compare))
        .route("/api/compare/finals", get(compare::finals))
        .route("/api/compare/modes", get(gallery::modes))
        .route("/api/compare/distributions", get(gallery::distributions))
        .route("/api/molecule", get(gallery::molecule))
        .route("/api/jobs", post(jobs::create).get(jobs::list))
        .route("/api/jobs/{id}", get(jobs::get).delete(jobs::delete))
        .route("/api/jobs/{id}/cancel", post(jobs::cancel))
        .route("/api/jobs/{id}/results", get(jobs::results))
        .fallback(|| async { ApiError::not_found("no such endpoint") })
        .method_not_allowed_fallback(|| async { ApiError::method_not_allowed() })
        .layer(middleware::from_fn_with_state(state.clone(), authorize))
        .layer(DefaultBodyLimit::max(limit))
        .layer(SetResponseHeaderLayer::if_not_present(
            header::X_CONTENT_TYPE_OPTIONS,
            HeaderValue::from_static("nosniff"),
        ))
        .layer(SetResponseHeaderLayer::if_not_present(
            header::REFERRER_POLICY,
            HeaderValue::from_static("no-referrer"),
        ))
        .with_state(state)
}

impl AppState {
    /// Whether queued work can execute: with this process executing, its proxy weights must be
    /// installed (503 with the fix otherwise); with `--no-execute` the workers bring their own.
    fn can_execute(&self) -> Result<(), ApiError> {
        if self.config.execute {
            self.proxy.path()?;
        }
        Ok(())
    }
}

/// The token of an `Authorization` header: the `Bearer` scheme, in any case (RFC 9110 §11.1).
fn bearer(value: &str) -> Option<&str> {
    let (scheme, token) = value.trim().split_once(' ')?;
    scheme
        .eq_ignore_ascii_case("bearer")
        .then(|| token.trim_start())
}

/// Mutating requests need the bearer token when the server has one.
async fn authorize(State(s): State<AppState>, req: Request, next: Next) -> Response {
    let mutating = !matches!(*req.method(), Method::GET | Method::HEAD | Method::OPTIONS);
    if let (true, Some(token)) = (mutating, &s.config.token) {
        let given = req
            .headers()
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(bearer);
        if given != Some(token.as_str()) {
            // Read the body first (within the upload limit): a client still sending it would
            // otherwise see the connection close instead of the 401.
            let _ = axum::body::to_bytes(req.into_body(), MAX_UPLOAD_BYTES).await;
            return ApiError::unauthorized().into_response();
        }
    }
    next.run(req).await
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
async fn health(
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

async fn openapi(ApiQuery(_no_query): ApiQuery<NoQuery>) -> Json<utoipa::openapi::OpenApi> {
    Json(ApiDoc::openapi())
}

/// Continues what is unfinished: deletes the runs whose deletion a previous process left undone
/// (and that no worker holds); on its own (SQLite) database, relaunches queued, running (a crash)
/// and interrupted runs and queued and running jobs (workers claim those on PostgreSQL). Without
/// proxy weights nothing can run; they wait, and this runs again when weights are installed.
async fn continue_unfinished(s: &AppState) -> Result<(), ApiError> {
    for (id, dir) in s.store.runs_to_delete().await? {
        if !s.execution.holds(id).await? {
            tracing::info!("deleting run {id}, as asked before the last stop");
            executor::delete_run(&s.store, id, &dir)
                .await
                .map_err(ApiError::internal)?;
        }
    }
    let Execution::Local(executor) = &s.execution else {
        return Ok(());
    };
    if s.proxy.path().is_err() {
        tracing::warn!("no sEH proxy weights: unfinished runs and jobs wait for them");
        return Ok(());
    }
    for run in s.store.runs().await? {
        let unfinished = matches!(
            run.status,
            RunStatus::Queued | RunStatus::Running | RunStatus::Interrupted
        );
        if unfinished && !executor.is_active(run.id) {
            tracing::info!("continuing run {} from step {}", run.id, run.step);
            executor.launch(run);
        }
    }
    for job in s.store.unfinished_jobs().await? {
        if !executor.is_job_active(job.id) {
            tracing::info!("continuing job {} ({}/{})", job.id, job.done, job.total);
            executor.launch_job(job);
        }
    }
    Ok(())
}

/// Opens the database, continues what a previous process left unfinished, and serves until SIGINT
/// or SIGTERM; then every run checkpoints and is marked `interrupted`.
pub async fn serve(config: ServeConfig, ready: impl FnOnce(SocketAddr)) -> anyhow::Result<()> {
    use anyhow::Context;
    std::fs::create_dir_all(&config.data_dir)
        .with_context(|| format!("creating {}", config.data_dir.display()))?;
    let store = Store::connect(&config.db)
        .await
        .with_context(|| format!("opening the database {}", config.db))?;
    let (events, _) = broadcast::channel(1024);
    let proxy = Arc::new(ProxyWeights::new(
        config.proxy.clone(),
        config.proxy_cache.clone(),
    ));
    if let ProxyStatus::Missing { reason, fix } = proxy.status() {
        tracing::warn!("serving without the sEH proxy weights ({reason}); {fix}");
    }
    let capacity = Capacity {
        runs: config.max_concurrent_runs,
        jobs: config.max_concurrent_jobs,
    };
    let shared = store.dialect() == Dialect::Postgres;
    anyhow::ensure!(
        config.execute || shared,
        "--no-execute needs a database shared with workers (--db postgres://...): on SQLite this \
         process is the one that executes"
    );
    let holder = shared.then(|| LeaseHolder {
        owner: worker::lease_owner(),
        runs_dir: config.data_dir.join("runs"),
    });
    let executor = config.execute.then(|| {
        Executor::new(
            store.clone(),
            capacity,
            proxy.clone(),
            config.device,
            WorkSettings {
                checkpoint_every: config.checkpoint_every,
                input: config.input,
            },
            events.clone(),
            holder.clone(),
        )
    });
    let execution = match (holder, &executor) {
        (None, Some(executor)) => Execution::Local(executor.clone()),
        (Some(holder), executor) => Execution::Fleet {
            store: store.clone(),
            local: executor.as_ref().map(|executor| {
                Worker::new(
                    store.clone(),
                    executor.clone(),
                    holder.owner,
                    capacity,
                    config.lease,
                    proxy.clone(),
                )
            }),
        },
        (None, None) => unreachable!("--no-execute is refused on SQLite above"),
    };
    forward_notifications(&store, events.clone()).await?;
    let (stopping, stopped) = tokio::sync::watch::channel(false);
    let listener = tokio::net::TcpListener::bind(config.addr)
        .await
        .with_context(|| format!("binding {}", config.addr))?;
    let addr = listener.local_addr()?;
    let state = AppState {
        store,
        config: Arc::new(config),
        execution: execution.clone(),
        proxy,
        samplers: Arc::new(Semaphore::new(MAX_CONCURRENT_SAMPLES)),
        events,
        cache: Arc::default(),
        stopping: stopped.clone(),
    };
    if let Execution::Local(_) = &state.execution {
        // On its own database only this process executes, and it has started nothing yet: what
        // is stored `running` was cut off when the last one was killed. It waits in the queue
        // (for a slot, or for the weights) instead of claiming to run.
        requeue_orphans(&state.store).await?;
    }
    continue_unfinished(&state)
        .await
        .map_err(|e| anyhow::anyhow!("continuing unfinished work: {}", e.detail))?;
    let worker = match &execution {
        Execution::Fleet {
            local: Some(worker),
            ..
        } => {
            let mut stopped = stopped.clone();
            Some(tokio::spawn(worker.clone().run(async move {
                let _ = stopped.wait_for(|&s| s).await;
            })))
        }
        _ => None,
    };
    ready(addr);
    let mut http_stopped = stopped.clone();
    let mut http = tokio::spawn(
        axum::serve(listener, router(state))
            .with_graceful_shutdown(async move {
                let _ = http_stopped.wait_for(|&s| s).await;
            })
            .into_future(),
    );
    tokio::select! {
        served = &mut http => return Ok(served??),
        _ = shutdown_signal() => {}
    }
    // Streams end now (each with a `shutdown` event), whatever clients hold them open; the runs
    // checkpoint and are marked `interrupted` meanwhile.
    tracing::info!("shutting down: ending the event streams, checkpointing the runs");
    let _ = stopping.send(true);
    match (worker, executor) {
        (Some(worker), _) => worker.await?,
        (None, Some(executor)) => tokio::task::spawn_blocking(move || executor.shutdown()).await?,
        (None, None) => {}
    }
    // Requests still in flight get a bounded time to finish; a client that holds on longer is cut.
    if tokio::time::timeout(HTTP_DRAIN, http).await.is_err() {
        tracing::warn!(
            "requests still open {} s after the runs stopped; exiting without them",
            HTTP_DRAIN.as_secs()
        );
    }
    Ok(())
}

/// How long requests in flight may take to finish once a shutdown has stopped the work.
const HTTP_DRAIN: std::time::Duration = std::time::Duration::from_secs(5);

/// Puts back in the queue what is stored as running but executed by nothing (see
/// [`Store::requeue_orphaned_work`]), saying so in the log.
pub(crate) async fn requeue_orphans(store: &Store) -> Result<(), crate::storage::StorageError> {
    let (runs, jobs) = store.requeue_orphaned_work().await?;
    for (run, step) in runs {
        tracing::info!("run {run} was cut off at step {step}; queued again");
    }
    for job in jobs {
        tracing::info!("job {job} was cut off; queued again");
    }
    Ok(())
}

/// Wakes this process's streams when any process writes events (PostgreSQL's NOTIFY, sent in the
/// writing transaction; nothing to do on SQLite); the streams also poll, so a lost notification
/// only delays them.
async fn forward_notifications(
    store: &Store,
    events: broadcast::Sender<i64>,
) -> anyhow::Result<()> {
    use anyhow::Context;
    let Some(mut listener) = store
        .event_listener()
        .await
        .context("listening for the database's notifications")?
    else {
        return Ok(());
    };
    tokio::spawn(async move {
        loop {
            match listener.recv().await {
                Ok(note) => {
                    if let Ok(run) = note.payload().parse() {
                        let _ = events.send(run);
                    }
                }
                // The listener reconnects by itself on its next recv.
                Err(e) => {
                    tracing::warn!("database notifications: {e}");
                    tokio::time::sleep(std::time::Duration::from_secs(1)).await;
                }
            }
        }
    });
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
