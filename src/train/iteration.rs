//! What one training iteration produces: its metrics (metrics.md §1, §3), its sampled molecules and
//! the modes it found. These are what runs store, stream and report.

use serde::Serialize;

use super::mechanism::Mechanism;
use super::modes::NewMode;
use super::sample_efficiency::Auc;
use crate::env::{Trajectory, TreeRecord};
use crate::reward::ComponentValues;

/// Flat-reward thresholds whose mode counts are reported besides the configured one: raw proxy
/// ≥ 7 and ≥ 8.
pub const EXTRA_MODE_THRESHOLDS: [f64; 2] = [0.875, 1.0];

/// One sampled molecule of a training batch.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct Sample {
    pub step: usize,
    /// Canonical SMILES ("" if the tree did not make a valid molecule).
    pub smiles: String,
    pub reward: f64,
    /// The raw proxy value (null, NaN inside, for a tree that is not a valid molecule).
    #[schema(value_type = Option<f64>)]
    pub proxy_raw: f64,
    pub num_frags: usize,
    pub traj_len: usize,
    /// The terminal tree (`frags`, `edges` in the golden format).
    #[schema(value_type = Object)]
    pub tree: TreeRecord,
    /// Each component's raw value and value (`{"<name>": {"raw": x, "value": y}}`) when the run
    /// has its own objective; absent under the sEH task's.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub components: Option<ComponentValues>,
    /// Why an external scorer gave the molecule no score (it then counts as invalid: reward 0,
    /// the illegal log-reward in training); absent when it was scored.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
}

/// What one iteration measured (metrics.md §1, §3).
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct IterationMetrics {
    pub step: usize,
    pub loss: f64,
    /// log Z (TB) or V(s0) (PCL, SQL); null (NaN) if the batch had none.
    #[schema(value_type = Option<f64>)]
    pub log_z: f64,
    /// The batch's upper median flat reward (index ⌊B/2⌋ of the sorted rewards), mean and max.
    pub reward_median: f64,
    pub reward_mean: f64,
    pub reward_max: f64,
    pub mean_frags: f64,
    pub sample_len: f64,
    pub trajectories: usize,
    /// Distinct valid molecules so far: the run's oracle calls, which `max_oracle_calls` bounds
    /// (each is scored once, whether its verdict came from a scorer or the score cache).
    pub unique_molecules: usize,
    pub modes: usize,
    pub modes_0875: usize,
    pub modes_1: usize,
    /// The mean RDKit-fingerprint Tanimoto similarity over the pairs of the batch's valid molecules
    /// (`mean_pairwise_tanimoto`); None (null) with fewer than two. Lower is more diverse.
    pub batch_similarity: Option<f64>,
    /// (state, action) pairs learned from: the batch's total trajectory length.
    pub states: usize,
    /// Seconds sampling (with `pipeline`, waiting for the pipeline's batch), scoring (in the
    /// learner's thread; with external scorers and `pipeline`, only counting the batch), learning.
    pub sample_s: f64,
    pub reward_s: f64,
    pub learn_s: f64,
    /// Updates the learning model is ahead of the weights that sampled this batch: 0 without
    /// `pipeline`, at most `pipeline_depth` with it (1 by default, 2 when external scorers score
    /// ahead too; train::pipeline); absent from runs made before it was recorded.
    pub policy_lag: usize,
    /// With external scorers, this batch's verdicts had from the score cache, from the scorers,
    /// and the rejections among them, summed over the external components (reward::OracleCounts);
    /// absent otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub oracle_cached: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub oracle_fresh: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub oracle_failed: Option<usize>,
    /// PMO's AUC of the top-1, top-10 and top-100 mean reward over the oracle calls so far, as if
    /// the run ended here (train::sample_efficiency); absent before the first valid molecule.
    #[serde(flatten)]
    pub auc: Option<Auc>,
    /// Where the sampler went and how it chose (absent from runs made before they existed).
    #[serde(flatten)]
    pub mechanism: Mechanism,
}

impl IterationMetrics {
    /// The serialised field names in order: the columns of a metrics CSV.
    pub const FIELDS: &'static [&'static str] = &[
        "step",
        "loss",
        "log_z",
        "reward_median",
        "reward_mean",
        "reward_max",
        "mean_frags",
        "sample_len",
        "trajectories",
        "unique_molecules",
        "modes",
        "modes_0875",
        "modes_1",
        "batch_similarity",
        "states",
        "sample_s",
        "reward_s",
        "learn_s",
        "policy_lag",
        "oracle_cached",
        "oracle_fresh",
        "oracle_failed",
        "auc_top1",
        "auc_top10",
        "auc_top100",
        "ln_actions",
        "ln_actions_stop",
        "ln_actions_add_node",
        "ln_actions_set_edge",
        "stop_prob_by_size",
        "frags_distribution",
        "entropy",
        "entropy_ratio",
        "entropy_by_ln_actions",
    ];
}

/// What one iteration produced.
#[derive(Debug)]
pub struct Iteration {
    pub metrics: IterationMetrics,
    pub samples: Vec<Sample>,
    pub trajectories: Vec<Trajectory>,
    /// Molecules of this batch that became modes, per threshold.
    pub new_modes: Vec<NewMode>,
}
