//! Molecule: an RDKit molecule parsed from one whole SMILES and sanitised; its canonical SMILES,
//! atoms and bonds as the proxy's featurisation sees them, fingerprints and SVG depiction.

use cxx::{let_cxx_string, SharedPtr};
use rdkit_sys::{fingerprint_ffi, ro_mol_ffi};

use super::ffi::bridge;
use super::{silence_rdkit, ChemError, Fingerprint, SmilesLimits};

/// Atom hybridisation as RDKit perceives it (RDKit's `Atom::HybridizationType`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Hybridization {
    Unspecified,
    S,
    Sp,
    Sp2,
    Sp3,
    Sp2d,
    Sp3d,
    Sp3d2,
    Other,
}

impl Hybridization {
    fn from_rdkit(code: u8) -> Self {
        match code {
            0 => Self::Unspecified,
            1 => Self::S,
            2 => Self::Sp,
            3 => Self::Sp2,
            4 => Self::Sp3,
            5 => Self::Sp2d,
            6 => Self::Sp3d,
            7 => Self::Sp3d2,
            _ => Self::Other,
        }
    }

    /// The name RDKit prints (`SP2`, `SP3`, ...), used in the fragment atom table.
    pub fn name(self) -> &'static str {
        match self {
            Self::Unspecified => "UNSPECIFIED",
            Self::S => "S",
            Self::Sp => "SP",
            Self::Sp2 => "SP2",
            Self::Sp3 => "SP3",
            Self::Sp2d => "SP2D",
            Self::Sp3d => "SP3D",
            Self::Sp3d2 => "SP3D2",
            Self::Other => "OTHER",
        }
    }

    /// The inverse of [`Hybridization::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        [
            Self::Unspecified,
            Self::S,
            Self::Sp,
            Self::Sp2,
            Self::Sp3,
            Self::Sp2d,
            Self::Sp3d,
            Self::Sp3d2,
            Self::Other,
        ]
        .into_iter()
        .find(|h| h.name() == name)
    }
}

/// Bond type as RDKit perceives it after sanitisation (aromatic bonds are `Aromatic`, not kekulised).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BondType {
    Single,
    Double,
    Triple,
    Aromatic,
    /// Any other RDKit bond type (dative, ionic, ...), with RDKit's code.
    Other(u8),
}

impl BondType {
    fn from_rdkit(code: u8) -> Self {
        match code {
            1 => Self::Single,
            2 => Self::Double,
            3 => Self::Triple,
            12 => Self::Aromatic,
            other => Self::Other(other),
        }
    }

    /// RDKit's name of the bond type (`SINGLE`, ..., or `OTHER` for any other type).
    pub fn name(self) -> &'static str {
        match self {
            Self::Single => "SINGLE",
            Self::Double => "DOUBLE",
            Self::Triple => "TRIPLE",
            Self::Aromatic => "AROMATIC",
            Self::Other(_) => "OTHER",
        }
    }

    /// The inverse of [`BondType::name`] for the four bond types fragments have.
    pub fn from_name(name: &str) -> Option<Self> {
        [Self::Single, Self::Double, Self::Triple, Self::Aromatic]
            .into_iter()
            .find(|b| b.name() == name)
    }
}

/// One atom of a sanitised molecule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Atom {
    pub atomic_num: u8,
    pub formal_charge: i8,
    pub aromatic: bool,
    pub hybridization: Hybridization,
    /// Total hydrogens, implicit and explicit (`GetTotalNumHs(includeNeighbors = true)`).
    pub total_hs: u8,
    /// Hydrogens written explicitly in the SMILES (`[nH]`, `[NH2+]`, ...).
    pub explicit_hs: u8,
    /// Number of heavy-atom neighbours.
    pub degree: u8,
}

/// One bond of a sanitised molecule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Bond {
    pub begin: usize,
    pub end: usize,
    pub kind: BondType,
}

/// A sanitised RDKit molecule.
pub struct Molecule {
    mol: SharedPtr<ro_mol_ffi::ROMol>,
}

