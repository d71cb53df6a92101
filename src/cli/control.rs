//! `fragflow control …`: continuous control on DeepMind Control tasks (MuJoCo).

use std::path::PathBuf;

use anyhow::Context;
use fragflow::control::{ControlConfig, ControlRun, Outcome, Regime, Update};
use fragflow::device::DeviceChoice;
use fragflow_dmc::golden::check_dir;
use fragflow_dmc::{default_suite_dir, TaskName};

use super::stop::StopFlag;

#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Replay dm_control's own episodes (one `<task>.jsonl` per task) on fragflow's tasks and print
    /// the largest observation, reward, discount and final-state differences per task; fails when
    /// any task exceeds the tolerance.
    Check(CheckArgs),
    /// Train SAC on one task with the action box rescaled to [−scale, scale]^k, in one of the four
    /// temperature regimes; metrics per epoch in OUT/metrics.jsonl, checkpoints between episodes
    /// (SIGINT/SIGTERM stops at the next episode's end; --resume continues exactly).
    Train(TrainArgs),
}

#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// The task, e.g. cartpole-swingup (the twelve of `fragflow control check`).
    #[arg(long)]
    task: TaskName,
    /// The action scale s: the agent acts in [−s, s]^k, the task gets clip(a / s, −1, 1).
    #[arg(long, default_value_t = 1.0)]
    scale: f64,
    /// static (t = τ), decoupled (t = τ / (H(U) − H(V))), sac (learned, target −k) or uniform
    /// (learned, target α·H(U) + (1 − α)·H(V)).
    #[arg(long)]
    temperature: Regime,
    /// The uniform target's α (the paper's recommended value; its launch script used 0.1).
    #[arg(long, default_value_t = 0.77)]
    alpha: f64,
    /// The static regimes' τ.
    #[arg(long, default_value_t = 0.25)]
    tau: f64,
    /// Where a learned temperature starts.
    #[arg(long, default_value_t = 0.2)]
    initial_temperature: f64,
    /// Environment steps (a whole number of 1,000-step episodes).
    #[arg(long, default_value_t = 1_000_000)]
    steps: usize,
    #[arg(long, default_value_t = 107)]
    seed: u64,
    /// Steps per epoch (an evaluation and a metrics line after each).
    #[arg(long, default_value_t = 10_000)]
    epoch_steps: usize,
    /// Steps with uniformly random actions before the policy acts.
    #[arg(long, default_value_t = 10_000)]
    random_steps: usize,
    /// The first step with an update.
    #[arg(long, default_value_t = 5_000)]
    start_training: usize,
    #[arg(long, default_value_t = 256)]
    batch_size: usize,
    /// Evaluation episodes per epoch (deterministic actions).
    #[arg(long, default_value_t = 100)]
    eval_episodes: usize,
    /// A checkpoint every this many episodes (and at the end).
    #[arg(long, default_value_t = 1)]
    checkpoint_episodes: usize,
    /// How the update computes its gradients: fused (written out, CPU only), autograd (libtorch's,
    /// any device) or auto (fused on the CPU). The two agree to float32 rounding, not bit for bit.
    #[arg(long, default_value = "auto")]
    update: Update,
    /// The run directory.
    #[arg(long)]
    out: PathBuf,
    /// Continue the run in --out from its last checkpoint (with the same settings; a larger --steps
    /// extends it).
    #[arg(long)]
    resume: bool,
    /// libtorch intra-op threads (a run is exact for a seed and a thread count).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// cpu, cuda, cuda:N or auto.
    #[arg(long, env = "FRAGFLOW_DEVICE", default_value_t = DeviceChoice::Cpu)]
    device: DeviceChoice,
    /// dm_control's suite folder (default: the one scripts/bootstrap.sh installed).
    #[arg(long)]
    suite: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct CheckArgs {
    /// The folder of golden episodes.
    #[arg(long, env = "FRAGFLOW_DMC_GOLDEN")]
    golden: PathBuf,
    /// The largest absolute difference accepted anywhere.
    #[arg(long, default_value_t = 1e-6)]
    tolerance: f64,
    /// dm_control's suite folder with the task files (default: the one scripts/bootstrap.sh
    /// installed, or FRAGFLOW_DMC_SUITE).
    #[arg(long)]
    suite: Option<PathBuf>,
}

pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Check(args) => check(args),
        Command::Train(args) => train(args),
    }
}

fn train(args: TrainArgs) -> anyhow::Result<()> {
    let config = ControlConfig {
        task: args.task,
        scale: args.scale,
        temperature: args.temperature,
        tau: args.tau,
        alpha: args.alpha,
        initial_temperature: args.initial_temperature,
        steps: args.steps,
        seed: args.seed,
        epoch_steps: args.epoch_steps,
        random_steps: args.random_steps,
        start_training: args.start_training,
        batch_size: args.batch_size,
        eval_episodes: args.eval_episodes,
        checkpoint_episodes: args.checkpoint_episodes,
        update: args.update,
    };
    tch::set_num_threads(args.threads.max(1) as i32);
    let device = args.device.resolve()?;
    let suite = args.suite.unwrap_or_else(default_suite_dir);
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let _lock = super::lock::lock_file(&args.out.join("lock"), || {
        format!("{} is being trained by another process", args.out.display())
    })?;
    let mut run = ControlRun::open(config, &args.out, &suite, device, args.resume)
        .with_context(|| format!("opening the run in {}", args.out.display()))?;
    let stop = StopFlag::install()?;
    let total = run.config().steps as u64;
    let bar = super::output::progress_bar(total, "steps");
    bar.set_position(run.step() as u64);
    let outcome = run.train(
        stop.flag(),
        |step| bar.set_position(step as u64),
        |m| {
            bar.set_message(format!(
                "epoch {} test reward {:.1} temperature {:.3e}",
                m.epoch, m.test_reward, m.temperature
            ))
        },
    )?;
    bar.finish();
    match outcome {
        Outcome::Finished => println!("finished {} steps in {}", run.step(), args.out.display()),
        Outcome::Stopped { step } => println!(
            "stopped at step {step}, checkpointed in {} (continue with --resume)",
            args.out.display()
        ),
    }
    Ok(())
}

fn check(args: CheckArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.tolerance.is_finite() && args.tolerance >= 0.0,
        "--tolerance must be a finite number ≥ 0, not {}",
        args.tolerance
    );
    let suite = args.suite.unwrap_or_else(default_suite_dir);
    let diffs = check_dir(&args.golden, &suite)
        .with_context(|| format!("replaying the episodes in {}", args.golden.display()))?;
    println!(
        "{:<18} {:>8} {:>6} {:>12} {:>12} {:>12} {:>12}  ok",
        "task", "episodes", "steps", "observation", "reward", "discount", "state"
    );
    let mut failed = Vec::new();
    for d in &diffs {
        let ok = d.largest() <= args.tolerance;
        if !ok {
            failed.push(d.task.to_string());
        }
        println!(
            "{:<18} {:>8} {:>6} {:>12.3e} {:>12.3e} {:>12.3e} {:>12.3e}  {}",
            d.task.as_str(),
            d.episodes,
            d.steps,
            d.observation,
            d.reward,
            d.discount,
            d.state,
            if ok { "yes" } else { "NO" }
        );
    }
    anyhow::ensure!(
        failed.is_empty(),
        "{} of {} tasks exceed the tolerance {:e}: {}",
        failed.len(),
        diffs.len(),
        args.tolerance,
        failed.join(", ")
    );
    println!(
        "all {} tasks within {:e} of the golden episodes",
        diffs.len(),
        args.tolerance
    );
    Ok(())
}
