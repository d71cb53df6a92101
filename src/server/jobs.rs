//! `/api/jobs`: batch scoring of SMILES and evaluation of a run (sampling n molecules), run off the
//! async runtime; results are stored as they come and a job interrupted by a crash continues.

use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Deserialize;

use super::error::{ApiError, ApiPath, ApiQuery, ErrorBody, JsonBody};
use super::AppState;
use crate::storage::JobRow;

/// Most SMILES per score job and most molecules per evaluate job.
pub const MAX_JOB_ITEMS: usize = 10_000;

/// A job: score these SMILES, or sample and score `n` molecules from a run.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum JobRequest {
    Score { smiles: Vec<String> },
    Evaluate { run: i64, n: usize },
}

#[utoipa::path(post, path = "/api/jobs", request_body = JobRequest,
    responses((status = 202, body = JobRow), (status = 400, body = ErrorBody), (status = 404, body = ErrorBody), (status = 409, body = ErrorBody)))]
pub async fn create(
    State(s): State<AppState>,
    JsonBody(req): JsonBody<JobRequest>,
) -> Result<(StatusCode, Json<JobRow>), ApiError> {
    let (kind, input, total) = match &req {
        JobRequest::Score { smiles } => {
            if smiles.is_empty() || smiles.len() > MAX_JOB_ITEMS {
                return Err(ApiError::bad_request(format!(
                    "a score job takes 1 to {MAX_JOB_ITEMS} SMILES, got {}",
                    smiles.len()
                )));
            }
            (
                "score",
                serde_json::json!({ "smiles": smiles }),
                smiles.len(),
            )
        }
        JobRequest::Evaluate { run, n } => {
            if !(1..=MAX_JOB_ITEMS).contains(n) {
                return Err(ApiError::bad_request(format!(
                    "an evaluate job samples 1 to {MAX_JOB_ITEMS} molecules, got {n}"
                )));
            }
            let found = super::runs::find(&s, *run).await?;
            if crate::train::Trainer::checkpoint_step(std::path::Path::new(&found.dir)).is_none() {
                return Err(ApiError::conflict(format!(
                    "run {run} has no checkpoint yet"
                )));
            }
            ("evaluate", serde_json::json!({ "run": run, "n": n }), *n)
        }
    };
    let job = s.store.create_job(kind, &input, total as i64).await?;
    s.executor
        .launch_job(job.clone(), s.config.data_dir.clone());
    Ok((StatusCode::ACCEPTED, Json(job)))
}

#[utoipa::path(get, path = "/api/jobs/{id}", responses((status = 200, body = JobRow), (status = 404, body = ErrorBody)))]
pub async fn get(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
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
pub struct ResultsQuery {
    pub limit: Option<i64>,
    pub offset: Option<i64>,
    /// `json` (default) or `csv`.
    pub format: Option<String>,
}

/// A job's results in input order, paginated; `format=csv` for CSV.
#[utoipa::path(get, path = "/api/jobs/{id}/results", params(ResultsQuery),
    responses((status = 200, body = Vec<Object>), (status = 400, body = ErrorBody), (status = 404, body = ErrorBody)))]
pub async fn results(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(q): ApiQuery<ResultsQuery>,
) -> Result<Response, ApiError> {
    let page = super::runs::Page {
        limit: q.limit,
        offset: q.offset,
        order: None,
    };
    let (limit, offset) = page.bounds()?;
    find(&s, id).await?;
    let rows = s.store.job_results(id, limit, offset).await?;
    match q.format.as_deref() {
        None | Some("json") => Ok(Json(rows).into_response()),
        Some("csv") => {
            let mut out = csv::Writer::from_writer(Vec::new());
            out.write_record(["index", "input", "smiles", "reward", "proxy_raw", "error"])
                .map_err(ApiError::internal)?;
            let field = |v: &serde_json::Value, k: &str| match &v[k] {
                serde_json::Value::Null => String::new(),
                serde_json::Value::String(s) => s.clone(),
                other => other.to_string(),
            };
            for r in &rows {
                out.write_record(
                    ["index", "input", "smiles", "reward", "proxy_raw", "error"]
                        .map(|k| field(r, k)),
                )
                .map_err(ApiError::internal)?;
            }
            let body = out.into_inner().map_err(ApiError::internal)?;
            Ok(([(header::CONTENT_TYPE, "text/csv")], body).into_response())
        }
        Some(other) => Err(ApiError::bad_request(format!(
            "format must be `json` or `csv`, got `{other}`"
        ))),
    }
}
