//! `fragflow bench serve`: the service under load on loopback. One run streams while `--clients` SSE
//! clients follow it and `--rate` requests/s of `GET /api/runs/{id}/molecules` go on for `--seconds`;
//! prints the latency percentiles and how many stream clients were dropped.

use std::io::{BufRead, BufReader};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use fragflow::reward::default_cache_path;
use fragflow::server::ServeConfig;
use fragflow::storage::Database;

use super::proxy::ProxyArgs;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[arg(long, default_value_t = 200)]
    clients: usize,
    /// Molecule-list requests per second.
    #[arg(long, default_value_t = 50)]
    rate: u32,
    #[arg(long, default_value_t = 60)]
    seconds: u64,
    #[command(flatten)]
    proxy: ProxyArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let config = ServeConfig {
        addr: "127.0.0.1:0".parse()?,
        db: Database::Sqlite(dir.path().join("db.sqlite")),
        data_dir: dir.path().join("data"),
        max_concurrent_runs: 1,
        max_concurrent_jobs: 1,
        max_queued_runs: 4,
        threads: 1,
        device: args.proxy.device()?,
        token: None,
        proxy: Ok(args.proxy.weights()?),
        proxy_cache: default_cache_path(),
        checkpoint_every: 10,
        max_body_bytes: 1 << 20,
        execute: true,
        lease: fragflow::server::DEFAULT_LEASE,
        input: fragflow::reward::InputBounds::SERVICE,
        allow_external: false,
    };
    let runtime = tokio::runtime::Runtime::new()?;
    let base = super::background_server::serve_in_background(&runtime, config)?;
    let body = serde_json::json!({"algo": "pcl", "decoupled": true, "alpha": 1.0, "steps": 100000, "batch_size": 16, "max_frags": 5});
    let run: serde_json::Value = serde_json::from_str(
        &ureq::post(&format!("{base}/api/runs"))
            .set("Content-Type", "application/json")
            .send_string(&body.to_string())?
            .into_string()?,
    )?;
    let id = run["id"].as_i64().context("no run id")?;
    println!(
        "fragflow bench serve: run {id} streaming, {} SSE clients, {} molecule requests/s, {} s, loopback",
        args.clients, args.rate, args.seconds
    );

    let streams = Streams::follow(&format!("{base}/api/runs/{id}/events"), args.clients);
    let (mut lat, errors) = request_molecules(
        &format!("{base}/api/runs/{id}/molecules?order=reward&limit=100"),
        args.rate,
        Duration::from_secs(args.seconds),
    );
    let dropped = streams.dropped.load(Ordering::SeqCst);
    let still_connected = args.clients - dropped;
    streams.stop.store(true, Ordering::SeqCst);
    lat.sort();
    let pct = |p: f64| {
        lat.get(((lat.len() as f64 * p) as usize).min(lat.len().saturating_sub(1)))
            .map_or(f64::NAN, |d| d.as_secs_f64() * 1e3)
    };
    let step: serde_json::Value = serde_json::from_str(
        &ureq::get(&format!("{base}/api/runs/{id}"))
            .call()?
            .into_string()?,
    )?;
    println!(
        "molecule requests: {} answered, {} failed; latency p50 {:.1} ms, p90 {:.1} ms, p99 {:.1} ms, max {:.1} ms",
        lat.len(),
        errors,
        pct(0.5),
        pct(0.9),
        pct(0.99),
        lat.last().map_or(f64::NAN, |d| d.as_secs_f64() * 1e3)
    );
    println!(
        "SSE clients: {still_connected} of {} connected to the end, {} dropped; {} events delivered; the run reached step {}",
        args.clients,
        dropped,
        streams.events.load(Ordering::Relaxed),
        step["step"]
    );
    stop_run(&base, id)?;
    // The stream clients end with their streams (after the final status).
    for c in streams.clients {
        let _ = c.join();
    }
    runtime.shutdown_background();
    Ok(())
}

/// SSE clients following one run's events, each on its own thread: how many events they got and
/// how many lost their stream before `stop`.
struct Streams {
    stop: Arc<AtomicBool>,
    dropped: Arc<AtomicUsize>,
    events: Arc<AtomicUsize>,
    clients: Vec<std::thread::JoinHandle<()>>,
}

impl Streams {
    fn follow(url: &str, count: usize) -> Streams {
        let stop = Arc::new(AtomicBool::new(false));
        let dropped = Arc::new(AtomicUsize::new(0));
        let events = Arc::new(AtomicUsize::new(0));
        let clients = (0..count)
            .map(|_| {
                let (url, stop, dropped, events) = (
                    url.to_owned(),
                    stop.clone(),
                    dropped.clone(),
                    events.clone(),
                );
                std::thread::spawn(move || {
                    let Ok(resp) = ureq::get(&url).timeout(Duration::from_secs(3600)).call() else {
                        dropped.fetch_add(1, Ordering::SeqCst);
                        return;
                    };
                    let mut lines = BufReader::new(resp.into_reader()).lines();
                    while !stop.load(Ordering::SeqCst) {
                        match lines.next() {
                            Some(Ok(line)) => {
                                if line.starts_with("id:") {
                                    events.fetch_add(1, Ordering::Relaxed);
                                }
                            }
                            _ => {
                                if !stop.load(Ordering::SeqCst) {
                                    dropped.fetch_add(1, Ordering::SeqCst);
                                }
                                return;
                            }
                        }
                    }
                })
            })
            .collect();
        Streams {
            stop,
            dropped,
            events,
            clients,
        }
    }
}

/// GETs `url` `rate` times a second for `duration`, open loop (each request on its own thread, so
/// a slow answer does not delay the next); the answered requests' latencies and the failures.
fn request_molecules(url: &str, rate: u32, duration: Duration) -> (Vec<Duration>, usize) {
    let latencies = Arc::new(Mutex::new(Vec::new()));
    let errors = Arc::new(AtomicUsize::new(0));
    let start = Instant::now();
    let period = Duration::from_secs_f64(1.0 / f64::from(rate.max(1)));
    let mut requesters = Vec::new();
    let mut k = 0u32;
    while start.elapsed() < duration {
        let due = start + period * k;
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let (url, latencies, errors) = (url.to_owned(), latencies.clone(), errors.clone());
        requesters.push(std::thread::spawn(move || {
            let t = Instant::now();
            let answered = ureq::get(&url)
                .call()
                .ok()
                .and_then(|r| r.into_string().ok())
                .is_some();
            if answered {
                latencies.lock().expect("not poisoned").push(t.elapsed());
            } else {
                errors.fetch_add(1, Ordering::SeqCst);
            }
        }));
        k += 1;
    }
    for r in requesters {
        let _ = r.join();
    }
    let answered = latencies.lock().expect("not poisoned").clone();
    (answered, errors.load(Ordering::SeqCst))
}

/// Stops the run and waits (up to two minutes) for its thread to checkpoint and leave, before the
/// runtime goes.
fn stop_run(base: &str, id: i64) -> anyhow::Result<()> {
    let _ = ureq::post(&format!("{base}/api/runs/{id}/stop")).call();
    let wait = Instant::now();
    while wait.elapsed() < Duration::from_secs(120) {
        let run: serde_json::Value = serde_json::from_str(
            &ureq::get(&format!("{base}/api/runs/{id}"))
                .call()?
                .into_string()?,
        )?;
        if run["status"] == "stopped" {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    Ok(())
}
