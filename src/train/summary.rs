//! `summary.json`: what a study's report and the service's comparison need from a run's samples, so that the committed results keep a
//! few kilobytes per run instead of the full `samples.jsonl` (tens of megabytes).

use std::collections::HashMap;
use std::io::BufRead;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::env::MAX_FRAGS;
use crate::reward::ComponentValues;

/// The numbers of a run's samples the report uses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// The last step of the samples.
    pub step: usize,
    pub samples: usize,
    /// Samples that made a valid molecule.
    pub valid: usize,
    pub unique_molecules: usize,
    /// Mean reward of the 10 and the 100 best distinct molecules of the whole run.
    pub top10_mean: f64,
    pub top100_mean: f64,
    /// The 10 best distinct molecules: (canonical SMILES, reward), best first.
    pub top: Vec<(String, f64)>,
    /// The first step of the run's last quarter: the last ⌊step / 4⌋ steps, at least one.
    pub last_quarter_from: usize,
    /// Molecules per number of fragments (index = fragments, 0 to 9) sampled in the last quarter of
    /// the run: where the policy has settled.
    pub frag_counts_last_quarter: Vec<usize>,
    /// A run with its own objective: its components' names, and the distinct molecules on the
    /// Pareto front of their values (none beaten on every component by another the run sampled).
    /// Empty under the sEH task's.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub components: Vec<String>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub front: Vec<FrontMolecule>,
}

/// A molecule on a run's Pareto front: its SMILES and its components' values, in
/// [`RunSummary::components`]' order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrontMolecule {
    pub smiles: String,
    pub values: Vec<f64>,
}

/// What the summary reads of a sampled molecule: the fields of a `samples.jsonl` line, or of the
/// service's molecules table.
#[derive(Debug, Clone, Deserialize)]
pub struct SampledMolecule {
    pub step: usize,
    /// Empty when the trajectory made no valid molecule.
    pub smiles: String,
    pub reward: f64,
    pub num_frags: usize,
    /// The objective's component values, for a run with its own objective.
    #[serde(default)]
    pub components: Option<ComponentValues>,
}

impl RunSummary {
    pub const FILE: &'static str = "summary.json";

    /// Summarises `samples.jsonl`. A line that does not parse (the torn last line of a killed
    /// run) is skipped: the trainer rewrites such a tail on resume anyway.
    pub fn from_samples(path: &Path) -> std::io::Result<RunSummary> {
        let file = std::io::BufReader::new(std::fs::File::open(path)?);
        let mut lines = Vec::new();
        for line in file.lines() {
            if let Ok(sample) = serde_json::from_str::<SampledMolecule>(&line?) {
                lines.push(sample);
            }
        }
        Ok(Self::from_molecules(&lines))
    }

    /// Summarises a run's molecules (in any order).
    pub fn from_molecules(lines: &[SampledMolecule]) -> RunSummary {
        let step = lines.iter().map(|s| s.step).max().unwrap_or(0);
        // The last ⌊step/4⌋ steps (at least one).
        let last_quarter_from = (step + 1).saturating_sub((step / 4).max(1));
        let mut best: HashMap<&str, f64> = HashMap::new();
        let mut frag_counts = vec![0; MAX_FRAGS + 1];
        let mut valid = 0;
        for s in lines {
            if s.step >= last_quarter_from {
                frag_counts[s.num_frags.min(MAX_FRAGS)] += 1;
            }
            if s.smiles.is_empty() {
                continue;
            }
            valid += 1;
            let r = best.entry(&s.smiles).or_insert(s.reward);
            *r = r.max(s.reward);
        }
        let mut ranked: Vec<(&str, f64)> = best.into_iter().collect();
        // Best first; ties by SMILES, so that the summary does not depend on hashing.
        ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(b.0)));
        let top_mean = |k: usize| {
            let top = &ranked[..k.min(ranked.len())];
            if top.is_empty() {
                0.0
            } else {
                top.iter().map(|(_, r)| r).sum::<f64>() / top.len() as f64
            }
        };
        let (components, front) = objective_front(lines);
        RunSummary {
            step,
            samples: lines.len(),
            valid,
            unique_molecules: ranked.len(),
            top10_mean: top_mean(10),
            top100_mean: top_mean(100),
            top: ranked
                .iter()
                .take(10)
                .map(|(s, r)| (s.to_string(), *r))
                .collect(),
            last_quarter_from,
            frag_counts_last_quarter: frag_counts,
            components,
            front,
        }
    }

    /// The mean number of fragments in the last quarter.
    pub fn mean_frags_last_quarter(&self) -> f64 {
        let n: usize = self.frag_counts_last_quarter.iter().sum();
        let total: usize = self
            .frag_counts_last_quarter
            .iter()
            .enumerate()
            .map(|(k, c)| k * c)
            .sum();
        if n == 0 {
            0.0
        } else {
            total as f64 / n as f64
        }
    }

    /// The front's points: each molecule's component values.
    pub fn front_points(&self) -> Vec<Vec<f64>> {
        self.front.iter().map(|m| m.values.clone()).collect()
    }

    pub fn read(dir: &Path) -> std::io::Result<RunSummary> {
        let text = std::fs::read_to_string(dir.join(Self::FILE))?;
        serde_json::from_str(&text)
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))
    }

    pub fn write(&self, dir: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(dir.join(Self::FILE), text + "\n")
    }
}

