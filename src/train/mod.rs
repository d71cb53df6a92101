//! Training the generator (objectives.md §5): per iteration, sample a batch of trajectories with the
//! EMA sampling model, score them with the sEH proxy, take one Adam step of TB, PCL or SQL on the
//! online model, and update the sampling model.

mod adam;
mod config;
pub mod exact;
mod generator;
mod modes;
mod pipeline;
pub mod rng;
mod sampler;
mod score;
mod trainer;

pub use config::{Algo, TrainConfig};
pub use generator::Generator;
pub use modes::{diverse_modes, Mode, ModeTracker, ModesReport};
pub use sampler::sample_trajectories;
pub use trainer::{
    Iteration, IterationMetrics, Sample, TrainError, Trainer, EXTRA_MODE_THRESHOLDS,
};
