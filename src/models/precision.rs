//! The arithmetic of the policy network's matrix products: float32, or bfloat16 on the CPU's AMX
//! tiles (and a GPU's tensor cores).
//!
//! In bf16 a linear layer y = x Wᵀ + b multiplies bfloat16 copies of x and of the float32 master
//! weights W (the optimiser's state stays float32; the product accumulates in float32 inside
//! oneDNN). Everything else — graph LayerNorm, the residual stream, attention's softmax, the heads
//! that make the logits, log-probabilities and losses — stays float32.
//!
//! oneDNN compiles a kernel for every new matrix shape (as long as the product itself takes, at
//! these sizes), and a batch's row count changes with every batch. So the rows of a bf16
//! product are padded with zeros to a [`bucket`]: a fixed ladder of row counts, 2^(k/4) apart, so
//! that each layer meets a few dozen shapes over a run and compiles each once. The zero rows add
//! nothing to the weights' gradient, and their outputs are dropped before anything reads them.

use std::fmt;

use serde::{Deserialize, Serialize};
use tch::{nn, Device, Kind, Tensor};

/// The precision of the policy network's matrix products.
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    Eq,
    Serialize,
    Deserialize,
    clap::ValueEnum,
    utoipa::ToSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// float32 everywhere (the reference's arithmetic).
    #[default]
    Fp32,
    /// bfloat16 matrix products with float32 accumulation, master weights and everything else.
    Bf16,
}

impl fmt::Display for Precision {
    /// The name users write (`fp32`, `bf16`), as in config files and on the command line.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Precision::Fp32 => "fp32",
            Precision::Bf16 => "bf16",
        })
    }
}

impl Precision {
    /// Why this precision would be slower than float32 on `device`, where it would: bf16 on a CPU
    /// without bfloat16 instructions (AVX-512 BF16 on x86, which every CPU with AMX also has; BF16
    /// on Arm). There oneDNN has no bfloat16 kernel that pays, and emulates the products (the
    /// README's Precision section has the slowdown measured).
    pub fn slowdown(self, device: Device) -> Option<String> {
        let native = match device {
            Device::Cuda(_) => true,
            _ => cpu_has_bf16_instructions(),
        };
        (self == Precision::Bf16 && !native).then(|| {
            "this CPU has no bfloat16 instructions (AVX-512 BF16 or AMX): bf16 products are \
             emulated and run slower than fp32 here; use fp32 (--precision fp32)"
                .to_string()
        })
    }

    /// The one place the slowdown is told: a warning in the log where a network of this precision
    /// is put on `device` (by `Trainer::new` and `Generator::from_checkpoint`, so every front door:
    /// `train`, `sample`, `bench train`, the service's runs).
    pub fn warn_if_slow(self, device: Device) {
        if let Some(why) = self.slowdown(device) {
            tracing::warn!("{why}");
        }
    }
}

fn cpu_has_bf16_instructions() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512bf16")
    }
    #[cfg(target_arch = "aarch64")]
    {
        std::arch::is_aarch64_feature_detected!("bf16")
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    {
        false
    }
}

/// The smallest row count of the ladder 16 · 2^(k/4), rounded up to a multiple of 16, that holds
/// `rows`: at most 19 % and 16 rows of padding, and about four shapes per doubling of the batch.
pub fn bucket(rows: i64) -> i64 {
    let mut k = 0;
    loop {
        let b = 2f64.powf(k as f64 / 4.0).ceil() as i64 * 16;
        if b >= rows {
            return b;
        }
        k += 1;
    }
}

/// A bfloat16 operand: `rows` real rows, padded with zero rows to [`bucket`]`(rows)`.
pub struct Rows {
    padded: Tensor,
    rows: i64,
}

impl Rows {
    /// x (rows × features, any float kind) in bfloat16, padded.
    pub fn new(x: &Tensor) -> Rows {
        let rows = x.size()[0];
        let padded = x
            .to_kind(Kind::BFloat16)
            .constant_pad_nd([0, 0, 0, bucket(rows) - rows]);
        Rows { padded, rows }
    }

    /// The real rows in float32.
    pub fn to_float(&self) -> Tensor {
        self.padded.narrow(0, 0, self.rows).to_kind(Kind::Float)
    }

