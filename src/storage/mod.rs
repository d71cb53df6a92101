//! The service's database: runs, their event log, metrics, molecules and modes, jobs and their
//! results, studies, and the external scorers' verdicts (the score cache). SQLite (embedded, the default) or PostgreSQL (shared by several API servers and
//! workers), through sqlx's `Any` driver: one set of queries in the SQL both accept (`$N`
//! placeholders, `ON CONFLICT`, `RETURNING`), with the few differences in [`Dialect`], and one
//! migration set per engine (migrations/sqlite, migrations/postgres) with the same tables and keys.
//!
//! Writes that a client may see are committed before anyone is told about them: an iteration's
//! metrics, molecules, modes and their events go in one transaction, and the streams read the events
//! table. Re-inserting an iteration (re-run from a checkpoint after a crash, deterministic) is a no-op.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

use sqlx::any::{AnyConnectOptions, AnyPoolOptions, AnyRow};
use sqlx::sqlite::SqliteConnectOptions;
use sqlx::{AnyPool, ConnectOptions, Executor, Row};

mod events;
mod jobs;
mod leases;
mod runs;
mod scores;
mod status;

pub use events::{EventRow, IterationRecord, ModeRow, MoleculeFilter, MoleculeOrder, MoleculeRow};
pub use jobs::{JobRow, JobSpec, JobStatus};
pub use leases::HeldRun;
pub use runs::{NewRun, RunFilter, RunRow, StudyRow};
pub use scores::DatabaseScores;
pub use status::RunStatus;

#[derive(Debug, thiserror::Error)]
pub enum StorageError {
    #[error("database: {0}")]
    Database(#[from] sqlx::Error),
    #[error("database migration: {0}")]
    Migration(#[from] sqlx::migrate::MigrateError),
    #[error("stored JSON: {0}")]
    Json(#[from] serde_json::Error),
    #[error("creating {path}: {source}")]
    Directory {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("stored {what} {value:?} is not one this build knows")]
    Unknown { what: &'static str, value: String },
    /// Creating these runs would put more than the cap queued or running (checked in the creating
    /// transaction, so concurrent creations cannot pass it together).
    #[error("{unfinished} runs are queued or running and {adding} more would exceed the limit of {cap}; stop one or wait")]
    TooManyRuns {
        unfinished: i64,
        adding: usize,
        cap: usize,
    },
}

pub type Result<T> = std::result::Result<T, StorageError>;

/// One page of a listing and the number of rows of all its pages, read in one transaction so that
/// the two agree.
#[derive(Debug)]
pub struct Page<T> {
    pub rows: Vec<T>,
    pub total: i64,
}

/// Where the database is (`--db`): a SQLite file, or a PostgreSQL server
/// (`postgres://user[:password]@host[:port]/database[?...]`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Database {
    Sqlite(PathBuf),
    Postgres(String),
}

impl FromStr for Database {
    type Err = std::convert::Infallible;

    /// A `postgres://` or `postgresql://` URL names a server; `sqlite://PATH` or any other text is a
    /// SQLite file's path, taken whole.
    fn from_str(text: &str) -> std::result::Result<Self, Self::Err> {
        if text.starts_with("postgres://") || text.starts_with("postgresql://") {
            Ok(Database::Postgres(text.to_owned()))
        } else {
            let path = text.strip_prefix("sqlite://").unwrap_or(text);
            Ok(Database::Sqlite(PathBuf::from(path)))
        }
    }
}

impl fmt::Display for Database {
    /// The location without its password (what logs and errors show).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Database::Sqlite(path) => write!(f, "{}", path.display()),
            Database::Postgres(url) => match url::Url::parse(url) {
                Ok(mut url) if url.password().is_some() => {
                    let _ = url.set_password(Some("***"));
                    write!(f, "{url}")
                }
                Ok(url) => write!(f, "{url}"),
                Err(_) => write!(f, "a PostgreSQL URL that does not parse"),
            },
        }
    }
}

/// The SQL that differs between the two engines.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dialect {
    Sqlite,
    Postgres,
}

