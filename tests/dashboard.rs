//! The dashboard in Debian's headless Chromium (through chromedriver): launch a run from the form, see
//! the chart draw and a molecule depiction load, score markup that must stay text, and the banner
//! and upload of a server without proxy weights; screenshots under target/test-output/.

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

/// A headless Chromium session through chromedriver on `port`.
async fn browser(port: u16) -> fantoccini::Client {
    // Two TLS back ends are compiled in (ureq's and fantoccini's); chromedriver is plain HTTP anyway.
    let _ = rustls::crypto::aws_lc_rs::default_provider().install_default();
    let caps: serde_json::Map<String, serde_json::Value> = serde_json::from_value(serde_json::json!({
        "goog:chromeOptions": {
            "args": ["--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1200,1400",
                "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"],
            "binary": "/usr/bin/chromium"
        }
    }))
    .unwrap();
    let start = Instant::now();
    loop {
        match ClientBuilder::rustls()
            .unwrap()
            .capabilities(caps.clone())
            .connect(&format!("http://127.0.0.1:{port}"))
            .await
        {
            Ok(c) => return c,
            Err(e) if start.elapsed() < Duration::from_secs(20) => {
                let _ = e;
                tokio::time::sleep(Duration::from_millis(300)).await;
            }
            Err(e) => panic!("chromedriver: {e}"),
        }
    }
}

/// Waits until `script` returns true in the page.
async fn wait(client: &fantoccini::Client, script: &str) {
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

async fn fill(client: &fantoccini::Client, css: &str, value: &str) {
    let field = client.find(Locator::Css(css)).await.unwrap();
    field.clear().await.unwrap();
    field.send_keys(value).await.unwrap();
}

async fn click(client: &fantoccini::Client, css: &str) {
    client
        .find(Locator::Css(css))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
}

async fn screenshot(client: &fantoccini::Client, name: &str) {
    client
        .execute("window.scrollTo(0, 0)", vec![])
        .await
        .unwrap();
    let png = client.screenshot().await.unwrap();
    let out = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("../test-output");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join(name), &png).unwrap();
    assert!(png.len() > 10_000, "a real screenshot");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn launching_a_run_from_the_dashboard_draws_its_chart_and_molecules() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let Some((mut driver, port)) = chromedriver() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = common::Server::start(dir.path(), &proxy, &[]);
    let client = browser(port).await;
    client.goto(&server.url("/")).await.unwrap();
    fill(&client, "#launch [name=steps]", "6").await;
    fill(&client, "#launch [name=batch_size]", "8").await;
    fill(&client, "#launch [name=name]", "<i>mine</i>").await;
    // A number field that is not a number is refused on the page, not sent as 0 or null.
    fill(&client, "#launch [name=alpha]", "1e").await;
    click(&client, "#launch button").await;
    wait(
        &client,
        "return document.getElementById('launch-msg').textContent.includes('alpha must be a number')",
    )
    .await;
    // An empty α is the objective's default (decoupled PCL: 10); the mode threshold is as typed.
    fill(&client, "#launch [name=alpha]", "").await;
    fill(&client, "#launch [name=mode_threshold]", "0.5").await;
    click(&client, "#launch button").await;
    // The launch message, then a drawn line with several points, then a loaded depiction.
    wait(
        &client,
        "return document.getElementById('launch-msg').textContent.includes('launched')",
    )
    .await;
    wait(&client, "const p = document.querySelector('#chart-reward polyline'); return !!p && p.getAttribute('points').split(' ').length >= 3").await;
    // The third chart follows the chosen metric: the mechanism's ln |A(s)| by default, then entropy.
    wait(&client, "const p = document.querySelector('#chart-metric polyline'); return !!p && p.getAttribute('points').split(' ').length >= 3").await;
    client
        .execute(
            "const s = document.getElementById('metric'); s.value = 'entropy_ratio'; s.dispatchEvent(new Event('change')); return true",
            vec![],
        )
        .await
        .unwrap();
    wait(&client, "const p = document.querySelector('#chart-metric polyline'); return document.getElementById('metric').selectedOptions[0].textContent == 'entropy / ln |A(s)|' && !!p && p.getAttribute('points').split(' ').length >= 3").await;
    wait(&client, "return [...document.querySelectorAll('#modes img')].some(i => i.complete && i.naturalWidth > 0)").await;
    wait(&client, "return [...document.querySelectorAll('#runs .status')].some(td => td.textContent == 'finished')").await;
    wait(&client, "const rows = document.querySelectorAll('#runs tbody tr'); return rows.length == 1 && rows[0].textContent.includes('pcl decoupled α=10')").await;
    let run: serde_json::Value = reqwest::get(server.url("/api/runs/1"))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(run["config"]["mode_threshold"], 0.5, "{run}");
    // The run's name is shown as typed, not as markup.
    wait(&client, "return [...document.querySelectorAll('#runs td')].some(td => td.textContent == '<i>mine</i>') && !document.querySelector('#runs i')").await;

    // A score job whose input is markup with a script: shown as text, and the script never runs.
    let payload = r#"<img src=x onerror="document.title='XSS-fired'">"#;
    let title = client.title().await.unwrap();
    fill(&client, "#job textarea", payload).await;
    click(&client, "#job button").await;
    wait(
        &client,
        "return document.querySelectorAll('#job-results tr.result').length == 1",
    )
    .await;
    let shown = client
        .execute(
            "return document.querySelector('#job-results td.input').textContent",
            vec![],
        )
        .await
        .unwrap();
    assert_eq!(shown.as_str(), Some(payload));
    let injected = client
        .execute(
            "return document.querySelectorAll('#job-results img').length",
            vec![],
        )
        .await
        .unwrap();
    assert_eq!(injected.as_u64(), Some(0), "the payload became an element");
    // Give an injected handler every chance to fire.
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert_eq!(
        client.title().await.unwrap(),
        title,
        "the payload's script ran"
    );
    assert_eq!(title, "fragflow");
    screenshot(&client, "dashboard.png").await;

    // The API reference renders each operation's parameters and bodies from the OpenAPI document.
    client.goto(&server.url("/api/docs")).await.unwrap();
    wait(
        &client,
        "return document.querySelectorAll('section h2').length >= 20",
    )
    .await;
    let runs_post = client
        .execute(
            "return [...document.querySelectorAll('section')].find(s => s.querySelector('h2').textContent == 'POST /api/runs').textContent",
            vec![],
        )
        .await
        .unwrap();
    let text = runs_post.as_str().unwrap();
    assert!(
        text.contains("Request body") && text.contains("mode_threshold") && text.contains("503"),
        "{text}"
    );
    client.close().await.unwrap();
    let _ = driver.kill();
}

