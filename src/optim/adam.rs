//! Adam exactly as PyTorch's (L2 weight decay added to the gradient, not AdamW), written out so that its
//! state — the moments and the step count — can be checkpointed and a run resumed exactly:
//!
//!   g ← g + wd · θ;  m ← β1 m + (1 − β1) g;  v ← β2 v + (1 − β2) g²
//!   θ ← θ − (lr / (1 − β1^t)) · m / (√v / √(1 − β2^t) + ε)

use std::collections::BTreeMap;
use std::path::Path;

use multiversion::multiversion;
use tch::{nn::VarStore, Kind, TchError, Tensor};

use crate::device::is_host;

/// One parameter group's settings.
#[derive(Debug, Clone, Copy)]
pub struct GroupConfig {
    pub lr: f64,
    pub weight_decay: f64,
}

/// One tensor's update, with the step's scalars.
#[derive(Debug, Clone, Copy)]
struct Step {
    beta1: f64,
    beta2: f64,
    eps: f64,
    weight_decay: f64,
    /// √(1 − β2^t).
    sqrt_bc2: f64,
    /// lr / (1 − β1^t).
    step_size: f64,
}

impl Step {
    /// The update as libtorch operations, on any device: thirteen passes over the tensor, each
    /// rounding to float32 as the fused loop below does.
    fn by_operations(&self, theta: &Tensor, g: &Tensor, m: &mut Tensor, v: &mut Tensor) {
        let g = if self.weight_decay != 0.0 {
            g + theta * self.weight_decay
        } else {
            g.shallow_clone()
        };
        let _ = m
            .g_mul_scalar_(self.beta1)
            .g_add_(&(&g * (1.0 - self.beta1)));
        let _ = v
            .g_mul_scalar_(self.beta2)
            .g_add_(&(&g * &g * (1.0 - self.beta2)));
        let denom = v.sqrt() / self.sqrt_bc2 + self.eps;
        let mut theta = theta.shallow_clone();
        let _ = theta.g_sub_(&(&*m / denom * self.step_size));
    }

    /// The same update in fused passes over contiguous float32 tensors in CPU memory, where the
    /// thirteen passes and their temporaries cost more than the arithmetic (SAC's two Adam steps
    /// took about 2.3 ms of a 12 ms environment step that way). Every operation is the one
    /// libtorch does, in the same order and rounded to float32 the same way (scalars taken as
    /// float32, no fused multiply-add), so with `Root::Libtorch` the result is bit for bit that of
    /// `by_operations`; with `Root::Rust` it is one pass, its √v within an ulp of libtorch's.
    /// Unlike the operations it does not bump θ's version counter, which is safe because no graph
    /// that saved θ outlives the backward pass before a step. Returns false, touching nothing, for
    /// tensors it does not take.
    fn fused_on_cpu(
        &self,
        theta: &Tensor,
        g: &Tensor,
        m: &mut Tensor,
        v: &mut Tensor,
        root: Root,
    ) -> bool {
        let numel = theta.numel();
        let takes = |t: &Tensor| {
            is_host(t.device())
                && t.kind() == Kind::Float
                && t.is_contiguous()
                && t.numel() == numel
        };
        if ![theta, g, &*m, &*v].into_iter().all(takes) {
            return false;
        }
        let scalars = Scalars {
            b1: self.beta1 as f32,
            b2: self.beta2 as f32,
            one_minus_b1: (1.0 - self.beta1) as f32,
            one_minus_b2: (1.0 - self.beta2) as f32,
            eps: self.eps as f32,
            decay: (self.weight_decay != 0.0).then_some(self.weight_decay as f32),
            sqrt_bc2: self.sqrt_bc2 as f32,
            step_size: self.step_size as f32,
        };
        // SAFETY (all blocks): the tensors are contiguous float32 CPU tensors of `numel` elements,
        // so each data pointer addresses `numel` valid f32s. θ, m and v are distinct allocations (a
        // variable and the moments made for it by `zeros_like`), the gradient is autograd's own
        // tensor (or the fused SAC update's buffer) and √v a fresh one, so the mutable slices alias
        // neither each other nor what is read. Nothing else touches them meanwhile: the update
        // holds `&mut` to the moments, and no other thread uses variables or gradients during an
        // optimiser step.
        unsafe {
            let g = std::slice::from_raw_parts(g.data_ptr() as *const f32, numel);
            let theta = std::slice::from_raw_parts_mut(theta.data_ptr() as *mut f32, numel);
            let m = std::slice::from_raw_parts_mut(m.data_ptr() as *mut f32, numel);
            let v = std::slice::from_raw_parts_mut(v.data_ptr() as *mut f32, numel);
            match root {
                Root::Rust => {
                    one_pass(scalars, theta, g, m, v);
                    return true;
                }
                Root::Libtorch => moments(scalars, theta, g, m, v),
            }
        }
        // libtorch's √v, from MKL's vector square root, which is within an ulp of the correctly
        // rounded one but not always it (about 0.7% of values): taking it as it is keeps the
        // update the operations' bit for bit.
        let root = v.sqrt();
        unsafe {
            let root = std::slice::from_raw_parts(root.data_ptr() as *const f32, numel);
            let m = std::slice::from_raw_parts(m.data_ptr() as *const f32, numel);
            let theta = std::slice::from_raw_parts_mut(theta.data_ptr() as *mut f32, numel);
            apply(scalars, theta, m, root);
        }
        true
    }
}

