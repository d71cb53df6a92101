//! Trainer: one training iteration (sample with the EMA sampling model, score, learn in chunks with
//! the config's objective, update the EMA), its metrics, and checkpoint / restore.

use std::collections::HashSet;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use tch::nn;
use tch::Device;

use super::error::TrainError;
use super::iteration::{Iteration, IterationMetrics, Sample, EXTRA_MODE_THRESHOLDS};
use super::lagged_weights::LaggedWeights;
use super::pipeline::{self, Ahead, Pipeline, Scoring};
use super::score::{score_trajectories, Admission, ScoredTrajectories};
use super::{sample_batch, Mechanism, ModeTracker, NewMode, SampleEfficiency, TrainConfig};
use crate::chem::mean_pairwise_tanimoto;
use crate::env::{EnvError, FragmentMdp, MoleculeBuilder, PolicyBatch, Trajectory};
use crate::models::{ActionCategorical, GraphTransformerGfn, LOG_Z_GROUP};
use crate::objectives::TrajectoryBatch;
use crate::optim::{Adam, GroupConfig};
use crate::reward::{log_reward, Objective, OracleCounts, ScoreStore, SehProxy};
use crate::run_dir::RunDir;

/// A batch's molecules, scored: the samples, the new modes among them, the batch's mean pairwise
/// similarity, the trajectories kept (all but those beyond the oracle budget) and how the external
/// verdicts were had.
struct ScoredBatch {
    samples: Vec<Sample>,
    new_modes: Vec<NewMode>,
    batch_similarity: Option<f64>,
    kept: Vec<usize>,
    counts: OracleCounts,
}

/// The online network, its EMA sampling copy, the optimiser and the running metrics.
pub struct Trainer {
    pub config: TrainConfig,
    mdp: FragmentMdp,
    vars: nn::VarStore,
    net: GraphTransformerGfn,
    sampling_vars: nn::VarStore,
    sampling_net: GraphTransformerGfn,
    optimizer: Adam,
    /// The run's objective (the reward of every sampled molecule). With `pipeline` and external
    /// scorers it moves to the pipeline's scoring thread, which then scores every batch.
    objective: Option<Objective>,
    /// Whether the objective has external scorers (whose verdicts the metrics count).
    external: bool,
    builder: MoleculeBuilder,
    step: usize,
    seen: HashSet<String>,
    trajectories: usize,
    modes: [ModeTracker; 3],
    /// The top-k curves over the run's oracle calls (its distinct valid molecules, `seen`).
    efficiency: SampleEfficiency,
    /// With `pipeline`, the threads making the batches ahead.
    pipeline: Option<Pipeline>,
    /// With `pipeline`, the sampling weights its requests ahead were made with (checkpointed).
    lagged: LaggedWeights,
}

impl Trainer {
    pub fn new(config: TrainConfig, proxy: SehProxy, device: Device) -> Result<Self, TrainError> {
        config.validate()?;
        config.precision.warn_if_slow(device);
        let objective = Objective::from_config(&config.objective, proxy)?;
        let external = objective.has_external_scorers();
        let mdp = FragmentMdp::bengio2021().with_max_frags(config.max_frags)?;
        let vars = nn::VarStore::new(device);
        let mut sampling_vars = nn::VarStore::new(device);
        // Both initialisations draw from libtorch's generator (the sampling copy's is overwritten).
        let (net, sampling_net) = super::rng::with_seed(config.seed as i64, || {
            (
                GraphTransformerGfn::with_config(&vars.root(), config.network()),
                GraphTransformerGfn::with_config(&sampling_vars.root(), config.network()),
            )
        });
        sampling_vars.copy(&vars)?;
        let groups = vec![
            GroupConfig {
                lr: config.lr,
                weight_decay: config.weight_decay,
            },
            GroupConfig {
                lr: config.z_lr,
                weight_decay: 0.0,
            },
        ];
        let optimizer = Adam::new(&vars, groups, |name| {
            if name.starts_with("log_z") {
                LOG_Z_GROUP
            } else {
                0
            }
        });
        let builder = MoleculeBuilder::new(mdp.library()).map_err(EnvError::from)?;
        let modes = [
            ModeTracker::new(config.mode_threshold, config.mode_similarity),
            ModeTracker::new(EXTRA_MODE_THRESHOLDS[0], config.mode_similarity),
            ModeTracker::new(EXTRA_MODE_THRESHOLDS[1], config.mode_similarity),
        ];
        // The pipeline's depth, resolved once: with external scorers it has a scoring thread.
        let lagged = LaggedWeights::new(pipeline::depth(config.pipeline_depth, external));
        Ok(Trainer {
            config,
            mdp,
            vars,
            net,
            sampling_vars,
            sampling_net,
            optimizer,
            objective: Some(objective),
            external,
            builder,
            step: 0,
            seen: HashSet::new(),
            trajectories: 0,
            modes,
            efficiency: SampleEfficiency::default(),
            pipeline: None,
            lagged,
        })
    }

