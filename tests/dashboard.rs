//! The dashboard in Debian's headless Chromium (through chromedriver): launch a run from the form, see
//! the chart draw and a molecule depiction load, score markup that must stay text, and the banner
//! and upload of a server without proxy weights; compare two methods over several seeds (bands,
//! the modes threshold, the galleries, a molecule's detail); and 50 stored runs load fast on at
//! most two connections, complete, on what is sent before the first chart. Screenshots under
//! target/test-output/. How fast the page draws is measured by `fragflow bench dashboard`, not here.

mod common;

use std::time::{Duration, Instant};

use fantoccini::Locator;
use fragflow::test_support::browser::{find_chromedriver, Chromedriver};

/// chromedriver on a free port, or None (loudly) outside CI when it is not installed.
fn chromedriver() -> Option<Chromedriver> {
    let Some(exe) = find_chromedriver() else {
        assert!(
            std::env::var_os("CI").is_none(),
            "chromedriver is missing; scripts/bootstrap.sh installs Debian's chromium-driver"
        );
        eprintln!(
            "\n!!!!!!!! SKIPPED: no chromedriver (apt-get install chromium-driver) !!!!!!!!\n"
        );
        return None;
    };
    Some(Chromedriver::start(&exe).unwrap())
}

/// A headless Chromium session through `driver`.
async fn browser(driver: &Chromedriver) -> fantoccini::Client {
    driver
        .session(Duration::from_secs(120))
        .await
        .unwrap_or_else(|e| panic!("hang guard: {e}"))
}

/// Waits until `js` returns true in the page (the bound is a hang guard, not a speed check).
async fn wait(client: &fantoccini::Client, js: &str) {
    let start = Instant::now();
    loop {
        if script(client, js).await.as_bool() == Some(true) {
            return;
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "hang guard: still false after 120 s: {js}"
        );
        tokio::time::sleep(Duration::from_millis(300)).await;
    }
}

/// Runs `js` in the page (what a click cannot do reliably: setting a select or a textarea,
/// sending events); its result.
async fn script(client: &fantoccini::Client, js: &str) -> serde_json::Value {
    client.execute(js, vec![]).await.unwrap()
}

/// Chooses `value` in the select `#id` and tells the page, as a user's choice would.
async fn choose(client: &fantoccini::Client, id: &str, value: &str) {
    script(
        client,
        &format!(
            "const s = document.getElementById('{id}'); s.value = '{value}'; \
             s.dispatchEvent(new Event('change')); return true"
        ),
    )
    .await;
}

async fn fill(client: &fantoccini::Client, css: &str, value: &str) {
    let field = client.find(Locator::Css(css)).await.unwrap();
    field.clear().await.unwrap();
    field.send_keys(value).await.unwrap();
}

