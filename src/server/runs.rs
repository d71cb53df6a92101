//! `/api/runs`: launch, list, inspect, stop, resume, sample, and the run's molecules, modes and
//! metrics.

use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::IntoResponse;
use axum::Json;
use serde::Deserialize;

use super::error::{ApiError, ApiPath, ApiQuery, ErrorBody, JsonBody};
use super::AppState;
use crate::storage::{ModeRow, MoleculeRow, RunRow};
use crate::train::{Algo, Generator, Sample, TrainConfig};

/// Most steps a run may ask for, and most trajectories per batch.
pub const MAX_STEPS: usize = 100_000;
pub const MAX_BATCH: usize = 256;
/// Most molecules one sample request or one page returns.
pub const MAX_SAMPLE: usize = 1000;

/// A training run to launch; absent fields take the spec's defaults.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RunRequest {
    #[schema(value_type = String, example = "pcl")]
    pub algo: Algo,
    #[serde(default)]
    pub decoupled: bool,
    /// The reward scale α (PCL, SQL).
    pub alpha: Option<f64>,
    pub steps: usize,
    #[serde(default)]
    pub seed: u64,
    pub batch_size: Option<usize>,
    /// Flat-reward threshold of the primary mode count.
    pub threshold: Option<f64>,
    pub max_frags: Option<usize>,
    /// GENConv's linear layer with its bias (PyG 2.0.3) or without (PyG 2.3); see the training
    /// config's `genconv_bias`.
    pub genconv_bias: Option<bool>,
}

impl RunRequest {
    fn config(&self) -> Result<TrainConfig, ApiError> {
        if !(1..=MAX_STEPS).contains(&self.steps) {
            return Err(ApiError::bad_request(format!(
                "steps must be 1 to {MAX_STEPS}, got {}",
                self.steps
            )));
        }
        let d = TrainConfig::default();
        let config = TrainConfig {
            algo: self.algo,
            decoupled: self.decoupled,
            alpha: self.alpha.unwrap_or(1.0),
            steps: self.steps,
            seed: self.seed,
            batch_size: self.batch_size.unwrap_or(d.batch_size),
            mode_threshold: self.threshold.unwrap_or(d.mode_threshold),
            max_frags: self.max_frags.unwrap_or(d.max_frags),
            genconv_bias: self.genconv_bias.unwrap_or(d.genconv_bias),
            ..d
        };
        if config.batch_size > MAX_BATCH {
            return Err(ApiError::bad_request(format!(
                "batch_size must be at most {MAX_BATCH}, got {}",
                config.batch_size
            )));
        }
        config.validate().map_err(ApiError::bad_request)?;
        Ok(config)
    }
}

/// Launches a run (queued until a slot is free).
#[utoipa::path(post, path = "/api/runs", request_body = RunRequest,
    responses((status = 201, body = RunRow), (status = 400, body = ErrorBody), (status = 429, body = ErrorBody)))]
pub async fn create(
    State(s): State<AppState>,
    JsonBody(req): JsonBody<RunRequest>,
) -> Result<(StatusCode, Json<RunRow>), ApiError> {
    let config = req.config()?;
    let unfinished = s
        .store
        .runs()
        .await?
        .iter()
        .filter(|r| s.executor.is_active(r.id))
        .count();
    if unfinished >= s.config.max_queued_runs {
        return Err(ApiError {
            status: StatusCode::TOO_MANY_REQUESTS,
            error: "too_many_runs",
            detail: format!("{unfinished} runs are queued or running; stop one or wait"),
        });
    }
    let runs_dir = s.config.data_dir.join("runs");
    let run = s
        .store
        .create_run(
            &serde_json::to_value(&config).map_err(ApiError::internal)?,
            config.steps as i64,
            |id| runs_dir.join(id.to_string()).display().to_string(),
        )
        .await?;
    s.executor.launch(run.clone());
    Ok((StatusCode::CREATED, Json(run)))
}

#[utoipa::path(get, path = "/api/runs", responses((status = 200, body = Vec<RunRow>)))]
pub async fn list(State(s): State<AppState>) -> Result<Json<Vec<RunRow>>, ApiError> {
    Ok(Json(s.store.runs().await?))
}

