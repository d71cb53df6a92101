//! The fragment library: SMILES and stems (data/fragments/fragments.tsv) plus per-atom and per-bond
//! tables derived from them with RDKit (atoms.tsv, bonds.tsv), embedded in the binary.
//!
//! The derived tables let the environment count atoms and later featurise molecules without a round trip
//! through RDKit; `derive_tables` recomputes them, and a test fails on any difference.

use std::fmt::Write as _;
use std::sync::OnceLock;

use super::EnvError;
use crate::chem::{Atom, BondType, Hybridization, Molecule};

const FRAGMENTS_TSV: &str = include_str!("../../data/fragments/fragments.tsv");
const ATOMS_TSV: &str = include_str!("../../data/fragments/atoms.tsv");
const BONDS_TSV: &str = include_str!("../../data/fragments/bonds.tsv");

const ATOMS_HEADER: &str =
    "fragment\tatom\tatomic_num\tformal_charge\taromatic\thybridization\ttotal_hs\texplicit_hs\tdegree\tstem";
const BONDS_HEADER: &str = "fragment\tbegin\tend\ttype";

/// One atom of a fragment, as RDKit perceives the fragment parsed alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FragmentAtom {
    pub atom: Atom,
    /// The stem index of this atom, if it is an attachment point.
    pub stem: Option<u8>,
}

/// One bond of a fragment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FragmentBond {
    pub begin: u8,
    pub end: u8,
    pub kind: BondType,
}

/// A fragment: its SMILES, its stems (atom indices of its attachment points, in stem order) and its
/// atoms and bonds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Fragment {
    pub smiles: String,
    pub stems: Vec<u8>,
    pub atoms: Vec<FragmentAtom>,
    pub bonds: Vec<FragmentBond>,
}

impl Fragment {
    pub fn num_stems(&self) -> usize {
        self.stems.len()
    }

    pub fn num_atoms(&self) -> usize {
        self.atoms.len()
    }
}

/// The ordered fragment library; the order is the fragment index used by actions and node features.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FragmentLibrary {
    fragments: Vec<Fragment>,
}

