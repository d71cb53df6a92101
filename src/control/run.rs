//! A SAC run on one task (spec: continuous-control §5): uniform actions for the first
//! `random_steps`, then the policy's; one update per step from `start_training` on; an evaluation
//! of `eval_episodes` deterministic episodes after every epoch; checkpoints between episodes.
//!
//! Its directory is a [`RunDir`] (the layout of both kinds of run): config.toml the
//! ControlConfig, metrics.jsonl one EpochMetrics per epoch, replay.bin the replay buffer,
//! checkpoints/<step>/ the networks and optimiser states, and checkpoint.json (its step, counters
//! and temperature) written last.
//!
//! Exact resume: every random draw comes from a ChaCha stream named by its purpose and index
//! (the step, the episode, the evaluation), none from libtorch's generator, and checkpoints fall
//! where an episode ends, where the environment's next state is a reset. So resuming from a
//! checkpoint repeats the straight run's draws and arithmetic, value for value.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use fragflow_dmc::{ActionScale, Environment, TaskError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::{Device, Tensor};

use super::config::{ConfigError, ControlConfig};
use super::networks::normal_noise;
use super::replay::{to_f32, Replay};
use super::sac::{Agent, TemperatureState, UpdateStats};
use crate::run_dir::{RunConfig, RunDir, RunDirError};

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Task(#[from] TaskError),
    #[error("{what} {path}: {source}")]
    Io {
        what: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error("the checkpoint's tensors: {0}")]
    Torch(#[from] tch::TchError),
    #[error(
        "{dir} holds a run with other settings; resume it with its own (see its config.toml) or use \
         another --out"
    )]
    OtherSettings { dir: PathBuf },
    #[error("{dir} is checkpointed at step {step}; a resume can extend a run, not shorten it")]
    Shorter { dir: PathBuf, step: usize },
    #[error("{dir} already holds a run; pass --resume to continue it")]
    Exists { dir: PathBuf },
}

/// The random streams of a run, one per purpose; the index (step, episode, …) picks the stream.
#[derive(Debug, Clone, Copy)]
enum Stream {
    Init = 1,
    Action = 2,
    Update = 3,
    Reset = 4,
    Evaluation = 5,
}

fn rng(seed: u64, stream: Stream, index: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(((stream as u64) << 48) | index);
    rng
}

/// One line of metrics.jsonl.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    pub epoch: usize,
    /// Environment steps done at the end of the epoch.
    pub step: usize,
    /// Mean undiscounted return of the evaluation episodes (deterministic actions).
    pub test_reward: f64,
    pub test_reward_std: f64,
    /// Mean return of the training episodes that ended in the epoch (None if none did).
    pub train_reward: Option<f64>,
    pub episodes: usize,
    /// The temperature at the end of the epoch.
    pub temperature: f64,
    /// Means over the epoch's updates (None before the first update).
    pub entropy: Option<f64>,
    pub critic_loss: Option<f64>,
    pub actor_loss: Option<f64>,
    pub temperature_loss: Option<f64>,
    pub updates: usize,
    /// Wall-clock seconds since the run (or its resume) started: the only value a resume changes.
    pub elapsed_s: f64,
}

/// The epoch so far (checkpointed with the run, so an epoch cut by a resume adds up the same).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
struct EpochTotals {
    updates: usize,
    critic_loss: f64,
    actor_loss: f64,
    temperature_loss: f64,
    entropy: f64,
    episodes: usize,
    /// The returns of the training episodes that ended in the epoch, summed.
    returns: f64,
}

impl EpochTotals {
    fn add(&mut self, stats: &UpdateStats) {
        self.updates += 1;
        self.critic_loss += stats.critic_loss;
        self.actor_loss += stats.actor_loss;
        self.temperature_loss += stats.temperature_loss;
        self.entropy += stats.entropy;
    }

