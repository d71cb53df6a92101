//! One-step soft Q-learning with an n-step soft backup, as the reference implements it
//! (objectives.md §4).

use tch::Tensor;

use super::batch::TrajectoryBatch;
use crate::models::ActionCategorical;

/// Settings of one-step soft Q-learning (objectives.md §4).
#[derive(Debug, Clone, Copy)]
pub struct SqlConfig {
    /// Reward scale α: R̃ = ℓ / α.
    pub alpha: f64,
    pub gamma: f64,
    /// Added to the terminal target of invalid trajectories.
    pub penalty: f64,
    /// Number of backup sweeps along the sampled paths.
    pub nstep: usize,
}

impl Default for SqlConfig {
    fn default() -> Self {
        SqlConfig {
            alpha: 0.01,
            gamma: 1.0,
            penalty: -10.0,
            nstep: 1,
        }
    }
}

/// One-step SQL with an n-step soft backup along the sampled path: targets y_t = γ V(s_{t+1}), or
/// R̃_k + (1 − valid_k) · penalty at the last step, with V(s) = T_s ln Σ exp(Q(s, ·) / T_s) of a
/// detached copy of Q; then min(max traj_len, n) times the taken entries of that copy are overwritten
/// by the targets and the targets recomputed. Loss = mean over all steps of (Q(s_t, a_t) − y_t)².
pub fn one_step_sql_loss(
    policy: &ActionCategorical,
    batch: &TrajectoryBatch,
    valid: &[bool],
    config: SqlConfig,
) -> Tensor {
    let dev = policy.stop.device();
    // Per step: the next step's index (the step itself at a trajectory's end, where it is unused),
    // whether it is the last step, and its terminal target R̃_k + (1 − valid_k) · penalty.
    let steps = batch.actions.len();
    let (mut next, mut last, mut terminal) = (
        Vec::with_capacity(steps),
        Vec::with_capacity(steps),
        Vec::with_capacity(steps),
    );
    let mut at = 0usize;
    for (k, &len) in batch.traj_lens.iter().enumerate() {
        let reward = f64::from(batch.log_rewards[k]) / config.alpha
            + if valid[k] { 0.0 } else { config.penalty };
        for t in 0..len {
            let is_last = t + 1 == len;
            next.push(if is_last { at } else { at + 1 } as i64);
            last.push(is_last);
            terminal.push(reward);
            at += 1;
        }
    }
    let next = Tensor::from_slice(&next).to_device(dev);
    let bootstraps = Tensor::from_slice(&last).to_device(dev).logical_not();
    let terminal = Tensor::from_slice(&terminal)
        .to_device(dev)
        .to_kind(policy.stop.kind());
    let targets = |q: &ActionCategorical| {
        let bootstrap = q.soft_value().index_select(0, &next) * config.gamma;
        bootstrap.where_self(&bootstraps, &terminal)
    };
    let frozen = policy.detach();
    let mut y = targets(&frozen);
    let sweeps = config
        .nstep
        .min(batch.traj_lens.iter().copied().max().unwrap_or(0));
    for _ in 0..sweeps {
        y = targets(&frozen.with_taken(&batch.actions, &y));
    }
    (policy.taken(&batch.actions) - y.detach())
        .square()
        .mean(policy.stop.kind())
}
