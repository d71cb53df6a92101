//! Each distinct state of a batch through the policy network once.
//!
//! Every trajectory starts at s0, and a peaked policy keeps revisiting its favourite states: in the
//! first batch of a fresh network a quarter of TB's states are repeats, and up to two thirds under
//! the decoupled temperature. A graph's outputs depend on that graph alone (graph LayerNorm and
//! attention stay within it; its conditioning row is part of the key), so computing each distinct
//! state once and repeating its output rows is the same function, and the backward of the
//! repetition sums the copies' gradients as the pass over every copy would.

use std::collections::HashMap;

use tch::Tensor;

use super::{GraphTransformerGfn, PolicyOutput};
use crate::env::{PolicyBatch, State, COND_DIM};

impl GraphTransformerGfn {
    /// The logits of `batch`, the batch of `states`, running the network on its distinct states only.
    pub fn forward_distinct(&self, states: &[State], batch: &PolicyBatch) -> PolicyOutput {
        assert_eq!(states.len(), batch.num_graphs, "one state per graph");
        let mut first_of: HashMap<(&State, Vec<u32>), usize> = HashMap::new();
        let mut distinct = Vec::new();
        let copy_of: Vec<usize> = states
            .iter()
            .enumerate()
            .map(|(b, s)| {
                let cond = batch.cond[b * COND_DIM..(b + 1) * COND_DIM]
                    .iter()
                    .map(|c| c.to_bits())
                    .collect();
                *first_of.entry((s, cond)).or_insert_with(|| {
                    distinct.push(b);
                    distinct.len() - 1
                })
            })
            .collect();
        if distinct.len() == states.len() {
            return self.forward(batch);
        }
        let once = batch.select(&distinct);
        let out = self.forward(&once);
        let rows = |offsets: &[usize]| -> Vec<i64> {
            copy_of
                .iter()
                .flat_map(|&u| (offsets[u] as i64)..(offsets[u + 1] as i64))
                .collect()
        };
        let index = |v: &[i64]| Tensor::from_slice(v).to_device(out.stop.device());
        let graphs = index(&copy_of.iter().map(|&u| u as i64).collect::<Vec<_>>());
        let (nodes, edges) = (
            index(&rows(&once.node_offsets)),
            index(&rows(&once.edge_offsets)),
        );
        PolicyOutput {
            stop: out.stop.index_select(0, &graphs),
            add_node: out.add_node.index_select(0, &nodes),
            set_edge_attr: out.set_edge_attr.index_select(0, &edges),
            log_z: out.log_z.index_select(0, &graphs),
            graph_out: out.graph_out.index_select(0, &graphs),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{random_trajectory, FragmentMdp};
    use crate::test_support::gradient_check::{
        assert_same_gradients, random_functional, take_gradients,
    };
    use rand::SeedableRng;
    use tch::{nn, Device};

    /// The same outputs and parameter gradients as the pass over every copy, on a batch whose
    /// states repeat (s0 once per trajectory, some trajectories twice). In float64, so that the
    /// summation order of the copies' gradients does not matter.
    #[test]
    fn repeats_share_one_pass_with_the_same_outputs_and_gradients() {
        tch::manual_seed(2);
        let mut vs = nn::VarStore::new(Device::Cpu);
        let net = GraphTransformerGfn::new(&vs.root());
        vs.double();
        let mdp = FragmentMdp::bengio2021();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let trajectories: Vec<_> = (0..5).map(|_| random_trajectory(&mdp, &mut rng)).collect();
        let states: Vec<State> = trajectories
            .iter()
            .chain(&trajectories[1..3])
            .flat_map(|t| t.states.iter().cloned())
            .collect();
        let batch = PolicyBatch::new(&mdp, &states);
        let outputs = |out: &PolicyOutput| {
            [
                &out.stop,
                &out.add_node,
                &out.set_edge_attr,
                &out.log_z,
                &out.graph_out,
            ]
            .map(|t| t.shallow_clone())
        };
        let gradients = |out: &PolicyOutput| {
            random_functional(&outputs(out).each_ref(), 9).backward();
            take_gradients(&vs)
        };
        let every = net.forward(&batch);
        let once = net.forward_distinct(&states, &batch);
        for (a, b) in outputs(&once).iter().zip(outputs(&every).iter()) {
            assert_eq!(a.size(), b.size());
            let scale = b.abs().max().double_value(&[]).max(1.0);
            assert!((a - b).abs().max().double_value(&[]) < 1e-12 * scale);
        }
        assert_same_gradients(&gradients(&once), &gradients(&every));
    }
}
