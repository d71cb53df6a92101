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

/// `pipeline_depth = 16` against the paper code's measured staleness with its 8 data-loader
/// workers (docs/results/paper-code-parity/staleness, bench/paper_code_staleness.py): for each
/// learned batch, the window [lo, hi] of updates old its sampling model was while it was sampled
/// (hi: when its sampling began). fragflow's lag min(k − 1, 16) is the paper code's full prefetch
/// queue (2 batches ahead on each of 8 workers): it is the top of the window at 55 of the 60
/// updates, and staler only where that run's learner had waited for its workers, so that the queue
/// was short (updates 12 and 17 to 20).
#[test]
fn pipeline_depth_16_reproduces_the_paper_codes_eight_workers() {
    let Some(dir) = common::proxy_dir() else {
        return;
    };
    let measured = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("docs/results/paper-code-parity/staleness/dpcl-w8-seed1/staleness.jsonl");
    let windows: Vec<(usize, usize)> = std::fs::read_to_string(&measured)
        .unwrap()
        .lines()
        .map(|line| {
            let v: serde_json::Value = serde_json::from_str(line).unwrap();
            let at = |k: &str| v[k].as_u64().unwrap() as usize;
            (at("staleness_min"), at("staleness_max"))
        })
        .collect();
    assert_eq!(windows.len(), 60);
    let config = TrainConfig {
        batch_size: 2,
        max_frags: 2,
        steps: windows.len(),
        pipeline: true,
        pipeline_depth: Some(16),
        ..TrainConfig::default()
    };
    let proxy = SehProxy::load(&dir.join("bengio2021flow_proxy.safetensors"), Device::Cpu).unwrap();
    let mut trainer = Trainer::new(config, proxy, Device::Cpu).unwrap();
    let lags: Vec<usize> = windows
        .iter()
        .map(|_| trainer.iterate().unwrap().metrics.policy_lag)
        .collect();
    let schedule: Vec<usize> = (0..windows.len()).map(|k| k.min(16)).collect();
    assert_eq!(lags, schedule);
    let mut short_queue = Vec::new();
    for (k, (&lag, &(_, hi))) in lags.iter().zip(&windows).enumerate() {
        assert!(lag >= hi, "update {}: lag {lag} fresher than {hi}", k + 1);
        if lag > hi {
            short_queue.push(k + 1);
        }
    }
    assert_eq!(short_queue, [12, 17, 18, 19, 20]);
}