/// Without weights the dashboard says so and how to fix it; uploading the file from the page
/// installs it, and a run launches without a restart.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_weights_the_dashboard_shows_a_banner_and_takes_an_upload() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let Some((mut driver, port)) = chromedriver() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let mut command = common::Server::command(dir.path(), "127.0.0.1:0");
    command.env("XDG_CACHE_HOME", dir.path().join("cache")).env(
        "FRAGFLOW_PROXY_URL",
        "http://127.0.0.1:1/best_params.pkl.gz",
    );
    let server = common::Server::spawn(command);
    let client = browser(port).await;
    client.goto(&server.url("/")).await.unwrap();
    wait(
        &client,
        "return !document.getElementById('proxy-banner').hidden",
    )
    .await;
    let banner = client
        .find(Locator::Css("#proxy-banner"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(
        banner.contains("missing") && banner.contains("fragflow proxy install"),
        "{banner}"
    );
    screenshot(&client, "dashboard-no-weights.png").await;
    let file = proxy
        .join("bengio2021flow_proxy.pkl.gz")
        .canonicalize()
        .unwrap();
    client
        .find(Locator::Css("#proxy-file"))
        .await
        .unwrap()
        .send_keys(file.to_str().unwrap())
        .await
        .unwrap();
    click(&client, "#proxy-upload").await;
    wait(
        &client,
        "return document.getElementById('proxy-msg').textContent == 'installed'",
    )
    .await;
    wait(
        &client,
        "return document.getElementById('proxy-banner').hidden",
    )
    .await;
    fill(&client, "#launch [name=steps]", "2").await;
    fill(&client, "#launch [name=batch_size]", "4").await;
    click(&client, "#launch button").await;
    wait(
        &client,
        "return document.getElementById('launch-msg').textContent.includes('launched')",
    )
    .await;
    wait(&client, "return [...document.querySelectorAll('#runs .status')].some(td => td.textContent == 'finished')").await;
    client.close().await.unwrap();
    let _ = driver.kill();
}
