//! `fragflow bench dashboard`: the dashboard's load with many runs. A database of 50 runs (3 of
//! them 1500 steps × 64 molecules, 5 running, 20 queued: `storage::fixture`) is served on loopback
//! without proxy weights (so nothing trains), and the requests the page makes before its first
//! meaningful paint (the page, its one script and one style sheet, health, the run and study
//! lists, the comparison) are timed and weighed in the page's order on one connection, as the page's request
//! queue does; then what it loads after the paint (final table, modes, distributions). Last, where
//! chromedriver is installed, the page itself in headless Chromium: the time from navigation to the
//! first chart (the page's `first-chart` performance mark) and the bytes transferred before it, each
//! load in a fresh browser session (an empty cache). The browser test (tests/dashboard.rs) checks
//! the same page's behaviour; this is where its speed is measured.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use fragflow::reward::default_cache_path;
use fragflow::server::ServeConfig;
use fragflow::storage::{Database, Store};
use fragflow::test_support::browser::{find_chromedriver, Chromedriver};
use fragflow::test_support::fixture::{store_fixture, FixtureSpec};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Keep the fixture database here and reuse it on the next run (default: a temporary one).
    #[arg(long)]
    db: Option<PathBuf>,
    /// Times to repeat the page load after the first (the server's caches warm).
    #[arg(long, default_value_t = 3)]
    repeat: usize,
    /// chromedriver for the headless-Chromium figures (default: Debian's, where installed; without
    /// one those figures are skipped).
    #[arg(long)]
    chromedriver: Option<PathBuf>,
    /// Page loads in headless Chromium, each in a fresh browser session.
    #[arg(long, default_value_t = 5)]
    browser_loads: usize,
}

/// The requests before the first meaningful paint, in the page's order.
const FIRST_PAINT: [&str; 7] = [
    "/",
    "/assets/dashboard.css",
    "/assets/dashboard.js",
    "/api/health",
    "/api/runs?limit=1000",
    "/api/studies",
    "/api/compare?metrics=reward_median,modes,unique_molecules&threshold=0.875&smooth=10&x=trajectories&lines=false",
];
/// What the page loads after it (images aside).
const AFTER_PAINT: [&str; 3] = [
    "/api/compare/finals",
    "/api/compare/modes?threshold=0.875&limit=12",
    "/api/compare/distributions",
];

pub fn run(args: Args) -> anyhow::Result<()> {
    let temp = tempfile::tempdir()?;
    let db = args
        .db
        .clone()
        .unwrap_or_else(|| temp.path().join("fixture.sqlite"));
    let runtime = tokio::runtime::Runtime::new()?;
    let spec = FixtureSpec::dashboard();
    if !db.is_file() {
        let iterations =
            spec.long * spec.long_steps + (spec.runs - spec.long - spec.queued) * spec.short_steps;
        let bar = super::output::progress_bar(iterations as u64, "fixture iterations");
        let started = Instant::now();
        runtime.block_on(async {
            let store = Store::open_for_bulk_load(&db).await?;
            store_fixture(&store, &spec, || bar.inc(1)).await?;
            anyhow::Ok(())
        })?;
        bar.finish_and_clear();
        eprintln!(
            "fixture: {} runs, {iterations} iterations in {:.0} s ({})",
            spec.runs,
            started.elapsed().as_secs_f64(),
            db.display()
        );
    }
    let config = ServeConfig {
        addr: "127.0.0.1:0".parse()?,
        db: Database::Sqlite(db.clone()),
        data_dir: temp.path().join("data"),
        max_concurrent_runs: 1,
        max_concurrent_jobs: 1,
        max_queued_runs: 64,
        threads: 1,
        // Nothing trains; the comparison computes on the host.
        device: fragflow::device::DeviceChoice::Cpu.resolve()?,
        token: None,
        // No weights: the fixture's queued and running runs stay as they are.
        proxy: Err("bench dashboard serves a fixture; nothing trains".into()),
        proxy_cache: default_cache_path(),
        checkpoint_every: 10,
        max_body_bytes: 1 << 20,
        execute: true,
        lease: fragflow::server::DEFAULT_LEASE,
        input: fragflow::reward::InputBounds::SERVICE,
        allow_external: false,
    };
    let base = super::background_server::serve_in_background(&runtime, config)?;
    println!(
        "fragflow bench dashboard: {} runs ({} of {} steps × {} molecules, {} running, {} queued), loopback, one connection",
        spec.runs, spec.long, spec.long_steps, spec.batch, spec.running, spec.queued
    );
    let agent = ureq::AgentBuilder::new().max_idle_connections(1).build();
    let load = |paths: &[&str]| -> anyhow::Result<Vec<(String, usize, Duration)>> {
        paths
            .iter()
            .map(|path| {
                let start = Instant::now();
                let response = agent
                    .get(&format!("{base}{path}"))
                    .call()
                    .with_context(|| format!("GET {path}"))?;
                let mut body = Vec::new();
                std::io::Read::read_to_end(&mut response.into_reader(), &mut body)?;
                Ok((path.to_string(), body.len(), start.elapsed()))
            })
            .collect()
    };
    let print = |title: &str, rows: &[(String, usize, Duration)]| {
        println!("\n{title}");
        for (path, bytes, took) in rows {
            let short: String = path.chars().take(60).collect();
            println!(
                "  {short:<60} {:>9.1} kB {:>8.1} ms",
                *bytes as f64 / 1e3,
                took.as_secs_f64() * 1e3
            );
        }
        let bytes: usize = rows.iter().map(|r| r.1).sum();
        let took: Duration = rows.iter().map(|r| r.2).sum();
        println!(
            "  {:<60} {:>9.1} kB {:>8.1} ms",
            "total",
            bytes as f64 / 1e3,
            took.as_secs_f64() * 1e3
        );
        (bytes, took)
    };
    let (cold_bytes, cold) = print(
        "first meaningful paint, cold (the server's metrics cache empty):",
        &load(&FIRST_PAINT)?,
    );
    let mut warm = Vec::new();
    for _ in 0..args.repeat {
        warm.push(load(&FIRST_PAINT)?);
    }
    if let Some(last) = warm.last() {
        print("first meaningful paint, warm (a second visitor):", last);
    }
    print(
        "after the paint (final table, modes, distributions):",
        &load(&AFTER_PAINT)?,
    );
    print(
        "after the paint, again (summaries stored):",
        &load(&AFTER_PAINT)?,
    );
    println!(
        "\nfirst meaningful paint: {:.0} kB in {:.0} ms cold (targets: under 1000 kB, under 1000 ms)",
        cold_bytes as f64 / 1e3,
        cold.as_secs_f64() * 1e3
    );
    let chromedriver = args.chromedriver.clone().or_else(find_chromedriver);
    match chromedriver {
        Some(exe) => runtime.block_on(browser_paints(&exe, &base, args.browser_loads))?,
        None => println!(
            "\nheadless Chromium: skipped (no chromedriver; apt-get install chromium chromium-driver, or --chromedriver PATH)"
        ),
    }
    Ok(())
}

