//! `/api/jobs`: batch scoring of SMILES and evaluation of a run (sampling n molecules), run off the
//! async runtime on their own slots (never queued behind training runs); results are stored as they
//! come and a job interrupted by a crash continues.

use axum::extract::State;
use axum::http::StatusCode;
use axum::response::Response;
use axum::routing;
use axum::Json;
use axum::Router;
use serde::{Deserialize, Serialize};

use super::error::{ApiError, ApiPath, ApiQuery, ErrorBody, JsonBody, JsonBodyRefusals, NoQuery};
use super::export::{self, counted, field, paged, PageQuery, PageResponses, Paged};
use super::state::{located, AppState};
use crate::reward::ObjectiveConfig;
use crate::storage::{JobRow, JobSpec, JobStatus};
use crate::whole;

/// This resource's routes: `/api/jobs`, `/api/jobs/{id}`, `/api/jobs/{id}/cancel`, `/api/jobs/{id}/results`.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/api/jobs", routing::post(create).get(list))
        .route("/api/jobs/{id}", routing::get(get).delete(delete))
        .route("/api/jobs/{id}/cancel", routing::post(cancel))
        .route("/api/jobs/{id}/results", routing::get(results))
}

/// Most SMILES per score job and most molecules per evaluate job.
pub const MAX_JOB_ITEMS: usize = 10_000;

/// A job: score these SMILES (each one whole SMILES; anything else is that item's error), or sample
/// and score `n` molecules from a run's latest checkpoint. Stored as given.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum JobRequest {
    Score {
        #[schema(min_items = 1, max_items = 10_000)]
        smiles: Vec<String>,
        /// The objective to score with (README "Your own objective"); the sEH task's without it.
        /// Its results then carry `components` (JSON) or `<name>_raw,<name>_value` columns (CSV).
        objective: Option<ObjectiveConfig>,
    },
    Evaluate {
        #[serde(deserialize_with = "whole::required")]
        run: i64,
        #[serde(deserialize_with = "whole::required")]
        #[schema(minimum = 1, maximum = 10_000)]
        n: usize,
    },
}

impl From<JobRequest> for JobSpec {
    fn from(request: JobRequest) -> Self {
        match request {
            JobRequest::Score { smiles, objective } => JobSpec::Score { smiles, objective },
            JobRequest::Evaluate { run, n } => JobSpec::Evaluate { run, n },
        }
    }
}

/// The CSV columns of a job's results: each a header and the path of its value in a result
/// object (a key, or `components`, a component's name and `raw` or `value`).
fn columns(spec: &JobSpec) -> Vec<(String, Vec<String>)> {
    let plain = |keys: &[&str]| -> Vec<(String, Vec<String>)> {
        keys.iter()
            .map(|k| (k.to_string(), vec![k.to_string()]))
            .collect()
    };
    match spec {
        JobSpec::Evaluate { .. } => plain(&[
            "index",
            "step",
            "smiles",
            "reward",
            "proxy_raw",
            "num_frags",
            "traj_len",
        ]),
        JobSpec::Score { objective, .. } => {
            let mut columns = plain(&["index", "input", "smiles", "reward", "proxy_raw", "error"]);
            for (header, name, part) in objective.iter().flat_map(ObjectiveConfig::value_columns) {
                columns.push((header, vec!["components".into(), name, part.into()]));
            }
            columns
        }
    }
}

#[utoipa::path(post, path = "/api/jobs", tag = "jobs", request_body = JobRequest,
    responses(
        (status = 202, body = JobRow, description = "Queued; `Location` is the job",
            headers(("location" = String, description = "/api/jobs/{id}"))),
        (status = 400, body = ErrorBody, description = "Malformed JSON or too few or many items"),
        (status = 403, body = ErrorBody, description = "The objective has a `command` component, and this service does not run them (`serve --allow-external-scorers`)"),
        (status = 404, body = ErrorBody, description = "Evaluate: no such run"),
        (status = 409, body = ErrorBody, description = "Evaluate: the run has no checkpoint yet"),
        (status = 503, body = ErrorBody, description = "The sEH proxy weights are not installed"),
        JsonBodyRefusals))]
