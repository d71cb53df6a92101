//! Training the generator (objectives.md §5): per iteration, sample a batch of trajectories with the
//! EMA sampling model, score them under the run's objective, take one Adam step of TB, PCL or SQL on the
//! online model, and update the sampling model.

mod config;
mod driver;
mod error;
mod generator;
mod iteration;
mod lagged_weights;
mod mechanism;
mod modes;
mod pipeline;
pub mod rng;
mod sample_efficiency;
mod sampler;
mod score;
mod summary;
mod trainer;

pub use config::{default_alpha, Algo, ConfigError, TrainConfig, TrainOverrides, ALPHA_RANGE};
pub use driver::{Driver, DriverError, Outcome, Sink};
pub use error::TrainError;
pub use generator::Generator;
pub use iteration::{Iteration, IterationMetrics, Sample, EXTRA_MODE_THRESHOLDS};
pub use mechanism::{Mechanism, LN_ACTION_BINS};
pub use modes::{diverse_modes, Mode, ModeTracker, ModesReport, NewMode};
pub use pipeline::depth as pipeline_depth;
pub use sample_efficiency::{Auc, SampleEfficiency, FREQ_LOG, TOP_K};
pub use sampler::{sample_batch, sample_trajectories, SampledBatch, StepPolicy};
pub use summary::{RunSummary, SampledMolecule};
pub use trainer::Trainer;
