//! Studies in the service: the grid of a study file (`fragflow study`'s TOML, or the same keys as
//! JSON) launched as queued runs that remember their study and group; the study with its runs;
//! and its report as a download, written by `fragflow report`'s code from the stored runs.

use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing;
use axum::Json;
use axum::Router;
use serde::{Deserialize, Serialize};

use super::compare::report_of;
use super::error::{ApiError, ApiPath, ApiQuery, ErrorBody, JsonBody, JsonBodyRefusals, NoQuery};
use super::state::{located, AppState};
use crate::run_dir::RunKind;
use crate::storage::{NewRun, RunFilter, RunRow, StudyRow};
use crate::study::figures::write_report;
use crate::study::{kind_of, MoleculeStudy};

/// This resource's routes: `/api/studies`, `/api/studies/{id}`, `/api/studies/{id}/report.tar.gz`.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/api/studies", routing::post(create).get(list))
        .route("/api/studies/{id}", routing::get(get))
        .route("/api/studies/{id}/report.tar.gz", routing::get(report))
}

/// A study to launch: exactly one of `toml` and `study`.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct StudyRequest {
    /// The study file's text, as `fragflow study --config` reads it (name, seeds, [base],
    /// [[methods]] with list-valued keys as grid axes).
    pub toml: Option<String>,
    /// The same study as JSON: `{"name", "seeds", "base", "methods": [...]}`.
    #[schema(value_type = Option<Object>)]
    pub study: Option<serde_json::Value>,
}

impl StudyRequest {
    /// The expanded, validated study and its file as JSON (what is stored).
    fn study(&self) -> Result<(MoleculeStudy, serde_json::Value), ApiError> {
        let invalid = |e: &dyn std::fmt::Display| ApiError::bad_request(format!("study: {e}"));
        let text = match (&self.toml, &self.study) {
            (Some(text), None) => text.clone(),
            (None, Some(json)) => toml::to_string(json).map_err(|e| invalid(&e))?,
            _ => {
                return Err(ApiError::bad_request(
                    "give the study file as `toml` (its text) or as `study` (JSON), not both",
                ))
            }
        };
        if kind_of(&text).map_err(|e| invalid(&e))? == RunKind::Control {
            return Err(ApiError::bad_request(
                "study: the service runs molecule studies; run a control study (kind = \"control\") \
                 with `fragflow study --config FILE`, on this machine or with --slurm",
            ));
        }
        let study = MoleculeStudy::from_toml(&text).map_err(|e| invalid(&e))?;
        let spec: serde_json::Value = toml::from_str(&text).map_err(|e| invalid(&e))?;
        Ok((study, spec))
    }
}

/// A study and where its runs stand.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct StudyView {
    #[serde(flatten)]
    pub study: StudyRow,
    /// Its runs, in the study file's order.
    pub runs: Vec<RunRow>,
    /// How many of its runs have each status.
    #[schema(value_type = Object)]
    pub statuses: std::collections::BTreeMap<String, usize>,
}

async fn view(s: &AppState, study: StudyRow) -> Result<StudyView, ApiError> {
    let filter = RunFilter {
        study: Some(study.id),
        ..RunFilter::default()
    };
    let runs = s.store.runs_page(&filter, i64::MAX, 0).await?.rows;
    let mut statuses = std::collections::BTreeMap::new();
    for run in &runs {
        *statuses.entry(run.status.as_str().to_owned()).or_insert(0) += 1;
    }
    Ok(StudyView {
        study,
        runs,
        statuses,
    })
}

async fn find(s: &AppState, id: i64) -> Result<StudyRow, ApiError> {
    s.store
        .study(id)
        .await?
        .ok_or_else(|| ApiError::not_found(format!("no study {id}")))
}

/// Launches a study: every run of its grid, queued, tagged `study:NAME`, in one transaction.
#[utoipa::path(post, path = "/api/studies", tag = "studies", request_body = StudyRequest,
    responses(
        (status = 201, body = StudyView, description = "Its runs are queued; `Location` is the study",
            headers(("location" = String, description = "/api/studies/{id}"))),
        (status = 400, body = ErrorBody, description = "Not a valid study, or a value no run can use"),
        (status = 403, body = ErrorBody, description = "The objective has a `command` component, and this service does not run them (`serve --allow-external-scorers`)"),
        (status = 429, body = ErrorBody, description = "Its runs would exceed the runs that may be queued or running"),
        (status = 503, body = ErrorBody, description = "The sEH proxy weights are not installed"),
        JsonBodyRefusals))]
