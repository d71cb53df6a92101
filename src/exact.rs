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
//!
//! Why PCL prefers large trees (objectives.md §3): with T_s = 1, V(s) = ln Σ_{x below s}
//! n(s → x) e^{ℓ(x)/α}, so the soft-optimal PCL policy ends in x with probability
//! P(x) = n(x) e^{ℓ(x)/α} / Σ_y n(y) e^{ℓ(y)/α} = n(x) r(x)^{β/α} / Z, where n(x) is x's number of
//! construction orders ([`StateSpace::construction_orders`]): the action sequences from s0 that
//! build it. A tree of k nodes is built by interleaving its k − 1 AddNode and 2(k − 1)
//! SetEdgeAttr actions in any order its parents allow, so n(x) grows faster than exponentially
//! with the size (C–C: 2; a three-node chain: 40), and the policy is drawn to large trees through
//! states with many actions. TB's fixed point targets r(x)^β, whatever n(x).
//! Decoupling replaces the bonus ln Σ_a e^{Q(s,a)} − max_a Q(s, a) ≤ ln |A(s)| of each state by
//! T_s ln Σ_a e^{Q(s,a)/T_s} − max_a Q(s, a) ≤ T_s ln |A(s)| = ln |A(s)| / max(1, ln |A(s)|) ≤ 1:
//! there is no closed form then, but k equally good continuations weigh k^{T_s} ≤ e instead of k,
//! so a construction step adds at most one nat to a tree's log-weight instead of up to ln |A(s)|.

use std::collections::HashMap;

use crate::chem::ChemError;
use crate::env::{
    num_parents, temperature_divisor, Action, EnvError, FragmentMdp, MoleculeBuilder, State,
};
use crate::reward::{log_reward, score_prepared, Objective, Prepared, ScorerError};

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

