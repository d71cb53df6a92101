//! A synthetic service database for load tests and `fragflow bench dashboard`: many runs of two
//! methods stored directly (no training), with real molecules (random trees of the fragment MDP,
//! assembled by RDKit) and metrics rows of the shape training writes. Rewards and curves are
//! made up; only the amounts of data are meant to be real.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;

use crate::env::{random_trajectory, FragmentMdp, MoleculeBuilder, TreeRecord};
use crate::storage::{IterationRecord, MoleculeRow, Result, RunStatus, Store};
use crate::train::{Algo, NewMode, TrainConfig};

/// How many runs, and how large.
#[derive(Debug, Clone)]
pub struct FixtureSpec {
    /// Runs in all: the long ones PCL (α = 1) seeds 0, 1, ..., then alternately TB and decoupled
    /// PCL (α = 10), seeds counting up per method.
    pub runs: usize,
    /// The first `long` runs have `long_steps` steps, the others `short_steps`.
    pub long: usize,
    pub long_steps: usize,
    pub short_steps: usize,
    pub batch: usize,
    /// Of the runs after the long ones: this many stay `running`, the next `queued` ones have no
    /// steps yet; the rest are finished.
    pub running: usize,
    pub queued: usize,
}

impl FixtureSpec {
    /// The dashboard's load case: 50 runs, 3 of them 1500 steps × 64 molecules, 5 running and
    /// 20 queued.
    pub fn dashboard() -> FixtureSpec {
        FixtureSpec {
            runs: 50,
            long: 3,
            long_steps: 1500,
            short_steps: 40,
            batch: 64,
            running: 5,
            queued: 20,
        }
    }
}

/// A molecule the fixture stores: canonical SMILES, fragments and tree.
struct PoolMolecule {
    smiles: String,
    num_frags: usize,
    tree: serde_json::Value,
}

