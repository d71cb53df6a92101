//! Training the generator (objectives.md §5): per iteration, sample a batch of trajectories with the
//! EMA sampling model, score them with the sEH proxy, take one Adam step of TB, PCL or SQL on the
//! online model, and update the sampling model.

pub mod adam;
mod config;
mod driver;
pub mod exact;
mod generator;
mod mechanism;
mod modes;
mod pipeline;
pub mod rng;
mod run_dir;
mod sampler;
mod score;
mod trainer;

pub use config::{default_alpha, Algo, ConfigError, TrainConfig, TrainOverrides, ALPHA_RANGE};
pub use driver::{Driver, DriverError, Outcome, Sink};
pub use generator::Generator;
pub use mechanism::{Mechanism, LN_ACTION_BINS};
pub use modes::{diverse_modes, Mode, ModeTracker, ModesReport, NewMode};
pub use run_dir::{RunDir, RunDirError};
pub use sampler::{sample_batch, sample_trajectories, SampledBatch, StepPolicy};
pub use trainer::{
    Iteration, IterationMetrics, Sample, TrainError, Trainer, EXTRA_MODE_THRESHOLDS,
};