    /// Completed iterations.
    pub fn step(&self) -> usize {
        self.step
    }

    /// Whether the run has made its `max_oracle_calls` (never without a budget).
    pub fn budget_spent(&self) -> bool {
        self.config
            .max_oracle_calls
            .is_some_and(|budget| self.seen.len() >= budget)
    }

    /// Shares the external scorers' verdicts through `store` (the service's database).
    pub fn set_score_store(&mut self, store: Arc<dyn ScoreStore>) {
        if let Some(objective) = &self.objective {
            objective.set_score_store(store);
        }
    }

    /// The seed of libtorch's generator for sampling the batch of step `step + 1`: each iteration's
    /// random stream depends only on (seed, step), so a resumed run samples exactly what an
    /// uninterrupted one would.
    fn sampling_seed(&self, step: usize) -> i64 {
        self.config
            .seed
            .wrapping_mul(1_000_003)
            .wrapping_add(step as u64) as i64
    }

    /// Per-state temperatures τ / max(1, ln |A(s)|) (the config is validated: never with TB).
    fn decoupled(&self) -> bool {
        self.config.decoupled
    }

    /// The batch of this iteration: sampled now with the EMA model, or, with `pipeline`, the one the
    /// pipeline made while earlier batches were learned (scored too, with external scorers); the
    /// pipeline is then topped up to its depth of requests ahead.
    fn next_batch(&mut self) -> Result<Ahead, TrainError> {
        let shape = (self.config.batch_size, self.decoupled());
        if !self.config.pipeline {
            let batch = super::rng::with_seed(self.sampling_seed(self.step), || {
                sample_batch(&self.sampling_net, &self.mdp, shape.0, shape.1)
            });
            return Ok(Ahead {
                batch,
                after: self.step,
                scored: None,
            });
        }
        let mut pipeline = match self.pipeline.take() {
            Some(pipeline) => pipeline,
            None => {
                let scoring = match self.external {
                    true => self.objective.take().map(|objective| Scoring {
                        objective,
                        budget: self.config.max_oracle_calls,
                        called: match self.config.max_oracle_calls {
                            Some(_) => self.seen.clone(),
                            None => HashSet::new(),
                        },
                    }),
                    false => None,
                };
                Pipeline::start(
                    self.mdp.clone(),
                    self.config.network(),
                    self.vars.device(),
                    scoring,
                    self.lagged.depth(),
                )
            }
        };
        // Kept even when nothing is requested: a checkpoint here holds it for a longer resumed run.
        self.lagged.keep(self.step, &self.sampling_vars);
        if pipeline.in_flight() == 0 {
            // A start or a resume: the requests an uninterrupted run has in flight now, each with
            // the weights it was sent with (train::lagged_weights).
            let last = (self.step + pipeline.depth()).min(self.config.steps);
            let mut unkept = 0;
            for step in self.step + 1..=last {
                let wanted = self.lagged.sampled_after(step);
                let (weights, after) = match self.lagged.get(wanted) {
                    Some(weights) => (weights, wanted),
                    None => {
                        unkept += 1;
                        let current = self.lagged.keep(self.step, &self.sampling_vars);
                        (current, self.step)
                    }
                };
                pipeline.request(weights, self.sampling_seed(step - 1), shape, step, after)?;
            }
            if unkept > 0 {
                tracing::warn!(
                    "the checkpoint keeps no sampling weights for {unkept} of the batches ahead \
                     (written before they were kept, or with another pipeline_depth): they are \
                     sampled with the resumed weights, so the run is not the uninterrupted one \
                     (policy_lag records it)"
                );
            }
        }
        let ahead = pipeline.receive()?;
        // Never a batch beyond the run's steps: its molecules would be scored for nothing.
        while pipeline.in_flight() < pipeline.depth()
            && self.step + 2 + pipeline.in_flight() <= self.config.steps
        {
            let step = self.step + 2 + pipeline.in_flight();
            let current = self.lagged.keep(self.step, &self.sampling_vars);
            pipeline.request(
                current,
                self.sampling_seed(step - 1),
                shape,
                step,
                self.step,
            )?;
        }
        self.lagged.forget_once_sent(self.step);
        self.pipeline = Some(pipeline);
        Ok(ahead)
    }

