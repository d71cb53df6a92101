//! `fragflow control …`: continuous control on DeepMind Control tasks (MuJoCo).

use std::path::PathBuf;

use anyhow::Context;
use fragflow_dmc::default_suite_dir;
use fragflow_dmc::golden::check_dir;

#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Replay dm_control's own episodes (one `<task>.jsonl` per task) on fragflow's tasks and print
    /// the largest observation, reward, discount and final-state differences per task; fails when
    /// any task exceeds the tolerance.
    Check(CheckArgs),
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
    }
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
