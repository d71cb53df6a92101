//! The policy / Q network of the paper's molecule experiment: GraphTransformerGFN
//! (policy-network.md §1-3) — embeddings, a virtual node per graph, 4 pre-LayerNorm layers of
//! GENConv + TransformerConv with FiLM conditioning, and the Stop / AddNode / SetEdgeAttr / logZ heads.
//!
//! Per layer ℓ, with graph LayerNorm GLN over all nodes and features of a graph:
//!   h = GLN(o);  a = W_g (h_k + Σ_{j→k} [ReLU(h_j + e_jk) + 1e-7]) + b_g
//!   t = TransformerConv([h, a]) (2 heads of 128, edge embedding added to keys and values, skip)
//!   o ← o + L(t) ⊙ scale + shift   with (scale, shift) = S(c) of the graph's conditioning embedding
//!   o ← o + FF(GLN(o))
//! Segment softmaxes run on a dense (nodes × largest in-degree) copy of the scores, which is exact and
//! avoids libtorch's beta segment reductions.

use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use crate::env::{PolicyBatch, COND_DIM, EDGE_FEATURES, MAX_STEMS, NODE_FEATURES, NUM_FRAGMENTS};

/// Embedding width D, layers, heads.
pub const NUM_EMB: i64 = 128;
pub const NUM_LAYERS: usize = 4;
pub const NUM_HEADS: i64 = 2;

/// The optimiser group of the logZ / V0 head (its own learning rate, no weight decay); the rest is 0.
pub const LOG_Z_GROUP: usize = 1;

/// LeakyReLU slope of every MLP.
const LRELU: f64 = 0.01;

/// MLP_k(a, h, o): k + 1 linear layers with LeakyReLU between them.
#[derive(Debug)]
struct Mlp {
    layers: Vec<nn::Linear>,
}

impl Mlp {
    fn new(p: nn::Path, dims: &[i64]) -> Self {
        let layers = dims
            .windows(2)
            .enumerate()
            .map(|(i, w)| nn::linear(&p / i.to_string(), w[0], w[1], Default::default()))
            .collect();
        Mlp { layers }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        let last = self.layers.len() - 1;
        self.layers
            .iter()
            .enumerate()
            .fold(x.shallow_clone(), |x, (i, l)| {
                let y = l.forward(&x);
                if i < last {
                    y.leaky_relu_with_slope(LRELU)
                } else {
                    y
                }
            })
    }
}

trait LeakyExt {
    fn leaky_relu_with_slope(&self, slope: f64) -> Tensor;
}

impl LeakyExt for Tensor {
    fn leaky_relu_with_slope(&self, slope: f64) -> Tensor {
        self.maximum(&(self * slope))
    }
}

/// One trunk layer.
#[derive(Debug)]
struct Layer {
    gen: nn::Linear,
    q: nn::Linear,
    k: nn::Linear,
    v: nn::Linear,
    edge: nn::Linear,
    skip: nn::Linear,
    out: nn::Linear,
    ff: Mlp,
    film: nn::Linear,
}

/// The outputs of the network for a batch of states (logits before masking).
#[derive(Debug)]
pub struct PolicyOutput {
    /// (B, 1) Stop logits.
    pub stop: Tensor,
    /// (N, 72) AddNode logits, one row per node (the dummy row of an empty tree included).
    pub add_node: Tensor,
    /// (E, 12) SetEdgeAttr logits, one row per undirected edge.
    pub set_edge_attr: Tensor,
    /// (B, 1) log Z for trajectory balance, V(s0) for SQL/PCL (from the conditioning only).
    pub log_z: Tensor,
    /// (B, 1) the unused graph_out head, kept for parameter parity with the reference.
    pub graph_out: Tensor,
}

/// GraphTransformerGFN with the paper's configuration (D = 128, 4 layers, 2 heads).
#[derive(Debug)]
pub struct GraphTransformerGfn {
    x_mlp: Mlp,
    e_mlp: Mlp,
    c_mlp: Mlp,
    layers: Vec<Layer>,
    stop: nn::Linear,
    add_node: nn::Linear,
    set_edge_attr: nn::Linear,
    graph_out: nn::Linear,
    log_z: Mlp,
    device: Device,
}