/// Clicks the element `css` selects. The dashboard redraws parts of itself as data arrives, so an
/// element found may be replaced before the click lands (a stale reference): then it is found again.
async fn click(client: &fantoccini::Client, css: &str) {
    for _ in 0..10 {
        let found = client.find(Locator::Css(css)).await.unwrap();
        match found.click().await {
            Ok(()) => return,
            Err(e) if e.is_stale_element_reference() => {
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            Err(e) => panic!("clicking {css}: {e}"),
        }
    }
    panic!("{css} was replaced ten times in a row before a click could land");
}

/// The browser console's errors so far (chromedriver's log endpoint, which fantoccini lacks).
async fn console_errors(client: &fantoccini::Client, port: u16) -> Vec<String> {
    let session = client.session_id().await.unwrap().unwrap();
    let log: serde_json::Value = reqwest::Client::new()
        .post(format!("http://127.0.0.1:{port}/session/{session}/se/log"))
        .json(&serde_json::json!({"type": "browser"}))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    log["value"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["level"] == "SEVERE")
        .map(|e| e["message"].to_string())
        .collect()
}

async fn screenshot(client: &fantoccini::Client, name: &str) {
    screenshot_at(client, name, "document.body").await;
}

/// A screenshot of the window scrolled to the element `js` evaluates to.
async fn screenshot_at(client: &fantoccini::Client, name: &str, js: &str) {
    script(client, &format!("{js}.scrollIntoView()")).await;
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
    let Some(driver) = chromedriver() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = common::Server::start(dir.path(), &proxy, &[]);
    let client = browser(&driver).await;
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
    fill(&client, "#launch [name=mode_threshold]", "0.1").await;
    script(
        &client,
        "document.querySelector('#launch [name=precision]').value = 'bf16'; return true",
    )
    .await;
    click(&client, "#launch button").await;
    // The launch message, then the run's curve (one group: one band) on each chart.
    wait(
        &client,
        "return document.getElementById('launch-msg').textContent.includes('launched')",
    )
    .await;
    wait(&client, "return ['chart-0', 'chart-1', 'chart-2'].every(id => document.getElementById(id).dataset.bands == '1')").await;
    // The third chart follows the chosen metric.
    choose(&client, "metric", "entropy_ratio").await;
    wait(&client, "return document.getElementById('metric').selectedOptions[0].textContent == 'entropy / ln |A(s)|' && document.querySelector('#chart-2 .chart-title').textContent == 'entropy / ln |A(s)|' && document.getElementById('chart-2').dataset.bands == '1'").await;
    // At the run's own threshold its modes are depicted.
    wait(
        &client,
        "return [...document.getElementById('threshold').options].some(o => o.value == '0.1')",
    )
    .await;
    choose(&client, "threshold", "0.1").await;
    wait(&client, "return [...document.querySelectorAll('#gallery img')].some(i => i.complete && i.naturalWidth > 0)").await;
    wait(&client, "return [...document.querySelectorAll('#runs .status')].some(td => td.textContent == 'finished')").await;
    wait(&client, "const rows = document.querySelectorAll('#runs tbody tr'); return rows.length == 1 && rows[0].textContent.includes('pcl decoupled α=10')").await;
    let run: serde_json::Value = reqwest::get(server.url("/api/runs/1"))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(run["config"]["mode_threshold"], 0.1, "{run}");
    assert_eq!(run["config"]["precision"], "bf16", "{run}");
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
    let shown = script(
        &client,
        "return document.querySelector('#job-results td.input').textContent",
    )
    .await;
    assert_eq!(shown.as_str(), Some(payload));
    let injected = script(
        &client,
        "return document.querySelectorAll('#job-results img').length",
    )
    .await;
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
    let runs_post = script(&client, "return [...document.querySelectorAll('section')].find(s => s.querySelector('h2').textContent == 'POST /api/runs').textContent").await;
    let text = runs_post.as_str().unwrap();
    assert!(
        text.contains("Request body")
            && text.contains("mode_threshold")
            && text.contains("503")
            && text.contains("rule: algo tb takes no alpha")
            && text.contains("maxLength 100"),
        "{text}"
    );
    client.close().await.unwrap();
}

/// Without weights the dashboard says so and how to fix it; uploading the file from the page
/// installs it, and a run launches without a restart.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_weights_the_dashboard_shows_a_banner_and_takes_an_upload() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let Some(driver) = chromedriver() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = common::Server::spawn(common::Server::command_without_weights(dir.path()));
    let client = browser(&driver).await;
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
}

/// Launches a run over REST; its id.
async fn launch(server: &common::Server, body: serde_json::Value) -> i64 {
    let r = reqwest::Client::new()
        .post(server.url("/api/runs"))
        .json(&body)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    r.json::<serde_json::Value>().await.unwrap()["id"]
        .as_i64()
        .unwrap()
}