pub(super) async fn find(s: &AppState, id: i64) -> Result<RunRow, ApiError> {
    s.store
        .run(id)
        .await?
        .ok_or_else(|| ApiError::not_found(format!("no run {id}")))
}

#[utoipa::path(get, path = "/api/runs/{id}", responses((status = 200, body = RunRow), (status = 404, body = ErrorBody)))]
pub async fn get(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
) -> Result<Json<RunRow>, ApiError> {
    Ok(Json(find(&s, id).await?))
}

/// Stops a queued or running run after its current iteration (it checkpoints first).
#[utoipa::path(post, path = "/api/runs/{id}/stop", responses((status = 202, body = RunRow), (status = 404, body = ErrorBody), (status = 409, body = ErrorBody)))]
pub async fn stop(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
) -> Result<(StatusCode, Json<RunRow>), ApiError> {
    let run = find(&s, id).await?;
    if !s.executor.stop(id) {
        return Err(ApiError::conflict(format!(
            "run {id} is {}, not queued or running",
            run.status.as_str()
        )));
    }
    Ok((StatusCode::ACCEPTED, Json(run)))
}

#[derive(Debug, Default, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ResumeRequest {
    /// A new total number of steps (default: the run's).
    pub steps: Option<usize>,
}

/// Continues a stopped, interrupted or failed run (or a finished one to more steps) from its last
/// checkpoint.
#[utoipa::path(post, path = "/api/runs/{id}/resume", request_body = ResumeRequest,
    responses((status = 202, body = RunRow), (status = 404, body = ErrorBody), (status = 409, body = ErrorBody)))]
pub async fn resume(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    body: axum::body::Bytes,
) -> Result<(StatusCode, Json<RunRow>), ApiError> {
    // The body is optional: empty means the run's own number of steps.
    let req: ResumeRequest = if body.is_empty() {
        ResumeRequest::default()
    } else {
        serde_json::from_slice(&body).map_err(|e| ApiError::bad_request(e.to_string()))?
    };
    let run = find(&s, id).await?;
    if s.executor.is_active(id) {
        return Err(ApiError::conflict(format!(
            "run {id} is already {}",
            run.status.as_str()
        )));
    }
    let steps = req.steps.unwrap_or(run.steps as usize);
    if !(1..=MAX_STEPS).contains(&steps) || (steps as i64) <= run.step {
        return Err(ApiError::conflict(format!(
            "run {id} is at step {}; resuming needs more steps than that (at most {MAX_STEPS}), got {steps}",
            run.step
        )));
    }
    s.store.set_run_steps(id, steps as i64).await?;
    s.store
        .set_run_status(id, crate::storage::RunStatus::Queued, None)
        .await?;
    let run = find(&s, id).await?;
    s.executor.launch(run.clone());
    let _ = s.events.send(id);
    Ok((StatusCode::ACCEPTED, Json(run)))
}

#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SampleRequest {
    pub n: usize,
    #[serde(default)]
    pub seed: i64,
}

/// Molecules sampled from the run's latest checkpoint, scored.
#[utoipa::path(post, path = "/api/runs/{id}/sample", request_body = SampleRequest,
    responses((status = 200, body = Vec<Object>), (status = 400, body = ErrorBody), (status = 404, body = ErrorBody), (status = 409, body = ErrorBody)))]
pub async fn sample(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    JsonBody(req): JsonBody<SampleRequest>,
) -> Result<Json<Vec<Sample>>, ApiError> {
    if !(1..=MAX_SAMPLE).contains(&req.n) {
        return Err(ApiError::bad_request(format!(
            "n must be 1 to {MAX_SAMPLE}, got {}",
            req.n
        )));
    }
    let run = find(&s, id).await?;
    let dir = std::path::PathBuf::from(&run.dir);
    if crate::train::Trainer::checkpoint_step(&dir).is_none() {
        return Err(ApiError::conflict(format!(
            "run {id} has no checkpoint yet"
        )));
    }
    let proxy = s.config.proxy.clone();
    let samples = tokio::task::spawn_blocking(move || -> anyhow::Result<Vec<Sample>> {
        let proxy = crate::models::SehProxy::load(&proxy, tch::Device::Cpu)?;
        let generator = Generator::from_checkpoint(&dir, tch::Device::Cpu)?;
        Ok(generator.generate(req.n, req.seed, &proxy))
    })
    .await
    .map_err(ApiError::internal)?
    .map_err(ApiError::internal)?;
    Ok(Json(samples))
}

