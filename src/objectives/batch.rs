//! Complete trajectories concatenated in order, with the backward log-probabilities and
//! log-rewards the objectives read.

use tch::Tensor;

use crate::env::{num_parents, Action, State, Trajectory};

/// Complete trajectories concatenated in order: every (state, action) pair, with what the losses need.
#[derive(Debug, Clone)]
pub struct TrajectoryBatch {
    pub states: Vec<State>,
    pub actions: Vec<Action>,
    /// Number of (state, action) pairs of each trajectory.
    pub traj_lens: Vec<usize>,
    /// ln P_B of each step: −ln max(1, n_back(s_{t+1})), 0 for the Stop step.
    pub log_pb: Vec<f32>,
    /// ℓ_k = β ln r_k per trajectory (−75 for invalid ones).
    pub log_rewards: Vec<f32>,
}

impl TrajectoryBatch {
    /// Concatenates trajectories (each ending with Stop) with their log-rewards.
    pub fn new(trajectories: &[Trajectory], log_rewards: Vec<f32>) -> Self {
        let mut states = Vec::new();
        let mut actions = Vec::new();
        let mut log_pb = Vec::new();
        for t in trajectories {
            for (i, (s, &a)) in t.states.iter().zip(&t.actions).enumerate() {
                states.push(s.clone());
                actions.push(a);
                log_pb.push(match t.states.get(i + 1) {
                    Some(next) if a != Action::Stop => -(num_parents(next).max(1) as f32).ln(),
                    _ => 0.0,
                });
            }
        }
        TrajectoryBatch {
            states,
            actions,
            traj_lens: trajectories.iter().map(|t| t.actions.len()).collect(),
            log_pb,
            log_rewards,
        }
    }

    pub fn num_trajectories(&self) -> usize {
        self.traj_lens.len()
    }

    /// Index of the first state of each trajectory (its s0) in `states`.
    pub fn first_states(&self) -> Vec<i64> {
        let mut at = 0;
        self.traj_lens
            .iter()
            .map(|&len| {
                let first = at as i64;
                at += len;
                first
            })
            .collect()
    }

    /// Trajectory of each step, for per-trajectory sums.
    pub(crate) fn step_trajectory(&self) -> Vec<i64> {
        self.traj_lens
            .iter()
            .enumerate()
            .flat_map(|(k, &len)| std::iter::repeat_n(k as i64, len))
            .collect()
    }

    /// Σ over each trajectory's steps of a per-step tensor (S,) → (K,).
    pub(crate) fn per_trajectory_sum(&self, per_step: &Tensor) -> Tensor {
        let index = Tensor::from_slice(&self.step_trajectory()).to_device(per_step.device());
        Tensor::zeros(
            [self.num_trajectories() as i64],
            (per_step.kind(), per_step.device()),
        )
        .index_add(0, &index, per_step)
    }
}