    /// One iteration: sample with the EMA model, score, learn on the online model, update the EMA.
    pub fn iterate(&mut self) -> Result<Iteration, TrainError> {
        // Per call, not once: the trainer may move between threads (the service's executor).
        crate::runtime::flush_denormals();
        let c = self.config.clone();
        let t0 = Instant::now();
        let Ahead {
            batch,
            after,
            scored,
        } = self.next_batch()?;
        let mechanism = Mechanism::measure(&self.mdp, &batch);
        let t1 = Instant::now();
        let scored = match scored {
            Some(scored) => scored,
            None => self.score_now(&batch.trajectories)?,
        };
        let ScoredBatch {
            samples,
            new_modes,
            batch_similarity,
            kept,
            counts,
        } = self.record(scored);
        let trajs: Vec<Trajectory> = batch
            .trajectories
            .into_iter()
            .enumerate()
            .filter(|(k, _)| kept.binary_search(k).is_ok())
            .map(|(_, t)| t)
            .collect();
        // A molecule an external scorer rejected learns as an invalid tree does.
        let valid: Vec<bool> = samples
            .iter()
            .map(|s| !s.smiles.is_empty() && s.failure.is_none())
            .collect();
        let log_rewards: Vec<f32> = samples
            .iter()
            .zip(&valid)
            .map(|(s, &valid)| log_reward(valid.then_some(s.reward), c.beta))
            .collect();
        let t2 = Instant::now();
        let (loss_value, log_z, states) =
            self.accumulate_gradients(&trajs, &log_rewards, &valid)?;
        self.clip_gradients();
        self.optimizer.step();
        self.optimizer.zero_grad();
        self.step += 1;
        // lr_k = lr_0 · 2^(−k / lr_decay), k = completed updates.
        self.set_learning_rates();
        self.update_sampling_model();
        let t3 = Instant::now();

        let mut rewards: Vec<f64> = samples.iter().map(|s| s.reward).collect();
        rewards.sort_by(f64::total_cmp);
        let n = rewards.len();
        let external = self.external;
        let metrics = IterationMetrics {
            step: self.step,
            loss: loss_value,
            log_z,
            reward_median: rewards[(n / 2).min(n - 1)],
            reward_mean: rewards.iter().sum::<f64>() / n as f64,
            reward_max: rewards[n - 1],
            mean_frags: samples.iter().map(|s| s.num_frags as f64).sum::<f64>() / n as f64,
            sample_len: samples.iter().map(|s| s.traj_len as f64).sum::<f64>() / n as f64,
            trajectories: self.trajectories,
            unique_molecules: self.seen.len(),
            modes: self.modes[0].len(),
            modes_0875: self.modes[1].len(),
            modes_1: self.modes[2].len(),
            batch_similarity,
            states,
            sample_s: (t1 - t0).as_secs_f64(),
            reward_s: (t2 - t1).as_secs_f64(),
            learn_s: (t3 - t2).as_secs_f64(),
            policy_lag: self.step - 1 - after,
            oracle_cached: external.then_some(counts.cached),
            oracle_fresh: external.then_some(counts.fresh),
            oracle_failed: external.then_some(counts.failed),
            auc: self.efficiency.auc(c.max_oracle_calls),
            mechanism,
        };
        Ok(Iteration {
            metrics,
            samples,
            trajectories: trajs,
            new_modes,
        })
    }

