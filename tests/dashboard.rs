//! The dashboard in Debian's headless Chromium (through chromedriver): launch a run from the form, see
//! the chart draw and a molecule depiction load, and save a screenshot under
//! target/test-output/dashboard.png.

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use fantoccini::{ClientBuilder, Locator};

/// chromedriver on a free port, or None (loudly) outside CI when it is not installed.
fn chromedriver() -> Option<(std::process::Child, u16)> {
    let exe = ["/usr/bin/chromedriver", "/usr/lib/chromium/chromedriver"]
        .into_iter()
        .find(|p| std::path::Path::new(p).is_file());
    let Some(exe) = exe else {
        assert!(
            std::env::var_os("CI").is_none(),
            "chromedriver is missing; scripts/bootstrap.sh installs Debian's chromium-driver"
        );
        eprintln!(
            "\n!!!!!!!! SKIPPED: no chromedriver (apt-get install chromium-driver) !!!!!!!!\n"
        );
        return None;
    };
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let child = Command::new(exe)
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    Some((child, port))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn launching_a_run_from_the_dashboard_draws_its_chart_and_molecules() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let Some((mut driver, port)) = chromedriver() else {
        return;
    };
    // Two TLS back ends are compiled in (ureq's and fantoccini's); chromedriver is plain HTTP anyway.
    let _ = rustls::crypto::aws_lc_rs::default_provider().install_default();
    let dir = tempfile::tempdir().unwrap();
    let server = common::Server::start(dir.path(), &proxy, &[]);
    let caps: serde_json::Map<String, serde_json::Value> = serde_json::from_value(serde_json::json!({
        "goog:chromeOptions": {
            "args": ["--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1200,1400"],
            "binary": "/usr/bin/chromium"
        }
    }))
    .unwrap();
    let start = Instant::now();
    let client = loop {
        match ClientBuilder::rustls()
            .unwrap()
            .capabilities(caps.clone())
            .connect(&format!("http://127.0.0.1:{port}"))
            .await
        {
            Ok(c) => break c,
            Err(e) if start.elapsed() < Duration::from_secs(20) => {
                let _ = e;
                tokio::time::sleep(Duration::from_millis(300)).await;
            }
            Err(e) => panic!("chromedriver: {e}"),
        }
    };
    client.goto(&server.url("/")).await.unwrap();
    for (name, value) in [("steps", "6"), ("batch_size", "8")] {
        let field = client
            .find(Locator::Css(&format!("#launch [name={name}]")))
            .await
            .unwrap();
        field.clear().await.unwrap();
        field.send_keys(value).await.unwrap();
    }
    client
        .find(Locator::Css("#launch button"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    // The launch message, then a drawn line with several points, then a loaded depiction.
    let wait = |script: &'static str| {
        let client = client.clone();
        async move {
            let start = Instant::now();
            loop {
                let v = client.execute(script, vec![]).await.unwrap();
                if v.as_bool() == Some(true) {
                    return;
                }
                assert!(
                    start.elapsed() < Duration::from_secs(120),
                    "timed out: {script}"
                );
                tokio::time::sleep(Duration::from_millis(300)).await;
            }
        }
    };
    wait("return document.getElementById('launch-msg').textContent.includes('launched')").await;
    wait("const p = document.querySelector('#chart-reward polyline'); return !!p && p.getAttribute('points').split(' ').length >= 3").await;
    wait("return [...document.querySelectorAll('#modes img')].some(i => i.complete && i.naturalWidth > 0)").await;
    wait("return [...document.querySelectorAll('#runs .status')].some(td => td.textContent == 'finished')").await;
    client
        .execute("window.scrollTo(0, 0)", vec![])
        .await
        .unwrap();
    let png = client.screenshot().await.unwrap();
    let out = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("../test-output");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("dashboard.png"), &png).unwrap();
    assert!(png.len() > 10_000, "a real screenshot");
    client.close().await.unwrap();
    let _ = driver.kill();
}
