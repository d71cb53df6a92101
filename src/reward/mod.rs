//! Rewards: the one place a molecule gets its score. The objective (`objective`: components, each
//! with a transform, combined into the flat reward), its built-in components (`component`) and
//! transforms (`transform`), the sEH proxy (`proxy/`), the reward chain from a flat reward to the
//! log-reward the training objectives learn from (`chain`), external scorers (`external`: a
//! process, `command`, or an endpoint, `http`, both speaking `protocol`) and the cache of their
//! verdicts (`cache`), and batch scoring (`scoring`): SMILES or molecules built from fragment trees
//! in, canonical SMILES, component values and rewards out.

mod cache;
mod chain;
mod command;
mod component;
mod external;
mod http;
mod objective;
mod pareto;
mod protocol;
mod proxy;
mod scoring;
mod transform;

pub use cache::{OracleCounts, ScoreCache, ScoreStore, Verdict};
pub use chain::{flat_reward, log_reward, ILLEGAL_LOG_REWARD, MAX_FLAT_REWARD, MIN_FLAT_REWARD};
pub use command::{CommandScorer, CommandSettings};
pub use component::{ComponentConfig, ComponentKind, FingerprintKind};
pub use external::{External, ExternalScorer, Verdicts};
pub use http::{HttpScorer, HttpSettings};
pub use objective::{
    Combine, ComponentValue, ComponentValues, Objective, ObjectiveConfig, ObjectiveError,
    PreparedMolecule, Preparer,
};
pub use pareto::{hypervolume, pareto_front};
pub use protocol::ScorerError;
pub use proxy::{
    default_cache_path, install_weights, locate_weights, read_array_list, read_weights, NpArray,
    ProxyError, ProxyGraph, ProxySource, SehProxy, ATOM_FEATURES, BOND_CLASSES, CONVERSION_SHA256,
    NO_BOND, ORIGINAL_SHA256, ORIGINAL_URL, PARAMETERS,
};
pub use scoring::{
    combine, map_parallel, prepare_input, proxy_pass, score_prepared, score_smiles, smiles_of_line,
    InputBounds, InputLine, Prepared, Proxied, Scored, DEFAULT_BATCH,
};
pub use transform::Transform;