impl GraphTransformerGfn {
    /// Creates the network's variables under `p` (trunk and heads) and `p / "log_z"` (the logZ head,
    /// optimised as its own group).
    pub fn new(p: &nn::Path) -> Self {
        let d = NUM_EMB;
        let lin = |p: nn::Path, i: i64, o: i64| nn::linear(p, i, o, Default::default());
        let layers = (0..NUM_LAYERS)
            .map(|l| {
                let p = p / "layers" / l.to_string();
                let hc = NUM_HEADS * d;
                Layer {
                    gen: lin(&p / "gen", d, d),
                    q: lin(&p / "q", 2 * d, hc),
                    k: lin(&p / "k", 2 * d, hc),
                    v: lin(&p / "v", 2 * d, hc),
                    edge: nn::linear(
                        &p / "edge",
                        d,
                        hc,
                        nn::LinearConfig {
                            bias: false,
                            ..Default::default()
                        },
                    ),
                    skip: lin(&p / "skip", 2 * d, hc),
                    out: lin(&p / "out", hc, d),
                    ff: Mlp::new(&p / "ff", &[d, 4 * d, d]),
                    film: lin(&p / "film", d, 2 * d),
                }
            })
            .collect();
        GraphTransformerGfn {
            x_mlp: Mlp::new(p / "x_mlp", &[NODE_FEATURES as i64, d, d, d]),
            e_mlp: Mlp::new(p / "e_mlp", &[EDGE_FEATURES as i64, d, d, d]),
            c_mlp: Mlp::new(p / "c_mlp", &[COND_DIM as i64, d, d, d]),
            layers,
            stop: lin(p / "stop", 2 * d, 1),
            add_node: lin(p / "add_node", d, NUM_FRAGMENTS as i64),
            set_edge_attr: lin(p / "set_edge_attr", 2 * d, 2 * MAX_STEMS as i64),
            graph_out: lin(p / "graph_out", 2 * d, 1),
            log_z: Mlp::new(
                p.set_group(LOG_Z_GROUP) / "log_z",
                &[COND_DIM as i64, 2 * d, 2 * d, 1],
            ),
            device: p.device(),
        }
    }

    /// The logits of every state of the batch.
    pub fn forward(&self, batch: &PolicyBatch) -> PolicyOutput {
        let dev = self.device;
        let g = Graph::new(batch, dev);
        let (n, b, d) = (g.num_nodes, g.num_graphs, NUM_EMB);
        let x = Tensor::from_slice(&batch.x)
            .to_device(dev)
            .view([n, NODE_FEATURES as i64]);
        let cond = Tensor::from_slice(&batch.cond)
            .to_device(dev)
            .view([b, COND_DIM as i64]);
        let c = self.c_mlp.forward(&cond);
        let mut o = Tensor::cat(&[self.x_mlp.forward(&x), c.shallow_clone()], 0);
        let tree_edges = if g.num_tree_edges > 0 {
            let attr = Tensor::from_slice(&batch.edge_attr)
                .to_device(dev)
                .view([g.num_tree_edges, EDGE_FEATURES as i64]);
            self.e_mlp.forward(&attr)
        } else {
            Tensor::zeros([0, d], (Kind::Float, dev))
        };
        // The 2N virtual edges carry e_p = (1, 0, …, 0) in the embedded space; self-loops the mean of
        // their node's incoming edge features.
        let e_p = Tensor::zeros([2 * n, d], (Kind::Float, dev)).index_fill(
            1,
            &Tensor::from_slice(&[0i64]).to_device(dev),
            1.0,
        );
        let e_aug = Tensor::cat(&[tree_edges, e_p], 0);
        let loops = Tensor::zeros([n + b, d], (Kind::Float, dev)).index_add(0, &g.dst_aug, &e_aug)
            * &g.inv_in_degree_aug;
        let e = Tensor::cat(&[e_aug, loops], 0);
        let film_c = c.index_select(0, &g.aug_batch);
        for layer in &self.layers {
            let h = g.layer_norm(&o);
            let messages = (h.index_select(0, &g.src) + &e).relu() + 1e-7;
            let a = layer.gen.forward(
                &(&h + Tensor::zeros([n + b, d], (Kind::Float, dev))
                    .index_add(0, &g.dst, &messages)),
            );
            let z = Tensor::cat(&[h, a], 1);
            let t = self.attention(layer, &z, &e, &g);
            let l = layer.out.forward(&t);
            let s = layer.film.forward(&film_c);
            o = o + l * s.narrow(1, 0, d) + s.narrow(1, d, d);
            o = &o + layer.ff.forward(&g.layer_norm(&o));
        }
        let n_emb = o.narrow(0, 0, n);
        let node_mean = Tensor::zeros([b, d], (Kind::Float, dev)).index_add(0, &g.batch, &n_emb)
            * &g.inv_graph_size;
        let g_emb = Tensor::cat(&[node_mean, o.narrow(0, n, b)], 1);
        let edge_emb = Tensor::cat(
            &[
                n_emb.index_select(0, &g.edge_u),
                n_emb.index_select(0, &g.edge_v),
            ],
            1,
        );
        PolicyOutput {
            stop: self.stop.forward(&g_emb),
            add_node: self.add_node.forward(&n_emb),
            set_edge_attr: self.set_edge_attr.forward(&edge_emb),
            log_z: self.log_z.forward(&cond),
            graph_out: self.graph_out.forward(&g_emb),
        }
    }

