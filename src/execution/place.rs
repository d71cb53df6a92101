//! Where the service's runs and jobs execute, as the handlers see it: in this process, the only
//! one on its SQLite database; or by the workers sharing a PostgreSQL database (this process among
//! them unless it serves with `--no-execute`), which claim what the handlers queue.

use std::sync::Arc;

use super::executor::{delete_run, Executor};
use super::weights::ProxyWeights;
use super::worker::Worker;
use crate::storage::{JobSpec, RunRow, RunStatus, StorageError, Store};

#[derive(Clone)]
pub enum Execution {
    /// This process executes everything it queues, on its executor.
    Local(Arc<Executor>),
    /// Workers claim queued work from the database; `local` is this process's own worker, if any.
    Fleet {
        store: Store,
        local: Option<Arc<Worker>>,
    },
}

type Result<T> = std::result::Result<T, StorageError>;

impl Execution {
    /// Starts a queued run (or has a worker claim it).
    pub fn launch(&self, run: RunRow) {
        match self {
            Execution::Local(executor) => executor.launch(run),
            Execution::Fleet { local, .. } => {
                if let Some(worker) = local {
                    worker.wake();
                }
            }
        }
    }

    /// Starts a queued job (or has a worker claim it).
    pub fn launch_job(&self, job: crate::storage::JobRow) {
        match self {
            Execution::Local(executor) => executor.launch_job(job),
            Execution::Fleet { local, .. } => {
                if let Some(worker) = local {
                    worker.wake();
                }
            }
        }
    }

    /// Whether a thread holds the run: this process's, or on the fleet a live lease's.
    pub async fn holds(&self, run: i64) -> Result<bool> {
        match self {
            Execution::Local(executor) => Ok(executor.is_active(run)),
            Execution::Fleet { store, local } => {
                Ok(local.as_ref().is_some_and(|w| w.executor().is_active(run))
                    || store.run_is_leased(run).await?)
            }
        }
    }

    /// Whether the run is queued or running.
    pub fn is_active(&self, run: &RunRow) -> bool {
        match self {
            Execution::Local(executor) => executor.is_active(run.id),
            Execution::Fleet { .. } => matches!(run.status, RunStatus::Queued | RunStatus::Running),
        }
    }

    /// Asks a queued or running run to stop; false if it is neither. On the fleet a run no worker
    /// holds stops at once; a held one at its worker's next heartbeat (at once if it is ours).
    pub async fn stop(&self, run: &RunRow) -> Result<bool> {
        match self {
            Execution::Local(executor) => Ok(executor.stop(run.id)),
            Execution::Fleet { store, local } => {
                if !self.is_active(run) {
                    return Ok(false);
                }
                store.set_stop_requested(run.id, true).await?;
                if !store.stop_unleased_run(run.id).await? {
                    if let Some(worker) = local {
                        worker.executor().stop(run.id);
                    }
                }
                Ok(true)
            }
        }
    }

    /// For a run marked `deleting`: true if a thread (here or on a worker) holds it and deletes
    /// it when it stops; false if nothing does, and the caller deletes it.
    pub async fn delete_when_stopped(&self, run: i64) -> Result<bool> {
        match self {
            Execution::Local(executor) => Ok(executor.delete_when_stopped(run)),
            Execution::Fleet { store, local } => {
                if let Some(worker) = local {
                    if worker.executor().delete_when_stopped(run) {
                        return Ok(true);
                    }
                }
                store.run_is_leased(run).await
            }
        }
    }

    /// Cancels a queued or running job; false if it is neither. Its status is stored first; a
    /// thread of this process that executes it stops before its next item, a worker elsewhere
    /// before its next chunk of 64. Its results so far are kept.
    pub async fn cancel_job(&self, job: i64) -> Result<bool> {
        let (store, executor) = match self {
            Execution::Local(executor) => (executor.store(), Some(executor)),
            Execution::Fleet { store, local } => (store, local.as_ref().map(|w| w.executor())),
        };
        if !store.cancel_job(job).await? {
            return Ok(false);
        }
        if let Some(executor) = executor {
            executor.cancel_job(job);
        }
        Ok(true)
    }

    /// Whether an evaluate job queued or running samples from `run`.
    pub async fn evaluating(&self, run: i64) -> Result<bool> {
        match self {
            Execution::Local(executor) => Ok(executor.evaluating(run)),
            Execution::Fleet { store, .. } => Ok(store
                .unfinished_jobs()
                .await?
                .iter()
                .any(|j| matches!(j.input, JobSpec::Evaluate { run: r, .. } if r == run))),
        }
    }
}

impl Execution {
    /// Continues what is unfinished: deletes the runs whose deletion a previous process left undone
    /// (and that no worker holds); on its own (SQLite) database, relaunches queued, running (a crash)
    /// and interrupted runs and queued and running jobs (workers claim those on PostgreSQL). Without
    /// proxy weights nothing can run; they wait, and this runs again when weights are installed.
    pub async fn continue_unfinished(
        &self,
        store: &Store,
        proxy: &ProxyWeights,
    ) -> anyhow::Result<()> {
        for (id, dir) in store.runs_to_delete().await? {
            if !self.holds(id).await? {
                tracing::info!("deleting run {id}, as asked before the last stop");
                delete_run(store, id, &dir).await?;
            }
        }
        let Execution::Local(executor) = self else {
            return Ok(());
        };
        if proxy.path().is_err() {
            tracing::warn!("no sEH proxy weights: unfinished runs and jobs wait for them");
            return Ok(());
        }
        for run in store.runs().await? {
            let unfinished = matches!(
                run.status,
                RunStatus::Queued | RunStatus::Running | RunStatus::Interrupted
            );
            if unfinished && !executor.is_active(run.id) {
                tracing::info!("continuing run {} from step {}", run.id, run.step);
                executor.launch(run);
            }
        }
        for job in store.unfinished_jobs().await? {
            if !executor.is_job_active(job.id) {
                tracing::info!("continuing job {} ({}/{})", job.id, job.done, job.total);
                executor.launch_job(job);
            }
        }
        Ok(())
    }
}
