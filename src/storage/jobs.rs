//! The `jobs` and `job_results` tables: score and evaluate jobs, their progress and results.

use crate::reward::ObjectiveConfig;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use sqlx::any::AnyRow;
use sqlx::{FromRow, Row};

use super::{by_name, json_column, status_column, Page, Result, Store};

/// A job's lifecycle. Stored as its name; a name not listed here is a decoding error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum JobStatus {
    Queued,
    Running,
    Finished,
    Failed,
    /// Cancelled by a user: final, with the results it had.
    Cancelled,
}

impl JobStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Finished => "finished",
            JobStatus::Failed => "failed",
            JobStatus::Cancelled => "cancelled",
        }
    }

    /// The status stored as `name`; an unknown name is an error.
    pub fn parse(name: &str) -> Result<Self> {
        const ALL: [JobStatus; 5] = [
            JobStatus::Queued,
            JobStatus::Running,
            JobStatus::Finished,
            JobStatus::Failed,
            JobStatus::Cancelled,
        ];
        by_name(&ALL, Self::as_str, "job status", name)
    }
}

/// What a job does, as stored: score these SMILES, or sample and score `n` molecules from run
/// `run`'s latest checkpoint. Stored as JSON tagged by `kind`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum JobSpec {
    Score {
        smiles: Vec<String>,
        /// The objective to score with; the sEH task's without one.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        objective: Option<ObjectiveConfig>,
    },
    Evaluate {
        run: i64,
        n: usize,
    },
}

impl JobSpec {
    pub fn kind(&self) -> &'static str {
        match self {
            JobSpec::Score { .. } => "score",
            JobSpec::Evaluate { .. } => "evaluate",
        }
    }

    /// How many results the job has when done.
    pub fn total(&self) -> usize {
        match self {
            JobSpec::Score { smiles, .. } => smiles.len(),
            JobSpec::Evaluate { n, .. } => *n,
        }
    }
}

#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct JobRow {
    pub id: i64,
    pub kind: String,
    /// What the job does.
    #[serde(skip)]
    pub input: JobSpec,
    pub status: JobStatus,
    pub total: i64,
    pub done: i64,
    pub error: Option<String>,
    pub created_at: String,
    pub updated_at: String,
    /// On PostgreSQL, the worker that holds the job's lease (or last held it); none at rest.
    pub worker: Option<String>,
}

impl FromRow<'_, AnyRow> for JobRow {
    fn from_row(row: &AnyRow) -> sqlx::Result<Self> {
        Ok(JobRow {
            id: row.try_get("id")?,
            kind: row.try_get("kind")?,
            input: json_column(row, "input")?,
            status: status_column(row, JobStatus::parse)?,
            total: row.try_get("total")?,
            done: row.try_get("done")?,
            error: row.try_get("error")?,
            created_at: row.try_get("created_at")?,
            updated_at: row.try_get("updated_at")?,
            worker: row.try_get("worker")?,
        })
    }
}

/// A job with its number of results (what `job_of` reads).
const JOB_SELECT: &str = "SELECT j.id, j.kind, j.input, j.status, j.total, \
     (SELECT COUNT(*) FROM job_results r WHERE r.job_id = j.id) AS done, j.error, j.created_at, \
     j.updated_at, j.lease_owner AS worker FROM jobs j";

impl Store {
    /// Stores a queued job.
    pub async fn create_job(&self, spec: &JobSpec) -> Result<JobRow> {
        let id: i64 = sqlx::query(
            "INSERT INTO jobs (kind, input, status, total) VALUES ($1, $2, 'queued', $3) RETURNING id",
        )
        .bind(spec.kind())
        .bind(serde_json::to_string(spec)?)
        .bind(spec.total() as i64)
        .fetch_one(&self.pool)
        .await?
        .get(0);
        Ok(self.job(id).await?.expect("just created"))
    }

