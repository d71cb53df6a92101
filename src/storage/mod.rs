//! The service's database: runs, their event log, metrics, molecules and modes, jobs and their
//! results (migrations/). SQLite through sqlx, with plain SQL that PostgreSQL also accepts apart from
//! the placeholders and `INSERT OR IGNORE` (ON CONFLICT DO NOTHING there).
//!
//! Writes that a client may see are committed before anyone is told about them: an iteration's
//! metrics, molecules, modes and their events go in one transaction, and the streams read the events
//! table. Re-inserting an iteration (re-run from a checkpoint after a crash, deterministic) is a no-op.

use std::path::Path;
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use serde_json::Value;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Row, SqlitePool};

#[derive(Debug, thiserror::Error)]
pub enum StorageError {
    #[error("database: {0}")]
    Database(#[from] sqlx::Error),
    #[error("database migration: {0}")]
    Migration(#[from] sqlx::migrate::MigrateError),
    #[error("stored JSON: {0}")]
    Json(#[from] serde_json::Error),
}

pub type Result<T> = std::result::Result<T, StorageError>;

/// A run's lifecycle (the `status` events carry the same names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum RunStatus {
    Queued,
    Running,
    Finished,
    Failed,
    Stopped,
    Interrupted,
}

impl RunStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            RunStatus::Queued => "queued",
            RunStatus::Running => "running",
            RunStatus::Finished => "finished",
            RunStatus::Failed => "failed",
            RunStatus::Stopped => "stopped",
            RunStatus::Interrupted => "interrupted",
        }
    }

    fn parse(s: &str) -> RunStatus {
        match s {
            "queued" => RunStatus::Queued,
            "running" => RunStatus::Running,
            "finished" => RunStatus::Finished,
            "stopped" => RunStatus::Stopped,
            "interrupted" => RunStatus::Interrupted,
            _ => RunStatus::Failed,
        }
    }

    /// No further events follow this status unless the run is resumed.
    pub fn is_final(self) -> bool {
        matches!(
            self,
            RunStatus::Finished | RunStatus::Failed | RunStatus::Stopped | RunStatus::Interrupted
        )
    }
}

/// A stored run.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct RunRow {
    pub id: i64,
    /// The name given at launch, if any.
    pub name: Option<String>,
    /// Free-form labels given at launch.
    pub tags: Vec<String>,
    /// The resolved training configuration (every key of `fragflow train --config`).
    #[schema(value_type = Object)]
    pub config: Value,
    pub status: RunStatus,
    pub step: i64,
    pub steps: i64,
    #[serde(skip)]
    pub dir: String,
    pub error: Option<String>,
    pub created_at: String,
    pub updated_at: String,
}

/// One event of a run's stream.
#[derive(Debug, Clone, Serialize)]
pub struct EventRow {
    pub id: i64,
    pub kind: String,
    pub data: Value,
}

/// A molecule of an iteration, as stored.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
pub struct MoleculeRow {
    pub step: i64,
    pub seq: i64,
    pub smiles: String,
    pub reward: f64,
    pub proxy_raw: Option<f64>,
    pub num_frags: i64,
    #[schema(value_type = Object)]
    pub tree: Value,
}

/// A mode found by a run.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct ModeRow {
    pub threshold: f64,
    pub smiles: String,
    pub reward: f64,
    pub step: i64,
}

/// What an iteration adds to the database.
#[derive(Debug, Clone)]
pub struct IterationRecord {
    pub step: i64,
    pub metrics: Value,
    pub molecules: Vec<MoleculeRow>,
    /// New modes: (threshold, smiles, reward).
    pub modes: Vec<(f64, String, f64)>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum JobStatus {
    Queued,
    Running,
    Finished,
    Failed,
}

impl JobStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Finished => "finished",
            JobStatus::Failed => "failed",
        }
    }

    fn parse(s: &str) -> JobStatus {
        match s {
            "queued" => JobStatus::Queued,
            "running" => JobStatus::Running,
            "finished" => JobStatus::Finished,
            _ => JobStatus::Failed,
        }
    }
}

