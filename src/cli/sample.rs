//! `fragflow sample`: molecules from a run's last checkpoint, as JSONL (SMILES, reward, tree), scored
//! under the run's objective or, with `--objective`, under another one.

use std::io::{BufWriter, Write};
use std::path::PathBuf;

use anyhow::Context;
use fragflow::models::Precision;
use fragflow::reward::Objective;
use fragflow::run_dir::RunDir;
use fragflow::train::Generator;

use super::objective::ObjectiveArgs;
use super::proxy::ProxyArgs;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A run directory written by `fragflow train` (config.toml and a checkpoint).
    #[arg(long)]
    checkpoint: PathBuf,
    /// Number of molecules.
    #[arg(short, long, default_value_t = 64)]
    n: usize,
    #[arg(long, default_value_t = 0)]
    seed: i64,
    /// Output file (default: stdout).
    #[arg(long)]
    out: Option<PathBuf>,
    /// The sampling network's matrix products (default: the run's own precision).
    #[arg(long, value_enum)]
    precision: Option<Precision>,
    /// Score the molecules under this objective instead of the run's (the policy stays the run's:
    /// e.g. how a run trained for sEH alone fares on drug-likeness). Each sample then carries this
    /// objective's reward and component values.
    #[command(flatten)]
    objective: ObjectiveArgs,
    #[command(flatten)]
    proxy: ProxyArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    // Library warnings (a bf16 run on a CPU that emulates it) go to stderr.
    super::output::init_logging();
    anyhow::ensure!(args.n >= 1, "-n must be at least 1");
    let proxy = args.proxy.load()?;
    tch::set_num_threads(args.proxy.threads.max(1) as i32);
    let generator = Generator::from_checkpoint(
        &RunDir::new(&args.checkpoint),
        proxy.device(),
        args.precision,
    )
    .with_context(|| format!("loading the run in {}", args.checkpoint.display()))?;
    let objective = match args.objective.config()? {
        Some(config) => Objective::from_config(&config, proxy)?,
        None => generator.objective(proxy)?,
    };
    let cache = args.objective.score_cache_or(None)?;
    if let Some(cache) = &cache {
        objective.set_score_store(cache.store.clone());
    }
    let samples = generator
        .generate(args.n, args.seed, &objective)
        .context("scoring the samples")?;
    let mut out: Box<dyn Write> = match &args.out {
        Some(path) => Box::new(BufWriter::new(
            std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?,
        )),
        None => Box::new(BufWriter::new(std::io::stdout().lock())),
    };
    for s in &samples {
        writeln!(out, "{}", serde_json::to_string(s)?)?;
    }
    out.flush()?;
    Ok(())
}
