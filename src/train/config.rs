//! A training run's configuration: TrainConfig (every key of a run's config.toml, with its
//! validation), TrainOverrides (what a front door says, layered over the defaults: the one builder) and
//! the α default of each objective.

use serde::{Deserialize, Serialize};

use crate::models::{GraphTransformerConfig, Precision};
use crate::objectives::{Objective, SqlConfig};
use crate::reward::ObjectiveConfig;
use crate::run_dir::{RunConfig, RunKind};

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

/// Why a configuration cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A value no run can use.
    #[error("{message}")]
    Invalid {
        field: &'static str,
        message: String,
    },
    /// A TOML file or table that does not describe a configuration (unknown key, wrong type).
    #[error("{0}")]
    Toml(String),
}

/// Every hyperparameter of a run (objectives.md §5); the defaults are the reference's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    pub algo: Algo,
    /// Temperature τ / max(1, ln |A(s)|) per state (PCL and SQL).
    pub decoupled: bool,
    /// α = sql_alpha, the paper's τ: rewards ℓ / α (PCL and SQL). Trajectory balance has no α: its
    /// configs keep the default here, unused, so that every config has every key.
    pub alpha: f64,
    pub steps: usize,
    /// The oracle budget: the run stops once it has this many distinct valid molecules scored (its
    /// oracle calls, `unique_molecules`), at exactly that many: the batch that reaches it is learned
    /// on its trajectories up to the budget (invalid trees and molecules already scored cost
    /// nothing) and the rest are dropped. None: no budget, only `steps`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_oracle_calls: Option<usize>,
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
    /// libtorch intra-op threads the run was trained with. The setting is process-wide, so the
    /// process sets it (`--threads`), never a trainer: a run launched in the service records the
    /// server's and does not change it.
    pub threads: usize,
    /// Learning runs forward and backward on chunks of at most this many states (whole
    /// trajectories), accumulating the gradient: the same update with bounded memory.
    pub learn_chunk_states: usize,
    /// Sample the batches to come on other threads while the current one is learned (samples
    /// `pipeline_depth` updates staler). The checkpoint keeps the sampling weights of the batches
    /// requested ahead, so that a resumed run makes the same batches (train::lagged_weights).
    pub pipeline: bool,
    /// With `pipeline`, how many batches are requested ahead of the learner, L: the batch learned
    /// as update k is sampled with the EMA weights after max(0, k − 1 − L) updates (its
    /// `policy_lag` is min(k − 1, L)). None: 1, or 2 with external scorers (a scoring thread
    /// follows the sampler). 16 is the paper code's launch setting: 8 data-loader workers, each 2
    /// batches ahead (docs/results/paper-code-parity/staleness).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pipeline_depth: Option<usize>,
    /// The policy network's matrix products in float32 or bfloat16 (models::precision); master
    /// weights, optimiser state, log-probabilities and losses are float32 either way.
    pub precision: Precision,
    /// What a molecule is worth (crate::reward): `[objective]`, a `combine` and `[[objective.component]]`
    /// tables; the sEH task's (the proxy alone) by default.
    pub objective: ObjectiveConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            algo: Algo::Tb,
            decoupled: false,
            alpha: 0.01,
            steps: 1000,
            max_oracle_calls: None,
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
            pipeline_depth: None,
            learn_chunk_states: 512,
            precision: Precision::Fp32,
            objective: ObjectiveConfig::seh(),
        }
    }
}

/// The α a run may have. The losses compute in float32 with the log-rewards (up to β ln 100 ≈ 147)
/// divided by α and soft values multiplied by it: below 1e-6 the quotients leave float32's range
/// (1e-320 becomes 0 and the loss infinite), above 1e6 the rewards vanish beside the entropy.
pub const ALPHA_RANGE: (f64, f64) = (1e-6, 1e6);

/// The most batches `pipeline_depth` may keep requested ahead: each request holds a copy of the
/// sampling weights (9 MB for the paper's network), and the paper code's setting is 16.
pub const MAX_PIPELINE_DEPTH: usize = 64;

/// The α a run gets when none is given, per objective: the best of the α sweep
/// (docs/results/alpha-sweep, the values studies/paper-sEH.toml uses): PCL 1 and decoupled PCL 10
/// (decoupling divides α by ln |A(s)| ≈ 4.3-5, so the two are the same order per state). One-step
/// SQL shares PCL's reward scale ℓ / α, so it takes PCL's values. Trajectory balance has no α.
pub fn default_alpha(algo: Algo, decoupled: bool) -> f64 {
    match (algo, decoupled) {
        (Algo::Tb, _) => TrainConfig::default().alpha,
        (Algo::Pcl | Algo::Sql, false) => 1.0,
        (Algo::Pcl | Algo::Sql, true) => 10.0,
    }
}

