//! SAC's update on the CPU with its gradients written out (spec: continuous-control §3): the same
//! losses, samples and Adam steps as `sac`'s autograd update, computed as BLAS products into
//! buffers allocated once plus Rust loops for everything elementwise.
//!
//! Why: at batch 256 the update's arithmetic is seventeen 256 × 256 by 256 × 256 products, but the
//! autograd update took about twice their time again: a few hundred libtorch
//! operations, each with its own allocation, dispatch and pass over memory. Here every large
//! product is one `mm_out` into its buffer and the rest fuses into a few passes, (`fragflow bench control`
//! measures both against the products alone; the README has the figures).
//!
//! Each MLP (spec §2) is h0 = relu(x W0ᵀ + b0), h1 = relu(h0 W1ᵀ + b1), o = h1 W2ᵀ + b2, and its
//! backward pass from g = ∂L/∂o is
//!   ∂W2 = gᵀ h1,  ∂b2 = Σ_rows g,  g1 = (g W2) ⊙ [h1 > 0]
//!   ∂W1 = g1ᵀ h0, ∂b1 = Σ_rows g1, g0 = (g1 W1) ⊙ [h0 > 0]
//!   ∂W0 = g0ᵀ x,  ∂b0 = Σ_rows g0, ∂L/∂x = g0 W0.
//! The squashed Gaussian's (see `networks::Actor::sample`), with u = μ + σ ε, a = s tanh u,
//! log σ = −3 + 2.5 (tanh x_σ + 1) and ∂(2 softplus(2u) − 2u)/∂u = 2 tanh u:
//!   ∂L/∂u = ∂L/∂a · s (1 − tanh² u) + ∂L/∂ln π · 2 tanh u,  ∂L/∂μ = ∂L/∂u,
//!   ∂L/∂log σ = ∂L/∂u · σ ε − ∂L/∂ln π,  ∂L/∂x_σ = ∂L/∂log σ · 2.5 (1 − tanh² x_σ).
//!
//! The loops are compiled for the vector extensions the CPU has (`multiversion`, picked at run
//! time); as Rust never fuses a multiply and an add by itself, each version computes the same
//! floats. The results equal autograd's to float32 rounding, not bit for bit (sums run in other
//! orders, and tanh and exp are Rust's), so a run's config names which update it takes
//! (`ControlConfig::update`).

use std::collections::BTreeMap;

use multiversion::multiversion;

use tch::{nn, Device, Kind, Tensor};

use super::hyperparameters::GAMMA;
use super::networks::{Actor, Critics, Mlp, HIDDEN, MAX_LOG_STD, MIN_LOG_STD};
use super::replay::Batch;
use crate::device::is_host;

/// The values of a contiguous float32 tensor in host memory.
fn values(t: &Tensor) -> &[f32] {
    assert!(
        is_host(t.device()) && t.kind() == Kind::Float && t.is_contiguous(),
        "the fused update reads contiguous float32 host tensors"
    );
    let numel = t.numel();
    if numel == 0 {
        return &[];
    }
    // SAFETY: a contiguous float32 host tensor of `numel` elements starts at its data pointer, and
    // the slice borrows the tensor, so its storage outlives the slice. Nothing writes it meanwhile:
    // the update runs on one thread, and it calls no libtorch operation writing a buffer while a
    // slice of that buffer is alive.
    unsafe { std::slice::from_raw_parts(t.data_ptr() as *const f32, numel) }
}

/// The values of a contiguous float32 host tensor, to write.
fn values_mut(t: &mut Tensor) -> &mut [f32] {
    assert!(
        is_host(t.device()) && t.kind() == Kind::Float && t.is_contiguous(),
        "the fused update writes contiguous float32 host tensors"
    );
    let numel = t.numel();
    if numel == 0 {
        return &mut [];
    }
    // SAFETY: as in `values`; the buffers written are this module's own (allocated by `zeros`
    // and never shared), so the exclusive borrow of the tensor is the only access to them.
    unsafe { std::slice::from_raw_parts_mut(t.data_ptr() as *mut f32, numel) }
}

