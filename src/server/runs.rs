//! `/api/runs`: launch, list, inspect, stop, resume, delete and sample from training runs.

use axum::extract::State;
use axum::http::StatusCode;
use axum::response::Response;
use axum::routing;
use axum::Json;
use axum::Router;
use serde::Deserialize;

use super::error::{
    ApiError, ApiPath, ApiQuery, ErrorBody, JsonBody, JsonBodyRefusals, NoQuery, RawBody,
};
use super::export::{paged, PageQuery, PageResponses, Paged};
use super::state::{located, AppState};
use crate::models::Precision;
use crate::names::{check_label, LABEL_PATTERN, MAX_NAME_CHARS, MAX_TAG_CHARS};
use crate::reward::{ObjectiveConfig, SehProxy};
use crate::run_dir::RunDir;
use crate::storage::{RunFilter, RunRow, RunStatus};
use crate::train::{Algo, Generator, Sample, TrainConfig, TrainOverrides};
use crate::whole;

/// This resource's routes: `/api/runs`, `/api/runs/{id}`, `/api/runs/{id}/stop`, `/api/runs/{id}/resume`, `/api/runs/{id}/sample`.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/api/runs", routing::post(create).get(list))
        .route("/api/runs/{id}", routing::get(get).delete(delete))
        .route("/api/runs/{id}/stop", routing::post(stop))
        .route("/api/runs/{id}/resume", routing::post(resume))
        .route("/api/runs/{id}/sample", routing::post(sample))
}

/// Most steps a run may ask for, and most trajectories per batch.
pub const MAX_STEPS: usize = 100_000;
pub const MAX_BATCH: usize = 256;
/// Most molecules one sample request or one page returns.
pub const MAX_SAMPLE: usize = 1000;
/// Most tags per run (their length and the name's: `crate::names`).
pub const MAX_TAGS: usize = 16;

/// A training run to launch; absent fields take the training defaults (`fragflow train`'s).
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RunRequest {
    /// A name to show for the run (at most 100 characters, no control characters).
    #[schema(schema_with = name_schema)]
    pub name: Option<String>,
    /// Free-form labels (at most 16 of at most 50 characters each); `GET /api/runs?tag=` filters by one.
    #[serde(default)]
    #[schema(schema_with = tags_schema)]
    pub tags: Vec<String>,
    pub algo: Algo,
    /// Temperature α / max(1, ln |A(s)|) per state (PCL and SQL only; refused for TB).
    #[serde(default)]
    pub decoupled: bool,
    /// The reward scale α (PCL, SQL; refused for TB, which has none), 1e-6 to 1e6 (where float32
    /// losses stay finite); default the objective's own (`default_alpha`: PCL 1, decoupled PCL 10).
    #[schema(minimum = 1e-6, maximum = 1e6)]
    pub alpha: Option<f64>,
    #[serde(deserialize_with = "whole::required")]
    #[schema(minimum = 1, maximum = 100_000)]
    pub steps: usize,
    /// The oracle budget: the run stops at exactly this many oracle calls (distinct valid
    /// molecules scored), 1 to 100,000,000; none by default.
    #[serde(default, deserialize_with = "whole::optional")]
    #[schema(minimum = 1, maximum = 100_000_000)]
    pub max_oracle_calls: Option<usize>,
    #[serde(default, deserialize_with = "whole::required")]
    #[schema(minimum = 0, maximum = 9_223_372_036_854_775_807_i64)]
    pub seed: u64,
    #[serde(default, deserialize_with = "whole::optional")]
    #[schema(minimum = 1, maximum = 256)]
    pub batch_size: Option<usize>,
    /// Flat-reward threshold of the primary mode count, in (0, 100] (default 0.9375, raw proxy
    /// 7.5). `threshold` is accepted for it too.
    #[serde(alias = "threshold")]
    #[schema(exclusive_minimum = 0.0, maximum = 100.0)]
    pub mode_threshold: Option<f64>,
    #[serde(default, deserialize_with = "whole::optional")]
    #[schema(minimum = 1, maximum = 9)]
    pub max_frags: Option<usize>,
    /// GENConv's linear layer with its bias (PyG 2.0.3) or without (PyG 2.3); see the training
    /// config's `genconv_bias`.
    pub genconv_bias: Option<bool>,
    /// The policy network's matrix products: `fp32` (default) or `bf16` (see the training config's
    /// `precision`).
    pub precision: Option<Precision>,
    /// What a molecule is worth: `combine` and `component` (README "Your own objective"); the sEH
    /// task's without it. A SMILES or SMARTS that RDKit does not take, a repeated name, or bounds
    /// out of order are refused with 400.
    pub objective: Option<ObjectiveConfig>,
}

