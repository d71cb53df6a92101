//! The augmented graph of a policy batch as the network's index tensors (policy-network.md §1):
//! the virtual node per graph, the edge classes attention works on, the dense layouts of the segment
//! softmaxes, and graph LayerNorm over them.

use tch::{Device, Kind, Tensor};

use super::scatter::{place_into, sum_into};
use crate::env::{PolicyBatch, MAX_STEMS};

/// Edge classes: the 7 × 7 (source slot, target slot) pairs of tree edges, then the virtual edges.
pub(super) const EDGE_CLASSES: i64 = ((MAX_STEMS + 1) * (MAX_STEMS + 1) + 1) as i64;
const VIRTUAL_CLASS: i64 = EDGE_CLASSES - 1;

/// The augmented graph of a batch as index tensors. Rows: real nodes 0..N, then the virtual nodes
/// N..N+B. Edges ("pairs", self-loops apart): the tree's directed edges, real → virtual, virtual → real;
/// each row also has a self-loop. Each graph's rows also have a slot in a dense (B, S) layout,
/// virtual node last, S = the largest graph's row count.
pub(super) struct Graph {
    pub(super) num_nodes: i64,
    pub(super) num_graphs: i64,
    pub(super) slots: i64,
    pub(super) batch: Tensor,
    pub(super) aug_batch: Tensor,
    /// Each row's dense slot b · S + i.
    pub(super) slot: Tensor,
    /// Per pair j → k: j, k, the class, k · EDGE_CLASSES + class, and (slot_k) · S + i_j.
    pub(super) src: Tensor,
    pub(super) dst: Tensor,
    pub(super) class: Tensor,
    pub(super) dst_class: Tensor,
    pub(super) pair: Tensor,
    /// Per row k: (slot_k) · S + i_k, the self-loop's position in the dense pair layout; and `pair`
    /// followed by `loop_pair`.
    pub(super) loop_pair: Tensor,
    pub(super) pair_and_loop: Tensor,
    /// Per row, the class histogram of its in-edges over their count: the self-loop's mixture.
    pub(super) loop_mix: Tensor,
    /// 1e-7 · (in-degree + 1) per row: GENConv's ε on every message, self-loop included.
    pub(super) message_eps: Tensor,
    /// Each pair's slot in a dense (rows × max in-degree) layout, and that width.
    pub(super) in_slot: Tensor,
    pub(super) max_in: i64,
    /// 1 / (number of real nodes) per graph, (B, 1); 1 / (nodes · D) of each augmented graph, (B, 1).
    pub(super) inv_graph_size: Tensor,
    pub(super) inv_ln_count: Tensor,
    /// Both ends of each undirected edge row.
    pub(super) edge_u: Tensor,
    pub(super) edge_v: Tensor,
}