    pub async fn job(&self, id: i64) -> Result<Option<JobRow>> {
        Ok(sqlx::query_as(&format!("{JOB_SELECT} WHERE j.id = $1"))
            .bind(id)
            .fetch_optional(&self.pool)
            .await?)
    }

    /// Jobs, of one status or all, oldest first, paginated, with how many there are.
    pub async fn jobs_page(
        &self,
        status: Option<JobStatus>,
        limit: i64,
        offset: i64,
    ) -> Result<Page<JobRow>> {
        let mut tx = self.pool.begin().await?;
        let rows = sqlx::query_as(&format!(
            "{JOB_SELECT} WHERE ($1 IS NULL OR j.status = $1) ORDER BY j.id LIMIT $2 OFFSET $3"
        ))
        .bind(status.map(JobStatus::as_str))
        .bind(limit)
        .bind(offset)
        .fetch_all(&mut *tx)
        .await?;
        let total = sqlx::query("SELECT COUNT(*) FROM jobs WHERE ($1 IS NULL OR status = $1)")
            .bind(status.map(JobStatus::as_str))
            .fetch_one(&mut *tx)
            .await?
            .get(0);
        tx.commit().await?;
        Ok(Page { rows, total })
    }

    /// Jobs not finished (queued or interrupted while running), oldest first.
    pub async fn unfinished_jobs(&self) -> Result<Vec<JobRow>> {
        Ok(sqlx::query_as(&format!(
            "{JOB_SELECT} WHERE j.status IN ('queued', 'running') ORDER BY j.id"
        ))
        .fetch_all(&self.pool)
        .await?)
    }

    /// Sets a job's status; a cancelled job keeps its status (what its thread writes after a cancel
    /// is not stored).
    pub async fn set_job_status(
        &self,
        id: i64,
        status: JobStatus,
        error: Option<&str>,
    ) -> Result<()> {
        sqlx::query(&format!(
            "UPDATE jobs SET status = $1, error = $2, updated_at = {} \
             WHERE id = $3 AND status <> 'cancelled'",
            self.dialect.now()
        ))
        .bind(status.as_str())
        .bind(error)
        .bind(id)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Cancels a queued or running job (its results so far are kept); false if it is neither.
    pub async fn cancel_job(&self, id: i64) -> Result<bool> {
        let changed = sqlx::query(&format!(
            "UPDATE jobs SET status = 'cancelled', updated_at = {} \
             WHERE id = $1 AND status IN ('queued', 'running')",
            self.dialect.now()
        ))
        .bind(id)
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(changed == 1)
    }

    /// Stores results (index, value) of a job; existing indices are kept.
    pub async fn insert_job_results(&self, job: i64, results: &[(i64, Value)]) -> Result<()> {
        let mut tx = self.pool.begin().await?;
        for (idx, data) in results {
            sqlx::query(
                "INSERT INTO job_results (job_id, idx, data) VALUES ($1, $2, $3) \
                 ON CONFLICT DO NOTHING",
            )
            .bind(job)
            .bind(idx)
            .bind(data.to_string())
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// A job's results as (index, stored value), in input order, paginated.
    pub async fn job_results(
        &self,
        job: i64,
        limit: i64,
        offset: i64,
    ) -> Result<Vec<(i64, Value)>> {
        sqlx::query(
            "SELECT idx, data FROM job_results WHERE job_id = $1 ORDER BY idx LIMIT $2 OFFSET $3",
        )
        .bind(job)
        .bind(limit)
        .bind(offset)
        .fetch_all(&self.pool)
        .await?
        .into_iter()
        .map(|r| Ok((r.get(0), serde_json::from_str(r.get::<&str, _>(1))?)))
        .collect()
    }

    /// The number of results a job already has (where a resumed job continues).
    pub async fn job_done(&self, job: i64) -> Result<i64> {
        Ok(
            sqlx::query("SELECT COUNT(*) FROM job_results WHERE job_id = $1")
                .bind(job)
                .fetch_one(&self.pool)
                .await?
                .get(0),
        )
    }
}