/// A float32 buffer on `device` (the host: `sac::Agent` takes the fused update there only).
fn zeros(shape: &[i64], device: Device) -> Tensor {
    Tensor::zeros(shape, (Kind::Float, device))
}

/// `out[j] = Σ_r g[r, j]` over a row-major [rows, out.len()] matrix.
#[multiversion(targets = "simd")]
fn column_sums(g: &[f32], out: &mut [f32]) {
    out.fill(0.0);
    for row in g.chunks_exact(out.len()) {
        for (o, &x) in out.iter_mut().zip(row) {
            *o += x;
        }
    }
}

/// g ← g ⊙ [h > 0] on a row-major [rows, width] matrix: ReLU's backward pass, from its output as
/// autograd takes it, and with `sums` (of length width) the column sums of the result, the bias's
/// gradient, in the same pass. A select, not a branch: the signs are as good as random, and a
/// mispredicted branch per value costs more than the rest of the pass.
#[multiversion(targets = "simd")]
fn relu_backward(g: &mut [f32], h: &[f32], width: usize, sums: Option<&mut [f32]>) {
    match sums {
        None => {
            for (g, &h) in g.iter_mut().zip(h) {
                *g = if h > 0.0 { *g } else { 0.0 };
            }
        }
        Some(sums) => {
            sums.fill(0.0);
            for (g, h) in g.chunks_exact_mut(width).zip(h.chunks_exact(width)) {
                for ((g, &h), sum) in g.iter_mut().zip(h).zip(sums.iter_mut()) {
                    *g = if h > 0.0 { *g } else { 0.0 };
                    *sum += *g;
                }
            }
        }
    }
}

/// z ← z + b on every row of a row-major [rows, b.len()] matrix, then with `relu` z ← max(z, 0):
/// a layer's bias (and activation) in the pass after its product.
#[multiversion(targets = "simd")]
fn add_bias(z: &mut [f32], b: &[f32], relu: bool) {
    for row in z.chunks_exact_mut(b.len()) {
        for (z, &b) in row.iter_mut().zip(b) {
            let sum = *z + b;
            *z = if relu && sum <= 0.0 { 0.0 } else { sum };
        }
    }
}

/// o = h W2ᵀ + b2 for the last layer's few outputs (one for a critic, 2k for the actor): a dot
/// product of length 256 per row and output, in sixteen running sums that the compiler keeps in
/// vector registers. BLAS pads so narrow a product to its kernel's width: this took a third of the
/// time of its call.
#[multiversion(targets = "simd")]
fn output_layer(h: &[f32], w: &[f32], b: &[f32], out: &mut [f32]) {
    const LANES: usize = 16;
    let width = w.len() / b.len();
    for (row, out) in h.chunks_exact(width).zip(out.chunks_exact_mut(b.len())) {
        for ((o, weights), &bias) in out.iter_mut().zip(w.chunks_exact(width)).zip(b) {
            let mut sums = [0f32; LANES];
            let (head, tail) = row.split_at(width - width % LANES);
            for (x, y) in head.chunks_exact(LANES).zip(weights.chunks_exact(LANES)) {
                for lane in 0..LANES {
                    sums[lane] += x[lane] * y[lane];
                }
            }
            let rest: f32 = tail
                .iter()
                .zip(&weights[head.len()..])
                .map(|(x, y)| x * y)
                .sum();
            *o = sums.iter().sum::<f32>() + rest + bias;
        }
    }
}

/// libtorch's softplus (β = 1, threshold 20).
fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        x
    } else {
        x.exp().ln_1p()
    }
}

/// One layer's weight [out, in] and bias [out].
fn parameters(layer: &nn::Linear) -> (&Tensor, &Tensor) {
    (
        &layer.ws,
        layer.bs.as_ref().expect("SAC's layers have biases"),
    )
}

/// One MLP's activations over a batch, kept for its backward pass.
struct Pass {
    h0: Tensor,
    h1: Tensor,
    out: Tensor,
}

