//! The reward chain of a molecule (fragment-mdp.md §9), in one place: the proxy's output y, the
//! flat reward r = clip(y / 8, 1e-4, 100) that users and metrics see, and the log-reward
//! ℓ = β ln r that the objectives learn from; a tree that is no valid molecule has ℓ = −75.

/// The log-reward of an invalid trajectory (fragment-mdp.md §9).
pub const ILLEGAL_LOG_REWARD: f32 = -75.0;

/// Rewards are floored here before the logarithm (a flat reward is ≥ 1e-4 already; this only guards
/// a zero from elsewhere against −∞).
const MIN_REWARD_FOR_LOG: f64 = 1e-30;

/// The flat reward's bounds: r = clip(y / 8, MIN_FLAT_REWARD, MAX_FLAT_REWARD).
pub const MIN_FLAT_REWARD: f32 = 1e-4;
pub const MAX_FLAT_REWARD: f32 = 100.0;

/// The task's flat reward r = clip(y / 8, 1e-4, 100), with NaN → 0 first.
pub fn flat_reward(proxy_raw: f32) -> f32 {
    let y = if proxy_raw.is_nan() { 0.0 } else { proxy_raw };
    (y / 8.0).clamp(MIN_FLAT_REWARD, MAX_FLAT_REWARD)
}

/// ℓ = β ln r of a molecule's flat reward, or [`ILLEGAL_LOG_REWARD`] when the trajectory built no
/// valid molecule (`None`).
pub fn log_reward(flat_reward: Option<f64>, beta: f64) -> f32 {
    match flat_reward {
        Some(r) => (beta * r.max(MIN_REWARD_FOR_LOG).ln()) as f32,
        None => ILLEGAL_LOG_REWARD,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_reward_clips_and_maps_nan() {
        assert_eq!(flat_reward(2.631_1), 2.631_1 / 8.0);
        assert_eq!(flat_reward(-0.4), 1e-4);
        assert_eq!(flat_reward(f32::NAN), 1e-4);
        assert_eq!(flat_reward(1e6), 100.0);
    }

    #[test]
    fn log_reward_is_beta_ln_r_or_the_illegal_reward() {
        assert_eq!(log_reward(Some(0.5), 8.0), (8.0 * 0.5f64.ln()) as f32);
        assert_eq!(log_reward(Some(0.0), 1.0), (1e-30f64.ln()) as f32);
        assert_eq!(log_reward(None, 8.0), -75.0);
    }
}
