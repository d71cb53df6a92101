//! `fragflow serve`: the database, the execution and the HTTP server wired together, and the order
//! in which they stop.

use std::future::IntoFuture;
use std::net::SocketAddr;
use std::sync::Arc;

use tokio::sync::{broadcast, Semaphore};

use super::config::{ServeConfig, MAX_CONCURRENT_SAMPLES};
use super::router::router;
use super::state::AppState;
use crate::execution::{
    lease_owner, requeue_orphans, shutdown_signal, Capacity, Execution, Executor, LeaseHolder,
    ProxyStatus, ProxyWeights, WorkSettings, Worker,
};
use crate::storage::{Dialect, Store};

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
        owner: lease_owner(),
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
    state
        .execution
        .continue_unfinished(&state.store, &state.proxy)
        .await
        .context("continuing unfinished work")?;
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
