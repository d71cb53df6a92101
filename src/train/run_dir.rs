//! A run directory: the one place that knows its layout.
//!
//! ```text
//! config.toml                 the run's TrainConfig (written at start, read to resume or report)
//! metrics.jsonl               one IterationMetrics per line, step 1, 2, ...
//! samples.jsonl               every sampled molecule (Sample), in generation order
//! modes.jsonl                 each new mode: step, threshold, smiles, reward
//! model.safetensors           the checkpoint: online weights,
//! sampling_model.safetensors  the EMA sampling weights,
//! optimizer.safetensors       Adam's state,
//! checkpoint.json             and its step, written last: the checkpoint is whole once this exists
//! lock                        held by the process training in the directory
//! ```
//!
//! The JSONL files may run ahead of the checkpoint (a run killed between checkpoints); resuming
//! first trims them back to it, since the iterations after it are redone exactly.

use std::io::BufRead;
use std::path::{Path, PathBuf};

use super::TrainConfig;

/// Why a run directory cannot be read or written.
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> RunDirError + '_ {
    move |source| RunDirError::Io {
        path: path.to_owned(),
        source,
    }
}

/// A run directory (it need not exist yet).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir {
    path: PathBuf,
}

impl RunDir {
    pub const CONFIG: &'static str = "config.toml";
    pub const METRICS: &'static str = "metrics.jsonl";
    pub const SAMPLES: &'static str = "samples.jsonl";
    pub const MODES: &'static str = "modes.jsonl";
    pub const MODEL: &'static str = "model.safetensors";
    pub const SAMPLING_MODEL: &'static str = "sampling_model.safetensors";
    pub const OPTIMIZER: &'static str = "optimizer.safetensors";
    pub const CHECKPOINT: &'static str = "checkpoint.json";
    pub const LOCK: &'static str = "lock";
    /// The JSONL logs, trimmed together on resume.
    pub const LOGS: [&'static str; 3] = [Self::METRICS, Self::SAMPLES, Self::MODES];

    pub fn new(path: impl Into<PathBuf>) -> RunDir {
        RunDir { path: path.into() }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The path of one of the directory's files (`RunDir::METRICS`, ...).
    pub fn file(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    pub fn create(&self) -> Result<(), RunDirError> {
        std::fs::create_dir_all(&self.path).map_err(io_error(&self.path))
    }

    /// The run's configuration, from `config.toml`.
    pub fn read_config(&self) -> Result<TrainConfig, RunDirError> {
        let path = self.file(Self::CONFIG);
        let text = std::fs::read_to_string(&path).map_err(io_error(&path))?;
        TrainConfig::from_toml(&text).map_err(|e| RunDirError::Invalid {
            path: path.clone(),
            message: e.to_string(),
        })
    }

    pub fn write_config(&self, config: &TrainConfig) -> Result<(), RunDirError> {
        let path = self.file(Self::CONFIG);
        std::fs::write(&path, config.to_toml()).map_err(io_error(&path))
    }

    /// The step of the last whole checkpoint, if there is one.
    pub fn checkpoint_step(&self) -> Option<usize> {
        let text = std::fs::read_to_string(self.file(Self::CHECKPOINT)).ok()?;
        let value: serde_json::Value = serde_json::from_str(&text).ok()?;
        value["step"].as_u64().map(|s| s as usize)
    }

    /// Keeps the lines of the JSONL logs whose `step` is at most `step` (0: none), rewriting each
    /// file; returns the kept samples as (SMILES, reward), in generation order ("" for invalid
    /// molecules). Missing files count as empty; unreadable lines (a torn last line) are dropped.
    pub fn trim_logs(&self, step: usize) -> Result<Vec<(String, f64)>, RunDirError> {
        let mut samples = Vec::new();
        for name in Self::LOGS {
            let path = self.file(name);
            let kept = keep_up_to(&path, step)?;
            if name == Self::SAMPLES {
                samples = kept
                    .iter()
                    .map(|v| {
                        (
                            v["smiles"].as_str().unwrap_or_default().to_owned(),
                            v["reward"].as_f64().unwrap_or(0.0),
                        )
                    })
                    .collect();
            }
        }
        Ok(samples)
    }
}

/// Keeps the JSONL lines of `path` whose `step` is at most `step`, rewriting the file (written
/// beside and renamed into place), and returns them parsed.
fn keep_up_to(path: &Path, step: usize) -> Result<Vec<serde_json::Value>, RunDirError> {
    let file = match std::fs::File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(io_error(path)(e)),
    };
    let mut kept = Vec::new();
    let mut out = String::new();
    for line in std::io::BufReader::new(file).lines() {
        let line = line.map_err(io_error(path))?;
        let Ok(v) = serde_json::from_str::<serde_json::Value>(&line) else {
            continue;
        };
        if v["step"].as_u64().is_some_and(|s| s as usize <= step) {
            out.push_str(&line);
            out.push('\n');
            kept.push(v);
        }
    }
    let partial = path.with_extension("jsonl.tmp");
    std::fs::write(&partial, out)
        .and_then(|()| std::fs::rename(&partial, path))
        .map_err(io_error(path))?;
    Ok(kept)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logs_are_trimmed_to_the_checkpoint_and_configs_round_trip() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = RunDir::new(tmp.path().join("run"));
        dir.create().unwrap();
        let config = TrainConfig {
            steps: 7,
            ..TrainConfig::default()
        };
        dir.write_config(&config).unwrap();
        assert_eq!(dir.read_config().unwrap(), config);
        assert_eq!(dir.checkpoint_step(), None);
        let samples = "{\"step\":1,\"smiles\":\"CC\",\"reward\":0.5}\n\
                       {\"step\":2,\"smiles\":\"\",\"reward\":0.0}\n\
                       {\"step\":3,\"smiles\":\"CO\",\"reward\":0.7}\n{\"step\":3,\"smi";
        std::fs::write(dir.file(RunDir::SAMPLES), samples).unwrap();
        std::fs::write(
            dir.file(RunDir::METRICS),
            "{\"step\":1}\n{\"step\":2}\n{\"step\":3}\n",
        )
        .unwrap();
        std::fs::write(dir.file(RunDir::CHECKPOINT), "{\"step\":2}").unwrap();
        assert_eq!(dir.checkpoint_step(), Some(2));
        let kept = dir.trim_logs(2).unwrap();
        assert_eq!(kept, [("CC".to_owned(), 0.5), (String::new(), 0.0)]);
        let metrics = std::fs::read_to_string(dir.file(RunDir::METRICS)).unwrap();
        assert_eq!(metrics, "{\"step\":1}\n{\"step\":2}\n");
        assert!(!dir.file(RunDir::MODES).exists() || dir.trim_logs(0).unwrap().is_empty());
        assert!(dir.trim_logs(0).unwrap().is_empty());
        assert_eq!(
            std::fs::read_to_string(dir.file(RunDir::METRICS)).unwrap(),
            ""
        );
    }
}