pub async fn create(
    State(s): State<AppState>,
    ApiQuery(_no_query): ApiQuery<NoQuery>,
    JsonBody(req): JsonBody<JobRequest>,
) -> Result<Response, ApiError> {
    match &req {
        JobRequest::Score { smiles, objective } => {
            if smiles.is_empty() || smiles.len() > MAX_JOB_ITEMS {
                return Err(ApiError::bad_request(format!(
                    "a score job takes 1 to {MAX_JOB_ITEMS} SMILES, got {}",
                    smiles.len()
                )));
            }
            if let Some(objective) = objective {
                objective
                    .check()
                    .map_err(|e| ApiError::bad_request(format!("objective: {e}")))?;
                s.takes_objective(objective)?;
            }
        }
        JobRequest::Evaluate { run, n } => {
            if !(1..=MAX_JOB_ITEMS).contains(n) {
                return Err(ApiError::bad_request(format!(
                    "an evaluate job samples 1 to {MAX_JOB_ITEMS} molecules, got {n}"
                )));
            }
            let found = super::runs::find(&s, *run).await?;
            if crate::run_dir::RunDir::new(&found.dir)
                .checkpoint_step()
                .is_none()
            {
                return Err(ApiError::conflict(format!(
                    "run {run} has no checkpoint yet"
                )));
            }
        }
    }
    s.can_execute()?;
    let job = s.store.create_job(&req.into()).await?;
    s.execution.launch_job(job.clone());
    let location = format!("/api/jobs/{}", job.id);
    Ok(located(StatusCode::ACCEPTED, location, job))
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct JobsQuery {
    /// Only jobs with this status.
    pub status: Option<JobStatus>,
}

/// Jobs, oldest first, 1000 a page at most (the default); `X-Total-Count` is the number that pass
/// the filter.
#[utoipa::path(get, path = "/api/jobs", tag = "jobs", params(JobsQuery, PageQuery),
    responses(PageResponses<JobRow>))]
pub async fn list(
    State(s): State<AppState>,
    Paged { page, query: q }: Paged<JobsQuery>,
) -> Result<Response, ApiError> {
    let (limit, offset) = page.listing()?;
    Ok(paged(s.store.jobs_page(q.status, limit, offset).await?))
}

#[utoipa::path(get, path = "/api/jobs/{id}", tag = "jobs", params(("id" = i64, Path, description = "The job's id")),
    responses(
        (status = 200, body = JobRow, description = "The job and its progress"),
        (status = 400, body = ErrorBody, description = "Unknown parameter or bad id"),
        (status = 404, body = ErrorBody, description = "No such job")))]
pub async fn get(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(_no_query): ApiQuery<NoQuery>,
) -> Result<Json<JobRow>, ApiError> {
    Ok(Json(find(&s, id).await?))
}

async fn find(s: &AppState, id: i64) -> Result<JobRow, ApiError> {
    s.store
        .job(id)
        .await?
        .ok_or_else(|| ApiError::not_found(format!("no job {id}")))
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct ResultsQuery {
    /// `json` (default) or `csv`.
    pub format: Option<Format>,
}

#[derive(Debug, Clone, Copy, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    Json,
    Csv,
}

/// A job's results in input order, each with its `index`. JSON is paginated (`X-Total-Count`: the
/// results so far); `format=csv` is all of them (or `limit`, at most 1000, of them), with the job kind's
/// columns: score `index,input,smiles,reward,proxy_raw,error` (and `<name>_raw,<name>_value` per
/// component of its objective), evaluate `index,step,smiles,reward,proxy_raw,num_frags,traj_len`.
#[utoipa::path(get, path = "/api/jobs/{id}/results", tag = "jobs",
    params(("id" = i64, Path, description = "The job's id"), ResultsQuery, PageQuery),
    responses(
        (status = 200, description = "Results: JSON objects, or CSV with format=csv",
            content((Vec<Object> = "application/json"), (String = "text/csv")),
            headers(("x-total-count" = i64, description = "JSON: results stored so far"))),
        (status = 400, body = ErrorBody, description = "Unknown parameter or bad value"),
        (status = 404, body = ErrorBody, description = "No such job")))]
