//! What a run produced: its molecules, modes and metrics, as JSON (molecules paginated, with the
//! total in `X-Total-Count`) and as CSV downloads of the whole (or a filtered) result.

use axum::extract::State;
use axum::response::Response;
use axum::routing::get;
use axum::Json;
use axum::Router;
use serde::Deserialize;

use super::error::{ApiError, ApiPath, ApiQuery, ErrorBody, NoQuery};
use super::export::{self, counted, field, PageQuery, PageResponses, Paged, Window, WindowQuery};
use super::runs::find;
use super::state::AppState;
use crate::storage::{ModeRow, MoleculeFilter, MoleculeOrder, MoleculeRow, RunRow};
use crate::train::{IterationMetrics, EXTRA_MODE_THRESHOLDS};

/// This resource's routes: `/api/runs/{id}/modes`, `/api/runs/{id}/modes.csv`, `/api/runs/{id}/metrics`, `/api/runs/{id}/metrics.csv`, `/api/runs/{id}/molecules`, `/api/runs/{id}/molecules.csv`.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/api/runs/{id}/modes", get(modes))
        .route("/api/runs/{id}/modes.csv", get(modes_csv))
        .route("/api/runs/{id}/metrics", get(metrics))
        .route("/api/runs/{id}/metrics.csv", get(metrics_csv))
        .route("/api/runs/{id}/molecules", get(molecules))
        .route("/api/runs/{id}/molecules.csv", get(molecules_csv))
}

/// Which molecules, in which order, which page.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct MoleculesQuery {
    /// `step` (generation order, the default) or `reward` (descending).
    pub order: Option<Order>,
    /// Only molecules with at least this reward.
    pub min_reward: Option<f64>,
    /// Only molecules sampled at this step or later.
    pub step_from: Option<i64>,
    /// Only molecules sampled at this step or earlier.
    pub step_to: Option<i64>,
}

#[derive(Debug, Clone, Copy, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Order {
    Step,
    Reward,
}

impl MoleculesQuery {
    fn filter(&self) -> Result<(MoleculeFilter, MoleculeOrder), ApiError> {
        if self.min_reward.is_some_and(|r| !r.is_finite()) {
            return Err(ApiError::bad_request("min_reward must be a finite number"));
        }
        let order = match self.order {
            None | Some(Order::Step) => MoleculeOrder::Step,
            Some(Order::Reward) => MoleculeOrder::Reward,
        };
        let filter = MoleculeFilter {
            min_reward: self.min_reward,
            step_from: self.step_from,
            step_to: self.step_to,
        };
        Ok((filter, order))
    }
}

#[utoipa::path(get, path = "/api/runs/{id}/molecules", tag = "run data",
    params(("id" = i64, Path, description = "The run's id"), MoleculesQuery, PageQuery),
    responses(
        PageResponses<MoleculeRow>,
        (status = 404, body = ErrorBody, description = "No such run")))]
pub async fn molecules(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    Paged { page, query: q }: Paged<MoleculesQuery>,
) -> Result<Response, ApiError> {
    let (limit, offset) = page.bounds(100, export::MAX_PAGE)?;
    let (filter, order) = q.filter()?;
    find(&s, id).await?;
    let rows = s.store.molecules(id, filter, order, limit, offset).await?;
    Ok(counted(rows, s.store.count_molecules(id, filter).await?))
}

/// The run's molecules as CSV (step, seq, smiles, reward, proxy_raw, num_frags, and for a run with
/// its own objective `<name>_raw,<name>_value` per component, as `fragflow score` writes them): all
/// of them unless `limit` is given, filtered and ordered as `/molecules` is.
#[utoipa::path(get, path = "/api/runs/{id}/molecules.csv", tag = "run data",
    params(("id" = i64, Path, description = "The run's id"), MoleculesQuery, WindowQuery),
    responses(
        (status = 200, content_type = "text/csv", body = String, description = "The molecules"),
        (status = 400, body = ErrorBody, description = "Unknown parameter or bad value"),
        (status = 404, body = ErrorBody, description = "No such run")))]
