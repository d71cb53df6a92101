//! Molecular descriptors and SMARTS patterns, as RDKit computes them: what the objective's built-in
//! components read (crate::reward).

use super::ffi::bridge;
use super::{silence_rdkit, ChemError, Molecule};

/// One of RDKit's descriptors, each the value of the Python function with its default arguments
/// (RDKit 2022.09): `MolWt` (`Descriptors.MolWt`: average molecular weight, hydrogens included,
/// g/mol), `LogP` (`Crippen.MolLogP`, hydrogens included), `Tpsa` (`rdMolDescriptors.CalcTPSA`: N
/// and O, Å²), `Hbd` and `Hba` (`CalcNumHBD`, `CalcNumHBA`), `RotatableBonds`
/// (`CalcNumRotatableBonds`, the default strict definition), `Rings` (`CalcNumRings`: the smallest
/// set of smallest rings).
pub use super::ffi::bridge::Descriptor;

impl Molecule {
    /// The molecule's value of one [`Descriptor`] (counts as whole numbers).
    pub fn descriptor(&self, which: Descriptor) -> f64 {
        bridge::descriptor(self.rd(), which)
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
        let d = |which| mol.descriptor(which);
        // C9H8O4: 9 * 12.011 + 8 * 1.008 + 4 * 15.999.
        assert!((d(Descriptor::MolWt) - 180.159).abs() < 1e-3);
        assert_eq!(
            [
                Descriptor::Hbd,
                Descriptor::Hba,
                Descriptor::Rings,
                Descriptor::RotatableBonds
            ]
            .map(d),
            [1.0, 3.0, 1.0, 2.0]
        );
        // Two carbonyl O (17.07 each), one ester O (26.30), one OH (20.23).
        assert!((d(Descriptor::Tpsa) - 63.6).abs() < 1e-9);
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
