//! `fragflow bench fleet`: what scaling out costs and gives. The database write of one training
//! iteration (metrics, a batch of molecules, modes and their events, one transaction) on SQLite
//! and on PostgreSQL, both durable (SQLite synchronous=FULL, PostgreSQL fsync on); and training
//! iterations per second with 1 and 2 `fragflow worker` processes on one PostgreSQL database, with
//! the scaling efficiency. PostgreSQL is a throwaway server in a temporary directory.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use fragflow::storage::{Database, RunStatus, Store};
use fragflow::test_support::fixture::{store_fixture, FixtureSpec};
use fragflow::test_support::temp_postgres::TempPostgres;
use fragflow::train::TrainConfig;

use super::proxy::ProxyArgs;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Iterations written per engine for the write time.
    #[arg(long, default_value_t = 200)]
    write_iterations: usize,
    /// Molecules per written iteration.
    #[arg(long, default_value_t = 64)]
    write_batch: usize,
    /// Training runs of the throughput measurement (each worker executes one at a time).
    #[arg(long, default_value_t = 4)]
    runs: usize,
    /// Steps of each run.
    #[arg(long, default_value_t = 25)]
    steps: usize,
    /// Trajectories per step.
    #[arg(long, default_value_t = 16)]
    batch_size: usize,
    #[command(flatten)]
    proxy: ProxyArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.write_iterations >= 2 && args.runs >= 1 && args.steps >= 1 && args.batch_size >= 1,
        "--write-iterations must be at least 2, and --runs, --steps and --batch-size at least 1"
    );
    let weights = args.proxy.weights()?;
    let runtime = tokio::runtime::Runtime::new()?;
    let postgres = TempPostgres::start(true).context("starting a throwaway PostgreSQL")?;
    let temp = tempfile::tempdir()?;
    println!(
        "fragflow bench fleet: {} cores; a throwaway PostgreSQL on 127.0.0.1; write: {} \
         iterations of {} molecules; train: {} runs × {} steps × {} trajectories",
        std::thread::available_parallelism().map_or(1, |n| n.get()),
        args.write_iterations,
        args.write_batch,
        args.runs,
        args.steps,
        args.batch_size
    );

    println!("\nper-iteration database write (one transaction: metrics, molecules, modes, events)");
    let sqlite = runtime.block_on(write_times(
        &Database::Sqlite(temp.path().join("write.sqlite")),
        &args,
    ))?;
    let pg_url = postgres.create_database("write")?;
    let pg = runtime.block_on(write_times(&Database::Postgres(pg_url), &args))?;
    for (name, t) in [
        ("SQLite (synchronous=FULL)", &sqlite),
        ("PostgreSQL (fsync on)", &pg),
    ] {
        println!(
            "  {name:28} mean {:6.2} ms   p50 {:6.2} ms   p95 {:6.2} ms",
            t.mean, t.p50, t.p95
        );
    }
    println!(
        "  PostgreSQL / SQLite (mean): {:.2}x",
        pg.mean / sqlite.mean
    );

    println!("\ntraining iterations per second with N workers (one run at a time each, 1 thread)");
    let mut rates = Vec::new();
    for workers in [1, 2] {
        let url = postgres.create_database(&format!("fleet{workers}"))?;
        let rate = runtime.block_on(fleet_rate(&url, workers, &weights, temp.path(), &args))?;
        println!("  {workers} worker(s): {rate:6.2} iterations/s");
        rates.push(rate);
    }
    let efficiency = rates[1] / (2.0 * rates[0]);
    println!(
        "  speed-up with 2 workers: {:.2}x (scaling efficiency {:.0}%)",
        rates[1] / rates[0],
        100.0 * efficiency
    );
    Ok(())
}

struct WriteTimes {
    mean: f64,
    p50: f64,
    p95: f64,
}

/// Milliseconds per iteration written by the fixture (random molecules, as a run's would be).
async fn write_times(database: &Database, args: &Args) -> anyhow::Result<WriteTimes> {
    let store = Store::connect(database)
        .await
        .with_context(|| format!("opening {database}"))?;
    let spec = FixtureSpec {
        runs: 1,
        long: 1,
        long_steps: args.write_iterations,
        short_steps: 1,
        batch: args.write_batch,
        running: 0,
        queued: 0,
    };
    let mut times = Vec::with_capacity(args.write_iterations);
    let mut last = Instant::now();
    store_fixture(&store, &spec, || {
        times.push(last.elapsed().as_secs_f64() * 1e3);
        last = Instant::now();
    })
    .await?;
    // The first one also created the run.
    times.remove(0);
    times.sort_by(f64::total_cmp);
    let at = |q: f64| times[((times.len() - 1) as f64 * q).round() as usize];
    Ok(WriteTimes {
        mean: times.iter().sum::<f64>() / times.len() as f64,
        p50: at(0.5),
        p95: at(0.95),
    })
}

/// Iterations per second of `workers` worker processes executing the runs, from their start to
/// the last run's end.
async fn fleet_rate(
    url: &str,
    workers: usize,
    weights: &Path,
    temp: &Path,
    args: &Args,
) -> anyhow::Result<f64> {
    let store = Store::connect(&Database::Postgres(url.to_owned())).await?;
    let data = temp.join(format!("data{workers}"));
    let mut ids = Vec::new();
    for seed in 0..args.runs {
        let config = TrainConfig {
            steps: args.steps,
            batch_size: args.batch_size,
            seed: seed as u64,
            threads: 1,
            ..TrainConfig::default()
        };
        let runs_dir = data.join("runs");
        let run = store
            .create_run(None, &[], &config, args.steps as i64, |id| {
                runs_dir.join(id.to_string()).display().to_string()
            })
            .await?;
        ids.push(run.id);
    }
    let total = (args.runs * args.steps) as u64;
    let bar = super::output::progress_bar(total, "iterations");
    let started = Instant::now();
    let mut children: Vec<Child> = (0..workers)
        .map(|_| spawn_worker(url, &data, weights))
        .collect::<anyhow::Result<_>>()?;
    let outcome = async {
        loop {
            let mut done = 0u64;
            let mut finished = 0;
            for &id in &ids {
                let run = store.run(id).await?.context("a benchmark run vanished")?;
                anyhow::ensure!(
                    run.status != RunStatus::Failed,
                    "run {id} failed: {}",
                    run.error.unwrap_or_default()
                );
                done += run.step as u64;
                finished += usize::from(run.status == RunStatus::Finished);
            }
            bar.set_position(done);
            if finished == ids.len() {
                return Ok(started.elapsed());
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
    .await;
    bar.finish_and_clear();
    for child in &mut children {
        let _ = child.kill();
        let _ = child.wait();
    }
    Ok(total as f64 / outcome?.as_secs_f64())
}

fn spawn_worker(url: &str, data: &Path, weights: &Path) -> anyhow::Result<Child> {
    Command::new(std::env::current_exe()?)
        .args(["worker", "--threads", "1", "--checkpoint-every", "10"])
        .args(["--db", url])
        .arg("--data-dir")
        .arg(data)
        .arg("--proxy")
        .arg(weights)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .context("starting a worker")
}