    /// TransformerConv(2D → 2 × D, edge_dim D, concat, root weight): per head,
    /// α_jk = softmax_j ⟨q_k, key_j + ê_jk⟩ / √C, out_k = Σ_j α_jk (val_j + ê_jk), plus the skip W_s z_k + b_s.
    fn attention(&self, layer: &Layer, z: &Tensor, e: &Tensor, g: &Graph) -> Tensor {
        let (h, c) = (NUM_HEADS, NUM_EMB);
        let rows = z.size()[0];
        let q = layer.q.forward(z).view([rows, h, c]);
        let k = layer.k.forward(z).view([rows, h, c]);
        let v = layer.v.forward(z).view([rows, h, c]);
        let ee = layer.edge.forward(e).view([-1, h, c]);
        let key = k.index_select(0, &g.src) + &ee;
        let score = (q.index_select(0, &g.dst) * key).sum_dim_intlist(-1, false, Kind::Float)
            / (c as f64).sqrt();
        let alpha = g.segment_softmax(&score);
        let value = (v.index_select(0, &g.src) + ee) * alpha.unsqueeze(-1);
        let out =
            Tensor::zeros([rows, h, c], (Kind::Float, z.device())).index_add(0, &g.dst, &value);
        out.view([rows, h * c]) + layer.skip.forward(z)
    }
}

/// The augmented graph of a batch as index tensors: real nodes 0..N, virtual nodes N..N+B; edges: the
/// tree's directed edges, real → virtual, virtual → real, then one self-loop per node.
struct Graph {
    num_nodes: i64,
    num_graphs: i64,
    num_tree_edges: i64,
    batch: Tensor,
    aug_batch: Tensor,
    src: Tensor,
    dst: Tensor,
    /// Targets of the edges before the self-loops, and 1 / their count per node (for the loop mean).
    dst_aug: Tensor,
    inv_in_degree_aug: Tensor,
    /// Slot of each edge in a dense (nodes × max in-degree) layout, and that layout's width.
    slot: Tensor,
    max_in: i64,
    /// 1 / (number of real nodes) per graph, (B, 1); 1 / (nodes · D) of each augmented graph, (B, 1).
    inv_graph_size: Tensor,
    inv_ln_count: Tensor,
    /// Both ends of each undirected edge row.
    edge_u: Tensor,
    edge_v: Tensor,
}

impl Graph {
    fn new(batch: &PolicyBatch, dev: Device) -> Self {
        let n = batch.num_nodes();
        let b = batch.num_graphs;
        let e2 = batch.edge_index.len() / 2;
        let (tree_src, tree_dst) = batch.edge_index.split_at(e2);
        let mut src: Vec<i64> = tree_src.to_vec();
        let mut dst: Vec<i64> = tree_dst.to_vec();
        src.extend((0..n as i64).chain(batch.batch.iter().map(|&g| n as i64 + g)));
        dst.extend(batch.batch.iter().map(|&g| n as i64 + g).chain(0..n as i64));
        let dst_aug = dst.clone();
        let mut in_degree = vec![0f32; n + b];
        for &t in &dst_aug {
            in_degree[t as usize] += 1.0;
        }
        let inv_in_degree: Vec<f32> = in_degree.iter().map(|&c| 1.0 / c.max(1.0)).collect();
        src.extend(0..(n + b) as i64);
        dst.extend(0..(n + b) as i64);
        let mut filled = vec![0i64; n + b];
        let max_in = in_degree.iter().map(|&c| c as i64 + 1).max().unwrap_or(1);
        let slot: Vec<i64> = dst
            .iter()
            .map(|&t| {
                let s = t * max_in + filled[t as usize];
                filled[t as usize] += 1;
                s
            })
            .collect();
        let mut aug_batch = batch.batch.clone();
        aug_batch.extend(0..b as i64);
        let mut graph_size = vec![0f32; b];
        for &g in &batch.batch {
            graph_size[g as usize] += 1.0;
        }
        let inv_graph_size: Vec<f32> = graph_size.iter().map(|&s| 1.0 / s).collect();
        let inv_ln_count: Vec<f32> = graph_size
            .iter()
            .map(|&s| 1.0 / ((s + 1.0) * NUM_EMB as f32))
            .collect();
        let edge_u: Vec<i64> = tree_src.iter().step_by(2).copied().collect();
        let edge_v: Vec<i64> = tree_dst.iter().step_by(2).copied().collect();
        let t = |v: &[i64]| Tensor::from_slice(v).to_device(dev);
        let f = |v: &[f32]| Tensor::from_slice(v).to_device(dev).view([-1, 1]);
        Graph {
            num_nodes: n as i64,
            num_graphs: b as i64,
            num_tree_edges: e2 as i64,
            batch: t(&batch.batch),
            aug_batch: t(&aug_batch),
            src: t(&src),
            dst: t(&dst),
            dst_aug: t(&dst_aug),
            inv_in_degree_aug: f(&inv_in_degree),
            slot: t(&slot),
            max_in,
            inv_graph_size: f(&inv_graph_size),
            inv_ln_count: f(&inv_ln_count),
            edge_u: t(&edge_u),
            edge_v: t(&edge_v),
        }
    }

