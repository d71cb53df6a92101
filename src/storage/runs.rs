//! The `runs` table: a run's configuration, status, progress, directory, name and tags, and its
//! deletion mark.

use serde::Serialize;

use sqlx::any::AnyRow;
use sqlx::{FromRow, Row};

use super::events::insert_status;
use super::status::RunStatus;
use super::{json_column, status_column, Page, Result, StorageError, Store};
use crate::train::TrainConfig;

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
    pub config: TrainConfig,
    pub status: RunStatus,
    pub step: i64,
    pub steps: i64,
    #[serde(skip)]
    pub dir: String,
    pub error: Option<String>,
    pub created_at: String,
    pub updated_at: String,
    /// The study the run belongs to, and its group there (its seeds' name), if any.
    pub study_id: Option<i64>,
    pub study_group: Option<String>,
    /// The method's one name, as the comparison and the runs table show it: the run's group in its
    /// study, else its settings (`tb`, `pcl decoupled α=10`: `TrainConfig::method_name`).
    pub method: String,
    /// The run's objective in a few words (`ObjectiveConfig::label`): `seh` for the sEH task's,
    /// else its combination and components, e.g. `geometric(seh, qed×2)`.
    pub objective: String,
    /// On PostgreSQL, the worker (host:pid:tag) that holds the run's lease, or last held it if its
    /// lease ran out; none at rest, and none on SQLite (the server executes).
    pub worker: Option<String>,
}

/// Which runs a listing returns: all, or those with this status, this tag and/or of this study.
#[derive(Debug, Clone, Default)]
pub struct RunFilter {
    pub status: Option<RunStatus>,
    pub tag: Option<String>,
    pub study: Option<i64>,
}

pub(super) const RUN_COLUMNS: &str =
    "id, name, tags, config, status, step, steps, dir, error, created_at, \
     updated_at, study_id, study_group, lease_owner AS worker";

impl FromRow<'_, AnyRow> for RunRow {
    fn from_row(row: &AnyRow) -> sqlx::Result<Self> {
        let config: TrainConfig = json_column(row, "config")?;
        let study_group: Option<String> = row.try_get("study_group")?;
        Ok(RunRow {
            id: row.try_get("id")?,
            name: row.try_get("name")?,
            tags: json_column(row, "tags")?,
            method: study_group.clone().unwrap_or_else(|| config.method_name()),
            objective: config.objective.label(),
            config,
            status: status_column(row, RunStatus::parse)?,
            step: row.try_get("step")?,
            steps: row.try_get("steps")?,
            dir: row.try_get("dir")?,
            error: row.try_get("error")?,
            created_at: row.try_get("created_at")?,
            updated_at: row.try_get("updated_at")?,
            study_id: row.try_get("study_id")?,
            study_group,
            worker: row.try_get("worker")?,
        })
    }
}

impl Store {
    /// Which runs pass the filter bound as $1 (status), $2 (tag) and $5 (study).
    fn run_filter(&self) -> String {
        format!(
            "deleting = 0 AND ($1 IS NULL OR status = $1) AND ($2 IS NULL OR {}) AND \
             ($5 IS NULL OR study_id = $5)",
            self.dialect.json_array_holds("runs.tags", "$2")
        )
    }

    /// Stores a new queued run (and its `queued` event); `dir_of` gives its directory from its id.
    pub async fn create_run(
        &self,
        name: Option<&str>,
        tags: &[String],
        config: &TrainConfig,
        steps: i64,
        dir_of: impl Fn(i64) -> String,
    ) -> Result<RunRow> {
        self.create_run_within(usize::MAX, name, tags, config, steps, dir_of)
            .await
    }

    /// [`Store::create_run`], refused ([`StorageError::TooManyRuns`]) if it would put more than
    /// `cap` runs queued or running.
    pub async fn create_run_within(
        &self,
        cap: usize,
        name: Option<&str>,
        tags: &[String],
        config: &TrainConfig,
        steps: i64,
        dir_of: impl Fn(i64) -> String,
    ) -> Result<RunRow> {
        let mut tx = self.begin_events().await?;
        let new = NewRun {
            name,
            tags,
            config,
            steps,
            group: None,
        };
        let id = insert_run(&mut tx, &new, None, &dir_of).await?;
        within_cap(&mut tx, cap, 1).await?;
        self.notify_events(&mut tx, id).await?;
        tx.commit().await?;
        Ok(self.run(id).await?.expect("just created"))
    }