/// Two methods, four seeds each: two groups with bands; the threshold changes the modes curves
/// and the galleries; both methods show modes; a mode opens its detail.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn methods_are_compared_with_seed_bands_and_mode_galleries() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let Some(driver) = chromedriver() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = common::Server::start(dir.path(), &proxy, &["--max-concurrent-runs", "2"]);
    // Tiny runs; their own mode threshold is low enough for tiny molecules to reach.
    for seed in 0..4 {
        for method in [
            serde_json::json!({"algo": "tb"}),
            serde_json::json!({"algo": "pcl", "decoupled": true}),
        ] {
            let mut body = serde_json::json!({"steps": 4, "batch_size": 8, "max_frags": 3,
                "seed": seed, "mode_threshold": 0.25, "name": format!("seed {seed}")});
            body.as_object_mut()
                .unwrap()
                .extend(method.as_object().unwrap().clone());
            launch(&server, body).await;
        }
    }
    let client = browser(&driver).await;
    client.goto(&server.url("/")).await.unwrap();
    // Live: every run finishes on the page, each in its group's colour.
    wait(&client, "const s = [...document.querySelectorAll('#runs .status')]; return s.length == 8 && s.every(td => td.textContent == 'finished')").await;
    wait(&client, "const g = [...document.querySelectorAll('#groups .group')].map(l => l.textContent); return g.length == 2 && g[0].startsWith('tb 4 runs') && g[1].startsWith('pcl decoupled α=10 4 runs')").await;
    // Each chart has a band per group, and its values once every seed has its last step.
    wait(&client, "return ['chart-0', 'chart-1', 'chart-2'].every(id => document.getElementById(id).dataset.bands == '2' && !!document.querySelector('#' + id + ' canvas'))").await;
    wait(
        &client,
        "return document.querySelectorAll('#finals tr.final').length == 2",
    )
    .await;
    choose(&client, "threshold", "0.875").await;
    wait(&client, "return document.querySelector('#chart-1 .chart-title').textContent == 'modes found (reward ≥ 0.875)'").await;
    // Tiny runs reach no reward of 0.875: the galleries say so.
    wait(&client, "return document.getElementById('gallery-threshold').textContent.includes('≥ 0.875') && document.querySelectorAll('#gallery .mode').length == 0 && document.querySelectorAll('#gallery .empty').length == 2").await;
    let at_0875 = script(
        &client,
        "return document.getElementById('chart-1').dataset.last",
    )
    .await;
    choose(&client, "threshold", "0.25").await;
    wait(&client, "return document.querySelector('#chart-1 .chart-title').textContent == 'modes found (reward ≥ 0.25)'").await;
    wait(
        &client,
        "return JSON.parse(document.getElementById('chart-1').dataset.last).every(v => v > 0)",
    )
    .await;
    let at_025 = script(
        &client,
        "return document.getElementById('chart-1').dataset.last",
    )
    .await;
    assert_ne!(at_0875, at_025, "the threshold changes the modes curves");
    // The gallery: a column per method, each with modes, every one depicted (depictions come one
    // at a time through the page's queue).
    wait(&client, "const cols = [...document.querySelectorAll('#gallery .column')]; return cols.length == 2 && cols.every(c => c.querySelectorAll('.mode').length > 0 && [...c.querySelectorAll('.mode img')].every(i => i.complete && i.naturalWidth > 0))").await;
    // Hovering a chart reads out each group's IQM there.
    script(&client, "const o = document.querySelector('#chart-0 .u-over'); const r = o.getBoundingClientRect(); \
             o.dispatchEvent(new MouseEvent('mousemove', {clientX: r.left + r.width * 0.9, clientY: r.top + r.height / 2, bubbles: true})); return true").await;
    wait(
        &client,
        "return document.querySelectorAll('#chart-0 .readout .value').length == 2",
    )
    .await;
    screenshot_at(
        &client,
        "dashboard-compare.png",
        "document.getElementById('comparison')",
    )
    .await;
    // Sample efficiency: the AUC chart, every chart against oracle calls.
    choose(&client, "xaxis", "calls").await;
    choose(&client, "metric", "auc_top10").await;
    // (The axes' labels are drawn on the canvas: the screenshot shows them.)
    wait(&client, "return document.querySelector('#chart-2 .chart-title').textContent == 'PMO AUC top-10 over oracle calls' && performance.getEntriesByType('resource').some(e => e.name.includes('x=calls') && e.name.includes('auc_top10'))").await;
    screenshot_at(
        &client,
        "dashboard-calls.png",
        "document.getElementById('comparison')",
    )
    .await;
    choose(&client, "xaxis", "trajectories").await;
    choose(&client, "metric", "unique_molecules").await;
    wait(&client, "return document.querySelector('#chart-2 .chart-title').textContent == 'unique molecules so far'").await;
    screenshot_at(
        &client,
        "dashboard-gallery.png",
        "document.getElementById('gallery')",
    )
    .await;
    // A mode card opens the molecule's panel and scrolls it into view.
    script(&client, "window.scrollTo(0, 0); return true").await;
    click(&client, "#gallery .mode").await;
    wait(&client, "const d = document.getElementById('detail'); return !d.hidden && d.textContent.includes('Fragment tree') && d.textContent.includes('Found as a mode by')").await;
    wait(&client, "const r = document.getElementById('detail').getBoundingClientRect(); return r.top >= 0 && r.top < window.innerHeight").await;
    let shot = client.screenshot().await.unwrap();
    std::fs::write(
        std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
            .join("../test-output/dashboard-molecule.png"),
        &shot,
    )
    .unwrap();
    // A group keeps its colour when runs are ticked out: the first run (tb's) is unticked.
    let colours = "return Object.fromEntries([...document.querySelectorAll('#groups .group')].map(l => [l.querySelector('strong').textContent, l.querySelector('.swatch').style.background]))";
    let before = script(&client, colours).await;
    script(
        &client,
        "document.querySelector(\"#runs input[data-include='1']\").click(); return true",
    )
    .await;
    wait(&client, "return [...document.querySelectorAll('#groups .group')].some(l => l.textContent.startsWith('tb 3 runs'))").await;
    let after = script(&client, colours).await;
    for (group, colour) in after.as_object().unwrap() {
        assert_eq!(
            Some(colour),
            before.get(group),
            "{group}: {before} then {after}"
        );
    }
    // A hidden group is hidden in the gallery too.
    script(
        &client,
        "document.querySelector(\"#groups input[data-group='tb']\").click(); return true",
    )
    .await;
    wait(&client, "const cols = [...document.querySelectorAll('#gallery .column')]; return cols.length == 1 && cols[0].dataset.group != 'tb'").await;
    script(
        &client,
        "document.querySelector(\"#groups input[data-group='tb']\").click(); return true",
    )
    .await;
    // On log scale the ticks are several, distinct, and never below 0 for counts and rewards.
    let ticks = script(&client, "return [tickLabels(null, symlogSplits(null, 1, 0.15, 0.9)), symlogSplits(null, 1, ...nonNegativeRange(null, 0, 7)), tickLabels(null, [0.1899, 0.19, 0.1901])]").await;
    let ticks: Vec<Vec<serde_json::Value>> = serde_json::from_value(ticks).unwrap();
    assert!(ticks[0].len() >= 3, "{ticks:?}");
    assert!(
        ticks[1].iter().all(|v| v.as_f64().unwrap() >= 0.0) && ticks[1].len() >= 3,
        "{ticks:?}"
    );
    assert_eq!(ticks[2], ["0.1899", "0.1900", "0.1901"]);
    script(
        &client,
        "document.getElementById('logscale').click(); return true",
    )
    .await;
    wait(
        &client,
        "return document.querySelector('#chart-0 .chart-title').textContent.endsWith('log scale')",
    )
    .await;
    screenshot_at(
        &client,
        "dashboard-log-scale.png",
        "document.getElementById('comparison')",
    )
    .await;
    script(
        &client,
        "document.getElementById('logscale').click(); return true",
    )
    .await;
    script(
        &client,
        "document.querySelector(\"#runs input[data-include='1']\").click(); return true",
    )
    .await;
    wait(&client, "return [...document.querySelectorAll('#groups .group')].some(l => l.textContent.startsWith('tb 4 runs'))").await;

    // A study launched from the page: its runs train, and compared alone they are its groups.
    let study = "name = \"tiny\"\nseeds = [0, 1]\n[base]\nsteps = 3\nbatch_size = 4\nmax_frags = 3\n\
        [[methods]]\nname = \"tb\"\nalgo = \"tb\"\n[[methods]]\nname = \"decoupled-pcl\"\nalgo = \"pcl\"\ndecoupled = true";
    client
        .execute(
            "document.querySelector('#study textarea').value = arguments[0]; return true",
            vec![serde_json::json!(study)],
        )
        .await
        .unwrap();
    click(&client, "#study button").await;
    wait(
        &client,
        "return document.getElementById('study-msg').textContent == 'study 1 launched: 4 runs'",
    )
    .await;
    wait(&client, "const r = document.querySelector('#study-list tr.study'); return !!r && r.textContent.includes('4 runs: 4 finished')").await;
    // A script's click: the list is redrawn as runs progress, and the page's layout moves while
    // depictions load.
    script(
        &client,
        "document.querySelector(\"#study-list button[data-study='1']\").click(); return true",
    )
    .await;
    wait(&client, "const g = [...document.querySelectorAll('#groups .group')].map(l => l.textContent); return g.length == 2 && g[0].startsWith('tb 2 runs') && g[1].startsWith('decoupled-pcl 2 runs') && document.getElementById('compare-scope').textContent == '(study tiny)'").await;
    // One name per method: the runs table names the study's runs by their groups, as the legend does.
    wait(&client, "const compared = [...document.querySelectorAll('#runs tbody tr')].filter(tr => tr.querySelector('.swatch').style.background); return compared.map(tr => tr.children[3].textContent).sort().join() == 'decoupled-pcl,decoupled-pcl,tb,tb'").await;
    wait(&client, "return document.getElementById('chart-0').dataset.bands == '2' && document.querySelectorAll('#finals tr.final').length == 2 && [...document.querySelectorAll('#finals tr.final td:nth-child(2)')].every(td => td.textContent == '2')").await;
    screenshot_at(
        &client,
        "dashboard-study.png",
        "document.getElementById('studies')",
    )
    .await;
    let archive = reqwest::get(server.url("/api/studies/1/report.tar.gz"))
        .await
        .unwrap();
    assert_eq!(archive.status(), 200);
    let bytes = archive.bytes().await.unwrap();
    let mut tar = tar::Archive::new(flate2::read::GzDecoder::new(&bytes[..]));
    let names: Vec<String> = tar
        .entries()
        .unwrap()
        .map(|e| e.unwrap().path().unwrap().display().to_string())
        .collect();
    assert!(
        names.contains(&"tiny-report/report.md".to_owned()),
        "{names:?}"
    );
    assert!(
        names.contains(&"tiny-report/median_reward.png".to_owned()),
        "{names:?}"
    );
    let errors = console_errors(&client, driver.port()).await;
    assert!(errors.is_empty(), "console errors: {errors:?}");
    client.close().await.unwrap();
}

