//! The sEH proxy (seh-proxy.md): the reward model of Bengio et al. 2021, its molecule featurisation,
//! where its weights come from and how the original pickled file is read.

mod features;
mod network;
mod numpy_pickle;
mod weights;

pub use features::{ProxyGraph, ATOM_FEATURES, BOND_CLASSES, NO_BOND};
pub use network::SehProxy;
pub use numpy_pickle::{read_array_list, NpArray};
pub use weights::{
    default_cache_path, install_weights, locate_weights, read_weights, ProxySource,
    CONVERSION_SHA256, ORIGINAL_SHA256, ORIGINAL_URL, PARAMETERS,
};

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
