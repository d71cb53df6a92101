//! The temperature of soft actor-critic, in the paper's four regimes (spec: continuous-control §1, §4).
//!
//! With k action dimensions on the box [−s, s]^k the policy's entropy is bounded by
//!   H(U) = k · ln(2s)          (the uniform distribution on the box: the most entropy there is),
//!   H(V) = k · ln(10⁻³)         (uniform on a box of side 10⁻³ per dimension: the least that is
//!                                reasonable; H(V) := H(U) − 3 when the box itself is smaller),
//! and the decoupled forms measure the temperature against that range instead of the raw entropy:
//! the static one divides τ by H(U) − H(V); the dynamic one targets α·H(U) + (1 − α)·H(V) instead of
//! SAC's heuristic −k.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// The side, per dimension, of the smallest reasonable box (H(V)).
const MIN_SIDE: f64 = 1e-3;

/// The four temperature regimes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Regime {
    /// Static, coupled: t = τ.
    Static,
    /// Static, decoupled: t = τ / (H(U) − H(V)).
    Decoupled,
    /// Dynamic with SAC's heuristic target entropy −k.
    Sac,
    /// Dynamic with the target α·H(U) + (1 − α)·H(V).
    Uniform,
}

impl Regime {
    pub const ALL: [Regime; 4] = [
        Regime::Static,
        Regime::Decoupled,
        Regime::Sac,
        Regime::Uniform,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Regime::Static => "static",
            Regime::Decoupled => "decoupled",
            Regime::Sac => "sac",
            Regime::Uniform => "uniform",
        }
    }

    /// Whether the temperature is learned.
    pub fn is_dynamic(self) -> bool {
        matches!(self, Regime::Sac | Regime::Uniform)
    }
}

impl fmt::Display for Regime {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Regime {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Regime::ALL
            .into_iter()
            .find(|r| r.as_str() == s)
            .ok_or_else(|| {
                format!("unknown temperature {s:?}: use static, decoupled, sac or uniform")
            })
    }
}

/// The entropy bounds of the box [−s, s]^k.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EntropyBounds {
    /// H(U), the uniform distribution's entropy.
    pub max: f64,
    /// H(V).
    pub min: f64,
}

impl EntropyBounds {
    pub fn of_box(dimensions: usize, scale: f64) -> Self {
        let k = dimensions as f64;
        let max = k * (2.0 * scale).ln();
        let mut min = k * MIN_SIDE.ln();
        if max <= min {
            min = max - 3.0;
        }
        EntropyBounds { max, min }
    }

    pub fn range(&self) -> f64 {
        self.max - self.min
    }
}

/// What a regime fixes before training: the temperature (static) or the start and the target
/// entropy (dynamic).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Temperature {
    Fixed(f64),
    Learned { initial: f64, target_entropy: f64 },
}

/// The regime's temperature for k dimensions at scale s; `tau` is the static temperature, `alpha`
/// the uniform target's mix, `initial` the dynamic regimes' starting temperature (0.2 in the paper).
pub fn temperature(
    regime: Regime,
    dimensions: usize,
    scale: f64,
    tau: f64,
    alpha: f64,
    initial: f64,
) -> Temperature {
    let bounds = EntropyBounds::of_box(dimensions, scale);
    match regime {
        Regime::Static => Temperature::Fixed(tau),
        Regime::Decoupled => Temperature::Fixed(tau / bounds.range()),
        Regime::Sac => Temperature::Learned {
            initial,
            target_entropy: -(dimensions as f64),
        },
        Regime::Uniform => Temperature::Learned {
            initial,
            target_entropy: alpha * bounds.max + (1.0 - alpha) * bounds.min,
        },
    }
}

/// The learned temperature: ln t with its own Adam (lr 10⁻⁴, as optax's), clipped to [−30, 30].
///
/// J(ln t) = t · (mean(−ln π) − H̄), so ∂J/∂ln t = t · (mean(−ln π) − H̄): gradient descent
/// raises the temperature while the policy's entropy is below the target and lowers it while it is
/// above (so an unreachable target, such as SAC's −k at s = 0.1, makes it grow without bound).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LogTemperature {
    pub log_t: f64,
    m: f64,
    v: f64,
    step: i32,
}

impl LogTemperature {
    pub const LEARNING_RATE: f64 = 1e-4;
    const BETA1: f64 = 0.9;
    const BETA2: f64 = 0.999;
    const EPS: f64 = 1e-8;
    const CLIP: f64 = 30.0;

    pub fn new(initial: f64) -> Self {
        LogTemperature {
            log_t: initial.ln(),
            m: 0.0,
            v: 0.0,
            step: 0,
        }
    }

    pub fn value(&self) -> f64 {
        self.log_t.exp()
    }

