//! Trajectory balance, the GFlowNet objective (objectives.md §2).

use tch::Tensor;

use super::batch::TrajectoryBatch;
use crate::models::ActionCategorical;

/// Trajectory balance clamps log-rewards from below at −75.
pub const TB_LOG_REWARD_CLAMP: f32 = -75.0;

/// loss_TB = mean_k (log Z + Σ_t ln P_F(a_t|s_t) − max(ℓ_k, −75) − Σ_t ln P_B,t)²
///
/// `policy` is the categorical of every state of the batch (temperature 1: TB is not decoupled),
/// `log_z` the logZ head at each state (its value at each trajectory's s0 is used).
pub fn trajectory_balance_loss(
    policy: &ActionCategorical,
    log_z: &Tensor,
    batch: &TrajectoryBatch,
) -> Tensor {
    let (dev, kind) = (log_z.device(), log_z.kind());
    let log_pf = batch.per_trajectory_sum(&policy.log_prob(&batch.actions));
    let log_pb = batch.per_trajectory_sum(
        &Tensor::from_slice(&batch.log_pb)
            .to_device(dev)
            .to_kind(kind),
    );
    let first = Tensor::from_slice(&batch.first_states()).to_device(dev);
    let log_z = log_z.view([-1]).index_select(0, &first);
    let clamped: Vec<f32> = batch
        .log_rewards
        .iter()
        .map(|&l| l.max(TB_LOG_REWARD_CLAMP))
        .collect();
    let log_r = Tensor::from_slice(&clamped).to_device(dev).to_kind(kind);
    (log_z + log_pf - log_r - log_pb).square().mean(kind)
}
