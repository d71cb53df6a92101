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
//! and the all-zero self-loop feature, so its 5 outputs are computed once at load time. The mean
//! messages then become one matrix product per step: with S[i, k] = Σ_{j→i of class k} out_j / deg(i),
//! NNConv = [S_0 … S_4, out] · [W_0; …; W_4; W_rootᵀ] + b.

use tch::{Device, Kind, Tensor};

use super::proxy_features::{ProxyGraph, ATOM_FEATURES, BOND_CLASSES};
use super::ProxyError;

const DIM: i64 = 64;
const STEPS: usize = 12;
const SET2SET_STEPS: usize = 3;

/// The names and shapes of the 18 tensors the proxy uses (PyTorch names of the reference's MPNNet).
pub const PARAMETERS: [(&str, &[i64]); 18] = [
    ("lin0.weight", &[64, 71]),
    ("lin0.bias", &[64]),
    ("conv.lin.weight", &[64, 64]),
    ("conv.bias", &[64]),
    ("conv.nn.0.weight", &[128, 4]),
    ("conv.nn.0.bias", &[128]),
    ("conv.nn.2.weight", &[4096, 128]),
    ("conv.nn.2.bias", &[4096]),
    ("gru.weight_ih_l0", &[192, 64]),
    ("gru.weight_hh_l0", &[192, 64]),
    ("gru.bias_ih_l0", &[192]),
    ("gru.bias_hh_l0", &[192]),
    ("set2set.lstm.weight_ih_l0", &[256, 128]),
    ("set2set.lstm.weight_hh_l0", &[256, 64]),
    ("set2set.lstm.bias_ih_l0", &[256]),
    ("set2set.lstm.bias_hh_l0", &[256]),
    ("lin3.weight", &[1, 128]),
    ("lin3.bias", &[1]),
];

/// The loaded proxy, ready to score batches of molecules.
#[derive(Debug)]
pub struct SehProxy {
    lin0_w: Tensor,
    lin0_b: Tensor,
    /// [W_0; …; W_4; W_rootᵀ], (6 · 64, 64).
    conv_w: Tensor,
    conv_b: Tensor,
    gru: [Tensor; 4],
    lstm: [Tensor; 4],
    lin3_w: Tensor,
    lin3_b: Tensor,
    device: Device,
}

/// The task's flat reward r = clip(y / 8, 1e-4, 100), with NaN → 0 first (fragment-mdp.md §9).
pub fn flat_reward(proxy_raw: f32) -> f32 {
    let y = if proxy_raw.is_nan() { 0.0 } else { proxy_raw };
    (y / 8.0).clamp(1e-4, 100.0)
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
        let conv_w = tch::no_grad(|| {
            // Inputs of the edge network: the 4 one-hot bond types, then the all-zero self-loop row.
            let inputs =
                Tensor::eye(4, (Kind::Float, device)).pad([0, 0, 0, 1], "constant", Some(0.0));
            let hidden = inputs.linear(&nn0_w, Some(&nn0_b)).leaky_relu();
            let per_class = hidden
                .linear(&nn2_w, Some(&nn2_b))
                .view([BOND_CLASSES as i64 * DIM, DIM]);
            Tensor::cat(&[per_class, root.tr()], 0)
        });
        Ok(SehProxy {
            lin0_w: lin0_w?,
            lin0_b: lin0_b?,
            conv_w,
            conv_b: conv_b?,
            gru: [g0?, g1?, g2?, g3?],
            lstm: [l0?, l1?, l2?, l3?],
            lin3_w: lin3_w?,
            lin3_b: lin3_b?,
            device,
        })
    }

    /// Loads the weights file (safetensors or the original pickle) onto `device`.
    pub fn load(path: &std::path::Path, device: Device) -> Result<Self, ProxyError> {
        Self::from_tensors(super::read_weights(path)?, device)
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
        let (mut src, mut slot) = (Vec::new(), Vec::new());
        let mut in_degree = vec![0f32; n];
        let mut offset = 0usize;
        for (gi, g) in graphs.iter().enumerate() {
            x.extend_from_slice(&g.x);
            batch.extend(std::iter::repeat_n(gi as i64, g.num_atoms));
            dense_slot.extend((0..g.num_atoms).map(|a| (gi * max_atoms + a) as i64));
            for &(s, t, class) in &g.edges {
                let (s, t) = (offset + s as usize, offset + t as usize);
                src.push(s as i64);
                slot.push((t * BOND_CLASSES + usize::from(class)) as i64);
                in_degree[t] += 1.0;
            }
            offset += g.num_atoms;
        }
        let n = n as i64;
        let x = Tensor::from_slice(&x)
            .to_device(dev)
            .view([n, ATOM_FEATURES as i64]);
        let batch = Tensor::from_slice(&batch).to_device(dev);
        let dense_slot = Tensor::from_slice(&dense_slot).to_device(dev);
        let src = Tensor::from_slice(&src).to_device(dev);
        let slot = Tensor::from_slice(&slot).to_device(dev);
        let inv_degree = Tensor::from_slice(&in_degree)
            .to_device(dev)
            .clamp_min(1.0)
            .reciprocal()
            .view([n, 1]);

        let mut h = x.linear(&self.lin0_w, Some(&self.lin0_b)).leaky_relu();
        let [w_ih, w_hh, b_ih, b_hh] = &self.gru;
        for _ in 0..STEPS {
            let messages = h.index_select(0, &src);
            let per_class = Tensor::zeros([n * BOND_CLASSES as i64, DIM], (Kind::Float, dev))
                .index_add(0, &slot, &messages)
                .view([n, BOND_CLASSES as i64 * DIM])
                * &inv_degree;
            let conv =
                Tensor::cat(&[per_class, h.shallow_clone()], 1).matmul(&self.conv_w) + &self.conv_b;
            h = conv
                .leaky_relu()
                .gru_cell(&h, w_ih, w_hh, Some(b_ih), Some(b_hh));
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
        let y = q_star
            .linear(&self.lin3_w, Some(&self.lin3_b))
            .view([b])
            .to_device(Device::Cpu);
        Vec::<f32>::try_from(&y).expect("the proxy output is a float32 vector")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_reward_clips_and_maps_nan() {
        assert_eq!(flat_reward(2.631_1), 2.631_1 / 8.0);
        assert_eq!(flat_reward(-0.4), 1e-4);
        assert_eq!(flat_reward(f32::NAN), 1e-4);
        assert_eq!(flat_reward(1e6), 100.0);
    }
}
