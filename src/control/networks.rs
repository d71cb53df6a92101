//! SAC's networks (spec: continuous-control §2): two critics Q(s, a) and a tanh-squashed Gaussian
//! actor, each an MLP with two hidden layers of 256 ReLU units, initialised as Haiku's `Linear`
//! (weights 1/√fan_in times a standard normal truncated to [−2, 2], biases 0).

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

pub const HIDDEN: i64 = 256;

/// log σ = MIN + (MAX − MIN)/2 · (tanh(x_σ) + 1) ∈ [−3, 2].
pub(super) const MIN_LOG_STD: f64 = -3.0;
pub(super) const MAX_LOG_STD: f64 = 2.0;

/// A linear layer under `path`, initialised from `rng` as Haiku does.
fn linear(path: nn::Path, inputs: i64, outputs: i64, rng: &mut ChaCha8Rng) -> nn::Linear {
    let layer = nn::linear(path, inputs, outputs, Default::default());
    let std = 1.0 / (inputs as f64).sqrt();
    let weights: Vec<f32> = (0..inputs * outputs)
        .map(|_| loop {
            let x: f64 = rng.sample(StandardNormal);
            if x.abs() <= 2.0 {
                break (x * std) as f32;
            }
        })
        .collect();
    tch::no_grad(|| {
        // tch stores a Linear's weight as [outputs, inputs].
        let device = layer.ws.device();
        let w = Tensor::from_slice(&weights)
            .view([outputs, inputs])
            .to_device(device);
        let mut ws = layer.ws.shallow_clone();
        ws.copy_(&w);
        if let Some(bs) = &layer.bs {
            let mut bs = bs.shallow_clone();
            let _ = bs.zero_();
        }
    });
    layer
}

/// input → 256 → ReLU → 256 → ReLU → output.
#[derive(Debug)]
pub struct Mlp {
    layers: [nn::Linear; 3],
}

impl Mlp {
    pub fn new(path: &nn::Path, inputs: i64, outputs: i64, rng: &mut ChaCha8Rng) -> Self {
        Mlp {
            layers: [
                linear(path / "l0", inputs, HIDDEN, rng),
                linear(path / "l1", HIDDEN, HIDDEN, rng),
                linear(path / "l2", HIDDEN, outputs, rng),
            ],
        }
    }

    pub fn layers(&self) -> [&nn::Linear; 3] {
        let [l0, l1, l2] = &self.layers;
        [l0, l1, l2]
    }

    pub fn forward(&self, x: &Tensor) -> Tensor {
        let [l0, l1, l2] = &self.layers;
        l2.forward(&l1.forward(&l0.forward(x).relu()).relu())
    }
}

/// The twin critics Q0, Q1 of concat(observation, action), the action in the agent's scaled box.
#[derive(Debug)]
pub struct Critics {
    q: [Mlp; 2],
}

impl Critics {
    pub fn new(path: &nn::Path, observations: i64, actions: i64, rng: &mut ChaCha8Rng) -> Self {
        Critics {
            q: [
                Mlp::new(&(path / "q0"), observations + actions, 1, rng),
                Mlp::new(&(path / "q1"), observations + actions, 1, rng),
            ],
        }
    }

    /// (Q0, Q1), each [B].
    pub fn forward(&self, observation: &Tensor, action: &Tensor) -> (Tensor, Tensor) {
        let input = Tensor::cat(&[observation, action], 1);
        let [q0, q1] = &self.q;
        (
            q0.forward(&input).squeeze_dim(1),
            q1.forward(&input).squeeze_dim(1),
        )
    }

    pub fn mlps(&self) -> [&Mlp; 2] {
        let [q0, q1] = &self.q;
        [q0, q1]
    }

    /// min(Q0, Q1), [B].
    pub fn min(&self, observation: &Tensor, action: &Tensor) -> Tensor {
        let (q0, q1) = self.forward(observation, action);
        q0.minimum(&q1)
    }
}

/// A policy sample: the action and its log-probability.
#[derive(Debug)]
pub struct Sample {
    /// [B, k], in [−s, s]^k.
    pub action: Tensor,
    /// [B].
    pub log_prob: Tensor,
}

/// The actor: an MLP with 2k outputs (μ, x_σ), the Gaussian u = μ + σ ⊙ ε squashed as
/// a = s · tanh(u).
#[derive(Debug)]
pub struct Actor {
    mlp: Mlp,
    dimensions: i64,
    scale: f64,
}

impl Actor {
    pub fn new(
        path: &nn::Path,
        observations: i64,
        dimensions: i64,
        scale: f64,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        Actor {
            mlp: Mlp::new(&(path / "pi"), observations, 2 * dimensions, rng),
            dimensions,
            scale,
        }
    }

    pub fn mlp(&self) -> &Mlp {
        &self.mlp
    }

    /// n, the observation's length.
    pub fn observations(&self) -> usize {
        self.mlp.layers[0].ws.size()[1] as usize
    }

    /// k, the action's.
    pub fn dimensions(&self) -> usize {
        self.dimensions as usize
    }

