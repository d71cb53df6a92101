//! `fragflow proxy install FILE`: puts proxy weights obtained some other way (a machine that cannot
//! reach the published file) into the cache where every command, and the service, finds them.

use std::path::PathBuf;

use anyhow::Context;
use fragflow::reward::{default_cache_path, install_weights};

#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Install the original best_params.pkl.gz or bengio2021flow_proxy.safetensors (checked by
    /// SHA-256 and read once) into the user's cache.
    Install {
        /// The weights file.
        file: PathBuf,
    },
}

pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Install { file } => {
            let bytes =
                std::fs::read(&file).with_context(|| format!("reading {}", file.display()))?;
            let installed = install_weights(&bytes, &default_cache_path())
                .with_context(|| format!("installing {}", file.display()))?;
            println!(
                "installed the sEH proxy weights as {}",
                installed.path().display()
            );
            Ok(())
        }
    }
}
