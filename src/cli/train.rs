//! `fragflow train`: one training run, with its metrics, samples and checkpoints in a run directory.

use std::io::{BufWriter, Write};
use std::path::PathBuf;

use anyhow::Context;
use fragflow::train::{Algo, TrainConfig, Trainer};

use super::proxy::ProxyArgs;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// TOML file with any of the run's hyperparameters (the flags below override it).
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long, value_enum)]
    algo: Option<Algo>,
    /// Decoupled temperature τ / max(1, ln |A(s)|) (PCL, SQL).
    #[arg(long)]
    decoupled: bool,
    /// Reward scale α, the paper's temperature (PCL, SQL).
    #[arg(long, allow_hyphen_values = true)]
    alpha: Option<f64>,
    #[arg(long)]
    steps: Option<usize>,
    #[arg(long)]
    seed: Option<u64>,
    #[arg(long)]
    batch_size: Option<usize>,
    /// Run directory: config.toml, metrics.jsonl, samples.jsonl, checkpoints.
    #[arg(long, default_value = "runs/train")]
    out: PathBuf,
    /// Save a checkpoint every this many steps (and at the end).
    #[arg(long, default_value_t = 100)]
    checkpoint_every: usize,
    #[command(flatten)]
    proxy: ProxyArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut config = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            TrainConfig::from_toml(&text).with_context(|| format!("parsing {}", path.display()))?
        }
        None => TrainConfig::default(),
    };
    if let Some(a) = args.algo {
        config.algo = a;
    }
    config.decoupled |= args.decoupled;
    config.alpha = args.alpha.unwrap_or(config.alpha);
    config.steps = args.steps.unwrap_or(config.steps);
    config.seed = args.seed.unwrap_or(config.seed);
    config.batch_size = args.batch_size.unwrap_or(config.batch_size);
    config.threads = args.proxy.threads;
    config
        .validate()
        .map_err(|e| anyhow::anyhow!("invalid configuration: {e}"))?;

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    std::fs::write(args.out.join("config.toml"), config.to_toml())
        .context("writing config.toml")?;
    let proxy = args.proxy.load()?;
    let device = proxy.device();
    let steps = config.steps;
    let mut trainer = Trainer::new(config, proxy, device)?;
    let open = |name: &str| -> anyhow::Result<BufWriter<std::fs::File>> {
        let path = args.out.join(name);
        Ok(BufWriter::new(
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?,
        ))
    };
    let (mut metrics_out, mut samples_out) = (open("metrics.jsonl")?, open("samples.jsonl")?);
    let bar = super::progress_bar(steps as u64, "steps");
    for _ in 0..steps {
        let (m, samples) = trainer.iterate()?;
        writeln!(metrics_out, "{}", serde_json::to_string(&m)?)?;
        for s in &samples {
            writeln!(samples_out, "{}", serde_json::to_string(s)?)?;
        }
        bar.set_message(format!(
            "loss {:.3}  median reward {:.3}  modes {}  unique {}",
            m.loss, m.reward_median, m.modes, m.unique_molecules
        ));
        bar.inc(1);
        if m.step % args.checkpoint_every.max(1) == 0 || m.step == steps {
            metrics_out.flush()?;
            samples_out.flush()?;
            trainer.save(&args.out).context("saving the checkpoint")?;
        }
    }
    bar.finish();
    metrics_out.flush()?;
    samples_out.flush()?;
    eprintln!("run written to {}", args.out.display());
    Ok(())
}
