//! The one contract every training objective keeps: its loss on a chunk of a batch, and the chunk's
//! weight in the batch's loss.

use tch::Tensor;

use super::batch::TrajectoryBatch;
use super::one_step_sql::{one_step_sql_loss, SqlConfig};
use super::pcl::path_consistency_loss;
use super::trajectory_balance::trajectory_balance_loss;
use crate::models::ActionCategorical;

/// A training objective: its loss on a chunk of a batch, and the chunk's weight in the batch's loss,
/// so that a batch learned in chunks (whose gradients accumulate) gets the gradient of the whole
/// batch's loss.
#[derive(Debug, Clone, Copy)]
pub enum Objective {
    /// GFlowNet trajectory balance (objectives.md §2): a mean over trajectories.
    TrajectoryBalance,
    /// Path consistency / trajectory soft-Q with reward scale α (objectives.md §3): a mean over
    /// trajectories.
    PathConsistency { alpha: f64 },
    /// The reference's one-step SQL with an n-step soft backup (objectives.md §4): a mean over states.
    OneStepSql(SqlConfig),
}

impl Objective {
    /// The loss of `chunk` alone, from the policy (and, where used, the logZ head) at its states;
    /// `valid` says which of its trajectories built a valid molecule.
    pub fn loss(
        &self,
        policy: &ActionCategorical,
        log_z: &Tensor,
        chunk: &TrajectoryBatch,
        valid: &[bool],
    ) -> Tensor {
        match *self {
            Objective::TrajectoryBalance => trajectory_balance_loss(policy, log_z, chunk),
            Objective::PathConsistency { alpha } => {
                path_consistency_loss(policy, log_z, chunk, alpha)
            }
            Objective::OneStepSql(config) => one_step_sql_loss(policy, chunk, valid, config),
        }
    }

