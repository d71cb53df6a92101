//! Shared by the integration tests: where the golden reference files and the proxy weights are.
// Each test crate includes this module and uses only part of it.
#![allow(dead_code)]

pub mod slurm;

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde_json::{json, Value};
use std::process::{Child, Command, Stdio};

/// A directory of ../shared: `$variable`, else `../shared/<default>` beside the checkout, accepted when
/// it holds `marker` (a file given in the variable stands for its directory).
///
/// Returns `None` (and says so loudly) only when it is missing and we are not in CI; in CI, or when
/// the variable names a missing directory, a missing directory fails the test.
fn shared_dir(variable: &str, default: &str, marker: &str) -> Option<PathBuf> {
    let from_env = std::env::var_os(variable).map(PathBuf::from);
    let dir = from_env.clone().unwrap_or_else(|| {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../shared")
            .join(default)
    });
    let dir = match dir.parent() {
        Some(parent) if dir.is_file() => parent.to_owned(),
        _ => dir,
    };
    if dir.join(marker).is_file() {
        return Some(dir);
    }
    if from_env.is_some() || std::env::var_os("CI").is_some() {
        panic!(
            "{} is missing or incomplete; set {variable} to shared/{default}",
            dir.display()
        );
    }
    eprintln!(
        "\n!!!!!!!! SKIPPED: nothing at {} — set {variable} to run these tests !!!!!!!!\n",
        dir.display()
    );
    None
}

/// Runs the `fragflow` binary with `args` and `stdin`: its stdout, stderr and whether it succeeded.
pub fn fragflow(args: &[&str], stdin: &str) -> (String, String, bool) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_fragflow"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the fragflow binary runs");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(stdin.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    (
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
        out.status.success(),
    )
}

/// The golden directory: `FRAGFLOW_GOLDEN_DIR`, else `../shared/golden`.
pub fn golden_dir() -> Option<PathBuf> {
    shared_dir("FRAGFLOW_GOLDEN_DIR", "golden", "seh_proxy_sample.jsonl")
}

/// The proxy weights directory: `FRAGFLOW_PROXY`, else `../shared/proxy`.
pub fn proxy_dir() -> Option<PathBuf> {
    shared_dir(
        "FRAGFLOW_PROXY",
        "proxy",
        "bengio2021flow_proxy.safetensors",
    )
}

/// Python RDKit's values of the built-in reward components on the golden molecules
/// (`FRAGFLOW_RDKIT_REFERENCE`, written by scripts/rdkit-reference.sh, which scripts/test.sh runs).
/// Missing: a failure in CI or when the variable names no file, else a loud skip.
pub fn rdkit_reference() -> Option<PathBuf> {
    let Some(path) = std::env::var_os("FRAGFLOW_RDKIT_REFERENCE").map(PathBuf::from) else {
        if std::env::var_os("CI").is_some() {
            panic!(
                "FRAGFLOW_RDKIT_REFERENCE is not set: run scripts/rdkit-reference.sh OUT.jsonl \
                 and set it to OUT.jsonl (scripts/test.sh does both)"
            );
        }
        eprintln!(
            "\n!!!!!!!! SKIPPED: FRAGFLOW_RDKIT_REFERENCE is not set — run \
             scripts/rdkit-reference.sh OUT.jsonl and set it to run these tests !!!!!!!!\n"
        );
        return None;
    };
    assert!(
        path.is_file(),
        "FRAGFLOW_RDKIT_REFERENCE names {}, which is not a file",
        path.display()
    );
    Some(path)
}

/// A Python with RDKit from PyPI, for the example command scorer (`FRAGFLOW_RDKIT_PYTHON`, which
/// scripts/test.sh sets to `scripts/rdkit-reference.sh --python`). Missing: a failure in CI, else
/// a loud skip.
pub fn rdkit_python() -> Option<PathBuf> {
    let Some(path) = std::env::var_os("FRAGFLOW_RDKIT_PYTHON").map(PathBuf::from) else {
        if std::env::var_os("CI").is_some() {
            panic!(
                "FRAGFLOW_RDKIT_PYTHON is not set: set it to `scripts/rdkit-reference.sh --python` \
                 (scripts/test.sh does)"
            );
        }
        eprintln!(
            "\n!!!!!!!! SKIPPED: FRAGFLOW_RDKIT_PYTHON is not set — set it to \
             `scripts/rdkit-reference.sh --python` to run these tests !!!!!!!!\n"
        );
        return None;
    };
    assert!(
        path.is_file(),
        "FRAGFLOW_RDKIT_PYTHON names {}, which is not a file",
        path.display()
    );
    Some(path)
}

