//! How large a molecule given from outside (a score job's SMILES, a depiction, `fragflow score`'s
//! input, the molecule view) may be. RDKit's work grows faster than linearly with a molecule's
//! size (a chain of 5,000 carbons takes minutes), so one oversized input could hold a worker for
//! good; drug-like molecules have well under 100 heavy atoms. Molecules that fragflow assembles
//! itself (at most 9 fragments) are not checked here.

/// The bounds on one input SMILES: its length in characters, checked before RDKit sees it, and its
/// heavy atoms, checked right after parsing (before canonicalisation, featurisation or drawing).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SmilesLimits {
    pub max_chars: usize,
    pub max_heavy_atoms: usize,
}

impl SmilesLimits {
    /// Refuses a SMILES longer than `max_chars`, without reading it further.
    pub fn check_length(&self, smiles: &str) -> Result<(), super::ChemError> {
        let chars = smiles.chars().count();
        if chars > self.max_chars {
            return Err(super::ChemError::TooLong {
                chars,
                max: self.max_chars,
            });
        }
        Ok(())
    }

    /// 500 characters and 150 heavy atoms: several times the largest drug-like molecule.
    pub const DEFAULT: SmilesLimits = SmilesLimits {
        max_chars: 500,
        max_heavy_atoms: 150,
    };
}

impl Default for SmilesLimits {
    fn default() -> Self {
        Self::DEFAULT
    }
}