    fn mean(&self, sum: f64) -> Option<f64> {
        (self.updates > 0).then(|| sum / self.updates as f64)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Checkpoint {
    step: usize,
    episodes: usize,
    replay_rows: usize,
    temperature: TemperatureState,
    epoch: EpochTotals,
}

/// How a call to `train` ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    Finished,
    /// Stopped when asked, at a checkpoint.
    Stopped {
        step: usize,
    },
}

pub struct ControlRun {
    config: ControlConfig,
    dir: RunDir,
    device: Device,
    env: Environment,
    evaluation: Vec<Environment>,
    scale: ActionScale,
    agent: Agent,
    replay: Replay,
    step: usize,
    episodes: usize,
    epoch: EpochTotals,
    observation: Vec<f64>,
    /// The current training episode's return so far (0 at a checkpoint, which ends an episode).
    episode_return: f64,
    started: Instant,
}

fn io<'a>(what: &'static str, path: &'a Path) -> impl FnOnce(std::io::Error) -> RunError + 'a {
    move |source| RunError::Io {
        what,
        path: path.to_owned(),
        source,
    }
}

/// What a run directory holds: the run's settings and the step of its checkpoint (0 before the
/// first), or None where no run was started.
pub fn saved_state(dir: &Path) -> Result<Option<(ControlConfig, usize)>, RunError> {
    let dir = RunDir::new(dir);
    if !dir.has_config() {
        return Ok(None);
    }
    let config = dir.read_config()?;
    let step = dir.read_checkpoint::<Checkpoint>()?.map_or(0, |c| c.step);
    Ok(Some((config, step)))
}

impl ControlRun {
    /// A fresh run in `dir` (which must not hold one), or with `resume` the run there from its last
    /// checkpoint (or from the start, if it has none yet). The settings must match the run's own.
    pub fn open(
        config: ControlConfig,
        dir: &Path,
        suite_dir: &Path,
        device: Device,
        resume: bool,
    ) -> Result<Self, RunError> {
        config.validate()?;
        let path = dir;
        let dir = RunDir::new(path);
        dir.create()?;
        let existing: Option<ControlConfig> = if dir.has_config() {
            Some(dir.read_config()?)
        } else {
            None
        };
        if let Some(existing) = &existing {
            if !resume {
                return Err(RunError::Exists { dir: path.into() });
            }
            // Only the step count may change: a resume with more steps extends the run, which
            // then is the straight run of that length (nothing before the end depends on it).
            if !existing.continues_as(&config) {
                return Err(RunError::OtherSettings { dir: path.into() });
            }
            if let Some(checkpoint) = dir.read_checkpoint::<Checkpoint>()? {
                if checkpoint.step > config.steps {
                    return Err(RunError::Shorter {
                        dir: path.into(),
                        step: checkpoint.step,
                    });
                }
            }
        }
        // A new run's settings, or an extended run's new step count.
        if existing.is_none_or(|e| e.steps != config.steps) {
            dir.write_config(&config)?;
        }

        let env = Environment::new(config.task, suite_dir)?;
        let evaluation = (0..config.eval_episodes)
            .map(|_| Environment::new(config.task, suite_dir))
            .collect::<Result<Vec<_>, _>>()?;
        let (n, k) = (env.observation_size(), env.action_size());
        let agent = Agent::new(
            n,
            k,
            config.scale,
            config.temperature_for(k),
            device,
            config.update.is_fused_on(device),
            &mut rng(config.seed, Stream::Init, 0),
        )?;
        let mut run = ControlRun {
            scale: ActionScale(config.scale),
            dir,
            device,
            env,
            evaluation,
            agent,
            replay: Replay::new(n, k),
            step: 0,
            episodes: 0,
            epoch: EpochTotals::default(),
            observation: Vec::new(),
            episode_return: 0.0,
            started: Instant::now(),
            config,
        };
        match run.dir.read_checkpoint::<Checkpoint>()? {
            Some(checkpoint) => run.restore(checkpoint)?,
            None => {
                // Nothing from an earlier start without a checkpoint counts.
                for file in [RunDir::METRICS, RunDir::REPLAY] {
                    let path = run.dir.file(file);
                    if path.exists() {
                        fs::remove_file(&path).map_err(io("removing", &path))?;
                    }
                }
            }
        }
        run.observation = run.env.reset(&mut rng(
            run.config.seed,
            Stream::Reset,
            run.episodes as u64,
        ))?;
        Ok(run)
    }

