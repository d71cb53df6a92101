//! `fragflow bench oracle`: training with a slow external scorer. The scorer is a fake of fixed
//! latency per molecule, served on loopback by the benchmark itself (an `http` component at
//! `concurrency` requests of `max_batch` molecules); for each latency, iterations/s and the
//! scorer's utilisation (its busy request-seconds over the timed wall time × concurrency) in three
//! settings, each timed over the same number of iterations:
//!
//! * `sequential`: score, then learn (no overlap), the score cache cold;
//! * `overlap`: `pipeline`, the batches ahead (`--pipeline-depth`, by default the trainer's 2 with
//!   an external scorer) scored while the current one is learned, cache cold;
//! * `overlap, cached`: the same run again over the database cache the previous one filled (every
//!   molecule a cache hit: the scorer is not called).

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use axum::extract::State;
use axum::Json;
use fragflow::reward::{ComponentConfig, ComponentKind, ObjectiveConfig};
use fragflow::storage::{DatabaseScores, Store};
use fragflow::train::{pipeline_depth, TrainConfig, TrainOverrides, Trainer};
use serde_json::{json, Value};

use super::proxy::ProxyArgs;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Seconds per molecule of the fake scorer, one measurement each.
    #[arg(long, value_delimiter = ',', default_values_t = [0.01, 0.1, 1.0])]
    latencies: Vec<f64>,
    /// Requests in flight at once (the component's `concurrency`).
    #[arg(long, default_value_t = 16)]
    concurrency: usize,
    #[arg(long, default_value_t = 64)]
    batch_size: usize,
    /// Most fragments per molecule (shorter trajectories learn faster).
    #[arg(long, default_value_t = 9)]
    max_frags: usize,
    /// Timed iterations, after the untimed warm-up ones.
    #[arg(long, default_value_t = 6)]
    iterations: usize,
    #[arg(long, default_value_t = 2)]
    warmup: usize,
    /// Batches requested ahead of the learner in the overlapped settings (`pipeline_depth`; by
    /// default the trainer's own with an external scorer).
    #[arg(long)]
    pipeline_depth: Option<usize>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    proxy: ProxyArgs,
}

/// The fake scorer's state: its latency, and when each request it served began and ended.
struct Fake {
    latency: Duration,
    served: Mutex<Vec<(Instant, Instant)>>,
}

impl Fake {
    /// Request-seconds served within [from, to].
    fn busy(&self, from: Instant, to: Instant) -> f64 {
        let served = self.served.lock().unwrap_or_else(|e| e.into_inner());
        served
            .iter()
            .map(|&(a, b)| {
                let (a, b) = (a.max(from), b.min(to));
                b.saturating_duration_since(a).as_secs_f64()
            })
            .sum()
    }
}

/// One request: `latency` per molecule, then len(smiles) / 50 (at most 1) each.
async fn fake_score(State(fake): State<Arc<Fake>>, Json(request): Json<Value>) -> Json<Value> {
    let smiles = request["smiles"].as_array().cloned().unwrap_or_default();
    let began = Instant::now();
    tokio::time::sleep(fake.latency * smiles.len() as u32).await;
    fake.served
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .push((began, Instant::now()));
    let scores: Vec<f64> = smiles
        .iter()
        .map(|s| (s.as_str().unwrap_or("").len() as f64 / 50.0).min(1.0))
        .collect();
    Json(json!({"id": request["id"], "scores": scores}))
}

