//! The paper's mechanism, measured per batch: plain soft Q-learning puts an entropy bonus of up to
//! ln |A(s)| on every state, so its policy is drawn through states with many actions ("hubs") and
//! toward large molecules; decoupling (τ / max(1, ln |A(s)|)) bounds that bonus. These numbers show
//! whether a run's sampler does that: where it goes (ln |A(s)| of the states it visits and of those
//! where it takes each kind of action), when it stops (π(Stop | s) per tree size), what it makes
//! (fragments per molecule), and how its entropy grows with ln |A(s)|.
//!
//! All of it comes from the batch the sampler drew and the categorical it drew from: no extra
//! forward pass.

use serde::{Deserialize, Serialize};

use super::sampler::SampledBatch;
use crate::env::{Action, FragmentMdp};

/// The bins of `entropy_by_ln_actions`: ln |A(s)| in [k, k + 1) for k = 0..LN_ACTION_BINS (the last
/// bin takes everything above; |A(s)| ≤ 1 + 72 · 8 + 8 · 12 < e^7).
pub const LN_ACTION_BINS: usize = 7;

/// One batch's mechanism metrics (flattened into a metrics.jsonl line). Means are over the batch's
/// visited states, every (state, action) pair of every trajectory, the Stop state included; a
/// mean over no state is null.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Mechanism {
    /// Mean ln |A(s)| over the visited states.
    pub ln_actions: Option<f64>,
    /// Mean ln |A(s)| over the states where the policy took Stop, AddNode, SetEdgeAttr.
    pub ln_actions_stop: Option<f64>,
    pub ln_actions_add_node: Option<f64>,
    pub ln_actions_set_edge: Option<f64>,
    /// Entry n − 1, n = 1..=max_frags: the mean π(Stop | s) over the visited states of n nodes where
    /// stopping is a choice (Stop legal and not the only legal action).
    pub stop_prob_by_size: Vec<Option<f64>>,
    /// Entry n − 1: the share of the batch's molecules with n fragments.
    pub frags_distribution: Vec<f64>,
    /// Mean entropy H(π(·|s)) of the sampling policy (nats, at its sampling temperature).
    pub entropy: Option<f64>,
    /// Mean H(π(·|s)) / ln |A(s)| over the visited states with |A(s)| ≥ 2: 1 is the uniform policy,
    /// 0 a deterministic one.
    pub entropy_ratio: Option<f64>,
    /// Entry k: the mean H(π(·|s)) over the visited states with ln |A(s)| in [k, k + 1) (see
    /// [`LN_ACTION_BINS`]).
    pub entropy_by_ln_actions: Vec<Option<f64>>,
}

/// A running mean that is null when empty.
#[derive(Debug, Clone, Copy, Default)]
struct Mean {
    sum: f64,
    count: usize,
}

impl Mean {
    fn add(&mut self, x: f64) {
        self.sum += x;
        self.count += 1;
    }

    fn get(self) -> Option<f64> {
        (self.count > 0).then(|| self.sum / self.count as f64)
    }
}

