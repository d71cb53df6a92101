//! A `fragflow serve` inside a benchmark's process, for the benchmarks that load the service.

use std::time::Duration;

/// Starts `fragflow serve` with `config` on `runtime` and returns its base URL once it listens.
pub fn serve_in_background(
    runtime: &tokio::runtime::Runtime,
    config: fragflow::server::ServeConfig,
) -> anyhow::Result<String> {
    use anyhow::Context;
    let (tx, rx) = std::sync::mpsc::channel();
    runtime.spawn(async move {
        if let Err(e) = fragflow::server::serve(config, move |addr| {
            let _ = tx.send(addr);
        })
        .await
        {
            eprintln!("server: {e:#}");
        }
    });
    let addr = rx
        .recv_timeout(Duration::from_secs(60))
        .context("the server did not start")?;
    Ok(format!("http://{addr}"))
}
