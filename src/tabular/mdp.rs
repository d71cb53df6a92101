//! Finite regularised MDPs: soft value iteration (exact, any regulariser) and the expected episode
//! length of a policy.

use crate::tabular::regularizers::Regularizer;

/// The outcome of an action: its reward and the distribution of the next state (empty: the episode
/// ends).
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    pub reward: f64,
    pub next: Vec<(usize, f64)>,
}

impl Transition {
    /// A deterministic transition to `next` (`None`: the episode ends).
    pub fn to(next: Option<usize>, reward: f64) -> Self {
        Transition {
            reward,
            next: next.map(|s| vec![(s, 1.0)]).unwrap_or_default(),
        }
    }
}

/// A finite MDP: for each state, its legal actions and what each does. A state without actions is
/// terminal (value 0).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FiniteMdp {
    pub actions: Vec<Vec<Transition>>,
}

/// Settings of the iterative solvers.
#[derive(Debug, Clone, Copy)]
pub struct SolveOptions {
    pub tau: f64,
    pub gamma: f64,
    /// Stop when the Frobenius norm of the change of the Q table is below this.
    pub tolerance: f64,
    pub max_iterations: usize,
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions {
            tau: 1.0,
            gamma: 1.0,
            tolerance: 1e-10,
            max_iterations: 100_000,
        }
    }
}

/// Q and V after soft value iteration, and whether it converged (else it hit the iteration cap or
/// the values blew up: the regularised Bellman equation has no finite solution).
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    pub q: Vec<Vec<f64>>,
    pub v: Vec<f64>,
    pub iterations: usize,
    pub converged: bool,
}

/// Values beyond this are taken as divergence.
const DIVERGED: f64 = 1e12;

/// Soft value iteration V(s) = Ω*_τ(Q(s, ·)), Q(s, a) = r + γ E[V(s')], from Q = 0.
pub fn soft_value_iteration(
    mdp: &FiniteMdp,
    reg: &dyn Regularizer,
    opts: SolveOptions,
) -> Solution {
    let mut q: Vec<Vec<f64>> = mdp.actions.iter().map(|a| vec![0.0; a.len()]).collect();
    let values = |q: &[Vec<f64>]| -> Vec<f64> {
        q.iter()
            .map(|row| {
                if row.is_empty() {
                    0.0
                } else {
                    reg.conjugate(row, opts.tau)
                }
            })
            .collect()
    };
    let mut v = values(&q);
    for iteration in 1..=opts.max_iterations {
        let next: Vec<Vec<f64>> = mdp
            .actions
            .iter()
            .map(|acts| acts.iter().map(|t| backup(t, &v, opts.gamma)).collect())
            .collect();
        let change = frobenius_distance(&next, &q);
        q = next;
        v = values(&q);
        if !change.is_finite() || v.iter().any(|x| !x.is_finite() || x.abs() > DIVERGED) {
            return Solution {
                q,
                v,
                iterations: iteration,
                converged: false,
            };
        }
        if change < opts.tolerance {
            return Solution {
                q,
                v,
                iterations: iteration,
                converged: true,
            };
        }
    }
    Solution {
        q,
        v,
        iterations: opts.max_iterations,
        converged: false,
    }
}

fn backup(t: &Transition, v: &[f64], gamma: f64) -> f64 {
    t.reward + gamma * t.next.iter().map(|&(s, p)| p * v[s]).sum::<f64>()
}

pub(crate) fn frobenius_distance(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| x.iter().zip(y).map(|(x, y)| (x - y) * (x - y)))
        .sum::<f64>()
        .sqrt()
}

/// Expected number of steps to the end of the episode under the regularised policy of `q`, by policy
/// evaluation: L(s, a) = 1 + E_{s'} Σ_{a'} π(a'|s') L(s', a'), from L = 0. Returns L(s, ·) for every
/// state, the iterations and whether it converged (a policy that never ends does not).
pub fn evaluate_episode_length(
    mdp: &FiniteMdp,
    reg: &dyn Regularizer,
    q: &[Vec<f64>],
    opts: SolveOptions,
) -> (Vec<Vec<f64>>, usize, bool) {
    let policy: Vec<Vec<f64>> = q
        .iter()
        .map(|row| {
            if row.is_empty() {
                Vec::new()
            } else {
                reg.policy(row, opts.tau)
            }
        })
        .collect();
    let mut l: Vec<Vec<f64>> = mdp.actions.iter().map(|a| vec![0.0; a.len()]).collect();
    for iteration in 1..=opts.max_iterations {
        let state_length: Vec<f64> = l
            .iter()
            .zip(&policy)
            .map(|(row, pi)| row.iter().zip(pi).map(|(l, p)| l * p).sum())
            .collect();
        let next: Vec<Vec<f64>> = mdp
            .actions
            .iter()
            .map(|acts| {
                acts.iter()
                    .map(|t| {
                        1.0 + t
                            .next
                            .iter()
                            .map(|&(s, p)| p * state_length[s])
                            .sum::<f64>()
                    })
                    .collect()
            })
            .collect();
        let change = frobenius_distance(&next, &l);
        l = next;
        if change < opts.tolerance {
            return (l, iteration, true);
        }
    }
    (l, opts.max_iterations, false)
}
