//! The forward masks of a state and |A(s)| by closed form (fragment-mdp.md §4-5), and the decoupled
//! temperature τ / max(1, ln |A(s)|).

use super::{FragmentMdp, State, MAX_STEMS, NUM_FRAGMENTS};

/// The three forward masks of a state, shaped like the policy's logits (fragment-mdp.md §4):
/// Stop (1), AddNode (one row of 72 per node, or the dummy row of the empty tree) and SetEdgeAttr
/// (one row of 12 per edge: columns 0..6 for u's stems, 6..12 for v's).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Masks {
    pub stop: bool,
    pub add_node: Vec<[bool; NUM_FRAGMENTS]>,
    pub set_edge_attr: Vec<[bool; 2 * MAX_STEMS]>,
}

impl Masks {
    /// Number of legal actions: the 1-entries of all three masks.
    pub fn count(&self) -> usize {
        let ones = |row: &[bool]| row.iter().filter(|&&b| b).count();
        usize::from(self.stop)
            + self.add_node.iter().map(|r| ones(r)).sum::<usize>()
            + self.set_edge_attr.iter().map(|r| ones(r)).sum::<usize>()
    }
}

impl FragmentMdp {
    /// The forward masks of `state`.
    pub fn masks(&self, state: &State) -> Masks {
        let add_node = if state.is_empty() {
            vec![self.allowed_row()]
        } else {
            (0..state.num_nodes())
                .map(|i| {
                    if self.can_grow(state, i) {
                        self.allowed_row()
                    } else {
                        [false; NUM_FRAGMENTS]
                    }
                })
                .collect()
        };
        let set_edge_attr = state
            .edges()
            .iter()
            .map(|e| {
                let mut row = [false; 2 * MAX_STEMS];
                for (offset, node, attach) in [(0, e.u, e.u_attach), (MAX_STEMS, e.v, e.v_attach)] {
                    if attach.is_none() {
                        let node = usize::from(node);
                        let used = state.used_stems(node);
                        for k in 0..self.stems_of(state, node) {
                            row[offset + k] = used & (1 << k) == 0;
                        }
                    }
                }
                row
            })
            .collect();
        Masks {
            stop: self.can_stop(state),
            add_node,
            set_edge_attr,
        }
    }

    /// |A(s)| by the closed form of fragment-mdp.md §5, without building the masks:
    /// [Stop legal] + F · #{i : degree(i) < stems(v(i))} + Σ_edges Σ_unset sides #free stems, with
    /// F = 72 the fragments AddNode may add.
    pub fn num_actions(&self, state: &State) -> usize {
        let f = self.num_allowed();
        if state.is_empty() {
            return f;
        }
        let growable = (0..state.num_nodes())
            .filter(|&i| self.can_grow(state, i))
            .count();
        let free = |node: u8| {
            let node = usize::from(node);
            self.stems_of(state, node) - state.used_stems(node).count_ones() as usize
        };
        let pending: usize = state
            .edges()
            .iter()
            .map(|e| {
                e.u_attach.map_or_else(|| free(e.u), |_| 0)
                    + e.v_attach.map_or_else(|| free(e.v), |_| 0)
            })
            .sum();
        usize::from(self.can_stop(state)) + f * growable + pending
    }
}

/// max(1, ln |A(s)|): the divisor of the decoupled temperature (1 for |A(s)| ≤ e, and for 0 actions).
pub fn temperature_divisor(num_actions: usize) -> f64 {
    (num_actions as f64).ln().max(1.0)
}

/// The decoupled per-state temperature τ_s = τ / max(1, ln |A(s)|) (the paper's Ω / L(Ω, A) for the
/// entropy regulariser, whose range over |A| actions is ln |A|).
pub fn decoupled_temperature(tau: f64, num_actions: usize) -> f64 {
    tau / temperature_divisor(num_actions)
}

/// 1 / max(1, ln |A(s)|) exactly as the reference computes it in float32: ln in float64 rounded to
/// float32, clamped at 1, then a float32 division (bit-exact with the golden `temp_factor`).
pub fn temperature_factor_f32(num_actions: usize) -> f32 {
    1.0f32 / ((num_actions as f64).ln() as f32).max(1.0)
}
