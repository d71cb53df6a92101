//! ChemError: why a molecule could not be made (a SMILES that is not one whole molecule, RDKit's refusals).

use thiserror::Error;

/// Why a molecule could not be made.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum ChemError {
    #[error("empty SMILES")]
    EmptySmiles,
    #[error(
        "SMILES of {chars} characters: at most {max} are taken (the limit on input molecules; \
         see `--max-smiles-chars`)"
    )]
    TooLong { chars: usize, max: usize },
    #[error(
        "molecule of {atoms} heavy atoms: at most {max} are taken (the limit on input molecules; \
         see `--max-heavy-atoms`)"
    )]
    TooManyAtoms { atoms: usize, max: usize },
    #[error(
        "invalid SMILES {smiles:?}: {found} at character {position} is not part of a SMILES \
         (a SMILES is printable ASCII without spaces); give one whole SMILES"
    )]
    NotOneSmiles {
        smiles: String,
        /// 1-based, in characters.
        position: usize,
        found: String,
    },
    #[error("invalid SMILES {smiles:?}: the syntax does not parse")]
    SmilesSyntax { smiles: String },
    #[error("invalid SMILES {smiles:?}: {reason}")]
    Sanitization { smiles: String, reason: String },
    #[error("the SA score's fragment table {path}: {reason}")]
    SaScores {
        path: std::path::PathBuf,
        reason: String,
    },
    #[error("invalid SMARTS {smarts:?}: {reason}")]
    Smarts { smarts: String, reason: String },
    #[error("the assembled molecule does not sanitize: {reason}")]
    Assembly { reason: String },
    #[error("the canonical SMILES {smiles:?} of the assembled molecule does not parse back")]
    RoundTrip { smiles: String },
    #[error("fragment {index} ({smiles:?}) does not parse: {reason}")]
    Fragment {
        index: usize,
        smiles: String,
        reason: String,
    },
}