pub async fn results(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    Paged { page, query: q }: Paged<ResultsQuery>,
) -> Result<Response, ApiError> {
    let job = find(&s, id).await?;
    let with_index = |(idx, mut value): (i64, serde_json::Value)| {
        if let Some(object) = value.as_object_mut() {
            object.shift_insert(0, "index".into(), idx.into());
        }
        value
    };
    match q.format.unwrap_or(Format::Json) {
        Format::Json => {
            let (limit, offset) = page.bounds(100, export::MAX_PAGE)?;
            let rows: Vec<serde_json::Value> = s
                .store
                .job_results(id, limit, offset)
                .await?
                .into_iter()
                .map(with_index)
                .collect();
            Ok(counted(rows, job.done))
        }
        Format::Csv => {
            let window = page.window()?;
            let columns: std::sync::Arc<[(String, Vec<String>)]> = columns(&job.input).into();
            let header: Vec<&str> = columns.iter().map(|(h, _)| h.as_str()).collect();
            let store = s.store.clone();
            let paths = columns.clone();
            Ok(export::csv(
                &format!("job-{id}-results.csv"),
                &header,
                window,
                move |offset, limit| {
                    let store = store.clone();
                    let paths = paths.clone();
                    async move {
                        let rows = store.job_results(id, limit, offset).await?;
                        Ok(rows
                            .into_iter()
                            .map(with_index)
                            .map(|v| {
                                paths
                                    .iter()
                                    .map(|(_, path)| {
                                        field(path.iter().try_fold(&v, |v, key| v.get(key)))
                                    })
                                    .collect()
                            })
                            .collect())
                    }
                },
            ))
        }
    }
}

/// Cancels a queued or running job: it stops before its next item (a worker of the fleet before
/// its next chunk of 64) and keeps the results it has; `DELETE /api/jobs/{id}` does the same.
#[utoipa::path(post, path = "/api/jobs/{id}/cancel", tag = "jobs",
    params(("id" = i64, Path, description = "The job's id")),
    responses(
        (status = 200, body = JobRow, description = "Cancelled; its results so far are kept"),
        (status = 400, body = ErrorBody, description = "Unknown parameter or bad id"),
        (status = 401, body = ErrorBody, description = "No or wrong bearer token"),
        (status = 404, body = ErrorBody, description = "No such job"),
        (status = 409, body = ErrorBody, description = "The job is finished, failed or cancelled already")))]
pub async fn cancel(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(_no_query): ApiQuery<NoQuery>,
) -> Result<Json<JobRow>, ApiError> {
    let job = find(&s, id).await?;
    if !s.execution.cancel_job(id).await? {
        return Err(ApiError::conflict(format!(
            "job {id} is {}, not queued or running",
            job.status.as_str()
        )));
    }
    Ok(Json(find(&s, id).await?))
}

/// `DELETE /api/jobs/{id}`: cancels the job as `POST /api/jobs/{id}/cancel` does (a job's row and
/// results stay, as a record of what ran).
#[utoipa::path(delete, path = "/api/jobs/{id}", tag = "jobs",
    params(("id" = i64, Path, description = "The job's id")),
    responses(
        (status = 200, body = JobRow, description = "Cancelled; its results so far are kept"),
        (status = 400, body = ErrorBody, description = "Unknown parameter or bad id"),
        (status = 401, body = ErrorBody, description = "No or wrong bearer token"),
        (status = 404, body = ErrorBody, description = "No such job"),
        (status = 409, body = ErrorBody, description = "The job is finished, failed or cancelled already")))]
pub async fn delete(
    state: State<AppState>,
    id: ApiPath<i64>,
    query: ApiQuery<NoQuery>,
) -> Result<Json<JobRow>, ApiError> {
    cancel(state, id, query).await
}