/// A step's scalars as the fused loops take them: float32, as libtorch takes a scalar operand of
/// a float32 tensor.
#[derive(Debug, Clone, Copy)]
struct Scalars {
    b1: f32,
    b2: f32,
    one_minus_b1: f32,
    one_minus_b2: f32,
    eps: f32,
    /// The weight decay, when there is one.
    decay: Option<f32>,
    /// √(1 − β2^t).
    sqrt_bc2: f32,
    /// lr / (1 − β1^t).
    step_size: f32,
}

impl Scalars {
    /// g + wd θ, when there is weight decay.
    fn decayed(&self, g: f32, theta: f32) -> f32 {
        match self.decay {
            Some(wd) => g + theta * wd,
            None => g,
        }
    }
}

// The fused loops are compiled for the vector extensions the CPU has (`multiversion`, picked at
// run time). Each operation is IEEE float32 at any vector width, and Rust never fuses a multiply
// and an add by itself, so every version computes the same bits.

/// m ← β1 m + (1 − β1) g; v ← β2 v + (1 − β2) g² (g with its weight decay).
#[multiversion(targets = "simd")]
fn moments(s: Scalars, theta: &[f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    for (((&theta, &g), m), v) in theta.iter().zip(g).zip(m).zip(v) {
        let g = s.decayed(g, theta);
        *m = *m * s.b1 + g * s.one_minus_b1;
        *v = *v * s.b2 + g * g * s.one_minus_b2;
    }
}

/// θ ← θ − step_size · m / (√v / √(1 − β2^t) + ε), with √v given.
#[multiversion(targets = "simd")]
fn apply(s: Scalars, theta: &mut [f32], m: &[f32], root: &[f32]) {
    for ((theta, &m), &root) in theta.iter_mut().zip(m).zip(root) {
        let denom = root / s.sqrt_bc2 + s.eps;
        *theta -= m / denom * s.step_size;
    }
}

/// `moments` and `apply` in one pass, with Rust's √v.
#[multiversion(targets = "simd")]
fn one_pass(s: Scalars, theta: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    for (((theta, &g), m), v) in theta.iter_mut().zip(g).zip(m).zip(v) {
        let g = s.decayed(g, *theta);
        *m = *m * s.b1 + g * s.one_minus_b1;
        *v = *v * s.b2 + g * g * s.one_minus_b2;
        let denom = v.sqrt() / s.sqrt_bc2 + s.eps;
        *theta -= *m / denom * s.step_size;
    }
}

/// Which √v the fused CPU update takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Root {
    /// libtorch's, from MKL's vector square root, which is within an ulp of the correctly rounded
    /// one but not always it: two passes around it, and the update is the operations' bit for bit
    /// (what `Adam::step` keeps, so that runs made before the fused loops reproduce).
    Libtorch,
    /// `f32::sqrt`, correctly rounded, in the same single pass as the moments: what
    /// `Adam::step_with` takes, for gradients that are not autograd's anyway (SAC's fused update),
    /// where one pass instead of three over the moments saved about 0.5 ms a SAC step.
    Rust,
}

/// Adam over the variables of a VarStore, in two groups chosen by name.
pub struct Adam {
    params: BTreeMap<String, (Tensor, usize)>,
    m: BTreeMap<String, Tensor>,
    v: BTreeMap<String, Tensor>,
    pub groups: Vec<GroupConfig>,
    beta1: f64,
    beta2: f64,
    eps: f64,
    step: i64,
}

impl Adam {
    /// `group_of(name)` gives each variable's group index into `groups`.
    pub fn new(
        vars: &VarStore,
        groups: Vec<GroupConfig>,
        group_of: impl Fn(&str) -> usize,
    ) -> Self {
        let params: BTreeMap<String, (Tensor, usize)> = vars
            .variables()
            .into_iter()
            .map(|(name, t)| (name.clone(), (t, group_of(&name))))
            .collect();
        let zeros = |p: &BTreeMap<String, (Tensor, usize)>| {
            p.iter()
                .map(|(k, (t, _))| (k.clone(), t.zeros_like()))
                .collect()
        };
        Adam {
            m: zeros(&params),
            v: zeros(&params),
            params,
            groups,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            step: 0,
        }
    }

