//! The joint categorical over a state's Stop, AddNode and SetEdgeAttr logits
//! (GraphActionCategorical, policy-network.md §3-4): masking, the per-state temperature, log-softmax,
//! Gumbel-max sampling, log-probabilities of actions, the soft value and the entropy.

use tch::Tensor;

use super::PolicyOutput;
use crate::device::to_host;
use crate::env::{
    temperature_factor_f32, Action, ActionIndex, ActionType, PolicyBatch, MAX_STEMS, NUM_FRAGMENTS,
};

/// A masked logit is exactly this (then divided by the temperature like every logit).
pub const MASKED_LOGIT: f64 = -1000.0;

const ADD_COLS: usize = NUM_FRAGMENTS;
const SET_COLS: usize = 2 * MAX_STEMS;

/// The categorical of each state of a batch.
#[derive(Debug)]
pub struct ActionCategorical {
    /// Masked logits: Stop (B, 1), AddNode (N, 72), SetEdgeAttr (E, 12).
    pub stop: Tensor,
    pub add_node: Tensor,
    pub set_edge_attr: Tensor,
    /// T_b: 1, or 1 / max(1, ln |A(s_b)|) when decoupled (the reference's float32 recipe).
    pub temperature: Tensor,
    node_offsets: Vec<usize>,
    edge_offsets: Vec<usize>,
    node_graph: Tensor,
    edge_graph: Tensor,
    /// Dense (graph × rows) slots of the node and edge rows, for per-graph maxima.
    node_slot: Tensor,
    edge_slot: Tensor,
    max_nodes: i64,
    max_edges: i64,
}

impl ActionCategorical {
    /// Masks the network's logits (logit · m + (−1000) · (1 − m)) and sets the temperatures.
    pub fn new(out: &PolicyOutput, batch: &PolicyBatch, decoupled: bool) -> Self {
        let dev = out.stop.device();
        let b = batch.num_graphs;
        let mask = |logits: &Tensor, m: &[f32], cols: usize| {
            let m = Tensor::from_slice(m).to_device(dev).view([-1, cols as i64]);
            logits * &m + (1.0 - &m) * MASKED_LOGIT
        };
        let factors: Vec<f32> = batch
            .num_actions
            .iter()
            .map(|&n| {
                if decoupled {
                    temperature_factor_f32(n)
                } else {
                    1.0
                }
            })
            .collect();
        let rows_of = |offsets: &[usize]| -> (Vec<i64>, Vec<i64>, i64) {
            let widest = offsets
                .windows(2)
                .map(|w| w[1] - w[0])
                .max()
                .unwrap_or(0)
                .max(1) as i64;
            let (mut graph, mut slot) = (Vec::new(), Vec::new());
            for (g, w) in offsets.windows(2).enumerate() {
                for r in 0..(w[1] - w[0]) {
                    graph.push(g as i64);
                    slot.push(g as i64 * widest + r as i64);
                }
            }
            (graph, slot, widest)
        };
        let (node_graph, node_slot, max_nodes) = rows_of(&batch.node_offsets);
        let (edge_graph, edge_slot, max_edges) = rows_of(&batch.edge_offsets);
        let t = |v: &[i64]| Tensor::from_slice(v).to_device(dev);
        ActionCategorical {
            stop: mask(&out.stop, &batch.stop_mask, 1),
            add_node: mask(&out.add_node, &batch.add_node_mask, ADD_COLS),
            set_edge_attr: mask(&out.set_edge_attr, &batch.set_edge_attr_mask, SET_COLS),
            temperature: Tensor::from_slice(&factors)
                .to_device(dev)
                .to_kind(out.stop.kind())
                .view([b as i64]),
            node_offsets: batch.node_offsets.clone(),
            edge_offsets: batch.edge_offsets.clone(),
            node_graph: t(&node_graph),
            edge_graph: t(&edge_graph),
            node_slot: t(&node_slot),
            edge_slot: t(&edge_slot),
            max_nodes,
            max_edges,
        }
    }

