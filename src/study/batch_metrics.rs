//! Per-iteration metrics recomputed from the molecules a run sampled, by one code for fragflow's
//! runs and the paper code's (`bench/paper_code_runs.sh`), so that a comparison of the two never
//! rests on numbers two programs computed differently (`fragflow metrics`).
//!
//! Two sample formats are read, line by line:
//! * fragflow's `samples.jsonl`: one molecule per line, `{"step", "smiles", "reward", "num_frags",
//!   ...}`, `smiles` "" for a tree that made no valid molecule;
//! * the paper code's (`../shared/reference/train_paper_code.py`): one iteration per line,
//!   `{"step", "smiles": [...], "reward": [...], "frags": [...], ...}`, "" for an invalid molecule.
//!
//! Per iteration, over the batch's molecules in sampling order (metrics.md §1, §3):
//! * modes at 0.875 and 0.9375: the greedy Tanimoto tracker of training ([`ModeTracker`],
//!   similarity bound 0.7 on RDKit fingerprints), cumulative;
//! * the batch's mean pairwise Tanimoto similarity of its valid molecules;
//! * the upper median (index ⌊B/2⌋ of the sorted rewards) and the mean reward, invalid molecules
//!   counted with their reward (0);
//! * the mean number of fragments, when the format has it;
//! * the unique valid molecules so far.
//!
//! Every SMILES is parsed and written again as this build's RDKit canonical SMILES before it is
//! counted, so the two sides' molecules are compared in one canonical form.

use std::collections::HashSet;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::chem::{mean_pairwise_tanimoto, ChemError, Molecule};
use crate::train::ModeTracker;

/// The two mode thresholds reported (flat rewards; raw proxy 7 and 7.5).
pub const MODE_THRESHOLDS: [f64; 2] = [0.875, 0.9375];
/// Tanimoto similarity below which a molecule is a new mode (the training default).
pub const MODE_SIMILARITY: f64 = 0.7;

/// One molecule of a batch.
#[derive(Debug, Clone, PartialEq)]
pub struct SampledItem {
    /// "" when the trajectory made no valid molecule.
    pub smiles: String,
    pub reward: f64,
    pub fragments: Option<usize>,
}

/// One iteration's molecules, in sampling order.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    pub step: usize,
    pub items: Vec<SampledItem>,
}

/// What one iteration measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BatchMetrics {
    pub step: usize,
    pub molecules: usize,
    pub modes_0875: usize,
    pub modes_09375: usize,
    /// None with fewer than two valid molecules.
    pub batch_similarity: Option<f64>,
    pub reward_median: f64,
    pub reward_mean: f64,
    /// None when the samples do not say.
    pub mean_frags: Option<f64>,
    pub unique_molecules: usize,
}

#[derive(Debug, thiserror::Error)]
pub enum BatchMetricsError {
    #[error("line {line}: {message}")]
    Line { line: usize, message: String },
    #[error("step {step}, molecule {index}: {source}")]
    Molecule {
        step: usize,
        index: usize,
        source: ChemError,
    },
}

/// The batches of a samples file of either format, in order of their steps (a fragflow file's
/// molecules are grouped by step; the steps must not go backwards).
pub fn read_batches(text: &str) -> Result<Vec<Batch>, BatchMetricsError> {
    let mut batches: Vec<Batch> = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line_no = k + 1;
        if line.trim().is_empty() {
            continue;
        }
        let bad = |message: String| BatchMetricsError::Line {
            line: line_no,
            message,
        };
        let value: Value = serde_json::from_str(line).map_err(|e| bad(format!("not JSON: {e}")))?;
        let step = value["step"]
            .as_u64()
            .ok_or_else(|| bad("no integer `step`".into()))? as usize;
        let items = match &value["smiles"] {
            Value::Array(smiles) => paper_code_items(&value, smiles).map_err(bad)?,
            Value::String(smiles) => vec![SampledItem {
                smiles: smiles.clone(),
                reward: value["reward"]
                    .as_f64()
                    .ok_or_else(|| bad("no number `reward`".into()))?,
                fragments: value["num_frags"].as_u64().map(|f| f as usize),
            }],
            _ => return Err(bad("`smiles` is neither a string nor a list".into())),
        };
        match batches.last_mut() {
            Some(last) if last.step == step => last.items.extend(items),
            Some(last) if last.step > step => {
                return Err(bad(format!(
                    "step {step} comes after step {}: the file is not in order",
                    last.step
                )))
            }
            _ => batches.push(Batch { step, items }),
        }
    }
    Ok(batches)
}

/// One line of the paper code's samples: parallel lists of SMILES, rewards and fragment counts.
fn paper_code_items(value: &Value, smiles: &[Value]) -> Result<Vec<SampledItem>, String> {
    let rewards = value["reward"]
        .as_array()
        .filter(|r| r.len() == smiles.len())
        .ok_or("`reward` is not a list as long as `smiles`")?;
    let frags = value["frags"].as_array();
    smiles
        .iter()
        .zip(rewards)
        .enumerate()
        .map(|(i, (s, r))| {
            Ok(SampledItem {
                // The script writes null where a worker process made the molecule.
                smiles: s
                    .as_str()
                    .ok_or("a SMILES that is not a string")?
                    .to_owned(),
                reward: r.as_f64().ok_or("a reward that is not a number")?,
                fragments: frags
                    .and_then(|f| f.get(i))
                    .and_then(Value::as_u64)
                    .map(|f| f as usize),
            })
        })
        .collect()
}

