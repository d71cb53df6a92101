//! `fragflow bench train`: seconds per training iteration, split into sampling, reward and learning,
//! and trajectories/s; optionally the same batches replayed the reference's way
//! (bench/reference_train.py: PyTorch Geometric, eager PyTorch) in the same run, with the ratio.

use std::path::{Path, PathBuf};

use anyhow::Context;
use fragflow::device::to_host;
use fragflow::env::{FragmentMdp, PolicyBatch, Trajectory};
use fragflow::models::{ActionCategorical, GraphTransformerConfig, GraphTransformerGfn, Precision};
use fragflow::objectives::TrajectoryBatch;
use fragflow::reward::log_reward;
use fragflow::run_dir::RunDir;
use fragflow::train::{Algo, Iteration, TrainConfig, TrainOverrides, Trainer};
use serde_json::{json, Value};
use tch::nn::VarStore;

use super::proxy::ProxyArgs;
use super::reference::{original_pickle, trajectory_json, Reference};

#[derive(Debug, clap::Args)]
pub struct Args {
    #[arg(long, value_enum, default_value_t = Algo::Tb)]
    algo: Algo,
    /// Decoupled temperature (PCL, SQL).
    #[arg(long)]
    decoupled: bool,
    /// Reward scale α (default: the objective's, as `fragflow train`).
    #[arg(long)]
    alpha: Option<f64>,
    /// Timed iterations, after the untimed warm-up ones.
    #[arg(long, default_value_t = 3)]
    iterations: usize,
    #[arg(long, default_value_t = 1)]
    warmup: usize,
    #[arg(long, default_value_t = 64)]
    batch_size: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Sample the next batch while learning the current one (a second thread).
    #[arg(long)]
    pipeline: bool,
    /// Replay the timed batches with bench/reference_train.py, check that it computes the same
    /// log-probabilities, and print both and the ratio.
    #[arg(long)]
    vs_reference: bool,
    /// The reference script (default: bench/reference_train.py of this checkout).
    #[arg(long)]
    reference_script: Option<PathBuf>,
    /// Start from a training run's checkpoint (its configuration and weights) instead of fresh
    /// weights: the speed late in training, where trajectories reach the 26-step maximum and
    /// hardly any state repeats.
    #[arg(long, value_name = "RUN_DIR", conflicts_with_all = ["algo", "decoupled", "alpha", "batch_size"])]
    from_checkpoint: Option<PathBuf>,
    /// The policy network's matrix products: fp32, or bf16 (then fp32 is timed too, first, for the
    /// comparison).
    #[arg(long, value_enum, default_value_t = Precision::Fp32)]
    precision: Precision,
    #[command(flatten)]
    proxy: ProxyArgs,
}

/// The split of one iteration, in seconds.
#[derive(Debug, Clone, Copy, Default)]
struct Split {
    sample: f64,
    reward: f64,
    batching: f64,
    learn: f64,
    states: f64,
}

impl Split {
    fn total(&self) -> f64 {
        self.sample + self.reward + self.batching + self.learn
    }

    fn mean(splits: &[Split]) -> Split {
        let n = splits.len().max(1) as f64;
        let sum = |f: fn(&Split) -> f64| splits.iter().map(f).sum::<f64>() / n;
        Split {
            sample: sum(|s| s.sample),
            reward: sum(|s| s.reward),
            batching: sum(|s| s.batching),
            learn: sum(|s| s.learn),
            states: sum(|s| s.states),
        }
    }

