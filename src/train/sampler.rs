//! On-policy sampling: a batch of complete trajectories from the sampling model, all advancing
//! together through the network.

use crate::device::to_host;
use crate::env::{Action, FragmentMdp, PolicyBatch, State, Trajectory};
use tch::{Kind, Tensor};

use crate::models::{ActionCategorical, GraphTransformerGfn};

/// A sampled batch and, per trajectory and step, what the sampling policy was at that state.
#[derive(Debug, Clone)]
pub struct SampledBatch {
    pub trajectories: Vec<Trajectory>,
    /// `policy[i][t]`: the policy at `trajectories[i].states[t]` (empty when not recorded).
    pub policy: Vec<Vec<StepPolicy>>,
}

/// The sampling policy at one visited state: π(Stop | s) and its entropy H(π(·|s)) in nats, at
/// the sampling temperature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepPolicy {
    pub stop: f64,
    pub entropy: f64,
}

/// Samples `n` complete trajectories from s0 with `net` (the sampling model), all unfinished
/// trajectories advancing together: each step encodes their current states as one batch, runs the
/// network once on its distinct states, and draws one action per state by Gumbel-max at
/// temperature 1 or, when `decoupled`, 1 / max(1, ln |A(s)|) (fragment-mdp.md §6). Masks make every
/// sampled action legal, so every trajectory ends with Stop in at most 26 steps.
pub fn sample_trajectories(
    net: &GraphTransformerGfn,
    mdp: &FragmentMdp,
    n: usize,
    decoupled: bool,
) -> Vec<Trajectory> {
    sample(net, mdp, n, decoupled, false).trajectories
}

/// [`sample_trajectories`], recording the policy at every visited state from the categorical the
/// actions are drawn from: no extra forward pass, and the same random stream, so the same
/// trajectories.
pub fn sample_batch(
    net: &GraphTransformerGfn,
    mdp: &FragmentMdp,
    n: usize,
    decoupled: bool,
) -> SampledBatch {
    sample(net, mdp, n, decoupled, true)
}

fn sample(
    net: &GraphTransformerGfn,
    mdp: &FragmentMdp,
    n: usize,
    decoupled: bool,
    record: bool,
) -> SampledBatch {
    let mut trajectories: Vec<Trajectory> = (0..n)
        .map(|_| Trajectory {
            states: vec![State::empty()],
            actions: Vec::new(),
        })
        .collect();
    let mut policy = vec![Vec::new(); n];
    let mut active: Vec<usize> = (0..n).collect();
    while !active.is_empty() {
        let states: Vec<State> = active
            .iter()
            .map(|&i| {
                trajectories[i]
                    .states
                    .last()
                    .expect("a trajectory has s0")
                    .clone()
            })
            .collect();
        let batch = PolicyBatch::new(mdp, &states);
        let (actions, recorded) = tch::no_grad(|| {
            let out = net.forward_distinct(&states, &batch);
            let categorical = ActionCategorical::new(&out, &batch, decoupled);
            let recorded = record.then(|| step_policies(&categorical));
            (categorical.sample(), recorded)
        });
        if let Some(recorded) = recorded {
            for (&i, p) in active.iter().zip(recorded) {
                policy[i].push(p);
            }
        }
        let mut still = Vec::with_capacity(active.len());
        for ((&i, state), action) in active.iter().zip(&states).zip(actions) {
            let t = &mut trajectories[i];
            t.actions.push(action);
            if action == Action::Stop {
                continue;
            }
            let next = mdp
                .step(state, action)
                .expect("the masks allow only legal actions");
            t.states.push(next);
            still.push(i);
        }
        active = still;
    }
    SampledBatch {
        trajectories,
        policy,
    }
}

/// π(Stop | s) and H(π(·|s)) of every state of the categorical, on the CPU.
fn step_policies(categorical: &ActionCategorical) -> Vec<StepPolicy> {
    let (stop, entropy) = categorical.stop_probability_and_entropy();
    let to_vec = |t: Tensor| {
        Vec::<f64>::try_from(to_host(&t.to_kind(Kind::Double))).expect("a float vector")
    };
    to_vec(stop)
        .into_iter()
        .zip(to_vec(entropy))
        .map(|(stop, entropy)| StepPolicy { stop, entropy })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{nn::VarStore, Device};

    #[test]
    fn sampled_trajectories_are_complete_and_legal() {
        tch::manual_seed(4);
        let vs = VarStore::new(Device::Cpu);
        let net = GraphTransformerGfn::new(&vs.root());
        let mdp = FragmentMdp::bengio2021();
        for decoupled in [false, true] {
            let trajs = sample_trajectories(&net, &mdp, 16, decoupled);
            assert_eq!(trajs.len(), 16);
            for t in &trajs {
                assert_eq!(t.states.len(), t.actions.len());
                assert!(t.actions.len() <= 26);
                assert_eq!(*t.actions.last().unwrap(), Action::Stop);
                assert!(mdp.can_stop(t.terminal()));
                for (s, a) in t.states.iter().zip(&t.actions) {
                    assert!(mdp.check(s, *a).is_ok());
                }
            }
        }
    }
}