/// The component names of the molecules' objective, and the distinct molecules (each at its first
/// sample) on the Pareto front of their component values, sorted by SMILES.
fn objective_front(lines: &[SampledMolecule]) -> (Vec<String>, Vec<FrontMolecule>) {
    let Some(names) = lines
        .iter()
        .find_map(|s| s.components.as_ref())
        .map(|c| c.0.iter().map(|(name, _)| name.clone()).collect::<Vec<_>>())
    else {
        return (Vec::new(), Vec::new());
    };
    let mut seen = std::collections::HashSet::new();
    let mut molecules: Vec<FrontMolecule> = Vec::new();
    for s in lines {
        let Some(c) = &s.components else { continue };
        if s.smiles.is_empty() || !seen.insert(s.smiles.as_str()) {
            continue;
        }
        let values: Option<Vec<f64>> = names.iter().map(|n| c.get(n).map(|v| v.value)).collect();
        if let Some(values) = values {
            molecules.push(FrontMolecule {
                smiles: s.smiles.clone(),
                values,
            });
        }
    }
    let points: Vec<Vec<f64>> = molecules.iter().map(|m| m.values.clone()).collect();
    let mut front: Vec<FrontMolecule> = crate::reward::pareto_front(&points)
        .into_iter()
        .map(|i| molecules[i].clone())
        .collect();
    front.sort_by(|a, b| a.smiles.cmp(&b.smiles));
    (names, front)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(step: usize, smiles: &str, reward: f64, num_frags: usize) -> SampledMolecule {
        SampledMolecule {
            components: None,
            step,
            smiles: smiles.into(),
            reward,
            num_frags,
        }
    }

    #[test]
    fn top_k_are_distinct_molecules_and_the_histogram_is_the_last_quarter() {
        let lines = vec![
            line(1, "CC", 0.5, 2),
            line(2, "CCO", 0.9, 3),
            line(3, "", 0.0, 1),
            line(4, "CC", 0.6, 2),
            line(8, "CCN", 0.7, 5),
            line(8, "CCO", 0.9, 3),
        ];
        let s = RunSummary::from_molecules(&lines);
        assert_eq!(
            (s.step, s.samples, s.valid, s.unique_molecules),
            (8, 6, 5, 3)
        );
        assert_eq!(
            s.top,
            vec![("CCO".into(), 0.9), ("CCN".into(), 0.7), ("CC".into(), 0.6)]
        );
        assert!((s.top10_mean - (0.9 + 0.7 + 0.6) / 3.0).abs() < 1e-12);
        // Steps 7 and 8 are the last quarter of 8.
        assert_eq!(s.last_quarter_from, 7);
        assert_eq!(s.frag_counts_last_quarter[3], 1);
        assert_eq!(s.frag_counts_last_quarter[5], 1);
        assert_eq!(s.frag_counts_last_quarter.iter().sum::<usize>(), 2);
        assert!((s.mean_frags_last_quarter() - 4.0).abs() < 1e-12);
    }
}
