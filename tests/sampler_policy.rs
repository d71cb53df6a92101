//! Recording the sampling policy (the mechanism metrics' input) draws nothing from the random
//! stream. A test binary of its own: libtorch's generator is process-wide, and any other test
//! creating a network beside this one would draw from it in between.

use fragflow::env::FragmentMdp;
use fragflow::models::GraphTransformerGfn;
use fragflow::train::{rng::with_seed, sample_batch, sample_trajectories};
use tch::{nn::VarStore, Device};

/// The same seed gives the same trajectories with and without recording, and each visited state
/// has its π(Stop | s) (0 where Stop is illegal) and an entropy between 0 and ln |A(s)|.
#[test]
fn recording_the_policy_changes_no_trajectory() {
    let vs = VarStore::new(Device::Cpu);
    let net = GraphTransformerGfn::new(&vs.root());
    let mdp = FragmentMdp::bengio2021();
    for decoupled in [false, true] {
        let plain = with_seed(11, || sample_trajectories(&net, &mdp, 8, decoupled));
        let recorded = with_seed(11, || sample_batch(&net, &mdp, 8, decoupled));
        assert_eq!(plain, recorded.trajectories);
        for (t, policy) in recorded.trajectories.iter().zip(&recorded.policy) {
            assert_eq!(policy.len(), t.states.len());
            for (s, p) in t.states.iter().zip(policy) {
                if !mdp.can_stop(s) {
                    assert!(p.stop < 1e-30, "Stop is masked: {}", p.stop);
                }
                let ln_a = (mdp.num_actions(s) as f64).ln();
                assert!(
                    p.entropy >= -1e-6 && p.entropy <= ln_a + 1e-4,
                    "{p:?} vs {ln_a}"
                );
            }
        }
    }
}