#[utoipa::path(get, path = "/api/runs/{id}/modes", responses((status = 200, body = Vec<ModeRow>), (status = 404, body = ErrorBody)))]
pub async fn modes(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
) -> Result<Json<Vec<ModeRow>>, ApiError> {
    find(&s, id).await?;
    Ok(Json(s.store.modes(id).await?))
}

#[utoipa::path(get, path = "/api/runs/{id}/metrics", responses((status = 200, body = Vec<Object>), (status = 404, body = ErrorBody)))]
pub async fn metrics(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
) -> Result<Json<Vec<serde_json::Value>>, ApiError> {
    find(&s, id).await?;
    Ok(Json(s.store.metrics(id).await?))
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
pub struct Page {
    pub limit: Option<i64>,
    pub offset: Option<i64>,
    /// `reward` (descending) or `step` (generation order, the default).
    pub order: Option<String>,
}

impl Page {
    pub(super) fn bounds(&self) -> Result<(i64, i64), ApiError> {
        let limit = self.limit.unwrap_or(100);
        let offset = self.offset.unwrap_or(0);
        if !(1..=MAX_SAMPLE as i64).contains(&limit) || offset < 0 {
            return Err(ApiError::bad_request(format!(
                "limit must be 1 to {MAX_SAMPLE} and offset at least 0, got {limit} and {offset}"
            )));
        }
        Ok((limit, offset))
    }

    fn by_reward(&self) -> Result<bool, ApiError> {
        match self.order.as_deref() {
            None | Some("step") => Ok(false),
            Some("reward") => Ok(true),
            Some(other) => Err(ApiError::bad_request(format!(
                "order must be `reward` or `step`, got `{other}`"
            ))),
        }
    }
}

#[utoipa::path(get, path = "/api/runs/{id}/molecules", params(Page),
    responses((status = 200, body = Vec<MoleculeRow>), (status = 400, body = ErrorBody), (status = 404, body = ErrorBody)))]
pub async fn molecules(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(page): ApiQuery<Page>,
) -> Result<Json<Vec<MoleculeRow>>, ApiError> {
    let (limit, offset) = page.bounds()?;
    find(&s, id).await?;
    Ok(Json(
        s.store
            .molecules(id, page.by_reward()?, limit, offset)
            .await?,
    ))
}

/// Every molecule of the run as CSV (step, seq, smiles, reward, proxy_raw, num_frags).
#[utoipa::path(get, path = "/api/runs/{id}/molecules.csv", responses((status = 200, content_type = "text/csv"), (status = 404, body = ErrorBody)))]
pub async fn molecules_csv(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
) -> Result<impl IntoResponse, ApiError> {
    find(&s, id).await?;
    let mut out = csv::Writer::from_writer(Vec::new());
    out.write_record(["step", "seq", "smiles", "reward", "proxy_raw", "num_frags"])
        .map_err(ApiError::internal)?;
    let mut offset = 0;
    loop {
        let page = s.store.molecules(id, false, 10_000, offset).await?;
        for m in &page {
            out.write_record([
                m.step.to_string(),
                m.seq.to_string(),
                m.smiles.clone(),
                m.reward.to_string(),
                m.proxy_raw.map(|p| p.to_string()).unwrap_or_default(),
                m.num_frags.to_string(),
            ])
            .map_err(ApiError::internal)?;
        }
        if page.len() < 10_000 {
            break;
        }
        offset += 10_000;
    }
    let body = out.into_inner().map_err(ApiError::internal)?;
    Ok(([(header::CONTENT_TYPE, "text/csv")], body))
}