impl Mechanism {
    /// The metrics of a batch sampled with its policy recorded (`sample_batch`).
    pub fn measure(mdp: &FragmentMdp, batch: &SampledBatch) -> Mechanism {
        let max = mdp.max_frags();
        let [mut visited, mut stop, mut add, mut set, mut entropy, mut ratio] =
            [Mean::default(); 6];
        let mut stop_by_size = vec![Mean::default(); max];
        let mut entropy_by_bin = [Mean::default(); LN_ACTION_BINS];
        let mut sizes = vec![0usize; max];
        for (t, policy) in batch.trajectories.iter().zip(&batch.policy) {
            let n = t.terminal().num_nodes();
            if (1..=max).contains(&n) {
                sizes[n - 1] += 1;
            }
            for ((s, a), p) in t.states.iter().zip(&t.actions).zip(policy) {
                let ln_a = (mdp.num_actions(s) as f64).ln();
                visited.add(ln_a);
                match a {
                    Action::Stop => &mut stop,
                    Action::AddNode { .. } => &mut add,
                    Action::SetEdgeAttr { .. } => &mut set,
                }
                .add(ln_a);
                entropy.add(p.entropy);
                if ln_a >= 2f64.ln() {
                    ratio.add(p.entropy / ln_a);
                }
                entropy_by_bin[(ln_a.max(0.0) as usize).min(LN_ACTION_BINS - 1)].add(p.entropy);
                if mdp.can_stop(s) && ln_a > 0.0 {
                    stop_by_size[s.num_nodes() - 1].add(p.stop);
                }
            }
        }
        let molecules = batch.trajectories.len().max(1) as f64;
        Mechanism {
            ln_actions: visited.get(),
            ln_actions_stop: stop.get(),
            ln_actions_add_node: add.get(),
            ln_actions_set_edge: set.get(),
            stop_prob_by_size: stop_by_size.into_iter().map(Mean::get).collect(),
            frags_distribution: sizes.iter().map(|&c| c as f64 / molecules).collect(),
            entropy: entropy.get(),
            entropy_ratio: ratio.get(),
            entropy_by_ln_actions: entropy_by_bin.into_iter().map(Mean::get).collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{Side, State, Trajectory};
    use crate::train::sampler::StepPolicy;

    /// A hand-made batch on the fragments C (1 stem) and C=C (2 stems): the single C, stopped at
    /// once, and C–C built by AddNode, AddNode, two SetEdgeAttr and Stop.
    #[test]
    fn a_hand_made_batch_gives_its_hand_computed_numbers() {
        let mdp = FragmentMdp::bengio2021()
            .with_max_frags(3)
            .unwrap()
            .with_fragments(&[1, 15])
            .unwrap();
        let c = |source| Action::AddNode {
            source,
            fragment: 1,
        };
        let set = |side| Action::SetEdgeAttr {
            edge: 0,
            side,
            stem: 0,
        };
        let run = |actions: Vec<Action>| {
            let mut states = vec![State::empty()];
            for a in &actions[..actions.len() - 1] {
                let next = mdp.step(states.last().unwrap(), *a).unwrap();
                states.push(next);
            }
            Trajectory { states, actions }
        };
        let single = run(vec![c(0), Action::Stop]);
        let pair = run(vec![c(0), c(0), set(Side::U), set(Side::V), Action::Stop]);
        let p = |stop, entropy| StepPolicy { stop, entropy };
        let batch = SampledBatch {
            policy: vec![
                vec![p(0.0, 0.5), p(0.25, 1.0)],
                vec![
                    p(0.0, 0.5),
                    p(0.75, 1.0),
                    p(0.0, 0.6),
                    p(0.0, 0.0),
                    p(1.0, 0.0),
                ],
            ],
            trajectories: vec![single, pair],
        };
        let m = Mechanism::measure(&mdp, &batch);
        // |A|: s0 2 (two fragments); {C} 1 + 2 (Stop, AddNode on node 0 × 2 fragments) = 3;
        // C–C pending both sides 2; one side pending 1; complete C–C: Stop only, 1.
        let (ln2, ln3) = (2f64.ln(), 3f64.ln());
        let close = |a: Option<f64>, b: f64| assert!((a.unwrap() - b).abs() < 1e-12, "{a:?} {b}");
        close(m.ln_actions, (ln2 + ln3 + ln2 + ln3 + ln2) / 7.0);
        close(m.ln_actions_stop, ln3 / 2.0);
        close(m.ln_actions_add_node, (ln2 + ln2 + ln3) / 3.0);
        close(m.ln_actions_set_edge, ln2 / 2.0);
        // Stopping is a choice at {C} (twice, 0.25 and 0.75); at the complete C–C it is forced.
        assert_eq!(m.stop_prob_by_size, [Some(0.5), None, None]);
        assert_eq!(m.frags_distribution, [0.5, 0.5, 0.0]);
        close(m.entropy, (0.5 + 1.0 + 0.5 + 1.0 + 0.6 + 0.0 + 0.0) / 7.0);
        // |A| ≥ 2: s0 twice, {C} twice, the pending C–C.
        close(
            m.entropy_ratio,
            (0.5 / ln2 + 1.0 / ln3 + 0.5 / ln2 + 1.0 / ln3 + 0.6 / ln2) / 5.0,
        );
        // ln |A| in [0, 1): ln 1 and ln 2 (s0, pending states, the last); [1, 2): ln 3 ({C}).
        close(
            m.entropy_by_ln_actions[0],
            (0.5 + 0.5 + 0.6 + 0.0 + 0.0) / 5.0,
        );
        close(m.entropy_by_ln_actions[1], 1.0);
        assert!(m.entropy_by_ln_actions[2..].iter().all(Option::is_none));
    }
}
