//! Trajectories (states and actions of an episode) and the uniform random policy that samples them.

use rand::Rng;

use super::{Action, FragmentMdp, State};

/// A finished episode: the states s0..s_T and the action taken in each (the last is Stop).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Trajectory {
    pub states: Vec<State>,
    pub actions: Vec<Action>,
}

impl Trajectory {
    /// The terminal object s_T, the state on which Stop was taken.
    pub fn terminal(&self) -> &State {
        self.states.last().expect("a trajectory has at least s0")
    }
}

/// Samples an episode from s0 with the uniform random policy: each step picks one of the |A(s)| legal
/// actions with probability 1 / |A(s)|, until Stop.
pub fn random_trajectory(mdp: &FragmentMdp, rng: &mut impl Rng) -> Trajectory {
    let mut states = vec![State::empty()];
    let mut actions = Vec::new();
    loop {
        let state = states.last().expect("states is never empty");
        let legal = mdp.legal_actions(state);
        let action = legal[rng.gen_range(0..legal.len())];
        actions.push(action);
        if action == Action::Stop {
            return Trajectory { states, actions };
        }
        let next = mdp
            .step(state, action)
            .expect("an action drawn from legal_actions is legal");
        states.push(next);
    }
}