    /// Graph LayerNorm without affine parameters: per graph (real and virtual nodes, all features),
    /// (o − μ) / √(σ² + 1e-5) with the biased variance.
    fn layer_norm(&self, o: &Tensor) -> Tensor {
        let b = self.num_graphs;
        let per_graph = |t: &Tensor| {
            Tensor::zeros([b, 1], (Kind::Float, o.device())).index_add(
                0,
                &self.aug_batch,
                &t.sum_dim_intlist(-1, true, Kind::Float),
            ) * &self.inv_ln_count
        };
        let centred = o - per_graph(o).index_select(0, &self.aug_batch);
        let var = per_graph(&(&centred * &centred));
        centred / (var + 1e-5).sqrt().index_select(0, &self.aug_batch)
    }

    /// Softmax of per-edge scores (E, H) over the incoming edges of each target node.
    fn segment_softmax(&self, score: &Tensor) -> Tensor {
        let rows = (self.num_nodes + self.num_graphs) * self.max_in;
        let heads = score.size()[1];
        let dense = Tensor::full(
            [rows, heads],
            f64::NEG_INFINITY,
            (Kind::Float, score.device()),
        )
        .index_copy(0, &self.slot, score)
        .view([-1, self.max_in, heads])
        .softmax(1, Kind::Float)
        .view([rows, heads]);
        dense.index_select(0, &self.slot)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{random_trajectory, FragmentMdp, State};
    use rand::SeedableRng;

    fn count(vs: &nn::VarStore, prefix: &str) -> i64 {
        vs.variables()
            .iter()
            .filter(|(k, _)| k.starts_with(prefix))
            .map(|(_, t)| t.numel() as i64)
            .sum()
    }

    #[test]
    fn parameter_count_is_the_spec_s() {
        let vs = nn::VarStore::new(Device::Cpu);
        let _net = GraphTransformerGfn::new(&vs.root());
        assert_eq!(count(&vs, ""), 2_242_391);
        assert_eq!(count(&vs, "log_z"), 74_497);
    }

    fn states(n: usize) -> Vec<State> {
        let mdp = FragmentMdp::bengio2021();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut out = vec![State::empty()];
        while out.len() < n {
            let t = random_trajectory(&mdp, &mut rng);
            out.extend(t.states.into_iter().skip(1).step_by(3));
        }
        out.truncate(n);
        out
    }

    #[test]
    fn shapes_and_batch_independence() {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(Device::Cpu);
        let net = GraphTransformerGfn::new(&vs.root());
        let mdp = FragmentMdp::bengio2021();
        let s = states(12);
        let batch = PolicyBatch::new(&mdp, &s);
        let out = tch::no_grad(|| net.forward(&batch));
        assert_eq!(out.stop.size(), [12, 1]);
        assert_eq!(out.add_node.size(), [batch.num_nodes() as i64, 72]);
        assert_eq!(out.set_edge_attr.size(), [batch.num_edges() as i64, 12]);
        assert_eq!(out.log_z.size(), [12, 1]);
        // Each graph's outputs do not depend on the other graphs of the batch (up to float32 summation
        // order; a batching mistake shows as differences of order 1).
        for (i, state) in s.iter().enumerate() {
            let alone =
                tch::no_grad(|| net.forward(&PolicyBatch::new(&mdp, std::slice::from_ref(state))));
            let (n0, n1) = (
                batch.node_offsets[i] as i64,
                batch.node_offsets[i + 1] as i64,
            );
            let diff = (out.add_node.narrow(0, n0, n1 - n0) - &alone.add_node)
                .abs()
                .max()
                .double_value(&[]);
            assert!(diff < 1e-3, "graph {i}: {diff}");
            let diff = (out.stop.get(i as i64) - alone.stop.get(0))
                .abs()
                .max()
                .double_value(&[]);
            assert!(diff < 1e-3, "graph {i}: {diff}");
            let (e0, e1) = (
                batch.edge_offsets[i] as i64,
                batch.edge_offsets[i + 1] as i64,
            );
            if e1 > e0 {
                let diff = (out.set_edge_attr.narrow(0, e0, e1 - e0) - &alone.set_edge_attr)
                    .abs()
                    .max()
                    .double_value(&[]);
                assert!(diff < 1e-3, "graph {i}: {diff}");
            }
        }
    }
}