/// What a front door (flags, a TOML file, a REST body, a study's grid, a benchmark) says about a
/// run: every key of [`TrainConfig`], each optional. [`TrainOverrides::build`] applies them to the
/// defaults, α to the objective's own default ([`default_alpha`]), and validates the result: the
/// one way a configuration is made.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainOverrides {
    pub algo: Option<Algo>,
    pub decoupled: Option<bool>,
    pub alpha: Option<f64>,
    pub steps: Option<usize>,
    pub max_oracle_calls: Option<Option<usize>>,
    pub seed: Option<u64>,
    pub batch_size: Option<usize>,
    pub beta: Option<f64>,
    pub max_frags: Option<usize>,
    pub genconv_bias: Option<bool>,
    pub lr: Option<f64>,
    pub z_lr: Option<f64>,
    pub weight_decay: Option<f64>,
    pub lr_decay: Option<f64>,
    pub clip_grad: Option<f64>,
    pub sampling_ema: Option<f64>,
    pub sql_gamma: Option<f64>,
    pub sql_penalty: Option<f64>,
    pub nstep: Option<usize>,
    pub mode_threshold: Option<f64>,
    pub mode_similarity: Option<f64>,
    pub threads: Option<usize>,
    pub learn_chunk_states: Option<usize>,
    pub pipeline: Option<bool>,
    pub pipeline_depth: Option<Option<usize>>,
    pub precision: Option<Precision>,
    pub objective: Option<ObjectiveConfig>,
}

/// Expands `$apply!(every key of TrainConfig)`: the one list of keys the overrides go through, so a
/// key added to both structs cannot be missed by one of them (the struct literals it builds would not
/// compile).
macro_rules! with_every_key {
    ($apply:ident) => {
        $apply!(
            algo,
            decoupled,
            alpha,
            steps,
            max_oracle_calls,
            seed,
            batch_size,
            beta,
            max_frags,
            genconv_bias,
            lr,
            z_lr,
            weight_decay,
            lr_decay,
            clip_grad,
            sampling_ema,
            sql_gamma,
            sql_penalty,
            nstep,
            mode_threshold,
            mode_similarity,
            threads,
            learn_chunk_states,
            pipeline,
            pipeline_depth,
            precision,
            objective
        )
    };
}

impl From<&TrainConfig> for TrainOverrides {
    /// Every key set: a complete configuration as overrides (e.g. a run's own, under a benchmark's).
    fn from(c: &TrainConfig) -> TrainOverrides {
        macro_rules! every {
            ($($field:ident),*) => {
                TrainOverrides { $($field: Some(c.$field.clone())),* }
            };
        }
        let mut overrides = with_every_key!(every);
        // No budget is written as no key (TOML has no null): the overrides say it the same way.
        if c.max_oracle_calls.is_none() {
            overrides.max_oracle_calls = None;
        }
        if c.pipeline_depth.is_none() {
            overrides.pipeline_depth = None;
        }
        overrides
    }
}

impl TrainOverrides {
    /// Reads a partial TOML configuration (e.g. `--config`): absent keys stay unset, unknown keys
    /// are errors.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError::Toml(e.to_string()))
    }

    /// A TOML table's keys (a study's `[base]` and method tables).
    pub fn from_table(table: toml::Table) -> Result<Self, ConfigError> {
        table
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Toml(e.message().to_owned()))
    }

    /// These overrides, then `later`'s on top.
    pub fn then(self, later: TrainOverrides) -> TrainOverrides {
        macro_rules! pick {
            ($($field:ident),*) => {
                TrainOverrides { $($field: later.$field.or(self.$field)),* }
            };
        }
        with_every_key!(pick)
    }

    /// The defaults with these overrides applied (α: the objective's default unless given),
    /// validated.
    pub fn build(&self) -> Result<TrainConfig, ConfigError> {
        let d = TrainConfig::default();
        macro_rules! resolve {
            ($($field:ident),*) => {
                TrainConfig { $($field: self.$field.clone().unwrap_or(d.$field)),* }
            };
        }
        let mut config = with_every_key!(resolve);
        if self.alpha.is_none() {
            config.alpha = default_alpha(config.algo, config.decoupled);
        }
        config.validate()?;
        Ok(config)
    }
}

impl TrainConfig {
    /// The method's name: `tb`, or `pcl α=1`, `pcl decoupled α=10` (trajectory balance has no α).
    /// A study's runs go by their group's name instead (`RunRow::method`).
    pub fn method_name(&self) -> String {
        let algo = match self.algo {
            Algo::Tb => return "tb".into(),
            Algo::Pcl => "pcl",
            Algo::Sql => "sql",
        };
        let decoupled = if self.decoupled { " decoupled" } else { "" };
        format!("{algo}{decoupled} α={}", self.alpha)
    }

