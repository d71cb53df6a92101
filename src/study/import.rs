//! A study directory (the --out of `fragflow study`, or committed results) into the service's
//! database, so that the dashboard compares its runs: a study of the service with each run's
//! configuration, every metrics line, its modes and its summary (committed results have no
//! molecules; the summary holds what the report reads of them). Runs are tagged `study:NAME`, and keep the
//! study's run names and groups.

use std::io::BufRead;
use std::path::Path;

use crate::run_dir::RunDir;
use crate::storage::{IterationRecord, NewRun, RunFilter, RunStatus, StorageError, Store};
use crate::train::NewMode;

use super::{Report, StudyError};

#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error(transparent)]
    Study(#[from] StudyError),
    #[error(transparent)]
    Storage(#[from] StorageError),
    #[error("{path}: {source}")]
    Io {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("{path} line {line}: {source}")]
    Json {
        path: std::path::PathBuf,
        line: usize,
        source: serde_json::Error,
    },
    #[error(
        "study {0:?} is in the database already (runs tagged study:{0}); delete those runs first"
    )]
    AlreadyImported(String),
}

/// Imports the study in `dir`; `dir_of` names a new run's directory from its id (where the
/// service would keep its checkpoints; an imported run has none). Returns the new run ids.
pub async fn import_study(
    store: &Store,
    dir: &Path,
    dir_of: impl Fn(i64) -> String,
) -> Result<Vec<i64>, ImportError> {
    let report = Report::load(dir)?;
    let tag = format!("study:{}", report.record.name);
    let filter = RunFilter {
        tag: Some(tag.clone()),
        ..RunFilter::default()
    };
    if store.count_runs(&filter).await? > 0 {
        return Err(ImportError::AlreadyImported(report.record.name));
    }
    let tags = [tag];
    let planned: Vec<NewRun> = report
        .runs
        .iter()
        .map(|run| NewRun {
            name: Some(&run.run.name),
            tags: &tags,
            config: &run.config,
            steps: run.run.steps as i64,
            group: Some(&run.run.group),
        })
        .collect();
    // The study as the service keeps it: for an imported one, its study.json.
    let spec = serde_json::to_value(&report.record).map_err(|source| ImportError::Json {
        path: dir.join(super::StudyRecord::FILE),
        line: 0,
        source,
    })?;
    let (_, rows) = store
        .create_study(&report.record.name, &spec, &planned, dir_of)
        .await?;
    let mut ids = Vec::new();
    for (run, row) in report.runs.iter().zip(&rows) {
        let run_dir = RunDir::new(dir.join(&run.run.name));
        let metrics = run_dir.file(RunDir::METRICS);
        // Each mode goes in with the iteration that found it (a run without modes.jsonl has none).
        let modes_file = run_dir.file(RunDir::MODES);
        let mut modes: std::collections::BTreeMap<usize, Vec<NewMode>> = Default::default();
        if modes_file.is_file() {
            for (i, line) in read_lines(&modes_file)?.iter().enumerate() {
                let mode: NewMode =
                    serde_json::from_str(line).map_err(|source| ImportError::Json {
                        path: modes_file.clone(),
                        line: i + 1,
                        source,
                    })?;
                modes.entry(mode.step).or_default().push(mode);
            }
        }
        // The report's rows are the run's first lines in step order; the same lines go in whole.
        for (i, line) in read_lines(&metrics)?
            .into_iter()
            .take(run.metrics.len())
            .enumerate()
        {
            let value: serde_json::Value =
                serde_json::from_str(&line).map_err(|source| ImportError::Json {
                    path: metrics.clone(),
                    line: i + 1,
                    source,
                })?;
            let record = IterationRecord {
                step: i as i64 + 1,
                metrics: value,
                molecules: Vec::new(),
                modes: modes.remove(&(i + 1)).unwrap_or_default(),
            };
            store.insert_iteration(row.id, &record).await?;
        }
        store.put_summary(row.id, &run.summary).await?;
        // An unfinished study run is imported stopped: the service must not try to resume it
        // (it has no checkpoint here).
        let status = match run.run.status {
            super::RunStatus::Finished => RunStatus::Finished,
            super::RunStatus::Failed => RunStatus::Failed,
            _ => RunStatus::Stopped,
        };
        store.set_run_status(row.id, status, None).await?;
        ids.push(row.id);
    }
    Ok(ids)
}

fn read_lines(path: &Path) -> Result<Vec<String>, ImportError> {
    let io = |source| ImportError::Io {
        path: path.to_owned(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    std::io::BufReader::new(file)
        .lines()
        .collect::<Result<_, _>>()
        .map_err(io)
}