/// Why a space's molecules could not be scored.
#[derive(Debug, thiserror::Error)]
pub enum ScoreError {
    #[error(transparent)]
    Chem(#[from] ChemError),
    #[error(transparent)]
    Scorer(#[from] ScorerError),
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
    /// per-state probabilities of `actions[i]`.
    pub fn terminal_distribution(&self, policy: &[Vec<f64>]) -> Vec<f64> {
        self.flow(policy).1
    }

    /// The flow through each state and the flow that stops there, pushed from s0 in topological
    /// order.
    fn flow(&self, policy: &[Vec<f64>]) -> (Vec<f64>, Vec<f64>) {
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
        (flow, ends)
    }

    /// Per state, its number of construction orders n(s): the action sequences from s0 that reach
    /// it (as a float: it overflows integers on larger MDPs).
    pub fn construction_orders(&self) -> Vec<f64> {
        let mut orders = vec![0.0; self.len()];
        orders[0] = 1.0;
        for i in 0..self.len() {
            for (_, next) in &self.actions[i] {
                if let Some(j) = *next {
                    orders[j] += orders[i];
                }
            }
        }
        orders
    }

    /// What `policy` makes, against the target r(x)^β / Z over molecules (`molecules`): the
    /// distribution of its molecules' sizes, the mean ln |A(s)| over the states its trajectories
    /// visit (Σ_s P(visit s) ln |A(s)| / Σ_s P(visit s), the batch metric `ln_actions` in
    /// expectation), and the total variation to the target over molecules and over trees
    /// (e^ℓ / Z, `log_reward` per state).
    pub fn profile(
        &self,
        policy: &[Vec<f64>],
        molecules: &Molecules,
        log_reward: &[f64],
    ) -> PolicyProfile {
        let (visits, ends) = self.flow(policy);
        let max = self.states.iter().map(State::num_nodes).max().unwrap_or(0);
        let mut sizes = vec![0.0; max];
        let mut made = vec![0.0; molecules.target.len()];
        let mut invalid = 0.0;
        for (i, &p) in ends.iter().enumerate() {
            if p == 0.0 {
                continue;
            }
            sizes[self.states[i].num_nodes() - 1] += p;
            match molecules.of_state[i] {
                Some(m) => made[m] += p,
                None => invalid += p,
            }
        }
        let ln_actions = visits
            .iter()
            .zip(&self.actions)
            .map(|(v, a)| v * (a.len() as f64).ln())
            .sum::<f64>()
            / visits.iter().sum::<f64>();
        PolicyProfile {
            sizes,
            ln_actions,
            total_variation: total_variation(&made, &molecules.target) + 0.5 * invalid,
            total_variation_trees: total_variation(&ends, &self.reward_distribution(log_reward)),
            mean_reward: made.iter().zip(&molecules.reward).map(|(p, r)| p * r).sum(),
        }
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

/// The molecules of an enumerated MDP's terminal trees: which molecule each state makes (by
/// canonical SMILES; None for a state that is not terminal or not a valid molecule), and per
/// molecule its flat reward r and target probability r^β / Z.
#[derive(Debug, Clone)]
pub struct Molecules {
    pub of_state: Vec<Option<usize>>,
    pub reward: Vec<f64>,
    pub target: Vec<f64>,
    /// Per state, ℓ as training has it ([`log_reward`]): β ln r of its molecule, the illegal
    /// reward where it makes none (the value the DP uses where Stop is legal).
    pub log_reward: Vec<f64>,
}

impl Molecules {
    /// From each state's (canonical SMILES, flat reward) where it is a terminal valid molecule, with
    /// ℓ = β ln r.
    pub fn new(scored: &[Option<(String, f64)>], beta: f64) -> Molecules {
        let mut index: HashMap<&str, usize> = HashMap::new();
        let mut reward = Vec::new();
        let of_state: Vec<Option<usize>> = scored
            .iter()
            .map(|s| {
                s.as_ref().map(|(smiles, r)| {
                    *index.entry(smiles.as_str()).or_insert_with(|| {
                        reward.push(*r);
                        reward.len() - 1
                    })
                })
            })
            .collect();
        let log_reward = of_state
            .iter()
            .map(|m: &Option<usize>| f64::from(log_reward(m.map(|m| reward[m]), beta)))
            .collect();
        let log: Vec<f64> = reward.iter().map(|r: &f64| beta * r.ln()).collect();
        let max = log.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let weights: Vec<f64> = log.iter().map(|l| (l - max).exp()).collect();
        let z: f64 = weights.iter().sum();
        Molecules {
            of_state,
            reward,
            target: weights.iter().map(|w| w / z).collect(),
            log_reward,
        }
    }
}

impl Molecules {
    /// The molecule of every terminal tree of `space`, scored under `objective` (ℓ = β ln r).
    pub fn score(
        mdp: &FragmentMdp,
        space: &StateSpace,
        objective: &Objective,
        beta: f64,
    ) -> Result<Molecules, ScoreError> {
        let builder = MoleculeBuilder::new(mdp.library())?;
        let terminals: Vec<usize> = (0..space.len()).filter(|&i| space.is_terminal(i)).collect();
        let preparer = objective.preparer();
        let prepared: Vec<Prepared> = terminals
            .iter()
            .map(|&i| {
                builder
                    .canonical_smiles(&space.states[i])
                    .map(|(mol, smiles)| preparer.prepare(&mol, smiles))
                    .map_err(|e| e.to_string())
            })
            .collect();
        let mut scored = vec![None; space.len()];
        for (&i, s) in terminals
            .iter()
            .zip(score_prepared(objective, prepared, 256)?.0)
        {
            // A molecule an external scorer rejected is worth what an invalid tree is.
            scored[i] = s
                .ok()
                .filter(|s| s.failure.is_none())
                .map(|s| (s.smiles, f64::from(s.reward)));
        }
        Ok(Molecules::new(&scored, beta))
    }

    /// The target r^β / Z itself as a profile: its sizes (each molecule at the size of its
    /// smallest tree: trees of several sizes can make one molecule) and expected reward.
    pub fn target_profile(&self, space: &StateSpace) -> PolicyProfile {
        let max = space.states.iter().map(State::num_nodes).max().unwrap_or(0);
        let mut size = vec![usize::MAX; self.target.len()];
        for (i, m) in self.of_state.iter().enumerate() {
            if let Some(m) = *m {
                size[m] = size[m].min(space.states[i].num_nodes());
            }
        }
        let mut sizes = vec![0.0; max];
        for (p, n) in self.target.iter().zip(&size) {
            sizes[n - 1] += p;
        }
        PolicyProfile {
            sizes,
            ln_actions: f64::NAN,
            total_variation: 0.0,
            total_variation_trees: f64::NAN,
            mean_reward: self
                .target
                .iter()
                .zip(&self.reward)
                .map(|(p, r)| p * r)
                .sum(),
        }
    }
}

/// What an exact policy makes (see [`StateSpace::profile`]).
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyProfile {
    /// Entry n − 1: the probability of a molecule of n fragments.
    pub sizes: Vec<f64>,
    /// The mean ln |A(s)| over visited states.
    pub ln_actions: f64,
    /// TV between the policy's distribution over molecules and r(x)^β / Z (mass on trees that are
    /// not valid molecules counts fully).
    pub total_variation: f64,
    /// TV between its distribution over terminal trees and e^ℓ(x) / Z over trees: the distance
    /// that ignores how many trees make each molecule (which biases every method alike).
    pub total_variation_trees: f64,
    /// E[r(x)], the expected flat reward.
    pub mean_reward: f64,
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
        let paths = space.construction_orders();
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

    /// The closed form P(x) = n(x) e^{ℓ(x)/α} / Z on a case counted by hand: fragments C (1 stem)
    /// and C=C (2 stems), at most 3 nodes. {C} has 1 construction order; C–C has 2 (AddNode,
    /// AddNode, then its two sides in either order); the chain C–(C=C)–C has 40 (after AddNode ×2,
    /// the third AddNode and the 4 SetEdgeAttr in any order that puts that AddNode before its own
    /// edge's 2 sides: 5! / 3).
    #[test]
    fn soft_optimal_pcl_samples_construction_orders_times_the_reward() {
        use crate::env::Side;
        let mdp = small_mdp(&[1, 15], 3).unwrap();
        let space = StateSpace::enumerate(&mdp, 100_000).unwrap();
        let build = |actions: &[Action]| {
            let state = actions
                .iter()
                .fold(State::empty(), |s, a| mdp.step(&s, *a).unwrap());
            space.index_of(&state).unwrap()
        };
        let add = |source, fragment| Action::AddNode { source, fragment };
        let set = |edge, side, stem| Action::SetEdgeAttr { edge, side, stem };
        let (u, v) = (Side::U, Side::V);
        let single = build(&[add(0, 1)]);
        let pair = build(&[add(0, 1), add(0, 1), set(0, u, 0), set(0, v, 0)]);
        let chain = build(&[
            add(0, 1),
            add(0, 15),
            set(0, u, 0),
            set(0, v, 0),
            add(1, 1),
            set(1, u, 1),
            set(1, v, 0),
        ]);
        let orders = space.construction_orders();
        assert_eq!(
            [orders[single], orders[pair], orders[chain]],
            [1.0, 2.0, 40.0]
        );
        let log_reward: Vec<f64> = (0..space.len()).map(|i| (i % 7) as f64 * 0.4).collect();
        for alpha in [0.5, 1.0, 4.0] {
            let (policy, _) = space.soft_optimal_policy(&log_reward, alpha, false);
            let p = space.terminal_distribution(&policy);
            for (x, n) in [(pair, 2.0), (chain, 40.0)] {
                let expected = n * ((log_reward[x] - log_reward[single]) / alpha).exp();
                let got = p[x] / p[single];
                assert!(
                    (got / expected - 1.0).abs() < 1e-9,
                    "α {alpha}: {got} vs {expected}"
                );
            }
        }
    }

    /// A profile's numbers on the same MDP: sizes sum to one, and when each molecule is one tree the
    /// two total variations are one.
    #[test]
    fn profiles_add_up() {
        let mdp = small_mdp(&[1, 15], 3).unwrap();
        let space = StateSpace::enumerate(&mdp, 100_000).unwrap();
        // One "molecule" per terminal state, reward 1 + (i mod 3).
        let scored: Vec<Option<(String, f64)>> = (0..space.len())
            .map(|i| {
                space
                    .is_terminal(i)
                    .then(|| (i.to_string(), 1.0 + (i % 3) as f64))
            })
            .collect();
        let molecules = Molecules::new(&scored, 2.0);
        let log_reward: Vec<f64> = scored
            .iter()
            .map(|s| s.as_ref().map_or(0.0, |(_, r)| 2.0 * r.ln()))
            .collect();
        let target = space.reward_distribution(&log_reward);
        let uniform: Vec<Vec<f64>> = space
            .actions
            .iter()
            .map(|a| vec![1.0 / a.len() as f64; a.len()])
            .collect();
        let profile = space.profile(&uniform, &molecules, &log_reward);
        assert!((profile.sizes.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(profile.total_variation > 0.0 && profile.total_variation < 1.0);
        let (tb, _) = space.trajectory_balance_policy(&log_reward);
        let ends = space.terminal_distribution(&tb);
        let tb_profile = space.profile(&tb, &molecules, &log_reward);
        let tv = total_variation(&ends, &target);
        assert_eq!(tb_profile.total_variation_trees, tv);
        assert!(
            (tb_profile.total_variation - tv).abs() < 1e-12,
            "per tree and per molecule agree when each molecule is one tree"
        );
    }
}
