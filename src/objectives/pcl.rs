//! Path consistency (trajectory soft-Q learning) on complete trajectories (objectives.md §3).

use tch::Tensor;

use super::batch::TrajectoryBatch;
use crate::models::ActionCategorical;

/// loss_PCL = mean_k (V0 + Σ_t T_{s_t} ln π(a_t|s_t) − ℓ_k / α)²: path consistency of the undiscounted,
/// deterministic MDP with terminal reward ℓ / α, where T_s ln π(a|s) = Q(s, a) − V(s).
///
/// With `policy` built decoupled, T_s = 1 / max(1, ln |A(s)|) (decoupled SQL); else T_s = 1 (SQL).
/// α is the paper's temperature τ (sql_alpha). The intended per-trajectory form, not the reference's
/// B × B broadcast (equal here, since V0 is the same for every trajectory).
pub fn path_consistency_loss(
    policy: &ActionCategorical,
    log_z: &Tensor,
    batch: &TrajectoryBatch,
    alpha: f64,
) -> Tensor {
    let dev = log_z.device();
    let step_temperature = policy.temperature.shallow_clone();
    let soft_log_pi = policy.log_prob(&batch.actions) * step_temperature;
    let path = batch.per_trajectory_sum(&soft_log_pi);
    let first = Tensor::from_slice(&batch.first_states()).to_device(dev);
    let v0 = log_z.view([-1]).index_select(0, &first);
    let target = Tensor::from_slice(&batch.log_rewards)
        .to_device(dev)
        .to_kind(log_z.kind())
        / alpha;
    (v0 + path - target).square().mean(log_z.kind())
}