    pub fn step(&self) -> usize {
        self.step
    }

    pub fn config(&self) -> &ControlConfig {
        &self.config
    }

    fn restore(&mut self, checkpoint: Checkpoint) -> Result<(), RunError> {
        let at = self
            .dir
            .file(RunDir::CHECKPOINTS)
            .join(checkpoint.step.to_string());
        self.agent.load(&at, checkpoint.temperature)?;
        let replay_path = self.dir.file(RunDir::REPLAY);
        self.replay = Replay::load(
            &replay_path,
            self.env.observation_size(),
            self.env.action_size(),
            checkpoint.replay_rows,
        )
        .map_err(io("reading", &replay_path))?;
        // Epochs after the checkpoint are redone: their lines go.
        self.dir.trim_log(RunDir::METRICS, checkpoint.step)?;
        self.step = checkpoint.step;
        self.episodes = checkpoint.episodes;
        self.epoch = checkpoint.epoch;
        Ok(())
    }

    fn write_checkpoint(&mut self) -> Result<(), RunError> {
        let checkpoints = self.dir.file(RunDir::CHECKPOINTS);
        let at = checkpoints.join(self.step.to_string());
        fs::create_dir_all(&at).map_err(io("creating", &at))?;
        self.agent.save(&at)?;
        let replay_path = self.dir.file(RunDir::REPLAY);
        self.replay
            .save(&replay_path)
            .map_err(io("writing", &replay_path))?;
        let checkpoint = Checkpoint {
            step: self.step,
            episodes: self.episodes,
            replay_rows: self.replay.len(),
            temperature: self.agent.temperature,
            epoch: self.epoch,
        };
        self.dir.write_checkpoint(&checkpoint)?;
        // Older checkpoints are no longer named anywhere.
        let current = self.step.to_string();
        for entry in fs::read_dir(&checkpoints)
            .map_err(io("reading", &checkpoints))?
            .flatten()
        {
            if entry.file_name().to_str() != Some(current.as_str()) {
                let _ = fs::remove_dir_all(entry.path());
            }
        }
        Ok(())
    }

    fn observation_tensor(&self, rows: &[f32], count: usize) -> Tensor {
        Tensor::from_slice(rows)
            .view([count as i64, self.env.observation_size() as i64])
            .to_device(self.device)
    }

    /// The agent's action for the current observation: uniform on the box during the random
    /// period, then a policy sample.
    fn action(&mut self) -> Vec<f32> {
        let mut draws = rng(self.config.seed, Stream::Action, self.step as u64);
        let k = self.env.action_size();
        if self.step < self.config.random_steps {
            let s = self.config.scale;
            (0..k).map(|_| draws.gen_range(-s..=s) as f32).collect()
        } else {
            let observation = self.observation_tensor(&to_f32(&self.observation), 1);
            let epsilon = normal_noise(&mut draws, 1, k, self.device);
            self.agent.act(&observation, Some(&epsilon))
        }
    }