    /// [self, other] side by side (the same rows).
    pub fn cat(&self, other: &Rows) -> Rows {
        Rows {
            padded: Tensor::cat(&[&self.padded, &other.padded], 1),
            rows: self.rows,
        }
    }

    /// x Wᵀ + b of `layer` in bfloat16.
    pub fn linear(&self, layer: &nn::Linear) -> Rows {
        self.product(&layer.ws, layer.bs.as_ref())
    }

    /// x Wᵀ + b with the rows of W and b stacked from several layers: one product for layers that
    /// read the same input (their outputs side by side).
    pub fn linears(&self, layers: &[&nn::Linear]) -> Rows {
        let ws = Tensor::cat(&layers.iter().map(|l| &l.ws).collect::<Vec<_>>(), 0);
        let bs: Option<Vec<&Tensor>> = layers.iter().map(|l| l.bs.as_ref()).collect();
        self.product(&ws, bs.map(|b| Tensor::cat(&b, 0)).as_ref())
    }

    fn product(&self, ws: &Tensor, bs: Option<&Tensor>) -> Rows {
        let w = ws.to_kind(Kind::BFloat16);
        let padded = match bs {
            Some(b) => b.to_kind(Kind::BFloat16).addmm(&self.padded, &w.tr()),
            None => self.padded.matmul(&w.tr()),
        };
        Rows {
            padded,
            rows: self.rows,
        }
    }

    /// LeakyReLU (slope 0.01) in place: zero rows stay zero.
    pub fn leaky_relu_(mut self) -> Rows {
        let _ = self.padded.leaky_relu_();
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    /// fp32 is never slower than itself; bf16 is flagged on a CPU exactly when it lacks the
    /// instructions, and never on a GPU.
    #[test]
    fn bf16_is_flagged_where_it_is_emulated() {
        assert_eq!(Precision::Fp32.slowdown(Device::Cpu), None);
        assert_eq!(Precision::Fp32.slowdown(Device::Cuda(0)), None);
        assert_eq!(Precision::Bf16.slowdown(Device::Cuda(0)), None);
        let warning = Precision::Bf16.slowdown(Device::Cpu);
        assert_eq!(warning.is_none(), cpu_has_bf16_instructions());
        if let Some(w) = warning {
            assert!(w.contains("--precision fp32"), "{w}");
        }
    }

    #[test]
    fn buckets_hold_the_rows_with_bounded_padding() {
        let mut seen = std::collections::BTreeSet::new();
        for rows in 1..=20_000 {
            let b = bucket(rows);
            assert!(b >= rows && b % 16 == 0);
            assert!(
                rows < 16 || (b as f64) < 1.2 * rows as f64 + 16.0,
                "{rows} -> {b}"
            );
            seen.insert(b);
        }
        // Four shapes per doubling: 16 … 20 000 is about 10 doublings.
        assert!(seen.len() <= 45, "{} buckets", seen.len());
    }

    /// A bf16 product equals the float32 one to bfloat16's 8-bit mantissa, for the real rows, and the
    /// padding rows add nothing to the weights' gradient.
    #[test]
    fn bf16_linear_matches_float32_and_padding_adds_no_gradient() {
        let vs = nn::VarStore::new(Device::Cpu);
        let layer = nn::linear(vs.root() / "l", 64, 32, Default::default());
        let x = Tensor::randn([37, 64], (Kind::Float, Device::Cpu));
        let y32 = x.matmul(&layer.ws.tr()) + layer.bs.as_ref().unwrap();
        let rows = Rows::new(&x);
        assert_eq!(rows.padded.size(), [bucket(37), 64]);
        let y16 = rows.linear(&layer).to_float();
        assert_eq!(y16.size(), [37, 32]);
        let scale = y32.abs().max().double_value(&[]);
        let err = (&y16 - &y32).abs().max().double_value(&[]);
        assert!(err < 2e-2 * scale, "{err} vs {scale}");

        let g = |y: Tensor| {
            Tensor::run_backward(&[y.sum(Kind::Float)], &[&layer.ws], false, false).remove(0)
        };
        let (g16, g32) = (g(rows.linear(&layer).to_float()), g(y32));
        let err = (&g16 - &g32).abs().max().double_value(&[]);
        let scale = g32.abs().max().double_value(&[]);
        assert!(err < 2e-2 * scale, "{err} vs {scale}");
    }
}