impl Pass {
    fn new(batch: i64, outputs: i64, device: Device) -> Self {
        Pass {
            h0: zeros(&[batch, HIDDEN], device),
            h1: zeros(&[batch, HIDDEN], device),
            out: zeros(&[batch, outputs], device),
        }
    }

    /// The forward pass of `mlp` on x [B, in].
    fn forward(&mut self, mlp: &Mlp, x: &Tensor) {
        let [l0, l1, l2] = mlp.layers();
        let (w0, b0) = parameters(l0);
        let (w1, b1) = parameters(l1);
        let (w2, b2) = parameters(l2);
        let _ = x.mm_out(&self.h0, &w0.tr());
        add_bias(values_mut(&mut self.h0), values(b0), true);
        let _ = self.h0.mm_out(&self.h1, &w1.tr());
        add_bias(values_mut(&mut self.h1), values(b1), true);
        output_layer(
            values(&self.h1),
            values(w2),
            values(b2),
            values_mut(&mut self.out),
        );
    }
}

/// Gradient buffers shaped like an MLP's parameters, under the variables' names.
struct Gradients {
    weights: [Tensor; 3],
    biases: [Tensor; 3],
}

impl Gradients {
    fn new(mlp: &Mlp) -> Self {
        let shaped = |t: &Tensor| zeros(&t.size(), t.device());
        let [l0, l1, l2] = mlp.layers();
        Gradients {
            weights: [&l0.ws, &l1.ws, &l2.ws].map(shaped),
            biases: [l0, l1, l2].map(|l| shaped(parameters(l).1)),
        }
    }

    /// (name, gradient) with the names `Mlp::new` gives its variables under `prefix`.
    fn named(&self, prefix: &str) -> impl Iterator<Item = (String, Tensor)> + '_ {
        let prefix = prefix.to_owned();
        (0..3).flat_map(move |i| {
            [
                (format!("{prefix}.l{i}.weight"), &self.weights[i]),
                (format!("{prefix}.l{i}.bias"), &self.biases[i]),
            ]
            .map(|(name, t)| (name, t.shallow_clone()))
        })
    }
}

/// The backward pass's buffers: ∂L/∂o, ∂L/∂h1 and ∂L/∂h0 (masked in place into ∂L/∂z).
struct Backward {
    g_out: Tensor,
    g1: Tensor,
    g0: Tensor,
}

impl Backward {
    fn new(batch: i64, outputs: i64, device: Device) -> Self {
        Backward {
            g_out: zeros(&[batch, outputs], device),
            g1: zeros(&[batch, HIDDEN], device),
            g0: zeros(&[batch, HIDDEN], device),
        }
    }

    /// From `g_out` back to ∂L/∂z0 in `g0`, the parameters' gradients written when `gradients`
    /// is given (`x` is the pass's input).
    fn run(&mut self, mlp: &Mlp, pass: &Pass, x: &Tensor, gradients: Option<&mut Gradients>) {
        let [_, l1, l2] = mlp.layers();
        let width = HIDDEN as usize;
        let _ = self.g_out.mm_out(&self.g1, &l2.ws);
        match gradients {
            None => {
                relu_backward(values_mut(&mut self.g1), values(&pass.h1), width, None);
                let _ = self.g1.mm_out(&self.g0, &l1.ws);
                relu_backward(values_mut(&mut self.g0), values(&pass.h0), width, None);
            }
            Some(g) => {
                let [b0, b1, b2] = &mut g.biases;
                column_sums(values(&self.g_out), values_mut(b2));
                let _ = self.g_out.tr().mm_out(&g.weights[2], &pass.h1);
                let h1 = values(&pass.h1);
                relu_backward(values_mut(&mut self.g1), h1, width, Some(values_mut(b1)));
                let _ = self.g1.tr().mm_out(&g.weights[1], &pass.h0);
                let _ = self.g1.mm_out(&self.g0, &l1.ws);
                let h0 = values(&pass.h0);
                relu_backward(values_mut(&mut self.g0), h0, width, Some(values_mut(b0)));
                let _ = self.g0.tr().mm_out(&g.weights[0], x);
            }
        }
    }
}