    /// Runs to the configured steps, or until `stop` is set (then at the next episode's end, after
    /// a checkpoint). Each epoch's metrics go to metrics.jsonl and to `on_epoch`; `on_step` sees the
    /// step count after every step.
    pub fn train(
        &mut self,
        stop: &AtomicBool,
        mut on_step: impl FnMut(usize),
        mut on_epoch: impl FnMut(&EpochMetrics),
    ) -> Result<Outcome, RunError> {
        while self.step < self.config.steps {
            let action = self.action();
            let task_action: Vec<f64> = self
                .scale
                .to_task(&action.iter().map(|&a| a as f64).collect::<Vec<_>>());
            let time_step = self.env.step(&task_action);
            self.replay.push(
                &to_f32(&self.observation),
                &action,
                time_step.reward as f32,
                &to_f32(&time_step.observation),
                time_step.discount == 0.0,
            );
            self.episode_return += time_step.reward;
            if self.step >= self.config.start_training {
                let mut draws = rng(self.config.seed, Stream::Update, self.step as u64);
                let batch = self
                    .replay
                    .sample(self.config.batch_size, &mut draws, self.device);
                let stats = self.agent.update(&batch, &mut draws);
                self.epoch.add(&stats);
            }
            self.step += 1;
            self.observation = time_step.observation;
            let episode_over = time_step.last;
            if episode_over {
                self.episodes += 1;
                self.epoch.episodes += 1;
                self.epoch.returns += std::mem::take(&mut self.episode_return);
                self.observation = self.env.reset(&mut rng(
                    self.config.seed,
                    Stream::Reset,
                    self.episodes as u64,
                ))?;
            }
            if self.step.is_multiple_of(self.config.epoch_steps) {
                let metrics = self.end_epoch()?;
                on_epoch(&metrics);
            }
            on_step(self.step);
            if episode_over {
                let stopping = stop.load(Ordering::Relaxed);
                if stopping
                    || self.step == self.config.steps
                    || self
                        .episodes
                        .is_multiple_of(self.config.checkpoint_episodes)
                {
                    self.write_checkpoint()?;
                }
                if stopping && self.step < self.config.steps {
                    return Ok(Outcome::Stopped { step: self.step });
                }
            }
        }
        Ok(Outcome::Finished)
    }

    /// Evaluates, writes the epoch's line and starts the next epoch's totals.
    fn end_epoch(&mut self) -> Result<EpochMetrics, RunError> {
        let epoch = self.step / self.config.epoch_steps;
        let returns = self.evaluate(epoch)?;
        let count = returns.len() as f64;
        let mean = returns.iter().sum::<f64>() / count;
        let variance = returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / count;
        let totals = std::mem::take(&mut self.epoch);
        let train_reward = (totals.episodes > 0).then(|| totals.returns / totals.episodes as f64);
        let metrics = EpochMetrics {
            epoch,
            step: self.step,
            test_reward: mean,
            test_reward_std: variance.sqrt(),
            train_reward,
            episodes: totals.episodes,
            temperature: self.agent.temperature.value(),
            entropy: totals.mean(totals.entropy),
            critic_loss: totals.mean(totals.critic_loss),
            actor_loss: totals.mean(totals.actor_loss),
            temperature_loss: totals.mean(totals.temperature_loss),
            updates: totals.updates,
            elapsed_s: self.started.elapsed().as_secs_f64(),
        };
        self.dir.append_line(RunDir::METRICS, &metrics)?;
        Ok(metrics)
    }

    /// The returns of `eval_episodes` episodes run side by side with deterministic actions, each
    /// from its own start state for this epoch.
    fn evaluate(&mut self, epoch: usize) -> Result<Vec<f64>, RunError> {
        let count = self.evaluation.len();
        let n = self.env.observation_size();
        let mut observations = Vec::with_capacity(count * n);
        for (i, env) in self.evaluation.iter_mut().enumerate() {
            let index = (epoch * count + i) as u64;
            let first = env.reset(&mut rng(self.config.seed, Stream::Evaluation, index))?;
            observations.extend(first.iter().map(|&x| x as f32));
        }
        let mut returns = vec![0.0; count];
        // An episode that has ended keeps its last observation in the batch and is not stepped
        // again (none of the twelve tasks ends before its step limit, but a task may).
        let mut running = vec![true; count];
        let k = self.env.action_size();
        while running.iter().any(|&r| r) {
            let actions = self
                .agent
                .act(&self.observation_tensor(&observations, count), None);
            for (i, env) in self.evaluation.iter_mut().enumerate() {
                if !running[i] {
                    continue;
                }
                let action: Vec<f64> = actions[i * k..(i + 1) * k]
                    .iter()
                    .map(|&a| a as f64)
                    .collect();
                let time_step = env.step(&self.scale.to_task(&action));
                returns[i] += time_step.reward;
                running[i] = !time_step.last;
                for (slot, &x) in observations[i * n..(i + 1) * n]
                    .iter_mut()
                    .zip(&time_step.observation)
                {
                    *slot = x as f32;
                }
            }
        }
        Ok(returns)
    }
}