    /// Reads a TOML config; absent keys keep their defaults, unknown keys are errors.
    pub fn from_toml(text: &str) -> Result<Self, toml::de::Error> {
        toml::from_str(text)
    }

    /// Refuses values no run can use, naming each offending field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let invalid =
            |field: &'static str, message: String| Err(ConfigError::Invalid { field, message });
        if !(ALPHA_RANGE.0..=ALPHA_RANGE.1).contains(&self.alpha) {
            return invalid(
                "alpha",
                format!(
                    "alpha must be between {:e} and {:e} (outside, float32 losses overflow or \
                     underflow), got {}",
                    ALPHA_RANGE.0, ALPHA_RANGE.1, self.alpha
                ),
            );
        }
        // A flat reward is at most MAX_FLAT_REWARD: a threshold above it counts nothing.
        let max_reward = f64::from(crate::reward::MAX_FLAT_REWARD);
        if !(self.mode_threshold > 0.0 && self.mode_threshold <= max_reward) {
            return invalid(
                "mode_threshold",
                format!(
                    "mode_threshold is a flat reward: it must be in (0, {max_reward}], got {}",
                    self.mode_threshold
                ),
            );
        }
        for (field, v) in [
            ("alpha", self.alpha),
            ("beta", self.beta),
            ("lr", self.lr),
            ("z_lr", self.z_lr),
            ("lr_decay", self.lr_decay),
            ("clip_grad", self.clip_grad),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return invalid(field, format!("{field} must be positive, got {v}"));
            }
        }
        // config.toml holds the run's configuration, and TOML integers are i64.
        if i64::try_from(self.seed).is_err() {
            return invalid(
                "seed",
                format!(
                    "seed must be at most {} (a TOML integer), got {}",
                    i64::MAX,
                    self.seed
                ),
            );
        }
        if self.batch_size == 0 {
            return invalid("batch_size", "batch_size must be at least 1".into());
        }
        if self.max_oracle_calls == Some(0) {
            return invalid(
                "max_oracle_calls",
                "max_oracle_calls must be at least 1 (or absent: no budget)".into(),
            );
        }
        match self.pipeline_depth {
            Some(depth) if !(1..=MAX_PIPELINE_DEPTH).contains(&depth) => {
                return invalid(
                    "pipeline_depth",
                    format!(
                        "pipeline_depth must be 1 to {MAX_PIPELINE_DEPTH} (or absent: 1, or 2 with \
                         external scorers), got {depth}"
                    ),
                )
            }
            Some(_) if !self.pipeline => {
                return invalid(
                    "pipeline_depth",
                    "pipeline_depth is the pipeline's: set pipeline = true with it".into(),
                )
            }
            _ => {}
        }
        if self.learn_chunk_states == 0 {
            return invalid(
                "learn_chunk_states",
                "learn_chunk_states must be at least 1".into(),
            );
        }
        if !(1..=crate::env::MAX_FRAGS).contains(&self.max_frags) {
            return invalid(
                "max_frags",
                format!(
                    "max_frags must be 1 to {}, got {}",
                    crate::env::MAX_FRAGS,
                    self.max_frags
                ),
            );
        }
        if !(self.weight_decay >= 0.0 && self.weight_decay.is_finite()) {
            return invalid(
                "weight_decay",
                format!("weight_decay must be >= 0, got {}", self.weight_decay),
            );
        }
        if !(0.0..=1.0).contains(&self.sampling_ema) {
            return invalid(
                "sampling_ema",
                format!("sampling_ema must be in [0, 1], got {}", self.sampling_ema),
            );
        }
        if !(self.mode_similarity > 0.0 && self.mode_similarity <= 1.0) {
            return invalid(
                "mode_similarity",
                format!(
                    "mode_similarity must be in (0, 1], got {}",
                    self.mode_similarity
                ),
            );
        }
        for (field, v) in [
            ("mode_threshold", self.mode_threshold),
            ("sql_gamma", self.sql_gamma),
            ("sql_penalty", self.sql_penalty),
        ] {
            if !v.is_finite() {
                return invalid(field, format!("{field} must be a finite number, got {v}"));
            }
        }
        if let Err(e) = self.objective.check() {
            return invalid("objective", format!("objective: {e}"));
        }
        if self.algo == Algo::Tb && self.decoupled {
            return invalid(
                "decoupled",
                "trajectory balance has no temperature to decouple: decoupled needs algo pcl \
                 or sql"
                    .into(),
            );
        }
        Ok(())
    }

    /// The policy network of this run: the paper's size, with or without GENConv's bias.
    pub fn network(&self) -> GraphTransformerConfig {
        GraphTransformerConfig {
            genconv_bias: self.genconv_bias,
            precision: self.precision,
            ..GraphTransformerConfig::default()
        }
    }

    /// The training objective (the loss) this config trains with (α is the reward scale of PCL
    /// and SQL). What a molecule is worth is `objective`, the reward's.
    pub fn training_objective(&self) -> Objective {
        match self.algo {
            Algo::Tb => Objective::TrajectoryBalance,
            Algo::Pcl => Objective::PathConsistency { alpha: self.alpha },
            Algo::Sql => Objective::OneStepSql(SqlConfig {
                alpha: self.alpha,
                gamma: self.sql_gamma,
                penalty: self.sql_penalty,
                nstep: self.nstep,
            }),
        }
    }

    /// The config as TOML. Every value `validate` accepts serialises (the seed fits an i64).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a validated config serialises")
    }
}

