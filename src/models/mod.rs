//! Models on tch (libtorch): the graph-transformer policy and what its losses need (the action
//! categorical, the training objectives), the sEH proxy (`proxy/`) and the reward chain that turns
//! its output into a log-reward (`reward`).

mod action_categorical;
mod distinct_states;
mod graph;
mod graph_transformer;
mod precision;
mod proxy;
mod reward;
pub(crate) mod scatter;

pub use action_categorical::{ActionCategorical, MASKED_LOGIT};
pub use graph_transformer::{
    GraphTransformerConfig, GraphTransformerGfn, PolicyOutput, LOG_Z_GROUP, NUM_EMB, NUM_HEADS,
    NUM_LAYERS,
};
pub use precision::{bucket, Precision};
pub use proxy::{
    default_cache_path, install_weights, locate_weights, read_array_list, read_weights, NpArray,
    ProxyError, ProxyGraph, ProxySource, SehProxy, ATOM_FEATURES, BOND_CLASSES, CONVERSION_SHA256,
    NO_BOND, ORIGINAL_SHA256, ORIGINAL_URL, PARAMETERS,
};
pub use reward::{flat_reward, log_reward, ILLEGAL_LOG_REWARD, MAX_FLAT_REWARD};

#[cfg(test)]
mod tests {
    #[test]
    fn libtorch_runs() {
        let t = tch::Tensor::from_slice(&[1.0f32, 2.0, 3.0]);
        assert_eq!(t.sum(tch::Kind::Float).double_value(&[]), 6.0);
    }
}