impl Dialect {
    /// The current time as the stored text, ISO 8601 in UTC with milliseconds.
    fn now(self) -> &'static str {
        match self {
            Dialect::Sqlite => "strftime('%Y-%m-%dT%H:%M:%fZ', 'now')",
            Dialect::Postgres => {
                r#"to_char(clock_timestamp() AT TIME ZONE 'UTC', 'YYYY-MM-DD"T"HH24:MI:SS.MS"Z"')"#
            }
        }
    }

    /// True when the JSON array of strings in `column` holds the text parameter `param`.
    fn json_array_holds(self, column: &str, param: &str) -> String {
        match self {
            Dialect::Sqlite => {
                format!("EXISTS (SELECT 1 FROM json_each({column}) WHERE value = {param})")
            }
            Dialect::Postgres => format!("jsonb_exists({column}::jsonb, {param})"),
        }
    }

    /// The current time in milliseconds since the Unix epoch, on the database's clock (the one
    /// clock every worker's lease is measured against).
    fn now_ms(self) -> &'static str {
        match self {
            Dialect::Sqlite => "CAST((julianday('now') - 2440587.5) * 86400000 AS INTEGER)",
            Dialect::Postgres => "CAST(EXTRACT(EPOCH FROM clock_timestamp()) * 1000 AS BIGINT)",
        }
    }

    /// What a claim's row lock adds: PostgreSQL lets concurrent claims pass over a row another
    /// transaction is claiming; SQLite's one writer serialises them anyway.
    fn skip_locked(self) -> &'static str {
        match self {
            Dialect::Sqlite => "",
            Dialect::Postgres => "FOR UPDATE SKIP LOCKED",
        }
    }

    /// `value` rounded down to an integer (for values ≥ 0, where SQLite's cast truncates).
    fn floor_nonnegative(self, value: &str) -> String {
        match self {
            Dialect::Sqlite => format!("CAST({value} AS INTEGER)"),
            Dialect::Postgres => format!("CAST(FLOOR({value}) AS BIGINT)"),
        }
    }
}

/// The database handle (cheap to clone). Its methods are grouped by table: runs.rs, events.rs
/// (what iterations write), jobs.rs, scores.rs.
#[derive(Clone)]
pub struct Store {
    pool: AnyPool,
    dialect: Dialect,
    /// PostgreSQL's URL, for the notification listener's own connection (never shown).
    postgres_url: Option<std::sync::Arc<str>>,
}

impl fmt::Debug for Store {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Store")
            .field("dialect", &self.dialect)
            .finish_non_exhaustive()
    }
}

/// The channel on which PostgreSQL writers announce a run's new events (its id as the payload).
const EVENTS_CHANNEL: &str = "fragflow_events";

/// How a SQLite file is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Durability {
    /// A committed transaction survives a power cut, not only a killed process.
    Full,
    /// A commit survives a killed process but not a power cut, and costs no flush to disk.
    BulkLoad,
}

impl Store {
    /// Opens (creating if needed) the SQLite database at `path` and applies the migrations.
    pub async fn open(path: &Path) -> Result<Self> {
        Self::open_sqlite(path, Durability::Full).await
    }

    /// [`Store::open`] for bulk loads (fixtures): a commit survives a killed process but not a
    /// power cut, and costs no flush to disk.
    pub async fn open_for_bulk_load(path: &Path) -> Result<Self> {
        Self::open_sqlite(path, Durability::BulkLoad).await
    }

    /// Connects to `database` (a SQLite file is created if missing, with its directory; a
    /// PostgreSQL database must exist) and applies the migrations.
    pub async fn connect(database: &Database) -> Result<Self> {
        match database {
            Database::Sqlite(path) => {
                if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
                    std::fs::create_dir_all(parent).map_err(|e| StorageError::Directory {
                        path: parent.to_owned(),
                        source: e,
                    })?;
                }
                Self::open(path).await
            }
            Database::Postgres(url) => {
                sqlx::any::install_default_drivers();
                let options = AnyConnectOptions::from_str(url)?;
                let pool = AnyPoolOptions::new()
                    .max_connections(16)
                    .acquire_timeout(Duration::from_secs(30))
                    .connect_with(options)
                    .await?;
                sqlx::migrate!("./migrations/postgres").run(&pool).await?;
                Ok(Store {
                    pool,
                    dialect: Dialect::Postgres,
                    postgres_url: Some(url.as_str().into()),
                })
            }
        }
    }

    async fn open_sqlite(path: &Path, durability: Durability) -> Result<Self> {
        sqlx::any::install_default_drivers();
        let url = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .to_url_lossy();
        let synchronous = match durability {
            Durability::Full => "FULL",
            Durability::BulkLoad => "NORMAL",
        };
        let pool = AnyPoolOptions::new()
            .max_connections(8)
            .after_connect(move |conn, _| {
                Box::pin(async move {
                    conn.execute("PRAGMA journal_mode = WAL").await?;
                    conn.execute(&*format!("PRAGMA synchronous = {synchronous}"))
                        .await?;
                    conn.execute("PRAGMA busy_timeout = 10000").await?;
                    Ok(())
                })
            })
            .connect_with(AnyConnectOptions::from_url(&url)?)
            .await?;
        sqlx::migrate!("./migrations/sqlite").run(&pool).await?;
        Ok(Store {
            pool,
            dialect: Dialect::Sqlite,
            postgres_url: None,
        })
    }

    pub fn dialect(&self) -> Dialect {
        self.dialect
    }

    /// Begins a transaction that appends to the event log. On PostgreSQL it first takes the log's
    /// lock (held until commit), so event ids are committed in the order they are handed out and a
    /// stream reading "id > last seen" never passes one that commits later; SQLite's single writer
    /// gives that already.
    async fn begin_events(&self) -> Result<sqlx::Transaction<'static, sqlx::Any>> {
        let mut tx = self.pool.begin().await?;
        if self.dialect == Dialect::Postgres {
            sqlx::query("SELECT pg_advisory_xact_lock($1)")
                .bind(EVENT_LOG_LOCK)
                .execute(&mut *tx)
                .await?;
        }
        Ok(tx)
    }
}

