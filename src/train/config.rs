use serde::{Deserialize, Serialize};

use crate::models::GraphTransformerConfig;

/// Which objective trains the network.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum, utoipa::ToSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    /// GFlowNet trajectory balance.
    Tb,
    /// Path consistency (trajectory soft-Q): the paper's SQL, decoupled with `decoupled`.
    Pcl,
    /// One-step soft Q-learning with an n-step soft backup.
    Sql,
}

/// Every hyperparameter of a run (objectives.md §5); the defaults are the reference's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    pub algo: Algo,
    /// Temperature τ / max(1, ln |A(s)|) per state (PCL and SQL).
    pub decoupled: bool,
    /// α = sql_alpha, the paper's τ: rewards ℓ / α (PCL and SQL).
    pub alpha: f64,
    pub steps: usize,
    pub seed: u64,
    pub batch_size: usize,
    /// Reward exponent: ℓ = β ln r.
    pub beta: f64,
    pub max_frags: usize,
    /// GENConv's linear layer with its bias b_g (PyG 2.0.3, the spec) or without (PyG 2.3): the
    /// two networks the paper's code has run as (`GraphTransformerConfig::genconv_bias`).
    pub genconv_bias: bool,
    pub lr: f64,
    pub z_lr: f64,
    pub weight_decay: f64,
    /// Both learning rates halve every `lr_decay` updates.
    pub lr_decay: f64,
    /// Per-tensor gradient L2-norm bound.
    pub clip_grad: f64,
    /// θ_sample ← ema · θ_sample + (1 − ema) · θ.
    pub sampling_ema: f64,
    /// One-step SQL: discount, invalid-trajectory penalty, backup sweeps.
    pub sql_gamma: f64,
    pub sql_penalty: f64,
    pub nstep: usize,
    /// Flat-reward threshold of the primary mode count (7.5 / 8: raw proxy ≥ 7.5).
    pub mode_threshold: f64,
    /// Tanimoto similarity below which a molecule is a new mode.
    pub mode_similarity: f64,
    /// libtorch intra-op threads.
    pub threads: usize,
    /// Learning runs forward and backward on chunks of at most this many states (whole
    /// trajectories), accumulating the gradient: the same update with bounded memory.
    pub learn_chunk_states: usize,
    /// Sample the next batch on a second thread while the current one is learned (samples one
    /// update staler). Resuming such a run is not bit-identical to running it through.
    pub pipeline: bool,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            algo: Algo::Tb,
            decoupled: false,
            alpha: 0.01,
            steps: 1000,
            seed: 0,
            batch_size: 64,
            beta: 32.0,
            max_frags: 9,
            genconv_bias: true,
            lr: 1e-4,
            z_lr: 1e-4,
            weight_decay: 1e-8,
            lr_decay: 20_000.0,
            clip_grad: 10.0,
            sampling_ema: 0.99,
            sql_gamma: 1.0,
            sql_penalty: -10.0,
            nstep: 1,
            mode_threshold: 0.9375,
            mode_similarity: 0.7,
            threads: 1,
            pipeline: false,
            learn_chunk_states: 512,
        }
    }
}

impl TrainConfig {
    /// Reads a TOML config; absent keys keep their defaults, unknown keys are errors.
    pub fn from_toml(text: &str) -> Result<Self, toml::de::Error> {
        toml::from_str(text)
    }

    /// Refuses values no run can use, naming each offending field.
    pub fn validate(&self) -> Result<(), String> {
        let positive = |name: &str, v: f64| {
            (v > 0.0 && v.is_finite())
                .then_some(())
                .ok_or(format!("{name} must be positive, got {v}"))
        };
        positive("alpha", self.alpha)?;
        // config.toml holds the run's configuration, and TOML integers are i64.
        if i64::try_from(self.seed).is_err() {
            return Err(format!(
                "seed must be at most {} (a TOML integer), got {}",
                i64::MAX,
                self.seed
            ));
        }
        positive("beta", self.beta)?;
        positive("lr", self.lr)?;
        positive("z_lr", self.z_lr)?;
        positive("lr_decay", self.lr_decay)?;
        positive("clip_grad", self.clip_grad)?;
        if self.batch_size == 0 {
            return Err("batch_size must be at least 1".into());
        }
        if self.learn_chunk_states == 0 {
            return Err("learn_chunk_states must be at least 1".into());
        }
        if !(1..=crate::env::MAX_FRAGS).contains(&self.max_frags) {
            return Err(format!(
                "max_frags must be 1 to {}, got {}",
                crate::env::MAX_FRAGS,
                self.max_frags
            ));
        }
        if !(self.weight_decay >= 0.0 && self.weight_decay.is_finite()) {
            return Err(format!(
                "weight_decay must be >= 0, got {}",
                self.weight_decay
            ));
        }
        if !(0.0..=1.0).contains(&self.sampling_ema) {
            return Err(format!(
                "sampling_ema must be in [0, 1], got {}",
                self.sampling_ema
            ));
        }
        if !(self.mode_similarity > 0.0 && self.mode_similarity <= 1.0) {
            return Err(format!(
                "mode_similarity must be in (0, 1], got {}",
                self.mode_similarity
            ));
        }
        if !self.mode_threshold.is_finite()
            || !self.sql_gamma.is_finite()
            || !self.sql_penalty.is_finite()
        {
            return Err("mode_threshold, sql_gamma and sql_penalty must be finite numbers".into());
        }
        if self.algo == Algo::Tb && self.decoupled {
            return Err(
                "trajectory balance has no temperature to decouple: decoupled needs \
                 algo pcl or sql"
                    .into(),
            );
        }
        Ok(())
    }

    /// The policy network of this run: the paper's size, with or without GENConv's bias.
    pub fn network(&self) -> GraphTransformerConfig {
        GraphTransformerConfig {
            genconv_bias: self.genconv_bias,
            ..GraphTransformerConfig::default()
        }
    }

    /// The config as TOML. Every value `validate` accepts serialises (the seed fits an i64).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a validated config serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_round_trip_and_unknown_keys() {
        let c = TrainConfig::from_toml("algo = \"pcl\"\ndecoupled = true\nalpha = 0.3\n").unwrap();
        assert_eq!(
            (c.algo, c.decoupled, c.alpha, c.batch_size),
            (Algo::Pcl, true, 0.3, 64)
        );
        assert_eq!(TrainConfig::from_toml(&c.to_toml()).unwrap(), c);
        assert!(TrainConfig::from_toml("alhpa = 1").is_err());
        assert!(TrainConfig::from_toml("algo = \"ppo\"").is_err());
        assert!(TrainConfig::default().validate().is_ok());
        for (bad, field) in [
            (
                TrainConfig {
                    alpha: -1.0,
                    ..TrainConfig::default()
                },
                "alpha",
            ),
            (
                TrainConfig {
                    batch_size: 0,
                    ..TrainConfig::default()
                },
                "batch_size",
            ),
            (
                TrainConfig {
                    max_frags: 10,
                    ..TrainConfig::default()
                },
                "max_frags",
            ),
            (
                TrainConfig {
                    sampling_ema: 1.5,
                    ..TrainConfig::default()
                },
                "sampling_ema",
            ),
            (
                TrainConfig {
                    decoupled: true,
                    ..TrainConfig::default()
                },
                "decouple",
            ),
            (
                TrainConfig {
                    seed: u64::MAX,
                    ..TrainConfig::default()
                },
                "seed",
            ),
        ] {
            let err = bad.validate().unwrap_err();
            assert!(err.contains(field), "{err}");
        }
    }
}