    /// One update from the current gradients (variables without a gradient are left alone).
    pub fn step(&mut self) {
        self.step_from(|theta, _| theta.grad(), Root::Libtorch);
    }

    /// One update from gradients computed elsewhere, by variable name (variables not in
    /// `gradients` are left alone): `control::fused` writes its own. On the CPU its √v is Rust's
    /// (see `Root::Rust`), so it equals `step` to an ulp of √v, not bit for bit.
    pub fn step_with(&mut self, gradients: &BTreeMap<String, Tensor>) {
        self.step_from(
            |_, name| {
                gradients
                    .get(name)
                    .map_or_else(Tensor::new, Tensor::shallow_clone)
            },
            Root::Rust,
        );
    }

    /// The update with `gradient(θ, name)` as θ's gradient (undefined: none).
    fn step_from(&mut self, gradient: impl Fn(&Tensor, &str) -> Tensor, root: Root) {
        self.step += 1;
        let bc1 = 1.0 - self.beta1.powi(self.step as i32);
        let bc2 = 1.0 - self.beta2.powi(self.step as i32);
        let steps: Vec<Step> = self
            .groups
            .iter()
            .map(|&GroupConfig { lr, weight_decay }| Step {
                beta1: self.beta1,
                beta2: self.beta2,
                eps: self.eps,
                weight_decay,
                sqrt_bc2: bc2.sqrt(),
                step_size: lr / bc1,
            })
            .collect();
        tch::no_grad(|| {
            for (name, (theta, group)) in &self.params {
                let g = gradient(theta, name);
                if !g.defined() {
                    continue;
                }
                let step = steps[*group];
                let (m, v) = (
                    self.m.get_mut(name).expect("moments per variable"),
                    self.v.get_mut(name).expect("moments per variable"),
                );
                if !step.fused_on_cpu(theta, &g, m, v, root) {
                    step.by_operations(theta, &g, m, v);
                }
            }
        });
    }

    /// Clears every gradient.
    pub fn zero_grad(&mut self) {
        for (theta, _) in self.params.values() {
            let mut g = theta.grad();
            if g.defined() {
                let _ = g.zero_();
            }
        }
    }

    /// Writes the moments and the step count as safetensors.
    pub fn save(&self, path: &Path) -> Result<(), TchError> {
        let mut named: Vec<(String, Tensor)> = Vec::new();
        for (k, t) in &self.m {
            named.push((format!("m.{k}"), t.shallow_clone()));
        }
        for (k, t) in &self.v {
            named.push((format!("v.{k}"), t.shallow_clone()));
        }
        named.push(("step".into(), Tensor::from_slice(&[self.step])));
        Tensor::write_safetensors(&named, path)
    }