impl Store {
    /// On PostgreSQL, a listener for the notifications that every writer of events sends (see
    /// [`Store::notify_events`]): what lets a server stream what a worker elsewhere wrote as soon
    /// as it is committed. None on SQLite, whose only writer is this process.
    pub async fn event_listener(&self) -> Result<Option<sqlx::postgres::PgListener>> {
        let Some(url) = &self.postgres_url else {
            return Ok(None);
        };
        let mut listener = sqlx::postgres::PgListener::connect(url).await?;
        listener.listen(EVENTS_CHANNEL).await?;
        Ok(Some(listener))
    }

    /// Announces new events of `run`, delivered when `tx` commits (PostgreSQL; nothing on SQLite).
    async fn notify_events(
        &self,
        tx: &mut sqlx::Transaction<'_, sqlx::Any>,
        run: i64,
    ) -> Result<()> {
        if self.dialect == Dialect::Postgres {
            sqlx::query("SELECT pg_notify($1, $2)")
                .bind(EVENTS_CHANNEL)
                .bind(run.to_string())
                .execute(&mut **tx)
                .await?;
        }
        Ok(())
    }
}

/// A stored name among `all` (a status), by `name_of`; a name this build does not know is an error,
/// never taken for another.
fn by_name<T: Copy>(
    all: &[T],
    name_of: fn(T) -> &'static str,
    what: &'static str,
    name: &str,
) -> Result<T> {
    all.iter()
        .copied()
        .find(|&x| name_of(x) == name)
        .ok_or_else(|| StorageError::Unknown {
            what,
            value: name.to_owned(),
        })
}

/// A status column decoded with `parse` (an unknown name is the column's decoding error).
fn status_column<T>(row: &AnyRow, parse: fn(&str) -> Result<T>) -> sqlx::Result<T> {
    parse(row.try_get("status")?).map_err(|e| sqlx::Error::ColumnDecode {
        index: "status".into(),
        source: e.into(),
    })
}

/// A JSON text column, decoded.
fn json_column<T: serde::de::DeserializeOwned>(row: &AnyRow, column: &str) -> sqlx::Result<T> {
    let text: &str = row.try_get(column)?;
    serde_json::from_str(text).map_err(|e| sqlx::Error::ColumnDecode {
        index: column.into(),
        source: e.into(),
    })
}

/// A nullable column of JSON text: None for NULL.
fn optional_json_column<T: serde::de::DeserializeOwned>(
    row: &AnyRow,
    column: &str,
) -> sqlx::Result<Option<T>> {
    let text: Option<&str> = row.try_get(column)?;
    text.map(|text| {
        serde_json::from_str(text).map_err(|e| sqlx::Error::ColumnDecode {
            index: column.into(),
            source: e.into(),
        })
    })
    .transpose()
}

