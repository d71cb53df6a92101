//! One SAC agent and its gradient step (spec: continuous-control §3), as the reference does it:
//!
//! 1. critic target (no gradient), with a fresh sample a' ~ π(·|s') of the current actor:
//!    y = r + γ (1 − terminal) (min_i Q̄_i(s', a') − t ln π(a'|s'))
//! 2. critic loss Σ_i mean (Q_i(s, a) − y)², one Adam step (lr 10⁻³);
//! 3. actor loss Σ_batch (t ln π(ã|s) − min_i Q_i(s, ã)) with ã reparameterised, through the
//!    critics just updated (a batch *sum*, as the reference's broadcasting works out), one Adam
//!    step (lr 3·10⁻⁴);
//! 4. if the temperature is learned, a fresh sample of the updated actor gives mean(−ln π) for its
//!    step (see `LogTemperature`);
//! 5. target critics Q̄ ← 0.995 Q̄ + 0.005 Q.
//!
//! Steps 1–4 run through autograd, or on the CPU through `fused`, the same update with its
//! gradients written out (about 1.4 times as fast; the two agree to float32 rounding).

use std::path::Path;

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::nn::VarStore;
use tch::{Device, Kind, TchError, Tensor};

use super::fused::{Acting, Fused};
use super::networks::{normal_noise, Actor, Critics};
use super::replay::Batch;
use super::temperature::{LogTemperature, Temperature};
use crate::device::{is_host, to_host};
use crate::optim::adam::{Adam, GroupConfig};

use super::hyperparameters::{ACTOR_LR, CRITIC_LR, EMA, GAMMA};

/// The temperature as training holds it: fixed, or learned towards a target entropy.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum TemperatureState {
    Fixed(f64),
    Learned {
        log: LogTemperature,
        target_entropy: f64,
    },
}

impl TemperatureState {
    pub fn new(temperature: Temperature) -> Self {
        match temperature {
            Temperature::Fixed(t) => TemperatureState::Fixed(t),
            Temperature::Learned {
                initial,
                target_entropy,
            } => TemperatureState::Learned {
                log: LogTemperature::new(initial),
                target_entropy,
            },
        }
    }

    pub fn value(&self) -> f64 {
        match self {
            TemperatureState::Fixed(t) => *t,
            TemperatureState::Learned { log, .. } => log.value(),
        }
    }
}

/// What one update measured.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct UpdateStats {
    pub critic_loss: f64,
    /// The batch sum, as the reference logs it.
    pub actor_loss: f64,
    /// 0 for a fixed temperature.
    pub temperature_loss: f64,
    /// mean(−ln π(ã|s)) of the actor step's sample: the policy's entropy, estimated.
    pub entropy: f64,
    /// The temperature the update used.
    pub temperature: f64,
}

pub struct Agent {
    actor_vars: VarStore,
    pub actor: Actor,
    critic_vars: VarStore,
    critics: Critics,
    target_vars: VarStore,
    targets: Critics,
    actor_adam: Adam,
    critic_adam: Adam,
    pub temperature: TemperatureState,
    dimensions: usize,
    gradients: Gradients,
}

/// How the agent's update computes its gradients.
enum Gradients {
    /// libtorch's autograd, on any device.
    Autograd,
    /// `fused`'s, written out, on the CPU: its buffers (made for the first batch's size) and its
    /// way to act.
    Fused {
        buffers: Option<Box<Fused>>,
        acting: Acting,
    },
}

const FILES: [&str; 5] = [
    "actor.safetensors",
    "critics.safetensors",
    "target_critics.safetensors",
    "actor_adam.safetensors",
    "critic_adam.safetensors",
];