    /// Backpropagates the loss of the batch into the online model's gradients, in chunks of whole
    /// trajectories of at most `learn_chunk_states` states (one trajectory at least), so that memory
    /// does not grow with the batch. The losses are means over trajectories (TB, PCL) or steps (SQL),
    /// so chunk c is weighted by its share of them: the gradient is the whole batch's. Returns the
    /// loss, log Z (V0) and the number of states.
    fn accumulate_gradients(
        &mut self,
        trajs: &[Trajectory],
        log_rewards: &[f32],
        valid: &[bool],
    ) -> Result<(f64, f64, usize), TrainError> {
        let c = &self.config;
        let objective = c.training_objective();
        let decoupled = self.decoupled();
        let total_states: usize = trajs.iter().map(|t| t.actions.len()).sum();
        // Trajectories with a common prefix share its states; in one chunk, the network computes
        // them once (forward_distinct). The loss is a sum over trajectories: any order is the same.
        let mut order: Vec<usize> = (0..trajs.len()).collect();
        order.sort_by_cached_key(|&k| {
            trajs[k]
                .actions
                .iter()
                .map(|a| a.index())
                .collect::<Vec<_>>()
        });
        let trajs: Vec<Trajectory> = order.iter().map(|&k| trajs[k].clone()).collect();
        let log_rewards: Vec<f32> = order.iter().map(|&k| log_rewards[k]).collect();
        let valid: Vec<bool> = order.iter().map(|&k| valid[k]).collect();
        let mut chunks: Vec<std::ops::Range<usize>> = Vec::new();
        let (mut from, mut states) = (0, 0);
        for (k, t) in trajs.iter().enumerate() {
            if k > from && states + t.actions.len() > c.learn_chunk_states.max(1) {
                chunks.push(from..k);
                (from, states) = (k, 0);
            }
            states += t.actions.len();
        }
        chunks.push(from..trajs.len());
        self.optimizer.zero_grad();
        let (mut loss_value, mut log_z) = (0.0, f64::NAN);
        for range in chunks {
            let batch =
                TrajectoryBatch::new(&trajs[range.clone()], log_rewards[range.clone()].to_vec());
            let pb = PolicyBatch::new(&self.mdp, &batch.states);
            let out = self.net.forward_distinct(&batch.states, &pb);
            let policy = ActionCategorical::new(&out, &pb, decoupled);
            let loss = objective.loss(&policy, &out.log_z, &batch, &valid[range.clone()])
                * objective.share(&batch, trajs.len(), total_states);
            let value = loss.double_value(&[]);
            if !value.is_finite() {
                return Err(TrainError::NonFiniteLoss {
                    step: self.step + 1,
                    loss: value,
                });
            }
            loss.backward();
            loss_value += value;
            if log_z.is_nan() {
                log_z = out.log_z.double_value(&[0, 0]);
            }
        }
        Ok((loss_value, log_z, total_states))
    }

