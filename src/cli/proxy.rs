//! The options every command that scores molecules shares: where the proxy weights are, threads,
//! and the device.

use std::path::PathBuf;

use anyhow::Context;
use fragflow::device::DeviceChoice;
use fragflow::reward::{default_cache_path, locate_weights, ProxySource, SehProxy, ORIGINAL_URL};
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
    /// Where the proxy, training and sampling compute: cpu, cuda (the first GPU), cuda:N, or auto
    /// (the first GPU when libtorch sees one, else the CPU). A GPU that is not there is an error.
    #[arg(long, env = "FRAGFLOW_DEVICE", default_value_t = DeviceChoice::Cpu)]
    pub device: DeviceChoice,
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

    /// Where the proxy (and what trains or samples beside it) computes, checked against this
    /// machine.
    pub fn device(&self) -> anyhow::Result<Device> {
        Ok(self.device.resolve()?)
    }

    pub fn load(&self) -> anyhow::Result<SehProxy> {
        tch::set_num_threads(self.threads.max(1) as i32);
        let device = self.device()?;
        let path = self.weights()?;
        SehProxy::load(&path, device)
            .with_context(|| format!("loading the sEH proxy from {}", path.display()))
    }
}