/// A label's schema: [`check_label`]'s rule, up to `max` characters.
fn label_schema(max: usize) -> utoipa::openapi::schema::Object {
    use utoipa::openapi::schema::{ObjectBuilder, Type};
    ObjectBuilder::new()
        .schema_type(Type::String)
        .min_length(Some(1))
        .max_length(Some(max))
        .pattern(Some(LABEL_PATTERN))
        .build()
}

/// The run's name: a label, or null for none.
fn name_schema() -> utoipa::openapi::schema::Object {
    use utoipa::openapi::schema::{SchemaType, Type};
    let mut name = label_schema(MAX_NAME_CHARS);
    name.schema_type = SchemaType::from_iter([Type::String, Type::Null]);
    name
}

fn tags_schema() -> utoipa::openapi::schema::Array {
    utoipa::openapi::schema::ArrayBuilder::new()
        .items(label_schema(MAX_TAG_CHARS))
        .max_items(Some(MAX_TAGS))
        .build()
}

impl RunRequest {
    /// The run's configuration: these fields over the training defaults (α: the objective's own
    /// default unless given), run with the server's thread count.
    fn config(&self, threads: usize) -> Result<TrainConfig, ApiError> {
        if !(1..=MAX_STEPS).contains(&self.steps) {
            return Err(ApiError::bad_request(format!(
                "steps must be 1 to {MAX_STEPS}, got {}",
                self.steps
            )));
        }
        check_budget(self.max_oracle_calls)?;
        if self.batch_size.is_some_and(|b| b > MAX_BATCH) {
            return Err(ApiError::bad_request(format!(
                "batch_size must be at most {MAX_BATCH}, got {}",
                self.batch_size.unwrap_or_default()
            )));
        }
        // A TB config keeps α at its unused default; an α given for TB would be stored beside it
        // and never used, so it is refused rather than ignored (as `decoupled` is, by validate).
        if self.algo == Algo::Tb && self.alpha.is_some() {
            return Err(ApiError::bad_request(
                "trajectory balance has no temperature: alpha needs algo pcl or sql",
            ));
        }
        TrainOverrides {
            algo: Some(self.algo),
            decoupled: Some(self.decoupled),
            alpha: self.alpha,
            steps: Some(self.steps),
            max_oracle_calls: self.max_oracle_calls.map(Some),
            seed: Some(self.seed),
            batch_size: self.batch_size,
            mode_threshold: self.mode_threshold,
            max_frags: self.max_frags,
            genconv_bias: self.genconv_bias,
            precision: self.precision,
            threads: Some(threads),
            objective: self.objective.clone(),
            ..TrainOverrides::default()
        }
        .build()
        .map_err(|e| ApiError::bad_request(e.to_string()))
    }

    /// The name and tags, checked: shown as text, but still bounded and free of control characters.
    fn labels(&self) -> Result<(Option<&str>, &[String]), ApiError> {
        let plain = |what: &str, s: &str, max: usize| {
            check_label(what, s, max).map_err(|e| ApiError::bad_request(e.to_string()))
        };
        if let Some(name) = &self.name {
            plain("name", name, MAX_NAME_CHARS)?;
        }
        if self.tags.len() > MAX_TAGS {
            return Err(ApiError::bad_request(format!(
                "at most {MAX_TAGS} tags, got {}",
                self.tags.len()
            )));
        }
        for tag in &self.tags {
            plain("a tag", tag, MAX_TAG_CHARS)?;
        }
        Ok((self.name.as_deref(), &self.tags))
    }
}

