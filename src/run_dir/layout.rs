//! A run directory: the one place that knows its layout, for both kinds of run.
//!
//! ```text
//! config.toml                 the run's settings (RunConfig: written at start, read to resume or report)
//! metrics.jsonl               one line per iteration (molecules) or epoch (control), each with its step
//! checkpoint.json             the checkpoint's record (its step first), written last and renamed
//!                             into place: the checkpoint is whole once this names it
//! lock                        held by the process training in the directory
//!
//! molecule runs:
//! samples.jsonl               every sampled molecule (Sample), in generation order
//! modes.jsonl                 each new mode: step, threshold, smiles, reward
//! model.safetensors           the checkpoint: online weights,
//! sampling_model.safetensors  the EMA sampling weights,
//! optimizer.safetensors       Adam's state
//!
//! control runs:
//! replay.bin                  the replay buffer, append-only (control::replay)
//! checkpoints/<step>/         networks and optimiser states at the checkpoint's step
//! ```
//!
//! The JSONL files may run ahead of the checkpoint (a run killed between checkpoints); resuming
//! first trims them back to it, since the iterations after it are redone exactly.

use std::io::BufRead;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::Serialize;

use super::config::RunConfig;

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
    /// A pipelined run's sampling weights of its batches ahead (train::lagged_weights).
    pub const LAGGED_WEIGHTS: &'static str = "lagged_weights.safetensors";
    pub const CHECKPOINT: &'static str = "checkpoint.json";
    pub const LOCK: &'static str = "lock";
    /// A CLI run's external verdicts when no `--score-cache` is given (a SQLite database).
    pub const SCORES: &'static str = "scores.sqlite";
    /// A molecule run's JSONL logs, trimmed together on resume.
    pub const LOGS: [&'static str; 3] = [Self::METRICS, Self::SAMPLES, Self::MODES];
    pub const REPLAY: &'static str = "replay.bin";
    pub const CHECKPOINTS: &'static str = "checkpoints";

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

    /// Whether a run was started here (its config.toml exists).
    pub fn has_config(&self) -> bool {
        self.file(Self::CONFIG).exists()
    }

    /// The run's configuration, from `config.toml`.
    pub fn read_config<C: RunConfig>(&self) -> Result<C, RunDirError> {
        let path = self.file(Self::CONFIG);
        let text = std::fs::read_to_string(&path).map_err(io_error(&path))?;
        C::from_toml(&text).map_err(|message| RunDirError::Invalid {
            path: path.clone(),
            message,
        })
    }

    pub fn write_config<C: RunConfig>(&self, config: &C) -> Result<(), RunDirError> {
        let path = self.file(Self::CONFIG);
        std::fs::write(&path, config.to_toml()).map_err(io_error(&path))
    }

    /// The step of the last whole checkpoint, if there is one.
    pub fn checkpoint_step(&self) -> Option<usize> {
        let record: serde_json::Value = self.read_checkpoint().ok()??;
        record["step"].as_u64().map(|s| s as usize)
    }

    /// The checkpoint's record, if the run has a checkpoint.
    pub fn read_checkpoint<T: DeserializeOwned>(&self) -> Result<Option<T>, RunDirError> {
        let path = self.file(Self::CHECKPOINT);
        let text = match std::fs::read_to_string(&path) {
            Ok(text) => text,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(io_error(&path)(e)),
        };
        serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| RunDirError::Invalid {
                path,
                message: e.to_string(),
            })
    }

    /// Names a checkpoint whole: its record (with its `step`) written beside and renamed into place.
    /// Call it after every file of the checkpoint is written.
    pub fn write_checkpoint<T: Serialize>(&self, record: &T) -> Result<(), RunDirError> {
        let path = self.file(Self::CHECKPOINT);
        let partial = self.file("checkpoint.json.partial");
        let text = serde_json::to_string(record).expect("a checkpoint record serialises");
        std::fs::write(&partial, text)
            .and_then(|()| std::fs::rename(&partial, &path))
            .map_err(io_error(&path))
    }

    /// Appends one line to a JSONL log (`RunDir::METRICS`, ...).
    pub fn append_line<T: Serialize>(&self, name: &str, line: &T) -> Result<(), RunDirError> {
        use std::io::Write;
        let path = self.file(name);
        let text = serde_json::to_string(line).expect("a log line serialises");
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .and_then(|mut file| writeln!(file, "{text}"))
            .map_err(io_error(&path))
    }

    /// Keeps the lines of one JSONL log whose `step` is at most `step` (see [`RunDir::trim_logs`]).
    pub fn trim_log(&self, name: &str, step: usize) -> Result<(), RunDirError> {
        keep_up_to(&self.file(name), step).map(drop)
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
        let config = crate::train::TrainConfig {
            steps: 7,
            ..Default::default()
        };
        dir.write_config(&config).unwrap();
        assert_eq!(
            dir.read_config::<crate::train::TrainConfig>().unwrap(),
            config
        );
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

    #[test]
    fn checkpoint_records_are_whole_and_logs_append_and_trim_by_step() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = RunDir::new(tmp.path());
        assert_eq!(dir.read_checkpoint::<serde_json::Value>().unwrap(), None);
        dir.write_checkpoint(&serde_json::json!({"step": 30, "episodes": 3}))
            .unwrap();
        assert_eq!(dir.checkpoint_step(), Some(30));
        let record: serde_json::Value = dir.read_checkpoint().unwrap().unwrap();
        assert_eq!(record["episodes"], 3);
        assert!(!dir.file("checkpoint.json.partial").exists());
        for step in [10, 20, 30, 40] {
            dir.append_line(RunDir::METRICS, &serde_json::json!({ "step": step }))
                .unwrap();
        }
        dir.trim_log(RunDir::METRICS, 30).unwrap();
        assert_eq!(
            std::fs::read_to_string(dir.file(RunDir::METRICS)).unwrap(),
            "{\"step\":10}\n{\"step\":20}\n{\"step\":30}\n"
        );
        std::fs::write(dir.file(RunDir::CHECKPOINT), "{\"step\":").unwrap();
        assert!(matches!(
            dir.read_checkpoint::<serde_json::Value>(),
            Err(RunDirError::Invalid { .. })
        ));
    }
}
