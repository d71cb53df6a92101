//! Tabular regularised MDPs: the regularisers of the policy simplex and their decoupled forms
//! (`regularizers`, plain f64), exact soft value iteration and soft policy evaluation for any finite MDP,
//! the sampled soft Q-learning of the paper's Algorithm 1, and the paper's toy MDPs with their closed
//! forms (toy-and-hypergrid.md §2-5).
//!
//! Decoupling needs no flag here: solving with `Decoupled(r)` instead of `r` gives every state the
//! temperature τ / L(Ω, A(s)) (the exact range, e.g. τ / ln |A(s)| for entropy).

pub mod hypergrid;
mod mdp;
mod q_learning;
pub mod regularizers;
pub mod toy;

pub use mdp::{
    evaluate_episode_length, soft_value_iteration, FiniteMdp, Solution, SolveOptions, Transition,
};
pub use q_learning::soft_q_learning;
