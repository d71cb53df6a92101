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
/// several, possibly from different commits, and a study run task by task (`--task K`, a Slurm
/// array) has one per task, possibly at the same time.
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
    /// When it started, in milliseconds since the Unix epoch; absent in records from before it was
    /// kept.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub started_unix_ms: Option<u64>,
    /// The one run it trained (`--task K`); absent when it ran the whole study.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub task: Option<usize>,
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

    /// Wall-clock seconds during which at least one invocation ran. Tasks (`--task K`) may run at
    /// once, so the invocations' spans [start, start + elapsed] are merged, not added; those
    /// recorded without a start ran under the study's lock, one at a time, and are added.
    pub fn elapsed_s(&self) -> f64 {
        let mut spans: Vec<(f64, f64)> = Vec::new();
        let mut unplaced = 0.0;
        for i in &self.invocations {
            match i.started_unix_ms {
                Some(ms) => {
                    let start = ms as f64 / 1000.0;
                    spans.push((start, start + i.elapsed_s));
                }
                None => unplaced += i.elapsed_s,
            }
        }
        spans.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut covered = 0.0;
        let mut end = f64::NEG_INFINITY;
        for (start, stop) in spans {
            if stop > end {
                covered += stop - start.max(end);
                end = stop;
            }
        }
        covered + unplaced
    }

    /// Records `now` (this process's invocation, kept current while it runs) in place of its
    /// earlier copy, or adds it: tasks of one study each write their own invocation into the
    /// shared record.
    pub fn record_invocation(&mut self, now: &Invocation) {
        let same = |i: &Invocation| i.started_unix_ms == now.started_unix_ms && i.task == now.task;
        match self.invocations.iter_mut().find(|i| same(i)) {
            Some(earlier) => *earlier = now.clone(),
            None => self.invocations.push(now.clone()),
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn invocation(started_unix_ms: Option<u64>, elapsed_s: f64, task: Option<usize>) -> Invocation {
        Invocation {
            command: "fragflow study".into(),
            commit: "abc".into(),
            machine: "here".into(),
            elapsed_s,
            started_unix_ms,
            task,
        }
    }

    fn record(invocations: Vec<Invocation>) -> StudyRecord {
        StudyRecord {
            name: "s".into(),
            kind: RunKind::Molecule,
            invocations,
            runs: Vec::new(),
        }
    }

    #[test]
    fn overlapping_tasks_count_once_and_unplaced_invocations_add() {
        // Tasks over [0, 10] and [4, 12] (together 12 s), one over [20, 25] (5 s), and an old
        // invocation of 3 s without a start.
        let r = record(vec![
            invocation(Some(4_000), 8.0, Some(1)),
            invocation(Some(0), 10.0, Some(0)),
            invocation(Some(20_000), 5.0, Some(0)),
            invocation(None, 3.0, None),
        ]);
        assert!((r.elapsed_s() - 20.0).abs() < 1e-9, "{}", r.elapsed_s());
        // A span inside another adds nothing.
        let nested = record(vec![
            invocation(Some(0), 10.0, Some(0)),
            invocation(Some(2_000), 3.0, Some(1)),
        ]);
        assert!((nested.elapsed_s() - 10.0).abs() < 1e-9);
    }

    #[test]
    fn an_invocation_replaces_its_own_copy_and_leaves_the_others() {
        let mut r = record(vec![
            invocation(Some(1_000), 1.0, Some(0)),
            invocation(Some(1_000), 1.0, Some(1)),
        ]);
        r.record_invocation(&invocation(Some(1_000), 7.0, Some(1)));
        assert_eq!(r.invocations.len(), 2);
        assert_eq!(r.invocations[0].elapsed_s, 1.0);
        assert_eq!(r.invocations[1].elapsed_s, 7.0);
        r.record_invocation(&invocation(Some(9_000), 2.0, Some(0)));
        assert_eq!(r.invocations.len(), 3);
    }

    #[test]
    fn a_record_without_starts_or_tasks_still_reads() {
        let text = r#"{"name": "s", "invocations": [{"command": "c", "commit": "x",
            "machine": "m", "elapsed_s": 2.5}], "runs": []}"#;
        let r: StudyRecord = serde_json::from_str(text).unwrap();
        assert_eq!(r.invocations[0].started_unix_ms, None);
        assert_eq!(r.invocations[0].task, None);
        assert_eq!(r.elapsed_s(), 2.5);
    }
}