/// The shipped multi-objective example, objectives/seh-qed-sa-mw.toml (issue 39).
pub fn example_objective() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("objectives/seh-qed-sa-mw.toml")
}

/// The example objective as a REST body's `objective`.
pub fn example_objective_json() -> Value {
    let text = std::fs::read_to_string(example_objective()).unwrap();
    serde_json::to_value(fragflow::reward::ObjectiveConfig::from_toml(&text).unwrap()).unwrap()
}

/// The lines of a golden JSONL file, parsed.
pub fn read_jsonl(dir: &std::path::Path, name: &str) -> Vec<serde_json::Value> {
    let text =
        std::fs::read_to_string(dir.join(name)).unwrap_or_else(|e| panic!("reading {name}: {e}"));
    text.lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{name}: {e}")))
        .collect()
}

/// The engine the service tests run on: `FRAGFLOW_TEST_DB=postgres` for PostgreSQL (a throwaway
/// server for the test process), else SQLite.
pub fn on_postgres() -> bool {
    std::env::var("FRAGFLOW_TEST_DB").is_ok_and(|v| v == "postgres")
}

/// The `--db` of a test's server whose files are in `dir`: `dir`/db.sqlite, or on PostgreSQL a
/// database of its own (the same one each time a test restarts its server on `dir`).
pub fn database(dir: &Path) -> std::ffi::OsString {
    if !on_postgres() {
        return dir.join("db.sqlite").into();
    }
    static DATABASES: std::sync::Mutex<Vec<(PathBuf, String)>> = std::sync::Mutex::new(Vec::new());
    let mut databases = DATABASES.lock().unwrap();
    if let Some((_, url)) = databases.iter().find(|(d, _)| d == dir) {
        return url.into();
    }
    let url = fragflow::test_support::temp_postgres::fresh_database_for_tests()
        .expect("FRAGFLOW_TEST_DB=postgres, but PostgreSQL could not start");
    databases.push((dir.to_owned(), url.clone()));
    url.into()
}

/// `fragflow serve` on a free port of 127.0.0.1, killed when dropped.
pub struct Server {
    child: Child,
    pub base: String,
    /// What it wrote to stderr so far.
    log: std::sync::Arc<std::sync::Mutex<String>>,
}

impl Server {
    /// Starts `fragflow serve` on a free port with this database and data directory.
    pub fn start(dir: &Path, proxy: &Path, extra: &[&str]) -> Server {
        let mut command = Self::command(dir, "127.0.0.1:0");
        command.arg("--proxy").arg(proxy).args(extra);
        Self::spawn(command)
    }

    /// `fragflow serve` on this database and data directory, listening on `addr`, without
    /// `--proxy` (nor FRAGFLOW_PROXY): the caller says where the weights come from.
    pub fn command(dir: &Path, addr: &str) -> Command {
        Self::command_on(dir, addr, &database(dir))
    }

    /// [`Server::command`] on the database `db`.
    pub fn command_on(dir: &Path, addr: &str, db: &std::ffi::OsStr) -> Command {
        let mut command = Command::new(env!("CARGO_BIN_EXE_fragflow"));
        command
            .args(["serve", "--addr", addr, "--checkpoint-every", "2"])
            .arg("--db")
            .arg(db)
            .arg("--data-dir")
            .arg(dir.join("data"))
            .env_remove("FRAGFLOW_PROXY")
            .env("RUST_BACKTRACE", "0");
        command
    }

    /// [`Server::command`] for a server that finds no proxy weights: none given, an empty cache,
    /// and nothing at the download address (nothing trains; the banner and 503s say why).
    pub fn command_without_weights(dir: &Path) -> Command {
        let mut command = Self::command(dir, "127.0.0.1:0");
        command.env("XDG_CACHE_HOME", dir.join("cache")).env(
            "FRAGFLOW_PROXY_URL",
            "http://127.0.0.1:1/best_params.pkl.gz",
        );
        command
    }