    fn num_graphs(&self) -> i64 {
        self.node_offsets.len() as i64 - 1
    }

    /// Logits divided by their graph's temperature, per type.
    fn scaled(&self) -> [Tensor; 3] {
        let t = &self.temperature;
        [
            &self.stop / t.view([-1, 1]),
            &self.add_node / t.index_select(0, &self.node_graph).view([-1, 1]),
            &self.set_edge_attr / t.index_select(0, &self.edge_graph).view([-1, 1]),
        ]
    }

    /// Per-graph maximum over all entries of the three tensors (Stop, AddNode, SetEdgeAttr).
    fn graph_max(&self, t: &[Tensor]) -> Tensor {
        let [stop, add, set] = t else {
            unreachable!("three action types")
        };
        let b = self.num_graphs();
        let dense_max = |rows: &Tensor, slot: &Tensor, width: i64| {
            if rows.size()[0] == 0 {
                return Tensor::full([b], f64::NEG_INFINITY, (rows.kind(), rows.device()));
            }
            Tensor::full([b * width], f64::NEG_INFINITY, (rows.kind(), rows.device()))
                .index_copy(0, slot, &rows.amax([1], false))
                .view([b, width])
                .amax([1], false)
        };
        stop.view([b])
            .maximum(&dense_max(add, &self.node_slot, self.max_nodes))
            .maximum(&dense_max(set, &self.edge_slot, self.max_edges))
    }

    /// Per-graph sums of per-row sums of the three tensors.
    fn graph_sum(&self, t: &[Tensor]) -> Tensor {
        let [stop, add, set] = t else {
            unreachable!("three action types")
        };
        let b = self.num_graphs();
        let per = |rows: &Tensor, graph: &Tensor| {
            Tensor::zeros([b], (rows.kind(), rows.device())).index_add(
                0,
                graph,
                &rows.sum_dim_intlist(1, false, rows.kind()),
            )
        };
        stop.view([b]) + per(add, &self.node_graph) + per(set, &self.edge_graph)
    }

    fn broadcast(&self, per_graph: &Tensor) -> [Tensor; 3] {
        [
            per_graph.view([-1, 1]),
            per_graph.index_select(0, &self.node_graph).view([-1, 1]),
            per_graph.index_select(0, &self.edge_graph).view([-1, 1]),
        ]
    }

    /// log π(a | s) for every entry, per type: scaled logits minus the graph's max, minus the log of
    /// the sum of their exponentials (each clamped below at 1e-38, as the reference does).
    pub fn log_softmax(&self) -> [Tensor; 3] {
        let scaled = self.scaled();
        let m = self.broadcast(&self.graph_max(&scaled));
        let shifted: Vec<Tensor> = scaled.iter().zip(&m).map(|(s, m)| s - m).collect();
        let u: Vec<Tensor> = shifted.iter().map(|s| s.exp().clamp_min(1e-38)).collect();
        let log_z = self.broadcast(&self.graph_sum(&u).log());
        [
            &shifted[0] - &log_z[0],
            &shifted[1] - &log_z[1],
            &shifted[2] - &log_z[2],
        ]
    }

    /// V_b = T_b ln Σ exp((Q − M'_b) / T_b) + M'_b over all entries (masked ones included, ≈ 0), with
    /// M'_b the maximum of the unscaled logits: the soft value of one-step SQL.
    pub fn soft_value(&self) -> Tensor {
        let raw = [
            self.stop.shallow_clone(),
            self.add_node.shallow_clone(),
            self.set_edge_attr.shallow_clone(),
        ];
        let m = self.graph_max(&raw);
        let mb = self.broadcast(&m);
        let tb = self.broadcast(&self.temperature);
        let e: Vec<Tensor> = (0..3)
            .map(|k| ((&raw[k] - &mb[k]) / &tb[k]).exp())
            .collect();
        let sum = self.graph_sum(&e);
        &self.temperature * sum.log() + m
    }

