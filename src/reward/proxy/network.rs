//! The sEH binding proxy of Bengio et al. 2021 (seh-proxy.md §2-3): an MPNN over the atom graph,
//! reproducing the paper's reference exactly, including its quirks.
//!
//!   out = LReLU(lin0 x);  h = out
//!   12 × (shared weights):  m = LReLU(NNConv(out)),  h = GRU(m, h),  out = h
//!   NNConv_i = mean_{j→i} out_j · W_e(j→i) + out_i · W_rootᵀ + b      (W_root as stored: the reference's
//!              untransposed copy of the original `root`)
//!   y = lin3(Set2Set_3(out))
//!
//! Set2Set's attention is PyG's segment softmax, exp(e − max_graph e) / (Σ_graph exp(…) + 1e-16); the
//! per-graph maximum is taken over a dense (graphs × atoms) copy of e, because libtorch's segment
//! reductions are still beta and warn on every use.
//!
//! The edge network W_e = reshape(nn2(LReLU(nn0(e))), 64 × 64) only ever sees the 4 one-hot bond types
//! and the all-zero self-loop feature, so its 5 matrices W_0..W_4 are computed once at load time. The
//! mean messages are then grouped by (target atom i, bond class k):
//!
//!   mean_{j→i} out_j · W_e(j→i) = Σ_k S_ik · W_k,   S_ik = Σ_{j→i of class k} out_j / deg(i),
//!
//! with one 64 × 64 product per (atom, class) pair that occurs — usually one or two per atom — instead
//! of one per edge, or one per class for every atom. Both segment sums of a step (edges into pairs,
//! pairs into atoms) are `embedding_bag` calls; the two products of h (root weight and the GRU's
//! hidden side) are one matrix product; the GRU's gates are updated in place. On a CPU the
//! element-wise passes cost about as much as the matrix products, so fewer temporaries matter.

use tch::{Device, Kind, Tensor};

use super::features::{ProxyGraph, ATOM_FEATURES, BOND_CLASSES};
use super::weights::{read_weights, PARAMETERS};
use super::ProxyError;
use crate::device::to_host;

const DIM: i64 = 64;
const STEPS: usize = 12;
const SET2SET_STEPS: usize = 3;

/// The loaded proxy, ready to score batches of molecules.
#[derive(Debug)]
pub struct SehProxy {
    lin0_w: Tensor,
    lin0_b: Tensor,
    /// The edge network's matrix W_k for each bond class k, (64, 64) each.
    edge_w: Vec<Tensor>,
    /// [W_rootᵀ | W_hhᵀ] (64, 64 + 192): the two products of h are one matrix product.
    h_w: Tensor,
    /// [conv bias | b_hh].
    h_b: Tensor,
    /// W_ihᵀ (64, 192) and b_ih of the GRU.
    ih_w: Tensor,
    ih_b: Tensor,
    lstm: [Tensor; 4],
    lin3_w: Tensor,
    lin3_b: Tensor,
    device: Device,
}

