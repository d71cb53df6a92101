//! Sampled tabular soft Q-learning: the paper's Algorithm 1.

use rand::Rng;

use super::FiniteMdp;
use crate::tabular::regularizers::Regularizer;

/// The paper's Algorithm 1, tabular (decoupled) soft Q-learning, generalised to any regulariser:
/// in state s sample a ~ ∇Ω*_τ(Q(s, ·)) (softmax(Q / τ_s) for entropy), play it, and move
/// Q(s, a) ← (1 − α) Q(s, a) + α (r + γ Ω*_τ(Q(s', ·))), where the soft value of s' uses the temperature
/// of s' (pass `Decoupled(r)` for τ / L(Ω, A(s'))). α = 1 is the paper's update (exact for
/// deterministic MDPs). Episodes start in `start` and end at a terminal state or after `max_steps`.
#[allow(clippy::too_many_arguments)]
pub fn soft_q_learning(
    mdp: &FiniteMdp,
    reg: &dyn Regularizer,
    tau: f64,
    gamma: f64,
    alpha: f64,
    start: usize,
    episodes: usize,
    max_steps: usize,
    rng: &mut impl Rng,
) -> Vec<Vec<f64>> {
    let mut q: Vec<Vec<f64>> = mdp.actions.iter().map(|a| vec![0.0; a.len()]).collect();
    for _ in 0..episodes {
        let mut s = start;
        for _ in 0..max_steps {
            if mdp.actions[s].is_empty() {
                break;
            }
            let a = sample(&reg.policy(&q[s], tau), rng);
            let t = &mdp.actions[s][a];
            let next = sample_next(&t.next, rng);
            let soft_value = match next {
                Some(n) if !mdp.actions[n].is_empty() => reg.conjugate(&q[n], tau),
                _ => 0.0,
            };
            q[s][a] = (1.0 - alpha) * q[s][a] + alpha * (t.reward + gamma * soft_value);
            match next {
                Some(n) => s = n,
                None => break,
            }
        }
    }
    q
}

fn sample(p: &[f64], rng: &mut impl Rng) -> usize {
    let u: f64 = rng.gen();
    let mut acc = 0.0;
    for (i, &pi) in p.iter().enumerate() {
        acc += pi;
        if u < acc {
            return i;
        }
    }
    p.iter().rposition(|&pi| pi > 0.0).unwrap_or(0)
}

fn sample_next(next: &[(usize, f64)], rng: &mut impl Rng) -> Option<usize> {
    if next.is_empty() {
        return None;
    }
    let probs: Vec<f64> = next.iter().map(|&(_, p)| p).collect();
    Some(next[sample(&probs, rng)].0)
}