impl FragmentLibrary {
    /// The 72-fragment library of Bengio et al. 2021 used by the paper.
    pub fn bengio2021() -> &'static FragmentLibrary {
        static LIBRARY: OnceLock<FragmentLibrary> = OnceLock::new();
        LIBRARY.get_or_init(|| {
            FragmentLibrary::from_tables(FRAGMENTS_TSV, ATOMS_TSV, BONDS_TSV)
                .expect("the embedded fragment tables are valid (checked by tests)")
        })
    }

    /// Reads a library from the three tables' text (the formats of data/fragments).
    pub fn from_tables(fragments: &str, atoms: &str, bonds: &str) -> Result<Self, EnvError> {
        let mut frags = parse_fragment_list(fragments)?;
        for (line, cols) in rows(atoms, "atoms.tsv", ATOMS_HEADER, 10)? {
            let bad = table_error("atoms.tsv", line);
            let f: usize = parse(cols[0], "fragment").map_err(bad)?;
            let atom: usize = parse(cols[1], "atom").map_err(bad)?;
            let frag = frags
                .get_mut(f)
                .ok_or_else(|| bad(format!("unknown fragment {f}")))?;
            if atom != frag.atoms.len() {
                return Err(bad(format!("atom {atom}, expected {}", frag.atoms.len())));
            }
            let stem: i16 = parse(cols[9], "stem").map_err(bad)?;
            frag.atoms.push(FragmentAtom {
                atom: Atom {
                    atomic_num: parse(cols[2], "atomic_num").map_err(bad)?,
                    formal_charge: parse(cols[3], "formal_charge").map_err(bad)?,
                    aromatic: parse::<u8>(cols[4], "aromatic").map_err(bad)? == 1,
                    hybridization: Hybridization::from_name(cols[5])
                        .ok_or_else(|| bad(format!("unknown hybridization {:?}", cols[5])))?,
                    total_hs: parse(cols[6], "total_hs").map_err(bad)?,
                    explicit_hs: parse(cols[7], "explicit_hs").map_err(bad)?,
                    degree: parse(cols[8], "degree").map_err(bad)?,
                },
                stem: u8::try_from(stem).ok(),
            });
        }
        for (line, cols) in rows(bonds, "bonds.tsv", BONDS_HEADER, 4)? {
            let bad = table_error("bonds.tsv", line);
            let f: usize = parse(cols[0], "fragment").map_err(bad)?;
            let frag = frags
                .get_mut(f)
                .ok_or_else(|| bad(format!("unknown fragment {f}")))?;
            frag.bonds.push(FragmentBond {
                begin: parse(cols[1], "begin").map_err(bad)?,
                end: parse(cols[2], "end").map_err(bad)?,
                kind: BondType::from_name(cols[3])
                    .ok_or_else(|| bad(format!("unknown bond type {:?}", cols[3])))?,
            });
        }
        for (i, frag) in frags.iter().enumerate() {
            let bad = |reason: String| EnvError::BadLibrary {
                table: "atoms.tsv",
                line: 0,
                reason: format!("fragment {i}: {reason}"),
            };
            if frag.stems.is_empty() || frag.stems.len() > super::MAX_STEMS {
                return Err(bad(format!("{} stems", frag.stems.len())));
            }
            for (k, &atom) in frag.stems.iter().enumerate() {
                match frag.atoms.get(usize::from(atom)) {
                    Some(a) if a.stem == Some(k as u8) => {}
                    _ => return Err(bad(format!("stem {k} (atom {atom}) is not marked"))),
                }
            }
        }
        Ok(FragmentLibrary { fragments: frags })
    }

    pub fn len(&self) -> usize {
        self.fragments.len()
    }

    pub fn is_empty(&self) -> bool {
        self.fragments.is_empty()
    }

    pub fn get(&self, index: usize) -> Option<&Fragment> {
        self.fragments.get(index)
    }

    pub fn fragments(&self) -> &[Fragment] {
        &self.fragments
    }

    /// Number of stems of fragment `index` (which must exist).
    pub fn num_stems(&self, index: usize) -> usize {
        self.fragments[index].stems.len()
    }

    /// The fragment SMILES in index order.
    pub fn smiles(&self) -> impl Iterator<Item = &str> {
        self.fragments.iter().map(|f| f.smiles.as_str())
    }
}

/// The fragments of a fragments.tsv text (index, SMILES, stems), without atoms and bonds.
fn parse_fragment_list(text: &str) -> Result<Vec<Fragment>, EnvError> {
    let mut frags = Vec::new();
    for (line, cols) in rows(text, "fragments.tsv", "index\tsmiles\tstems", 3)? {
        let bad = table_error("fragments.tsv", line);
        let index: usize = parse(cols[0], "index").map_err(bad)?;
        if index != frags.len() {
            return Err(bad(format!("index {index}, expected {}", frags.len())));
        }
        let stems = cols[2]
            .split(',')
            .map(|s| parse::<u8>(s, "stem"))
            .collect::<Result<Vec<_>, _>>()
            .map_err(bad)?;
        frags.push(Fragment {
            smiles: cols[1].to_owned(),
            stems,
            atoms: Vec::new(),
            bonds: Vec::new(),
        });
    }
    Ok(frags)
}

/// The embedded fragments.tsv (index, SMILES, stems) of the Bengio et al. library.
pub const BENGIO2021_FRAGMENTS: &str = FRAGMENTS_TSV;