impl SehProxy {
    /// Builds the proxy from named float32 tensors (all 18 of [`PARAMETERS`]; others are ignored).
    pub fn from_tensors(named: Vec<(String, Tensor)>, device: Device) -> Result<Self, ProxyError> {
        let mut by_name: std::collections::HashMap<String, Tensor> = named.into_iter().collect();
        let mut take = |name: &str, shape: &[i64]| -> Result<Tensor, ProxyError> {
            let t = by_name
                .remove(name)
                .ok_or_else(|| ProxyError::BadWeights(format!("tensor {name} is missing")))?;
            if t.size() != shape {
                return Err(ProxyError::BadWeights(format!(
                    "tensor {name} has shape {:?}, expected {shape:?}",
                    t.size()
                )));
            }
            Ok(t.to_kind(Kind::Float).to_device(device))
        };
        let [lin0_w, lin0_b, root, conv_b, nn0_w, nn0_b, nn2_w, nn2_b, g0, g1, g2, g3, l0, l1, l2, l3, lin3_w, lin3_b] =
            PARAMETERS.map(|(name, shape)| take(name, shape));
        let (nn0_w, nn0_b, nn2_w, nn2_b, root) = (nn0_w?, nn0_b?, nn2_w?, nn2_b?, root?);
        let edge_w: Vec<Tensor> = tch::no_grad(|| {
            // Inputs of the edge network: the 4 one-hot bond types, then the all-zero self-loop row.
            let inputs =
                Tensor::eye(4, (Kind::Float, device)).pad([0, 0, 0, 1], "constant", Some(0.0));
            let hidden = inputs.linear(&nn0_w, Some(&nn0_b)).leaky_relu();
            let per_class =
                hidden
                    .linear(&nn2_w, Some(&nn2_b))
                    .view([BOND_CLASSES as i64, DIM, DIM]);
            (0..BOND_CLASSES as i64).map(|k| per_class.get(k)).collect()
        });
        Ok(SehProxy {
            lin0_w: lin0_w?,
            lin0_b: lin0_b?,
            edge_w,
            h_w: Tensor::cat(&[root.tr(), g1?.tr()], 1).contiguous(),
            h_b: Tensor::cat(&[conv_b?, g3?], 0),
            ih_w: g0?.tr().contiguous(),
            ih_b: g2?,
            lstm: [l0?, l1?, l2?, l3?],
            lin3_w: lin3_w?,
            lin3_b: lin3_b?,
            device,
        })
    }

    /// Loads the weights file (safetensors or the original pickle) onto `device`.
    pub fn load(path: &std::path::Path, device: Device) -> Result<Self, ProxyError> {
        Self::from_tensors(read_weights(path)?, device)
    }

    pub fn device(&self) -> Device {
        self.device
    }

    /// Raw proxy outputs y for a batch of molecules, in one forward pass.
    pub fn predict(&self, graphs: &[&ProxyGraph]) -> Vec<f32> {
        if graphs.is_empty() {
            return Vec::new();
        }
        tch::no_grad(|| self.forward(graphs))
    }