/// A batch of squashed Gaussian samples and what their backward pass needs, per (row, dimension).
struct Squashed {
    log_prob: Vec<f32>,
    tanh_u: Vec<f32>,
    tanh_x_sigma: Vec<f32>,
    sigma_epsilon: Vec<f32>,
}

impl Squashed {
    fn new(batch: usize, dimensions: usize) -> Self {
        Squashed {
            log_prob: vec![0.0; batch],
            tanh_u: vec![0.0; batch * dimensions],
            tanh_x_sigma: vec![0.0; batch * dimensions],
            sigma_epsilon: vec![0.0; batch * dimensions],
        }
    }
}

/// The actor's forward pass for acting, with buffers kept per row count (one for training's
/// steps, the evaluation episodes' count for tests): a few products and one loop, where autograd's
/// way was about twenty libtorch operations for one row.
#[derive(Default)]
pub struct Acting {
    passes: Vec<(usize, Pass)>,
}

impl Acting {
    /// Actions for observations [rows, n], row after row: s · tanh(μ + σ ε) with the noise
    /// `epsilon` [rows, k], or the deterministic s · tanh(μ) without.
    pub fn act(
        &mut self,
        actor: &Actor,
        observation: &Tensor,
        epsilon: Option<&Tensor>,
    ) -> Vec<f32> {
        let rows = observation.size()[0] as usize;
        let k = actor.dimensions();
        let at = match self.passes.iter().position(|(r, _)| *r == rows) {
            Some(at) => at,
            None => {
                let device = observation.device();
                self.passes
                    .push((rows, Pass::new(rows as i64, 2 * k as i64, device)));
                self.passes.len() - 1
            }
        };
        let pass = &mut self.passes[at].1;
        pass.forward(actor.mlp(), observation);
        let out = values(&pass.out);
        let epsilon = epsilon.map(values);
        let scale = actor.scale() as f32;
        let half_range = ((MAX_LOG_STD - MIN_LOG_STD) / 2.0) as f32;
        let mut actions = Vec::with_capacity(rows * k);
        for (b, row) in out.chunks_exact(2 * k).enumerate() {
            for i in 0..k {
                let u = match epsilon {
                    Some(eps) => {
                        let log_std = (row[k + i].tanh() + 1.0) * half_range + MIN_LOG_STD as f32;
                        row[i] + log_std.exp() * eps[b * k + i]
                    }
                    None => row[i],
                };
                actions.push(u.tanh() * scale);
            }
        }
        actions
    }
}

/// The fused update's buffers for one agent and batch size.
pub struct Fused {
    batch: usize,
    observations: usize,
    dimensions: usize,
    actor_pass: Pass,
    actor_backward: Backward,
    actor_gradients: Gradients,
    critic_passes: [Pass; 2],
    critic_backward: [Backward; 2],
    critic_gradients: [Gradients; 2],
    /// The same buffers by variable name, for `Adam::step_with` (made once, not per step).
    critic_named: BTreeMap<String, Tensor>,
    actor_named: BTreeMap<String, Tensor>,
    /// ∂L/∂a from each critic, [B, k].
    action_gradients: [Tensor; 2],
    /// concat(s, a), [B, n + k].
    input: Tensor,
    squashed: Squashed,
    target: Vec<f32>,
}

/// What the actor step returns: the loss Σ_batch (t ln π − min Q) and mean(−ln π).
pub struct ActorOutcome {
    pub loss: f64,
    pub entropy: f64,
}

