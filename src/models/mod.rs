//! Models on tch (libtorch): the graph-transformer policy and what its losses need (the action
//! categorical, the training objectives). The reward models are in `crate::reward`.

mod action_categorical;
mod distinct_states;
mod graph;
mod graph_transformer;
mod precision;
pub(crate) mod scatter;

pub use action_categorical::{ActionCategorical, MASKED_LOGIT};
pub use graph_transformer::{
    GraphTransformerConfig, GraphTransformerGfn, PolicyOutput, LOG_Z_GROUP, NUM_EMB, NUM_HEADS,
    NUM_LAYERS,
};
pub use precision::{bucket, Precision};

#[cfg(test)]
mod tests {
    #[test]
    fn libtorch_runs() {
        let t = tch::Tensor::from_slice(&[1.0f32, 2.0, 3.0]);
        assert_eq!(t.sum(tch::Kind::Float).double_value(&[]), 6.0);
    }
}
