//! A continuous-control run's settings (written to the run directory as config.toml), with the
//! paper's protocol as defaults (spec: continuous-control §5).

use std::str::FromStr;

use fragflow_dmc::TaskName;
use serde::{Deserialize, Serialize};
use tch::Device;

use super::temperature::{temperature, Regime, Temperature};
use crate::device::is_host;
use crate::run_dir::{RunConfig, RunKind};

/// Agent steps per episode: every task's episode is 1,000 steps (checkpoints fall between
/// episodes, so a run is a whole number of them).
pub const EPISODE_STEPS: usize = 1000;

/// Keys left out take the protocol's defaults (a study's table names only what it varies).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControlConfig {
    pub task: TaskName,
    /// The agent's action box is [−scale, scale]^k.
    pub scale: f64,
    pub temperature: Regime,
    /// The static regimes' temperature τ.
    pub tau: f64,
    /// The uniform target's mix α (the paper recommends 0.77; the released launch script used 0.1).
    pub alpha: f64,
    /// Where the dynamic regimes' temperature starts.
    pub initial_temperature: f64,
    /// Environment steps in all.
    pub steps: usize,
    pub seed: u64,
    /// Steps per epoch: evaluation and one metrics line after each.
    pub epoch_steps: usize,
    /// Steps whose actions are uniform on the box instead of the policy's.
    pub random_steps: usize,
    /// The first step with an update (one per step from then on).
    pub start_training: usize,
    pub batch_size: usize,
    /// Test episodes per evaluation, run side by side with deterministic actions.
    pub eval_episodes: usize,
    /// A checkpoint after every this many episodes (and at the end, and when stopped).
    pub checkpoint_episodes: usize,
    /// How the update computes its gradients (the two agree to float32 rounding, so a run keeps
    /// the one it started with).
    pub update: Update,
}

/// SAC's update: `fused` (`control::fused`: the gradients written out, in host memory), `autograd`
/// (libtorch's, on any device), or `auto`: fused on the CPU, autograd elsewhere.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Update {
    #[default]
    Auto,
    Autograd,
    Fused,
}

impl Update {
    pub fn as_str(self) -> &'static str {
        match self {
            Update::Auto => "auto",
            Update::Autograd => "autograd",
            Update::Fused => "fused",
        }
    }

    /// Whether a run on `device` takes the fused update.
    pub fn is_fused_on(self, device: Device) -> bool {
        match self {
            Update::Auto => is_host(device),
            Update::Autograd => false,
            Update::Fused => true,
        }
    }
}

impl FromStr for Update {
    type Err = ConfigError;

    fn from_str(s: &str) -> Result<Self, ConfigError> {
        match s {
            "auto" => Ok(Update::Auto),
            "autograd" => Ok(Update::Autograd),
            "fused" => Ok(Update::Fused),
            _ => Err(ConfigError(format!(
                "unknown update {s:?}: use auto, autograd or fused"
            ))),
        }
    }
}

impl Default for ControlConfig {
    fn default() -> Self {
        ControlConfig {
            task: TaskName::CartpoleSwingup,
            scale: 1.0,
            temperature: Regime::Decoupled,
            tau: 0.25,
            alpha: 0.77,
            initial_temperature: 0.2,
            steps: 1_000_000,
            seed: 107,
            epoch_steps: 10_000,
            random_steps: 10_000,
            start_training: 5_000,
            batch_size: 256,
            eval_episodes: 100,
            checkpoint_episodes: 1,
            update: Update::Auto,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid control run settings: {0}")]
pub struct ConfigError(pub String);

impl ControlConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |message: String| Err(ConfigError(message));
        let positive = |name: &str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(ConfigError(format!(
                    "{name} must be a finite number > 0, not {value}"
                )))
            }
        };
        positive("scale", self.scale)?;
        positive("tau", self.tau)?;
        positive("initial_temperature", self.initial_temperature)?;
        if !self.alpha.is_finite() {
            return bad(format!("alpha must be finite, not {}", self.alpha));
        }
        if self.steps == 0 || !self.steps.is_multiple_of(EPISODE_STEPS) {
            return bad(format!(
                "steps must be a positive whole number of {EPISODE_STEPS}-step episodes, not {}",
                self.steps
            ));
        }
        for (name, value) in [
            ("epoch_steps", self.epoch_steps),
            ("batch_size", self.batch_size),
            ("eval_episodes", self.eval_episodes),
            ("checkpoint_episodes", self.checkpoint_episodes),
        ] {
            if value == 0 {
                return bad(format!("{name} must be at least 1"));
            }
        }
        if self.start_training == 0 {
            return bad("start_training must be at least 1 (updates need a transition)".into());
        }
        Ok(())
    }

    /// The regime's temperature for this task's k action dimensions.
    pub fn temperature_for(&self, dimensions: usize) -> Temperature {
        temperature(
            self.temperature,
            dimensions,
            self.scale,
            self.tau,
            self.alpha,
            self.initial_temperature,
        )
    }
}

impl RunConfig for ControlConfig {
    const KIND: RunKind = RunKind::Control;

    fn from_table(table: toml::Table) -> Result<Self, String> {
        let config =
            ControlConfig::deserialize(toml::Value::Table(table)).map_err(|e| e.to_string())?;
        config.validate().map_err(|e| e.to_string())?;
        Ok(config)
    }

    fn steps(&self) -> usize {
        self.steps
    }

    fn continues_as(&self, planned: &Self) -> bool {
        ControlConfig {
            steps: planned.steps,
            ..self.clone()
        } == *planned
    }

    fn to_toml(&self) -> String {
        toml::to_string(self).expect("a ControlConfig serialises")
    }

    fn from_toml(text: &str) -> Result<Self, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_protocol_and_valid() {
        let config = ControlConfig::default();
        config.validate().unwrap();
        assert_eq!((config.epoch_steps, config.random_steps), (10_000, 10_000));
        assert_eq!((config.start_training, config.batch_size), (5_000, 256));
        let text = toml::to_string(&config).unwrap();
        assert!(text.contains("task = \"cartpole-swingup\""), "{text}");
        assert_eq!(toml::from_str::<ControlConfig>(&text).unwrap(), config);
    }

    /// `auto` is the fused update on the CPU only; every name parses back, and others are refused.
    #[test]
    fn updates_parse_and_auto_is_fused_on_the_host_only() {
        for update in [Update::Auto, Update::Autograd, Update::Fused] {
            assert_eq!(update.as_str().parse::<Update>().unwrap(), update);
        }
        assert!("Fused".parse::<Update>().is_err() && "".parse::<Update>().is_err());
        assert!(
            Update::Auto.is_fused_on(Device::Cpu) && !Update::Auto.is_fused_on(Device::Cuda(0))
        );
        assert!(!Update::Autograd.is_fused_on(Device::Cpu));
        let text = "update = \"autograd\"";
        let config: ControlConfig = toml::from_str(text).unwrap();
        assert_eq!(config.update, Update::Autograd);
    }

    #[test]
    fn bad_settings_are_refused_whole() {
        for config in [
            ControlConfig {
                scale: 0.0,
                ..ControlConfig::default()
            },
            ControlConfig {
                tau: f64::NAN,
                ..ControlConfig::default()
            },
            ControlConfig {
                steps: 1500,
                ..ControlConfig::default()
            },
            ControlConfig {
                batch_size: 0,
                ..ControlConfig::default()
            },
        ] {
            assert!(config.validate().is_err(), "{config:?}");
        }
    }
}