/// Launches a run (queued until a slot is free).
#[utoipa::path(post, path = "/api/runs", tag = "runs", request_body = RunRequest,
    responses(
        (status = 201, body = RunRow, description = "Queued; `Location` is the run",
            headers(("location" = String, description = "/api/runs/{id}"))),
        (status = 400, body = ErrorBody, description = "Malformed JSON or a value no run can use"),
        (status = 403, body = ErrorBody, description = "The objective has a `command` component, and this service does not run them (`serve --allow-external-scorers`)"),
        (status = 429, body = ErrorBody, description = "Too many runs queued or running"),
        (status = 503, body = ErrorBody, description = "The sEH proxy weights are not installed"),
        JsonBodyRefusals))]
pub async fn create(
    State(s): State<AppState>,
    ApiQuery(_no_query): ApiQuery<NoQuery>,
    JsonBody(req): JsonBody<RunRequest>,
) -> Result<Response, ApiError> {
    let config = req.config(s.config.threads)?;
    let (name, tags) = req.labels()?;
    s.takes_objective(&config.objective)?;
    s.can_execute()?;
    let runs_dir = s.config.data_dir.join("runs");
    let run = s
        .store
        .create_run_within(
            s.config.max_queued_runs,
            name,
            tags,
            &config,
            config.steps as i64,
            |id| runs_dir.join(id.to_string()).display().to_string(),
        )
        .await?;
    s.execution.launch(run.clone());
    let location = format!("/api/runs/{}", run.id);
    Ok(located(StatusCode::CREATED, location, run))
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct RunsQuery {
    /// Only runs with this status.
    pub status: Option<RunStatus>,
    /// Only runs with this tag.
    pub tag: Option<String>,
    /// Only the runs of this study.
    pub study: Option<i64>,
}

/// Runs, oldest first, 1000 a page at most (the default); `X-Total-Count` is the number of runs that
/// pass the filters.
#[utoipa::path(get, path = "/api/runs", tag = "runs", params(RunsQuery, PageQuery),
    responses(PageResponses<RunRow>))]
pub async fn list(
    State(s): State<AppState>,
    Paged { page, query: q }: Paged<RunsQuery>,
) -> Result<Response, ApiError> {
    let (limit, offset) = page.listing()?;
    let filter = RunFilter {
        status: q.status,
        tag: q.tag,
        study: q.study,
    };
    Ok(paged(s.store.runs_page(&filter, limit, offset).await?))
}

pub(super) async fn find(s: &AppState, id: i64) -> Result<RunRow, ApiError> {
    s.store
        .run(id)
        .await?
        .ok_or_else(|| ApiError::not_found(format!("no run {id}")))
}

#[utoipa::path(get, path = "/api/runs/{id}", tag = "runs", params(("id" = i64, Path, description = "The run's id")),
    responses(
        (status = 200, body = RunRow, description = "The run"),
        (status = 400, body = ErrorBody, description = "The id is not an integer"),
        (status = 404, body = ErrorBody, description = "No such run")))]
pub async fn get(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(_no_query): ApiQuery<NoQuery>,
) -> Result<Json<RunRow>, ApiError> {
    Ok(Json(find(&s, id).await?))
}

/// Stops a queued or running run after its current iteration (it checkpoints first).
#[utoipa::path(post, path = "/api/runs/{id}/stop", tag = "runs", params(("id" = i64, Path, description = "The run's id")),
    responses(
        (status = 202, body = RunRow, description = "It stops after its current iteration"),
        (status = 400, body = ErrorBody, description = "The id is not an integer"),
        (status = 401, body = ErrorBody, description = "No or wrong bearer token"),
        (status = 404, body = ErrorBody, description = "No such run"),
        (status = 409, body = ErrorBody, description = "Not queued or running")))]
pub async fn stop(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(_no_query): ApiQuery<NoQuery>,
) -> Result<(StatusCode, Json<RunRow>), ApiError> {
    let run = find(&s, id).await?;
    if !s.execution.stop(&run).await? {
        return Err(ApiError::conflict(format!(
            "run {id} is {}, not queued or running",
            run.status.as_str()
        )));
    }
    Ok((StatusCode::ACCEPTED, Json(run)))
}

