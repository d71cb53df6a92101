//! Molecule → graph featurisation of the sEH proxy (seh-proxy.md §1), from RDKit's perception of the
//! sanitised molecule (the same path for SMILES and for molecules built from fragment trees, so both
//! give identical features for the same atom order).

use crate::chem::{BondType, Hybridization, Molecule};

/// Width of an atom feature row.
pub const ATOM_FEATURES: usize = 71;
/// Bond classes seen by the edge network: SINGLE, DOUBLE, TRIPLE, AROMATIC, and the all-zero feature of
/// the self-loop a bondless molecule gets.
pub const BOND_CLASSES: usize = 5;
/// The class of the self-loop of a molecule without bonds (all-zero bond feature).
pub const NO_BOND: u8 = 4;

/// One molecule as the proxy sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct ProxyGraph {
    /// (num_atoms, 71) atom features, row-major.
    pub x: Vec<f32>,
    pub num_atoms: usize,
    /// Directed edges (source, target, bond class), each bond both ways, sorted by (source, target).
    pub edges: Vec<(u32, u32, u8)>,
}

impl ProxyGraph {
    /// The proxy's features of a sanitised molecule.
    ///
    /// Columns: 0-4 one-hot H, C, N, O, F; 5 any other element; 9 aromatic; 10-12 SP, SP2, SP3;
    /// 13 total H count (a number); 13 + Z one-hot atomic number for Z = 1..56; 6-8 and the stem
    /// column 70 stay 0, as in the reference.
    pub fn from_molecule(mol: &Molecule) -> Self {
        let atoms = mol.atoms();
        let mut x = vec![0.0f32; atoms.len() * ATOM_FEATURES];
        for (row, atom) in x.chunks_exact_mut(ATOM_FEATURES).zip(&atoms) {
            let element = match atom.atomic_num {
                1 => 0,
                6 => 1,
                7 => 2,
                8 => 3,
                9 => 4,
                _ => 5,
            };
            row[element] = 1.0;
            row[9] = f32::from(u8::from(atom.aromatic));
            match atom.hybridization {
                Hybridization::Sp => row[10] = 1.0,
                Hybridization::Sp2 => row[11] = 1.0,
                Hybridization::Sp3 => row[12] = 1.0,
                _ => {}
            }
            row[13] = f32::from(atom.total_hs);
            if (1..=56).contains(&atom.atomic_num) {
                row[13 + usize::from(atom.atomic_num)] = 1.0;
            }
        }
        let mut edges: Vec<(u32, u32, u8)> = Vec::new();
        for bond in mol.bonds() {
            let class = match bond.kind {
                BondType::Double => 1,
                BondType::Triple => 2,
                BondType::Aromatic => 3,
                BondType::Single | BondType::Other(_) => 0,
            };
            let (a, b) = (bond.begin as u32, bond.end as u32);
            edges.extend([(a, b, class), (b, a, class)]);
        }
        if edges.is_empty() {
            edges.push((0, 0, NO_BOND));
        }
        edges.sort_unstable();
        ProxyGraph {
            x,
            num_atoms: atoms.len(),
            edges,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nonzero(g: &ProxyGraph, atom: usize) -> Vec<(usize, f32)> {
        g.x[atom * ATOM_FEATURES..(atom + 1) * ATOM_FEATURES]
            .iter()
            .enumerate()
            .filter(|(_, &v)| v != 0.0)
            .map(|(c, &v)| (c, v))
            .collect()
    }

    #[test]
    fn spec_featurisation_vectors() {
        let g = ProxyGraph::from_molecule(&Molecule::from_smiles("CCO").unwrap());
        assert_eq!(nonzero(&g, 0), [(1, 1.0), (12, 1.0), (13, 3.0), (19, 1.0)]);
        assert_eq!(nonzero(&g, 1), [(1, 1.0), (12, 1.0), (13, 2.0), (19, 1.0)]);
        assert_eq!(nonzero(&g, 2), [(3, 1.0), (12, 1.0), (13, 1.0), (21, 1.0)]);
        assert_eq!(g.edges, [(0, 1, 0), (1, 0, 0), (1, 2, 0), (2, 1, 0)]);

        let g = ProxyGraph::from_molecule(&Molecule::from_smiles("Br").unwrap());
        assert_eq!(nonzero(&g, 0), [(5, 1.0), (12, 1.0), (13, 1.0), (48, 1.0)]);
        assert_eq!(g.edges, [(0, 0, NO_BOND)]);

        let g = ProxyGraph::from_molecule(&Molecule::from_smiles("c1ccsc1").unwrap());
        assert_eq!(
            nonzero(&g, 0),
            [(1, 1.0), (9, 1.0), (11, 1.0), (13, 1.0), (19, 1.0)]
        );
        assert_eq!(nonzero(&g, 3), [(5, 1.0), (9, 1.0), (11, 1.0), (29, 1.0)]);
        let pairs: Vec<(u32, u32)> = g.edges.iter().map(|&(a, b, _)| (a, b)).collect();
        assert_eq!(
            pairs,
            [
                (0, 1),
                (0, 4),
                (1, 0),
                (1, 2),
                (2, 1),
                (2, 3),
                (3, 2),
                (3, 4),
                (4, 0),
                (4, 3)
            ]
        );
        assert!(g.edges.iter().all(|e| e.2 == 3));
    }
}