/// The advisory lock key of the event log (any constant no other code of ours takes).
const EVENT_LOG_LOCK: i64 = 0x0066_7261_676c_6f67; // "fraglog"

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::{NewMode, TrainConfig};

    /// A fresh SQLite store in `dir`, and a fresh PostgreSQL one when a server can start.
    pub(super) async fn test_stores(dir: &Path) -> Vec<Store> {
        let mut stores = vec![Store::open(&dir.join("db.sqlite")).await.unwrap()];
        if let Some(url) = crate::test_support::temp_postgres::fresh_database_for_tests() {
            stores.push(Store::connect(&Database::Postgres(url)).await.unwrap());
        }
        stores
    }

    /// A test that runs its body on each of [`test_stores`].
    macro_rules! on_each_store {
        ($name:ident, $body:ident) => {
            #[tokio::test]
            async fn $name() {
                let dir = tempfile::tempdir().unwrap();
                for store in test_stores(dir.path()).await {
                    let dialect = store.dialect();
                    eprintln!("{} on {dialect:?}", stringify!($name));
                    $body(store).await;
                }
            }
        };
    }

    on_each_store!(
        iterations_are_stored_once_with_their_events,
        iterations_are_stored_once_with_their_events_on
    );
    async fn iterations_are_stored_once_with_their_events_on(store: Store) {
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
                components: None,
            }],
            modes: vec![NewMode {
                step: 1,
                threshold: 0.4,
                smiles: "CC".into(),
                reward: 0.5,
                components: None,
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

    on_each_store!(
        runs_are_filtered_renamed_by_their_steps_and_deleted_whole,
        runs_are_filtered_renamed_by_their_steps_and_deleted_whole_on
    );
    async fn runs_are_filtered_renamed_by_their_steps_and_deleted_whole_on(store: Store) {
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

        store.set_run_limits(a.id, 7, None).await.unwrap();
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
                components: None,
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

    on_each_store!(
        unknown_stored_statuses_are_errors,
        unknown_stored_statuses_are_errors_on
    );
    /// A status this build does not know (a newer build's, or a hand edit) is an error, not a
    /// failed run.
    async fn unknown_stored_statuses_are_errors_on(store: Store) {
        let run = store
            .create_run(None, &[], &TrainConfig::default(), 3, |id| {
                format!("runs/{id}")
            })
            .await
            .unwrap();
        let spec = JobSpec::Score {
            smiles: vec!["CC".into()],
            objective: None,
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

    on_each_store!(
        studies_store_their_runs_with_their_groups,
        studies_store_their_runs_with_their_groups_on
    );
    /// A study and its runs go in together, each run with its group; its runs list by study,
    /// and deleting a run takes its stored summary along.
    async fn studies_store_their_runs_with_their_groups_on(store: Store) {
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
        let summary = crate::train::RunSummary::from_molecules(&[]);
        store.put_summary(runs[0].id, &summary).await.unwrap();
        assert!(store.summary(runs[0].id).await.unwrap().is_some());
        assert!(store.delete_run(runs[0].id).await.unwrap());
        assert!(store.summary(runs[0].id).await.unwrap().is_none());
    }

    on_each_store!(missing_and_present_reals_bind_in_any_order, reals_on);
    /// A missing real (NULL) and a present one go through the same statements in any order: a
    /// molecule without a proxy value, then one with; listings without a reward bound, then with.
    async fn reals_on(store: Store) {
        let run = store
            .create_run(None, &[], &TrainConfig::default(), 9, |id| {
                format!("runs/{id}")
            })
            .await
            .unwrap();
        for step in 1..=6 {
            let molecule = MoleculeRow {
                step,
                seq: 0,
                smiles: "CC".into(),
                reward: 0.5,
                proxy_raw: (step % 2 == 0).then_some(4.0),
                num_frags: 1,
                tree: serde_json::json!({"frags": [1], "edges": []}),
                components: None,
            };
            let it = IterationRecord {
                step,
                metrics: serde_json::json!({ "step": step }),
                molecules: vec![molecule],
                modes: vec![NewMode {
                    step: step as usize,
                    threshold: 0.4,
                    smiles: format!("C{step}"),
                    reward: 0.5,
                    components: None,
                }],
            };
            store.insert_iteration(run.id, &it).await.unwrap();
        }
        for k in 0..6 {
            let filter = MoleculeFilter {
                min_reward: (k % 2 == 1).then_some(0.1),
                ..MoleculeFilter::default()
            };
            let listed = store
                .molecules(run.id, filter, MoleculeOrder::Step, 10, 0)
                .await
                .unwrap();
            let raw: Vec<Option<f64>> = listed.iter().map(|m| m.proxy_raw).collect();
            assert_eq!(raw, [None, Some(4.0), None, Some(4.0), None, Some(4.0)]);
            assert_eq!(store.count_molecules(run.id, filter).await.unwrap(), 6);
            let threshold = (k % 2 == 1).then_some(0.4);
            assert_eq!(store.modes(run.id, threshold).await.unwrap().len(), 6);
        }
    }
}
