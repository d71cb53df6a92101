//! MoleculeBuilder: fragment trees → RDKit molecules (fragment-mdp.md §7).

use super::{EnvError, FragmentLibrary, State};
use crate::chem::{ChemError, FragmentTemplates, Molecule};

/// Turns trees into RDKit molecules (fragment-mdp.md §7).
///
/// Holds the library's fragments parsed once by RDKit. It is not `Send`: parallel code makes one per
/// thread (e.g. with rayon's `map_init`).
pub struct MoleculeBuilder {
    templates: FragmentTemplates,
    /// (number of atoms, stem atom indices) of each fragment.
    shapes: Vec<(u32, Vec<u32>)>,
}

impl MoleculeBuilder {
    pub fn new(library: &FragmentLibrary) -> Result<Self, ChemError> {
        let templates = FragmentTemplates::new(library.smiles())?;
        let shapes = library
            .fragments()
            .iter()
            .map(|f| {
                (
                    f.num_atoms() as u32,
                    f.stems.iter().map(|&s| u32::from(s)).collect(),
                )
            })
            .collect();
        Ok(MoleculeBuilder { templates, shapes })
    }

    /// The single bonds that join the fragments, as global atom indices of the combined molecule:
    /// node i's atom a is global atom offset[i] + a with offset[i] = Σ_{j<i} natoms(v(j)); edge (u, v)
    /// bonds u's stem atom to v's. An unset attachment counts as stem 0, as in the reference (only
    /// states that may not stop have one).
    pub fn bonds(&self, state: &State) -> Vec<(u32, u32)> {
        let mut offsets = Vec::with_capacity(state.num_nodes());
        let mut total = 0;
        for &f in state.frags() {
            offsets.push(total);
            total += self.shapes[usize::from(f)].0;
        }
        let stem_atom = |node: u8, attach: Option<u8>| {
            let stems = &self.shapes[usize::from(state.frags()[usize::from(node)])].1;
            offsets[usize::from(node)] + stems[usize::from(attach.unwrap_or(0))]
        };
        state
            .edges()
            .iter()
            .map(|e| (stem_atom(e.u, e.u_attach), stem_atom(e.v, e.v_attach)))
            .collect()
    }

    /// Builds and sanitises the molecule of `state`: fragments combined in node order, one single bond
    /// per edge, one explicit H removed from each bonded atom that has one, then RDKit's sanitisation.
    pub fn molecule(&self, state: &State) -> Result<Molecule, EnvError> {
        let frags: Vec<u32> = state.frags().iter().map(|&f| u32::from(f)).collect();
        Ok(self.templates.assemble(&frags, &self.bonds(state))?)
    }

    /// The molecule and its canonical SMILES, after the reference's sanity check: the canonical SMILES
    /// must parse back.
    pub fn canonical_smiles(&self, state: &State) -> Result<(Molecule, String), EnvError> {
        let mol = self.molecule(state)?;
        let smiles = mol.canonical_smiles();
        Molecule::from_smiles(&smiles).map_err(|_| ChemError::RoundTrip {
            smiles: smiles.clone(),
        })?;
        Ok((mol, smiles))
    }
}
