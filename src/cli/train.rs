//! `fragflow train`: one training run, with its metrics, samples and checkpoints in a run directory.

use std::io::{BufWriter, Write};
use std::path::PathBuf;

use anyhow::Context;
use fragflow::models::Precision;
use fragflow::run_dir::RunDir;
use fragflow::storage::Database;
use fragflow::train::{
    Algo, Driver, DriverError, Iteration, Outcome, Sink, TrainConfig, TrainOverrides,
};

use super::lock::lock_file;
use super::objective::ObjectiveArgs;
use super::proxy::ProxyArgs;
use super::stop::StopFlag;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// TOML file with any of the run's hyperparameters (the flags below override it).
    #[arg(long)]
    config: Option<PathBuf>,
    /// The objective [default: tb].
    #[arg(long, value_enum)]
    algo: Option<Algo>,
    /// Decoupled temperature τ / max(1, ln |A(s)|) (PCL, SQL).
    #[arg(long)]
    decoupled: bool,
    /// Reward scale α, the paper's temperature (PCL, SQL) [default: PCL 1, decoupled PCL 10].
    #[arg(long, allow_hyphen_values = true)]
    alpha: Option<f64>,
    /// Training iterations [default: 1000].
    #[arg(long)]
    steps: Option<usize>,
    /// Seed of the sampler and the initial weights [default: 0].
    #[arg(long)]
    seed: Option<u64>,
    /// The oracle budget: stop at exactly this many oracle calls (distinct valid molecules
    /// scored). With --resume it may raise a finished run's budget.
    #[arg(long)]
    max_oracle_calls: Option<usize>,
    /// Trajectories per iteration [default: 64].
    #[arg(long)]
    batch_size: Option<usize>,
    /// Most fragments per molecule, 1 to 9 [default: 9].
    #[arg(long)]
    max_frags: Option<usize>,
    /// Sample the next batch on a second thread while the current one is learned (one update
    /// staler; off by default).
    #[arg(long)]
    pipeline: bool,
    /// With the pipeline (this flag turns it on), this many batches requested ahead, 1 to 64: each
    /// batch learned this many updates after the weights that sampled it [default: 1, or 2 with
    /// external scorers]. 16 is the paper code's launch setting (8 data-loader workers).
    #[arg(long)]
    pipeline_depth: Option<usize>,
    /// The policy network's matrix products: fp32, or bf16 (bfloat16 on AMX or tensor cores; float32
    /// master weights, optimiser, log-probabilities and losses).
    #[arg(long, value_enum)]
    precision: Option<Precision>,
    /// Run directory: config.toml, metrics.jsonl, samples.jsonl, modes.jsonl, checkpoints.
    #[arg(long, default_value = "runs/train")]
    out: PathBuf,
    /// Continue the run in this directory from its last checkpoint (its config.toml; --steps and
    /// --max-oracle-calls may raise its limits).
    #[arg(long, conflicts_with_all = ["config", "algo", "decoupled", "alpha", "seed", "batch_size", "max_frags", "pipeline", "pipeline_depth", "precision", "objective"])]
    resume: Option<PathBuf>,
    /// Save a checkpoint every this many steps (and at the end).
    #[arg(long, default_value_t = 100)]
    checkpoint_every: usize,
    #[command(flatten)]
    objective: ObjectiveArgs,
    #[command(flatten)]
    proxy: ProxyArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    // Library warnings (a bf16 run on a CPU that emulates it) go to stderr.
    super::output::init_logging();
    // A device that is not there fails before anything is written.
    args.proxy.device()?;
    let (config, dir) = match &args.resume {
        Some(path) => {
            let dir = RunDir::new(path);
            let mut config: TrainConfig = dir.read_config()?;
            config.steps = args.steps.unwrap_or(config.steps);
            if args.max_oracle_calls.is_some() {
                config.max_oracle_calls = args.max_oracle_calls;
            }
            config.validate().context("invalid configuration")?;
            (config, dir)
        }
        None => (configure(&args)?, RunDir::new(&args.out)),
    };
    let resuming = args.resume.is_some();
    match (resuming, dir.checkpoint_step()) {
        (false, Some(_)) => anyhow::bail!(
            "{} already holds a run; continue it with --resume {0} or choose another --out",
            dir.path().display()
        ),
        (true, None) => anyhow::bail!("{} has no checkpoint to resume from", dir.path().display()),
        (true, Some(step)) => eprintln!("resuming {} at step {step}", dir.path().display()),
        (false, None) => {}
    }
    // The weights first: a run that cannot start leaves no directory behind.
    let proxy = args.proxy.load()?;
    dir.create()?;
    let _lock = lock_file(&dir.file(RunDir::LOCK), || {
        format!(
            "another fragflow process is training in {}; wait for it to stop or choose another --out",
            dir.path().display()
        )
    })?;
    let stop = StopFlag::install()?;
    let device = proxy.device();
    let steps = config.steps;
    let budget = config
        .max_oracle_calls
        .map_or(String::new(), |b| format!(" of {b} oracle calls"));
    // Without --score-cache a run with external scorers keeps their verdicts in its own directory:
    // what a stopped or killed run had scored (a pipelined run's batches scored ahead of its
    // checkpoint too) is read back on resume instead of being paid for again. Opened before the
    // driver, so that it outlives the pipeline's last verdicts when the driver is dropped.
    let own = config
        .objective
        .uses_external()
        .then(|| Database::Sqlite(dir.file(RunDir::SCORES)));
    let cache = args.objective.score_cache_or(own)?;
    let mut sink = JsonlSink::new(dir.clone());
    let mut driver = Driver::open(
        config,
        proxy,
        device,
        dir.clone(),
        args.checkpoint_every,
        &mut sink,
    )?;
    if let Some(cache) = &cache {
        driver.set_score_store(cache.store.clone());
    }
    let bar = super::output::progress_bar(steps as u64, "steps");
    bar.set_position(driver.step() as u64);
    // Without a terminal (a log file, a pipe, a batch job) the bar is hidden: a line every 1 % of
    // the run says how it goes instead.
    let log_every =
        (!std::io::IsTerminal::is_terminal(&std::io::stderr())).then(|| steps.div_ceil(100).max(1));
    let outcome = driver.run(&mut sink, &|| stop.is_set(), &mut |m| {
        let progress = format!(
            "loss {:.3}  median reward {:.3}  modes {}  unique {}{budget}",
            m.loss, m.reward_median, m.modes, m.unique_molecules
        );
        if log_every.is_some_and(|every| m.step % every == 0 || m.step == steps) {
            eprintln!("step {}/{steps}  {progress}", m.step);
        }
        bar.set_message(progress);
        bar.inc(1);
    })?;
    match outcome {
        Outcome::Finished => {
            bar.finish();
            eprintln!("run written to {}", dir.path().display());
            Ok(())
        }
        Outcome::Stopped => {
            bar.abandon();
            anyhow::bail!(
                "stopped by a signal at step {}, checkpoint saved; continue with --resume {}",
                driver.step(),
                dir.path().display()
            )
        }
    }
}