    /// Restores what `save` wrote.
    pub fn load(&mut self, path: &Path) -> Result<(), TchError> {
        for (name, t) in Tensor::read_safetensors(path)? {
            let target = match name.split_once('.') {
                Some(("m", k)) => self.m.get_mut(k),
                Some(("v", k)) => self.v.get_mut(k),
                _ if name == "step" => {
                    self.step = t.int64_value(&[0]);
                    continue;
                }
                _ => None,
            };
            let target = target.ok_or_else(|| {
                TchError::FileFormat(format!("unexpected optimizer entry {name}"))
            })?;
            tch::no_grad(|| target.copy_(&t));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{nn, nn::OptimizerConfig, Device};

    /// The same updates as libtorch's own Adam (with weight decay), step for step.
    #[test]
    fn matches_libtorch_adam() {
        let make = || {
            tch::manual_seed(3);
            let vs = nn::VarStore::new(Device::Cpu);
            let w = vs.root().randn("w", &[5, 3], 0.0, 1.0);
            (vs, w)
        };
        let (vs_a, w_a) = make();
        let (vs_b, w_b) = make();
        let mut ours = Adam::new(
            &vs_a,
            vec![GroupConfig {
                lr: 0.01,
                weight_decay: 0.1,
            }],
            |_| 0,
        );
        let mut theirs = nn::Adam {
            wd: 0.1,
            ..Default::default()
        }
        .build(&vs_b, 0.01)
        .unwrap();
        let x = Tensor::randn([4, 5], (Kind::Float, Device::Cpu));
        for _ in 0..5 {
            ours.zero_grad();
            x.matmul(&w_a).square().sum(Kind::Float).backward();
            ours.step();
            theirs.zero_grad();
            x.matmul(&w_b).square().sum(Kind::Float).backward();
            theirs.step();
        }
        let diff = (&w_a - &w_b).abs().max().double_value(&[]);
        assert!(diff < 1e-6, "{diff}");
        drop(vs_a);
        drop(vs_b);
    }

    fn step_at(t: i32, weight_decay: f64) -> Step {
        let (beta1, beta2): (f64, f64) = (0.9, 0.999);
        Step {
            beta1,
            beta2,
            eps: 1e-8,
            weight_decay,
            sqrt_bc2: (1.0 - beta2.powi(t)).sqrt(),
            step_size: 1e-3 / (1.0 - beta1.powi(t)),
        }
    }

    /// The fused CPU loops are libtorch's operations bit for bit, with and without weight
    /// decay, on a length that leaves a remainder after any vector width and on gradients of
    /// standard normals scaled by 2⁻⁶ to 2 (so that ε and the bias corrections matter).
    #[test]
    fn fused_update_is_the_operations_bit_for_bit() {
        tch::manual_seed(11);
        let n = 1027;
        for weight_decay in [0.0, 0.1] {
            let theta = Tensor::randn([n], (Kind::Float, Device::Cpu));
            let (fused, ops) = (theta.copy(), theta.copy());
            let (mut m_fused, mut v_fused) = (theta.zeros_like(), theta.zeros_like());
            let (mut m_ops, mut v_ops) = (theta.zeros_like(), theta.zeros_like());
            for t in 1..=30 {
                let magnitude = Tensor::randint_low(-6, 2, [n], (Kind::Float, Device::Cpu));
                let g = Tensor::randn([n], (Kind::Float, Device::Cpu)) * magnitude.exp2();
                let step = step_at(t, weight_decay);
                assert!(step.fused_on_cpu(&fused, &g, &mut m_fused, &mut v_fused, Root::Libtorch));
                step.by_operations(&ops, &g, &mut m_ops, &mut v_ops);
                assert!(
                    fused.equal(&ops),
                    "θ differs at step {t}, wd {weight_decay}"
                );
                assert!(
                    m_fused.equal(&m_ops) && v_fused.equal(&v_ops),
                    "moments, step {t}"
                );
            }
            assert!(!fused.equal(&theta), "the updates moved θ");
        }
    }

    /// The one-pass loop with Rust's √v: the operations' update to float32 rounding (θ within
    /// 10⁻⁶ of theirs at each of 30 steps of size about 10⁻³), its moments the same bit for bit.
    #[test]
    fn one_pass_update_is_the_operations_to_rounding() {
        tch::manual_seed(12);
        let n = 1027;
        for weight_decay in [0.0, 0.1] {
            let theta = Tensor::randn([n], (Kind::Float, Device::Cpu));
            let (mut fused, ops) = (theta.copy(), theta.copy());
            let (mut m_fused, mut v_fused) = (theta.zeros_like(), theta.zeros_like());
            let (mut m_ops, mut v_ops) = (theta.zeros_like(), theta.zeros_like());
            for t in 1..=30 {
                let magnitude = Tensor::randint_low(-6, 2, [n], (Kind::Float, Device::Cpu));
                let g = Tensor::randn([n], (Kind::Float, Device::Cpu)) * magnitude.exp2();
                let step = step_at(t, weight_decay);
                // The same θ for both each step, so the moments see the same gradients.
                fused.copy_(&ops);
                assert!(step.fused_on_cpu(&fused, &g, &mut m_fused, &mut v_fused, Root::Rust));
                step.by_operations(&ops, &g, &mut m_ops, &mut v_ops);
                assert!(m_fused.equal(&m_ops) && v_fused.equal(&v_ops), "step {t}");
                let diff = (&fused - &ops).abs().max().double_value(&[]);
                assert!(
                    diff <= 1e-6,
                    "θ differs by {diff} at step {t}, wd {weight_decay}"
                );
            }
            assert!(!ops.equal(&theta), "the updates moved θ");
        }
    }

    /// Tensors the loop does not take (strided, double) are left to the operations, untouched.
    #[test]
    fn fused_update_declines_what_it_cannot_take() {
        let step = step_at(1, 0.0);
        let strided = Tensor::ones([4, 6], (Kind::Float, Device::Cpu)).tr();
        let g = Tensor::ones([6, 4], (Kind::Float, Device::Cpu));
        let (mut m, mut v) = (g.zeros_like(), g.zeros_like());
        assert!(!step.fused_on_cpu(&strided, &g, &mut m, &mut v, Root::Rust));
        let double = Tensor::ones([24], (Kind::Double, Device::Cpu));
        let (mut m, mut v) = (double.zeros_like(), double.zeros_like());
        assert!(!step.fused_on_cpu(&double, &double, &mut m, &mut v, Root::Rust));
        assert_eq!(m.abs().sum(Kind::Double).double_value(&[]), 0.0);
        assert_eq!(strided.sum(Kind::Double).double_value(&[]), 24.0);
    }
}
