//! `fragflow train`: one training run, with its metrics, samples and checkpoints in a run directory.

use std::io::{BufWriter, Write};
use std::path::PathBuf;

use anyhow::Context;
use fragflow::train::{Algo, TrainConfig, Trainer};

use super::lock::lock_file;
use super::proxy::ProxyArgs;
use super::stop::StopFlag;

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
    /// Sample the next batch on a second thread while the current one is learned (one update
    /// staler; off by default).
    #[arg(long)]
    pipeline: bool,
    /// Run directory: config.toml, metrics.jsonl, samples.jsonl, modes.jsonl, checkpoints.
    #[arg(long, default_value = "runs/train")]
    out: PathBuf,
    /// Continue the run in this directory from its last checkpoint (its config.toml; --steps may
    /// raise the total).
    #[arg(long, conflicts_with_all = ["config", "algo", "decoupled", "alpha", "seed", "batch_size", "pipeline"])]
    resume: Option<PathBuf>,
    /// Save a checkpoint every this many steps (and at the end).
    #[arg(long, default_value_t = 100)]
    checkpoint_every: usize,
    #[command(flatten)]
    proxy: ProxyArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let (config, out) = match &args.resume {
        Some(dir) => {
            let mut config = read_config(&dir.join("config.toml"))?;
            config.steps = args.steps.unwrap_or(config.steps);
            (config, dir.clone())
        }
        None => (configure(&args)?, args.out.clone()),
    };
    config
        .validate()
        .map_err(|e| anyhow::anyhow!("invalid configuration: {e}"))?;
    if args.resume.is_none() && Trainer::checkpoint_step(&out).is_some() {
        anyhow::bail!(
            "{} already holds a run; continue it with --resume {0} or choose another --out",
            out.display()
        );
    }
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let _lock = lock_file(&out.join("lock"), || {
        format!(
            "another fragflow process is training in {}; wait for it to stop or choose another --out",
            out.display()
        )
    })?;
    let stop = StopFlag::install()?;
    std::fs::write(out.join("config.toml"), config.to_toml()).context("writing config.toml")?;
    let proxy = args.proxy.load()?;
    let device = proxy.device();
    let steps = config.steps;
    let mut trainer = Trainer::new(config, proxy, device)?;
    if args.resume.is_some() {
        let step = Trainer::checkpoint_step(&out)
            .with_context(|| format!("{} has no checkpoint to resume from", out.display()))?;
        // Lines written after the checkpoint belong to iterations that will be redone.
        let samples = keep_up_to(&out.join("samples.jsonl"), step)?;
        keep_up_to(&out.join("metrics.jsonl"), step)?;
        keep_up_to(&out.join("modes.jsonl"), step)?;
        let molecules: Vec<(String, f64)> = samples
            .iter()
            .map(|v| {
                (
                    v["smiles"].as_str().unwrap_or_default().to_owned(),
                    v["reward"].as_f64().unwrap_or(0.0),
                )
            })
            .collect();
        trainer
            .restore(&out, &molecules)
            .context("restoring the checkpoint")?;
        eprintln!("resuming {} at step {step}", out.display());
    }
    let open = |name: &str| -> anyhow::Result<BufWriter<std::fs::File>> {
        let path = out.join(name);
        // A resumed run appends; a new one starts the files afresh.
        let resuming = args.resume.is_some();
        let file = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .append(resuming)
            .truncate(!resuming)
            .open(&path);
        Ok(BufWriter::new(
            file.with_context(|| format!("opening {}", path.display()))?,
        ))
    };
    let (mut metrics_out, mut samples_out) = (open("metrics.jsonl")?, open("samples.jsonl")?);
    let mut modes_out = open("modes.jsonl")?;
    let bar = super::progress_bar(steps as u64, "steps");
    bar.set_position(trainer.step() as u64);
    while trainer.step() < steps {
        let it = trainer.iterate()?;
        let m = &it.metrics;
        writeln!(metrics_out, "{}", serde_json::to_string(m)?)?;
        for s in &it.samples {
            writeln!(samples_out, "{}", serde_json::to_string(s)?)?;
        }
        for (threshold, smiles, reward) in &it.new_modes {
            let mode = serde_json::json!({
                "step": m.step, "threshold": threshold, "smiles": smiles, "reward": reward,
            });
            writeln!(modes_out, "{mode}")?;
        }
        // On disk every iteration: a killed run loses at most the iteration in progress.
        metrics_out.flush()?;
        samples_out.flush()?;
        modes_out.flush()?;
        bar.set_message(format!(
            "loss {:.3}  median reward {:.3}  modes {}  unique {}",
            m.loss, m.reward_median, m.modes, m.unique_molecules
        ));
        bar.inc(1);
        let stopping = stop.is_set();
        if m.step % args.checkpoint_every.max(1) == 0 || m.step == steps || stopping {
            trainer.save(&out).context("saving the checkpoint")?;
        }
        if stopping {
            bar.abandon();
            anyhow::bail!(
                "stopped by a signal at step {}, checkpoint saved; continue with --resume {}",
                trainer.step(),
                out.display()
            );
        }
    }
    bar.finish();
    eprintln!("run written to {}", out.display());
    Ok(())
}

/// A TOML run configuration from a file.
pub(super) fn read_config(path: &std::path::Path) -> anyhow::Result<TrainConfig> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    TrainConfig::from_toml(&text).with_context(|| format!("parsing {}", path.display()))
}

/// Defaults, then the TOML file, then the flags.
fn configure(args: &Args) -> anyhow::Result<TrainConfig> {
    let mut config = match &args.config {
        Some(path) => read_config(path)?,
        None => TrainConfig::default(),
    };
    if let Some(a) = args.algo {
        config.algo = a;
    }
    config.decoupled |= args.decoupled;
    config.pipeline |= args.pipeline;
    config.alpha = args.alpha.unwrap_or(config.alpha);
    config.steps = args.steps.unwrap_or(config.steps);
    config.seed = args.seed.unwrap_or(config.seed);
    config.batch_size = args.batch_size.unwrap_or(config.batch_size);
    config.threads = args.proxy.threads;
    Ok(config)
}

/// Keeps the JSONL lines of `path` whose `step` is at most `step` (rewriting the file), and returns
/// them parsed. A missing file counts as empty.
fn keep_up_to(path: &std::path::Path, step: usize) -> anyhow::Result<Vec<serde_json::Value>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let mut kept = Vec::new();
    let mut out = String::new();
    for line in text.lines() {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        if v["step"].as_u64().is_some_and(|s| s as usize <= step) {
            out.push_str(line);
            out.push('\n');
            kept.push(v);
        }
    }
    std::fs::write(path, out).with_context(|| format!("rewriting {}", path.display()))?;
    Ok(kept)
}
