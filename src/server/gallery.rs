//! What the methods found, side by side: each group's diverse modes at a threshold, its reward
//! and fragment-count distributions late in training, and one molecule in detail (its fragment
//! tree, the runs that found it).

use std::collections::HashMap;

use axum::extract::State;
use axum::routing::get;
use axum::Json;
use axum::Router;
use serde::{Deserialize, Serialize};

use super::compare::{groups_of, selected_runs};
use super::error::{ApiError, ApiQuery, ErrorBody};
use super::state::AppState;
use crate::chem::Molecule;
use crate::env::MAX_FRAGS;
use crate::storage::ModeRow;
use crate::train::ModeTracker;

/// This resource's routes: `/api/compare/modes`, `/api/compare/distributions`, `/api/molecule`.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/api/compare/modes", get(modes))
        .route("/api/compare/distributions", get(distributions))
        .route("/api/molecule", get(molecule))
}

/// Reward histogram bin width.
const REWARD_BIN: f64 = 0.05;

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct GalleryQuery {
    /// Comma-separated run ids (default: every run).
    #[param(pattern = "^[0-9]+(,[0-9]+)*$")]
    pub runs: Option<String>,
    /// The flat-reward threshold (default 0.875; a threshold the runs count modes at).
    pub threshold: Option<f64>,
    /// At most this many modes per group (1 to 100, default 12).
    #[param(minimum = 1, maximum = 100)]
    pub limit: Option<usize>,
}

/// A mode of a group, with where it was found first.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct GalleryMode {
    pub smiles: String,
    pub reward: f64,
    pub run: i64,
    pub step: i64,
    /// Each objective component's value for a run with its own objective (from the run's first
    /// sample of the molecule), left out under the sEH task's or for a run imported without its
    /// molecules.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub components: Option<serde_json::Value>,
}

/// One group's modes.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct GroupModes {
    pub name: String,
    pub runs: Vec<i64>,
    /// Modes of all its runs together (the same SMILES once).
    pub found: usize,
    /// The best of them that are diverse across the group's runs too (Tanimoto below the runs'
    /// similarity bound to every better one shown), best first, at most `limit`.
    pub modes: Vec<GalleryMode>,
}

/// Each group's modes at a threshold, diverse across its seeds, best first.
#[utoipa::path(get, path = "/api/compare/modes", tag = "compare", params(GalleryQuery),
    responses(
        (status = 200, body = Vec<GroupModes>, description = "Per group"),
        (status = 400, body = ErrorBody, description = "Unknown parameter or a bad value"),
        (status = 404, body = ErrorBody, description = "A named run does not exist")))]