/// Deletes a run: its database rows (one transaction), then its directory. A run at rest is deleted
/// at once (204). A queued or running one is hidden at once and deleted when its thread stops (202):
/// at once if queued, after its current iteration if running; if the server stops first, at its
/// next start. On PostgreSQL a queued run that no worker has claimed yet is deleted at once (204).
#[utoipa::path(delete, path = "/api/runs/{id}", tag = "runs", params(("id" = i64, Path, description = "The run's id")),
    responses(
        (status = 202, description = "Queued or running: hidden, and deleted when its thread stops"),
        (status = 204, description = "Deleted (at rest, or on PostgreSQL queued and unclaimed)"),
        (status = 400, body = ErrorBody, description = "Unknown parameter or bad id"),
        (status = 401, body = ErrorBody, description = "No or wrong bearer token"),
        (status = 404, body = ErrorBody, description = "No such run"),
        (status = 409, body = ErrorBody, description = "A job is sampling from the run")))]
pub async fn delete(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(_no_query): ApiQuery<NoQuery>,
) -> Result<StatusCode, ApiError> {
    let run = find(&s, id).await?;
    if s.execution.evaluating(id).await? {
        return Err(ApiError::conflict(format!(
            "an evaluate job is sampling from run {id}; wait for it to finish"
        )));
    }
    s.store.mark_deleting(id).await?;
    if s.execution.delete_when_stopped(id).await? {
        return Ok(StatusCode::ACCEPTED);
    }
    crate::execution::delete_run(&s.store, id, &run.dir)
        .await
        .map_err(ApiError::internal)?;
    Ok(StatusCode::NO_CONTENT)
}

#[derive(Debug, Default, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ResumeRequest {
    /// A new total number of steps (default: the run's).
    #[serde(default, deserialize_with = "whole::optional")]
    #[schema(minimum = 1, maximum = 100_000)]
    pub steps: Option<usize>,
    /// A new oracle budget (default: the run's), 1 to 100,000,000.
    #[serde(default, deserialize_with = "whole::optional")]
    #[schema(minimum = 1, maximum = 100_000_000)]
    pub max_oracle_calls: Option<usize>,
}

/// The most oracle calls a run's budget may name.
pub const MAX_ORACLE_CALLS: usize = 100_000_000;

fn check_budget(budget: Option<usize>) -> Result<(), ApiError> {
    match budget {
        Some(b) if !(1..=MAX_ORACLE_CALLS).contains(&b) => Err(ApiError::bad_request(format!(
            "max_oracle_calls must be 1 to {MAX_ORACLE_CALLS}, got {b}"
        ))),
        _ => Ok(()),
    }
}

/// Continues a stopped, interrupted or failed run (or a finished one to more steps or a larger
/// oracle budget) from its last checkpoint. The body is optional.
#[utoipa::path(post, path = "/api/runs/{id}/resume", tag = "runs", params(("id" = i64, Path, description = "The run's id")),
    request_body(content = Option<ResumeRequest>, description = "Optional: a new total number of steps, a new oracle budget"),
    responses(
        (status = 202, body = RunRow, description = "Queued again"),
        (status = 400, body = ErrorBody, description = "Malformed JSON or id, or steps out of 1 to 100,000"),
        (status = 422, body = ErrorBody, description = "Wrong fields or types"),
        (status = 401, body = ErrorBody, description = "No or wrong bearer token"),
        (status = 403, body = ErrorBody, description = "Its objective has a `command` component, and this service does not run them (`serve --allow-external-scorers`)"),
        (status = 404, body = ErrorBody, description = "No such run"),
        (status = 409, body = ErrorBody, description = "Already active, or no steps beyond its own"),
        (status = 503, body = ErrorBody, description = "The sEH proxy weights are not installed")))]
