//! EnvError and IllegalAction: why a tree or an action is not one of the MDP's.

use thiserror::Error;

use super::Action;
use crate::chem::ChemError;

/// Why an action cannot be taken in a state.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
#[error("illegal action {action:?}: {reason}")]
pub struct IllegalAction {
    pub action: Action,
    pub reason: String,
}

/// Errors of the fragment environment: bad trees, illegal actions, molecules that do not sanitize.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum EnvError {
    #[error(transparent)]
    Illegal(#[from] IllegalAction),
    #[error("unknown fragment index {index} (the library has {len} fragments)")]
    UnknownFragment { index: usize, len: usize },
    #[error("fragment {fragment} has {stems} stems, so stem {stem} does not exist")]
    NoSuchStem {
        fragment: usize,
        stem: usize,
        stems: usize,
    },
    #[error("edge ({a}, {b}) refers to node {node}, but the tree has {num_nodes} nodes")]
    NoSuchNode {
        a: usize,
        b: usize,
        node: usize,
        num_nodes: usize,
    },
    #[error("not a tree: {0}")]
    NotATree(String),
    #[error("node {node} uses stem {stem} on two edges")]
    StemUsedTwice { node: usize, stem: usize },
    #[error("edge ({a}, {b}): {field} is {given}, but stem {stem} of fragment {fragment} is atom {atom}")]
    AtomMismatch {
        a: usize,
        b: usize,
        field: &'static str,
        given: usize,
        stem: usize,
        fragment: usize,
        atom: usize,
    },
    #[error("the tree has {num_nodes} fragments, more than the maximum of {max}")]
    TooManyFragments { num_nodes: usize, max: usize },
    #[error("the maximum number of fragments must be 1 to {max}, got {given}")]
    BadMaxFrags { given: usize, max: usize },
    #[error(
        "a fragment subset must list distinct fragments of the library's {len}, got {given:?}"
    )]
    BadFragmentSubset { given: Vec<usize>, len: usize },
    #[error("fragment {index} is not in this MDP's fragment subset")]
    FragmentOutsideSubset { index: usize },
    #[error("invalid action record {record}: {reason}")]
    BadActionRecord { record: String, reason: String },
    #[error("Stop is action {index} of {len}; it must be the last")]
    StopNotLast { index: usize, len: usize },
    #[error(
        "edge ({a}, {b}) has no stem set on node {node}'s side; a molecule needs every attachment"
    )]
    Incomplete { a: usize, b: usize, node: usize },
    #[error("the tree built by the actions differs from the given frags and edges")]
    ActionsDisagree,
    #[error("fragment table {table}, line {line}: {reason}")]
    BadLibrary {
        table: &'static str,
        line: usize,
        reason: String,
    },
    #[error(transparent)]
    Chem(#[from] ChemError),
}
