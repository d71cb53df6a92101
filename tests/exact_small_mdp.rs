//! Exactness on a small MDP (issue: training, item 6): three fragments (Br, C, C=C; 1, 1 and 2 stems),
//! at most two nodes, a synthetic reward per terminal tree and β = 1. The exact targets come from
//! dynamic programming over the enumerated states (src/exact.rs); a small graph transformer
//! trained on-policy with each objective must reach them within total variation 0.05. The learned
//! distributions are computed exactly from the network's policy, not from samples.

use fragflow::env::{random_trajectory, FragmentMdp, PolicyBatch};
use fragflow::exact::{small_mdp, total_variation, StateSpace};
use fragflow::models::{
    ActionCategorical, GraphTransformerConfig, GraphTransformerGfn, LOG_Z_GROUP,
};
use fragflow::objectives::{path_consistency_loss, trajectory_balance_loss, TrajectoryBatch};
use fragflow::train::sample_trajectories;
use rand::SeedableRng;
use tch::nn::{self, OptimizerConfig};
use tch::Device;

const FRAGMENTS: [usize; 3] = [0, 1, 15];
const MAX_FRAGS: usize = 2;
const ALPHA: f64 = 1.0;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Objective {
    Tb,
    Pcl { decoupled: bool },
}

/// ℓ(x) = ln r(x), r(x) a fixed value in [0.5, 1.5] per terminal tree (by enumeration index).
fn synthetic_log_reward(space: &StateSpace) -> Vec<f64> {
    (0..space.len())
        .map(|i| (0.5 + ((i * 37) % 11) as f64 / 10.0).ln())
        .collect()
}

fn exact_target(space: &StateSpace, log_reward: &[f64], objective: Objective) -> Vec<f64> {
    match objective {
        Objective::Tb => {
            let (policy, _) = space.trajectory_balance_policy(log_reward);
            space.terminal_distribution(&policy)
        }
        Objective::Pcl { decoupled } => {
            let (policy, _) = space.soft_optimal_policy(log_reward, ALPHA, decoupled);
            space.terminal_distribution(&policy)
        }
    }
}

/// The terminal distribution of the network's policy, exactly.
fn learned(
    net: &GraphTransformerGfn,
    mdp: &FragmentMdp,
    space: &StateSpace,
    decoupled: bool,
) -> Vec<f64> {
    let batch = PolicyBatch::new(mdp, &space.states);
    let pairs: Vec<(usize, fragflow::env::Action)> = space
        .actions
        .iter()
        .enumerate()
        .flat_map(|(i, actions)| actions.iter().map(move |(a, _)| (i, *a)))
        .collect();
    let log_p = tch::no_grad(|| {
        let out = net.forward(&batch);
        ActionCategorical::new(&out, &batch, decoupled).log_probs_of(&pairs)
    });
    let mut p = Vec::<f64>::try_from(log_p.exp().to_kind(tch::Kind::Double))
        .unwrap()
        .into_iter();
    let policy: Vec<Vec<f64>> = space
        .actions
        .iter()
        .map(|a| p.by_ref().take(a.len()).collect())
        .collect();
    space.terminal_distribution(&policy)
}

