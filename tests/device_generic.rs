//! Device-generic code (issue 23): the policy network, the action categorical, the objectives, the
//! sampler, the trainer and the proxy compute on the device they are given, and library code names
//! no device of its own.
//!
//! On a CPU-only machine the runtime half can only see that every output and gradient lands on
//! the given device; a tensor created elsewhere would surface as a device-mismatch error only on a
//! GPU. The source half closes that gap statically: `Device::Cpu` may appear only where a device is
//! resolved (src/device.rs) and in tests, and every tensor made from host data is moved to a device
//! in the same statement.

mod common;

use std::path::Path;

use fragflow::chem::Molecule;
use fragflow::env::{random_trajectory, FragmentMdp, PolicyBatch, State};
use fragflow::models::{ActionCategorical, GraphTransformerConfig, GraphTransformerGfn, Precision};
use fragflow::objectives::{Objective, TrajectoryBatch};
use fragflow::reward::{ProxyGraph, SehProxy};
use fragflow::train::{Algo, TrainConfig, Trainer};
use rand::SeedableRng;
use tch::{nn::VarStore, Device, Kind, Tensor};

/// The devices of this machine: the CPU, and the first GPU when libtorch sees one.
fn devices() -> Vec<Device> {
    let mut devices = vec![Device::Cpu];
    if tch::Cuda::is_available() {
        devices.push(Device::Cuda(0));
    }
    devices
}

#[test]
fn the_network_its_categorical_and_losses_compute_on_the_given_device() {
    let mdp = FragmentMdp::bengio2021();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let trajectories: Vec<_> = (0..6).map(|_| random_trajectory(&mdp, &mut rng)).collect();
    let batch = TrajectoryBatch::new(&trajectories, vec![-3.0; trajectories.len()]);
    let states: Vec<State> = batch.states.clone();
    let policy_batch = PolicyBatch::new(&mdp, &states);
    for device in devices() {
        for precision in [Precision::Fp32, Precision::Bf16] {
            let vs = VarStore::new(device);
            let config = GraphTransformerConfig {
                precision,
                ..GraphTransformerConfig::default()
            };
            let net = GraphTransformerGfn::with_config(&vs.root(), config);
            let out = net.forward_distinct(&states, &policy_batch);
            for t in [
                &out.stop,
                &out.add_node,
                &out.set_edge_attr,
                &out.log_z,
                &out.graph_out,
            ] {
                assert_eq!(t.device(), device);
                assert_eq!(
                    t.kind(),
                    Kind::Float,
                    "the heads are float32 in {precision:?}"
                );
            }
            for decoupled in [false, true] {
                let policy = ActionCategorical::new(&out, &policy_batch, decoupled);
                let log_p = policy.log_prob(&batch.actions);
                assert_eq!(log_p.device(), device);
                let (stop, entropy) = policy.stop_probability_and_entropy();
                assert_eq!((stop.device(), entropy.device()), (device, device));
                let valid = vec![true; trajectories.len()];
                for objective in [
                    Objective::TrajectoryBalance,
                    Objective::PathConsistency { alpha: 10.0 },
                ] {
                    let loss = objective.loss(&policy, &out.log_z, &batch, &valid);
                    assert_eq!(loss.device(), device);
                    let grads =
                        Tensor::run_backward(&[loss], &vs.trainable_variables(), true, false);
                    // Variables the loss does not read (the unused graph_out head) have no gradient.
                    let defined: Vec<_> = grads.iter().filter(|g| g.defined()).collect();
                    assert!(defined.len() > 50, "{} gradients", defined.len());
                    assert!(defined.iter().all(|g| g.device() == device));
                }
            }
            for (name, t) in vs.variables() {
                assert_eq!(t.device(), device, "{name}");
            }
        }
    }
}

/// A training iteration (sampler, proxy, objective, optimiser) on the given device, in both
/// precisions; the proxy's outputs come back to the host.
#[test]
fn training_and_the_proxy_run_on_the_given_device() {
    let Some(dir) = common::proxy_dir() else {
        return;
    };
    let weights = dir.join("bengio2021flow_proxy.safetensors");
    for device in devices() {
        let proxy = SehProxy::load(&weights, device).unwrap();
        assert_eq!(proxy.device(), device);
        let graphs: Vec<ProxyGraph> = ["CCO", "c1ccccc1O"]
            .iter()
            .map(|s| ProxyGraph::from_molecule(&Molecule::from_smiles(s).unwrap()))
            .collect();
        let scores = proxy.predict(&graphs.iter().collect::<Vec<_>>());
        assert!(scores.len() == 2 && scores.iter().all(|y| y.is_finite()));
        for precision in [Precision::Fp32, Precision::Bf16] {
            let config = TrainConfig {
                algo: Algo::Pcl,
                decoupled: true,
                alpha: 10.0,
                batch_size: 4,
                max_frags: 3,
                precision,
                ..TrainConfig::default()
            };
            let proxy = SehProxy::load(&weights, device).unwrap();
            let mut trainer = Trainer::new(config, proxy, device).unwrap();
            for _ in 0..2 {
                let it = trainer.iterate().unwrap();
                assert!(it.metrics.loss.is_finite(), "{precision:?} on {device:?}");
            }
        }
    }
}

/// Library code (src/, tests apart) names no device but where a device is resolved, and every
/// tensor it makes from host data goes to a device in the same statement.
#[test]
fn library_code_hard_codes_no_device() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut offences = Vec::new();
    for (path, code) in production_sources(&root) {
        let name = path.strip_prefix(&root).unwrap().display().to_string();
        if name != "device.rs" && code.contains("Device::Cpu") {
            offences.push(format!("{name}: names Device::Cpu"));
        }
        // Host data that stays on the host on purpose: checkpoint state written to a file, and
        // weights read from one (copied onto the device where they are used).
        if name == "optim/adam.rs" || name == "reward/proxy/weights.rs" {
            continue;
        }
        for (at, _) in code.match_indices("Tensor::from_slice(") {
            let statement = &code[at..code[at..].find(';').map_or(code.len(), |e| at + e)];
            if !statement.contains(".to_device(") {
                offences.push(format!(
                    "{name}: {}",
                    statement.lines().next().unwrap_or("")
                ));
            }
        }
    }
    assert!(offences.is_empty(), "{offences:#?}");
}

/// Every .rs file under `dir` with its test module cut off; files that are test modules themselves
/// (declared `#[cfg(test)] mod`) left out.
fn production_sources(dir: &Path) -> Vec<(std::path::PathBuf, String)> {
    let mut files = Vec::new();
    let mut test_modules = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let text = std::fs::read_to_string(&path).unwrap();
                let lines: Vec<&str> = text.lines().collect();
                for pair in lines.windows(2) {
                    if pair[0].trim() == "#[cfg(test)]" {
                        let declared = pair[1].trim();
                        let declared = declared.strip_prefix("pub(crate) ").unwrap_or(declared);
                        if let Some(m) = declared.strip_prefix("mod ") {
                            let m = m.trim_end_matches(';');
                            test_modules.push(path.with_file_name(format!("{m}.rs")));
                        }
                    }
                }
                let code = match text.find("\n#[cfg(test)]\nmod tests") {
                    Some(end) => text[..end].to_owned(),
                    None => text,
                };
                files.push((path, code));
            }
        }
    }
    files.retain(|(p, _)| !test_modules.contains(p));
    assert!(
        files.len() > 50,
        "found {} sources under {}",
        files.len(),
        dir.display()
    );
    files
}
