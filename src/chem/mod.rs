//! Chemistry over RDKit: parsing and sanitising SMILES, canonical SMILES, per-atom perception, RDKit and
//! Morgan fingerprints, Tanimoto similarity, descriptors, QED, SA score, SMARTS matching, SVG depiction, and assembling
//! molecules from fragments.
//!
//! This module is the only place that talks to RDKit. Parsing, canonical SMILES and the RDKit fingerprint go
//! through `rdkit-sys`; everything it lacks goes through the project's own small cxx bridge (`ffi.rs`,
//! `cpp/bridge.cc`) over the same system RDKit (Debian's `librdkit-dev` 2022.09).
//!
//! RDKit molecules are not thread-safe to share (even `MolToSmiles` writes properties on the molecule),
//! so [`Molecule`] and [`FragmentTemplates`] are neither `Send` nor `Sync`: parallel code builds its own
//! per thread and sends plain results (strings, fingerprints, atom tables) across threads.

mod descriptors;
mod error;
mod ffi;
mod fingerprint;
mod limits;
mod molecule;
mod qed;
mod sa_score;
mod templates;

pub use descriptors::{Descriptor, SmartsPattern};
pub use error::ChemError;
pub use fingerprint::{mean_pairwise_tanimoto, tanimoto, Fingerprint};
pub use limits::SmilesLimits;
pub use molecule::{Atom, Bond, BondType, Hybridization, Molecule};
pub use qed::qed_properties;
pub use sa_score::{SaScorer, DEBIAN_SA_SCORES};
pub use templates::FragmentTemplates;

/// RDKit logs parse and sanitisation failures to stderr; fragflow reports them as typed errors instead.
fn silence_rdkit() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(ffi::bridge::disable_rdkit_logging);
}
