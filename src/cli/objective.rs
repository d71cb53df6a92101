//! `--objective FILE`: the objective a command scores with, the sEH task's without it.

use std::path::PathBuf;

use anyhow::Context;
use fragflow::reward::{Objective, ObjectiveConfig};

use super::proxy::ProxyArgs;

#[derive(Debug, Clone, clap::Args)]
pub struct ObjectiveArgs {
    /// An objective file (TOML: `combine` and `[[component]]` tables; README "Your own
    /// objective"). Without it molecules are scored with the sEH proxy, as the task defines.
    #[arg(long)]
    pub objective: Option<PathBuf>,
}

impl ObjectiveArgs {
    /// The objective file's configuration, checked, if one is given.
    pub fn config(&self) -> anyhow::Result<Option<ObjectiveConfig>> {
        let Some(path) = &self.objective else {
            return Ok(None);
        };
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading the objective {}", path.display()))?;
        let config = ObjectiveConfig::from_toml(&text)
            .and_then(|config| config.check().map(|()| config))
            .with_context(|| format!("in the objective {}", path.display()))?;
        Ok(Some(config))
    }

    /// The objective, with the proxy loaded when a component needs it.
    pub fn load(&self, proxy: &ProxyArgs) -> anyhow::Result<Objective> {
        let Some(config) = self.config()? else {
            return Ok(Objective::seh(proxy.load()?));
        };
        let proxy = config.uses_seh().then(|| proxy.load()).transpose()?;
        Ok(Objective::new(config, proxy)?)
    }
}
