//! `--objective FILE`: the objective a command scores with, the sEH task's without it; and
//! `--score-cache DB`, where its external scorers' verdicts are kept.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;
use fragflow::reward::{Objective, ObjectiveConfig};
use fragflow::storage::{Database, DatabaseScores, Store};

use super::proxy::ProxyArgs;

#[derive(Debug, Clone, clap::Args)]
pub struct ObjectiveArgs {
    /// An objective file (TOML: `combine` and `[[component]]` tables; README "Your own
    /// objective"). Without it molecules are scored with the sEH proxy, as the task defines.
    #[arg(long)]
    pub objective: Option<PathBuf>,
    /// Keep the external scorers' verdicts in this database (a SQLite file, or a postgres:// URL;
    /// the service's own, to share them with its runs and jobs): a molecule is then scored once
    /// per scorer across runs. Without it `train` keeps them in the run directory (scores.sqlite,
    /// read again on --resume), and `score` and `sample` for the command only.
    #[arg(long, value_name = "DB")]
    pub score_cache: Option<Database>,
}

/// An open `--score-cache`: the runtime its queries run on, and the store.
pub struct ScoreCacheDb {
    _runtime: tokio::runtime::Runtime,
    pub store: Arc<DatabaseScores>,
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

    /// The `--score-cache` database, or else `default`, opened (and migrated), if there is one.
    pub fn score_cache_or(
        &self,
        default: Option<Database>,
    ) -> anyhow::Result<Option<ScoreCacheDb>> {
        let Some(database) = self.score_cache.as_ref().or(default.as_ref()) else {
            return Ok(None);
        };
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .context("starting the score cache's runtime")?;
        let store = runtime
            .block_on(Store::connect(database))
            .with_context(|| format!("opening the score cache {database}"))?;
        let store = DatabaseScores::new(store, runtime.handle().clone());
        Ok(Some(ScoreCacheDb {
            _runtime: runtime,
            store,
        }))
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
