//! Modes (metrics.md §3): the greedy Tanimoto mode tracker of training, the modes of a set of
//! molecules (`fragflow modes`) and NewMode, a mode found at an iteration.

use serde::{Deserialize, Serialize};

use crate::chem::{tanimoto, ChemError, Fingerprint, Molecule};

/// Modes found so far (metrics.md §3): in generation order, a molecule whose reward reaches the
/// threshold is a new mode iff its RDKit-fingerprint Tanimoto similarity to every mode is below the
/// similarity bound. Greedy, cumulative, order-dependent.
#[derive(Debug, Clone)]
pub struct ModeTracker {
    pub threshold: f64,
    pub similarity: f64,
    modes: Vec<Fingerprint>,
}

impl ModeTracker {
    pub fn new(threshold: f64, similarity: f64) -> Self {
        ModeTracker {
            threshold,
            similarity,
            modes: Vec::new(),
        }
    }

    /// Offers a molecule; true if it became a new mode.
    pub fn offer(&mut self, reward: f64, fingerprint: &Fingerprint) -> bool {
        if reward < self.threshold
            || self
                .modes
                .iter()
                .any(|m| tanimoto(m, fingerprint) >= self.similarity)
        {
            return false;
        }
        self.modes.push(fingerprint.clone());
        true
    }

    pub fn len(&self) -> usize {
        self.modes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.modes.is_empty()
    }
}

/// A molecule that became a mode of a training run at an iteration, for one threshold: a line of
/// the run's modes.jsonl, a row of the service's `modes` table and its stream's `mode` event.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NewMode {
    pub step: usize,
    pub threshold: f64,
    pub smiles: String,
    pub reward: f64,
    /// Each objective component's raw value and value, for a run with an objective of its own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub components: Option<crate::reward::ComponentValues>,
}

/// One accepted mode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Mode {
    pub smiles: String,
    pub reward: f64,
}

/// The diverse modes of a set of molecules (`fragflow modes`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModesReport {
    pub threshold: f64,
    pub similarity: f64,
    pub num_candidates: usize,
    pub num_modes: usize,
    pub modes: Vec<Mode>,
}

/// Candidates are the molecules with reward ≥ `threshold`, sorted by reward descending (ties keep
/// their input order); each is accepted when its RDKit-fingerprint Tanimoto similarity to every
/// accepted mode is below `similarity` (the procedure of modes_sample.json).
pub fn diverse_modes(
    molecules: &[Mode],
    threshold: f64,
    similarity: f64,
) -> Result<ModesReport, ChemError> {
    let mut candidates: Vec<&Mode> = molecules.iter().filter(|m| m.reward >= threshold).collect();
    candidates.sort_by(|a, b| b.reward.total_cmp(&a.reward));
    let mut tracker = ModeTracker::new(threshold, similarity);
    let mut modes = Vec::new();
    for m in &candidates {
        let fp = Molecule::from_smiles(&m.smiles)?.rdkit_fingerprint();
        if tracker.offer(m.reward, &fp) {
            modes.push((*m).clone());
        }
    }
    Ok(ModesReport {
        threshold,
        similarity,
        num_candidates: candidates.len(),
        num_modes: modes.len(),
        modes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chem::Molecule;

    #[test]
    fn greedy_modes() {
        let fp = |s: &str| Molecule::from_smiles(s).unwrap().rdkit_fingerprint();
        let mut t = ModeTracker::new(0.5, 0.7);
        assert!(!t.offer(0.4, &fp("c1ccccc1O")), "below the threshold");
        assert!(t.offer(0.9, &fp("c1ccccc1O")));
        assert!(!t.offer(0.9, &fp("c1ccccc1O")), "identical to a mode");
        assert!(t.offer(0.6, &fp("CCCCCCN")));
        assert_eq!(t.len(), 2);
    }
}