pub async fn molecules_csv(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    Paged { page, query: q }: Paged<MoleculesQuery, WindowQuery>,
) -> Result<Response, ApiError> {
    let window = page.window()?;
    let (filter, order) = q.filter()?;
    let run = find(&s, id).await?;
    let components: std::sync::Arc<[(String, String, &str)]> = value_columns(&run).into();
    let header: Vec<&str> = ["step", "seq", "smiles", "reward", "proxy_raw", "num_frags"]
        .into_iter()
        .chain(components.iter().map(|(header, _, _)| header.as_str()))
        .collect();
    let store = s.store.clone();
    let paths = std::sync::Arc::clone(&components);
    Ok(export::csv(
        &format!("run-{id}-molecules.csv"),
        &header,
        window,
        move |offset, limit| {
            let store = store.clone();
            let components = std::sync::Arc::clone(&paths);
            async move {
                let rows = store.molecules(id, filter, order, limit, offset).await?;
                Ok(rows
                    .into_iter()
                    .map(|m| {
                        let mut row = vec![
                            m.step.to_string(),
                            m.seq.to_string(),
                            m.smiles,
                            m.reward.to_string(),
                            m.proxy_raw.map(|p| p.to_string()).unwrap_or_default(),
                            m.num_frags.to_string(),
                        ];
                        row.extend(component_cells(&components, m.components.as_ref()));
                        row
                    })
                    .collect())
            }
        },
    ))
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct ModesQuery {
    /// Only the modes counted at this flat-reward threshold: the run's `mode_threshold` or 0.875
    /// or 1 (every run counts these three).
    pub threshold: Option<f64>,
}

/// A run's component-value CSV columns (none under the sEH task's): (header, name, part).
fn value_columns(run: &RunRow) -> Vec<(String, String, &'static str)> {
    let objective = &run.config.objective;
    if objective.is_seh() {
        Vec::new()
    } else {
        objective.value_columns()
    }
}

/// A molecule's or mode's cells in those columns (empty where it has no value).
fn component_cells(
    columns: &[(String, String, &'static str)],
    components: Option<&serde_json::Value>,
) -> Vec<String> {
    columns
        .iter()
        .map(|(_, name, part)| {
            field(
                components
                    .and_then(|c| c.get(name))
                    .and_then(|v| v.get(part)),
            )
        })
        .collect()
}

/// The mode thresholds a run counts.
fn thresholds(run: &RunRow) -> Vec<f64> {
    let mut t = vec![run.config.mode_threshold];
    t.extend(EXTRA_MODE_THRESHOLDS);
    t
}

async fn modes_of(s: &AppState, id: i64, q: &ModesQuery) -> Result<Vec<ModeRow>, ApiError> {
    let run = find(s, id).await?;
    if let Some(t) = q.threshold {
        let counted = thresholds(&run);
        if !counted.contains(&t) {
            return Err(ApiError::bad_request(format!(
                "run {id} counts modes at thresholds {counted:?}, not {t}"
            )));
        }
    }
    Ok(s.store.modes(id, q.threshold).await?)
}

/// The run's modes (per threshold, best first), with the step each was found at.
#[utoipa::path(get, path = "/api/runs/{id}/modes", tag = "run data",
    params(("id" = i64, Path, description = "The run's id"), ModesQuery),
    responses(
        (status = 200, body = Vec<ModeRow>, description = "The modes"),
        (status = 400, body = ErrorBody, description = "Unknown parameter, or a threshold the run does not count"),
        (status = 404, body = ErrorBody, description = "No such run")))]
pub async fn modes(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(q): ApiQuery<ModesQuery>,
) -> Result<Json<Vec<ModeRow>>, ApiError> {
    Ok(Json(modes_of(&s, id, &q).await?))
}

#[utoipa::path(get, path = "/api/runs/{id}/modes.csv", tag = "run data",
    params(("id" = i64, Path, description = "The run's id"), ModesQuery),
    responses(
        (status = 200, content_type = "text/csv", body = String, description = "threshold, smiles, reward, step (and `<name>_raw,<name>_value` per component of a run's own objective)"),
        (status = 400, body = ErrorBody, description = "Unknown parameter, or a threshold the run does not count"),
        (status = 404, body = ErrorBody, description = "No such run")))]
pub async fn modes_csv(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(q): ApiQuery<ModesQuery>,
) -> Result<Response, ApiError> {
    let run = find(&s, id).await?;
    let components = value_columns(&run);
    let rows: Vec<Vec<String>> = modes_of(&s, id, &q)
        .await?
        .into_iter()
        .map(|m| {
            let mut row = vec![
                m.threshold.to_string(),
                m.smiles,
                m.reward.to_string(),
                m.step.to_string(),
            ];
            row.extend(component_cells(&components, m.components.as_ref()));
            row
        })
        .collect();
    let header: Vec<&str> = ["threshold", "smiles", "reward", "step"]
        .into_iter()
        .chain(components.iter().map(|(header, _, _)| header.as_str()))
        .collect();
    Ok(in_memory_csv(&format!("run-{id}-modes.csv"), &header, rows))
}

/// The run's metrics, one object per step (the lines of `metrics.jsonl`).
#[utoipa::path(get, path = "/api/runs/{id}/metrics", tag = "run data",
    params(("id" = i64, Path, description = "The run's id")),
    responses(
        (status = 200, body = Vec<IterationMetrics>, description = "Per step"),
        (status = 400, body = ErrorBody, description = "Unknown parameter or bad id"),
        (status = 404, body = ErrorBody, description = "No such run")))]
pub async fn metrics(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(_no_query): ApiQuery<NoQuery>,
) -> Result<Json<Vec<serde_json::Value>>, ApiError> {
    find(&s, id).await?;
    Ok(Json(s.store.metrics(id).await?))
}

#[utoipa::path(get, path = "/api/runs/{id}/metrics.csv", tag = "run data",
    params(("id" = i64, Path, description = "The run's id")),
    responses(
        (status = 200, content_type = "text/csv", body = String, description = "One row per step, the columns of metrics.jsonl"),
        (status = 400, body = ErrorBody, description = "Unknown parameter or bad id"),
        (status = 404, body = ErrorBody, description = "No such run")))]
pub async fn metrics_csv(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(_no_query): ApiQuery<NoQuery>,
) -> Result<Response, ApiError> {
    find(&s, id).await?;
    let rows = s
        .store
        .metrics(id)
        .await?
        .iter()
        .map(|m| {
            IterationMetrics::FIELDS
                .iter()
                .map(|k| field(m.get(*k)))
                .collect()
        })
        .collect();
    Ok(in_memory_csv(
        &format!("run-{id}-metrics.csv"),
        IterationMetrics::FIELDS,
        rows,
    ))
}

/// A small CSV (a run's modes or metrics: at most a row per mode or step) from rows at hand.
fn in_memory_csv(filename: &str, header: &[&str], rows: Vec<Vec<String>>) -> Response {
    let total = rows.len() as i64;
    let rows = std::sync::Arc::new(rows);
    export::csv(filename, header, Window::ALL, move |offset, limit| {
        let rows = rows.clone();
        async move {
            let from = offset.min(total) as usize;
            let to = offset.saturating_add(limit).min(total) as usize;
            Ok(rows[from..to].to_vec())
        }
    })
}
