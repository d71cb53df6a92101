//! PolicyBatch: states encoded as the policy network's node, edge and mask arrays (policy-network.md §1).

use super::{FragmentMdp, State, MAX_STEMS, NUM_FRAGMENTS};

/// Node feature width: one-hot fragment (72) plus the empty-tree dummy slot.
pub const NODE_FEATURES: usize = NUM_FRAGMENTS + 1;
/// Edge feature width: one-hot (stem + 1) of the source side, then of the target side (0 = unset).
pub const EDGE_FEATURES: usize = 2 * (MAX_STEMS + 1);
/// Conditioning width; all zeros for the paper's constant β (policy-network.md §1).
pub const COND_DIM: usize = 32;

/// Many states laid out for the policy network (policy-network.md §1), as flat row-major arrays.
///
/// Graph b's node rows are `node_offsets[b]..node_offsets[b + 1]` (one dummy row for an empty tree);
/// its undirected edges are `edge_offsets[b]..edge_offsets[b + 1]`, undirected edge i becoming directed
/// columns 2i (u→v) and 2i + 1 (v→u) of `edge_index`, whose node indices are global.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyBatch {
    pub num_graphs: usize,
    /// (N, 73) node features.
    pub x: Vec<f32>,
    /// (2, 2E) directed edges: sources in the first half, targets in the second.
    pub edge_index: Vec<i64>,
    /// (2E, 14) directed edge features.
    pub edge_attr: Vec<f32>,
    /// (2E,) the same features as one index, (source slot) · 7 + (target slot): a directed edge's
    /// attributes take only these 49 values, so its embedding can be computed once per class.
    pub edge_class: Vec<i64>,
    /// (N,) graph of each node row.
    pub batch: Vec<i64>,
    /// (B, 32) conditioning.
    pub cond: Vec<f32>,
    /// (B,) Stop mask.
    pub stop_mask: Vec<f32>,
    /// (N, 72) AddNode mask.
    pub add_node_mask: Vec<f32>,
    /// (E, 12) SetEdgeAttr mask.
    pub set_edge_attr_mask: Vec<f32>,
    /// (B,) |A(s)| of each state.
    pub num_actions: Vec<usize>,
    pub node_offsets: Vec<usize>,
    pub edge_offsets: Vec<usize>,
}

impl PolicyBatch {
    pub fn num_nodes(&self) -> usize {
        self.batch.len()
    }

    /// Number of undirected edges.
    pub fn num_edges(&self) -> usize {
        *self.edge_offsets.last().unwrap_or(&0)
    }

    pub fn new(mdp: &FragmentMdp, states: &[State]) -> Self {
        let mut node_offsets = vec![0];
        let mut edge_offsets = vec![0];
        for s in states {
            node_offsets.push(node_offsets.last().unwrap_or(&0) + s.num_nodes().max(1));
            edge_offsets.push(edge_offsets.last().unwrap_or(&0) + s.edges().len());
        }
        let n = *node_offsets.last().unwrap_or(&0);
        let e = *edge_offsets.last().unwrap_or(&0);
        let mut x = vec![0.0; n * NODE_FEATURES];
        let mut batch = vec![0; n];
        let mut sources = Vec::with_capacity(2 * e);
        let mut targets = Vec::with_capacity(2 * e);
        let mut edge_attr = vec![0.0; 2 * e * EDGE_FEATURES];
        let mut edge_class = vec![0; 2 * e];
        let mut stop_mask = Vec::with_capacity(states.len());
        let mut add_node_mask = Vec::with_capacity(n * NUM_FRAGMENTS);
        let mut set_edge_attr_mask = Vec::with_capacity(e * 2 * MAX_STEMS);
        let mut num_actions = Vec::with_capacity(states.len());
        let one_hot = |attach: Option<u8>| attach.map_or(0, |k| usize::from(k) + 1);
        for (b, s) in states.iter().enumerate() {
            let first = node_offsets[b];
            batch[first..node_offsets[b + 1]].fill(b as i64);
            if s.is_empty() {
                x[first * NODE_FEATURES + NUM_FRAGMENTS] = 1.0;
            }
            for (i, &f) in s.frags().iter().enumerate() {
                x[(first + i) * NODE_FEATURES + usize::from(f)] = 1.0;
            }
            for (i, edge) in s.edges().iter().enumerate() {
                let (u, v) = (
                    (first + usize::from(edge.u)) as i64,
                    (first + usize::from(edge.v)) as i64,
                );
                sources.extend([u, v]);
                targets.extend([v, u]);
                let col = 2 * (edge_offsets[b] + i);
                let (au, av) = (one_hot(edge.u_attach), one_hot(edge.v_attach));
                edge_attr[col * EDGE_FEATURES + au] = 1.0;
                edge_attr[col * EDGE_FEATURES + MAX_STEMS + 1 + av] = 1.0;
                edge_attr[(col + 1) * EDGE_FEATURES + av] = 1.0;
                edge_attr[(col + 1) * EDGE_FEATURES + MAX_STEMS + 1 + au] = 1.0;
                edge_class[col] = (au * (MAX_STEMS + 1) + av) as i64;
                edge_class[col + 1] = (av * (MAX_STEMS + 1) + au) as i64;
            }
            let masks = mdp.masks(s);
            stop_mask.push(f32::from(u8::from(masks.stop)));
            for row in &masks.add_node {
                add_node_mask.extend(row.iter().map(|&m| f32::from(u8::from(m))));
            }
            for row in &masks.set_edge_attr {
                set_edge_attr_mask.extend(row.iter().map(|&m| f32::from(u8::from(m))));
            }
            num_actions.push(masks.count());
        }
        sources.extend(targets);
        PolicyBatch {
            num_graphs: states.len(),
            x,
            edge_index: sources,
            edge_attr,
            edge_class,
            batch,
            cond: vec![0.0; states.len() * COND_DIM],
            stop_mask,
            add_node_mask,
            set_edge_attr_mask,
            num_actions,
            node_offsets,
            edge_offsets,
        }
    }