    /// −Σ π log π per graph.
    pub fn entropy(&self) -> Tensor {
        self.stop_probability_and_entropy().1
    }

    /// π(Stop | s_b) and the entropy −Σ π log π per graph, from one log-softmax (what the sampler
    /// records for the mechanism metrics).
    pub fn stop_probability_and_entropy(&self) -> (Tensor, Tensor) {
        let lp = self.log_softmax();
        let plogp: Vec<Tensor> = lp.iter().map(|l| l.exp() * l).collect();
        (lp[0].exp().view([-1]), -self.graph_sum(&plogp))
    }

    /// log π(a_b | s_b) of one action per graph (rows relative to the graph).
    pub fn log_prob(&self, actions: &[Action]) -> Tensor {
        let pairs: Vec<(usize, Action)> = actions.iter().copied().enumerate().collect();
        self.log_probs_of(&pairs)
    }

    /// log π(a | s_b) of any (graph b, action) pairs, e.g. every legal action of every state.
    pub fn log_probs_of(&self, pairs: &[(usize, Action)]) -> Tensor {
        let lp = self.log_softmax();
        let flat = Tensor::cat(
            &[
                lp[0].flatten(0, -1),
                lp[1].flatten(0, -1),
                lp[2].flatten(0, -1),
            ],
            0,
        );
        let index: Vec<i64> = pairs.iter().map(|&(b, a)| self.flat_index(b, a)).collect();
        flat.index_select(0, &Tensor::from_slice(&index).to_device(flat.device()))
    }

    /// The masked logit Q(s_b, a_b) of one action per graph.
    pub fn taken(&self, actions: &[Action]) -> Tensor {
        self.flat_logits()
            .index_select(0, &self.flat_indices(actions))
    }

    /// A copy whose entries (s_b, a_b) are replaced by `values` (one per graph), for n-step backups.
    pub fn with_taken(&self, actions: &[Action], values: &Tensor) -> Self {
        let flat = self
            .flat_logits()
            .index_copy(0, &self.flat_indices(actions), values);
        let (b, n, e) = (
            self.stop.size()[0],
            self.add_node.size()[0],
            self.set_edge_attr.size()[0],
        );
        let parts = flat.split_with_sizes([b, n * ADD_COLS as i64, e * SET_COLS as i64], 0);
        ActionCategorical {
            stop: parts[0].view([b, 1]),
            add_node: parts[1].view([n, ADD_COLS as i64]),
            set_edge_attr: parts[2].view([e, SET_COLS as i64]),
            ..self.shallow_copy()
        }
    }

    /// The same categorical with its logits cut from the autograd graph.
    pub fn detach(&self) -> Self {
        ActionCategorical {
            stop: self.stop.detach(),
            add_node: self.add_node.detach(),
            set_edge_attr: self.set_edge_attr.detach(),
            ..self.shallow_copy()
        }
    }

    fn shallow_copy(&self) -> Self {
        ActionCategorical {
            stop: self.stop.shallow_clone(),
            add_node: self.add_node.shallow_clone(),
            set_edge_attr: self.set_edge_attr.shallow_clone(),
            temperature: self.temperature.shallow_clone(),
            node_offsets: self.node_offsets.clone(),
            edge_offsets: self.edge_offsets.clone(),
            node_graph: self.node_graph.shallow_clone(),
            edge_graph: self.edge_graph.shallow_clone(),
            node_slot: self.node_slot.shallow_clone(),
            edge_slot: self.edge_slot.shallow_clone(),
            max_nodes: self.max_nodes,
            max_edges: self.max_edges,
        }
    }

    fn flat_logits(&self) -> Tensor {
        Tensor::cat(
            &[
                self.stop.flatten(0, -1),
                self.add_node.flatten(0, -1),
                self.set_edge_attr.flatten(0, -1),
            ],
            0,
        )
    }