pub async fn modes(
    State(s): State<AppState>,
    ApiQuery(q): ApiQuery<GalleryQuery>,
) -> Result<Json<Vec<GroupModes>>, ApiError> {
    let limit = q.limit.unwrap_or(12);
    if !(1..=100).contains(&limit) {
        return Err(ApiError::bad_request("limit must be 1 to 100"));
    }
    let threshold = q.threshold.unwrap_or(0.875);
    if !threshold.is_finite() {
        return Err(ApiError::bad_request("threshold must be a finite number"));
    }
    let runs = selected_runs(&s, q.runs.as_deref()).await?;
    let mut out = Vec::new();
    for (name, members) in groups_of(&s, &runs).await? {
        // The best find of each SMILES over the group's runs (ties: earliest step).
        let mut best: HashMap<String, GalleryMode> = HashMap::new();
        for run in &members {
            for m in s.store.modes(run.id, Some(threshold)).await? {
                let found = GalleryMode {
                    smiles: m.smiles.clone(),
                    reward: m.reward,
                    run: run.id,
                    step: m.step,
                    components: m.components,
                };
                let entry = best.entry(m.smiles).or_insert_with(|| found.clone());
                if (found.reward, -found.step) > (entry.reward, -entry.step) {
                    *entry = found;
                }
            }
        }
        let similarity = members
            .iter()
            .map(|r| r.config.mode_similarity)
            .fold(f64::INFINITY, f64::min);
        let found = best.len();
        let mut candidates: Vec<GalleryMode> = best.into_values().collect();
        candidates.sort_by(|a, b| b.reward.total_cmp(&a.reward).then(a.smiles.cmp(&b.smiles)));
        // Greedy as the mode tracker is, best first, until `limit` are shown.
        let chosen = tokio::task::spawn_blocking(move || {
            let mut tracker = ModeTracker::new(f64::NEG_INFINITY, similarity);
            let mut chosen = Vec::new();
            for m in candidates {
                if chosen.len() == limit {
                    break;
                }
                let fingerprint = Molecule::from_smiles(&m.smiles)?.rdkit_fingerprint();
                if tracker.offer(m.reward, &fingerprint) {
                    chosen.push(m);
                }
            }
            Ok::<_, crate::chem::ChemError>(chosen)
        })
        .await
        .map_err(ApiError::internal)?
        .map_err(ApiError::internal)?;
        out.push(GroupModes {
            name,
            runs: members.iter().map(|r| r.id).collect(),
            found,
            modes: chosen,
        });
    }
    Ok(Json(out))
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct DistributionsQuery {
    /// Comma-separated run ids (default: every run).
    #[param(pattern = "^[0-9]+(,[0-9]+)*$")]
    pub runs: Option<String>,
}

/// One group's distributions over the last quarter of each run's steps (the report's window).
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct GroupDistributions {
    pub name: String,
    pub runs: Vec<i64>,
    /// Share of the valid molecules per reward bin: bin k is [k·width, (k + 1)·width).
    pub reward_bin_width: f64,
    pub reward_share: Vec<f64>,
    /// Valid molecules counted (0 for runs imported without their molecules).
    pub molecules: usize,
    /// Share of the molecules per number of fragments (index = fragments, 0 to 9).
    pub fragment_share: Vec<f64>,
}

/// Each group's reward histogram and fragment-count distribution, late in training.
#[utoipa::path(get, path = "/api/compare/distributions", tag = "compare", params(DistributionsQuery),
    responses(
        (status = 200, body = Vec<GroupDistributions>, description = "Per group"),
        (status = 400, body = ErrorBody, description = "Unknown parameter or a bad run list"),
        (status = 404, body = ErrorBody, description = "A named run does not exist")))]
pub async fn distributions(
    State(s): State<AppState>,
    ApiQuery(q): ApiQuery<DistributionsQuery>,
) -> Result<Json<Vec<GroupDistributions>>, ApiError> {
    let runs = selected_runs(&s, q.runs.as_deref()).await?;
    let mut out = Vec::new();
    for (name, members) in groups_of(&s, &runs).await? {
        let mut rewards: Vec<usize> = Vec::new();
        let mut frags = vec![0usize; MAX_FRAGS + 1];
        for run in &members {
            let summary = s.cache.summary(&s.store, run).await?;
            for (k, c) in summary.frag_counts_last_quarter.iter().enumerate() {
                frags[k.min(MAX_FRAGS)] += c;
            }
            let from = summary.last_quarter_from as i64;
            for (bin, count) in s.store.reward_histogram(run.id, from, REWARD_BIN).await? {
                let bin = bin.max(0) as usize;
                if rewards.len() <= bin {
                    rewards.resize(bin + 1, 0);
                }
                rewards[bin] += count.max(0) as usize;
            }
        }
        let share = |v: &[usize]| {
            let n: usize = v.iter().sum();
            v.iter()
                .map(|&c| if n == 0 { 0.0 } else { c as f64 / n as f64 })
                .collect::<Vec<_>>()
        };
        out.push(GroupDistributions {
            name,
            runs: members.iter().map(|r| r.id).collect(),
            reward_bin_width: REWARD_BIN,
            molecules: rewards.iter().sum(),
            reward_share: share(&rewards),
            fragment_share: share(&frags),
        });
    }
    Ok(Json(out))
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct MoleculeQuery {
    /// The molecule's canonical SMILES (as the runs store it; at most 500 characters by default,
    /// `serve --max-smiles-chars`).
    #[param(min_length = 1, max_length = 500)]
    pub smiles: String,
    /// The run whose first sample of it gives the fragment tree.
    pub run: i64,
}

/// A mode of some run with this SMILES.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct FoundBy {
    pub run: i64,
    pub run_name: Option<String>,
    #[serde(flatten)]
    pub mode: ModeRow,
}

