//! Training the generator (objectives.md §5). So far: batched on-policy sampling of trajectories.

mod sampler;

pub use sampler::sample_trajectories;