/// The server's side of its established connections on `port`, as `ss` (iproute2) lists them.
struct Sockets {
    /// Every established connection, counted by peer address (a dump can list a socket twice
    /// while the table changes).
    established: usize,
    /// Those on which the server has received bytes: the connections that carried a request.
    /// The others are the browser's own: Chromium's pool may finish connecting a socket that the
    /// request it was opened for no longer needs (a used socket came free first) and park it idle,
    /// unused, until it closes it.
    carrying: usize,
    /// The listing itself, for a failure's message.
    listing: String,
}

fn sockets(port: u16) -> Sockets {
    let out = std::process::Command::new("ss")
        .args(["-Htin", "state", "established"])
        .arg(format!("( sport = :{port} )"))
        .output()
        .expect("ss (iproute2, scripts/bootstrap.sh installs it) lists the sockets");
    assert!(
        out.status.success(),
        "ss failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let listing = String::from_utf8_lossy(&out.stdout).into_owned();
    // A socket is a line "Recv-Q Send-Q local peer", then its indented TCP details, where
    // `bytes_received:` appears once the server has received any.
    let mut peers = std::collections::HashMap::<String, bool>::new();
    let mut current: Option<String> = None;
    for line in listing.lines() {
        if line.starts_with(char::is_whitespace) {
            if let Some(peer) = &current {
                if line.contains("bytes_received:") {
                    peers.insert(peer.clone(), true);
                }
            }
        } else if let Some(peer) = line.split_whitespace().nth(3) {
            peers.entry(peer.to_owned()).or_insert(false);
            current = Some(peer.to_owned());
        }
    }
    Sockets {
        established: peers.len(),
        carrying: peers.values().filter(|&&c| c).count(),
        listing,
    }
}

/// 50 runs stored directly (3 of 1500 steps × 64 molecules): the first chart is drawn on less than
/// 1 MB, the page completes (final table, 50 rows, galleries, live stream) and never holds more than
/// two connections that carry its requests (one the browser opened and left unused is not the
/// page's: `Sockets`). The time to the first chart is `fragflow bench dashboard`'s figure.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fifty_runs_load_completely_on_two_connections() {
    let Some(driver) = chromedriver() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    {
        let store = fragflow::storage::Store::open_for_bulk_load(&dir.path().join("db.sqlite"))
            .await
            .unwrap();
        let spec = fragflow::test_support::fixture::FixtureSpec::dashboard();
        fragflow::test_support::fixture::store_fixture(&store, &spec, || {})
            .await
            .unwrap();
    }
    // Without weights nothing trains: the fixture's running and queued runs stay as stored.
    let server = common::Server::spawn(common::Server::command_without_weights(dir.path()));
    let server_port: u16 = server.base.rsplit(':').next().unwrap().parse().unwrap();
    let client = browser(&driver).await;
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let sampler = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let mut most = sockets(server_port);
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                let now = sockets(server_port);
                if (now.carrying, now.established) > (most.carrying, most.established) {
                    most = now;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            most
        })
    };
    client.goto(&server.url("/")).await.unwrap();
    wait(
        &client,
        "return performance.getEntriesByName('first-chart').length == 1",
    )
    .await;
    let bytes = script(
        &client,
        "const t = performance.getEntriesByName('first-chart')[0].startTime; \
             const nav = performance.getEntriesByType('navigation')[0]; \
             return nav.transferSize + performance.getEntriesByType('resource') \
               .filter(e => e.startTime <= t).reduce((s, e) => s + e.transferSize, 0)",
    )
    .await
    .as_f64()
    .unwrap();
    assert!(
        bytes > 10e3 && bytes < 1e6,
        "{bytes} bytes before the first chart"
    );
    // The rest of the page (final table, modes, distributions, depictions) and the live stream.
    wait(&client, "return document.querySelectorAll('#finals tr.final').length == 3 && document.querySelectorAll('#runs tbody tr').length == 50").await;
    wait(
        &client,
        "return document.querySelectorAll('#gallery .column').length == 3",
    )
    .await;
    tokio::time::sleep(Duration::from_secs(3)).await;
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let most = sampler.join().unwrap();
    assert!(
        (1..=2).contains(&most.carrying),
        "the page held {} connections to the server ({} established):\n{}",
        most.carrying,
        most.established,
        most.listing
    );
    screenshot(&client, "dashboard-50-runs.png").await;
    let errors = console_errors(&client, driver.port()).await;
    // The proxy banner's 503s are not errors of the page; nothing else may be.
    assert!(errors.is_empty(), "console errors: {errors:?}");
    client.close().await.unwrap();
}

