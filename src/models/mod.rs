//! Models: the sEH proxy reward model on tch (libtorch) and what it needs, and the regularisers of the
//! policy simplex with their decoupled forms (plain f64, no tensors).

mod action_categorical;
mod denormals;
mod distinct_states;
#[cfg(test)]
mod gradient_check;
mod graph_transformer;
mod numpy_pickle;
pub mod objectives;
mod proxy_features;
mod proxy_weights;
pub mod regularizers;
pub(crate) mod scatter;
mod seh_proxy;

pub use action_categorical::{ActionCategorical, MASKED_LOGIT};
pub use denormals::flush_denormals;
pub use graph_transformer::{
    GraphTransformerConfig, GraphTransformerGfn, PolicyOutput, LOG_Z_GROUP, NUM_EMB, NUM_HEADS,
    NUM_LAYERS,
};
pub use numpy_pickle::{read_array_list, NpArray};
pub use proxy_features::{ProxyGraph, ATOM_FEATURES, BOND_CLASSES, NO_BOND};
pub use proxy_weights::{
    default_cache_path, install_weights, locate_weights, read_weights, ProxySource,
    CONVERSION_SHA256, ORIGINAL_SHA256, ORIGINAL_URL,
};
pub use seh_proxy::{flat_reward, SehProxy, PARAMETERS};

use std::path::PathBuf;

use thiserror::Error;

/// Why the proxy could not be loaded.
#[derive(Debug, Error)]
pub enum ProxyError {
    #[error(
        "sEH proxy weights not found at {path}: pass --proxy PATH (bengio2021flow_proxy.safetensors, or the \
         original best_params.pkl.gz) or set FRAGFLOW_PROXY"
    )]
    NotFound { path: PathBuf },
    #[error(
        "no sEH proxy weights given, and downloading the original file from {url} failed: {reason}. Pass \
         --proxy PATH (bengio2021flow_proxy.safetensors, or the original best_params.pkl.gz), set \
         FRAGFLOW_PROXY, or install a copy once with `fragflow proxy install FILE`"
    )]
    Download { url: String, reason: String },
    #[error(
        "the downloaded proxy weights have SHA-256 {actual}, expected {expected}; not using them"
    )]
    Checksum { expected: String, actual: String },
    #[error("reading proxy weights {path}: {reason}")]
    Read { path: PathBuf, reason: String },
    #[error("invalid proxy weights: {0}")]
    BadWeights(String),
    #[error(
        "the file has SHA-256 {actual}: it is neither the original best_params.pkl.gz (SHA-256 \
         {ORIGINAL_SHA256}) nor its safetensors conversion bengio2021flow_proxy.safetensors \
         (SHA-256 {CONVERSION_SHA256}); not installing it"
    )]
    UnknownFile { actual: String },
    #[error("installing the proxy weights into {path}: {reason}")]
    Install { path: PathBuf, reason: String },
}

#[cfg(test)]
mod tests {
    #[test]
    fn libtorch_runs() {
        let t = tch::Tensor::from_slice(&[1.0f32, 2.0, 3.0]);
        assert_eq!(t.sum(tch::Kind::Float).double_value(&[]), 6.0);
    }
}
