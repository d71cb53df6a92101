//! The service's database: runs, their event log, metrics, molecules and modes, jobs and their
//! results (migrations/). SQLite through sqlx, with plain SQL that PostgreSQL also accepts apart from
//! the placeholders and `INSERT OR IGNORE` (ON CONFLICT DO NOTHING there).
//!
//! Writes that a client may see are committed before anyone is told about them: an iteration's
//! metrics, molecules, modes and their events go in one transaction, and the streams read the events
//! table. Re-inserting an iteration (re-run from a checkpoint after a crash, deterministic) is a no-op.

use std::path::Path;
use std::str::FromStr;

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::SqlitePool;

mod events;
mod jobs;
mod runs;

pub mod fixture;

pub use events::{EventRow, IterationRecord, ModeRow, MoleculeFilter, MoleculeOrder, MoleculeRow};
pub use jobs::{JobRow, JobSpec, JobStatus};
pub use runs::{NewRun, RunFilter, RunRow, RunStatus, StudyRow};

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

/// One page of a listing and the number of rows of all its pages, read in one transaction so that
/// the two agree.
#[derive(Debug)]
pub struct Page<T> {
    pub rows: Vec<T>,
    pub total: i64,
}

/// The database handle (cheap to clone). Its methods are grouped by table: runs.rs, events.rs
/// (what iterations write), jobs.rs.
#[derive(Debug, Clone)]
pub struct Store {
    pool: SqlitePool,
}

impl Store {
    /// Opens (creating if needed) the SQLite database at `path` and applies the migrations.
    pub async fn open(path: &Path) -> Result<Self> {
        // FULL: a committed transaction survives a power cut, not only a killed process.
        Self::open_with(path, SqliteSynchronous::Full).await
    }

    /// [`Store::open`] for bulk loads (fixtures): a commit survives a killed process but not a
    /// power cut, and costs no flush to disk.
    pub async fn open_for_bulk_load(path: &Path) -> Result<Self> {
        Self::open_with(path, SqliteSynchronous::Normal).await
    }

