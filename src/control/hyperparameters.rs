//! The SAC agent's fixed hyperparameters, as the reference's (continuous-control.md): one place for both
//! updates, the autograd one (`sac`) and the fused one (`fused`).

/// The discount γ of the soft target y = r + γ (1 − done) V(s').
pub const GAMMA: f64 = 0.99;
/// The target critics' EMA factor.
pub const EMA: f64 = 0.995;
/// Adam's learning rate for the critics.
pub const CRITIC_LR: f64 = 1e-3;
/// Adam's learning rate for the actor.
pub const ACTOR_LR: f64 = 3e-4;