pub async fn create(
    State(s): State<AppState>,
    ApiQuery(_no_query): ApiQuery<NoQuery>,
    JsonBody(req): JsonBody<StudyRequest>,
) -> Result<Response, ApiError> {
    let (study, spec) = req.study()?;
    for run in &study.runs {
        s.takes_objective(&run.config.objective)?;
    }
    s.can_execute()?;
    let tags = vec![format!("study:{}", study.name)];
    // A run in the service trains with the server's thread count, as every run here does.
    let configs: Vec<_> = study
        .runs
        .iter()
        .map(|r| crate::train::TrainConfig {
            threads: s.config.threads,
            ..r.config.clone()
        })
        .collect();
    let runs: Vec<NewRun> = study
        .runs
        .iter()
        .zip(&configs)
        .map(|(r, config)| NewRun {
            name: Some(&r.name),
            tags: &tags,
            config,
            steps: config.steps as i64,
            group: Some(&r.group),
        })
        .collect();
    let runs_dir = s.config.data_dir.join("runs");
    let (row, created) = s
        .store
        .create_study_within(s.config.max_queued_runs, &study.name, &spec, &runs, |id| {
            runs_dir.join(id.to_string()).display().to_string()
        })
        .await?;
    for run in &created {
        s.execution.launch(run.clone());
    }
    let location = format!("/api/studies/{}", row.id);
    Ok(located(StatusCode::CREATED, location, view(&s, row).await?))
}

/// A study in a listing: its runs by id only (a study may have thousands; `GET
/// /api/studies/{id}` has them whole).
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct StudySummary {
    #[serde(flatten)]
    pub study: StudyRow,
    /// Its runs' ids, in the study file's order.
    pub runs: Vec<i64>,
    /// How many of its runs have each status.
    #[schema(value_type = Object)]
    pub statuses: std::collections::BTreeMap<String, usize>,
}

/// Every study, oldest first, with its runs' ids and statuses.
#[utoipa::path(get, path = "/api/studies", tag = "studies",
    responses(
        (status = 200, body = Vec<StudySummary>, description = "The studies"),
        (status = 400, body = ErrorBody, description = "Unknown parameter")))]
pub async fn list(
    State(s): State<AppState>,
    ApiQuery(_no_query): ApiQuery<NoQuery>,
) -> Result<Json<Vec<StudySummary>>, ApiError> {
    let mut out = Vec::new();
    for study in s.store.studies().await? {
        let StudyView {
            study,
            runs,
            statuses,
        } = view(&s, study).await?;
        out.push(StudySummary {
            study,
            runs: runs.iter().map(|r| r.id).collect(),
            statuses,
        });
    }
    Ok(Json(out))
}

#[utoipa::path(get, path = "/api/studies/{id}", tag = "studies",
    params(("id" = i64, Path, description = "The study's id")),
    responses(
        (status = 200, body = StudyView, description = "The study and its runs"),
        (status = 400, body = ErrorBody, description = "Unknown parameter or a bad id"),
        (status = 404, body = ErrorBody, description = "No such study")))]
pub async fn get(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(_no_query): ApiQuery<NoQuery>,
) -> Result<Json<StudyView>, ApiError> {
    let study = find(&s, id).await?;
    Ok(Json(view(&s, study).await?))
}

/// The study's report as `fragflow report` writes it (report.md and its PNG figures), from its
/// runs as they are now, in a gzipped tar archive: `<name>-report/report.md`, ...; with study.json
/// and each run's config.toml, metrics.jsonl and summary.json, from which `fragflow report`
/// regenerates it.
#[utoipa::path(get, path = "/api/studies/{id}/report.tar.gz", tag = "studies",
    params(("id" = i64, Path, description = "The study's id")),
    responses(
        (status = 200, content_type = "application/gzip", body = Vec<u8>, description = "The report"),
        (status = 400, body = ErrorBody, description = "Unknown parameter or a bad id"),
        (status = 404, body = ErrorBody, description = "No such study"),
        (status = 409, body = ErrorBody, description = "No run of the study has a step yet")))]
pub async fn report(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(_no_query): ApiQuery<NoQuery>,
) -> Result<Response, ApiError> {
    let study = find(&s, id).await?;
    let runs = view(&s, study.clone()).await?.runs;
    let mut report = report_of(&s, &runs).await?;
    if report.runs.is_empty() {
        return Err(ApiError::conflict(format!(
            "no run of study {id} has a step yet; the report needs at least one"
        )));
    }
    report.record.name = study.name.clone();
    let name = study.name.clone();
    let archive = tokio::task::spawn_blocking(move || -> Result<Vec<u8>, String> {
        let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
        write_report(&report, dir.path()).map_err(|e| e.to_string())?;
        report.write_data(dir.path()).map_err(|e| e.to_string())?;
        let gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
        let mut tar = tar::Builder::new(gz);
        tar.append_dir_all(format!("{name}-report"), dir.path())
            .map_err(|e| e.to_string())?;
        tar.into_inner()
            .and_then(|gz| gz.finish())
            .map_err(|e| e.to_string())
    })
    .await
    .map_err(ApiError::internal)?
    .map_err(ApiError::internal)?;
    let disposition = format!("attachment; filename=\"{}-report.tar.gz\"", study.name);
    Ok((
        [
            (header::CONTENT_TYPE, "application/gzip".to_owned()),
            (header::CONTENT_DISPOSITION, disposition),
        ],
        archive,
    )
        .into_response())
}