/// Issue 39: runs launched over REST with the shipped multi-objective objective; the runs table
/// names their objective, the gallery's cards each component's value, and a mode's panel each
/// component's raw value and value.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_molecules_panel_shows_its_objective_components() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let Some(driver) = chromedriver() else {
        return;
    };
    let objective = common::example_objective_json();
    let dir = tempfile::tempdir().unwrap();
    let server = common::Server::start(dir.path(), &proxy, &[]);
    for seed in 0..2 {
        launch(
            &server,
            serde_json::json!({"algo": "tb", "steps": 4, "batch_size": 8, "max_frags": 3,
                "seed": seed, "mode_threshold": 0.05, "objective": objective}),
        )
        .await;
    }
    let client = browser(&driver).await;
    client.goto(&server.url("/")).await.unwrap();
    wait(&client, "const s = [...document.querySelectorAll('#runs .status')]; return s.length == 2 && s.every(td => td.textContent == 'finished')").await;
    wait(&client, "return [...document.querySelectorAll('#runs .objective')].map(s => s.textContent).join('|') == 'geometric(seh, qed, sa, mw)|geometric(seh, qed, sa, mw)'").await;
    choose(&client, "threshold", "0.05").await;
    wait(&client, "const m = document.querySelectorAll('#gallery .mode'); return m.length > 0 && [...m].every(c => c.querySelector('img').complete)").await;
    // Each card names its components' values, in the objective's order.
    let cards = script(&client, "return [...document.querySelectorAll('#gallery .mode')].map(c => c.querySelector('.card-components')?.textContent ?? '')").await;
    for card in cards.as_array().unwrap() {
        let parts: Vec<&str> = card.as_str().unwrap().split(" · ").collect();
        let names: Vec<&str> = parts.iter().map(|p| p.split(' ').next().unwrap()).collect();
        assert_eq!(names, ["seh", "qed", "sa", "mw"], "{card}");
    }
    screenshot_at(
        &client,
        "dashboard-objective-gallery.png",
        "document.getElementById('gallery')",
    )
    .await;
    script(&client, "window.scrollTo(0, 0); return true").await;
    click(&client, "#gallery .mode").await;
    wait(&client, "const d = document.getElementById('detail'); return !d.hidden && d.textContent.includes('Objective components')").await;
    let rows = script(&client, "return [...document.querySelectorAll('#detail table.components tr')].slice(1).map(tr => [...tr.children].map(td => td.textContent))").await;
    let rows = rows.as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r[0].as_str().unwrap()).collect();
    assert_eq!(names, ["seh", "qed", "sa", "mw"]);
    for r in rows {
        let value: f64 = r[2].as_str().unwrap().parse().unwrap();
        assert!((0.0..=1.5).contains(&value), "{r}");
    }
    screenshot_at(
        &client,
        "dashboard-objective.png",
        "document.getElementById('detail')",
    )
    .await;
    let errors = console_errors(&client, driver.port()).await;
    assert!(errors.is_empty(), "console errors: {errors:?}");
    client.close().await.unwrap();
}

