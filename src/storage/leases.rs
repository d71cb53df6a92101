//! Leases: which process executes a run or a job, until when. A worker claims queued work (and
//! work whose lease ran out: its worker was killed or its machine lost), renews its leases with a
//! heartbeat, and gives them back when the work stops. Times are the database's clock, in ms.
//!
//! Only processes that share a PostgreSQL database use leases (`fragflow worker`, and `fragflow
//! serve` on PostgreSQL); a SQLite database has one process executing, which needs none.

use sqlx::Row;

use super::events::insert_status;
use super::runs::RUN_COLUMNS;
use super::{JobRow, Result, RunRow, RunStatus, Store};

/// A run whose lease a worker holds, with what was asked of it since.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HeldRun {
    pub id: i64,
    pub stop_requested: bool,
    pub deleting: bool,
}

/// Where a run or job can be executed: queued, left running or interrupted by a process that is
/// gone or stopped, and not held by a live lease.
const CLAIMABLE_RUN: &str = "deleting = 0 AND status IN ('queued', 'running', 'interrupted')";
const CLAIMABLE_JOB: &str = "status IN ('queued', 'running')";

impl Store {
    /// Takes the oldest claimable run for `owner`, leased for `lease_ms`; None when there is none.
    /// A run whose stop was asked is claimed too (its claimant stops it).
    pub async fn claim_run(&self, owner: &str, lease_ms: i64) -> Result<Option<RunRow>> {
        let now = self.dialect.now_ms();
        Ok(sqlx::query_as(&format!(
            "UPDATE runs SET lease_owner = $1, lease_until = {now} + $2 WHERE id = \
             (SELECT id FROM runs WHERE {CLAIMABLE_RUN} AND \
              (lease_owner IS NULL OR lease_until < {now}) ORDER BY id LIMIT 1 {}) \
             RETURNING {RUN_COLUMNS}",
            self.dialect.skip_locked()
        ))
        .bind(owner)
        .bind(lease_ms)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// Takes the oldest claimable job for `owner`, leased for `lease_ms`.
    pub async fn claim_job(&self, owner: &str, lease_ms: i64) -> Result<Option<JobRow>> {
        let now = self.dialect.now_ms();
        let id: Option<i64> = sqlx::query(&format!(
            "UPDATE jobs SET lease_owner = $1, lease_until = {now} + $2 WHERE id = \
             (SELECT id FROM jobs WHERE {CLAIMABLE_JOB} AND \
              (lease_owner IS NULL OR lease_until < {now}) ORDER BY id LIMIT 1 {}) \
             RETURNING id",
            self.dialect.skip_locked()
        ))
        .bind(owner)
        .bind(lease_ms)
        .fetch_optional(&self.pool)
        .await?
        .map(|r| r.get(0));
        match id {
            Some(id) => self.job(id).await,
            None => Ok(None),
        }
    }

    /// The heartbeat: extends every lease `owner` holds by `lease_ms` from now; the runs and jobs
    /// it still holds (one it lost was taken over after its lease ran out).
    pub async fn renew_leases(
        &self,
        owner: &str,
        lease_ms: i64,
    ) -> Result<(Vec<HeldRun>, Vec<i64>)> {
        let now = self.dialect.now_ms();
        let runs = sqlx::query(&format!(
            "UPDATE runs SET lease_until = {now} + $2 WHERE lease_owner = $1 \
             RETURNING id, stop_requested, deleting"
        ))
        .bind(owner)
        .bind(lease_ms)
        .fetch_all(&self.pool)
        .await?
        .into_iter()
        .map(|r| HeldRun {
            id: r.get(0),
            stop_requested: r.get::<i32, _>(1) != 0,
            deleting: r.get::<i32, _>(2) != 0,
        })
        .collect();
        let jobs = sqlx::query(&format!(
            "UPDATE jobs SET lease_until = {now} + $2 WHERE lease_owner = $1 RETURNING id"
        ))
        .bind(owner)
        .bind(lease_ms)
        .fetch_all(&self.pool)
        .await?
        .into_iter()
        .map(|r| r.get(0))
        .collect();
        Ok((runs, jobs))
    }

    /// Gives a run's lease back (if `owner` still holds it).
    pub async fn release_run(&self, id: i64, owner: &str) -> Result<()> {
        self.release("runs", id, owner).await
    }

    /// Gives a job's lease back (if `owner` still holds it).
    pub async fn release_job(&self, id: i64, owner: &str) -> Result<()> {
        self.release("jobs", id, owner).await
    }

    async fn release(&self, table: &str, id: i64, owner: &str) -> Result<()> {
        sqlx::query(&format!(
            "UPDATE {table} SET lease_owner = NULL, lease_until = NULL \
             WHERE id = $1 AND lease_owner = $2"
        ))
        .bind(id)
        .bind(owner)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Puts back in the queue the runs and jobs stored as `running` that no live lease holds (a
    /// killed process left them so: on PostgreSQL once its lease ran out, on SQLite, which uses no
    /// leases, every one; call it there only before this process starts any). Each run gets its
    /// `queued` status event. Returns the runs (with their steps) and jobs requeued.
    pub async fn requeue_orphaned_work(&self) -> Result<(Vec<(i64, i64)>, Vec<i64>)> {
        let now = self.dialect.now_ms();
        let orphaned =
            format!("status = 'running' AND (lease_owner IS NULL OR lease_until < {now})");
        // Checked first without the event log's lock, which every worker's heartbeat would take.
        let any: i64 = sqlx::query(&format!(
            "SELECT (SELECT COUNT(*) FROM runs WHERE deleting = 0 AND {orphaned}) + \
             (SELECT COUNT(*) FROM jobs WHERE {orphaned})"
        ))
        .fetch_one(&self.pool)
        .await?
        .get(0);
        if any == 0 {
            return Ok((Vec::new(), Vec::new()));
        }
        let mut tx = self.begin_events().await?;
        let runs: Vec<(i64, i64)> = sqlx::query(&format!(
            "UPDATE runs SET status = 'queued', lease_owner = NULL, lease_until = NULL, \
             updated_at = {} WHERE deleting = 0 AND {orphaned} RETURNING id, step",
            self.dialect.now()
        ))
        .fetch_all(&mut *tx)
        .await?
        .iter()
        .map(|r| (r.get(0), r.get(1)))
        .collect();
        for &(id, step) in &runs {
            insert_status(&mut tx, id, step, RunStatus::Queued).await?;
            self.notify_events(&mut tx, id).await?;
        }
        let jobs: Vec<i64> = sqlx::query(&format!(
            "UPDATE jobs SET status = 'queued', lease_owner = NULL, lease_until = NULL, \
             updated_at = {} WHERE {orphaned} RETURNING id",
            self.dialect.now()
        ))
        .fetch_all(&mut *tx)
        .await?
        .iter()
        .map(|r| r.get(0))
        .collect();
        tx.commit().await?;
        Ok((runs, jobs))
    }

    /// Whether a live lease holds the run (some process executes it now).
    pub async fn run_is_leased(&self, id: i64) -> Result<bool> {
        let now = self.dialect.now_ms();
        Ok(sqlx::query(&format!(
            "SELECT COUNT(*) FROM runs WHERE id = $1 AND lease_owner IS NOT NULL \
             AND lease_until >= {now}"
        ))
        .bind(id)
        .fetch_one(&self.pool)
        .await?
        .get::<i64, _>(0)
            > 0)
    }

    /// Asks a run to stop (or clears the request, when it is queued again): the process that holds
    /// its lease stops it at its next heartbeat.
    pub async fn set_stop_requested(&self, id: i64, requested: bool) -> Result<()> {
        sqlx::query("UPDATE runs SET stop_requested = $1 WHERE id = $2")
            .bind(i32::from(requested))
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Stops a run that no live lease holds (queued, or left by a process that is gone): status
    /// `stopped` and its event; false if a process holds it (it stops it at its next heartbeat).
    pub async fn stop_unleased_run(&self, id: i64) -> Result<bool> {
        let mut tx = self.begin_events().await?;
        let step: Option<i64> = sqlx::query(&format!(
            "UPDATE runs SET status = 'stopped', stop_requested = 0, updated_at = {} \
             WHERE id = $1 AND {CLAIMABLE_RUN} AND (lease_owner IS NULL OR lease_until < {}) \
             RETURNING step",
            self.dialect.now(),
            self.dialect.now_ms()
        ))
        .bind(id)
        .fetch_optional(&mut *tx)
        .await?
        .map(|r| r.get(0));
        if let Some(step) = step {
            insert_status(&mut tx, id, step, RunStatus::Stopped).await?;
            self.notify_events(&mut tx, id).await?;
        }
        tx.commit().await?;
        Ok(step.is_some())
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::test_stores;
    use super::super::JobSpec;
    use super::RunStatus;
    use crate::storage::StorageError;
    use crate::train::TrainConfig;

    /// Two workers never hold one run; a lease that runs out passes to the next claimant, who
    /// sees the stop asked meanwhile; a released run at rest is not claimed again.
    #[tokio::test]
    async fn leases_hand_work_to_one_worker_at_a_time() {
        let dir = tempfile::tempdir().unwrap();
        for store in test_stores(dir.path()).await {
            let config = TrainConfig::default();
            let a = store
                .create_run(None, &[], &config, 3, |id| format!("runs/{id}"))
                .await
                .unwrap();
            let b = store
                .create_run(None, &[], &config, 3, |id| format!("runs/{id}"))
                .await
                .unwrap();
            let first = store.claim_run("w1", 60_000).await.unwrap().unwrap();
            let second = store.claim_run("w2", 60_000).await.unwrap().unwrap();
            assert_eq!((first.id, second.id), (a.id, b.id));
            assert!(store.claim_run("w3", 60_000).await.unwrap().is_none());
            assert!(store.run_is_leased(a.id).await.unwrap());

            assert!(!store.stop_unleased_run(a.id).await.unwrap(), "w1 holds it");
            store.set_stop_requested(a.id, true).await.unwrap();
            let (held, _) = store.renew_leases("w1", 60_000).await.unwrap();
            assert_eq!(held.len(), 1);
            assert!(held[0].stop_requested && !held[0].deleting);
            // w2's lease runs out (renewed to end in the past): w3 takes its run over.
            store.renew_leases("w2", -1_000).await.unwrap();
            assert!(!store.run_is_leased(b.id).await.unwrap());
            let taken = store.claim_run("w3", 60_000).await.unwrap().unwrap();
            assert_eq!(taken.id, b.id);
            assert!(store.renew_leases("w2", 60_000).await.unwrap().0.is_empty());

            store
                .set_run_status(a.id, RunStatus::Stopped, None)
                .await
                .unwrap();
            store.release_run(a.id, "w1").await.unwrap();
            assert!(store.claim_run("w4", 60_000).await.unwrap().is_none());
            // One run (b) is unfinished: a cap of 1 refuses another, rolled back; a cap of 2 takes it.
            let refused = store
                .create_run_within(1, None, &[], &config, 3, |id| format!("runs/{id}"))
                .await;
            assert!(
                matches!(
                    refused,
                    Err(StorageError::TooManyRuns {
                        unfinished: 1,
                        adding: 1,
                        cap: 1
                    })
                ),
                "{refused:?}"
            );
            let c = store
                .create_run_within(2, None, &[], &config, 3, |id| format!("runs/{id}"))
                .await
                .unwrap();
            assert!(
                store.stop_unleased_run(c.id).await.unwrap(),
                "queued, held by none"
            );
            let c = store.run(c.id).await.unwrap().unwrap();
            assert_eq!(c.status, RunStatus::Stopped);

            let job = store
                .create_job(&JobSpec::Score {
                    smiles: vec!["CC".into()],
                    objective: None,
                })
                .await
                .unwrap();
            assert_eq!(
                store.claim_job("w1", 60_000).await.unwrap().map(|j| j.id),
                Some(job.id)
            );
            assert!(store.claim_job("w2", 60_000).await.unwrap().is_none());
            assert_eq!(store.renew_leases("w1", 60_000).await.unwrap().1, [job.id]);
            store.release_job(job.id, "w1").await.unwrap();
            assert!(store.claim_job("w2", 60_000).await.unwrap().is_some());
        }
    }
}
