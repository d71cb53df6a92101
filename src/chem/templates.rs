//! FragmentTemplates: the library's fragments parsed once by RDKit, and the assembly of a fragment
//! tree into one combined molecule (through the project's cxx bridge).

use cxx::UniquePtr;

use super::ffi::bridge;
use super::{silence_rdkit, ChemError, Molecule};

/// Fragment molecules parsed once, from which trees are assembled into molecules.
pub struct FragmentTemplates {
    inner: UniquePtr<bridge::FragmentTemplates>,
    len: usize,
}

impl FragmentTemplates {
    /// Parses every fragment SMILES (sanitised, as RDKit's `MolFromSmiles`).
    pub fn new<'a>(smiles: impl IntoIterator<Item = &'a str>) -> Result<Self, ChemError> {
        silence_rdkit();
        let mut inner = bridge::new_fragment_templates();
        let mut len = 0;
        for (index, s) in smiles.into_iter().enumerate() {
            bridge::push_fragment(inner.pin_mut(), s).map_err(|e| ChemError::Fragment {
                index,
                smiles: s.to_owned(),
                reason: e.what().to_owned(),
            })?;
            len += 1;
        }
        Ok(FragmentTemplates { inner, len })
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Combines the fragments in order (RDKit `CombineMols`: fragment `i`'s atoms follow those of the
    /// fragments before it), adds one single bond per pair of global atom indices, removes one explicit
    /// hydrogen from each bond endpoint that has one, and sanitises.
    pub fn assemble(&self, fragments: &[u32], bonds: &[(u32, u32)]) -> Result<Molecule, ChemError> {
        let (begin, end): (Vec<u32>, Vec<u32>) = bonds.iter().copied().unzip();
        let mol = bridge::assemble(&self.inner, fragments, &begin, &end).map_err(|e| {
            ChemError::Assembly {
                reason: e.what().to_owned(),
            }
        })?;
        Molecule::from_ptr(mol).ok_or_else(|| ChemError::Assembly {
            reason: "RDKit returned no molecule".to_owned(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn assembles_and_pops_explicit_hydrogens() {
        let t = FragmentTemplates::new(["c1ccccc1", "c1cc[nH]c1", "O"]).unwrap();
        // benzene atom 0 - pyrrole [nH] (atom 3 of the pyrrole, global 6 + 3 = 9).
        let mol = t.assemble(&[0, 1], &[(0, 9)]).unwrap();
        assert_eq!(mol.canonical_smiles(), "c1ccc(-n2cccc2)cc1");
        // Two bonds on one oxygen plus its two implicit H would be fine; three bonds are not.
        let err = t
            .assemble(&[2, 2, 2, 2], &[(0, 1), (0, 2), (0, 3)])
            .unwrap_err();
        assert!(matches!(err, ChemError::Assembly { .. }), "{err}");
        assert!(t.assemble(&[7], &[]).is_err());
        assert!(t.assemble(&[0], &[(0, 40)]).is_err());
    }
}
