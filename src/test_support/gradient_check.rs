//! Test support: two ways of computing the network compared by their parameter gradients.

use rand::SeedableRng;
use tch::{nn::VarStore, Kind, Tensor};

/// Σ_i ⟨W_i, output_i⟩ in float64, with W_i uniform in [-1, 1) from a local generator: libtorch's
/// is shared with the tests running beside the caller.
pub fn random_functional(outputs: &[&Tensor], seed: u64) -> Tensor {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    outputs
        .iter()
        .map(|t| {
            let w: Vec<f64> = (0..t.numel())
                .map(|_| rand::Rng::gen_range(&mut rng, -1.0..1.0))
                .collect();
            (*t * Tensor::from_slice(&w).view(t.size().as_slice())).sum(Kind::Double)
        })
        .fold(
            Tensor::zeros([], (Kind::Double, tch::Device::Cpu)),
            |a, b| a + b,
        )
}

/// Every variable's gradient by name (undefined where no output depends on it), taken out of
/// `vs` and zeroed there for the next backward pass.
pub fn take_gradients(vs: &VarStore) -> Vec<(String, Tensor)> {
    let mut grads: Vec<(String, Tensor)> = vs
        .variables()
        .into_iter()
        .map(|(name, v)| {
            let mut g = v.grad();
            if !g.defined() {
                return (name, g);
            }
            let taken = g.copy();
            let _ = g.zero_();
            (name, taken)
        })
        .collect();
    grads.sort_by(|a, b| a.0.cmp(&b.0));
    grads
}

/// Asserts that two float64 passes gave the same gradients: the same variables have one, and
/// each differs by less than 1e-9 of its L2 norm. Keys' biases have a zero gradient (softmax is
/// shift-invariant), rounding noise there, so errors count from float64's resolution (1e-12) of
/// the largest gradient up. Returns the largest relative difference.
pub fn assert_same_gradients(a: &[(String, Tensor)], b: &[(String, Tensor)]) -> f64 {
    assert_eq!(a.len(), b.len());
    let norm = |t: &Tensor| t.norm().double_value(&[]);
    let largest = b
        .iter()
        .filter(|(_, g)| g.defined())
        .map(|(_, g)| norm(g))
        .fold(0f64, f64::max);
    let mut worst = 0f64;
    for ((name, a), (other, b)) in a.iter().zip(b) {
        assert_eq!(name, other);
        assert_eq!(
            a.defined(),
            b.defined(),
            "{name}: a gradient on one side only"
        );
        if !b.defined() {
            continue;
        }
        let err = norm(&(a - b));
        assert!(
            err < 1e-9 * norm(b) + 1e-12 * largest,
            "{name}: off by {err} (L2) of {}",
            norm(b)
        );
        worst = worst.max(err / norm(b).max(1e-3 * largest));
    }
    worst
}