    /// s: actions lie in [−s, s]^k.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// (μ, log σ), each [B, k].
    fn distribution(&self, observation: &Tensor) -> (Tensor, Tensor) {
        let out = self.mlp.forward(observation);
        let mu = out.narrow(1, 0, self.dimensions);
        let x_sigma = out.narrow(1, self.dimensions, self.dimensions);
        let log_std = (x_sigma.tanh() + 1.0) * ((MAX_LOG_STD - MIN_LOG_STD) / 2.0) + MIN_LOG_STD;
        (mu, log_std)
    }

    /// A reparameterised sample with the noise `epsilon` ([B, k] standard normal):
    ///   ln π(a|s) = −(k/2) ln 2π − Σ log σ − ‖ε‖²/2 + Σ_i [2·softplus(2u_i) − ln 4 − 2u_i] − k ln s
    /// where the bracket is −ln(1 − tanh² u_i) in a form that stays finite for large |u|.
    pub fn sample(&self, observation: &Tensor, epsilon: &Tensor) -> Sample {
        let (mu, log_std) = self.distribution(observation);
        let u = &mu + log_std.exp() * epsilon;
        let k = self.dimensions as f64;
        let gaussian = -log_std.sum_dim_intlist(1, false, Kind::Float)
            - epsilon.square().sum_dim_intlist(1, false, Kind::Float) * 0.5
            - 0.5 * k * (2.0 * std::f64::consts::PI).ln();
        let two_u = &u * 2.0;
        let squash =
            (two_u.softplus() * 2.0 - &two_u - 4f64.ln()).sum_dim_intlist(1, false, Kind::Float);
        Sample {
            action: u.tanh() * self.scale,
            log_prob: gaussian + squash - k * self.scale.ln(),
        }
    }

    /// The deterministic (evaluation) action s · tanh(μ).
    pub fn mode(&self, observation: &Tensor) -> Tensor {
        let (mu, _) = self.distribution(observation);
        mu.tanh() * self.scale
    }
}

/// A [rows, columns] tensor of standard normal noise drawn from `rng`, on `device`.
pub fn normal_noise(rng: &mut ChaCha8Rng, rows: usize, columns: usize, device: Device) -> Tensor {
    let values: Vec<f32> = (0..rows * columns)
        .map(|_| rng.sample::<f64, _>(StandardNormal) as f32)
        .collect();
    Tensor::from_slice(&values)
        .view([rows as i64, columns as i64])
        .to_device(device)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn actor(scale: f64) -> (nn::VarStore, Actor) {
        let vs = nn::VarStore::new(Device::Cpu);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let actor = Actor::new(&vs.root(), 3, 2, scale, &mut rng);
        (vs, actor)
    }

    /// The log-probability of the squashed sample equals the change of variables done directly:
    /// ln N(u; μ, σ) − Σ ln(s · (1 − tanh² u)).
    #[test]
    fn squashed_log_prob_is_the_change_of_variables() {
        let (_vs, actor) = actor(0.25);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let obs = normal_noise(&mut rng, 5, 3, Device::Cpu);
        let eps = normal_noise(&mut rng, 5, 2, Device::Cpu);
        let sample = actor.sample(&obs, &eps);
        let (mu, log_std) = actor.distribution(&obs);
        let u = &mu + log_std.exp() * &eps;
        let normal = (-(&u - &mu).square() / (log_std.exp().square() * 2.0)
            - &log_std
            - 0.5 * (2.0 * std::f64::consts::PI).ln())
        .sum_dim_intlist(1, false, Kind::Float);
        let jacobian =
            ((-u.tanh().square() + 1.0) * 0.25)
                .log()
                .sum_dim_intlist(1, false, Kind::Float);
        let direct = normal - jacobian;
        let diff = (&sample.log_prob - &direct).abs().max().double_value(&[]);
        assert!(diff < 1e-4, "{diff}");
        // Actions stay in the box [−s, s].
        assert!(sample.action.abs().max().double_value(&[]) <= 0.25);
    }

    #[test]
    fn log_std_is_squashed_into_its_range_and_mode_is_deterministic() {
        let (_vs, actor) = actor(4.0);
        let obs = Tensor::from_slice(&[100f32, -100.0, 50.0]).view([1, 3]);
        let (_, log_std) = actor.distribution(&obs);
        let (lo, hi) = (
            log_std.min().double_value(&[]),
            log_std.max().double_value(&[]),
        );
        assert!((MIN_LOG_STD..=MAX_LOG_STD).contains(&lo) && hi <= MAX_LOG_STD);
        let a = actor.mode(&obs);
        assert!(a.equal(&actor.mode(&obs)));
        assert!(a.abs().max().double_value(&[]) <= 4.0);
    }

    /// Haiku's initialisation: weights within ±2/√fan_in with a standard deviation of about
    /// 0.88/√fan_in (the truncated normal's), biases zero.
    #[test]
    fn layers_start_as_haikus() {
        let vs = nn::VarStore::new(Device::Cpu);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let layer = linear(vs.root() / "x", 400, 300, &mut rng);
        let bound = 2.0 / 20.0;
        assert!(layer.ws.abs().max().double_value(&[]) <= bound + 1e-7);
        let std = layer.ws.std(true).double_value(&[]) * 20.0;
        assert!((std - 0.8796).abs() < 0.01, "{std}");
        assert_eq!(
            layer.bs.as_ref().unwrap().abs().max().double_value(&[]),
            0.0
        );
    }
}
