//! The fragment-tree MDP of Bengio et al. 2021 as the paper's reference implements it
//! (shared/spec/fragment-mdp.md): states are trees of fragments, actions are Stop, AddNode and
//! SetEdgeAttr, and |A(s)| — the number of legal actions — sets the decoupled temperature
//! τ_s = τ / max(1, ln |A(s)|).

mod action;
mod backward;
mod batch;
mod error;
mod fragments;
mod masks;
mod mdp;
mod molecule;
mod record;
mod state;
mod trajectory;

pub use action::{Action, ActionIndex, ActionType, Side};
pub use backward::num_parents;
pub use batch::{PolicyBatch, COND_DIM, EDGE_FEATURES, NODE_FEATURES};
pub use error::{EnvError, IllegalAction};
pub use fragments::{
    derive_tables, Fragment, FragmentAtom, FragmentBond, FragmentLibrary, BENGIO2021_FRAGMENTS,
};
pub use masks::{decoupled_temperature, temperature_divisor, temperature_factor_f32, Masks};
pub use mdp::FragmentMdp;
pub use molecule::MoleculeBuilder;
pub use record::{ActionRecord, EdgeRecord, TreeRecord};
pub use state::{Edge, State};
pub use trajectory::{random_trajectory, Trajectory};

/// Number of fragments in the library (the AddNode columns).
pub const NUM_FRAGMENTS: usize = 72;
/// Maximum number of attachment points (stems) of any fragment; SetEdgeAttr has 2 · MAX_STEMS columns.
pub const MAX_STEMS: usize = 6;
/// Maximum number of fragments in a molecule.
pub const MAX_FRAGS: usize = 9;