    fn print(&self, who: &str, batch: usize) {
        println!(
            "{who:<14} {:>7.0} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>12.1}",
            self.states,
            self.sample,
            self.reward,
            self.batching,
            self.learn,
            self.total(),
            batch as f64 / self.total()
        );
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    // Library warnings (a bf16 run on a CPU that emulates it) go to stderr.
    super::output::init_logging();
    let threads = args.proxy.threads.max(1);
    // A run's own configuration, or the flags'; the benchmark's seed, threads and pipeline on top.
    let base = match &args.from_checkpoint {
        Some(dir) => TrainOverrides::from(&RunDir::new(dir).read_config()?),
        None => TrainOverrides {
            algo: Some(args.algo),
            decoupled: Some(args.decoupled),
            alpha: args.alpha,
            batch_size: Some(args.batch_size),
            ..TrainOverrides::default()
        },
    };
    let config = base
        .then(TrainOverrides {
            seed: Some(args.seed),
            threads: Some(threads),
            pipeline: Some(args.pipeline),
            ..TrainOverrides::default()
        })
        .build()
        .context("invalid configuration")?;
    anyhow::ensure!(args.iterations >= 1, "--iterations must be at least 1");
    // bf16 is reported beside fp32, timed first in the same process.
    let precisions: &[Precision] = match args.precision {
        Precision::Fp32 => &[Precision::Fp32],
        Precision::Bf16 => &[Precision::Fp32, Precision::Bf16],
    };
    let mut results = Vec::new();
    for &precision in precisions {
        let config = TrainConfig {
            precision,
            ..config.clone()
        };
        results.push(time_training(&args, config)?);
    }
    let Some(last) = results.last() else {
        anyhow::bail!("no precision to time");
    };
    if args.vs_reference {
        let reference = run_reference(&args, &last.config, last)?;
        for (i, s) in reference.iter().enumerate() {
            s.print(&format!("ref {}", i + 1), config.batch_size);
        }
        let theirs = Split::mean(&reference);
        theirs.print("reference", config.batch_size);
        for ours in &results {
            println!(
                "ratio fragflow {} / reference trajectories/s: {:.1}x (per state: {:.1}x)",
                ours.config.precision,
                theirs.total() / ours.mean.total(),
                (theirs.total() / theirs.states) / (ours.mean.total() / ours.mean.states)
            );
        }
    }
    Ok(())
}

/// One precision's timed iterations, with the initial weights they started from.
struct Timed {
    config: TrainConfig,
    iterations: Vec<Iteration>,
    mean: Split,
    initial: tempfile::TempDir,
    device: tch::Device,
}

/// Warm-up and timed iterations of a trainer with `config` (fresh, or from the checkpoint),
/// printed with their split and this precision's peak memory.
fn time_training(args: &Args, config: TrainConfig) -> anyhow::Result<Timed> {
    reset_peak_memory();
    let proxy = args.proxy.load()?;
    let device = proxy.device();
    let mut trainer = Trainer::new(config.clone(), proxy, device)?;
    if let Some(dir) = &args.from_checkpoint {
        // The molecules sampled so far only feed the run's mode and unique counts, not timed here.
        trainer
            .restore(&RunDir::new(dir), &[])
            .with_context(|| format!("loading the checkpoint of {}", dir.display()))?;
    }
    let initial = tempfile::tempdir()?;
    trainer.save(&RunDir::new(initial.path()))?;
    println!(
        "fragflow bench train: {:?}{}{}, batch {}, {} thread(s){}, {}, {} warm-up + {} timed iterations",
        config.algo,
        if config.decoupled { " decoupled" } else { "" },
        match &args.from_checkpoint {
            Some(dir) => format!(" from {} (step {})", dir.display(), trainer.step()),
            None => String::new(),
        },
        config.batch_size,
        config.threads,
        if args.pipeline { ", pipelined" } else { "" },
        config.precision,
        args.warmup,
        args.iterations
    );
    let mut timed: Vec<Iteration> = Vec::new();
    let bar = super::output::progress_bar((args.warmup + args.iterations) as u64, "iterations");
    for i in 0..args.warmup + args.iterations {
        let it = trainer.iterate()?;
        bar.inc(1);
        if i >= args.warmup {
            timed.push(it);
        }
    }
    bar.finish_and_clear();
    let ours: Vec<Split> = timed
        .iter()
        .map(|it| Split {
            sample: it.metrics.sample_s,
            reward: it.metrics.reward_s,
            batching: 0.0,
            learn: it.metrics.learn_s,
            states: it.metrics.states as f64,
        })
        .collect();
    println!(
        "{:<14} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9} {:>12}",
        "seconds", "states", "sample", "reward", "batching", "learn", "total", "traj/s"
    );
    for (i, s) in ours.iter().enumerate() {
        s.print(&format!("iter {}", i + 1), config.batch_size);
    }
    let mean = Split::mean(&ours);
    mean.print(&format!("fragflow {}", config.precision), config.batch_size);
    println!(
        "(fragflow batches states while sampling and learning; peak memory {:.0} MiB)",
        peak_memory_mib().unwrap_or(f64::NAN)
    );
    Ok(Timed {
        config,
        iterations: timed,
        mean,
        initial,
        device,
    })
}

/// Starts a new peak for [`peak_memory_mib`] (Linux: writing 5 to clear_refs resets VmHWM), so
/// that each precision reports its own.
fn reset_peak_memory() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// This process's peak resident memory (VmHWM), in MiB.
fn peak_memory_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// Log-probabilities of the first timed batch's actions under the initial weights, for the
/// reference's cross-check: in float32, the reference's arithmetic, whatever the timed precision.
fn initial_log_probs(
    config: &TrainConfig,
    mdp: &FragmentMdp,
    weights: &Path,
    trajectories: &[Trajectory],
    device: tch::Device,
) -> anyhow::Result<(Vec<f32>, f64)> {
    let mut vars = VarStore::new(device);
    let network = GraphTransformerConfig {
        precision: Precision::Fp32,
        ..config.network()
    };
    let net = GraphTransformerGfn::with_config(&vars.root(), network);
    vars.load(weights)?;
    let batch = TrajectoryBatch::new(trajectories, vec![0.0; trajectories.len()]);
    let pb = PolicyBatch::new(mdp, &batch.states);
    let decoupled = config.decoupled && config.algo != Algo::Tb;
    let (log_p, log_z) = tch::no_grad(|| {
        let out = net.forward(&pb);
        let policy = ActionCategorical::new(&out, &pb, decoupled);
        (
            policy.log_prob(&batch.actions),
            out.log_z.double_value(&[0, 0]),
        )
    });
    Ok((Vec::<f32>::try_from(to_host(&log_p))?, log_z))
}

/// Writes the timed batches for bench/reference_train.py, runs it, and returns its splits.
fn run_reference(args: &Args, config: &TrainConfig, ours: &Timed) -> anyhow::Result<Vec<Split>> {
    let (timed, initial, threads) = (&ours.iterations, ours.initial.path(), config.threads);
    let reference = Reference::locate(
        args.reference_script.as_deref(),
        "reference_train.py",
        "setup_reference.sh",
    )?;
    let mdp = FragmentMdp::bengio2021().with_max_frags(config.max_frags)?;
    let iterations: Vec<Value> = timed
        .iter()
        .map(|it| {
            let trajectories: Vec<Value> = it
                .trajectories
                .iter()
                .zip(&it.samples)
                .map(|(t, s)| {
                    let log_reward =
                        log_reward((!s.smiles.is_empty()).then_some(s.reward), config.beta);
                    trajectory_json(&mdp, t, &s.smiles, log_reward)
                })
                .collect();
            json!({ "trajectories": trajectories })
        })
        .collect();
    let (log_probs, log_z) = initial_log_probs(
        config,
        &mdp,
        &initial.join("model.safetensors"),
        &timed[0].trajectories,
        ours.device,
    )?;
    let dump = json!({
        "algo": config.algo,
        "decoupled": config.decoupled,
        "alpha": config.alpha,
        "genconv_bias": config.genconv_bias,
        "iterations": iterations,
        "check": {
            "weights": initial.join("model.safetensors"),
            "log_probs": log_probs,
            "log_z": log_z,
        },
    });
    let dir = tempfile::tempdir()?;
    let batches = dir.path().join("batches.json");
    std::fs::write(&batches, serde_json::to_vec(&dump)?)?;
    let pickle = original_pickle(&args.proxy)?;
    let report = reference.run(|command| {
        command
            .arg("--batches")
            .arg(&batches)
            .arg("--proxy")
            .arg(&pickle)
            .args(["--threads", &threads.to_string()])
    })?;
    let check = &report["check"];
    println!(
        "reference (torch {}, PyG) on the same {} states with fragflow's initial weights: largest |Δ log π| = {:.2e}, |Δ log Z| = {:.2e}",
        report["torch"].as_str().unwrap_or("?"),
        check["states"],
        check["max_abs_log_prob_diff"].as_f64().unwrap_or(f64::NAN),
        check["log_z_diff"].as_f64().unwrap_or(f64::NAN),
    );
    let splits = report["iterations"]
        .as_array()
        .context("the reference reported no iterations")?;
    Ok(splits
        .iter()
        .map(|s| {
            let f = |k: &str| s[k].as_f64().unwrap_or(f64::NAN);
            Split {
                sample: f("sample_s"),
                reward: f("reward_s"),
                batching: f("batching_s"),
                learn: f("learn_s"),
                states: f("states"),
            }
        })
        .collect())
}