    fn flat_indices(&self, actions: &[Action]) -> Tensor {
        let index: Vec<i64> = actions
            .iter()
            .enumerate()
            .map(|(b, &a)| self.flat_index(b, a))
            .collect();
        Tensor::from_slice(&index).to_device(self.stop.device())
    }

    /// Position of graph b's action in the concatenation of the flattened Stop, AddNode, SetEdgeAttr.
    fn flat_index(&self, b: usize, action: Action) -> i64 {
        let (graphs, nodes) = (
            self.num_graphs() as usize,
            *self.node_offsets.last().unwrap_or(&0),
        );
        let ActionIndex { kind, row, col } = action.index();
        let i = match kind {
            ActionType::Stop => b,
            ActionType::AddNode => graphs + (self.node_offsets[b] + row) * ADD_COLS + col,
            ActionType::SetEdgeAttr => {
                graphs + nodes * ADD_COLS + (self.edge_offsets[b] + row) * SET_COLS + col
            }
        };
        i as i64
    }

    /// One action per graph by Gumbel-max: argmax of logit / T_b − ln(−ln U) over all its entries,
    /// with U ~ Uniform[0, 1) from libtorch's generator (seed it with `tch::manual_seed`).
    pub fn sample(&self) -> Vec<Action> {
        let scored: Vec<Vec<f32>> = self
            .scaled()
            .iter()
            .map(|s| {
                let score = gumbel_scores(s, &s.rand_like());
                Vec::<f32>::try_from(to_host(&score.flatten(0, -1))).expect("float logits")
            })
            .collect();
        (0..self.num_graphs() as usize)
            .map(|b| {
                let mut best = (scored[0][b], Action::Stop);
                let mut consider = |v: f32, a: Action| {
                    if v > best.0 {
                        best = (v, a);
                    }
                };
                let per_row = [
                    (
                        ActionType::AddNode,
                        &self.node_offsets,
                        ADD_COLS,
                        &scored[1],
                    ),
                    (
                        ActionType::SetEdgeAttr,
                        &self.edge_offsets,
                        SET_COLS,
                        &scored[2],
                    ),
                ];
                for (kind, offsets, cols, scores) in per_row {
                    for (row, r) in (offsets[b]..offsets[b + 1]).enumerate() {
                        for col in 0..cols {
                            let action = Action::from_index(ActionIndex { kind, row, col });
                            consider(
                                scores[r * cols + col],
                                action.expect("a column of this type"),
                            );
                        }
                    }
                }
                best.1
            })
            .collect()
    }
}