impl Fused {
    pub fn new(actor: &Actor, critics: &Critics, batch: usize) -> Self {
        let (n, k) = (actor.observations(), actor.dimensions());
        let b = batch as i64;
        let [q0, q1] = critics.mlps();
        let device = actor.mlp().layers()[0].ws.device();
        let actor_gradients = Gradients::new(actor.mlp());
        let critic_gradients = [Gradients::new(q0), Gradients::new(q1)];
        let [g0, g1] = &critic_gradients;
        let critic_named = g0.named("q0").chain(g1.named("q1")).collect();
        let actor_named = actor_gradients.named("pi").collect();
        Fused {
            batch,
            observations: n,
            dimensions: k,
            actor_pass: Pass::new(b, 2 * k as i64, device),
            actor_backward: Backward::new(b, 2 * k as i64, device),
            actor_gradients,
            critic_passes: [Pass::new(b, 1, device), Pass::new(b, 1, device)],
            critic_backward: [Backward::new(b, 1, device), Backward::new(b, 1, device)],
            critic_gradients,
            critic_named,
            actor_named,
            action_gradients: [zeros(&[b, k as i64], device), zeros(&[b, k as i64], device)],
            input: zeros(&[b, (n + k) as i64], device),
            squashed: Squashed::new(batch, k),
            target: vec![0.0; batch],
        }
    }

    pub fn batch(&self) -> usize {
        self.batch
    }

    /// The critics' gradients under their variables' names.
    pub fn critic_gradients(&self) -> &BTreeMap<String, Tensor> {
        &self.critic_named
    }

    /// The actor's gradients under its variables' names.
    pub fn actor_gradients(&self) -> &BTreeMap<String, Tensor> {
        &self.actor_named
    }

    /// The actor's forward pass on `observation` and its samples with the noise `epsilon`, the
    /// actions written into the action columns of `input` (and the rest kept for the backward
    /// pass): ln π(a|s) = −Σ log σ − ‖ε‖²/2 − (k/2) ln 2π + Σ_i [2 softplus(2u_i) − ln 4 − 2u_i]
    /// − k ln s.
    fn sample(&mut self, actor: &Actor, observation: &Tensor, epsilon: &Tensor) {
        self.actor_pass.forward(actor.mlp(), observation);
        let (n, k) = (self.observations, self.dimensions);
        let scale = actor.scale() as f32;
        let constant = (-0.5 * k as f64 * (2.0 * std::f64::consts::PI).ln()
            - k as f64 * actor.scale().ln()) as f32;
        let ln4 = 4f32.ln();
        let half_range = ((MAX_LOG_STD - MIN_LOG_STD) / 2.0) as f32;
        let min_log_std = MIN_LOG_STD as f32;
        let out = values(&self.actor_pass.out);
        let epsilon = values(epsilon);
        let input = values_mut(&mut self.input);
        let s = &mut self.squashed;
        for b in 0..self.batch {
            let row = &out[b * 2 * k..(b + 1) * 2 * k];
            let mut log_prob = 0f32;
            for i in 0..k {
                let at = b * k + i;
                let (mu, x_sigma, eps) = (row[i], row[k + i], epsilon[at]);
                let tanh_x_sigma = x_sigma.tanh();
                let log_std = (tanh_x_sigma + 1.0) * half_range + min_log_std;
                let sigma_epsilon = log_std.exp() * eps;
                let u = mu + sigma_epsilon;
                let tanh_u = u.tanh();
                input[b * (n + k) + n + i] = tanh_u * scale;
                log_prob += -log_std - 0.5 * eps * eps + 2.0 * softplus(2.0 * u) - ln4 - 2.0 * u;
                s.tanh_u[at] = tanh_u;
                s.tanh_x_sigma[at] = tanh_x_sigma;
                s.sigma_epsilon[at] = sigma_epsilon;
            }
            s.log_prob[b] = log_prob + constant;
        }
    }

    /// Writes `observation` [B, n] into the observation columns of `input`.
    fn set_observation(&mut self, observation: &Tensor) {
        let (n, k) = (self.observations, self.dimensions);
        let observation = values(observation);
        let input = values_mut(&mut self.input);
        for (row, obs) in input
            .chunks_exact_mut(n + k)
            .zip(observation.chunks_exact(n))
        {
            row[..n].copy_from_slice(obs);
        }
    }