    fn forward(&self, graphs: &[&ProxyGraph]) -> Vec<f32> {
        let dev = self.device;
        let n: usize = graphs.iter().map(|g| g.num_atoms).sum();
        let b = graphs.len() as i64;
        let max_atoms = graphs.iter().map(|g| g.num_atoms).max().unwrap_or(0);
        let mut x = Vec::with_capacity(n * ATOM_FEATURES);
        let mut batch = Vec::with_capacity(n);
        // Slot of each atom in a dense (graphs × max_atoms) layout, for the per-graph maximum.
        let mut dense_slot = Vec::with_capacity(n);
        // (source atom, bond class, target atom) of each directed edge.
        let mut edges: Vec<(usize, usize, usize)> = Vec::new();
        let mut in_degree = vec![0f32; n];
        let mut offset = 0usize;
        for (gi, g) in graphs.iter().enumerate() {
            x.extend_from_slice(&g.x);
            batch.extend(std::iter::repeat_n(gi as i64, g.num_atoms));
            dense_slot.extend((0..g.num_atoms).map(|a| (gi * max_atoms + a) as i64));
            for &(s, t, class) in &g.edges {
                edges.push((offset + s as usize, usize::from(class), offset + t as usize));
                in_degree[offset + t as usize] += 1.0;
            }
            offset += g.num_atoms;
        }
        let pairs = MessagePairs::new(&edges, &in_degree, dev);
        let n = n as i64;
        let x = Tensor::from_slice(&x)
            .to_device(dev)
            .view([n, ATOM_FEATURES as i64]);
        let batch = Tensor::from_slice(&batch).to_device(dev);
        let dense_slot = Tensor::from_slice(&dense_slot).to_device(dev);

        let mut h = x.linear(&self.lin0_w, Some(&self.lin0_b)).leaky_relu();
        for _ in 0..STEPS {
            let sums = pairs.sum_per_pair(&h);
            let messages: Vec<Tensor> = pairs
                .class_ranges
                .iter()
                .map(|&(k, start, len)| sums.narrow(0, start, len).matmul(&self.edge_w[k]))
                .collect();
            // hh = [out · W_rootᵀ + b_conv | h · W_hhᵀ + b_hh] (out = h).
            let hh = self.h_b.addmm(&h, &self.h_w);
            let mut conv = hh.narrow(1, 0, DIM);
            let _ = conv
                .g_add_(&pairs.sum_per_atom(&Tensor::cat(&messages, 0)))
                .leaky_relu_();
            h = self.gru_step(&conv, &hh.narrow(1, DIM, 3 * DIM), &h);
        }

        let [l_ih, l_hh, lb_ih, lb_hh] = &self.lstm;
        let mut q_star = Tensor::zeros([b, 2 * DIM], (Kind::Float, dev));
        let mut state = (
            Tensor::zeros([b, DIM], (Kind::Float, dev)),
            Tensor::zeros([b, DIM], (Kind::Float, dev)),
        );
        for _ in 0..SET2SET_STEPS {
            state = q_star.lstm_cell(&[&state.0, &state.1], l_ih, l_hh, Some(lb_ih), Some(lb_hh));
            let q = &state.0;
            let e = (&h * q.index_select(0, &batch)).sum_dim_intlist(-1, false, Kind::Float);
            let e_max = Tensor::full(
                [b * max_atoms as i64],
                f64::NEG_INFINITY,
                (Kind::Float, dev),
            )
            .index_copy(0, &dense_slot, &e)
            .view([b, max_atoms as i64])
            .amax([1], false);
            let e_exp = (e - e_max.index_select(0, &batch)).exp();
            let e_sum = Tensor::zeros([b], (Kind::Float, dev)).index_add(0, &batch, &e_exp) + 1e-16;
            let a = e_exp / e_sum.index_select(0, &batch);
            let r = Tensor::zeros([b, DIM], (Kind::Float, dev)).index_add(
                0,
                &batch,
                &(&h * a.unsqueeze(-1)),
            );
            q_star = Tensor::cat(&[q.shallow_clone(), r], 1);
        }
        let y = to_host(&q_star.linear(&self.lin3_w, Some(&self.lin3_b)).view([b]));
        Vec::<f32>::try_from(&y).expect("the proxy output is a float32 vector")
    }

    /// One step of PyTorch's GRU (gates r, z, n) given the hidden-side products gh = h · W_hhᵀ + b_hh:
    /// r, z = σ(m W_irᵀ + b_ir + gh_r), σ(… + gh_z);  n = tanh(m W_inᵀ + b_in + r ⊙ gh_n);
    /// h' = (1 − z) ⊙ n + z ⊙ h = n + z ⊙ (h − n).
    fn gru_step(&self, m: &Tensor, gh: &Tensor, h: &Tensor) -> Tensor {
        let gi = self.ih_b.addmm(m, &self.ih_w);
        let mut rz = gi.narrow(1, 0, 2 * DIM);
        let _ = rz.g_add_(&gh.narrow(1, 0, 2 * DIM)).sigmoid_();
        let (r, z) = (rz.narrow(1, 0, DIM), rz.narrow(1, DIM, DIM));
        let mut n = gi.narrow(1, 2 * DIM, DIM);
        let _ = n.addcmul_(&r, &gh.narrow(1, 2 * DIM, DIM)).tanh_();
        let mut next = h - &n;
        let _ = next.g_mul_(&z).g_add_(&n);
        next
    }
}