    /// The chunk's share of a batch of `trajectories` trajectories and `states` states: its
    /// trajectories' fraction for a mean over trajectories, its states' for a mean over states.
    pub fn share(&self, chunk: &TrajectoryBatch, trajectories: usize, states: usize) -> f64 {
        match self {
            Objective::TrajectoryBalance | Objective::PathConsistency { .. } => {
                chunk.num_trajectories() as f64 / trajectories as f64
            }
            Objective::OneStepSql(_) => chunk.states.len() as f64 / states as f64,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{random_trajectory, FragmentMdp, PolicyBatch, Trajectory};
    use crate::models::{ActionCategorical, GraphTransformerGfn};
    use crate::objectives::TB_LOG_REWARD_CLAMP;
    use rand::SeedableRng;
    use tch::{nn, nn::OptimizerConfig, Device, Kind};

    fn setup() -> (
        nn::VarStore,
        GraphTransformerGfn,
        FragmentMdp,
        TrajectoryBatch,
    ) {
        tch::manual_seed(2);
        let vs = nn::VarStore::new(Device::Cpu);
        let net = GraphTransformerGfn::new(&vs.root());
        let mdp = FragmentMdp::bengio2021().with_max_frags(3).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let trajs: Vec<Trajectory> = (0..4).map(|_| random_trajectory(&mdp, &mut rng)).collect();
        let batch = TrajectoryBatch::new(&trajs, vec![-35.6, -80.0, -5.0, -294.7]);
        (vs, net, mdp, batch)
    }

    /// Per-trajectory Σ ln π(a_t|s_t) and Σ T ln π, recomputed entry by entry from the log-softmax.
    fn sums(policy: &ActionCategorical, batch: &TrajectoryBatch) -> Vec<(f64, f64)> {
        let lp = policy.log_prob(&batch.actions);
        let mut out = vec![(0.0, 0.0); batch.num_trajectories()];
        for (i, &k) in batch.step_trajectory().iter().enumerate() {
            let l = lp.double_value(&[i as i64]);
            out[k as usize].0 += l;
            out[k as usize].1 += l * policy.temperature.double_value(&[i as i64]);
        }
        out
    }

    #[test]
    fn trajectory_balance_is_its_formula_and_zero_at_balance() {
        let (_vs, net, mdp, batch) = setup();
        let pb = PolicyBatch::new(&mdp, &batch.states);
        let out = net.forward(&pb);
        let policy = ActionCategorical::new(&out, &pb, false);
        let loss = trajectory_balance_loss(&policy, &out.log_z, &batch).double_value(&[]);
        let log_z = out.log_z.double_value(&[0, 0]);
        let mut expected = 0.0;
        let mut at = 0;
        for (k, (lpf, _)) in sums(&policy, &batch).into_iter().enumerate() {
            let lpb: f64 = batch.log_pb[at..at + batch.traj_lens[k]]
                .iter()
                .map(|&x| f64::from(x))
                .sum();
            at += batch.traj_lens[k];
            let lr = f64::from(batch.log_rewards[k].max(TB_LOG_REWARD_CLAMP));
            expected += (log_z + lpf - lr - lpb).powi(2) / batch.num_trajectories() as f64;
        }
        assert!(
            (loss - expected).abs() < 1e-3 * expected.max(1.0),
            "{loss} vs {expected}"
        );
        // One trajectory whose log Z balances it exactly has zero loss.
        let single = TrajectoryBatch::new(
            &[Trajectory {
                states: batch.states[..batch.traj_lens[0]].to_vec(),
                actions: batch.actions[..batch.traj_lens[0]].to_vec(),
            }],
            vec![batch.log_rewards[0]],
        );
        let pb1 = PolicyBatch::new(&mdp, &single.states);
        let out1 = net.forward(&pb1);
        let pol1 = ActionCategorical::new(&out1, &pb1, false);
        let (lpf, _) = sums(&pol1, &single)[0];
        let lpb: f64 = single.log_pb.iter().map(|&x| f64::from(x)).sum();
        let balanced = f64::from(single.log_rewards[0].max(TB_LOG_REWARD_CLAMP)) + lpb - lpf;
        let z = Tensor::full(
            [single.states.len() as i64, 1],
            balanced,
            (Kind::Float, Device::Cpu),
        );
        assert!(trajectory_balance_loss(&pol1, &z, &single).double_value(&[]) < 1e-6);
    }

    /// With n sweeps, a trajectory of length ≤ n backs its terminal target up the whole path through
    /// the taken entries: at convergence of the sweeps, y_t = γ V(s_{t+1}) of the modified Q.
    #[test]
    fn one_step_sql_targets() {
        let (_vs, net, mdp, batch) = setup();
        let pb = PolicyBatch::new(&mdp, &batch.states);
        let out = tch::no_grad(|| net.forward(&pb));
        let policy = ActionCategorical::new(&out, &pb, true);
        let valid = vec![true, false, true, true];
        let config = SqlConfig {
            alpha: 2.0,
            nstep: 0,
            ..SqlConfig::default()
        };
        // n = 0: one-step targets; check the loss by hand.
        let loss = one_step_sql_loss(&policy, &batch, &valid, config).double_value(&[]);
        let q = policy.taken(&batch.actions);
        let v = policy.soft_value();
        let mut expected = 0.0;
        let mut at = 0;
        for (k, &len) in batch.traj_lens.iter().enumerate() {
            for t in 0..len {
                let y = if t + 1 == len {
                    f64::from(batch.log_rewards[k]) / 2.0 + if valid[k] { 0.0 } else { -10.0 }
                } else {
                    v.double_value(&[(at + 1) as i64])
                };
                expected += (q.double_value(&[at as i64]) - y).powi(2);
                at += 1;
            }
        }
        expected /= batch.actions.len() as f64;
        assert!(
            (loss - expected).abs() < 1e-3 * expected.max(1.0),
            "{loss} vs {expected}"
        );
        // Many sweeps: the taken entries become a fixed point of the backup.
        let deep = SqlConfig {
            alpha: 2.0,
            nstep: 30,
            ..SqlConfig::default()
        };
        let l30 = one_step_sql_loss(&policy, &batch, &valid, deep).double_value(&[]);
        let l31 = one_step_sql_loss(&policy, &batch, &valid, SqlConfig { nstep: 31, ..deep })
            .double_value(&[]);
        assert!((l30 - l31).abs() < 1e-3 * l30.max(1.0));
    }

    /// Autograd gradients of TB and PCL with respect to the network's outputs (logits and log Z, as
    /// float64 leaves) against central finite differences; SQL's against its stop-gradient form.
    #[test]
    fn gradients_match_finite_differences() {
        use crate::models::PolicyOutput;
        let (_vs, _net, mdp, batch) = setup();
        let pb = PolicyBatch::new(&mdp, &batch.states);
        let (b, n, e) = (
            batch.states.len() as i64,
            pb.num_nodes() as i64,
            pb.num_edges() as i64,
        );
        let shapes = [[b, 1], [n, 72], [e, 12], [b, 1]];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let data: Vec<Vec<f64>> = shapes
            .iter()
            .map(|s| {
                (0..s[0] * s[1])
                    .map(|_| rand::Rng::gen_range(&mut rng, -2.0..2.0))
                    .collect()
            })
            .collect();
        let tensors = |d: &[Vec<f64>], grad: bool| -> Vec<Tensor> {
            d.iter()
                .zip(&shapes)
                .map(|(v, s)| {
                    Tensor::from_slice(v)
                        .view([s[0], s[1]])
                        .set_requires_grad(grad)
                })
                .collect()
        };
        let output = |t: &[Tensor]| PolicyOutput {
            stop: t[0].shallow_clone(),
            add_node: t[1].shallow_clone(),
            set_edge_attr: t[2].shallow_clone(),
            log_z: t[3].shallow_clone(),
            graph_out: t[3].zeros_like(),
        };
        type Loss = fn(&ActionCategorical, &Tensor, &TrajectoryBatch) -> Tensor;
        let losses: [(&str, bool, Loss); 3] = [
            ("tb", false, |p, z, b| trajectory_balance_loss(p, z, b)),
            ("pcl", false, |p, z, b| path_consistency_loss(p, z, b, 0.7)),
            ("decoupled pcl", true, |p, z, b| {
                path_consistency_loss(p, z, b, 0.7)
            }),
        ];
        for (name, decoupled, loss) in losses {
            let value = |d: &[Vec<f64>]| {
                let t = tensors(d, false);
                let out = output(&t);
                loss(
                    &ActionCategorical::new(&out, &pb, decoupled),
                    &out.log_z,
                    &batch,
                )
                .double_value(&[])
            };
            let leaves = tensors(&data, true);
            let out = output(&leaves);
            loss(
                &ActionCategorical::new(&out, &pb, decoupled),
                &out.log_z,
                &batch,
            )
            .backward();
            for (k, leaf) in leaves.iter().enumerate() {
                let grad = Vec::<f64>::try_from(leaf.grad().flatten(0, -1)).unwrap();
                for i in (0..grad.len()).step_by((grad.len() / 7).max(1)) {
                    let h = 1e-6;
                    let (mut up, mut down) = (data.clone(), data.clone());
                    up[k][i] += h;
                    down[k][i] -= h;
                    let numeric = (value(&up) - value(&down)) / (2.0 * h);
                    assert!(
                        (numeric - grad[i]).abs() < 1e-4 * (1.0 + numeric.abs()),
                        "{name}, leaf {k}[{i}]: {numeric} vs {}",
                        grad[i]
                    );
                }
            }
        }
        // SQL: the targets are constants (stop-gradient), so only the taken entries get a gradient.
        let leaves = tensors(&data, true);
        let out = output(&leaves);
        let policy = ActionCategorical::new(&out, &pb, true);
        let config = SqlConfig {
            alpha: 0.7,
            nstep: 2,
            ..SqlConfig::default()
        };
        let valid = vec![true; batch.num_trajectories()];
        one_step_sql_loss(&policy, &batch, &valid, config).backward();
        let g_stop = leaves[0].grad();
        // Stop is taken only at the last state of each trajectory, so ∂loss/∂Q(s, Stop) is nonzero
        // exactly there; elsewhere Q(s, Stop) enters only the detached soft-value targets.
        let mut last = std::collections::HashSet::new();
        let mut at = 0;
        for &len in &batch.traj_lens {
            at += len;
            last.insert(at - 1);
        }
        for s in 0..batch.states.len() {
            let g = g_stop.double_value(&[s as i64, 0]);
            assert_eq!(g != 0.0, last.contains(&s), "state {s}: {g}");
        }
    }

    #[test]
    fn path_consistency_is_its_formula_and_learns() {
        let (vs, net, mdp, batch) = setup();
        let alpha = 0.5;
        let pb = PolicyBatch::new(&mdp, &batch.states);
        let out = net.forward(&pb);
        let policy = ActionCategorical::new(&out, &pb, true);
        let loss = path_consistency_loss(&policy, &out.log_z, &batch, alpha).double_value(&[]);
        let v0 = out.log_z.double_value(&[0, 0]);
        let expected: f64 = sums(&policy, &batch)
            .iter()
            .zip(&batch.log_rewards)
            .map(|((_, soft), &l)| (v0 + soft - f64::from(l) / alpha).powi(2))
            .sum::<f64>()
            / batch.num_trajectories() as f64;
        assert!(
            (loss - expected).abs() < 1e-3 * expected.max(1.0),
            "{loss} vs {expected}"
        );

        // A few Adam steps on the same batch lower the loss: gradients reach V0 and the trunk.
        let mut opt = nn::Adam::default().build(&vs, 1e-3).unwrap();
        let mut first = None;
        let mut last = 0.0;
        for _ in 0..30 {
            let out = net.forward(&pb);
            let policy = ActionCategorical::new(&out, &pb, true);
            let loss = path_consistency_loss(&policy, &out.log_z, &batch, alpha);
            opt.backward_step(&loss);
            last = loss.double_value(&[]);
            first.get_or_insert(last);
        }
        assert!(last < 0.5 * first.unwrap(), "{first:?} -> {last}");
    }
}
