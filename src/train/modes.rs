use crate::chem::{tanimoto, Fingerprint};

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