impl Molecule {
    /// Parses and sanitises a SMILES string (RDKit's `MolFromSmiles`).
    ///
    /// The string must be one whole SMILES: every character printable ASCII (`!` to `~`). RDKit's
    /// parser stops at the first space, tab or NUL (the rest of a `.smi` line is the molecule's
    /// name) and at some non-ASCII bytes, and would quietly return the molecule of a prefix:
    /// `CCO c1ccccc1` as ethanol, `CCéO` as ethane. Such input is refused instead.
    pub fn from_smiles(smiles: &str) -> Result<Self, ChemError> {
        silence_rdkit();
        if smiles.trim().is_empty() {
            return Err(ChemError::EmptySmiles);
        }
        if let Some((position, c)) = smiles
            .chars()
            .enumerate()
            .find(|(_, c)| !c.is_ascii_graphic())
        {
            return Err(ChemError::NotOneSmiles {
                smiles: abbreviate(smiles),
                position: position + 1,
                found: describe_character(c),
            });
        }
        let_cxx_string!(cxx_smiles = smiles);
        let mol = ro_mol_ffi::smiles_to_mol(&cxx_smiles).map_err(|e| ChemError::Sanitization {
            smiles: abbreviate(smiles),
            reason: e.what().to_owned(),
        })?;
        if mol.is_null() {
            return Err(ChemError::SmilesSyntax {
                smiles: abbreviate(smiles),
            });
        }
        Ok(Molecule { mol })
    }

    /// [`Molecule::from_smiles`] for a molecule given from outside: refused without parsing when the
    /// SMILES is longer than `limits.max_chars`, and right after parsing when it has more than
    /// `limits.max_heavy_atoms` heavy atoms, so that no input costs more than a bounded amount of
    /// RDKit's work.
    pub fn from_input_smiles(smiles: &str, limits: &SmilesLimits) -> Result<Self, ChemError> {
        limits.check_length(smiles)?;
        let mol = Self::from_smiles(smiles)?;
        let atoms = mol.num_atoms();
        if atoms > limits.max_heavy_atoms {
            return Err(ChemError::TooManyAtoms {
                atoms,
                max: limits.max_heavy_atoms,
            });
        }
        Ok(mol)
    }

    /// Wraps a molecule produced by the bridge; `None` if RDKit returned nothing.
    pub(crate) fn from_ptr(mol: SharedPtr<ro_mol_ffi::ROMol>) -> Option<Self> {
        (!mol.is_null()).then_some(Molecule { mol })
    }

    pub(super) fn rd(&self) -> &ro_mol_ffi::ROMol {
        self.mol
            .as_ref()
            .expect("Molecule always holds a non-null RDKit molecule")
    }

    /// RDKit canonical SMILES (`MolToSmiles` with default options: isomeric, canonical).
    pub fn canonical_smiles(&self) -> String {
        ro_mol_ffi::mol_to_smiles(self.mol.clone())
    }

    /// Number of heavy atoms (hydrogens are implicit).
    pub fn num_atoms(&self) -> usize {
        self.atoms().len()
    }

    /// The atoms in RDKit order, as perceived after sanitisation.
    pub fn atoms(&self) -> Vec<Atom> {
        bridge::atoms(self.rd())
            .into_iter()
            .map(|a| Atom {
                atomic_num: a.atomic_num,
                formal_charge: a.formal_charge,
                aromatic: a.aromatic,
                hybridization: Hybridization::from_rdkit(a.hybridization),
                total_hs: a.total_hs,
                explicit_hs: a.explicit_hs,
                degree: a.degree,
            })
            .collect()
    }

    /// The bonds in RDKit order.
    pub fn bonds(&self) -> Vec<Bond> {
        bridge::bonds(self.rd())
            .into_iter()
            .map(|b| Bond {
                begin: b.begin as usize,
                end: b.end as usize,
                kind: BondType::from_rdkit(b.order),
            })
            .collect()
    }

    /// RDKit's topological fingerprint `RDKFingerprint` with its defaults (minPath 1, maxPath 7,
    /// 2048 bits, 2 bits per hash, branched paths, bond orders): the fingerprint of the mode metric.
    pub fn rdkit_fingerprint(&self) -> Fingerprint {
        const RDKIT_FP_BITS: usize = 2048;
        let fp = fingerprint_ffi::fingerprint_mol(self.mol.clone());
        let blocks = fingerprint_ffi::explicit_bit_vect_to_u64_vec(fp);
        Fingerprint::from_blocks(blocks.iter().copied().collect(), RDKIT_FP_BITS)
    }

    /// Morgan (ECFP-like) bit fingerprint of the given radius folded to `n_bits`.
    pub fn morgan_fingerprint(&self, radius: u32, n_bits: u32) -> Fingerprint {
        let blocks = bridge::morgan_bits(self.rd(), radius, n_bits);
        Fingerprint::from_blocks(blocks, n_bits as usize)
    }

    /// An SVG depiction of the molecule.
    pub fn to_svg(&self, width: u32, height: u32) -> String {
        String::from_utf8_lossy(&bridge::mol_to_svg(self.rd(), width, height)).into_owned()
    }
}

