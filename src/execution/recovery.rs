//! What a previous process left unfinished, taken up again: deletions it did not finish, work it
//! was executing when it was killed, and the queue.

use super::executor::delete_run;
use super::place::Execution;
use super::weights::ProxyWeights;
use crate::storage::{RunStatus, StorageError, Store};

/// Continues what is unfinished: deletes the runs whose deletion a previous process left undone
/// (and that no worker holds); on its own (SQLite) database, relaunches queued, running (a crash)
/// and interrupted runs and queued and running jobs (workers claim those on PostgreSQL). Without
/// proxy weights nothing can run; they wait, and this runs again when weights are installed.
pub async fn continue_unfinished(
    store: &Store,
    execution: &Execution,
    proxy: &ProxyWeights,
) -> anyhow::Result<()> {
    for (id, dir) in store.runs_to_delete().await? {
        if !execution.holds(id).await? {
            tracing::info!("deleting run {id}, as asked before the last stop");
            delete_run(store, id, &dir).await?;
        }
    }
    let Execution::Local(executor) = execution else {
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

/// Puts back in the queue what is stored as running but executed by nothing (see
/// [`Store::requeue_orphaned_work`]), saying so in the log.
pub async fn requeue_orphans(store: &Store) -> Result<(), StorageError> {
    let (runs, jobs) = store.requeue_orphaned_work().await?;
    for (run, step) in runs {
        tracing::info!("run {run} was cut off at step {step}; queued again");
    }
    for job in jobs {
        tracing::info!("job {job} was cut off; queued again");
    }
    Ok(())
}