impl RunConfig for TrainConfig {
    const KIND: RunKind = RunKind::Molecule;

    fn from_table(table: toml::Table) -> Result<Self, String> {
        TrainOverrides::from_table(table)
            .and_then(|overrides| overrides.build())
            .map_err(|e| e.to_string())
    }

    fn steps(&self) -> usize {
        self.steps
    }

    fn continues_as(&self, planned: &Self) -> bool {
        let normalise = |c: &TrainConfig| TrainConfig {
            steps: 0,
            threads: 0,
            ..c.clone()
        };
        normalise(self) == normalise(planned)
    }

    fn to_toml(&self) -> String {
        TrainConfig::to_toml(self)
    }

    fn from_toml(text: &str) -> Result<Self, String> {
        TrainConfig::from_toml(text).map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The overrides name every key of the config, and building applies them (α by objective).
    #[test]
    fn overrides_cover_the_config_and_build_it() {
        let keys = |value: toml::Value| -> Vec<String> {
            value.as_table().unwrap().keys().cloned().collect()
        };
        let every = TrainOverrides::from_toml(&TrainConfig::default().to_toml()).unwrap();
        assert_eq!(every.build().unwrap(), TrainConfig::default());
        assert_eq!(TrainOverrides::from(&TrainConfig::default()), every);
        assert_eq!(
            keys(toml::Value::try_from(&every).unwrap()),
            keys(toml::Value::try_from(TrainConfig::default()).unwrap())
        );
        let pcl = TrainOverrides {
            algo: Some(Algo::Pcl),
            ..TrainOverrides::default()
        };
        assert_eq!(pcl.build().unwrap().alpha, 1.0);
        let decoupled = pcl.clone().then(TrainOverrides {
            decoupled: Some(true),
            steps: Some(7),
            ..TrainOverrides::default()
        });
        let config = decoupled.build().unwrap();
        assert_eq!(
            (config.alpha, config.steps, config.decoupled),
            (10.0, 7, true)
        );
        let given = decoupled.then(TrainOverrides {
            alpha: Some(0.3),
            ..TrainOverrides::default()
        });
        assert_eq!(given.build().unwrap().alpha, 0.3);
        let tb_decoupled = TrainOverrides {
            decoupled: Some(true),
            ..TrainOverrides::default()
        };
        assert!(matches!(
            tb_decoupled.build(),
            Err(ConfigError::Invalid {
                field: "decoupled",
                ..
            })
        ));
        assert!(matches!(
            TrainOverrides::from_toml("alhpa = 1"),
            Err(ConfigError::Toml(_))
        ));
    }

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
        let stale = TrainConfig::from_toml("pipeline = true\npipeline_depth = 16\n").unwrap();
        assert_eq!(stale.pipeline_depth, Some(16));
        assert!(stale.validate().is_ok());
        assert_eq!(TrainConfig::from_toml(&stale.to_toml()).unwrap(), stale);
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
            (
                TrainConfig {
                    pipeline: true,
                    pipeline_depth: Some(0),
                    ..TrainConfig::default()
                },
                "pipeline_depth must be 1 to 64",
            ),
            (
                TrainConfig {
                    pipeline: true,
                    pipeline_depth: Some(MAX_PIPELINE_DEPTH + 1),
                    ..TrainConfig::default()
                },
                "got 65",
            ),
            (
                TrainConfig {
                    pipeline_depth: Some(16),
                    ..TrainConfig::default()
                },
                "set pipeline = true",
            ),
        ] {
            let err = bad.validate().unwrap_err().to_string();
            assert!(err.contains(field), "{err}");
        }
    }
}