pub async fn resume(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(_no_query): ApiQuery<NoQuery>,
    RawBody(body): RawBody,
) -> Result<(StatusCode, Json<RunRow>), ApiError> {
    // The body is optional: empty (or JSON null) means the run's own number of steps.
    let req: ResumeRequest = if body.is_empty() {
        ResumeRequest::default()
    } else {
        serde_json::from_slice::<Option<ResumeRequest>>(&body)
            .map_err(ApiError::from_json)?
            .unwrap_or_default()
    };
    let run = find(&s, id).await?;
    if s.execution.is_active(&run) {
        return Err(ApiError::conflict(format!(
            "run {id} is already {}",
            run.status.as_str()
        )));
    }
    check_budget(req.max_oracle_calls)?;
    let steps = req.steps.unwrap_or(run.steps as usize);
    if !(1..=MAX_STEPS).contains(&steps) {
        return Err(ApiError::bad_request(format!(
            "steps must be 1 to {MAX_STEPS}, got {steps}"
        )));
    }
    if (steps as i64) <= run.step {
        return Err(ApiError::conflict(format!(
            "run {id} is at step {}; resuming needs more steps than that (at most {MAX_STEPS}), got {steps}",
            run.step
        )));
    }
    s.takes_objective(&run.config.objective)?;
    s.can_execute()?;
    s.store
        .set_run_limits(id, steps as i64, req.max_oracle_calls.map(|b| b as i64))
        .await?;
    s.store.set_stop_requested(id, false).await?;
    s.store.set_run_status(id, RunStatus::Queued, None).await?;
    let run = find(&s, id).await?;
    s.execution.launch(run.clone());
    let _ = s.events.send(id);
    Ok((StatusCode::ACCEPTED, Json(run)))
}

#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SampleRequest {
    /// Molecules to sample, 1 to 1000.
    #[serde(deserialize_with = "whole::required")]
    #[schema(minimum = 1, maximum = 1000)]
    pub n: usize,
    /// Seed of the sampler's random stream (the same seed gives the same molecules).
    #[serde(default, deserialize_with = "whole::required")]
    pub seed: i64,
}

/// Molecules sampled from the run's latest checkpoint, scored. A few requests are served at a time;
/// more are refused with 429.
#[utoipa::path(post, path = "/api/runs/{id}/sample", tag = "runs", params(("id" = i64, Path, description = "The run's id")),
    request_body = SampleRequest,
    responses(
        (status = 200, body = Vec<Sample>, description = "The molecules, in sampling order"),
        (status = 400, body = ErrorBody, description = "Malformed JSON or n out of range"),
        (status = 404, body = ErrorBody, description = "No such run"),
        (status = 409, body = ErrorBody, description = "The run has no checkpoint yet"),
        (status = 429, body = ErrorBody, description = "Too many sample requests at once"),
        (status = 503, body = ErrorBody, description = "The sEH proxy weights are not installed"),
        JsonBodyRefusals))]
pub async fn sample(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(_no_query): ApiQuery<NoQuery>,
    JsonBody(req): JsonBody<SampleRequest>,
) -> Result<Json<Vec<Sample>>, ApiError> {
    if !(1..=MAX_SAMPLE).contains(&req.n) {
        return Err(ApiError::bad_request(format!(
            "n must be 1 to {MAX_SAMPLE}, got {}",
            req.n
        )));
    }
    let run = find(&s, id).await?;
    let dir = RunDir::new(&run.dir);
    if dir.checkpoint_step().is_none() {
        return Err(ApiError::conflict(format!(
            "run {id} has no checkpoint yet"
        )));
    }
    let proxy = s.proxy.path()?;
    let device = s.config.device;
    let permit = s.samplers.clone().try_acquire_owned().map_err(|_| {
        ApiError::too_many_requests(
            "too_many_samples",
            "as many sample requests as the server serves at once are running; retry shortly",
        )
    })?;
    let samples = tokio::task::spawn_blocking(move || -> anyhow::Result<Vec<Sample>> {
        let _permit = permit;
        let generator = Generator::from_checkpoint(&dir, device, None)?;
        let objective = generator.objective(SehProxy::load(&proxy, device)?)?;
        Ok(generator.generate(req.n, req.seed, &objective)?)
    })
    .await
    .map_err(ApiError::internal)?
    .map_err(ApiError::internal)?;
    Ok(Json(samples))
}