    async fn open_with(path: &Path, synchronous: SqliteSynchronous) -> Result<Self> {
        let options = SqliteConnectOptions::from_str(&format!("sqlite://{}", path.display()))?
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(synchronous)
            .busy_timeout(std::time::Duration::from_secs(10));
        let pool = SqlitePoolOptions::new()
            .max_connections(8)
            .connect_with(options)
            .await?;
        sqlx::migrate!("./migrations").run(&pool).await?;
        Ok(Store { pool })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::{NewMode, TrainConfig};

    #[tokio::test]
    async fn iterations_are_stored_once_with_their_events() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("db.sqlite")).await.unwrap();
        let run = store
            .create_run(None, &[], &TrainConfig::default(), 3, |id| {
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
            modes: vec![NewMode {
                step: 1,
                threshold: 0.4,
                smiles: "CC".into(),
                reward: 0.5,
            }],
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
        // The progress stream leaves molecules and modes out.
        let progress: Vec<(i64, String)> = store
            .progress_after(0, 100)
            .await
            .unwrap()
            .into_iter()
            .map(|e| (e.run, e.kind))
            .collect();
        assert_eq!(
            progress,
            [
                (run.id, "status".to_owned()),
                (run.id, "metrics".to_owned())
            ]
        );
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
        let progress = store.progress_after(events[0].id, 100).await.unwrap();
        assert_eq!(progress.len(), 1);
        assert_eq!(progress[0].data["status"], "finished");
        assert_eq!(store.run(run.id).await.unwrap().unwrap().step, 1);
    }

    #[tokio::test]
    async fn runs_are_filtered_renamed_by_their_steps_and_deleted_whole() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("db.sqlite")).await.unwrap();
        let config = TrainConfig {
            steps: 3,
            ..TrainConfig::default()
        };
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
            ..RunFilter::default()
        };
        assert_eq!(
            ids(store.runs_page(&finished, 10, 0).await.unwrap().rows),
            [b.id]
        );
        let tagged = RunFilter {
            tag: Some("α=1".into()),
            ..RunFilter::default()
        };
        assert_eq!(
            ids(store.runs_page(&tagged, 10, 0).await.unwrap().rows),
            [a.id]
        );
        assert_eq!(store.count_runs(&RunFilter::default()).await.unwrap(), 2);
        let second = store.runs_page(&RunFilter::default(), 1, 1).await.unwrap();
        assert_eq!((ids(second.rows), second.total), (vec![b.id], 2));

        store.set_run_steps(a.id, 7).await.unwrap();
        let a = store.run(a.id).await.unwrap().unwrap();
        assert_eq!((a.steps, a.config.steps), (7, 7));

        let it = IterationRecord {
            step: 1,
            metrics: serde_json::json!({"step": 1}),
            molecules: vec![],
            modes: vec![NewMode {
                step: 1,
                threshold: 0.4,
                smiles: "CC".into(),
                reward: 0.5,
            }],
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

    /// A status this build does not know (a newer build's, or a hand edit) is an error, not a
    /// failed run.
    #[tokio::test]
    async fn unknown_stored_statuses_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("db.sqlite")).await.unwrap();
        let run = store
            .create_run(None, &[], &TrainConfig::default(), 3, |id| {
                format!("runs/{id}")
            })
            .await
            .unwrap();
        let spec = JobSpec::Score {
            smiles: vec!["CC".into()],
        };
        let job = store.create_job(&spec).await.unwrap();
        sqlx::query("UPDATE runs SET status = 'paused'")
            .execute(&store.pool)
            .await
            .unwrap();
        sqlx::query("UPDATE jobs SET status = 'paused'")
            .execute(&store.pool)
            .await
            .unwrap();
        let err = store.run(run.id).await.unwrap_err().to_string();
        assert!(err.contains("paused"), "{err}");
        let err = store.job(job.id).await.unwrap_err().to_string();
        assert!(err.contains("paused"), "{err}");
    }

    /// A study and its runs go in together, each run with its group; its runs list by study,
    /// and deleting a run takes its stored summary along.
    #[tokio::test]
    async fn studies_store_their_runs_with_their_groups() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("db.sqlite")).await.unwrap();
        let loose = store
            .create_run(None, &[], &TrainConfig::default(), 3, |id| {
                format!("runs/{id}")
            })
            .await
            .unwrap();
        let config = TrainConfig::default();
        let tags = ["study:s".to_owned()];
        let planned: Vec<NewRun> = ["tb-seed0", "tb-seed1", "pcl-seed0"]
            .iter()
            .map(|name| NewRun {
                name: Some(name),
                tags: &tags,
                config: &config,
                steps: 3,
                group: Some(&name[..name.len() - 6]),
            })
            .collect();
        let spec = serde_json::json!({"name": "s"});
        let (study, runs) = store
            .create_study("s", &spec, &planned, |id| format!("runs/{id}"))
            .await
            .unwrap();
        assert_eq!((study.name.as_str(), &study.spec), ("s", &spec));
        let groups: Vec<_> = runs.iter().map(|r| r.study_group.as_deref()).collect();
        assert_eq!(groups, [Some("tb"), Some("tb"), Some("pcl")]);
        assert!(runs
            .iter()
            .all(|r| r.study_id == Some(study.id) && r.status == RunStatus::Queued));
        assert_eq!(loose.study_id, None);
        let of_study = RunFilter {
            study: Some(study.id),
            ..RunFilter::default()
        };
        assert_eq!(store.runs_page(&of_study, 10, 0).await.unwrap().total, 3);
        assert_eq!(store.count_runs(&of_study).await.unwrap(), 3);
        assert_eq!(store.studies().await.unwrap().len(), 1);
        let summary = crate::study::RunSummary::from_molecules(&[]);
        store.put_summary(runs[0].id, &summary).await.unwrap();
        assert!(store.summary(runs[0].id).await.unwrap().is_some());
        assert!(store.delete_run(runs[0].id).await.unwrap());
        assert!(store.summary(runs[0].id).await.unwrap().is_none());
    }
}
