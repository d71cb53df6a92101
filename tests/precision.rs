//! bf16 computes the same policy as fp32, to bfloat16's precision: on the same batch and weights the
//! log-probabilities of the actions taken differ by at most 0.02 nats, 2e-3 on average, per unit
//! of inverse temperature (the decoupled temperature 1 / max(1, ln |A(s)|) multiplies the logits,
//! and so their rounding errors, by up to about 5). Measured: 5e-3 at most, 1.1e-3 on average, with
//! and without decoupling.
//!
//! Why that bound: bfloat16 keeps 8 significant bits, so every operand of a bf16 product is rounded
//! by up to 2⁻⁹ ≈ 0.2 % of its value. The trunk's products round independently, and the float32
//! LayerNorm after each layer keeps the errors from compounding in scale; on logits of order 1 that
//! leaves errors of a few 10⁻³.
//! 0.02 nats is a 2 % change of one action's probability: far below the sampling noise of a
//! 64-trajectory batch, whose learning the precision study compares (docs/results/precision).

use fragflow::env::{random_trajectory, FragmentMdp, PolicyBatch};
use fragflow::models::{ActionCategorical, GraphTransformerConfig, GraphTransformerGfn, Precision};
use fragflow::objectives::TrajectoryBatch;
use rand::SeedableRng;
use tch::{nn::VarStore, Device};

#[test]
fn bf16_log_probabilities_are_fp32_s_within_the_stated_tolerance() {
    let mdp = FragmentMdp::bengio2021();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
    let trajectories: Vec<_> = (0..48).map(|_| random_trajectory(&mdp, &mut rng)).collect();
    let batch = TrajectoryBatch::new(&trajectories, vec![0.0; trajectories.len()]);
    let states = PolicyBatch::new(&mdp, &batch.states);
    assert!(batch.states.len() > 400, "{} states", batch.states.len());

    tch::manual_seed(4);
    let fp32_vars = VarStore::new(Device::Cpu);
    let fp32 = GraphTransformerGfn::new(&fp32_vars.root());
    let mut bf16_vars = VarStore::new(Device::Cpu);
    let bf16 = GraphTransformerGfn::with_config(
        &bf16_vars.root(),
        GraphTransformerConfig {
            precision: Precision::Bf16,
            ..GraphTransformerConfig::default()
        },
    );
    bf16_vars.copy(&fp32_vars).unwrap();

    for decoupled in [false, true] {
        let log_probs = |net: &GraphTransformerGfn| {
            tch::no_grad(|| {
                let out = net.forward(&states);
                let policy = ActionCategorical::new(&out, &states, decoupled);
                Vec::<f32>::try_from(policy.log_prob(&batch.actions)).unwrap()
            })
        };
        let (exact, rounded) = (log_probs(&fp32), log_probs(&bf16));
        // The logits' error, in units of the state's inverse temperature.
        let diffs: Vec<f64> = exact
            .iter()
            .zip(&rounded)
            .zip(&batch.states)
            .map(|((a, b), s)| {
                let scale = if decoupled {
                    (mdp.num_actions(s) as f64).ln().max(1.0)
                } else {
                    1.0
                };
                f64::from((a - b).abs()) / scale
            })
            .collect();
        let max = diffs.iter().copied().fold(0.0, f64::max);
        let mean = diffs.iter().sum::<f64>() / diffs.len() as f64;
        assert!(
            max <= 0.02,
            "decoupled {decoupled}: max |Δ log π| / T⁻¹ = {max}"
        );
        assert!(
            mean <= 2e-3,
            "decoupled {decoupled}: mean |Δ log π| / T⁻¹ = {mean}"
        );
        // bf16 is a different arithmetic, not the same one: some difference must show.
        assert!(max > 0.0, "bf16 gave fp32's numbers bit for bit");
    }
}