#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct JobRow {
    pub id: i64,
    pub kind: String,
    #[serde(skip)]
    pub input: Value,
    pub status: JobStatus,
    pub total: i64,
    pub done: i64,
    pub error: Option<String>,
    pub created_at: String,
    pub updated_at: String,
}

/// Which runs a listing returns: all, or those with this status and/or this tag.
#[derive(Debug, Clone, Default)]
pub struct RunFilter {
    pub status: Option<RunStatus>,
    pub tag: Option<String>,
}

/// Which molecules of a run a listing returns: reward at least `min_reward`, step in
/// `step_from..=step_to` (each bound optional).
#[derive(Debug, Clone, Copy, Default)]
pub struct MoleculeFilter {
    pub min_reward: Option<f64>,
    pub step_from: Option<i64>,
    pub step_to: Option<i64>,
}

/// The order of a molecule listing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MoleculeOrder {
    /// Generation order: step, then position in the batch.
    #[default]
    Step,
    /// Reward descending (ties in generation order).
    Reward,
}

const RUN_COLUMNS: &str =
    "id, name, tags, config, status, step, steps, dir, error, created_at, updated_at";
const RUN_FILTER: &str = "deleting = 0 AND (?1 IS NULL OR status = ?1) AND \
     (?2 IS NULL OR EXISTS (SELECT 1 FROM json_each(runs.tags) WHERE value = ?2))";
const MOLECULE_FILTER: &str = "run_id = ?1 AND (?2 IS NULL OR reward >= ?2) \
     AND (?3 IS NULL OR step >= ?3) AND (?4 IS NULL OR step <= ?4)";

/// The database handle (cheap to clone).
#[derive(Debug, Clone)]
pub struct Store {
    pool: SqlitePool,
}

impl Store {
    /// Opens (creating if needed) the SQLite database at `path` and applies the migrations.
    pub async fn open(path: &Path) -> Result<Self> {
        let options = SqliteConnectOptions::from_str(&format!("sqlite://{}", path.display()))?
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            // FULL: a committed transaction survives a power cut, not only a killed process.
            .synchronous(SqliteSynchronous::Full)
            .busy_timeout(std::time::Duration::from_secs(10));
        let pool = SqlitePoolOptions::new()
            .max_connections(8)
            .connect_with(options)
            .await?;
        sqlx::migrate!("./migrations").run(&pool).await?;
        Ok(Store { pool })
    }

    /// Stores a new queued run (and its `queued` event); `dir_of` gives its directory from its id.
    pub async fn create_run(
        &self,
        name: Option<&str>,
        tags: &[String],
        config: &Value,
        steps: i64,
        dir_of: impl Fn(i64) -> String,
    ) -> Result<RunRow> {
        let mut tx = self.pool.begin().await?;
        let id: i64 = sqlx::query("INSERT INTO runs (name, tags, config, status, steps, dir) VALUES (?, ?, ?, 'queued', ?, '') RETURNING id")
            .bind(name)
            .bind(serde_json::to_string(tags)?)
            .bind(config.to_string())
            .bind(steps)
            .fetch_one(&mut *tx)
            .await?
            .get(0);
        sqlx::query("UPDATE runs SET dir = ? WHERE id = ?")
            .bind(dir_of(id))
            .bind(id)
            .execute(&mut *tx)
            .await?;
        insert_status(&mut tx, id, 0, RunStatus::Queued).await?;
        tx.commit().await?;
        Ok(self.run(id).await?.expect("just created"))
    }

    pub async fn run(&self, id: i64) -> Result<Option<RunRow>> {
        let row = sqlx::query(&format!(
            "SELECT {RUN_COLUMNS} FROM runs WHERE id = ? AND deleting = 0"
        ))
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(run_of).transpose()
    }

    /// Every run, oldest first.
    pub async fn runs(&self) -> Result<Vec<RunRow>> {
        self.runs_page(&RunFilter::default(), i64::MAX, 0).await
    }

