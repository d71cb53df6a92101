//! The policy / Q network of the paper's molecule experiment: GraphTransformerGFN
//! (policy-network.md §1-3) — embeddings, a virtual node per graph, 4 pre-LayerNorm layers of
//! GENConv + TransformerConv with FiLM conditioning, and the Stop / AddNode / SetEdgeAttr / logZ heads.
//!
//! Per layer ℓ, with graph LayerNorm GLN over all nodes and features of a graph:
//!   h = GLN(o);  a = W_g (h_k + Σ_{j→k} [ReLU(h_j + e_jk) + 1e-7]) + b_g   (b_g optional)
//!   t = TransformerConv([h, a]) (2 heads of 128, edge embedding added to keys and values, skip)
//!   o ← o + L(t) ⊙ scale + shift   with (scale, shift) = S(c) of the graph's conditioning embedding
//!   o ← o + FF(GLN(o))
//! Segment softmaxes run on a dense (nodes × largest in-degree) copy of the scores, which is exact and
//! avoids libtorch's beta segment reductions. Attention works on each graph's nodes densely and on
//! edge classes instead of edges (see `attention`): the same function, without per-edge copies of
//! width H·C, which were most of the time of a training step.

use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use super::graph::{Graph, EDGE_CLASSES};
use super::precision::{Precision, Rows};
use super::scatter::{place_into, sum_into};
use crate::env::{PolicyBatch, COND_DIM, EDGE_FEATURES, MAX_STEMS, NODE_FEATURES, NUM_FRAGMENTS};

/// Embedding width D, layers, heads of the paper's network.
pub const NUM_EMB: i64 = 128;
pub const NUM_LAYERS: usize = 4;
pub const NUM_HEADS: i64 = 2;

/// The size of the network: the paper's by default; smaller ones train fast on small MDPs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GraphTransformerConfig {
    pub num_emb: i64,
    pub num_layers: usize,
    pub num_heads: i64,
    /// Whether GENConv's linear layer has its bias b_g. PyG 2.0.3 (the reference's pinned
    /// requirement, and the spec) builds it with one; PyG 2.3 (the release of the torch 1.13 its
    /// run instructions name) without (`GENConv(bias=False)`): the paper's code has run with both.
    pub genconv_bias: bool,
    /// The arithmetic of the trunk's matrix products (the heads are always float32).
    pub precision: Precision,
}

impl Default for GraphTransformerConfig {
    fn default() -> Self {
        GraphTransformerConfig {
            num_emb: NUM_EMB,
            num_layers: NUM_LAYERS,
            num_heads: NUM_HEADS,
            genconv_bias: true,
            precision: Precision::Fp32,
        }
    }
}

/// The optimiser group of the logZ / V0 head (its own learning rate, no weight decay); the rest is 0.
pub const LOG_Z_GROUP: usize = 1;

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
            .map(|(i, w)| linear_layer(&p / i.to_string(), w[0], w[1], true))
            .collect();
        Mlp { layers }
    }

    /// The MLP with its products in `precision`: in bf16 the input is converted once, the hidden
    /// activations stay bfloat16, and the output returns to float32.
    fn forward(&self, x: &Tensor, precision: Precision) -> Tensor {
        if precision == Precision::Bf16 {
            let last = self.layers.len() - 1;
            let rows = self
                .layers
                .iter()
                .enumerate()
                .fold(Rows::new(x), |x, (i, l)| {
                    let y = x.linear(l);
                    if i < last {
                        y.leaky_relu_()
                    } else {
                        y
                    }
                });
            return rows.to_float();
        }
        let last = self.layers.len() - 1;
        self.layers
            .iter()
            .enumerate()
            .fold(x.shallow_clone(), |x, (i, l)| {
                let y = l.forward(&x);
                // libtorch's default negative slope is the spec's 0.01; in place, since the
                // linear layer's backward does not need its output.
                if i < last {
                    let mut y = y;
                    y.leaky_relu_()
                } else {
                    y
                }
            })
    }
}

