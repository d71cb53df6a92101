//! The `runs` table: a run's configuration, status, progress, directory, name and tags, and its
//! deletion mark.

use serde::{Deserialize, Serialize};

use sqlx::Row;

use super::events::insert_status;
use super::{Page, Result, Store};
use crate::train::TrainConfig;

/// A run's lifecycle (the `status` events carry the same names). Stored as its name; a name not
/// listed here is a decoding error, never taken for another status.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, sqlx::Type, utoipa::ToSchema,
)]
#[serde(rename_all = "lowercase")]
#[sqlx(rename_all = "lowercase")]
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

    /// No further events follow this status unless the run is resumed.
    pub fn is_final(self) -> bool {
        matches!(
            self,
            RunStatus::Finished | RunStatus::Failed | RunStatus::Stopped | RunStatus::Interrupted
        )
    }
}

/// A stored run.
#[derive(Debug, Clone, Serialize, sqlx::FromRow, utoipa::ToSchema)]
pub struct RunRow {
    pub id: i64,
    /// The name given at launch, if any.
    pub name: Option<String>,
    /// Free-form labels given at launch.
    #[sqlx(json)]
    pub tags: Vec<String>,
    /// The resolved training configuration (every key of `fragflow train --config`).
    #[sqlx(json)]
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
}

/// Which runs a listing returns: all, or those with this status, this tag and/or of this study.
#[derive(Debug, Clone, Default)]
pub struct RunFilter {
    pub status: Option<RunStatus>,
    pub tag: Option<String>,
    pub study: Option<i64>,
}

const RUN_COLUMNS: &str = "id, name, tags, config, status, step, steps, dir, error, created_at, \
     updated_at, study_id, study_group";
const RUN_FILTER: &str = "deleting = 0 AND (?1 IS NULL OR status = ?1) AND \
     (?2 IS NULL OR EXISTS (SELECT 1 FROM json_each(runs.tags) WHERE value = ?2)) AND \
     (?5 IS NULL OR study_id = ?5)";

impl Store {
    /// Stores a new queued run (and its `queued` event); `dir_of` gives its directory from its id.
    pub async fn create_run(
        &self,
        name: Option<&str>,
        tags: &[String],
        config: &TrainConfig,
        steps: i64,
        dir_of: impl Fn(i64) -> String,
    ) -> Result<RunRow> {
        let mut tx = self.pool.begin().await?;
        let new = NewRun {
            name,
            tags,
            config,
            steps,
            group: None,
        };
        let id = insert_run(&mut tx, &new, None, &dir_of).await?;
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
        let mut tx = self.pool.begin().await?;
        let study: i64 = sqlx::query("INSERT INTO studies (name, spec) VALUES (?, ?) RETURNING id")
            .bind(name)
            .bind(spec.to_string())
            .fetch_one(&mut *tx)
            .await?
            .get(0);
        let mut ids = Vec::with_capacity(runs.len());
        for run in runs {
            ids.push(insert_run(&mut tx, run, Some(study), &dir_of).await?);
        }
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
            sqlx::query_as("SELECT id, name, spec, created_at FROM studies WHERE id = ?")
                .bind(id)
                .fetch_optional(&self.pool)
                .await?,
        )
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
            "SELECT {RUN_COLUMNS} FROM runs WHERE id = ? AND deleting = 0"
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
            "SELECT {RUN_COLUMNS} FROM runs WHERE {RUN_FILTER} ORDER BY id LIMIT ?3 OFFSET ?4"
        ))
        .bind(filter.status)
        .bind(filter.tag.as_deref())
        .bind(limit)
        .bind(offset)
        .bind(filter.study)
        .fetch_all(&mut *tx)
        .await?;
        let total = sqlx::query(&format!("SELECT COUNT(*) FROM runs WHERE {RUN_FILTER}"))
            .bind(filter.status)
            .bind(filter.tag.as_deref())
            .bind(None::<i64>)
            .bind(None::<i64>)
            .bind(filter.study)
            .fetch_one(&mut *tx)
            .await?
            .get(0);
        tx.commit().await?;
        Ok(Page { rows, total })
    }

    /// How many runs pass `filter`.
    pub async fn count_runs(&self, filter: &RunFilter) -> Result<i64> {
        Ok(
            sqlx::query(&format!("SELECT COUNT(*) FROM runs WHERE {RUN_FILTER}"))
                .bind(filter.status)
                .bind(filter.tag.as_deref())
                .bind(None::<i64>)
                .bind(None::<i64>)
                .bind(filter.study)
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
        for table in ["events", "metrics", "molecules", "modes", "run_summaries"] {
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
            .bind(status)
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
#[derive(Debug, Clone, Serialize, sqlx::FromRow, utoipa::ToSchema)]
pub struct StudyRow {
    pub id: i64,
    pub name: String,
    #[sqlx(json)]
    #[schema(value_type = Object)]
    pub spec: serde_json::Value,
    pub created_at: String,
}

/// Inserts a queued run (of `study`, if any) and its `queued` event; its id.
async fn insert_run(
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    run: &NewRun<'_>,
    study: Option<i64>,
    dir_of: &impl Fn(i64) -> String,
) -> Result<i64> {
    let id: i64 = sqlx::query("INSERT INTO runs (name, tags, config, status, steps, dir, study_id, study_group) VALUES (?, ?, ?, 'queued', ?, '', ?, ?) RETURNING id")
        .bind(run.name)
        .bind(serde_json::to_string(run.tags)?)
        .bind(serde_json::to_string(run.config)?)
        .bind(run.steps)
        .bind(study)
        .bind(run.group)
        .fetch_one(&mut **tx)
        .await?
        .get(0);
    sqlx::query("UPDATE runs SET dir = ? WHERE id = ?")
        .bind(dir_of(id))
        .bind(id)
        .execute(&mut **tx)
        .await?;
    insert_status(tx, id, 0, RunStatus::Queued).await?;
    Ok(id)
}