/// A run's iterations as the run directory's JSONL logs (metrics, samples, modes), flushed every
/// iteration: a killed run loses at most the iteration in progress.
struct JsonlSink {
    dir: RunDir,
    /// Opened by `rewind`, after the logs are trimmed to the checkpoint.
    logs: Option<[BufWriter<std::fs::File>; 3]>,
}

impl JsonlSink {
    fn new(dir: RunDir) -> Self {
        JsonlSink { dir, logs: None }
    }

    fn write(&mut self, it: &Iteration) -> anyhow::Result<()> {
        let [metrics, samples, modes] = self.logs.as_mut().context("the logs are not open")?;
        let m = &it.metrics;
        writeln!(metrics, "{}", serde_json::to_string(m)?)?;
        for s in &it.samples {
            writeln!(samples, "{}", serde_json::to_string(s)?)?;
        }
        for mode in &it.new_modes {
            writeln!(modes, "{}", serde_json::to_string(mode)?)?;
        }
        for log in [metrics, samples, modes] {
            log.flush()?;
        }
        Ok(())
    }
}

impl Sink for JsonlSink {
    fn rewind(&mut self, step: usize) -> Result<Vec<(String, f64)>, DriverError> {
        let molecules = self.dir.trim_logs(step)?;
        let open = |name: &str| -> Result<BufWriter<std::fs::File>, DriverError> {
            let path = self.dir.file(name);
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&path)
                .map(BufWriter::new)
                .map_err(|e| DriverError::Sink(format!("opening {}: {e}", path.display())))
        };
        self.logs = Some([
            open(RunDir::METRICS)?,
            open(RunDir::SAMPLES)?,
            open(RunDir::MODES)?,
        ]);
        Ok(molecules)
    }

    fn record(&mut self, it: &Iteration) -> Result<(), DriverError> {
        self.write(it)
            .map_err(|e| DriverError::Sink(format!("{e:#}")))
    }
}

/// The TOML file's keys, then the flags', over the defaults (`TrainOverrides::build`).
fn configure(args: &Args) -> anyhow::Result<TrainConfig> {
    let file = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            TrainOverrides::from_toml(&text)
                .with_context(|| format!("parsing {}", path.display()))?
        }
        None => TrainOverrides::default(),
    };
    let flags = TrainOverrides {
        algo: args.algo,
        decoupled: args.decoupled.then_some(true),
        pipeline: (args.pipeline || args.pipeline_depth.is_some()).then_some(true),
        pipeline_depth: args.pipeline_depth.map(Some),
        alpha: args.alpha,
        steps: args.steps,
        max_oracle_calls: args.max_oracle_calls.map(Some),
        seed: args.seed,
        batch_size: args.batch_size,
        max_frags: args.max_frags,
        precision: args.precision,
        threads: Some(args.proxy.threads),
        objective: args.objective.config()?,
        ..TrainOverrides::default()
    };
    file.then(flags).build().context("invalid configuration")
}
