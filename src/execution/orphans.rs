//! Work stored as running that nothing executes (its process was killed), put back in the queue.

use crate::storage::{StorageError, Store};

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
