//! Adam exactly as PyTorch's (L2 weight decay added to the gradient, not AdamW), written out so that its
//! state — the moments and the step count — can be checkpointed and a run resumed exactly:
//!
//!   g ← g + wd · θ;  m ← β1 m + (1 − β1) g;  v ← β2 v + (1 − β2) g²
//!   θ ← θ − (lr / (1 − β1^t)) · m / (√v / √(1 − β2^t) + ε)

use std::collections::BTreeMap;
use std::path::Path;

use tch::{nn::VarStore, TchError, Tensor};

/// One parameter group's settings.
#[derive(Debug, Clone, Copy)]
pub struct GroupConfig {
    pub lr: f64,
    pub weight_decay: f64,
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
        self.step += 1;
        let bc1 = 1.0 - self.beta1.powi(self.step as i32);
        let bc2 = 1.0 - self.beta2.powi(self.step as i32);
        tch::no_grad(|| {
            for (name, (theta, group)) in &self.params {
                let g = theta.grad();
                if !g.defined() {
                    continue;
                }
                let GroupConfig { lr, weight_decay } = self.groups[*group];
                let g = if weight_decay != 0.0 {
                    g + theta * weight_decay
                } else {
                    g
                };
                let (m, v) = (
                    self.m.get_mut(name).expect("moments per variable"),
                    self.v.get_mut(name).expect("moments per variable"),
                );
                let _ = m
                    .g_mul_scalar_(self.beta1)
                    .g_add_(&(&g * (1.0 - self.beta1)));
                let _ = v
                    .g_mul_scalar_(self.beta2)
                    .g_add_(&(&g * &g * (1.0 - self.beta2)));
                let denom = v.sqrt() / bc2.sqrt() + self.eps;
                let mut theta = theta.shallow_clone();
                let _ = theta.g_sub_(&(&*m / denom * (lr / bc1)));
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
    use tch::{nn, nn::OptimizerConfig, Device, Kind};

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
}
