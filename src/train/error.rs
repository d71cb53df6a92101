//! Why training stops with an error.

use super::config::ConfigError;
use crate::env::EnvError;
use crate::run_dir::RunDirError;

/// Why training stopped.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("the loss is not finite at step {step}: {loss}")]
    NonFiniteLoss { step: usize, loss: f64 },
    #[error("invalid configuration: {0}")]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Objective(#[from] crate::reward::ObjectiveError),
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error(transparent)]
    Torch(#[from] tch::TchError),
    #[error("checkpoint: {0}")]
    Io(String),
    #[error("the pipeline's sampler thread stopped (it panicked; see above)")]
    SamplerStopped,
    #[error(transparent)]
    Scorer(#[from] crate::reward::ScorerError),
}
