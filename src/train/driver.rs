//! The training loop, once for every front door (`fragflow train`, the service's executor, and so
//! studies): resume from the run directory's checkpoint, iterate to the run's steps, checkpoint
//! every `checkpoint_every` steps, at the end and when asked to stop, and hand each iteration to a
//! [`Sink`] (JSONL files for the CLI, the database for the service) before going on.

use tch::Device;

use super::{Iteration, IterationMetrics, TrainConfig, TrainError, Trainer};
use crate::reward::SehProxy;
use crate::run_dir::{RunDir, RunDirError};

/// Where a run's iterations go.
pub trait Sink {
    /// Forgets whatever was recorded after `step` (0: everything) and returns the molecules
    /// recorded up to it, (SMILES, reward) in generation order ("" for invalid ones): what the
    /// trainer rebuilds its unique-molecule and mode counts from. Called once, before the first
    /// iteration, with the checkpoint's step.
    fn rewind(&mut self, step: usize) -> Result<Vec<(String, f64)>, DriverError>;

    /// Records an iteration; it is durable when this returns.
    fn record(&mut self, iteration: &Iteration) -> Result<(), DriverError>;
}

/// Why a run could not go on.
#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    #[error(transparent)]
    Train(#[from] TrainError),
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    /// The sink's own failure (a file, the database), as text.
    #[error("recording the iteration: {0}")]
    Sink(String),
}

/// How [`Driver::run`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// All steps done, or the oracle budget spent; the last checkpoint is the last step.
    Finished,
    /// Asked to stop; checkpointed at the step reached.
    Stopped,
}

/// A run being trained in its directory.
pub struct Driver {
    trainer: Trainer,
    dir: RunDir,
    checkpoint_every: usize,
}

impl Driver {
    /// Prepares the run in `dir`: writes its config, builds the trainer, and continues from the
    /// directory's checkpoint if it has one (the sink rewound to it), else starts afresh (the
    /// sink rewound to nothing).
    pub fn open(
        config: TrainConfig,
        proxy: SehProxy,
        device: Device,
        dir: RunDir,
        checkpoint_every: usize,
        sink: &mut dyn Sink,
    ) -> Result<Driver, DriverError> {
        let mut trainer = Trainer::new(config, proxy, device)?;
        dir.create()?;
        dir.write_config(&trainer.config)?;
        let step = dir.checkpoint_step().unwrap_or(0);
        let molecules = sink.rewind(step)?;
        if step > 0 {
            trainer.restore(&dir, &molecules)?;
        }
        Ok(Driver {
            trainer,
            dir,
            checkpoint_every: checkpoint_every.max(1),
        })
    }

    /// Completed steps.
    pub fn step(&self) -> usize {
        self.trainer.step()
    }

    pub fn config(&self) -> &TrainConfig {
        &self.trainer.config
    }

    /// Shares the external scorers' verdicts through `store` (the service's database).
    pub fn set_score_store(&mut self, store: std::sync::Arc<dyn crate::reward::ScoreStore>) {
        self.trainer.set_score_store(store);
    }

    /// Trains until the config's steps are done, its oracle budget is spent, or `stop` says so (asked before each iteration),
    /// reporting each recorded iteration's metrics to `progress`.
    pub fn run(
        &mut self,
        sink: &mut dyn Sink,
        stop: &dyn Fn() -> bool,
        progress: &mut dyn FnMut(&IterationMetrics),
    ) -> Result<Outcome, DriverError> {
        let steps = self.trainer.config.steps;
        let mut saved_at = None;
        while self.trainer.step() < steps && !self.trainer.budget_spent() {
            if stop() {
                self.trainer.save(&self.dir)?;
                return Ok(Outcome::Stopped);
            }
            let iteration = match self.trainer.iterate() {
                Ok(iteration) => iteration,
                Err(e @ TrainError::Scorer(_)) => {
                    // The failed iteration counted nothing: checkpoint the last step done, so that
                    // a resume once the scorer is fixed loses no iteration.
                    self.trainer.save(&self.dir)?;
                    return Err(e.into());
                }
                Err(e) => return Err(e.into()),
            };
            sink.record(&iteration)?;
            progress(&iteration.metrics);
            if self.trainer.step().is_multiple_of(self.checkpoint_every) {
                self.trainer.save(&self.dir)?;
                saved_at = Some(self.trainer.step());
            }
        }
        if saved_at != Some(self.trainer.step()) {
            self.trainer.save(&self.dir)?;
        }
        Ok(Outcome::Finished)
    }
}