/// One fragment of a molecule's tree.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct TreeFragment {
    /// The fragment's index in the library.
    pub fragment: usize,
    pub smiles: String,
}

/// A molecule in detail.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct MoleculeDetail {
    pub smiles: String,
    pub run: i64,
    /// The run's first sample of it: its step, reward and fragment tree (fragment indices and
    /// edges with their stem atoms, as the golden files write trees). A run imported without its
    /// molecules gives the step and reward of its mode, and no tree.
    pub step: i64,
    pub reward: f64,
    pub proxy_raw: Option<f64>,
    #[schema(value_type = Option<Object>)]
    pub tree: Option<serde_json::Value>,
    /// Each objective component's raw value and value, for a run with its own objective (why the
    /// molecule scores as it does); null under the sEH task's.
    #[schema(value_type = Option<Object>)]
    pub components: Option<serde_json::Value>,
    /// The tree's fragments, in node order.
    pub fragments: Vec<TreeFragment>,
    /// Every run that counts it as a mode, at each threshold.
    pub found_by: Vec<FoundBy>,
}

/// A molecule a run sampled: its fragment tree and which runs found it as a mode.
#[utoipa::path(get, path = "/api/molecule", tag = "compare", params(MoleculeQuery),
    responses(
        (status = 200, body = MoleculeDetail, description = "The molecule"),
        (status = 400, body = ErrorBody, description = "Unknown or missing parameter, or a SMILES longer than the server takes (500 characters by default)"),
        (status = 404, body = ErrorBody, description = "No such run, or the run has neither sampled this SMILES nor counted it as a mode")))]
pub async fn molecule(
    State(s): State<AppState>,
    ApiQuery(q): ApiQuery<MoleculeQuery>,
) -> Result<Json<MoleculeDetail>, ApiError> {
    s.config
        .input
        .limits
        .check_length(&q.smiles)
        .map_err(|e| ApiError::bad_request(e.to_string()))?;
    super::runs::find(&s, q.run).await?;
    let found = s.store.modes_with_smiles(&q.smiles).await?;
    // The run's first sample of it; a run imported without its molecules has only its modes.
    let first = s.store.first_molecule(q.run, &q.smiles).await?;
    let (step, reward, proxy_raw, tree, components) =
        match (&first, found.iter().find(|(r, _)| *r == q.run)) {
            (Some(m), _) => (
                m.step,
                m.reward,
                m.proxy_raw,
                Some(m.tree.clone()),
                m.components.clone(),
            ),
            (None, Some((_, mode))) => (mode.step, mode.reward, None, None, None),
            (None, None) => {
                return Err(ApiError::not_found(format!(
                    "run {} never sampled {:?}",
                    q.run, q.smiles
                )))
            }
        };
    let library = crate::env::FragmentLibrary::bengio2021();
    let fragments = tree
        .as_ref()
        .and_then(|t| t["frags"].as_array())
        .into_iter()
        .flatten()
        .filter_map(|f| f.as_u64())
        .map(|f| TreeFragment {
            fragment: f as usize,
            smiles: library
                .get(f as usize)
                .map(|x| x.smiles.clone())
                .unwrap_or_default(),
        })
        .collect();
    let names: HashMap<i64, Option<String>> = s
        .store
        .runs()
        .await?
        .into_iter()
        .map(|r| (r.id, r.name))
        .collect();
    let found_by = found
        .into_iter()
        .map(|(run, mode)| FoundBy {
            run,
            run_name: names.get(&run).cloned().flatten(),
            mode,
        })
        .collect();
    Ok(Json(MoleculeDetail {
        smiles: q.smiles,
        run: q.run,
        step,
        reward,
        proxy_raw,
        tree,
        components,
        fragments,
        found_by,
    }))
}
