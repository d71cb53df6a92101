//! Exact targets on fragment MDPs small enough to enumerate (a fragment subset, few nodes): the
//! distributions that trajectory balance and (decoupled) PCL must learn, by dynamic programming.
//!
//! Every path to a state has the same length (each step adds a node or sets one stem), so states
//! listed by depth are in topological order.
//!
//! * TB: the fixed point of the loss with the uniform backward policy P_B = 1 / n_back(s') of the
//!   reference: Z P_F(τ) = e^ℓ(x) Π_t P_B for every trajectory, i.e. P_F(s → s') = F(s') / (n_back(s') F(s))
//!   and P_F(Stop | s) = e^ℓ(s) / F(s), with F(s) = [Stop legal] e^ℓ(s) + Σ_s' F(s') / n_back(s').
//!   n_back counts parent *graphs* (the golden files'), so a labelled tree may count parents that,
//!   as labelled trees, are not its parents: P(x) ∝ e^ℓ(x) holds per graph (isomorphic trees
//!   summed), not per labelled tree. `reward_distribution` is that per-graph target's labelled form
//!   only when n_back matches the labelled parents.
//! * PCL: the soft-optimal policy of the deterministic, undiscounted MDP with reward ℓ(x) / α on
//!   Stop and per-state temperature T_s (1, or 1 / max(1, ln |A(s)|) when decoupled):
//!   Q(s, Stop) = ℓ(s) / α, Q(s, a) = V(s') otherwise, V(s) = T_s ln Σ_a exp(Q(s, a) / T_s),
//!   π(a | s) = exp((Q(s, a) − V(s)) / T_s) — the fixed point of the path-consistency loss.

use std::collections::HashMap;

use crate::env::{num_parents, temperature_divisor, Action, EnvError, FragmentMdp, State};

/// Every state reachable from the empty tree, with its legal actions and their successors.
#[derive(Debug, Clone)]
pub struct StateSpace {
    /// By depth: parents before children; `states[0]` is s0.
    pub states: Vec<State>,
    /// Per state, its legal actions (legal_actions order) and the successor's index (None for Stop).
    pub actions: Vec<Vec<(Action, Option<usize>)>>,
    index: HashMap<State, usize>,
}

/// The enumeration found more states than allowed: the MDP is not small.
#[derive(Debug, thiserror::Error)]
#[error("the MDP has more than {limit} states; restrict its fragments or size")]
pub struct TooManyStates {
    pub limit: usize,
}

impl StateSpace {
    /// Enumerates the MDP breadth-first, refusing more than `limit` states.
    pub fn enumerate(mdp: &FragmentMdp, limit: usize) -> Result<Self, TooManyStates> {
        let mut space = StateSpace {
            states: vec![State::empty()],
            actions: Vec::new(),
            index: HashMap::from([(State::empty(), 0)]),
        };
        let mut at = 0;
        while at < space.states.len() {
            let state = space.states[at].clone();
            let mut actions = Vec::new();
            for action in mdp.legal_actions(&state) {
                if action == Action::Stop {
                    actions.push((action, None));
                    continue;
                }
                let next = mdp
                    .step(&state, action)
                    .expect("legal_actions lists legal actions");
                let id = match space.index.get(&next) {
                    Some(&id) => id,
                    None => {
                        if space.states.len() == limit {
                            return Err(TooManyStates { limit });
                        }
                        space.index.insert(next.clone(), space.states.len());
                        space.states.push(next);
                        space.states.len() - 1
                    }
                };
                actions.push((action, Some(id)));
            }
            space.actions.push(actions);
            at += 1;
        }
        Ok(space)
    }

    pub fn len(&self) -> usize {
        self.states.len()
    }

    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// The index of `state`, if it is reachable.
    pub fn index_of(&self, state: &State) -> Option<usize> {
        self.index.get(state).copied()
    }

    /// Whether Stop is legal in state `i` (it is a terminal object x).
    pub fn is_terminal(&self, i: usize) -> bool {
        self.actions[i].iter().any(|(a, _)| *a == Action::Stop)
    }

    /// The probability of ending in each state (0 where Stop is illegal) under a policy given as
    /// per-state probabilities of `actions[i]`, by pushing the flow from s0 in topological order.
    pub fn terminal_distribution(&self, policy: &[Vec<f64>]) -> Vec<f64> {
        let mut flow = vec![0.0; self.len()];
        let mut ends = vec![0.0; self.len()];
        flow[0] = 1.0;
        for i in 0..self.len() {
            for ((_, next), p) in self.actions[i].iter().zip(&policy[i]) {
                match next {
                    Some(j) => flow[*j] += flow[i] * p,
                    None => ends[i] += flow[i] * p,
                }
            }
        }
        ends
    }

    /// The trajectory-balance target: P(x) ∝ exp(ℓ(x)) over terminal states.
    pub fn reward_distribution(&self, log_reward: &[f64]) -> Vec<f64> {
        let weights: Vec<f64> = (0..self.len())
            .map(|i| {
                if self.is_terminal(i) {
                    log_reward[i].exp()
                } else {
                    0.0
                }
            })
            .collect();
        let total: f64 = weights.iter().sum();
        weights.iter().map(|w| w / total).collect()
    }