    /// Steps 1–2's gradients: the soft target y = r + γ (1 − terminal)(min_i Q̄_i(s', a') −
    /// t ln π(a'|s')) and ∂/∂Q_i of Σ_i mean (Q_i(s, a) − y)² = 2 (Q_i − y)/B, back through both
    /// critics into `critic_gradients`; the loss.
    pub fn critic_gradients_of(
        &mut self,
        actor: &Actor,
        critics: &Critics,
        targets: &Critics,
        batch: &Batch,
        temperature: f64,
        next_noise: &Tensor,
    ) -> f64 {
        self.set_observation(&batch.next_observation);
        self.sample(actor, &batch.next_observation, next_noise);
        for (pass, q) in self.critic_passes.iter_mut().zip(targets.mlps()) {
            pass.forward(q, &self.input);
        }
        let t = temperature as f32;
        let gamma = GAMMA as f32;
        {
            let [p0, p1] = &self.critic_passes;
            let (q0, q1) = (values(&p0.out), values(&p1.out));
            let reward = values(&batch.reward);
            let terminal = values(&batch.terminal);
            for b in 0..self.batch {
                let value = q0[b].min(q1[b]) - self.squashed.log_prob[b] * t;
                self.target[b] = (1.0 - terminal[b]) * value * gamma + reward[b];
            }
        }
        self.set_observation(&batch.observation);
        {
            let k = self.dimensions;
            let n = self.observations;
            let action = values(&batch.action);
            let input = values_mut(&mut self.input);
            for (row, a) in input.chunks_exact_mut(n + k).zip(action.chunks_exact(k)) {
                row[n..].copy_from_slice(a);
            }
        }
        let scale = 2.0 / self.batch as f32;
        let mut loss = 0f64;
        for c in 0..2 {
            let q = critics.mlps()[c];
            let pass = &mut self.critic_passes[c];
            pass.forward(q, &self.input);
            let backward = &mut self.critic_backward[c];
            let mut squares = 0f64;
            {
                let out = values(&pass.out);
                let g = values_mut(&mut backward.g_out);
                for ((g, &q), &y) in g.iter_mut().zip(out).zip(&self.target) {
                    let d = q - y;
                    squares += f64::from(d * d);
                    *g = d * scale;
                }
            }
            loss += squares / self.batch as f64;
            backward.run(q, pass, &self.input, Some(&mut self.critic_gradients[c]));
        }
        loss
    }