    /// Starts a prepared `fragflow serve` command and waits for its address.
    pub fn spawn(mut command: Command) -> Server {
        let mut child = command
            .stderr(Stdio::piped())
            .spawn()
            .expect("the binary starts");
        let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
        let base = loop {
            let line = lines
                .next()
                .expect("the server announces its address")
                .unwrap();
            if let Some(rest) = line.split("dashboard: http://").nth(1) {
                break format!("http://{}", rest.split('/').next().unwrap());
            }
        };
        // Keep draining stderr (and keep it) so the server never blocks on a full pipe.
        let log = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
        let kept = std::sync::Arc::clone(&log);
        std::thread::spawn(move || {
            for line in lines.map_while(Result::ok) {
                let mut kept = kept.lock().unwrap();
                kept.push_str(&line);
                kept.push('\n');
            }
        });
        Server { child, base, log }
    }

    /// Its stderr after the address line, so far.
    pub fn stderr(&self) -> String {
        self.log.lock().unwrap().clone()
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// SIGTERM, then waits for the process to exit by itself; true if it exited successfully.
    pub fn terminate(mut self) -> bool {
        terminate(&mut self.child).success()
    }

    pub fn kill(mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Reads an SSE stream until it ends (or `max` events): (id, event, data) triples.
pub async fn read_events(
    client: &reqwest::Client,
    url: &str,
    last_id: Option<i64>,
    max: usize,
) -> Vec<(i64, String, Value)> {
    use futures_util::StreamExt;
    let mut req = client.get(url);
    if let Some(id) = last_id {
        req = req.header("Last-Event-ID", id.to_string());
    }
    let resp = req.send().await.unwrap();
    assert_eq!(resp.status(), 200);
    let mut body = resp.bytes_stream();
    let (mut text, mut out) = (String::new(), Vec::new());
    while let Some(chunk) = body.next().await {
        text.push_str(&String::from_utf8_lossy(&chunk.unwrap()));
        while let Some(end) = text.find("\n\n") {
            let block: String = text.drain(..end + 2).collect();
            let (mut id, mut event, mut data) = (None, String::new(), String::new());
            for line in block.lines() {
                if let Some(v) = line.strip_prefix("id: ").or(line.strip_prefix("id:")) {
                    id = v.trim().parse().ok();
                } else if let Some(v) = line.strip_prefix("event: ").or(line.strip_prefix("event:"))
                {
                    event = v.trim().to_owned();
                } else if let Some(v) = line.strip_prefix("data: ").or(line.strip_prefix("data:")) {
                    data.push_str(v);
                }
            }
            if let Some(id) = id {
                out.push((id, event, serde_json::from_str(&data).unwrap()));
                if out.len() >= max {
                    return out;
                }
            }
        }
    }
    out
}

/// GET `url` and its JSON body as a `T` (any failure fails the test).
pub async fn get_as<T: serde::de::DeserializeOwned>(
    client: &reqwest::Client,
    url: impl reqwest::IntoUrl,
) -> T {
    client.get(url).send().await.unwrap().json().await.unwrap()
}

/// GET `url` and its JSON body.
pub async fn get_json(client: &reqwest::Client, url: impl reqwest::IntoUrl) -> Value {
    get_as(client, url).await
}

/// GETs a CSV download and its rows, header first; where `file` is given, the response must name
/// it as an attachment.
pub async fn download_csv(
    client: &reqwest::Client,
    url: impl reqwest::IntoUrl,
    file: Option<&str>,
) -> Vec<Vec<String>> {
    let resp = client.get(url).send().await.unwrap();
    if let Some(file) = file {
        assert_eq!(
            resp.headers()["content-disposition"],
            format!("attachment; filename=\"{file}\"").as_str()
        );
    }
    csv_rows(&resp.text().await.unwrap())
}

/// Every row of a CSV text, its header first.
pub fn csv_rows(text: &str) -> Vec<Vec<String>> {
    csv::ReaderBuilder::new()
        .has_headers(false)
        .from_reader(text.as_bytes())
        .records()
        .map(|r| r.unwrap().iter().map(str::to_owned).collect())
        .collect()
}

/// Waits until run `id` is `finished`.
pub async fn wait_until_finished(client: &reqwest::Client, server: &Server, id: i64) {
    let url = server.url(&format!("/api/runs/{id}"));
    wait_for(
        async || get_json(client, &url).await["status"] == "finished",
        "the run",
    )
    .await;
}

pub async fn post_json(
    client: &reqwest::Client,
    url: impl reqwest::IntoUrl,
    body: Value,
) -> reqwest::Response {
    client.post(url).json(&body).send().await.unwrap()
}

pub fn tiny_run(steps: u64) -> Value {
    json!({"algo": "pcl", "decoupled": true, "alpha": 1.0, "steps": steps, "batch_size": 4, "max_frags": 3, "seed": 3})
}

/// Launches a run and waits for it to finish; its JSON.
pub async fn finished_run(client: &reqwest::Client, server: &Server, body: Value) -> Value {
    run_ending(client, server, body, "finished").await
}

/// Launches a run and waits for it to fail; its JSON (with its `error`).
pub async fn failed_run(client: &reqwest::Client, server: &Server, body: Value) -> Value {
    run_ending(client, server, body, "failed").await
}

/// Launches a run and waits until its status is `status`; its JSON then.
async fn run_ending(client: &reqwest::Client, server: &Server, body: Value, status: &str) -> Value {
    let run: Value = post_json(client, server.url("/api/runs"), body)
        .await
        .json()
        .await
        .unwrap();
    let url = server.url(&format!("/api/runs/{}", run["id"]));
    wait_for(
        async || get_json(client, &url).await["status"] == status,
        &format!("the run to be {status}"),
    )
    .await;
    get_json(client, &url).await
}

/// Submits a job and waits for it to finish; its id.
pub async fn finished_job(client: &reqwest::Client, server: &Server, body: Value) -> i64 {
    let resp = post_json(client, server.url("/api/jobs"), body).await;
    assert_eq!(resp.status(), 202);
    let location = resp.headers()["location"].to_str().unwrap().to_owned();
    let job: Value = resp.json().await.unwrap();
    assert_eq!(location, format!("/api/jobs/{}", job["id"]));
    let url = server.url(&location);
    wait_for(
        async || get_json(client, &url).await["status"] == "finished",
        "the job",
    )
    .await;
    job["id"].as_i64().unwrap()
}

/// Launches a run of 100,000 steps (longer than any test) and waits until it has stored
/// `min_step` steps; the run's URL.
pub async fn long_run(client: &reqwest::Client, server: &Server, min_step: i64) -> String {
    let run: Value = post_json(client, server.url("/api/runs"), tiny_run(100_000))
        .await
        .json()
        .await
        .unwrap();
    let url = server.url(&format!("/api/runs/{}", run["id"]));
    wait_for(
        async || {
            let run = get_json(client, &url).await;
            run["status"] == "running" && run["step"].as_i64() >= Some(min_step)
        },
        "the run to start",
    )
    .await;
    url
}

/// Polls `done` every `every` until it holds; fails the test after `timeout` (a hang guard).
pub fn wait_until(what: &str, timeout: Duration, every: Duration, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(
            start.elapsed() < timeout,
            "hang guard: still waiting after {timeout:?} for {what}"
        );
        std::thread::sleep(every);
    }
}

pub async fn wait_for(mut done: impl AsyncFnMut() -> bool, what: &str) {
    let start = Instant::now();
    while !done().await {
        assert!(
            start.elapsed() < Duration::from_secs(180),
            "hang guard: still waiting after 180 s for {what}"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// `fragflow report DIR [--out OUT]`, which must succeed: what it prints (the group table).
pub fn report(dir: &Path, out: Option<&Path>) -> String {
    let mut command = Command::new(env!("CARGO_BIN_EXE_fragflow"));
    command.arg("report").arg(dir);
    if let Some(out) = out {
        command.arg("--out").arg(out);
    }
    let output = command.output().unwrap();
    assert!(
        output.status.success(),
        "fragflow report {}: {}",
        dir.display(),
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8(output.stdout).unwrap()
}

/// Inputs that are not one whole SMILES, though RDKit alone would read a molecule from their
/// first part (before a NUL, a non-ASCII byte, a space or a tab): each must be refused whole.
pub const NOT_ONE_WHOLE_SMILES: [&str; 5] = [
    "c1ccccc1\u{0}O",
    "CCéO",
    "CC\u{a0}O",
    "CCO c1ccccc1",
    "CCO\tjunk",
];

/// Sends `child` SIGTERM and waits for it to exit by itself (a hang guard of 60 s).
pub fn terminate(child: &mut Child) -> std::process::ExitStatus {
    let pid = child.id().to_string();
    let sent = Command::new("kill").args(["-TERM", &pid]).status().unwrap();
    assert!(sent.success());
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "hang guard: no exit 60 s after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}