/// Recomputes atoms.tsv and bonds.tsv from a fragments.tsv text with RDKit.
pub fn derive_tables(fragments_tsv: &str) -> Result<(String, String), EnvError> {
    let mut atoms = format!("{ATOMS_HEADER}\n");
    let mut bonds = format!("{BONDS_HEADER}\n");
    for (f, frag) in parse_fragment_list(fragments_tsv)?.iter().enumerate() {
        let mol = Molecule::from_smiles(&frag.smiles)?;
        for (i, a) in mol.atoms().iter().enumerate() {
            let stem = frag
                .stems
                .iter()
                .position(|&s| usize::from(s) == i)
                .map_or(-1, |k| k as i64);
            writeln!(
                atoms,
                "{f}\t{i}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{stem}",
                a.atomic_num,
                a.formal_charge,
                u8::from(a.aromatic),
                a.hybridization.name(),
                a.total_hs,
                a.explicit_hs,
                a.degree
            )
            .expect("writing to a String cannot fail");
        }
        for b in mol.bonds() {
            writeln!(bonds, "{f}\t{}\t{}\t{}", b.begin, b.end, b.kind.name())
                .expect("writing to a String cannot fail");
        }
    }
    Ok((atoms, bonds))
}

/// A constructor of the error for one line of a table.
fn table_error(table: &'static str, line: usize) -> impl Fn(String) -> EnvError + Copy {
    move |reason| EnvError::BadLibrary {
        table,
        line,
        reason,
    }
}

/// The data rows of a table, skipping `#` comments and checking the header and column count.
fn rows<'a>(
    text: &'a str,
    table: &'static str,
    header: &str,
    columns: usize,
) -> Result<Vec<(usize, Vec<&'a str>)>, EnvError> {
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l))
        .filter(|(_, l)| !l.starts_with('#') && !l.trim().is_empty());
    match lines.next() {
        Some((_, h)) if h == header => {}
        other => {
            return Err(EnvError::BadLibrary {
                table,
                line: other.map_or(0, |(i, _)| i),
                reason: format!("expected the header {header:?}"),
            })
        }
    }
    lines
        .map(|(line, l)| {
            let cols: Vec<&str> = l.split('\t').collect();
            if cols.len() == columns {
                Ok((line, cols))
            } else {
                Err(EnvError::BadLibrary {
                    table,
                    line,
                    reason: format!("{} columns, expected {columns}", cols.len()),
                })
            }
        })
        .collect()
}

fn parse<T: std::str::FromStr>(text: &str, what: &str) -> Result<T, String> {
    text.trim()
        .parse()
        .map_err(|_| format!("{what} {text:?} is not a valid number"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derived_tables_match_rdkit() {
        let (atoms, bonds) = derive_tables(FRAGMENTS_TSV).unwrap();
        assert_eq!(
            atoms, ATOMS_TSV,
            "data/fragments/atoms.tsv differs from RDKit's perception"
        );
        assert_eq!(
            bonds, BONDS_TSV,
            "data/fragments/bonds.tsv differs from RDKit's perception"
        );
    }

    #[test]
    fn library_matches_the_spec_counts() {
        let lib = FragmentLibrary::bengio2021();
        assert_eq!(lib.len(), super::super::NUM_FRAGMENTS);
        let stems: usize = lib.fragments().iter().map(Fragment::num_stems).sum();
        assert_eq!(stems, 127);
        assert_eq!(lib.num_stems(7), 6);
        assert_eq!(lib.num_stems(65), 6);
        // Spot checks from the spec's table: heavy atoms and explicit H on stems.
        assert_eq!(lib.get(58).unwrap().num_atoms(), 16);
        assert_eq!(lib.get(58).unwrap().stems, vec![8, 4, 7]);
        let f14 = lib.get(14).unwrap();
        assert_eq!(f14.atoms[5].atom.explicit_hs, 2);
        assert_eq!(f14.atoms[5].atom.formal_charge, 1);
        assert!(lib.get(65).unwrap().atoms.iter().all(|a| a.atom.aromatic));
    }

    #[test]
    fn bad_tables_are_reported_with_their_line() {
        let err =
            FragmentLibrary::from_tables("index\tsmiles\tstems\n0\tC\tx\n", "", "").unwrap_err();
        assert!(err.to_string().contains("line 2"), "{err}");
        let err = FragmentLibrary::from_tables("nope\n", "", "").unwrap_err();
        assert!(err.to_string().contains("header"), "{err}");
    }
}