    /// Scores the batch in this thread, under the oracle budget: the molecules new to the run beyond
    /// what is left of it are dropped with their trajectories (in batch order: the first ones new
    /// are kept). A scorer that cannot score fails the iteration before anything is counted, so
    /// that a resumed run scores the batch again.
    fn score_now(&self, trajs: &[Trajectory]) -> Result<ScoredTrajectories, TrainError> {
        let objective = self
            .objective
            .as_ref()
            .expect("the objective is here unless the pipeline scores every batch");
        let mut admission = Admission::new(&self.seen, self.config.max_oracle_calls);
        Ok(score_trajectories(
            &self.mdp,
            &self.builder,
            objective,
            trajs,
            self.step + 1,
            &mut |s| admission.admit(s),
        )?)
    }

    /// Counts a scored batch into the run: the unique molecules (its oracle calls) and their top-k
    /// curves, the mode trackers; and the batch's mean pairwise similarity.
    fn record(&mut self, scored: ScoredTrajectories) -> ScoredBatch {
        let step = self.step + 1;
        let ScoredTrajectories {
            samples: scored,
            kept,
            counts,
        } = scored;
        let mut new_modes = Vec::new();
        let mut samples = Vec::with_capacity(scored.len());
        let mut fingerprints = Vec::with_capacity(scored.len());
        for (sample, fingerprint) in scored {
            self.trajectories += 1;
            if let Some(fp) = fingerprint {
                if self.seen.insert(sample.smiles.clone()) {
                    self.efficiency.call(sample.reward);
                }
                for m in &mut self.modes {
                    if m.offer(sample.reward, &fp) {
                        new_modes.push(NewMode {
                            step,
                            threshold: m.threshold,
                            smiles: sample.smiles.clone(),
                            reward: sample.reward,
                            components: sample.components.clone(),
                        });
                    }
                }
                fingerprints.push(fp);
            }
            samples.push(sample);
        }
        ScoredBatch {
            batch_similarity: mean_pairwise_tanimoto(&fingerprints),
            samples,
            new_modes,
            kept,
            counts,
        }
    }

    /// lr_k = lr_0 · 2^(−k / lr_decay) for both groups, k = completed updates.
    fn set_learning_rates(&mut self) {
        let decay = 2f64.powf(-(self.step as f64) / self.config.lr_decay);
        self.optimizer.groups[0].lr = self.config.lr * decay;
        self.optimizer.groups[LOG_Z_GROUP].lr = self.config.z_lr * decay;
    }

    /// g ← g · min(1, c / (‖g‖ + 1e-6)) for each parameter tensor separately.
    fn clip_gradients(&self) {
        tch::no_grad(|| {
            for v in self.vars.trainable_variables() {
                let mut g = v.grad();
                if g.defined() {
                    let norm = g.norm().double_value(&[]);
                    let scale = (self.config.clip_grad / (norm + 1e-6)).min(1.0);
                    let _ = g.g_mul_scalar_(scale);
                }
            }
        });
    }

    /// θ_sample ← ema · θ_sample + (1 − ema) · θ.
    fn update_sampling_model(&mut self) {
        let ema = self.config.sampling_ema;
        let online = self.vars.variables();
        tch::no_grad(|| {
            for (name, mut t) in self.sampling_vars.variables() {
                let _ = t.g_mul_scalar_(ema).g_add_(&(&online[&name] * (1.0 - ema)));
            }
        });
    }