    /// The fixed point of trajectory balance with P_B = 1 / n_back (see the module documentation),
    /// per state as probabilities of `actions[i]`, and ln Z.
    pub fn trajectory_balance_policy(&self, log_reward: &[f64]) -> (Vec<Vec<f64>>, f64) {
        let back: Vec<f64> = self
            .states
            .iter()
            .map(|s| 1.0 / num_parents(s).max(1) as f64)
            .collect();
        let mut flow = vec![0.0; self.len()];
        let mut policy = vec![Vec::new(); self.len()];
        for i in (0..self.len()).rev() {
            let w: Vec<f64> = self.actions[i]
                .iter()
                .map(|(_, next)| next.map_or(log_reward[i].exp(), |j| flow[j] * back[j]))
                .collect();
            flow[i] = w.iter().sum();
            policy[i] = w.iter().map(|x| x / flow[i]).collect();
        }
        (policy, flow[0].ln())
    }

    /// The soft-optimal policy of PCL with reward ℓ / α (see the module documentation), per state
    /// as probabilities of `actions[i]`, and V(s0).
    pub fn soft_optimal_policy(
        &self,
        log_reward: &[f64],
        alpha: f64,
        decoupled: bool,
    ) -> (Vec<Vec<f64>>, f64) {
        let mut value = vec![0.0; self.len()];
        let mut policy = vec![Vec::new(); self.len()];
        for i in (0..self.len()).rev() {
            let t = self.temperature(i, decoupled);
            let q: Vec<f64> = self.actions[i]
                .iter()
                .map(|(_, next)| next.map_or(log_reward[i] / alpha, |j| value[j]))
                .collect();
            let max = q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let v = max + t * q.iter().map(|x| ((x - max) / t).exp()).sum::<f64>().ln();
            policy[i] = q.iter().map(|x| ((x - v) / t).exp()).collect();
            value[i] = v;
        }
        (policy, value[0])
    }

    /// T_s: 1, or 1 / max(1, ln |A(s)|).
    pub fn temperature(&self, i: usize, decoupled: bool) -> f64 {
        if decoupled {
            1.0 / temperature_divisor(self.actions[i].len())
        } else {
            1.0
        }
    }
}

/// Total variation ½ Σ |p − q|.
pub fn total_variation(p: &[f64], q: &[f64]) -> f64 {
    0.5 * p.iter().zip(q).map(|(a, b)| (a - b).abs()).sum::<f64>()
}

/// A small MDP of the paper's fragments: `fragments` of the library, at most `max_frags` nodes.
pub fn small_mdp(fragments: &[usize], max_frags: usize) -> Result<FragmentMdp, EnvError> {
    FragmentMdp::bengio2021()
        .with_max_frags(max_frags)?
        .with_fragments(fragments)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn enumeration_agrees_with_the_mdp() {
        let mdp = small_mdp(&[1, 15, 7], 3).unwrap();
        let space = StateSpace::enumerate(&mdp, 100_000).unwrap();
        for (i, s) in space.states.iter().enumerate() {
            assert_eq!(space.actions[i].len(), mdp.num_actions(s));
            assert_eq!(space.index_of(s), Some(i));
            for (_, next) in &space.actions[i] {
                if let Some(j) = next {
                    assert!(*j > i, "children come after parents");
                }
            }
        }
        assert!(StateSpace::enumerate(&mdp, 10).is_err());
        // A uniform policy ends somewhere with probability 1.
        let uniform: Vec<Vec<f64>> = space
            .actions
            .iter()
            .map(|a| vec![1.0 / a.len() as f64; a.len()])
            .collect();
        let ends = space.terminal_distribution(&uniform);
        assert!((ends.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    /// With α = 1 and T = 1, the soft-optimal policy ends in x with probability ∝ n_paths(x) e^ℓ(x)
    /// (MaxEnt RL on a DAG), and V(s0) = ln Σ_x n_paths(x) e^ℓ(x).
    #[test]
    fn soft_optimum_counts_paths() {
        let mdp = small_mdp(&[1, 15], 3).unwrap();
        let space = StateSpace::enumerate(&mdp, 100_000).unwrap();
        let log_reward: Vec<f64> = (0..space.len()).map(|i| (i % 5) as f64 * 0.3).collect();
        let mut paths = vec![0.0; space.len()];
        paths[0] = 1.0;
        for i in 0..space.len() {
            for (_, next) in &space.actions[i] {
                if let Some(j) = next {
                    paths[*j] += paths[i];
                }
            }
        }
        let (policy, v0) = space.soft_optimal_policy(&log_reward, 1.0, false);
        let ends = space.terminal_distribution(&policy);
        let weights: Vec<f64> = (0..space.len())
            .map(|i| {
                if space.is_terminal(i) {
                    paths[i] * log_reward[i].exp()
                } else {
                    0.0
                }
            })
            .collect();
        let z: f64 = weights.iter().sum();
        assert!((v0 - z.ln()).abs() < 1e-9);
        for (e, w) in ends.iter().zip(&weights) {
            assert!((e - w / z).abs() < 1e-9);
        }
    }
}