    /// Stores a study and its runs, queued, in one transaction: all of them or none.
    pub async fn create_study(
        &self,
        name: &str,
        spec: &serde_json::Value,
        runs: &[NewRun<'_>],
        dir_of: impl Fn(i64) -> String,
    ) -> Result<(StudyRow, Vec<RunRow>)> {
        self.create_study_within(usize::MAX, name, spec, runs, dir_of)
            .await
    }

    /// [`Store::create_study`], refused ([`StorageError::TooManyRuns`]) if its runs would put more
    /// than `cap` runs queued or running.
    pub async fn create_study_within(
        &self,
        cap: usize,
        name: &str,
        spec: &serde_json::Value,
        runs: &[NewRun<'_>],
        dir_of: impl Fn(i64) -> String,
    ) -> Result<(StudyRow, Vec<RunRow>)> {
        let mut tx = self.begin_events().await?;
        let study: i64 =
            sqlx::query("INSERT INTO studies (name, spec) VALUES ($1, $2) RETURNING id")
                .bind(name)
                .bind(spec.to_string())
                .fetch_one(&mut *tx)
                .await?
                .get(0);
        let mut ids = Vec::with_capacity(runs.len());
        for run in runs {
            let id = insert_run(&mut tx, run, Some(study), &dir_of).await?;
            self.notify_events(&mut tx, id).await?;
            ids.push(id);
        }
        within_cap(&mut tx, cap, runs.len()).await?;
        tx.commit().await?;
        let study = self.study(study).await?.expect("just created");
        let mut rows = Vec::with_capacity(ids.len());
        for id in ids {
            rows.extend(self.run(id).await?);
        }
        Ok((study, rows))
    }

    pub async fn study(&self, id: i64) -> Result<Option<StudyRow>> {
        Ok(
            sqlx::query_as("SELECT id, name, spec, created_at FROM studies WHERE id = $1")
                .bind(id)
                .fetch_optional(&self.pool)
                .await?,
        )
    }

    /// Every study's id and name, oldest first.
    pub async fn study_names(&self) -> Result<Vec<(i64, String)>> {
        Ok(sqlx::query_as("SELECT id, name FROM studies ORDER BY id")
            .fetch_all(&self.pool)
            .await?)
    }

    /// Every study, oldest first.
    pub async fn studies(&self) -> Result<Vec<StudyRow>> {
        Ok(
            sqlx::query_as("SELECT id, name, spec, created_at FROM studies ORDER BY id")
                .fetch_all(&self.pool)
                .await?,
        )
    }

    pub async fn run(&self, id: i64) -> Result<Option<RunRow>> {
        Ok(sqlx::query_as(&format!(
            "SELECT {RUN_COLUMNS} FROM runs WHERE id = $1 AND deleting = 0"
        ))
        .bind(id)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// Every run, oldest first.
    pub async fn runs(&self) -> Result<Vec<RunRow>> {
        Ok(self
            .runs_page(&RunFilter::default(), i64::MAX, 0)
            .await?
            .rows)
    }

    /// The runs that pass `filter`, oldest first, paginated, with how many pass.
    pub async fn runs_page(
        &self,
        filter: &RunFilter,
        limit: i64,
        offset: i64,
    ) -> Result<Page<RunRow>> {
        let mut tx = self.pool.begin().await?;
        let rows = sqlx::query_as(&format!(
            "SELECT {RUN_COLUMNS} FROM runs WHERE {} ORDER BY id LIMIT $3 OFFSET $4",
            self.run_filter()
        ))
        .bind(filter.status.map(RunStatus::as_str))
        .bind(filter.tag.as_deref())
        .bind(limit)
        .bind(offset)
        .bind(filter.study)
        .fetch_all(&mut *tx)
        .await?;
        let total = self.count_with(&mut *tx, filter).await?;
        tx.commit().await?;
        Ok(Page { rows, total })
    }

    /// How many runs pass `filter`.
    pub async fn count_runs(&self, filter: &RunFilter) -> Result<i64> {
        self.count_with(&self.pool, filter).await
    }

    /// How many runs pass `filter`, read through `executor` (the pool, or a listing's
    /// transaction).
    async fn count_with<'e>(
        &self,
        executor: impl sqlx::Executor<'e, Database = sqlx::Any>,
        filter: &RunFilter,
    ) -> Result<i64> {
        Ok(sqlx::query(&format!(
            "SELECT COUNT(*) FROM runs WHERE {}",
            self.run_filter()
        ))
        .bind(filter.status.map(RunStatus::as_str))
        .bind(filter.tag.as_deref())
        .bind(None::<i64>)
        .bind(None::<i64>)
        .bind(filter.study)
        .fetch_one(executor)
        .await?
        .get(0))
    }

    /// Marks a run for deletion once its thread stops: from now on it is not listed or found.
    pub async fn mark_deleting(&self, id: i64) -> Result<()> {
        sqlx::query("UPDATE runs SET deleting = 1 WHERE id = $1")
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
        for table in ["events", "metrics", "molecules", "modes", "run_summaries"] {
            sqlx::query(&format!("DELETE FROM {table} WHERE run_id = $1"))
                .bind(id)
                .execute(&mut *tx)
                .await?;
        }
        let deleted = sqlx::query("DELETE FROM runs WHERE id = $1")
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
        let mut tx = self.begin_events().await?;
        let step: i64 = sqlx::query(&format!(
            "UPDATE runs SET status = $1, error = $2, updated_at = {} WHERE id = $3 RETURNING step",
            self.dialect.now()
        ))
        .bind(status.as_str())
        .bind(error)
        .bind(id)
        .fetch_one(&mut *tx)
        .await?
        .get(0);
        insert_status(&mut tx, id, step, status).await?;
        self.notify_events(&mut tx, id).await?;
        tx.commit().await?;
        Ok(())
    }

    /// Sets a run's target number of steps (resume to more steps), in its stored configuration
    /// too: `steps` and `config.steps` never disagree; and with `max_oracle_calls`, its oracle
    /// budget (resume to a larger one).
    ///
    /// The read and the write are separate statements, the write conditional on the configuration
    /// read (compare and swap, retried if another writer changed it): a read-then-write transaction
    /// on SQLite fails at once with "database is locked" when another connection commits between
    /// its read and its write (the busy timeout does not apply to that upgrade).
    pub async fn set_run_limits(
        &self,
        id: i64,
        steps: i64,
        max_oracle_calls: Option<i64>,
    ) -> Result<()> {
        loop {
            let stored: Option<String> = sqlx::query("SELECT config FROM runs WHERE id = $1")
                .bind(id)
                .fetch_optional(&self.pool)
                .await?
                .map(|r| r.get(0));
            let Some(stored) = stored else {
                return Ok(());
            };
            let mut config: serde_json::Value = serde_json::from_str(&stored)?;
            config["steps"] = steps.into();
            if let Some(budget) = max_oracle_calls {
                config["max_oracle_calls"] = budget.into();
            }
            let swapped = sqlx::query(
                "UPDATE runs SET steps = $1, config = $2 WHERE id = $3 AND config = $4",
            )
            .bind(steps)
            .bind(config.to_string())
            .bind(id)
            .bind(&stored)
            .execute(&self.pool)
            .await?
            .rows_affected();
            if swapped == 1 {
                return Ok(());
            }
        }
    }
}

/// A run to store: what `create_run` takes, and for a study's run its group there.
#[derive(Debug, Clone, Copy)]
pub struct NewRun<'a> {
    pub name: Option<&'a str>,
    pub tags: &'a [String],
    pub config: &'a TrainConfig,
    pub steps: i64,
    /// Its group in the study (`create_study`), the runs that differ only in their seed.
    pub group: Option<&'a str>,
}

/// A stored study: its name and the study file it was made from (as JSON).
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct StudyRow {
    pub id: i64,
    pub name: String,
    #[schema(value_type = Object)]
    pub spec: serde_json::Value,
    pub created_at: String,
}

impl FromRow<'_, AnyRow> for StudyRow {
    fn from_row(row: &AnyRow) -> sqlx::Result<Self> {
        Ok(StudyRow {
            id: row.try_get("id")?,
            name: row.try_get("name")?,
            spec: json_column(row, "spec")?,
            created_at: row.try_get("created_at")?,
        })
    }
}

/// Inserts a queued run (of `study`, if any) and its `queued` event; its id.
/// Refuses the transaction's `adding` new runs if, with them, more than `cap` runs are queued or
/// running. Called after the inserts: on SQLite the first insert took the database's one write
/// lock, on PostgreSQL [`Store::begin_events`] took the event log's, so no other creation can commit
/// between this count and the commit (the transaction is rolled back when dropped).
async fn within_cap(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    cap: usize,
    adding: usize,
) -> Result<()> {
    let unfinished: i64 = sqlx::query(
        "SELECT COUNT(*) FROM runs WHERE deleting = 0 AND status IN ('queued', 'running')",
    )
    .fetch_one(&mut **tx)
    .await?
    .get(0);
    if usize::try_from(unfinished).unwrap_or(usize::MAX) > cap {
        return Err(StorageError::TooManyRuns {
            unfinished: unfinished - adding as i64,
            adding,
            cap,
        });
    }
    Ok(())
}

async fn insert_run(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    run: &NewRun<'_>,
    study: Option<i64>,
    dir_of: &impl Fn(i64) -> String,
) -> Result<i64> {
    let id: i64 = sqlx::query("INSERT INTO runs (name, tags, config, status, steps, dir, study_id, study_group) VALUES ($1, $2, $3, 'queued', $4, '', $5, $6) RETURNING id")
        .bind(run.name)
        .bind(serde_json::to_string(run.tags)?)
        .bind(serde_json::to_string(run.config)?)
        .bind(run.steps)
        .bind(study)
        .bind(run.group)
        .fetch_one(&mut **tx)
        .await?
        .get(0);
    sqlx::query("UPDATE runs SET dir = $1 WHERE id = $2")
        .bind(dir_of(id))
        .bind(id)
        .execute(&mut **tx)
        .await?;
    insert_status(tx, id, 0, RunStatus::Queued).await?;
    Ok(id)
}