    /// The batch of graphs `graphs` of this one, in that order: what `new` gives for those states,
    /// without recomputing their features and masks.
    pub fn select(&self, graphs: &[usize]) -> PolicyBatch {
        let (nf, ef, cf) = (NODE_FEATURES, EDGE_FEATURES, COND_DIM);
        let (an, se) = (NUM_FRAGMENTS, 2 * MAX_STEMS);
        let e2 = self.edge_index.len() / 2;
        let (all_sources, all_targets) = self.edge_index.split_at(e2);
        let mut out = PolicyBatch {
            num_graphs: graphs.len(),
            x: Vec::new(),
            edge_index: Vec::new(),
            edge_attr: Vec::new(),
            edge_class: Vec::new(),
            batch: Vec::new(),
            cond: Vec::new(),
            stop_mask: Vec::new(),
            add_node_mask: Vec::new(),
            set_edge_attr_mask: Vec::new(),
            num_actions: Vec::new(),
            node_offsets: vec![0],
            edge_offsets: vec![0],
        };
        let mut targets = Vec::new();
        for (b, &g) in graphs.iter().enumerate() {
            let nodes = self.node_offsets[g]..self.node_offsets[g + 1];
            let edges = self.edge_offsets[g]..self.edge_offsets[g + 1];
            let directed = 2 * edges.start..2 * edges.end;
            let shift = out.batch.len() as i64 - nodes.start as i64;
            out.x
                .extend_from_slice(&self.x[nodes.start * nf..nodes.end * nf]);
            out.batch.extend(nodes.clone().map(|_| b as i64));
            out.add_node_mask
                .extend_from_slice(&self.add_node_mask[nodes.start * an..nodes.end * an]);
            out.edge_index
                .extend(all_sources[directed.clone()].iter().map(|&u| u + shift));
            targets.extend(all_targets[directed.clone()].iter().map(|&v| v + shift));
            out.edge_attr
                .extend_from_slice(&self.edge_attr[directed.start * ef..directed.end * ef]);
            out.edge_class
                .extend_from_slice(&self.edge_class[directed.clone()]);
            out.set_edge_attr_mask
                .extend_from_slice(&self.set_edge_attr_mask[edges.start * se..edges.end * se]);
            out.cond.extend_from_slice(&self.cond[g * cf..(g + 1) * cf]);
            out.stop_mask.push(self.stop_mask[g]);
            out.num_actions.push(self.num_actions[g]);
            out.node_offsets.push(out.batch.len());
            out.edge_offsets.push(out.edge_offsets[b] + edges.len());
        }
        out.edge_index.extend(targets);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::random_trajectory;
    use rand::SeedableRng;

    #[test]
    fn selected_graphs_are_the_batch_of_their_states() {
        let mdp = FragmentMdp::bengio2021();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let states: Vec<State> = (0..6)
            .flat_map(|_| random_trajectory(&mdp, &mut rng).states)
            .step_by(2)
            .collect();
        let batch = PolicyBatch::new(&mdp, &states);
        let picked = [5, 0, 5, states.len() - 1, 3, 1];
        let chosen: Vec<State> = picked.iter().map(|&g| states[g].clone()).collect();
        assert!(chosen.iter().any(|s| s.edges().len() > 1) && chosen[1].is_empty());
        assert_eq!(batch.select(&picked), PolicyBatch::new(&mdp, &chosen));
        let all: Vec<usize> = (0..states.len()).collect();
        assert_eq!(batch.select(&all), batch);
    }
}