    /// The runs that pass `filter`, oldest first, paginated.
    pub async fn runs_page(
        &self,
        filter: &RunFilter,
        limit: i64,
        offset: i64,
    ) -> Result<Vec<RunRow>> {
        sqlx::query(&format!(
            "SELECT {RUN_COLUMNS} FROM runs WHERE {RUN_FILTER} ORDER BY id LIMIT ?3 OFFSET ?4"
        ))
        .bind(filter.status.map(RunStatus::as_str))
        .bind(filter.tag.as_deref())
        .bind(limit)
        .bind(offset)
        .fetch_all(&self.pool)
        .await?
        .into_iter()
        .map(run_of)
        .collect()
    }

    /// How many runs pass `filter`.
    pub async fn count_runs(&self, filter: &RunFilter) -> Result<i64> {
        Ok(
            sqlx::query(&format!("SELECT COUNT(*) FROM runs WHERE {RUN_FILTER}"))
                .bind(filter.status.map(RunStatus::as_str))
                .bind(filter.tag.as_deref())
                .fetch_one(&self.pool)
                .await?
                .get(0),
        )
    }

    /// Marks a run for deletion once its thread stops: from now on it is not listed or found.
    pub async fn mark_deleting(&self, id: i64) -> Result<()> {
        sqlx::query("UPDATE runs SET deleting = 1 WHERE id = ?")
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// The runs marked for deletion whose deletion has not happened: (id, directory).
    pub async fn runs_to_delete(&self) -> Result<Vec<(i64, String)>> {
        Ok(
            sqlx::query("SELECT id, dir FROM runs WHERE deleting = 1 ORDER BY id")
                .fetch_all(&self.pool)
                .await?
                .into_iter()
                .map(|r| (r.get(0), r.get(1)))
                .collect(),
        )
    }

    /// Deletes a run and everything stored of it (events, metrics, molecules, modes) in one
    /// transaction; false if there was no such run. The caller removes its directory afterwards.
    pub async fn delete_run(&self, id: i64) -> Result<bool> {
        let mut tx = self.pool.begin().await?;
        for table in ["events", "metrics", "molecules", "modes"] {
            sqlx::query(&format!("DELETE FROM {table} WHERE run_id = ?"))
                .bind(id)
                .execute(&mut *tx)
                .await?;
        }
        let deleted = sqlx::query("DELETE FROM runs WHERE id = ?")
            .bind(id)
            .execute(&mut *tx)
            .await?
            .rows_affected()
            == 1;
        tx.commit().await?;
        Ok(deleted)
    }

    /// Sets a run's status (and error) and appends the `status` event, in one transaction.
    pub async fn set_run_status(
        &self,
        id: i64,
        status: RunStatus,
        error: Option<&str>,
    ) -> Result<()> {
        let mut tx = self.pool.begin().await?;
        let step: i64 = sqlx::query("UPDATE runs SET status = ?, error = ?, updated_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') WHERE id = ? RETURNING step")
            .bind(status.as_str())
            .bind(error)
            .bind(id)
            .fetch_one(&mut *tx)
            .await?
            .get(0);
        insert_status(&mut tx, id, step, status).await?;
        tx.commit().await?;
        Ok(())
    }

    /// Raises a run's target number of steps (resume to more steps), in its stored configuration
    /// too: `steps` and `config.steps` never disagree.
    pub async fn set_run_steps(&self, id: i64, steps: i64) -> Result<()> {
        sqlx::query(
            "UPDATE runs SET steps = ?1, config = json_set(config, '$.steps', ?1) WHERE id = ?2",
        )
        .bind(steps)
        .bind(id)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Stores an iteration: metrics, molecules, new modes and their events, atomically.
    pub async fn insert_iteration(&self, run: i64, it: &IterationRecord) -> Result<()> {
        let mut tx = self.pool.begin().await?;
        let fresh =
            sqlx::query("INSERT OR IGNORE INTO metrics (run_id, step, data) VALUES (?, ?, ?)")
                .bind(run)
                .bind(it.step)
                .bind(it.metrics.to_string())
                .execute(&mut *tx)
                .await?
                .rows_affected()
                == 1;
        if fresh {
            insert_event(&mut tx, run, "metrics", it.step, 0, &it.metrics).await?;
            for m in &it.molecules {
                sqlx::query("INSERT OR IGNORE INTO molecules (run_id, step, seq, smiles, reward, proxy_raw, num_frags, tree) VALUES (?, ?, ?, ?, ?, ?, ?, ?)")
                    .bind(run)
                    .bind(m.step)
                    .bind(m.seq)
                    .bind(&m.smiles)
                    .bind(m.reward)
                    .bind(m.proxy_raw)
                    .bind(m.num_frags)
                    .bind(m.tree.to_string())
                    .execute(&mut *tx)
                    .await?;
                insert_event(
                    &mut tx,
                    run,
                    "molecule",
                    it.step,
                    m.seq,
                    &serde_json::to_value(m)?,
                )
                .await?;
            }
            for (k, (threshold, smiles, reward)) in it.modes.iter().enumerate() {
                sqlx::query("INSERT OR IGNORE INTO modes (run_id, threshold, smiles, reward, step) VALUES (?, ?, ?, ?, ?)")
                    .bind(run)
                    .bind(threshold)
                    .bind(smiles)
                    .bind(reward)
                    .bind(it.step)
                    .execute(&mut *tx)
                    .await?;
                let data = serde_json::json!({"threshold": threshold, "smiles": smiles, "reward": reward, "step": it.step});
                insert_event(&mut tx, run, "mode", it.step, k as i64, &data).await?;
            }
        }
        sqlx::query("UPDATE runs SET step = MAX(step, ?), updated_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') WHERE id = ?")
            .bind(it.step)
            .bind(run)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(())
    }

    /// Events of a run after event id `after`, oldest first, at most `limit`.
    pub async fn events_after(&self, run: i64, after: i64, limit: i64) -> Result<Vec<EventRow>> {
        sqlx::query(
            "SELECT id, kind, data FROM events WHERE run_id = ? AND id > ? ORDER BY id LIMIT ?",
        )
        .bind(run)
        .bind(after)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?
        .into_iter()
        .map(|r| {
            Ok(EventRow {
                id: r.get(0),
                kind: r.get(1),
                data: serde_json::from_str(r.get::<&str, _>(2))?,
            })
        })
        .collect()
    }

    /// The molecules of a run that pass `filter`, in `order`, paginated.
    pub async fn molecules(
        &self,
        run: i64,
        filter: MoleculeFilter,
        order: MoleculeOrder,
        limit: i64,
        offset: i64,
    ) -> Result<Vec<MoleculeRow>> {
        let order = match order {
            MoleculeOrder::Reward => "reward DESC, step, seq",
            MoleculeOrder::Step => "step, seq",
        };
        sqlx::query(&format!("SELECT step, seq, smiles, reward, proxy_raw, num_frags, tree FROM molecules WHERE {MOLECULE_FILTER} ORDER BY {order} LIMIT ?5 OFFSET ?6"))
            .bind(run)
            .bind(filter.min_reward)
            .bind(filter.step_from)
            .bind(filter.step_to)
            .bind(limit)
            .bind(offset)
            .fetch_all(&self.pool)
            .await?
            .into_iter()
            .map(|r| {
                Ok(MoleculeRow {
                    step: r.get(0),
                    seq: r.get(1),
                    smiles: r.get(2),
                    reward: r.get(3),
                    proxy_raw: r.get(4),
                    num_frags: r.get(5),
                    tree: serde_json::from_str(r.get::<&str, _>(6))?,
                })
            })
            .collect()
    }

    /// How many molecules of a run pass `filter`.
    pub async fn count_molecules(&self, run: i64, filter: MoleculeFilter) -> Result<i64> {
        Ok(sqlx::query(&format!(
            "SELECT COUNT(*) FROM molecules WHERE {MOLECULE_FILTER}"
        ))
        .bind(run)
        .bind(filter.min_reward)
        .bind(filter.step_from)
        .bind(filter.step_to)
        .fetch_one(&self.pool)
        .await?
        .get(0))
    }

    /// (SMILES, reward) of a run's molecules up to `step`, in generation order (for resuming).
    pub async fn molecules_up_to(&self, run: i64, step: i64) -> Result<Vec<(String, f64)>> {
        Ok(sqlx::query("SELECT smiles, reward FROM molecules WHERE run_id = ? AND step <= ? ORDER BY step, seq")
            .bind(run)
            .bind(step)
            .fetch_all(&self.pool)
            .await?
            .into_iter()
            .map(|r| (r.get(0), r.get(1)))
            .collect())
    }

    /// A run's modes, of every threshold it counts or of one, by threshold and reward descending.
    pub async fn modes(&self, run: i64, threshold: Option<f64>) -> Result<Vec<ModeRow>> {
        Ok(sqlx::query("SELECT threshold, smiles, reward, step FROM modes WHERE run_id = ?1 AND (?2 IS NULL OR threshold = ?2) ORDER BY threshold, reward DESC, smiles")
            .bind(run)
            .bind(threshold)
            .fetch_all(&self.pool)
            .await?
            .into_iter()
            .map(|r| ModeRow {
                threshold: r.get(0),
                smiles: r.get(1),
                reward: r.get(2),
                step: r.get(3),
            })
            .collect())
    }

    pub async fn metrics(&self, run: i64) -> Result<Vec<Value>> {
        sqlx::query("SELECT data FROM metrics WHERE run_id = ? ORDER BY step")
            .bind(run)
            .fetch_all(&self.pool)
            .await?
            .into_iter()
            .map(|r| Ok(serde_json::from_str(r.get::<&str, _>(0))?))
            .collect()
    }

    pub async fn create_job(&self, kind: &str, input: &Value, total: i64) -> Result<JobRow> {
        let id: i64 = sqlx::query(
            "INSERT INTO jobs (kind, input, status, total) VALUES (?, ?, 'queued', ?) RETURNING id",
        )
        .bind(kind)
        .bind(input.to_string())
        .bind(total)
        .fetch_one(&self.pool)
        .await?
        .get(0);
        Ok(self.job(id).await?.expect("just created"))
    }

    pub async fn job(&self, id: i64) -> Result<Option<JobRow>> {
        let row = sqlx::query(&format!("{JOB_SELECT} WHERE j.id = ?"))
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        row.map(job_of).transpose()
    }

    /// Jobs, of one status or all, oldest first, paginated.
    pub async fn jobs(
        &self,
        status: Option<JobStatus>,
        limit: i64,
        offset: i64,
    ) -> Result<Vec<JobRow>> {
        sqlx::query(&format!(
            "{JOB_SELECT} WHERE (?1 IS NULL OR j.status = ?1) ORDER BY j.id LIMIT ?2 OFFSET ?3"
        ))
        .bind(status.map(JobStatus::as_str))
        .bind(limit)
        .bind(offset)
        .fetch_all(&self.pool)
        .await?
        .into_iter()
        .map(job_of)
        .collect()
    }

    /// How many jobs have this status (or exist).
    pub async fn count_jobs(&self, status: Option<JobStatus>) -> Result<i64> {
        Ok(
            sqlx::query("SELECT COUNT(*) FROM jobs WHERE (?1 IS NULL OR status = ?1)")
                .bind(status.map(JobStatus::as_str))
                .fetch_one(&self.pool)
                .await?
                .get(0),
        )
    }

    /// Jobs not finished (queued or interrupted while running), oldest first.
    pub async fn unfinished_jobs(&self) -> Result<Vec<JobRow>> {
        let ids: Vec<i64> =
            sqlx::query("SELECT id FROM jobs WHERE status IN ('queued', 'running') ORDER BY id")
                .fetch_all(&self.pool)
                .await?
                .into_iter()
                .map(|r| r.get(0))
                .collect();
        let mut out = Vec::new();
        for id in ids {
            out.extend(self.job(id).await?);
        }
        Ok(out)
    }

    pub async fn set_job_status(
        &self,
        id: i64,
        status: JobStatus,
        error: Option<&str>,
    ) -> Result<()> {
        sqlx::query("UPDATE jobs SET status = ?, error = ?, updated_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') WHERE id = ?")
            .bind(status.as_str())
            .bind(error)
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Stores results (index, value) of a job; existing indices are kept.
    pub async fn insert_job_results(&self, job: i64, results: &[(i64, Value)]) -> Result<()> {
        let mut tx = self.pool.begin().await?;
        for (idx, data) in results {
            sqlx::query("INSERT OR IGNORE INTO job_results (job_id, idx, data) VALUES (?, ?, ?)")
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
            "SELECT idx, data FROM job_results WHERE job_id = ? ORDER BY idx LIMIT ? OFFSET ?",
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
            sqlx::query("SELECT COUNT(*) FROM job_results WHERE job_id = ?")
                .bind(job)
                .fetch_one(&self.pool)
                .await?
                .get(0),
        )
    }
}

async fn insert_event(
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    run: i64,
    kind: &str,
    step: i64,
    seq: i64,
    data: &Value,
) -> Result<()> {
    sqlx::query(
        "INSERT OR IGNORE INTO events (run_id, kind, step, seq, data) VALUES (?, ?, ?, ?, ?)",
    )
    .bind(run)
    .bind(kind)
    .bind(step)
    .bind(seq)
    .bind(data.to_string())
    .execute(&mut **tx)
    .await?;
    Ok(())
}

/// Status events are never deduplicated: seq is one more than the run's status events so far.
async fn insert_status(
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    run: i64,
    step: i64,
    status: RunStatus,
) -> Result<()> {
    let seq: i64 = sqlx::query("SELECT COUNT(*) FROM events WHERE run_id = ? AND kind = 'status'")
        .bind(run)
        .fetch_one(&mut **tx)
        .await?
        .get(0);
    insert_event(
        tx,
        run,
        "status",
        step,
        seq,
        &serde_json::json!({"status": status.as_str(), "step": step}),
    )
    .await
}

/// A `runs` row in the order of [`RUN_COLUMNS`].
fn run_of(r: sqlx::sqlite::SqliteRow) -> Result<RunRow> {
    Ok(RunRow {
        id: r.get(0),
        name: r.get(1),
        tags: serde_json::from_str(r.get::<&str, _>(2))?,
        config: serde_json::from_str(r.get::<&str, _>(3))?,
        status: RunStatus::parse(r.get::<&str, _>(4)),
        step: r.get(5),
        steps: r.get(6),
        dir: r.get(7),
        error: r.get(8),
        created_at: r.get(9),
        updated_at: r.get(10),
    })
}

/// A job with its number of results (what `job_of` reads).
const JOB_SELECT: &str = "SELECT j.id, j.kind, j.input, j.status, j.total, \
     (SELECT COUNT(*) FROM job_results r WHERE r.job_id = j.id), j.error, j.created_at, \
     j.updated_at FROM jobs j";

fn job_of(r: sqlx::sqlite::SqliteRow) -> Result<JobRow> {
    Ok(JobRow {
        id: r.get(0),
        kind: r.get(1),
        input: serde_json::from_str(r.get::<&str, _>(2))?,
        status: JobStatus::parse(r.get::<&str, _>(3)),
        total: r.get(4),
        done: r.get(5),
        error: r.get(6),
        created_at: r.get(7),
        updated_at: r.get(8),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn iterations_are_stored_once_with_their_events() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("db.sqlite")).await.unwrap();
        let run = store
            .create_run(None, &[], &serde_json::json!({"algo": "tb"}), 3, |id| {
                format!("runs/{id}")
            })
            .await
            .unwrap();
        assert_eq!(
            (run.status, run.dir.as_str()),
            (RunStatus::Queued, "runs/1")
        );
        let it = IterationRecord {
            step: 1,
            metrics: serde_json::json!({"step": 1}),
            molecules: vec![MoleculeRow {
                step: 1,
                seq: 0,
                smiles: "CC".into(),
                reward: 0.5,
                proxy_raw: Some(4.0),
                num_frags: 1,
                tree: serde_json::json!({"frags": [1], "edges": []}),
            }],
            modes: vec![(0.4, "CC".into(), 0.5)],
        };
        store.insert_iteration(run.id, &it).await.unwrap();
        store.insert_iteration(run.id, &it).await.unwrap();
        let kinds: Vec<String> = store
            .events_after(run.id, 0, 100)
            .await
            .unwrap()
            .into_iter()
            .map(|e| e.kind)
            .collect();
        assert_eq!(kinds, ["status", "metrics", "molecule", "mode"]);
        let all = MoleculeFilter::default();
        let page = |filter| store.molecules(run.id, filter, MoleculeOrder::Reward, 10, 0);
        assert_eq!(page(all).await.unwrap().len(), 1);
        let above = MoleculeFilter {
            min_reward: Some(0.6),
            ..all
        };
        assert!(page(above).await.unwrap().is_empty());
        let later = MoleculeFilter {
            step_from: Some(2),
            ..all
        };
        assert_eq!(store.count_molecules(run.id, later).await.unwrap(), 0);
        assert_eq!(store.count_molecules(run.id, all).await.unwrap(), 1);
        assert_eq!(store.modes(run.id, Some(0.4)).await.unwrap().len(), 1);
        assert!(store.modes(run.id, Some(0.9)).await.unwrap().is_empty());
        store
            .set_run_status(run.id, RunStatus::Running, None)
            .await
            .unwrap();
        store
            .set_run_status(run.id, RunStatus::Finished, None)
            .await
            .unwrap();
        let events = store.events_after(run.id, 4, 100).await.unwrap();
        assert_eq!(events.len(), 2);
        assert_eq!(events[1].data["status"], "finished");
        assert_eq!(store.run(run.id).await.unwrap().unwrap().step, 1);
    }

    #[tokio::test]
    async fn runs_are_filtered_renamed_by_their_steps_and_deleted_whole() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("db.sqlite")).await.unwrap();
        let config = serde_json::json!({"algo": "tb", "steps": 3});
        let tags = ["sweep".to_owned(), "α=1".to_owned()];
        let a = store
            .create_run(Some("first"), &tags, &config, 3, |id| format!("runs/{id}"))
            .await
            .unwrap();
        let b = store
            .create_run(None, &[], &config, 3, |id| format!("runs/{id}"))
            .await
            .unwrap();
        assert_eq!(
            (a.name.as_deref(), a.tags.as_slice()),
            (Some("first"), &tags[..])
        );
        store
            .set_run_status(b.id, RunStatus::Finished, None)
            .await
            .unwrap();
        let ids = |runs: Vec<RunRow>| runs.iter().map(|r| r.id).collect::<Vec<_>>();
        let finished = RunFilter {
            status: Some(RunStatus::Finished),
            tag: None,
        };
        assert_eq!(
            ids(store.runs_page(&finished, 10, 0).await.unwrap()),
            [b.id]
        );
        let tagged = RunFilter {
            status: None,
            tag: Some("α=1".into()),
        };
        assert_eq!(ids(store.runs_page(&tagged, 10, 0).await.unwrap()), [a.id]);
        assert_eq!(store.count_runs(&RunFilter::default()).await.unwrap(), 2);
        assert_eq!(
            ids(store.runs_page(&RunFilter::default(), 1, 1).await.unwrap()),
            [b.id]
        );

        store.set_run_steps(a.id, 7).await.unwrap();
        let a = store.run(a.id).await.unwrap().unwrap();
        assert_eq!((a.steps, &a.config["steps"]), (7, &serde_json::json!(7)));

        let it = IterationRecord {
            step: 1,
            metrics: serde_json::json!({"step": 1}),
            molecules: vec![],
            modes: vec![(0.4, "CC".into(), 0.5)],
        };
        store.insert_iteration(a.id, &it).await.unwrap();
        assert!(store.delete_run(a.id).await.unwrap());
        assert!(!store.delete_run(a.id).await.unwrap());
        assert!(store.run(a.id).await.unwrap().is_none());
        assert!(store.events_after(a.id, 0, 100).await.unwrap().is_empty());
        assert!(store.modes(a.id, None).await.unwrap().is_empty());
        assert!(store.metrics(a.id).await.unwrap().is_empty());
        assert!(
            store.run(b.id).await.unwrap().is_some(),
            "the other run stays"
        );
    }
}