    /// Step 3's gradients: Σ_batch (t ln π(ã|s) − min_i Q_i(s, ã)) with ã reparameterised by
    /// `noise`, back through the critics (their parameters untouched) and the squashed Gaussian
    /// into `actor_gradients`.
    pub fn actor_gradients_of(
        &mut self,
        actor: &Actor,
        critics: &Critics,
        batch: &Batch,
        temperature: f64,
        noise: &Tensor,
    ) -> ActorOutcome {
        self.set_observation(&batch.observation);
        self.sample(actor, &batch.observation, noise);
        let n = self.observations as i64;
        let k = self.dimensions;
        for c in 0..2 {
            self.critic_passes[c].forward(critics.mlps()[c], &self.input);
        }
        let t = temperature as f32;
        let mut loss = 0f64;
        {
            let [p0, p1] = &self.critic_passes;
            let (q0, q1) = (values(&p0.out), values(&p1.out));
            let [b0, b1] = &mut self.critic_backward;
            let (g0, g1) = (values_mut(&mut b0.g_out), values_mut(&mut b1.g_out));
            for b in 0..self.batch {
                // ∂ min(q0, q1): the smaller one's, halved on a tie as autograd does.
                let (d0, d1) = match q0[b].partial_cmp(&q1[b]) {
                    Some(std::cmp::Ordering::Less) => (-1.0, 0.0),
                    Some(std::cmp::Ordering::Greater) => (0.0, -1.0),
                    _ => (-0.5, -0.5),
                };
                g0[b] = d0;
                g1[b] = d1;
                loss += f64::from(self.squashed.log_prob[b] * t - q0[b].min(q1[b]));
            }
        }
        for c in 0..2 {
            let q = critics.mlps()[c];
            self.critic_backward[c].run(q, &self.critic_passes[c], &self.input, None);
            let w0 = &q.layers()[0].ws;
            let _ = self.critic_backward[c]
                .g0
                .mm_out(&self.action_gradients[c], &w0.narrow(1, n, k as i64));
        }
        {
            let scale = actor.scale() as f32;
            let half_range = ((MAX_LOG_STD - MIN_LOG_STD) / 2.0) as f32;
            let [a0, a1] = &self.action_gradients;
            let (a0, a1) = (values(a0), values(a1));
            let s = &self.squashed;
            let g = values_mut(&mut self.actor_backward.g_out);
            for b in 0..self.batch {
                for i in 0..k {
                    let at = b * k + i;
                    let g_a = a0[at] + a1[at];
                    let tanh_u = s.tanh_u[at];
                    let g_u = g_a * scale * (1.0 - tanh_u * tanh_u) + t * 2.0 * tanh_u;
                    let g_log_std = g_u * s.sigma_epsilon[at] - t;
                    let tanh_x_sigma = s.tanh_x_sigma[at];
                    g[b * 2 * k + i] = g_u;
                    g[b * 2 * k + k + i] =
                        g_log_std * half_range * (1.0 - tanh_x_sigma * tanh_x_sigma);
                }
            }
        }
        self.actor_backward.run(
            actor.mlp(),
            &self.actor_pass,
            &batch.observation,
            Some(&mut self.actor_gradients),
        );
        let sum: f64 = self.squashed.log_prob.iter().map(|&x| f64::from(x)).sum();
        ActorOutcome {
            loss,
            entropy: -sum / self.batch as f64,
        }
    }

