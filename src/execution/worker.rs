//! A worker: a process (`fragflow worker`, or `fragflow serve` on PostgreSQL) that executes the
//! runs and jobs of a shared database. Every tick it renews its leases (the heartbeat), passes on
//! what was asked of its runs meanwhile (a stop, a deletion), and claims queued or abandoned work
//! for its free slots. A worker that dies stops renewing; once its leases run out another claims
//! its runs and continues them from their last checkpoint on the shared data directory (the
//! iterations redone insert nothing twice: the database's unique keys).

use std::collections::HashSet;
use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::Notify;

use super::executor::{Capacity, Executor, WorkSettings};
use super::orphans::requeue_orphans;
use super::shutdown::shutdown_signal;
use super::weights::ProxyWeights;
use crate::storage::{StorageError, Store};

/// How often a worker looks for work when nothing wakes it (and renews its leases).
const TICK: Duration = Duration::from_millis(500);

pub struct Worker {
    store: Store,
    executor: Arc<Executor>,
    owner: String,
    capacity: Capacity,
    lease: Duration,
    /// Nothing is claimed while the sEH proxy weights are missing (the work waits for them).
    proxy: Arc<ProxyWeights>,
    wake: Notify,
}

impl Worker {
    /// A worker executing on `executor` (made with the same `owner` as its lease holder).
    pub fn new(
        store: Store,
        executor: Arc<Executor>,
        owner: String,
        capacity: Capacity,
        lease: Duration,
        proxy: Arc<ProxyWeights>,
    ) -> Arc<Self> {
        Arc::new(Worker {
            store,
            executor,
            owner,
            capacity,
            lease,
            proxy,
            wake: Notify::new(),
        })
    }

    pub fn executor(&self) -> &Arc<Executor> {
        &self.executor
    }

    /// Looks for work now (something was queued in this process).
    pub fn wake(&self) {
        self.wake.notify_one();
    }

    /// Works until `shutdown` resolves; then every run checkpoints and is marked `interrupted`, and
    /// its lease is given back, so that another worker continues it at once.
    pub async fn run(self: Arc<Self>, shutdown: impl Future<Output = ()>) {
        tracing::info!(
            "worker {}: {} run slots, {} job slots, leases of {} s",
            self.owner,
            self.capacity.runs,
            self.capacity.jobs,
            self.lease.as_secs_f64()
        );
        tokio::pin!(shutdown);
        loop {
            // A database that cannot be reached: keep trying (our leases run out meanwhile, and
            // the runs stop as soon as the database says another process took them).
            if let Err(e) = self.tick().await {
                tracing::error!("worker {}: {e}", self.owner);
            }
            tokio::select! {
                _ = &mut shutdown => break,
                _ = self.wake.notified() => {}
                _ = tokio::time::sleep(TICK) => {}
            }
        }
        tracing::info!("worker {}: shutting down", self.owner);
        let executor = self.executor.clone();
        if tokio::task::spawn_blocking(move || executor.shutdown())
            .await
            .is_err()
        {
            tracing::error!("worker {}: the shutdown panicked", self.owner);
        }
    }

    async fn tick(&self) -> Result<(), StorageError> {
        let lease_ms = self.lease.as_millis() as i64;
        let (runs, jobs) = self.store.renew_leases(&self.owner, lease_ms).await?;
        let held: HashSet<i64> = runs.iter().map(|r| r.id).collect();
        for id in self.executor.active_run_ids() {
            if !held.contains(&id) {
                self.executor.lose_run(id);
            }
        }
        for run in &runs {
            if !self.executor.is_active(run.id) {
                // Its thread ended but could not give the lease back.
                self.store.release_run(run.id, &self.owner).await?;
            } else if run.deleting {
                self.executor.delete_when_stopped(run.id);
            } else if run.stop_requested {
                self.executor.stop(run.id);
            }
        }
        let held_jobs: HashSet<i64> = jobs.iter().copied().collect();
        for id in self.executor.active_job_ids() {
            if !held_jobs.contains(&id) {
                self.executor.lose_job(id);
            }
        }
        for &job in &jobs {
            if !self.executor.is_job_active(job) {
                self.store.release_job(job, &self.owner).await?;
            }
        }
        // Whoever ticks first puts back what a killed process left running.
        requeue_orphans(&self.store).await?;
        if self.proxy.path().is_err() {
            return Ok(());
        }
        while self.executor.active_runs() < self.capacity.runs {
            let Some(run) = self.store.claim_run(&self.owner, lease_ms).await? else {
                break;
            };
            tracing::info!(
                "worker {}: run {} from step {}",
                self.owner,
                run.id,
                run.step
            );
            self.executor.launch(run);
        }
        while self.executor.active_job_ids().len() < self.capacity.jobs {
            let Some(job) = self.store.claim_job(&self.owner, lease_ms).await? else {
                break;
            };
            tracing::info!(
                "worker {}: job {} ({}/{})",
                self.owner,
                job.id,
                job.done,
                job.total
            );
            self.executor.launch_job(job);
        }
        Ok(())
    }
}

/// A name for this process's leases: host, process id and a random part (a restarted process on
/// the same host never inherits a dead one's leases).
pub fn lease_owner() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_owned())
        .unwrap_or_else(|_| "host".to_owned());
    let random: u32 = rand::random();
    format!("{host}:{}:{random:08x}", std::process::id())
}

/// How a `fragflow worker` process runs.
#[derive(Debug, Clone)]
pub struct WorkerConfig {
    /// The shared database (PostgreSQL).
    pub db: crate::storage::Database,
    /// The shared data directory (its `runs/` holds every run's checkpoints).
    pub data_dir: std::path::PathBuf,
    pub capacity: Capacity,
    pub device: tch::Device,
    /// The sEH proxy weights.
    pub proxy: std::path::PathBuf,
    pub work: WorkSettings,
    pub lease: Duration,
}

/// `fragflow worker`: executes the shared database's runs and jobs until SIGINT or SIGTERM, then
/// checkpoints its runs, marks them `interrupted` and gives their leases back (another worker
/// continues them at once).
pub async fn work(config: WorkerConfig) -> anyhow::Result<()> {
    use anyhow::Context;
    let store = Store::connect(&config.db)
        .await
        .with_context(|| format!("opening the database {}", config.db))?;
    anyhow::ensure!(
        store.dialect() == crate::storage::Dialect::Postgres,
        "a worker needs the database it shares with the API server and other workers: \
         --db postgres://... (on SQLite, `fragflow serve` executes its runs itself)"
    );
    std::fs::create_dir_all(config.data_dir.join("runs"))
        .with_context(|| format!("creating {}", config.data_dir.display()))?;
    let proxy = Arc::new(ProxyWeights::new(Ok(config.proxy.clone()), config.proxy));
    let holder = super::executor::LeaseHolder {
        owner: lease_owner(),
        runs_dir: config.data_dir.join("runs"),
    };
    // Nobody streams from a worker: its announcements go nowhere (the API servers hear of its
    // writes from the database).
    let (events, _) = tokio::sync::broadcast::channel(16);
    let executor = Executor::new(
        store.clone(),
        config.capacity,
        proxy.clone(),
        config.device,
        config.work,
        events,
        Some(holder.clone()),
    );
    let worker = Worker::new(
        store,
        executor,
        holder.owner,
        config.capacity,
        config.lease,
        proxy,
    );
    eprintln!("fragflow worker {} is working", worker.owner);
    worker.run(shutdown_signal()).await;
    Ok(())
}
