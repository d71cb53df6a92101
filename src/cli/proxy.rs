//! The options every command that scores molecules shares: where the proxy weights are, and threads.

use std::path::PathBuf;

use anyhow::Context;
use fragflow::models::{default_cache_path, locate_weights, ProxySource, SehProxy, ORIGINAL_URL};
use tch::Device;

#[derive(Debug, Clone, clap::Args)]
pub struct ProxyArgs {
    /// sEH proxy weights: bengio2021flow_proxy.safetensors, the original best_params.pkl.gz, or a
    /// directory holding one. Without it, the original file is downloaded once into the user's cache.
    #[arg(long, env = "FRAGFLOW_PROXY")]
    pub proxy: Option<PathBuf>,
    /// libtorch intra-op threads (1 avoids spin-waiting threads collapsing on a loaded machine).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Compute on CUDA (the proxy, training, sampling) when a GPU is available.
    #[arg(long)]
    pub cuda: bool,
}

impl ProxyArgs {
    /// The weights file: given, cached, or downloaded now.
    pub fn weights(&self) -> anyhow::Result<PathBuf> {
        let url = std::env::var("FRAGFLOW_PROXY_URL").unwrap_or_else(|_| ORIGINAL_URL.to_owned());
        let source = locate_weights(self.proxy.as_deref(), &default_cache_path(), &url)?;
        if let ProxySource::Downloaded(path) = &source {
            eprintln!("downloaded the sEH proxy weights to {}", path.display());
        }
        Ok(source.path().to_owned())
    }

    /// Where the proxy (and what trains or samples beside it) computes: the first GPU with
    /// `--cuda` when libtorch sees one, else the CPU.
    pub fn device(&self) -> Device {
        if self.cuda {
            Device::cuda_if_available()
        } else {
            Device::Cpu
        }
    }

    pub fn load(&self) -> anyhow::Result<SehProxy> {
        tch::set_num_threads(self.threads.max(1) as i32);
        let path = self.weights()?;
        SehProxy::load(&path, self.device())
            .with_context(|| format!("loading the sEH proxy from {}", path.display()))
    }
}