    /// Step 4's estimate mean(−ln π(a|s)) on a fresh sample with the noise `noise`.
    pub fn mean_negative_log_prob(&mut self, actor: &Actor, batch: &Batch, noise: &Tensor) -> f64 {
        self.sample(actor, &batch.observation, noise);
        let sum: f64 = self.squashed.log_prob.iter().map(|&x| f64::from(x)).sum();
        -sum / self.batch as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::networks::normal_noise;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use tch::nn::VarStore;
    use tch::Device;

    const N: usize = 5;
    const K: usize = 2;
    const B: usize = 64;
    const SCALE: f64 = 0.25;
    const TEMPERATURE: f64 = 0.3;

    struct Setup {
        actor_vars: VarStore,
        actor: Actor,
        critic_vars: VarStore,
        critics: Critics,
        _target_vars: VarStore,
        targets: Critics,
        batch: Batch,
        noise: Tensor,
    }

    /// Networks of their own initialisation each (the targets are not the critics' copies, so
    /// mixing them up shows), and a batch with some terminal transitions.
    fn setup() -> Setup {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let actor_vars = VarStore::new(Device::Cpu);
        let actor = Actor::new(&actor_vars.root(), N as i64, K as i64, SCALE, &mut rng);
        let critic_vars = VarStore::new(Device::Cpu);
        let critics = Critics::new(&critic_vars.root(), N as i64, K as i64, &mut rng);
        let target_vars = VarStore::new(Device::Cpu);
        let targets = Critics::new(&target_vars.root(), N as i64, K as i64, &mut rng);
        let terminal: Vec<f32> = (0..B).map(|i| f32::from(i % 5 == 0)).collect();
        let batch = Batch {
            observation: normal_noise(&mut rng, B, N, Device::Cpu),
            action: normal_noise(&mut rng, B, K, Device::Cpu).tanh() * SCALE,
            reward: normal_noise(&mut rng, B, 1, Device::Cpu).view([B as i64]),
            next_observation: normal_noise(&mut rng, B, N, Device::Cpu),
            terminal: Tensor::from_slice(&terminal),
        };
        let noise = normal_noise(&mut rng, B, K, Device::Cpu);
        Setup {
            actor_vars,
            actor,
            critic_vars,
            critics,
            _target_vars: target_vars,
            targets,
            batch,
            noise,
        }
    }

    /// Every variable's autograd gradient equals the fused one of the same name, to float32
    /// rounding (relative to the tensor's largest entry), and the names are the same sets.
    fn assert_same_gradients(vars: &VarStore, fused: &BTreeMap<String, Tensor>) {
        let autograd: BTreeMap<String, Tensor> = vars.variables().into_iter().collect();
        assert_eq!(
            autograd.keys().collect::<Vec<_>>(),
            fused.keys().collect::<Vec<_>>()
        );
        for (name, theta) in &autograd {
            let expected = theta.grad();
            let largest = expected.abs().max().double_value(&[]);
            assert!(largest > 0.0, "{name}: autograd's gradient is zero");
            let diff = (&fused[name] - &expected).abs().max().double_value(&[]);
            assert!(
                diff <= 1e-5 * largest,
                "{name}: differs by {diff} (largest entry {largest})"
            );
        }
    }

    #[test]
    fn critic_gradients_are_autograds() {
        let s = setup();
        let mut fused = Fused::new(&s.actor, &s.critics, B);
        let loss = tch::no_grad(|| {
            fused.critic_gradients_of(
                &s.actor,
                &s.critics,
                &s.targets,
                &s.batch,
                TEMPERATURE,
                &s.noise,
            )
        });
        // The update of `sac::Agent::critic_step`, through autograd.
        let target = tch::no_grad(|| {
            let next = s.actor.sample(&s.batch.next_observation, &s.noise);
            let value = s.targets.min(&s.batch.next_observation, &next.action)
                - next.log_prob * TEMPERATURE;
            (-&s.batch.terminal + 1.0) * value * GAMMA + &s.batch.reward
        });
        let (q0, q1) = s.critics.forward(&s.batch.observation, &s.batch.action);
        let expected =
            (&q0 - &target).square().mean(Kind::Float) + (&q1 - &target).square().mean(Kind::Float);
        expected.backward();
        let expected = expected.double_value(&[]);
        assert!(
            (loss - expected).abs() <= 1e-5 * expected,
            "{loss} vs {expected}"
        );
        assert_same_gradients(&s.critic_vars, fused.critic_gradients());
    }

    #[test]
    fn actor_gradients_are_autograds() {
        let s = setup();
        let mut fused = Fused::new(&s.actor, &s.critics, B);
        let outcome = tch::no_grad(|| {
            fused.actor_gradients_of(&s.actor, &s.critics, &s.batch, TEMPERATURE, &s.noise)
        });
        // The update of `sac::Agent::actor_step`, through autograd with the critics frozen.
        let mut critic_vars = s.critic_vars;
        critic_vars.freeze();
        let sample = s.actor.sample(&s.batch.observation, &s.noise);
        let q = s.critics.min(&s.batch.observation, &sample.action);
        let loss = (&sample.log_prob * TEMPERATURE - q).sum(Kind::Float);
        loss.backward();
        let (loss, entropy) = (
            loss.double_value(&[]),
            -sample.log_prob.mean(Kind::Float).double_value(&[]),
        );
        assert!(
            (outcome.loss - loss).abs() <= 1e-5 * loss.abs(),
            "{}",
            outcome.loss
        );
        assert!((outcome.entropy - entropy).abs() <= 1e-5 * entropy.abs());
        assert_same_gradients(&s.actor_vars, fused.actor_gradients());
        let mut negative = 0.0;
        let estimate = tch::no_grad(|| {
            negative = -s
                .actor
                .sample(&s.batch.observation, &s.noise)
                .log_prob
                .mean(Kind::Float)
                .double_value(&[]);
            fused.mean_negative_log_prob(&s.actor, &s.batch, &s.noise)
        });
        assert!((estimate - negative).abs() <= 1e-5 * negative.abs());
    }
}
