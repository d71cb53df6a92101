//! Optimisers, general over any `VarStore`: Adam exactly as PyTorch's, with per-group settings and
//! a checkpointable state (`adam`). The molecule trainer and the SAC agent both use it.

pub mod adam;

pub use adam::{Adam, GroupConfig};