/// The input as error messages quote it: whole up to 80 characters, else its start and its length (a
/// 100 kB garbage line must not come back as a 100 kB error).
/// A character that cannot be in a SMILES, named so that an invisible one can be found.
fn describe_character(c: char) -> String {
    match c {
        ' ' => "a space".into(),
        '\t' => "a tab".into(),
        '\n' | '\r' => "a line break".into(),
        '\0' => "a NUL byte".into(),
        c if c.is_control() => format!("control character U+{:04X}", c as u32),
        c if c.is_whitespace() => format!("a non-ASCII space (U+{:04X})", c as u32),
        c => format!("non-ASCII character {c:?} (U+{:04X})", c as u32),
    }
}

pub(super) fn abbreviate(smiles: &str) -> String {
    const SHOWN: usize = 80;
    match smiles.char_indices().nth(SHOWN) {
        None => smiles.to_owned(),
        Some((cut, _)) => format!(
            "{}… ({} characters)",
            &smiles[..cut],
            smiles.chars().count()
        ),
    }
}

impl std::fmt::Debug for Molecule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple("Molecule")
            .field(&self.canonical_smiles())
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_canonicalises() {
        let mol = Molecule::from_smiles("C1=CC=CC=C1O").unwrap();
        assert_eq!(mol.canonical_smiles(), "Oc1ccccc1");
        assert_eq!(mol.num_atoms(), 7);
        let atoms = mol.atoms();
        assert!(atoms[0].aromatic && atoms[0].hybridization == Hybridization::Sp2);
        assert_eq!(atoms[6].atomic_num, 8);
        assert_eq!(atoms[6].total_hs, 1);
        assert_eq!(
            mol.bonds()
                .iter()
                .filter(|b| b.kind == BondType::Aromatic)
                .count(),
            6
        );
    }

    /// What RDKit alone would read as a prefix (`c1ccccc1`, `CC`, `CC`, `CCO`, `CCO`, `C`) is an
    /// error naming the offending character.
    #[test]
    fn only_one_whole_smiles_is_read() {
        for (input, found, position) in [
            ("c1ccccc1\u{0}O", "a NUL byte", 9),
            ("CCéO", "non-ASCII character 'é' (U+00E9)", 3),
            ("CC\u{a0}O", "a non-ASCII space (U+00A0)", 3),
            ("CCO c1ccccc1", "a space", 4),
            ("CCO\tjunk", "a tab", 4),
            ("CéC", "non-ASCII character 'é' (U+00E9)", 2),
            ("CCO\n", "a line break", 4),
            (" CCO", "a space", 1),
            ("C\u{7}C", "control character U+0007", 2),
        ] {
            let err = Molecule::from_smiles(input).unwrap_err();
            assert_eq!(
                err,
                ChemError::NotOneSmiles {
                    smiles: input.to_owned(),
                    position,
                    found: found.to_owned(),
                },
                "{input:?}"
            );
            assert!(err.to_string().contains(found), "{err}");
        }
        // Every printable ASCII character is left to RDKit's own grammar.
        assert_eq!(
            Molecule::from_smiles("[13CH3][C@@H](O)C(=O)[O-]")
                .unwrap()
                .canonical_smiles(),
            "[13CH3][C@@H](O)C(=O)[O-]"
        );
    }

    #[test]
    fn bad_smiles_are_typed_errors() {
        assert_eq!(
            Molecule::from_smiles("  ").unwrap_err(),
            ChemError::EmptySmiles
        );
        assert!(matches!(
            Molecule::from_smiles("C1CC(").unwrap_err(),
            ChemError::SmilesSyntax { .. }
        ));
        let garbage = "x".repeat(100_000);
        let err = Molecule::from_smiles(&garbage).unwrap_err().to_string();
        assert!(
            err.len() < 200 && err.contains("100000 characters"),
            "{err}"
        );
        let err = Molecule::from_smiles("C[N](C)(C)(C)C").unwrap_err();
        assert!(
            matches!(&err, ChemError::Sanitization { reason, .. } if reason.contains("valence")),
            "{err}"
        );
    }

    #[test]
    fn fingerprints_and_depiction() {
        let mol = Molecule::from_smiles("OC1CCN(c2ccccc2)CC1").unwrap();
        let fp = mol.rdkit_fingerprint();
        assert_eq!(fp.len(), 2048);
        assert!(fp.count_ones() > 100);
        let morgan = mol.morgan_fingerprint(2, 1024);
        assert_eq!(morgan.len(), 1024);
        assert!(morgan.count_ones() > 10);
        let svg = mol.to_svg(200, 150);
        assert!(svg.contains("<svg") && svg.contains("</svg>"));
    }
}