/// Loads the page `loads` times in headless Chromium, each in a new session, and prints the time
/// from navigation to the first chart and the bytes transferred before it (the page's document and
/// every resource that started before the mark), then their median.
async fn browser_paints(
    chromedriver: &std::path::Path,
    base: &str,
    loads: usize,
) -> anyhow::Result<()> {
    let driver = Chromedriver::start(chromedriver)?;
    {
        println!(
            "\nheadless Chromium (each load a fresh session; {}):",
            chromedriver.display()
        );
        let mut paints = Vec::with_capacity(loads);
        for load in 0..loads {
            let client = driver.session(Duration::from_secs(30)).await?;
            let paint = first_chart(&client, base).await;
            client.close().await?;
            let (ms, bytes) = paint?;
            println!(
                "  load {:>2}: first chart after {ms:>7.1} ms on {:>7.1} kB",
                load + 1,
                bytes / 1e3
            );
            paints.push((ms, bytes));
        }
        if !paints.is_empty() {
            let median = |mut v: Vec<f64>| {
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            };
            println!(
                "  median:  first chart after {:>7.1} ms on {:>7.1} kB",
                median(paints.iter().map(|p| p.0).collect()),
                median(paints.iter().map(|p| p.1).collect()) / 1e3
            );
        }
    }
    Ok(())
}

/// Navigates to the dashboard and waits for its `first-chart` mark; (ms after navigation, bytes).
async fn first_chart(client: &fantoccini::Client, base: &str) -> anyhow::Result<(f64, f64)> {
    client.goto(&format!("{base}/")).await?;
    let start = Instant::now();
    loop {
        let marked = client
            .execute(
                "return performance.getEntriesByName('first-chart').length == 1",
                vec![],
            )
            .await?;
        if marked.as_bool() == Some(true) {
            break;
        }
        anyhow::ensure!(
            start.elapsed() < Duration::from_secs(120),
            "the dashboard drew no chart within 120 s"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let paint = client
        .execute(
            "const t = performance.getEntriesByName('first-chart')[0].startTime; \
             const nav = performance.getEntriesByType('navigation')[0]; \
             const bytes = nav.transferSize + performance.getEntriesByType('resource') \
               .filter(e => e.startTime <= t).reduce((s, e) => s + e.transferSize, 0); \
             return [t, bytes]",
            vec![],
        )
        .await?;
    let number = |i: usize| paint[i].as_f64().context("the page's performance entries");
    Ok((number(0)?, number(1)?))
}