/// Trains a small network on-policy with `objective` and returns its terminal distribution.
fn train(
    mdp: &FragmentMdp,
    space: &StateSpace,
    log_reward: &[f64],
    objective: Objective,
) -> Vec<f64> {
    tch::manual_seed(7);
    let vs = nn::VarStore::new(Device::Cpu);
    let config = GraphTransformerConfig {
        num_emb: 32,
        num_layers: 2,
        num_heads: 2,
        ..GraphTransformerConfig::default()
    };
    let net = GraphTransformerGfn::with_config(&vs.root(), config);
    let mut opt = nn::Adam::default().build(&vs, 3e-3).unwrap();
    opt.set_lr_group(LOG_Z_GROUP, 3e-2);
    let decoupled = matches!(objective, Objective::Pcl { decoupled: true });
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for _ in 0..400 {
        // Half on-policy, half from the uniform policy: both objectives hold on any full-support
        // sampling, and the uniform half keeps an on-policy collapse onto one tree from hiding the
        // rest of the state space (both losses are zero on a deterministic policy's only path).
        let mut trajs = sample_trajectories(&net, mdp, 16, decoupled);
        trajs.extend((0..16).map(|_| random_trajectory(mdp, &mut rng)));
        let rewards = trajs
            .iter()
            .map(|t| log_reward[space.index_of(t.terminal()).expect("reachable")] as f32)
            .collect();
        let batch = TrajectoryBatch::new(&trajs, rewards);
        let pb = PolicyBatch::new(mdp, &batch.states);
        let out = net.forward(&pb);
        let policy = ActionCategorical::new(&out, &pb, decoupled);
        let loss = match objective {
            Objective::Tb => trajectory_balance_loss(&policy, &out.log_z, &batch),
            Objective::Pcl { .. } => path_consistency_loss(&policy, &out.log_z, &batch, ALPHA),
        };
        opt.backward_step(&loss);
    }
    learned(&net, mdp, space, decoupled)
}

/// Per terminal tree, the mean ln |A(s)| over the states of the paths that reach it (Stop state
/// included): how much of a "hub" route it takes.
fn hubness(space: &StateSpace) -> Vec<f64> {
    let (mut paths, mut sum, mut depth) = (
        vec![0.0; space.len()],
        vec![0.0; space.len()],
        vec![0usize; space.len()],
    );
    paths[0] = 1.0;
    for i in 0..space.len() {
        let ln_a = (space.actions[i].len() as f64).ln();
        for (_, next) in &space.actions[i] {
            if let Some(j) = *next {
                paths[j] += paths[i];
                sum[j] += sum[i] + paths[i] * ln_a;
                depth[j] = depth[i] + 1;
            }
        }
    }
    (0..space.len())
        .map(|i| {
            let ln_a = (space.actions[i].len() as f64).ln();
            (sum[i] + paths[i] * ln_a) / (paths[i] * (depth[i] + 1) as f64)
        })
        .collect()
}

fn expectation(p: &[f64], f: &[f64]) -> f64 {
    p.iter().zip(f).map(|(a, b)| a * b).sum()
}

#[test]
fn objectives_learn_their_exact_targets_and_decoupling_moves_mass_off_hubs() {
    let mdp = small_mdp(&FRAGMENTS, MAX_FRAGS).unwrap();
    let space = StateSpace::enumerate(&mdp, 10_000).unwrap();
    let terminals = (0..space.len()).filter(|&i| space.is_terminal(i)).count();
    let log_reward = synthetic_log_reward(&space);
    let hub = hubness(&space);
    println!(
        "small MDP: fragments {FRAGMENTS:?}, at most {MAX_FRAGS} nodes: {} states, {terminals} terminal",
        space.len()
    );
    let mut exact = Vec::new();
    for objective in [
        Objective::Tb,
        Objective::Pcl { decoupled: false },
        Objective::Pcl { decoupled: true },
    ] {
        let target = exact_target(&space, &log_reward, objective);
        let got = train(&mdp, &space, &log_reward, objective);
        let tv = total_variation(&got, &target);

        println!(
            "{objective:?}: TV(learned, exact) = {tv:.4}; E[hubness] exact {:.4}, learned {:.4}",
            expectation(&target, &hub),
            expectation(&got, &hub)
        );
        assert!(tv < 0.05, "{objective:?}: total variation {tv}");
        exact.push(target);
    }
    // The paper's effect: plain PCL (SQL) rewards the entropy of states with many actions, so it
    // puts more mass than decoupled PCL on trees reached through such states.
    let (plain, decoupled) = (expectation(&exact[1], &hub), expectation(&exact[2], &hub));
    println!(
        "TV(PCL, decoupled PCL) = {:.4}, TV(PCL, TB) = {:.4}, TV(decoupled PCL, TB) = {:.4}",
        total_variation(&exact[1], &exact[2]),
        total_variation(&exact[1], &exact[0]),
        total_variation(&exact[2], &exact[0])
    );
    assert!(
        plain > decoupled,
        "E[hubness]: PCL {plain} vs decoupled {decoupled}"
    );
}
