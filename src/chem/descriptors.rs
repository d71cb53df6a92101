//! Molecular descriptors and SMARTS patterns, as RDKit computes them: what the objective's built-in
//! components read (crate::reward).

use super::ffi::bridge;
use super::{silence_rdkit, ChemError, Molecule};

/// RDKit's descriptors of a molecule, each the value of the Python function named beside it with its
/// default arguments (RDKit 2022.09).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Descriptors {
    /// `Descriptors.MolWt`: average molecular weight, hydrogens included (g/mol).
    pub mol_wt: f64,
    /// `Crippen.MolLogP`: Wildman-Crippen logP, hydrogens included.
    pub logp: f64,
    /// `rdMolDescriptors.CalcTPSA`: topological polar surface area from N and O (Å²).
    pub tpsa: f64,
    /// `rdMolDescriptors.CalcNumHBD`.
    pub hbd: u32,
    /// `rdMolDescriptors.CalcNumHBA`.
    pub hba: u32,
    /// `rdMolDescriptors.CalcNumRotatableBonds` (the default, strict, definition).
    pub rotatable_bonds: u32,
    /// `rdMolDescriptors.CalcNumRings`: rings of the smallest set of smallest rings.
    pub rings: u32,
}

impl Molecule {
    /// The molecule's [`Descriptors`].
    pub fn descriptors(&self) -> Descriptors {
        let d = bridge::descriptors(self.rd());
        Descriptors {
            mol_wt: d.mol_wt,
            logp: d.logp,
            tpsa: d.tpsa,
            hbd: d.hbd,
            hba: d.hba,
            rotatable_bonds: d.rotatable_bonds,
            rings: d.rings,
        }
    }
}

/// A parsed SMARTS pattern. Like [`Molecule`] it is neither `Send` nor `Sync` (an RDKit query
/// molecule); parallel code parses its own per thread.
pub struct SmartsPattern {
    query: cxx::UniquePtr<bridge::SmartsQuery>,
}

impl SmartsPattern {
    /// Parses `smarts` (RDKit's `MolFromSmarts`).
    pub fn parse(smarts: &str) -> Result<Self, ChemError> {
        silence_rdkit();
        if smarts.trim().is_empty() {
            return Err(ChemError::Smarts {
                smarts: String::new(),
                reason: "the pattern is empty".into(),
            });
        }
        let query = bridge::parse_smarts(smarts).map_err(|e| ChemError::Smarts {
            smarts: super::molecule::abbreviate(smarts),
            reason: e.what().to_owned(),
        })?;
        Ok(SmartsPattern { query })
    }

    pub(super) fn query(&self) -> &bridge::SmartsQuery {
        self.query
            .as_ref()
            .expect("a parsed SMARTS pattern is never null")
    }

    /// Whether `mol` contains the pattern (`HasSubstructMatch`, chirality ignored).
    pub fn matches(&self, mol: &Molecule) -> bool {
        bridge::has_substructure(mol.rd(), self.query())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn descriptors_of_aspirin() {
        let mol = Molecule::from_smiles("CC(=O)Oc1ccccc1C(=O)O").unwrap();
        let d = mol.descriptors();
        // C9H8O4: 9 * 12.011 + 8 * 1.008 + 4 * 15.999.
        assert!((d.mol_wt - 180.159).abs() < 1e-3, "{}", d.mol_wt);
        assert_eq!((d.hbd, d.hba, d.rings), (1, 3, 1));
        assert_eq!(d.rotatable_bonds, 2);
        // Two carbonyl O (17.07 each), one ester O (26.30), one OH (20.23).
        assert!((d.tpsa - 63.6).abs() < 1e-9, "{}", d.tpsa);
    }

    #[test]
    fn smarts_patterns_match_and_bad_ones_are_refused() {
        let mol = Molecule::from_smiles("CC(=O)Oc1ccccc1C(=O)O").unwrap();
        assert!(SmartsPattern::parse("C(=O)[OX2H1]").unwrap().matches(&mol));
        assert!(!SmartsPattern::parse("[#7]").unwrap().matches(&mol));
        let err = SmartsPattern::parse("C(=O").err().unwrap();
        assert!(err.to_string().contains("C(=O"), "{err}");
        assert!(SmartsPattern::parse(" ").is_err());
    }
}