    /// Writes a checkpoint into `dir`: the online and sampling weights, the optimiser state, with
    /// `pipeline` the sampling weights of the batches ahead (train::lagged_weights), then
    /// `checkpoint.json` with the step (`RunDir::write_checkpoint`). Each file is written beside and
    /// renamed into place, and `checkpoint.json` last, so a run killed while saving keeps its previous checkpoint whole.
    pub fn save(&self, dir: &RunDir) -> Result<(), TrainError> {
        let put = |name: &str,
                   write: &dyn Fn(&Path) -> Result<(), TrainError>|
         -> Result<(), TrainError> {
            // The temporary name keeps the extension, which selects the file format.
            let tmp = dir.file(&format!("partial.{name}"));
            write(&tmp)?;
            std::fs::rename(&tmp, dir.file(name))
                .map_err(|e| TrainError::Io(format!("{name}: {e}")))
        };
        put(RunDir::MODEL, &|p| Ok(self.vars.save(p)?))?;
        put(RunDir::SAMPLING_MODEL, &|p| {
            Ok(self.sampling_vars.save(p)?)
        })?;
        put(RunDir::OPTIMIZER, &|p| Ok(self.optimizer.save(p)?))?;
        let mut record = serde_json::json!({"step": self.step});
        if self.config.pipeline {
            put(RunDir::LAGGED_WEIGHTS, &|p| self.lagged.save(p))?;
            record["lagged_weights"] = self.lagged.afters().into();
        }
        Ok(dir.write_checkpoint(&record)?)
    }

    /// Loads the checkpoint in `dir` and the molecules sampled up to it (SMILES and reward, in
    /// generation order; "" for invalid ones), from which the unique-molecule and mode counts are
    /// rebuilt.
    pub fn restore(&mut self, dir: &RunDir, samples: &[(String, f64)]) -> Result<(), TrainError> {
        let step = dir
            .checkpoint_step()
            .ok_or_else(|| TrainError::Io(format!("no checkpoint in {}", dir.path().display())))?;
        self.vars.load(dir.file(RunDir::MODEL))?;
        self.sampling_vars.load(dir.file(RunDir::SAMPLING_MODEL))?;
        self.optimizer.load(&dir.file(RunDir::OPTIMIZER))?;
        let record: Option<serde_json::Value> = dir.read_checkpoint()?;
        let lagged: Option<Vec<usize>> =
            record.and_then(|r| serde_json::from_value(r["lagged_weights"].clone()).ok());
        if let (true, Some(afters)) = (self.config.pipeline, lagged) {
            self.lagged.load(
                &dir.file(RunDir::LAGGED_WEIGHTS),
                &afters,
                &self.sampling_vars,
            )?;
        }
        self.step = step;
        self.set_learning_rates();
        self.trajectories = samples.len();
        for (smiles, reward) in samples.iter().filter(|(s, _)| !s.is_empty()) {
            if self.seen.insert(smiles.clone()) {
                self.efficiency.call(*reward);
            }
            let fp = crate::chem::Molecule::from_smiles(smiles)
                .map_err(EnvError::from)?
                .rdkit_fingerprint();
            for m in &mut self.modes {
                m.offer(*reward, &fp);
            }
        }
        Ok(())
    }

    /// The number of trainable parameters (2,242,391 for the paper's network).
    pub fn num_parameters(&self) -> i64 {
        self.vars
            .trainable_variables()
            .iter()
            .map(|t| t.numel() as i64)
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metric_fields_are_the_serialised_keys_in_order() {
        let m = IterationMetrics {
            step: 1,
            loss: 0.0,
            log_z: 0.0,
            reward_median: 0.0,
            reward_mean: 0.0,
            reward_max: 0.0,
            mean_frags: 0.0,
            sample_len: 0.0,
            trajectories: 0,
            unique_molecules: 0,
            modes: 0,
            modes_0875: 0,
            modes_1: 0,
            batch_similarity: None,
            states: 0,
            sample_s: 0.0,
            reward_s: 0.0,
            learn_s: 0.0,
            policy_lag: 0,
            oracle_cached: Some(0),
            oracle_fresh: Some(0),
            oracle_failed: Some(0),
            auc: Some(crate::train::Auc {
                auc_top1: 0.0,
                auc_top10: 0.0,
                auc_top100: 0.0,
            }),
            mechanism: Mechanism::default(),
        };
        let value = serde_json::to_value(&m).unwrap();
        let keys: Vec<&str> = value
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        assert_eq!(keys, IterationMetrics::FIELDS);
    }
}
