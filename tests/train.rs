//! A few real training iterations of each objective on small batches, with the real proxy.

mod common;

use fragflow::reward::SehProxy;
use fragflow::train::{Algo, TrainConfig, Trainer};
use tch::Device;

#[test]
fn each_objective_trains_a_few_iterations() {
    let Some(dir) = common::proxy_dir() else {
        return;
    };
    for (algo, decoupled) in [
        (Algo::Tb, false),
        (Algo::Pcl, false),
        (Algo::Pcl, true),
        (Algo::Sql, true),
    ] {
        let config = TrainConfig {
            algo,
            decoupled,
            alpha: 1.0,
            batch_size: 4,
            max_frags: 4,
            lr: 1e-3,
            z_lr: 1e-2,
            ..TrainConfig::default()
        };
        let proxy =
            SehProxy::load(&dir.join("bengio2021flow_proxy.safetensors"), Device::Cpu).unwrap();
        let mut trainer = Trainer::new(config, proxy, Device::Cpu).unwrap();
        assert_eq!(trainer.num_parameters(), 2_242_391);
        let mut log_z = Vec::new();
        for step in 1..=3 {
            let it = trainer.iterate().unwrap();
            let (m, samples) = (it.metrics, it.samples);
            assert_eq!(m.step, step);
            assert_eq!(m.trajectories, 4 * step);
            assert_eq!(samples.len(), 4);
            assert!(m.loss.is_finite() && m.loss >= 0.0, "{algo:?}: {m:?}");
            assert!(m.reward_median > 0.0 && m.reward_max >= m.reward_median);
            assert!(m.mean_frags >= 1.0 && m.mean_frags <= 4.0);
            assert!(samples
                .iter()
                .all(|s| !s.smiles.is_empty() && s.num_frags <= 4));
            log_z.push(m.log_z);
        }
        // TB's log Z and PCL's V0 are trained; one-step SQL does not use the head.
        if algo != Algo::Sql {
            assert!(
                log_z[0] != log_z[2],
                "{algo:?}: log Z / V0 does not learn: {log_z:?}"
            );
        }
    }
    let bad = TrainConfig {
        algo: Algo::Tb,
        decoupled: true,
        ..TrainConfig::default()
    };
    let proxy = SehProxy::load(&dir.join("bengio2021flow_proxy.safetensors"), Device::Cpu).unwrap();
    assert!(Trainer::new(bad, proxy, Device::Cpu).is_err());
}

/// `pipeline` samples each next batch while the current one is learned: the first batch is the
/// current weights' (lag 0), each later one one update staler (lag 1); the same sampler otherwise.
#[test]
fn a_pipelined_run_learns_on_batches_one_update_stale() {
    let Some(dir) = common::proxy_dir() else {
        return;
    };
    let config = TrainConfig {
        batch_size: 4,
        max_frags: 4,
        steps: 4,
        pipeline: true,
        ..TrainConfig::default()
    };
    let proxy = SehProxy::load(&dir.join("bengio2021flow_proxy.safetensors"), Device::Cpu).unwrap();
    let mut trainer = Trainer::new(config, proxy, Device::Cpu).unwrap();
    let lags: Vec<usize> = (0..4)
        .map(|_| trainer.iterate().unwrap().metrics.policy_lag)
        .collect();
    assert_eq!(lags, [0, 1, 1, 1]);
}
