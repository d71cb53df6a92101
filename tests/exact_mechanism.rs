//! The paper's mechanism on a real molecule MDP, exactly (issue 21): fragments 1, 15, 58 and 65 of
//! the library, at most two and three of them, the sEH proxy reward with β = 32. No training: the
//! optimal policies come from dynamic programming over the enumerated states (src/exact.rs).
//!
//! * Without decoupling, the soft-optimal PCL policy ends in x with probability
//!   n(x) e^{ℓ(x)/α} / Z for every terminal tree x, n(x) its number of construction orders — the
//!   closed form that makes PCL favour trees built through many-action states.
//! * Decoupling removes most of that pull: the decoupled optimum visits states with fewer actions
//!   (a lower mean ln |A(s)|) than PCL's at every α.

mod common;

use fragflow::exact::{small_mdp, Molecules, StateSpace};
use fragflow::reward::{Objective, SehProxy};

const FRAGMENTS: [usize; 4] = [1, 15, 58, 65];
const BETA: f64 = 32.0;
const ALPHAS: [f64; 5] = [0.3, 1.0, 3.0, 10.0, 30.0];

fn analyse(objective: &Objective, max_frags: usize) -> (StateSpace, Molecules) {
    let mdp = small_mdp(&FRAGMENTS, max_frags).unwrap();
    let space = StateSpace::enumerate(&mdp, 100_000).unwrap();
    let molecules = Molecules::score(&mdp, &space, objective, BETA).unwrap();
    (space, molecules)
}

fn objective() -> Option<Objective> {
    let dir = common::proxy_dir()?;
    Some(Objective::seh(
        SehProxy::load(
            &dir.join("bengio2021flow_proxy.safetensors"),
            tch::Device::Cpu,
        )
        .unwrap(),
    ))
}

#[test]
fn pcl_optimum_is_construction_orders_times_the_tempered_reward_and_decoupling_visits_fewer_actions(
) {
    let Some(objective) = objective() else { return };
    for (max_frags, states) in [(2, 261), (3, 32_517)] {
        let (space, molecules) = analyse(&objective, max_frags);
        let log_reward = &molecules.log_reward;
        assert_eq!(space.len(), states);
        let orders = space.construction_orders();
        let terminals: Vec<usize> = (0..space.len()).filter(|&i| space.is_terminal(i)).collect();
        // Some trees are valid molecules, most are scored (a handful of combinations can fail).
        assert!(
            molecules.target.len() > 10,
            "{} molecules",
            molecules.target.len()
        );
        for alpha in ALPHAS {
            let (pcl, _) = space.soft_optimal_policy(log_reward, alpha, false);
            let made = space.terminal_distribution(&pcl);
            let weight = |i: usize| orders[i].ln() + log_reward[i] / alpha;
            let max = terminals
                .iter()
                .map(|&i| weight(i))
                .fold(f64::NEG_INFINITY, f64::max);
            let z: f64 = terminals.iter().map(|&i| (weight(i) - max).exp()).sum();
            for &i in &terminals {
                let closed = (weight(i) - max).exp() / z;
                assert!(
                    (made[i] - closed).abs() <= 1e-9 + 1e-7 * closed,
                    "max {max_frags}, α = {alpha}, state {i}: {} vs n(x) e^(ℓ/α) / Z = {closed}",
                    made[i]
                );
            }

            let (decoupled, _) = space.soft_optimal_policy(log_reward, alpha, true);
            let coupled = space.profile(&pcl, &molecules, log_reward);
            let decoupled = space.profile(&decoupled, &molecules, log_reward);
            for profile in [&coupled, &decoupled] {
                assert!((profile.sizes.iter().sum::<f64>() - 1.0).abs() < 1e-9);
                assert_eq!(profile.sizes.len(), max_frags);
            }
            assert!(
                decoupled.ln_actions < coupled.ln_actions,
                "max {max_frags}, α = {alpha}: decoupled ln |A(s)| {} vs PCL {}",
                decoupled.ln_actions,
                coupled.ln_actions
            );
        }

        // TB's fixed point targets e^ℓ per graph: over labelled trees it is within the small
        // parent-count bias of the module documentation, whatever n(x).
        let (tb, _) = space.trajectory_balance_policy(log_reward);
        let tb = space.profile(&tb, &molecules, log_reward);
        assert!(
            tb.total_variation_trees < 0.02,
            "max {max_frags}: TB TV over trees {}",
            tb.total_variation_trees
        );
        let target = molecules.target_profile(&space);
        assert!((target.sizes.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        assert!(target.mean_reward > 0.0 && target.mean_reward <= 1.5);
    }
}