/// One timed setting's figures.
struct Figures {
    iterations_per_s: f64,
    utilisation: f64,
    fresh: usize,
    cached: usize,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    super::output::init_logging();
    anyhow::ensure!(args.iterations >= 1, "--iterations must be at least 1");
    anyhow::ensure!(
        args.latencies.iter().all(|l| *l >= 0.0 && l.is_finite()),
        "--latencies must be seconds, at least 0"
    );
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let cache_dir = tempfile::tempdir()?;
    let store = runtime
        .block_on(Store::open(&cache_dir.path().join("scores.sqlite")))
        .context("opening the benchmark's score cache")?;
    let max_batch = args.batch_size.div_ceil(args.concurrency.max(1));
    // Resolved once, as the trainer resolves it: the fake is an external scorer.
    let ahead = pipeline_depth(args.pipeline_depth, true);
    println!(
        "fragflow bench oracle: TB, batch {}, max_frags {}, {} thread(s); fake scorer on loopback, \
         concurrency {}, {} molecules per request; {} warm-up + {} timed iterations per setting; \
         overlap {} batch(es) ahead",
        args.batch_size,
        args.max_frags,
        args.proxy.threads,
        args.concurrency,
        max_batch,
        args.warmup,
        args.iterations,
        ahead
    );
    println!(
        "{:>10}  {:<16} {:>12} {:>12} {:>8} {:>8}",
        "s/molecule", "setting", "iterations/s", "utilisation", "fresh", "cached"
    );
    for &latency in &args.latencies {
        let fake = Arc::new(Fake {
            latency: Duration::from_secs_f64(latency),
            served: Mutex::new(Vec::new()),
        });
        let app = axum::Router::new()
            .route("/score", axum::routing::post(fake_score))
            .with_state(fake.clone());
        let listener = runtime.block_on(tokio::net::TcpListener::bind(SocketAddr::from((
            [127, 0, 0, 1],
            0,
        ))))?;
        let url = format!("http://{}/score", listener.local_addr()?);
        let server = runtime.spawn(async move { axum::serve(listener, app).await });
        let scores = DatabaseScores::new(store.clone(), runtime.handle().clone());
        for (setting, pipeline, shared) in [
            ("sequential", false, false),
            ("overlap", true, true),
            ("overlap, cached", true, true),
        ] {
            let config = config(&args, &url, latency, setting, pipeline, ahead)?;
            let figures = time(&args, config, &fake, shared.then(|| scores.clone()))?;
            println!(
                "{latency:>10}  {setting:<16} {:>12.3} {:>11.1}% {:>8} {:>8}",
                figures.iterations_per_s,
                100.0 * figures.utilisation,
                figures.fresh,
                figures.cached
            );
        }
        server.abort();
    }
    Ok(())
}

/// TB with one `http` component, the fake at `url`. Its `version` names the latency and, for the
/// sequential setting, the setting, so that only the cached setting finds verdicts in the store.
/// `ahead`: the batches the pipeline keeps requested ahead (the run has as many steps to spare).
fn config(
    args: &Args,
    url: &str,
    latency: f64,
    setting: &str,
    pipeline: bool,
    ahead: usize,
) -> anyhow::Result<TrainConfig> {
    let version = match setting {
        "sequential" => format!("{latency} sequential"),
        _ => format!("{latency} overlap"),
    };
    let component = ComponentConfig {
        name: "fake".into(),
        kind: ComponentKind::Http,
        url: Some(url.to_owned()),
        concurrency: Some(args.concurrency),
        max_batch: Some(args.batch_size.div_ceil(args.concurrency.max(1))),
        timeout_s: Some(600.0),
        version: Some(version),
        ..ObjectiveConfig::seh().components[0].clone()
    };
    TrainOverrides {
        batch_size: Some(args.batch_size),
        max_frags: Some(args.max_frags),
        seed: Some(args.seed),
        threads: Some(args.proxy.threads),
        pipeline: Some(pipeline),
        pipeline_depth: pipeline.then_some(args.pipeline_depth),
        // As many steps beyond the timed ones as the pipeline keeps ahead, so that it keeps its
        // batches ahead to the end.
        steps: Some(args.warmup + args.iterations + ahead),
        objective: Some(ObjectiveConfig {
            components: vec![component],
            ..ObjectiveConfig::seh()
        }),
        ..TrainOverrides::default()
    }
    .build()
    .context("the benchmark's configuration")
}

/// Warm-up, then the timed iterations: their rate, the scorer's utilisation over them, and the
/// verdicts had fresh and from the cache.
fn time(
    args: &Args,
    config: TrainConfig,
    fake: &Fake,
    scores: Option<Arc<DatabaseScores>>,
) -> anyhow::Result<Figures> {
    let proxy = args.proxy.load()?;
    let device = proxy.device();
    let mut trainer = Trainer::new(config, proxy, device)?;
    if let Some(scores) = scores {
        trainer.set_score_store(scores);
    }
    for _ in 0..args.warmup {
        trainer.iterate()?;
    }
    let start = Instant::now();
    let (mut fresh, mut cached) = (0, 0);
    for _ in 0..args.iterations {
        let m = trainer.iterate()?.metrics;
        fresh += m.oracle_fresh.unwrap_or(0);
        cached += m.oracle_cached.unwrap_or(0);
    }
    let end = Instant::now();
    let wall = (end - start).as_secs_f64();
    let busy = fake.busy(start, end);
    Ok(Figures {
        iterations_per_s: args.iterations as f64 / wall,
        utilisation: busy / (wall * args.concurrency as f64),
        fresh,
        cached,
    })
}