    /// One step on a batch whose mean negative log-probability is `mean_neg_log_prob`; returns the
    /// loss J at the temperature before the step.
    pub fn update(&mut self, mean_neg_log_prob: f64, target_entropy: f64) -> f64 {
        let t = self.value();
        let gap = mean_neg_log_prob - target_entropy;
        let gradient = t * gap;
        self.step += 1;
        self.m = Self::BETA1 * self.m + (1.0 - Self::BETA1) * gradient;
        self.v = Self::BETA2 * self.v + (1.0 - Self::BETA2) * gradient * gradient;
        let m_hat = self.m / (1.0 - Self::BETA1.powi(self.step));
        let v_hat = self.v / (1.0 - Self::BETA2.powi(self.step));
        self.log_t -= Self::LEARNING_RATE * m_hat / (v_hat.sqrt() + Self::EPS);
        self.log_t = self.log_t.clamp(-Self::CLIP, Self::CLIP);
        t * gap
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tolerance: f64) -> bool {
        (a - b).abs() <= tolerance
    }

    /// Spec §4: CheetahRun (k = 6) at s = 1, decoupled static τ = 0.25 gives
    /// t = 0.25 / (6 · ln 2000) = 0.25 / 45.606 = 0.005482. (6 · ln 2000 = 45.6054: the spec's
    /// 45.606 is rounded up, hence the range's looser tolerance.)
    #[test]
    fn decoupled_static_temperature_of_cheetah_run() {
        let bounds = EntropyBounds::of_box(6, 1.0);
        assert!(close(bounds.range(), 45.606, 1e-3), "{}", bounds.range());
        let Temperature::Fixed(t) = temperature(Regime::Decoupled, 6, 1.0, 0.25, 0.77, 0.2) else {
            panic!("static");
        };
        assert!(close(t, 0.005482, 5e-7), "{t}");
        assert_eq!(
            temperature(Regime::Static, 6, 1.0, 0.25, 0.77, 0.2),
            Temperature::Fixed(0.25)
        );
    }

    /// Spec §4: per-dimension α = 0.77 targets −2.828, −2.123, −1.055, +0.012 at s = 0.1, 0.25, 1, 4;
    /// SAC's is −1 per dimension whatever the scale.
    #[test]
    fn uniform_targets_per_dimension_and_the_sac_heuristic() {
        for (scale, expected) in [(0.1, -2.828), (0.25, -2.123), (1.0, -1.055), (4.0, 0.012)] {
            for k in [1, 6] {
                let Temperature::Learned {
                    initial,
                    target_entropy,
                } = temperature(Regime::Uniform, k, scale, 0.25, 0.77, 0.2)
                else {
                    panic!("dynamic");
                };
                assert_eq!(initial, 0.2);
                let per_dimension = target_entropy / k as f64;
                assert!(
                    close(per_dimension, expected, 5e-4),
                    "s = {scale}: {per_dimension}"
                );
            }
            assert_eq!(
                temperature(Regime::Sac, 6, scale, 0.25, 0.77, 0.2),
                Temperature::Learned {
                    initial: 0.2,
                    target_entropy: -6.0
                }
            );
        }
        // The paper's α ≈ 0.7772 makes the uniform target SAC's −1 per dimension at s = 1.
        let alpha = (-1.0 - MIN_SIDE.ln()) / (2f64.ln() - MIN_SIDE.ln());
        assert!(close(alpha, 0.7772, 1e-4));
        let Temperature::Learned { target_entropy, .. } =
            temperature(Regime::Uniform, 3, 1.0, 0.25, alpha, 0.2)
        else {
            panic!("dynamic");
        };
        assert!(close(target_entropy, -3.0, 1e-12));
    }

    /// At s = 0.1 the most entropy a policy can have is ln 0.2 = −1.609 per dimension, below SAC's
    /// target −1: the entropy stays below the target and the temperature can only grow.
    #[test]
    fn sac_target_is_infeasible_at_a_small_scale() {
        let bounds = EntropyBounds::of_box(1, 0.1);
        assert!(close(bounds.max, -1.609, 5e-4));
        let mut t = LogTemperature::new(0.2);
        for _ in 0..1000 {
            t.update(bounds.max, -1.0);
        }
        assert!(t.value() > 0.2);
        // The uniform target is reachable: an entropy above it lowers the temperature.
        let mut t = LogTemperature::new(0.2);
        t.update(-2.0, -2.828);
        assert!(t.value() < 0.2);
    }

    /// The first Adam step moves ln t by the learning rate against the gradient's sign (Adam's
    /// first step is lr · sign(g)); a tiny box gets H(V) = H(U) − 3; ln t stays in [−30, 30].
    #[test]
    fn temperature_update_follows_adam_and_is_clipped() {
        let mut t = LogTemperature::new(0.2);
        let loss = t.update(1.5, -1.0);
        assert!(close(loss, 0.2 * 2.5, 1e-15));
        assert!(close(t.log_t, 0.2f64.ln() - 1e-4, 1e-11), "{}", t.log_t);
        let tiny = EntropyBounds::of_box(2, 1e-4);
        assert!(close(tiny.range(), 3.0, 1e-12));
        let mut t = LogTemperature {
            log_t: 29.99995,
            m: 0.0,
            v: 0.0,
            step: 0,
        };
        t.update(-5.0, -1.0);
        assert_eq!(t.log_t, 30.0);
    }
}