impl Agent {
    /// Fresh networks from `rng` (the actor first, then the critics; the targets start as copies).
    /// With `fused` (host memory only) the update's gradients are `fused`'s, else autograd's.
    pub fn new(
        observations: usize,
        dimensions: usize,
        scale: f64,
        temperature: Temperature,
        device: Device,
        fused: bool,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self, TchError> {
        if fused && !is_host(device) {
            return Err(TchError::Kind(format!(
                "the fused SAC update runs in host memory, not on {device:?}"
            )));
        }
        let (n, k) = (observations as i64, dimensions as i64);
        let actor_vars = VarStore::new(device);
        let actor = Actor::new(&actor_vars.root(), n, k, scale, rng);
        let critic_vars = VarStore::new(device);
        let critics = Critics::new(&critic_vars.root(), n, k, rng);
        let mut target_vars = VarStore::new(device);
        let targets = Critics::new(&target_vars.root(), n, k, rng);
        target_vars.copy(&critic_vars)?;
        target_vars.freeze();
        let adam = |vars: &VarStore, lr| {
            Adam::new(
                vars,
                vec![GroupConfig {
                    lr,
                    weight_decay: 0.0,
                }],
                |_| 0,
            )
        };
        Ok(Agent {
            actor_adam: adam(&actor_vars, ACTOR_LR),
            critic_adam: adam(&critic_vars, CRITIC_LR),
            actor_vars,
            actor,
            critic_vars,
            critics,
            target_vars,
            targets,
            temperature: TemperatureState::new(temperature),
            dimensions,
            gradients: if fused {
                Gradients::Fused {
                    buffers: None,
                    acting: Acting::default(),
                }
            } else {
                Gradients::Autograd
            },
        })
    }

    pub fn device(&self) -> Device {
        self.actor_vars.device()
    }

    /// One gradient step on `batch`, its noise drawn from `rng`: the four sub-steps below, in order.
    pub fn update(&mut self, batch: &Batch, rng: &mut ChaCha8Rng) -> UpdateStats {
        let temperature = self.temperature.value();
        let critic_loss = self.critic_step(batch, rng);
        let (actor_loss, entropy) = self.actor_step(batch, rng);
        let temperature_loss = self.temperature_step(batch, rng);
        self.update_targets();
        UpdateStats {
            critic_loss,
            actor_loss,
            temperature_loss,
            entropy,
            temperature,
        }
    }

    /// The fused update's buffers for `batch`, when the agent takes that update.
    fn fused<'a>(
        gradients: &'a mut Gradients,
        actor: &Actor,
        critics: &Critics,
        batch: &Batch,
    ) -> Option<&'a mut Fused> {
        let Gradients::Fused { buffers, .. } = gradients else {
            return None;
        };
        let size = batch.reward.size()[0] as usize;
        if buffers.as_ref().is_none_or(|f| f.batch() != size) {
            *buffers = Some(Box::new(Fused::new(actor, critics, size)));
        }
        buffers.as_deref_mut()
    }

    fn noise(&self, batch: &Batch, rng: &mut ChaCha8Rng) -> Tensor {
        let size = batch.reward.size()[0] as usize;
        normal_noise(rng, size, self.dimensions, self.device())
    }

    /// Steps 1–2: the soft target y and one Adam step on Σ_i mean (Q_i(s, a) − y)²; the loss.
    pub fn critic_step(&mut self, batch: &Batch, rng: &mut ChaCha8Rng) -> f64 {
        let t = self.temperature.value();
        let next_noise = self.noise(batch, rng);
        if let Some(fused) = Self::fused(&mut self.gradients, &self.actor, &self.critics, batch) {
            let loss = tch::no_grad(|| {
                fused.critic_gradients_of(
                    &self.actor,
                    &self.critics,
                    &self.targets,
                    batch,
                    t,
                    &next_noise,
                )
            });
            self.critic_adam.step_with(fused.critic_gradients());
            return loss;
        }
        let target = tch::no_grad(|| {
            let next = self.actor.sample(&batch.next_observation, &next_noise);
            let value = self.targets.min(&batch.next_observation, &next.action) - next.log_prob * t;
            (-&batch.terminal + 1.0) * value * GAMMA + &batch.reward
        });
        self.critic_adam.zero_grad();
        let (q0, q1) = self.critics.forward(&batch.observation, &batch.action);
        let loss =
            (&q0 - &target).square().mean(Kind::Float) + (&q1 - &target).square().mean(Kind::Float);
        loss.backward();
        self.critic_adam.step();
        loss.double_value(&[])
    }

    /// Step 3: one Adam step on Σ_batch (t ln π(ã|s) − min_i Q_i(s, ã)) with the critics frozen;
    /// the loss and mean(−ln π(ã|s)).
    pub fn actor_step(&mut self, batch: &Batch, rng: &mut ChaCha8Rng) -> (f64, f64) {
        let t = self.temperature.value();
        let noise = self.noise(batch, rng);
        if let Some(fused) = Self::fused(&mut self.gradients, &self.actor, &self.critics, batch) {
            let outcome = tch::no_grad(|| {
                fused.actor_gradients_of(&self.actor, &self.critics, batch, t, &noise)
            });
            self.actor_adam.step_with(fused.actor_gradients());
            return (outcome.loss, outcome.entropy);
        }
        self.actor_adam.zero_grad();
        self.critic_vars.freeze();
        let sample = self.actor.sample(&batch.observation, &noise);
        let q = self.critics.min(&batch.observation, &sample.action);
        let loss = (&sample.log_prob * t - q).sum(Kind::Float);
        loss.backward();
        self.critic_vars.unfreeze();
        self.actor_adam.step();
        let entropy = -sample.log_prob.mean(Kind::Float).double_value(&[]);
        (loss.double_value(&[]), entropy)
    }

    /// Step 4: a learned temperature's step on a fresh sample of the updated actor (its loss; 0 and
    /// no draw for a fixed temperature).
    pub fn temperature_step(&mut self, batch: &Batch, rng: &mut ChaCha8Rng) -> f64 {
        if matches!(self.temperature, TemperatureState::Fixed(_)) {
            return 0.0;
        }
        let fresh = self.noise(batch, rng);
        let mean_neg_log_prob = tch::no_grad(|| {
            match Self::fused(&mut self.gradients, &self.actor, &self.critics, batch) {
                Some(fused) => fused.mean_negative_log_prob(&self.actor, batch, &fresh),
                None => -self
                    .actor
                    .sample(&batch.observation, &fresh)
                    .log_prob
                    .mean(Kind::Float)
                    .double_value(&[]),
            }
        });
        match &mut self.temperature {
            TemperatureState::Fixed(_) => 0.0,
            TemperatureState::Learned {
                log,
                target_entropy,
            } => log.update(mean_neg_log_prob, *target_entropy),
        }
    }

    /// Step 5: Q̄ ← EMA · Q̄ + (1 − EMA) · Q.
    pub fn update_targets(&mut self) {
        tch::no_grad(|| {
            let online = self.critic_vars.variables();
            for (name, mut target) in self.target_vars.variables() {
                let _ = target.lerp_(&online[&name], 1.0 - EMA);
            }
        });
    }

    /// Actions for a batch of observations [B, n]: sampled with the noise `epsilon`, or the
    /// deterministic s · tanh(μ) when `epsilon` is None.
    pub fn act(&mut self, observation: &Tensor, epsilon: Option<&Tensor>) -> Vec<f32> {
        if let Gradients::Fused { acting, .. } = &mut self.gradients {
            return tch::no_grad(|| acting.act(&self.actor, observation, epsilon));
        }
        let action = tch::no_grad(|| match epsilon {
            Some(eps) => self.actor.sample(observation, eps).action,
            None => self.actor.mode(observation),
        });
        Vec::<f32>::try_from(to_host(&action.flatten(0, -1))).expect("actions are f32")
    }

    /// Writes the networks and both optimisers' states into `dir` (the temperature travels in the
    /// checkpoint's JSON).
    pub fn save(&self, dir: &Path) -> Result<(), TchError> {
        self.actor_vars.save(dir.join(FILES[0]))?;
        self.critic_vars.save(dir.join(FILES[1]))?;
        self.target_vars.save(dir.join(FILES[2]))?;
        self.actor_adam.save(&dir.join(FILES[3]))?;
        self.critic_adam.save(&dir.join(FILES[4]))
    }

    pub fn load(&mut self, dir: &Path, temperature: TemperatureState) -> Result<(), TchError> {
        self.actor_vars.load(dir.join(FILES[0]))?;
        self.critic_vars.load(dir.join(FILES[1]))?;
        self.target_vars.load(dir.join(FILES[2]))?;
        self.actor_adam.load(&dir.join(FILES[3]))?;
        self.critic_adam.load(&dir.join(FILES[4]))?;
        self.temperature = temperature;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::replay::Replay;
    use crate::control::temperature::Temperature;
    use rand::{Rng, SeedableRng};

    /// The fused update and autograd's take the same steps: after 30 updates of two agents from one
    /// seed on the same batches and noise, their losses and deterministic actions agree to float32
    /// rounding (a learned temperature, so that all four sub-steps run).
    #[test]
    fn fused_and_autograd_agents_train_alike() {
        let (n, k, scale) = (4, 2, 0.5);
        let temperature = Temperature::Learned {
            initial: 0.2,
            target_entropy: -1.0,
        };
        let agent = |fused| {
            let mut rng = ChaCha8Rng::seed_from_u64(9);
            Agent::new(n, k, scale, temperature, Device::Cpu, fused, &mut rng).unwrap()
        };
        let (mut fused, mut autograd) = (agent(true), agent(false));
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        let mut replay = Replay::new(n, k);
        for i in 0..500 {
            let mut draw =
                |len| -> Vec<f32> { (0..len).map(|_| rng.gen_range(-1.0..1.0)).collect() };
            let (s, a, s2) = (draw(n), draw(k), draw(n));
            replay.push(&s, &a, s[0] - a[1], &s2, i % 50 == 49);
        }
        let observation = normal_noise(&mut rng, 16, n, Device::Cpu);
        for step in 0..30 {
            let batch = replay.sample(128, &mut ChaCha8Rng::seed_from_u64(step), Device::Cpu);
            let a = fused.update(&batch, &mut ChaCha8Rng::seed_from_u64(100 + step));
            let b = autograd.update(&batch, &mut ChaCha8Rng::seed_from_u64(100 + step));
            for (x, y) in [
                (a.critic_loss, b.critic_loss),
                (a.actor_loss, b.actor_loss),
                (a.temperature_loss, b.temperature_loss),
                (a.entropy, b.entropy),
                (a.temperature, b.temperature),
            ] {
                assert!(
                    (x - y).abs() <= 1e-4 * y.abs().max(1.0),
                    "step {step}: {a:?} vs {b:?}"
                );
            }
        }
        let epsilon = normal_noise(&mut rng, 16, k, Device::Cpu);
        for noise in [None, Some(&epsilon)] {
            let (a, b) = (
                fused.act(&observation, noise),
                autograd.act(&observation, noise),
            );
            assert_eq!(a.len(), 16 * k);
            let diff = a
                .iter()
                .zip(&b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f32::max);
            assert!(diff < 1e-4, "actions differ by {diff}");
        }
    }

    #[test]
    fn the_fused_update_refuses_devices_other_than_the_host() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let temperature = Temperature::Fixed(0.1);
        assert!(Agent::new(3, 1, 1.0, temperature, Device::Cuda(0), true, &mut rng).is_err());
    }
}