/// Random trees of the fragment MDP that RDKit assembles.
fn molecule_pool(n: usize, seed: u64) -> Vec<PoolMolecule> {
    let mdp = FragmentMdp::bengio2021();
    let Ok(builder) = MoleculeBuilder::new(mdp.library()) else {
        return Vec::new();
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut pool = Vec::with_capacity(n);
    while pool.len() < n {
        let traj = random_trajectory(&mdp, &mut rng);
        if let Ok((_, smiles)) = builder.canonical_smiles(traj.terminal()) {
            let tree = TreeRecord::from_state(&mdp, traj.terminal());
            pool.push(PoolMolecule {
                smiles,
                num_frags: tree.frags.len(),
                tree: serde_json::to_value(&tree).unwrap_or_default(),
            });
        }
    }
    pool
}

/// Stores the fixture's runs into `store` (one transaction per iteration, as training does) and
/// returns their ids. `progress` is told after each stored iteration.
pub async fn store_fixture(
    store: &Store,
    spec: &FixtureSpec,
    mut progress: impl FnMut(),
) -> Result<Vec<i64>> {
    let pool = molecule_pool(400, 7);
    let mut ids = Vec::new();
    for i in 0..spec.runs {
        let after_long = i.checked_sub(spec.long);
        let tb = after_long.is_some_and(|k| k % 2 == 0);
        let config = TrainConfig {
            algo: if tb { Algo::Tb } else { Algo::Pcl },
            decoupled: after_long.is_some() && !tb,
            alpha: if after_long.is_some() && !tb {
                10.0
            } else {
                1.0
            },
            seed: after_long.map_or(i, |k| k / 2) as u64,
            batch_size: spec.batch,
            ..TrainConfig::default()
        };
        let (steps, status) = match after_long {
            None => (spec.long_steps, RunStatus::Finished),
            Some(k) if k < spec.running => (spec.short_steps, RunStatus::Running),
            Some(k) if k < spec.running + spec.queued => (0, RunStatus::Queued),
            Some(_) => (spec.short_steps, RunStatus::Finished),
        };
        let target = steps.max(spec.short_steps);
        let run = store
            .create_run(
                Some(&format!("fixture-{i}")),
                &["fixture".to_owned()],
                &TrainConfig {
                    steps: target,
                    ..config.clone()
                },
                target as i64,
                |id| format!("fixture/{id}"),
            )
            .await?;
        let mut rng = ChaCha8Rng::seed_from_u64(1000 + i as u64);
        let (mut modes_0875, mut modes) = (0usize, 0usize);
        let mut seen = std::collections::HashSet::new();
        for step in 1..=steps {
            let progress_frac = step as f64 / spec.long_steps as f64;
            let level = if tb { 0.75 } else { 0.6 } * (1.0 - (-4.0 * progress_frac).exp());
            let mut molecules = Vec::with_capacity(spec.batch);
            let mut new_modes = Vec::new();
            let mut rewards = Vec::with_capacity(spec.batch);
            for seq in 0..spec.batch {
                let m = &pool[rng.gen_range(0..pool.len())];
                let reward: f64 = (level + rng.gen_range(-0.25..0.3)).clamp(1e-4, 1.05);
                rewards.push(reward);
                if reward >= 0.875 && seen.insert(m.smiles.clone()) {
                    modes_0875 += 1;
                    new_modes.push(NewMode {
                        step,
                        threshold: 0.875,
                        smiles: m.smiles.clone(),
                        reward,
                        components: None,
                    });
                    if reward >= config.mode_threshold {
                        modes += 1;
                        new_modes.push(NewMode {
                            step,
                            threshold: config.mode_threshold,
                            smiles: m.smiles.clone(),
                            reward,
                            components: None,
                        });
                    }
                }
                molecules.push(MoleculeRow {
                    step: step as i64,
                    seq: seq as i64,
                    smiles: m.smiles.clone(),
                    reward,
                    proxy_raw: Some(reward * 8.0),
                    num_frags: m.num_frags as i64,
                    tree: m.tree.clone(),
                    components: None,
                });
            }
            rewards.sort_by(f64::total_cmp);
            let metrics = json!({
                "step": step,
                "loss": 10.0 * (-3.0 * progress_frac).exp() + rng.gen_range(0.0..1.0),
                "log_z": if tb { json!(8.0 * (1.0 - (-3.0 * progress_frac).exp())) } else { json!(null) },
                "reward_median": rewards[rewards.len() / 2],
                "reward_mean": rewards.iter().sum::<f64>() / rewards.len() as f64,
                "reward_max": rewards[rewards.len() - 1],
                "mean_frags": molecules.iter().map(|m| m.num_frags as f64).sum::<f64>() / molecules.len() as f64,
                "sample_len": 8.0,
                "trajectories": step * spec.batch,
                "unique_molecules": seen.len().max(step.min(pool.len())),
                "modes": modes,
                "modes_0875": modes_0875,
                "modes_1": 0,
                "batch_similarity": 0.2,
                "states": 8 * spec.batch,
                "sample_s": 0.4, "reward_s": 0.1, "learn_s": 0.6,
                "ln_actions": 4.5, "ln_actions_stop": 4.8, "ln_actions_add_node": 4.4,
                "ln_actions_set_edge": 3.9, "stop_prob_by_size": [null, 0.1, 0.2, 0.2, 0.3, 0.3, 0.4, 0.5, null],
                "frags_distribution": [0.0, 0.05, 0.1, 0.15, 0.2, 0.2, 0.15, 0.1, 0.05],
                "entropy": 3.0, "entropy_ratio": 0.7,
                "entropy_by_ln_actions": [null, 0.5, 1.2, 2.0, 2.8, 3.1, null, null, null],
            });
            let record = IterationRecord {
                step: step as i64,
                metrics,
                molecules,
                modes: new_modes,
            };
            store.insert_iteration(run.id, &record).await?;
            progress();
        }
        if status != RunStatus::Queued {
            store.set_run_status(run.id, status, None).await?;
        }
        ids.push(run.id);
    }
    Ok(ids)
}