/// Issue 40: a run whose objective is the example command scorer (QED by Python RDKit, on a
/// service that allows external scorers); the gallery's cards and the molecule's panel show the
/// scorer's values.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_command_scorers_values_show_in_the_gallery_and_the_panel() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let Some(python) = common::rdkit_python() else {
        return;
    };
    let Some(driver) = chromedriver() else {
        return;
    };
    let example = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/qed_scorer.py");
    let dir = tempfile::tempdir().unwrap();
    let server = common::Server::start(dir.path(), &proxy, &["--allow-external-scorers"]);
    launch(
        &server,
        serde_json::json!({"algo": "tb", "steps": 4, "batch_size": 8, "max_frags": 3,
            "mode_threshold": 0.05, "objective": {"component": [
                {"name": "qed_py", "kind": "command", "command": [python, example]}]}}),
    )
    .await;
    let client = browser(&driver).await;
    client.goto(&server.url("/")).await.unwrap();
    wait(&client, "const s = [...document.querySelectorAll('#runs .status')]; return s.length == 1 && s[0].textContent == 'finished'").await;
    wait(
        &client,
        "return document.querySelector('#runs .objective')?.textContent == 'geometric(qed_py)'",
    )
    .await;
    choose(&client, "threshold", "0.05").await;
    wait(&client, "const m = document.querySelectorAll('#gallery .mode'); return m.length > 0 && [...m].every(c => c.querySelector('img').complete && c.querySelector('.card-components'))").await;
    let card = script(
        &client,
        "return document.querySelector('#gallery .mode .card-components').textContent",
    )
    .await;
    assert!(card.as_str().unwrap().starts_with("qed_py "), "{card}");
    script(&client, "window.scrollTo(0, 0); return true").await;
    click(&client, "#gallery .mode").await;
    wait(&client, "const d = document.getElementById('detail'); return !d.hidden && d.textContent.includes('Objective components')").await;
    let rows = script(&client, "return [...document.querySelectorAll('#detail table.components tr')].slice(1).map(tr => [...tr.children].map(td => td.textContent))").await;
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 1, "{rows:?}");
    assert_eq!(rows[0][0], "qed_py");
    let qed: f64 = rows[0][1].as_str().unwrap().parse().unwrap();
    assert!((0.0..=1.0).contains(&qed), "{rows:?}");
    screenshot_at(
        &client,
        "dashboard-command-scorer.png",
        "document.getElementById('detail')",
    )
    .await;
    let errors = console_errors(&client, driver.port()).await;
    assert!(errors.is_empty(), "console errors: {errors:?}");
    client.close().await.unwrap();
}