/// The metrics of every batch, in order (the mode and unique counts accumulate over the batches).
pub fn batch_metrics(batches: &[Batch]) -> Result<Vec<BatchMetrics>, BatchMetricsError> {
    let mut trackers = MODE_THRESHOLDS.map(|t| ModeTracker::new(t, MODE_SIMILARITY));
    let mut seen = HashSet::new();
    let mut out = Vec::with_capacity(batches.len());
    for batch in batches {
        let mut fingerprints = Vec::new();
        for (index, item) in batch.items.iter().enumerate() {
            if item.smiles.is_empty() {
                continue;
            }
            let molecule = Molecule::from_smiles(&item.smiles).map_err(|source| {
                BatchMetricsError::Molecule {
                    step: batch.step,
                    index,
                    source,
                }
            })?;
            seen.insert(molecule.canonical_smiles());
            let fingerprint = molecule.rdkit_fingerprint();
            for tracker in &mut trackers {
                tracker.offer(item.reward, &fingerprint);
            }
            fingerprints.push(fingerprint);
        }
        let n = batch.items.len().max(1);
        let mut rewards: Vec<f64> = batch.items.iter().map(|i| i.reward).collect();
        rewards.sort_by(f64::total_cmp);
        let fragments: Option<Vec<usize>> = batch.items.iter().map(|i| i.fragments).collect();
        out.push(BatchMetrics {
            step: batch.step,
            molecules: batch.items.len(),
            modes_0875: trackers[0].len(),
            modes_09375: trackers[1].len(),
            batch_similarity: mean_pairwise_tanimoto(&fingerprints),
            reward_median: rewards
                .get((n / 2).min(rewards.len().saturating_sub(1)))
                .copied()
                .unwrap_or(0.0),
            reward_mean: rewards.iter().sum::<f64>() / n as f64,
            mean_frags: fragments
                .filter(|f| !f.is_empty())
                .map(|f| f.iter().sum::<usize>() as f64 / f.len() as f64),
            unique_molecules: seen.len(),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The same two batches in both formats give the same metrics.
    #[test]
    fn both_formats_give_the_same_metrics() {
        let paper = concat!(
            r#"{"step": 1, "smiles": ["c1ccccc1", "", "OCc1ccccc1"], "reward": [0.9, 0.0, 0.95], "frags": [1, 2, 2], "len": [2, 3, 3]}"#,
            "\n",
            r#"{"step": 2, "smiles": ["C1CCCCC1", "c1ccccc1"], "reward": [0.5, 0.9], "frags": [1, 1], "len": [2, 2]}"#,
            "\n"
        );
        let ours = [
            (1, "c1ccccc1", 0.9, 1),
            (1, "", 0.0, 2),
            (1, "OCc1ccccc1", 0.95, 2),
            (2, "C1CCCCC1", 0.5, 1),
            (2, "c1ccccc1", 0.9, 1),
        ]
        .iter()
        .map(|(step, smiles, reward, frags)| {
            format!(r#"{{"step": {step}, "smiles": "{smiles}", "reward": {reward}, "num_frags": {frags}, "traj_len": 2}}"#)
        })
        .collect::<Vec<_>>()
        .join("\n");
        let a = batch_metrics(&read_batches(paper).unwrap()).unwrap();
        let b = batch_metrics(&read_batches(&ours).unwrap()).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.len(), 2);
        let first = &a[0];
        assert_eq!((first.molecules, first.unique_molecules), (3, 2));
        // Benzene and benzyl alcohol are both at or above 0.875; at 0.9375 only the alcohol is.
        assert_eq!((first.modes_09375, first.reward_median), (1, 0.9));
        assert!((first.reward_mean - 1.85 / 3.0).abs() < 1e-12);
        assert_eq!(first.mean_frags, Some(5.0 / 3.0));
        let second = &a[1];
        assert_eq!(second.unique_molecules, 3, "benzene again is not new");
        assert!(second.batch_similarity.unwrap() < 1.0);
    }

    #[test]
    fn malformed_lines_are_named() {
        let err = read_batches("{\"step\": 1, \"smiles\": 3}\n").unwrap_err();
        assert!(err.to_string().starts_with("line 1: `smiles`"), "{err}");
        let err = read_batches(
            "{\"step\": 2, \"smiles\": \"C\", \"reward\": 1}\n{\"step\": 1, \"smiles\": \"C\", \"reward\": 1}\n",
        )
        .unwrap_err();
        assert!(err.to_string().contains("not in order"), "{err}");
        let err = read_batches("{\"step\": 1, \"smiles\": [\"C\"], \"reward\": []}\n").unwrap_err();
        assert!(err.to_string().contains("as long as"), "{err}");
    }
}