/// The (bond class, target atom) pairs that occur in a batch, numbered class by class so that each
/// class's pairs are one contiguous block of rows, with the two segment sums of a step as
/// `embedding_bag` calls (one fused gather-and-sum each, much faster on CPU than scatter-adds).
struct MessagePairs {
    /// Directed edges sorted by pair: their source atoms, weights 1 / in-degree(target), and where
    /// each pair's edges start.
    edge_src: Tensor,
    edge_weight: Tensor,
    pair_offsets: Tensor,
    /// Pairs sorted by target atom, and where each atom's pairs start (atoms without in-edges have none).
    pair_by_atom: Tensor,
    atom_offsets: Tensor,
    /// (class, first row, rows) of each class that occurs.
    class_ranges: Vec<(usize, i64, i64)>,
}

impl MessagePairs {
    fn new(edges: &[(usize, usize, usize)], in_degree: &[f32], dev: Device) -> Self {
        let n = in_degree.len();
        // Pair ids, class-major then by atom.
        let mut id = vec![usize::MAX; BOND_CLASSES * n];
        for &(_, k, t) in edges {
            id[k * n + t] = 0;
        }
        let (mut pair_atom, mut class_ranges) = (Vec::new(), Vec::new());
        for k in 0..BOND_CLASSES {
            let start = pair_atom.len();
            for t in 0..n {
                if id[k * n + t] == 0 {
                    id[k * n + t] = pair_atom.len();
                    pair_atom.push(t);
                }
            }
            if pair_atom.len() > start {
                class_ranges.push((k, start as i64, (pair_atom.len() - start) as i64));
            }
        }
        let mut by_pair: Vec<(usize, usize, usize)> = edges
            .iter()
            .map(|&(s, k, t)| (id[k * n + t], s, t))
            .collect();
        by_pair.sort_unstable();
        let mut pair_offsets = vec![0i64; pair_atom.len()];
        for (i, w) in by_pair.windows(2).enumerate() {
            if w[0].0 != w[1].0 {
                pair_offsets[w[1].0] = i as i64 + 1;
            }
        }
        let edge_src: Vec<i64> = by_pair.iter().map(|&(_, s, _)| s as i64).collect();
        let edge_weight: Vec<f32> = by_pair
            .iter()
            .map(|&(_, _, t)| 1.0 / in_degree[t])
            .collect();
        let mut pair_by_atom: Vec<i64> = (0..pair_atom.len() as i64).collect();
        pair_by_atom.sort_by_key(|&p| pair_atom[p as usize]);
        let mut atom_offsets = vec![0i64; n + 1];
        for &t in &pair_atom {
            atom_offsets[t + 1] += 1;
        }
        for t in 0..n {
            atom_offsets[t + 1] += atom_offsets[t];
        }
        atom_offsets.pop();
        let to = |v: &[i64]| Tensor::from_slice(v).to_device(dev);
        MessagePairs {
            edge_src: to(&edge_src),
            edge_weight: Tensor::from_slice(&edge_weight).to_device(dev),
            pair_offsets: to(&pair_offsets),
            pair_by_atom: to(&pair_by_atom),
            atom_offsets: to(&atom_offsets),
            class_ranges,
        }
    }

    /// S_p = Σ_{edges j→i in pair p} out_j / deg(i).
    fn sum_per_pair(&self, h: &Tensor) -> Tensor {
        bag_sum(
            h,
            &self.edge_src,
            &self.pair_offsets,
            Some(&self.edge_weight),
        )
    }

    /// The sum over each atom's pairs of their messages (0 for an atom without in-edges).
    fn sum_per_atom(&self, messages: &Tensor) -> Tensor {
        bag_sum(messages, &self.pair_by_atom, &self.atom_offsets, None)
    }
}

/// Row sums of `rows[indices]` over the segments starting at `offsets` (optionally weighted).
fn bag_sum(rows: &Tensor, indices: &Tensor, offsets: &Tensor, weights: Option<&Tensor>) -> Tensor {
    const SUM: i64 = 0;
    Tensor::embedding_bag(rows, indices, offsets, false, SUM, false, weights, false).0
}