impl Graph {
    pub(super) fn new(batch: &PolicyBatch, num_emb: i64, (kind, dev): (Kind, Device)) -> Self {
        let n = batch.num_nodes();
        let b = batch.num_graphs;
        let rows = n + b;
        let e2 = batch.edge_index.len() / 2;
        let (tree_src, tree_dst) = batch.edge_index.split_at(e2);
        let virtual_of = |i: usize| (n as i64) + batch.batch[i];
        let mut src: Vec<i64> = tree_src.to_vec();
        let mut dst: Vec<i64> = tree_dst.to_vec();
        src.extend((0..n as i64).chain((0..n).map(virtual_of)));
        dst.extend((0..n).map(virtual_of).chain(0..n as i64));
        let mut class = batch.edge_class.clone();
        class.resize(src.len(), VIRTUAL_CLASS);

        let mut graph_size = vec![0i64; b];
        let mut slot = Vec::with_capacity(rows);
        for (i, &gi) in batch.batch.iter().enumerate() {
            slot.push((gi, (i - batch.node_offsets[gi as usize]) as i64));
            graph_size[gi as usize] += 1;
        }
        slot.extend((0..b as i64).map(|gi| (gi, graph_size[gi as usize])));
        let s = graph_size.iter().max().copied().unwrap_or(0) + 1;
        let flat_slot: Vec<i64> = slot.iter().map(|&(gi, i)| gi * s + i).collect();

        let mut in_degree = vec![0usize; rows];
        // Constants in float64, then in the network's precision.
        let mut histogram = vec![0f64; rows * EDGE_CLASSES as usize];
        let mut in_slot = Vec::with_capacity(dst.len());
        for (&t, &cl) in dst.iter().zip(&class) {
            in_slot.push(in_degree[t as usize]);
            in_degree[t as usize] += 1;
            histogram[t as usize * EDGE_CLASSES as usize + cl as usize] += 1.0;
        }
        for (k, row) in histogram.chunks_mut(EDGE_CLASSES as usize).enumerate() {
            let count = in_degree[k].max(1) as f64;
            row.iter_mut().for_each(|w| *w /= count);
        }
        let max_in = in_degree.iter().max().copied().unwrap_or(0).max(1) as i64;
        let in_slot: Vec<i64> = dst
            .iter()
            .zip(&in_slot)
            .map(|(&t, &p)| t * max_in + p as i64)
            .collect();
        let pair: Vec<i64> = src
            .iter()
            .zip(&dst)
            .map(|(&j, &k)| flat_slot[k as usize] * s + slot[j as usize].1)
            .collect();
        let loop_pair: Vec<i64> = (0..rows).map(|k| flat_slot[k] * s + slot[k].1).collect();
        let dst_class: Vec<i64> = dst
            .iter()
            .zip(&class)
            .map(|(&k, &cl)| k * EDGE_CLASSES + cl)
            .collect();
        let message_eps: Vec<f64> = in_degree.iter().map(|&d| 1e-7 * (d + 1) as f64).collect();

        let mut aug_batch = batch.batch.clone();
        aug_batch.extend(0..b as i64);
        let inv_graph_size: Vec<f64> = graph_size.iter().map(|&s| 1.0 / s as f64).collect();
        let inv_ln_count: Vec<f64> = graph_size
            .iter()
            .map(|&s| 1.0 / ((s + 1) as f64 * num_emb as f64))
            .collect();
        let edge_u: Vec<i64> = tree_src.iter().step_by(2).copied().collect();
        let edge_v: Vec<i64> = tree_dst.iter().step_by(2).copied().collect();
        let t = |v: &[i64]| Tensor::from_slice(v).to_device(dev);
        let f = |v: &[f64]| {
            Tensor::from_slice(v)
                .to_device(dev)
                .to_kind(kind)
                .view([-1, 1])
        };
        Graph {
            num_nodes: n as i64,
            num_graphs: b as i64,
            slots: s,
            batch: t(&batch.batch),
            aug_batch: t(&aug_batch),
            slot: t(&flat_slot),
            src: t(&src),
            dst: t(&dst),
            class: t(&class),
            dst_class: t(&dst_class),
            pair: t(&pair),
            loop_pair: t(&loop_pair),
            pair_and_loop: t(&[pair.as_slice(), loop_pair.as_slice()].concat()),
            loop_mix: Tensor::from_slice(&histogram)
                .to_device(dev)
                .to_kind(kind)
                .view([rows as i64, EDGE_CLASSES]),
            message_eps: f(&message_eps),
            in_slot: t(&in_slot),
            max_in,
            inv_graph_size: f(&inv_graph_size),
            inv_ln_count: f(&inv_ln_count),
            edge_u: t(&edge_u),
            edge_v: t(&edge_v),
        }
    }

    /// Graph LayerNorm without affine parameters: per graph (real and virtual nodes, all features),
    /// (o − μ) / √(σ² + 1e-5) with the biased variance.
    pub(super) fn layer_norm(&self, o: &Tensor) -> Tensor {
        let b = self.num_graphs;
        let per_graph = |t: &Tensor| {
            sum_into(
                &[b, 1],
                0,
                &self.aug_batch,
                &t.sum_dim_intlist(-1, true, t.kind()),
            ) * &self.inv_ln_count
        };
        let centred = o - per_graph(o).index_select(0, &self.aug_batch);
        let var = per_graph(&(&centred * &centred));
        centred / (var + 1e-5).sqrt().index_select(0, &self.aug_batch)
    }

    /// Softmax over the incoming edges of each row, self-loop included: pair scores (H, P) and loop
    /// scores (H, rows) in, their weights out.
    pub(super) fn segment_softmax(&self, pairs: &Tensor, loops: &Tensor) -> (Tensor, Tensor) {
        let rows = self.num_nodes + self.num_graphs;
        let heads = pairs.size()[0];
        let dense = place_into(
            f64::NEG_INFINITY,
            &[heads, rows * self.max_in],
            1,
            &self.in_slot,
            pairs,
        )
        .view([heads, rows, self.max_in]);
        let weights = Tensor::cat(&[loops.unsqueeze(2), dense], 2).softmax(2, pairs.kind());
        let pair_weights = weights
            .narrow(2, 1, self.max_in)
            .reshape([heads, rows * self.max_in])
            .index_select(1, &self.in_slot);
        (pair_weights, weights.select(2, 0))
    }
}