/// Gumbel-max scores s − ln(−ln U) of uniform draws U ∈ [0, 1).
///
/// U = 0 exactly (one float32 draw in 2²⁴, a few times per training run) would score its entry −∞:
/// where that entry is a state's only legal action (Stop on a full tree), a masked action would
/// win. U is raised to the smallest normal float instead, a noise of −ln(87.3) there.
fn gumbel_scores(s: &Tensor, u: &Tensor) -> Tensor {
    s - (-u.clamp_min(f64::from(f32::MIN_POSITIVE)).log()).log()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{random_trajectory, FragmentMdp, State};
    use crate::models::GraphTransformerGfn;
    use rand::SeedableRng;
    use tch::{nn, Device};

    fn setup(decoupled: bool) -> (FragmentMdp, Vec<State>, PolicyBatch, ActionCategorical) {
        tch::manual_seed(1);
        let vs = nn::VarStore::new(Device::Cpu);
        let net = GraphTransformerGfn::new(&vs.root());
        let mdp = FragmentMdp::bengio2021();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut states = vec![State::empty()];
        while states.len() < 10 {
            states.extend(
                random_trajectory(&mdp, &mut rng)
                    .states
                    .into_iter()
                    .skip(1)
                    .step_by(4),
            );
        }
        states.truncate(10);
        let batch = PolicyBatch::new(&mdp, &states);
        let out = tch::no_grad(|| net.forward(&batch));
        let cat = ActionCategorical::new(&out, &batch, decoupled);
        (mdp, states, batch, cat)
    }

    /// A draw of exactly 0 leaves a legal action's score finite, above a masked one's.
    #[test]
    fn a_zero_uniform_draw_keeps_the_score_finite() {
        let s = Tensor::from_slice(&[-1.9f32, MASKED_LOGIT as f32]);
        let u = Tensor::from_slice(&[0.0f32, 1.0 - f32::EPSILON]);
        let scores = Vec::<f32>::try_from(gumbel_scores(&s, &u)).unwrap();
        assert!(scores[0].is_finite() && scores[0] > scores[1], "{scores:?}");
    }

    #[test]
    fn masking_temperature_and_normalisation() {
        for decoupled in [false, true] {
            let (_, _, batch, cat) = setup(decoupled);
            let masked = Tensor::from_slice(&batch.add_node_mask)
                .view([-1, 72])
                .eq(0.0);
            let values = cat.add_node.masked_select(&masked);
            assert!(values.eq(MASKED_LOGIT).all().int64_value(&[]) == 1);
            let lp = cat.log_softmax();
            let total = cat.graph_sum(&[lp[0].exp(), lp[1].exp(), lp[2].exp()]);
            let err = (total - 1.0).abs().max().double_value(&[]);
            assert!(err < 1e-5, "{err}");
            for (b, &n) in batch.num_actions.iter().enumerate() {
                let t = cat.temperature.double_value(&[b as i64]) as f32;
                assert_eq!(
                    t,
                    if decoupled {
                        temperature_factor_f32(n)
                    } else {
                        1.0
                    }
                );
            }
            // The soft value is T log Σ exp(Q / T) over the legal entries (masked ones add ≈ 0).
            let v = cat.soft_value();
            let lse = |b: usize| -> f64 {
                let t = cat.temperature.double_value(&[b as i64]);
                let mut q: Vec<f64> = vec![cat.stop.double_value(&[b as i64, 0])];
                for r in batch.node_offsets[b]..batch.node_offsets[b + 1] {
                    q.extend((0..72).map(|c| cat.add_node.double_value(&[r as i64, c])));
                }
                for r in batch.edge_offsets[b]..batch.edge_offsets[b + 1] {
                    q.extend((0..12).map(|c| cat.set_edge_attr.double_value(&[r as i64, c])));
                }
                let m = q.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                m + t * q.iter().map(|x| ((x - m) / t).exp()).sum::<f64>().ln()
            };
            for b in 0..batch.num_graphs {
                assert!(
                    (v.double_value(&[b as i64]) - lse(b)).abs() < 1e-3,
                    "graph {b}"
                );
            }
            assert!(cat.entropy().min().double_value(&[]) >= 0.0);
        }
    }

    #[test]
    fn samples_are_legal_and_follow_the_policy() {
        let (mdp, states, _, cat) = setup(true);
        let mut counts = std::collections::HashMap::new();
        let draws = 3000;
        for _ in 0..draws {
            let actions = cat.sample();
            for (s, &a) in states.iter().zip(&actions) {
                assert!(mdp.check(s, a).is_ok(), "sampled an illegal action {a:?}");
            }
            *counts.entry(actions[1]).or_insert(0usize) += 1;
        }
        // Empirical frequencies of state 1 match π within sampling error.
        for (&a, &k) in &counts {
            let mut actions = vec![Action::Stop; states.len()];
            actions[1] = a;
            let p = cat.log_prob(&actions).double_value(&[1]).exp();
            let freq = k as f64 / draws as f64;
            let sd = (p * (1.0 - p) / draws as f64).sqrt();
            assert!((freq - p).abs() < 5.0 * sd + 2e-3, "{a:?}: {freq} vs {p}");
        }
    }
}