/// Lin(i, o) initialised as PyTorch's and PyG's linear layers are (policy-network.md §5): weights
/// and biases U(±1/√i), Kaiming-uniform with a = √5. tch's default weights are Kaiming-uniform for
/// ReLU, U(±√(6/i)), √6 times wider: logits that large make the initial policy far more peaked than
/// the reference's, and a decoupled temperature 1 / ln |A(s)| sharpens it further.
fn linear_layer(p: nn::Path, i: i64, o: i64, bias: bool) -> nn::Linear {
    let bound = 1.0 / (i as f64).sqrt();
    let init = nn::Init::Uniform {
        lo: -bound,
        up: bound,
    };
    nn::linear(
        p,
        i,
        o,
        nn::LinearConfig {
            ws_init: init,
            bs_init: Some(init),
            bias,
        },
    )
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
    num_emb: i64,
    num_heads: i64,
    precision: Precision,
    device: Device,
}

impl GraphTransformerGfn {
    /// Creates the paper's network's variables under `p` (trunk and heads) and `p / "log_z"` (the
    /// logZ head, optimised as its own group).
    pub fn new(p: &nn::Path) -> Self {
        Self::with_config(p, GraphTransformerConfig::default())
    }

    /// The same architecture at another size.
    pub fn with_config(p: &nn::Path, config: GraphTransformerConfig) -> Self {
        let d = config.num_emb;
        let lin = |p: nn::Path, i: i64, o: i64| linear_layer(p, i, o, true);
        let layers = (0..config.num_layers)
            .map(|l| {
                let p = p / "layers" / l.to_string();
                let hc = config.num_heads * d;
                Layer {
                    gen: linear_layer(&p / "gen", d, d, config.genconv_bias),
                    q: lin(&p / "q", 2 * d, hc),
                    k: lin(&p / "k", 2 * d, hc),
                    v: lin(&p / "v", 2 * d, hc),
                    edge: linear_layer(&p / "edge", d, hc, false),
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
            num_emb: d,
            num_heads: config.num_heads,
            precision: config.precision,
            device: p.device(),
        }
    }

    /// The precision of the weights, which the forward pass computes in.
    fn kind(&self) -> Kind {
        self.x_mlp.layers[0].ws.kind()
    }

    /// y = x Wᵀ + b of a trunk layer, in the network's precision (the result in float32).
    fn linear(&self, layer: &nn::Linear, x: &Tensor) -> Tensor {
        match self.precision {
            Precision::Fp32 => layer.forward(x),
            Precision::Bf16 => Rows::new(x).linear(layer).to_float(),
        }
    }

    /// GENConv's a = W_g (h + m) + b_g, then [h, a] through TransformerConv's four projections:
    /// query, key, value and skip, each (rows, H·C). In bf16 the four are one product.
    fn projections(&self, layer: &Layer, h: &Tensor, m: &Tensor) -> [Tensor; 4] {
        match self.precision {
            Precision::Fp32 => {
                let a = layer.gen.forward(&(h + m));
                let z = Tensor::cat(&[h, &a], 1);
                [&layer.q, &layer.k, &layer.v, &layer.skip].map(|l| l.forward(&z))
            }
            Precision::Bf16 => {
                let z = Rows::new(h).cat(&Rows::new(&(h + m)).linear(&layer.gen));
                let all = z
                    .linears(&[&layer.q, &layer.k, &layer.v, &layer.skip])
                    .to_float();
                let hc = self.num_heads * self.num_emb;
                [0, 1, 2, 3].map(|i| all.narrow(1, i * hc, hc))
            }
        }
    }

    /// The logits of every state of the batch, in the precision of the network's weights (float32
    /// unless the variables were converted); in bf16 the trunk's products in bfloat16.
    pub fn forward(&self, batch: &PolicyBatch) -> PolicyOutput {
        let (dev, kind) = (self.device, self.kind());
        let p = self.precision;
        let d = self.num_emb;
        let g = Graph::new(batch, d, (kind, dev));
        let (n, b) = (g.num_nodes, g.num_graphs);
        let x = Tensor::from_slice(&batch.x)
            .to_device(dev)
            .to_kind(kind)
            .view([n, NODE_FEATURES as i64]);
        let cond = Tensor::from_slice(&batch.cond)
            .to_device(dev)
            .to_kind(kind)
            .view([b, COND_DIM as i64]);
        let c = self.c_mlp.forward(&cond, p);
        let mut o = Tensor::cat(&[self.x_mlp.forward(&x, p), c.shallow_clone()], 0);
        let e_table = self.edge_table((kind, dev));
        let e_pairs = e_table.index_select(0, &g.class);
        let e_loops = g.loop_mix.matmul(&e_table);
        // FiLM reads only the graph's conditioning embedding: computed per graph, then per node.
        let films: Vec<Tensor> = self
            .layers
            .iter()
            .map(|layer| self.linear(&layer.film, &c).index_select(0, &g.aug_batch))
            .collect();
        for (layer, s) in self.layers.iter().zip(&films) {
            let h = g.layer_norm(&o);
            // Σ_{j→k} [ReLU(h_j + e_jk) + 1e-7], the self-loop (j = k) without a gather.
            let messages = (h.index_select(0, &g.src) + &e_pairs).relu();
            let aggregated = sum_into(&[n + b, d], 0, &g.dst, &messages)
                + (&h + &e_loops).relu()
                + &g.message_eps;
            let t = self.attention(
                layer,
                self.projections(layer, &h, &aggregated),
                &e_table,
                &g,
            );
            let l = self.linear(&layer.out, &t);
            o = o + l * s.narrow(1, 0, d) + s.narrow(1, d, d);
            o = &o + layer.ff.forward(&g.layer_norm(&o), p);
        }
        let n_emb = o.narrow(0, 0, n);
        let node_mean = sum_into(&[b, d], 0, &g.batch, &n_emb) * &g.inv_graph_size;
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
            log_z: self.log_z.forward(&cond, Precision::Fp32),
            graph_out: self.graph_out.forward(&g_emb),
        }
    }

    /// The embedding of every edge class (EDGE_CLASSES, D): the edge MLP of each of the 49 one-hot
    /// stem-slot pairs, then e_p = (1, 0, …, 0) of the virtual edges (fixed in the embedded space).
    /// An edge's embedding is its class's row, a self-loop's the mean of its in-edges' rows.
    fn edge_table(&self, (kind, dev): (Kind, Device)) -> Tensor {
        let slots = (MAX_STEMS + 1) as i64;
        let pairs = Tensor::arange(slots * slots, (Kind::Int64, dev));
        let one_hot = Tensor::cat(
            &[
                pairs.divide_scalar_mode(slots, "floor").one_hot(slots),
                pairs.remainder(slots).one_hot(slots),
            ],
            1,
        )
        .to_kind(kind);
        let e_p = Tensor::zeros([1, self.num_emb], (kind, dev)).index_fill(
            1,
            &Tensor::from_slice(&[0i64]).to_device(dev),
            1.0,
        );
        Tensor::cat(&[self.e_mlp.forward(&one_hot, Precision::Fp32), e_p], 0)
    }

    /// TransformerConv(2D → 2 × D, edge_dim D, concat, root weight): per head,
    /// α_kj = softmax_j ⟨q_k, key_j + ê_kj⟩ / √C, out_k = Σ_j α_kj (val_j + ê_kj), plus the skip W_s z_k + b_s.
    ///
    /// The node terms ⟨q_k, key_j⟩ and Σ_j α_kj val_j are dense products within each graph (at most
    /// 10 nodes); the edge terms use that ê_kj = W_e e_kj is a mixture of the class rows ê_g (one class,
    /// or a self-loop's mean of classes): ⟨q_k, ê_kj⟩ = Σ_g w_kjg ⟨q_k, ê_g⟩ and
    /// Σ_j α_kj ê_kj = Σ_g (Σ_j α_kj w_kjg) ê_g. Nothing of width H·C is gathered per edge, and the
    /// attention tensors are head-major, (H, …), so that every product is a plain batched GEMM.
    fn attention(
        &self,
        layer: &Layer,
        [q, k, v, skip]: [Tensor; 4],
        e_table: &Tensor,
        g: &Graph,
    ) -> Tensor {
        let (h, c) = (self.num_heads, self.num_emb);
        let (b, s, rows) = (g.num_graphs, g.slots, g.num_nodes + g.num_graphs);
        let heads = |t: Tensor| t.view([rows, h, c]).transpose(0, 1);
        let q = heads(q);
        // (H · B, S, C): each graph's rows in its slots, zeros elsewhere.
        let dense = |t: &Tensor| place_into(0.0, &[h, b * s, c], 1, &g.slot, t).view([h * b, s, c]);
        let (qd, kd, vd) = (dense(&q), dense(&heads(k)), dense(&heads(v)));
        // ê_g per head: (H, G, C).
        let e_hat = layer
            .edge
            .forward(e_table)
            .view([EDGE_CLASSES, h, c])
            .transpose(0, 1)
            .contiguous();
        let scale = 1.0 / (c as f64).sqrt();
        let qk = qd.bmm(&kd.transpose(1, 2)).view([h, -1]);
        let qe = q.bmm(&e_hat.transpose(1, 2));
        let pair_score = (qk.index_select(1, &g.pair)
            + qe.reshape([h, -1]).index_select(1, &g.dst_class))
            * scale;
        let loop_score = (qk.index_select(1, &g.loop_pair)
            + (&qe * &g.loop_mix).sum_dim_intlist(2, false, qe.kind()))
            * scale;
        let (pair_alpha, loop_alpha) = g.segment_softmax(&pair_score, &loop_score);
        let alpha = place_into(
            0.0,
            &[h, b * s * s],
            1,
            &g.pair_and_loop,
            &Tensor::cat(&[&pair_alpha, &loop_alpha], 1),
        )
        .view([h * b, s, s]);
        let node_part = alpha.bmm(&vd).view([h, b * s, c]).index_select(1, &g.slot);
        let mix = sum_into(&[h, rows * EDGE_CLASSES], 1, &g.dst_class, &pair_alpha).view([
            h,
            rows,
            EDGE_CLASSES,
        ]) + loop_alpha.unsqueeze(2) * &g.loop_mix;
        let edge_part = mix.bmm(&e_hat);
        (node_part + edge_part)
            .transpose(0, 1)
            .reshape([rows, h * c])
            + skip
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{random_trajectory, FragmentMdp, State};
    use crate::test_support::gradient_check::{
        assert_same_gradients, random_functional, take_gradients,
    };
    use rand::SeedableRng;

    fn count(vs: &nn::VarStore, prefix: &str) -> i64 {
        vs.variables()
            .iter()
            .filter(|(k, _)| k.starts_with(prefix))
            .map(|(_, t)| t.numel() as i64)
            .sum()
    }

    /// Every weight and bias of a layer with fan-in i is U(±1/√i): all within the bound, with the
    /// uniform's standard deviation bound/√3.
    #[test]
    fn initialisation_is_pytorch_s() {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(Device::Cpu);
        let _net = GraphTransformerGfn::new(&vs.root());
        let variables = vs.variables();
        let mut checked = 0;
        for (name, t) in &variables {
            let layer = name.rsplit_once('.').unwrap().0;
            let fan_in = variables[&format!("{layer}.weight")].size()[1];
            let bound = 1.0 / (fan_in as f64).sqrt();
            let largest = t.abs().max().double_value(&[]);
            assert!(
                largest <= bound,
                "{name}: |w| up to {largest} > 1/√{fan_in}"
            );
            if t.numel() >= 4096 {
                let std = t.std(true).double_value(&[]);
                let expected = bound / 3f64.sqrt();
                assert!(
                    (std / expected - 1.0).abs() < 0.05,
                    "{name}: std {std}, U(±1/√{fan_in}) has {expected}"
                );
                checked += 1;
            }
        }
        assert!(
            checked >= 30,
            "only {checked} tensors large enough to check"
        );
    }

    /// The paper's network of either GENConv variant.
    fn network(vs: &nn::VarStore, genconv_bias: bool) -> GraphTransformerGfn {
        let config = GraphTransformerConfig {
            genconv_bias,
            ..GraphTransformerConfig::default()
        };
        GraphTransformerGfn::with_config(&vs.root(), config)
    }

    /// policy-network.md §5: 2,242,391 with GENConv's bias (PyG 2.0.3); without it (PyG 2.3) each
    /// of the 4 layers has 128 fewer, and no other tensor changes.
    #[test]
    fn parameter_count_is_the_spec_s() {
        let with = nn::VarStore::new(Device::Cpu);
        let _net = network(&with, true);
        assert_eq!(count(&with, ""), 2_242_391);
        assert_eq!(count(&with, "log_z"), 74_497);
        let without = nn::VarStore::new(Device::Cpu);
        let _net = network(&without, false);
        assert_eq!(count(&without, ""), 2_242_391 - 4 * 128);
        assert_eq!(count(&without, "log_z"), 74_497);
        let (with, without) = (with.variables(), without.variables());
        for (name, t) in &with {
            let is_gen_bias = name.starts_with("layers.") && name.ends_with(".gen.bias");
            match without.get(name) {
                Some(u) => assert_eq!(u.size(), t.size(), "{name}"),
                None => assert!(is_gen_bias, "{name} is missing without GENConv's bias"),
            }
        }
        assert_eq!(without.len(), with.len() - 4);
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

    /// policy-network.md §2-3 edge by edge over the augmented edge list, the way PyG computes it: the
    /// oracle of the dense, edge-class forward pass. It computes in the precision of the network's
    /// weights, as the fast pass does, so the gradient test can run both in float64.
    fn spec_forward(net: &GraphTransformerGfn, batch: &PolicyBatch) -> PolicyOutput {
        let (n, b, d) = (batch.num_nodes() as i64, batch.num_graphs as i64, NUM_EMB);
        let (h, c) = (NUM_HEADS, NUM_EMB);
        let kind = net.kind();
        let long = |v: &[i64]| Tensor::from_slice(v);
        let real = |v: &[f32]| Tensor::from_slice(v).to_kind(kind);
        let x = real(&batch.x).view([n, NODE_FEATURES as i64]);
        let cond = real(&batch.cond).view([b, COND_DIM as i64]);
        let c_emb = net.c_mlp.forward(&cond, Precision::Fp32);
        let mut o = Tensor::cat(
            &[
                net.x_mlp.forward(&x, Precision::Fp32),
                c_emb.shallow_clone(),
            ],
            0,
        );
        let e2 = batch.edge_index.len() / 2;
        let tree = if e2 > 0 {
            net.e_mlp.forward(
                &real(&batch.edge_attr).view([e2 as i64, -1]),
                Precision::Fp32,
            )
        } else {
            Tensor::zeros([0, d], (kind, Device::Cpu))
        };
        let (mut src, mut dst) = (
            batch.edge_index[..e2].to_vec(),
            batch.edge_index[e2..].to_vec(),
        );
        let virt: Vec<i64> = batch.batch.iter().map(|&g| n + g).collect();
        src.extend((0..n).chain(virt.iter().copied()));
        dst.extend(virt.iter().copied().chain(0..n));
        let mut e_p = vec![0f32; (2 * n * d) as usize];
        e_p.iter_mut().step_by(d as usize).for_each(|v| *v = 1.0);
        let e_aug = Tensor::cat(&[tree, real(&e_p).view([2 * n, d])], 0);
        let dst_aug = long(&dst);
        let degree = Tensor::zeros([n + b], (kind, Device::Cpu)).index_add(
            0,
            &dst_aug,
            &Tensor::ones([dst.len() as i64], (kind, Device::Cpu)),
        );
        let loops = Tensor::zeros([n + b, d], (kind, Device::Cpu)).index_add(0, &dst_aug, &e_aug)
            / degree.clamp_min(1.0).unsqueeze(1);
        let e = Tensor::cat(&[e_aug, loops], 0);
        src.extend(0..n + b);
        dst.extend(0..n + b);
        let dst_list = dst.clone();
        let (src, dst) = (long(&src), long(&dst));
        // Rows of each augmented graph: its nodes, then its virtual node.
        let members: Vec<Tensor> = (0..b as usize)
            .map(|g| {
                let mut rows: Vec<i64> =
                    (batch.node_offsets[g] as i64..batch.node_offsets[g + 1] as i64).collect();
                rows.push(n + g as i64);
                long(&rows)
            })
            .collect();
        let layer_norm = |o: &Tensor| {
            let mut out = o.zeros_like();
            for rows in &members {
                let part = o.index_select(0, rows);
                let mean = part.mean(kind);
                let var = (&part - &mean).square().mean(kind);
                out = out.index_copy(0, rows, &((&part - mean) / (var + 1e-5).sqrt()));
            }
            out
        };
        let mut aug_batch = batch.batch.clone();
        aug_batch.extend(0..b);
        let film_c = c_emb.index_select(0, &long(&aug_batch));
        for layer in &net.layers {
            let hn = layer_norm(&o);
            let messages = (hn.index_select(0, &src) + &e).relu() + 1e-7;
            let a = layer
                .gen
                .forward(&(&hn + hn.zeros_like().index_add(0, &dst, &messages)));
            let z = Tensor::cat(&[hn, a], 1);
            let rows = n + b;
            let q = layer.q.forward(&z).view([rows, h, c]);
            let k = layer.k.forward(&z).view([rows, h, c]);
            let v = layer.v.forward(&z).view([rows, h, c]);
            let ee = layer.edge.forward(&e).view([-1, h, c]);
            let score = (q.index_select(0, &dst) * (k.index_select(0, &src) + &ee))
                .sum_dim_intlist(-1, false, kind)
                / (c as f64).sqrt();
            // Softmax per target and head, shifted by the target's maximum.
            let flat =
                Vec::<f64>::try_from(score.detach().to_kind(Kind::Double).flatten(0, -1)).unwrap();
            let mut max = vec![f64::NEG_INFINITY; (rows * h) as usize];
            for (i, &t) in dst_list.iter().enumerate() {
                for k in 0..h as usize {
                    let m = &mut max[t as usize * h as usize + k];
                    *m = m.max(flat[i * h as usize + k]);
                }
            }
            let max = Tensor::from_slice(&max).to_kind(kind).view([rows, h]);
            let w = (&score - max.index_select(0, &dst)).exp();
            let alpha = &w
                / Tensor::zeros([rows, h], (kind, Device::Cpu))
                    .index_add(0, &dst, &w)
                    .index_select(0, &dst);
            let t = Tensor::zeros([rows, h, c], (kind, Device::Cpu))
                .index_add(
                    0,
                    &dst,
                    &((v.index_select(0, &src) + ee) * alpha.unsqueeze(-1)),
                )
                .view([rows, h * c])
                + layer.skip.forward(&z);
            let s = layer.film.forward(&film_c);
            o = o + layer.out.forward(&t) * s.narrow(1, 0, d) + s.narrow(1, d, d);
            o = &o + layer.ff.forward(&layer_norm(&o), Precision::Fp32);
        }
        let n_emb = o.narrow(0, 0, n);
        let node_mean = Tensor::stack(
            &(0..b as usize)
                .map(|g| {
                    let (from, to) = (
                        batch.node_offsets[g] as i64,
                        batch.node_offsets[g + 1] as i64,
                    );
                    n_emb.narrow(0, from, to - from).mean_dim(0, false, kind)
                })
                .collect::<Vec<_>>(),
            0,
        );
        let g_emb = Tensor::cat(&[node_mean, o.narrow(0, n, b)], 1);
        let u: Vec<i64> = batch.edge_index[..e2].iter().step_by(2).copied().collect();
        let v: Vec<i64> = batch.edge_index[e2..].iter().step_by(2).copied().collect();
        let edge_emb = Tensor::cat(
            &[
                n_emb.index_select(0, &long(&u)),
                n_emb.index_select(0, &long(&v)),
            ],
            1,
        );
        PolicyOutput {
            stop: net.stop.forward(&g_emb),
            add_node: net.add_node.forward(&n_emb),
            set_edge_attr: net.set_edge_attr.forward(&edge_emb),
            log_z: net.log_z.forward(&cond, Precision::Fp32),
            graph_out: net.graph_out.forward(&g_emb),
        }
    }

    /// Both GENConv variants: the oracle's `layer.gen` is the same `nn::Linear`, with or without
    /// b_g, so the fast pass must add the bias exactly where the oracle does.
    #[test]
    fn forward_is_the_spec_s_edge_by_edge_computation() {
        let mdp = FragmentMdp::bengio2021();
        // From the empty tree to 9 fragments with stems set on both sides.
        let batch = PolicyBatch::new(&mdp, &states(40));
        for genconv_bias in [true, false] {
            tch::manual_seed(5);
            let vs = nn::VarStore::new(Device::Cpu);
            let net = network(&vs, genconv_bias);
            if genconv_bias {
                // A bias large enough that leaving it out (or adding it twice) shows.
                tch::no_grad(|| {
                    for layer in &net.layers {
                        let _ = layer
                            .gen
                            .bs
                            .as_ref()
                            .expect("a bias")
                            .shallow_clone()
                            .fill_(0.5);
                    }
                });
            }
            let (fast, spec) = tch::no_grad(|| (net.forward(&batch), spec_forward(&net, &batch)));
            for (name, a, b) in [
                ("stop", &fast.stop, &spec.stop),
                ("add_node", &fast.add_node, &spec.add_node),
                ("set_edge_attr", &fast.set_edge_attr, &spec.set_edge_attr),
                ("log_z", &fast.log_z, &spec.log_z),
                ("graph_out", &fast.graph_out, &spec.graph_out),
            ] {
                assert_eq!(a.size(), b.size(), "{name}");
                let diff = (a - b).abs().max().double_value(&[]);
                let scale = b.abs().max().double_value(&[]);
                assert!(
                    diff < 1e-4 * scale.max(1.0),
                    "genconv_bias = {genconv_bias}, {name}: {diff} (scale {scale})"
                );
            }
        }
    }

    /// The bias is part of the function: the same weights without it give other logits.
    #[test]
    fn genconv_bias_changes_the_output() {
        let mdp = FragmentMdp::bengio2021();
        let batch = PolicyBatch::new(&mdp, &states(12));
        tch::manual_seed(7);
        let with = nn::VarStore::new(Device::Cpu);
        let net_with = network(&with, true);
        let mut without = nn::VarStore::new(Device::Cpu);
        let net_without = network(&without, false);
        without
            .copy(&with)
            .expect("every tensor of the variant without bias is in the other");
        let (a, b) = tch::no_grad(|| (net_with.forward(&batch), net_without.forward(&batch)));
        let diff = (&a.add_node - &b.add_node).abs().max().double_value(&[]);
        assert!(diff > 1e-3, "the bias changed nothing: {diff}");
        tch::no_grad(|| {
            for layer in &net_with.layers {
                let _ = layer
                    .gen
                    .bs
                    .as_ref()
                    .expect("a bias")
                    .shallow_clone()
                    .zero_();
            }
        });
        let a = tch::no_grad(|| net_with.forward(&batch));
        let diff = (&a.add_node - &b.add_node).abs().max().double_value(&[]);
        assert!(diff < 1e-5, "a zero bias is no bias: {diff}");
    }

    /// The backward pass of the fast forward (in-place activations, scatters into fresh tensors,
    /// dense products) equals that of the plain edge-by-edge one: the gradients of a random
    /// functional of all outputs with respect to every parameter. In float64: in float32 both are sums
    /// over thousands of rows with cancellation, whose rounding depends on the summation order (a
    /// parameter's two float32 gradients differed by up to 1.5e-3 of its largest entry, or more
    /// when the network is initialised differently), which says nothing about the algebra.
    #[test]
    fn gradients_are_the_spec_s() {
        tch::manual_seed(6);
        let mut vs = nn::VarStore::new(Device::Cpu);
        let net = GraphTransformerGfn::new(&vs.root());
        vs.double();
        let mdp = FragmentMdp::bengio2021();
        let batch = PolicyBatch::new(&mdp, &states(24));
        let gradients = |out: PolicyOutput| {
            random_functional(
                &[&out.stop, &out.add_node, &out.set_edge_attr, &out.log_z],
                100,
            )
            .backward();
            take_gradients(&vs)
        };
        let fast = gradients(net.forward(&batch));
        let spec = gradients(spec_forward(&net, &batch));
        let worst = assert_same_gradients(&fast, &spec);
        eprintln!("largest relative difference of the gradients: {worst:.1e}");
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
