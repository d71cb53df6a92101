//! `study.json`: what a study directory holds, kept current by `fragflow study` while it runs.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::run_dir::RunKind;

/// Where a run of the study stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RunStatus {
    Pending,
    Running,
    /// Stopped with a checkpoint (the study was stopped); the next invocation resumes it.
    Interrupted,
    Failed,
    Finished,
}

/// One run as the study directory records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyRun {
    pub name: String,
    pub group: String,
    pub status: RunStatus,
    pub step: usize,
    pub steps: usize,
}

/// One invocation of `fragflow study` on the directory: a study that runs across sessions has
/// several, possibly from different commits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Invocation {
    pub command: String,
    /// The commit the running binary was built from ("-dirty" when built with local changes to
    /// tracked files).
    pub commit: String,
    /// CPU model, cores and memory.
    pub machine: String,
    /// Wall-clock seconds this invocation ran (kept current while it runs).
    pub elapsed_s: f64,
}

/// The study directory's `study.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyRecord {
    pub name: String,
    /// Molecule runs or control runs (records from before control studies are molecule studies).
    #[serde(default)]
    pub kind: RunKind,
    /// Every invocation so far, oldest first.
    pub invocations: Vec<Invocation>,
    pub runs: Vec<StudyRun>,
}

impl StudyRecord {
    pub const FILE: &'static str = "study.json";

    /// Wall-clock seconds of all invocations together.
    pub fn elapsed_s(&self) -> f64 {
        self.invocations.iter().map(|i| i.elapsed_s).sum()
    }

    /// The record in `dir`, if there is one.
    pub fn read(dir: &Path) -> std::io::Result<Option<StudyRecord>> {
        match std::fs::read_to_string(dir.join(Self::FILE)) {
            Ok(text) => serde_json::from_str(&text)
                .map(Some)
                .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// Writes beside and renames into place, so a killed study never leaves half a record.
    pub fn write(&self, dir: &Path) -> std::io::Result<()> {
        let tmp = dir.join("study.json.partial");
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(&tmp, text + "\n")?;
        std::fs::rename(tmp, dir.join(Self::FILE))
    }
}
