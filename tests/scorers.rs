//! External scorers (issue 40): a `command` component's process, with faults injected by
//! tests/scorers/fault_scorer.py. Each fault ends as the README's "External scorers" says: a
//! failed attempt restarts the scorer and sends the batch again, nothing is scored twice or lost,
//! and a crash loop fails the run with the scorer's stderr, which `--resume` continues once fixed.

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use common::fragflow;
use serde_json::Value;

const STEPS: usize = 3;
const BATCH: usize = 8;

fn fault_scorer() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/scorers/fault_scorer.py")
        .display()
        .to_string()
}

/// An objective of one `command` component running the fault scorer with `args`.
fn objective(dir: &Path, args: &[&str], timeout_s: f64, max_failures: u32) -> String {
    let mut command = vec!["python3".to_owned(), fault_scorer()];
    command.extend(args.iter().map(|a| a.to_string()));
    let text = format!(
        "combine = \"geometric\"\n[[component]]\nname = \"ext\"\nkind = \"command\"\n\
         command = {}\ntimeout_s = {timeout_s}\nmax_failures = {max_failures}\n",
        serde_json::to_string(&command).unwrap()
    );
    let path = dir.join("objective.toml");
    std::fs::write(&path, text).unwrap();
    path.display().to_string()
}

fn train(proxy: &Path, objective: &str, out: &Path) -> (String, bool) {
    train_with(proxy, objective, out, STEPS, &[])
}

fn train_with(
    proxy: &Path,
    objective: &str,
    out: &Path,
    steps: usize,
    extra: &[&str],
) -> (String, bool) {
    let steps = steps.to_string();
    let batch = BATCH.to_string();
    let mut args = vec![
        "train",
        "--objective",
        objective,
        "--steps",
        &steps,
        "--batch-size",
        &batch,
        "--max-frags",
        "3",
        "--checkpoint-every",
        "1",
        "--out",
        out.to_str().unwrap(),
        "--proxy",
        proxy.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let (_, err, ok) = fragflow(&args, "");
    (err, ok)
}

/// How many times each SMILES occurs.
fn counts<'a>(smiles: impl Iterator<Item = &'a str>) -> BTreeMap<&'a str, usize> {
    let mut counts = BTreeMap::new();
    for s in smiles {
        *counts.entry(s).or_default() += 1;
    }
    counts
}

/// The scorer's log (what it replied for) holds each distinct molecule of `valid` exactly once:
/// a repeat is a cache hit, never a second call.
fn assert_each_scored_once<'a>(log: &Path, valid: impl Iterator<Item = &'a str>) {
    let scored = std::fs::read_to_string(log).unwrap();
    let once: BTreeMap<&str, usize> = counts(valid).into_keys().map(|s| (s, 1)).collect();
    assert_eq!(counts(scored.lines()), once);
}

/// A CLI run's metrics count its external verdicts: fresh ones are the distinct molecules (each
/// one call), fresh and cached together every valid molecule sampled.
fn assert_counted(run: &Path) {
    let samples = common::read_jsonl(run, "samples.jsonl");
    let metrics = common::read_jsonl(run, "metrics.jsonl");
    let valid: Vec<&str> = samples
        .iter()
        .map(|s| s["smiles"].as_str().unwrap())
        .filter(|s| !s.is_empty())
        .collect();
    let sum = |key: &str| -> u64 { metrics.iter().map(|m| m[key].as_u64().unwrap()).sum() };
    assert_eq!(
        sum("oracle_fresh") as usize,
        counts(valid.iter().copied()).len()
    );
    assert_eq!(
        (sum("oracle_fresh") + sum("oracle_cached")) as usize,
        valid.len()
    );
}

#[test]
fn a_scorer_killed_hung_or_garbled_mid_run_is_restarted_and_nothing_is_lost() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    for (fault, said) in [
        ("kill", "closed stdout before replying"),
        ("hang", "no reply within the batch timeout"),
        ("garbage", "not the protocol's"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("scored.txt");
        let state = dir.path().join("fault-happened");
        let args = [log.to_str().unwrap(), fault, state.to_str().unwrap()];
        let objective = objective(dir.path(), &args, 2.0, 3);
        let out = dir.path().join("run");
        let (err, ok) = train(&proxy, &objective, &out);
        assert!(ok, "{fault}: {err}");
        assert!(state.is_file(), "{fault}: the fault was injected");
        assert!(
            err.contains(said) && err.contains("restarting it"),
            "{fault}: {err}"
        );
        let samples = common::read_jsonl(&out, "samples.jsonl");
        assert_eq!(samples.len(), STEPS * BATCH, "{fault}");
        let valid: Vec<&Value> = samples.iter().filter(|s| s["smiles"] != "").collect();
        for s in &valid {
            let smiles = s["smiles"].as_str().unwrap();
            let expected = (smiles.len() as f64 / 50.0).min(1.0);
            assert_eq!(s["components"]["ext"]["raw"], expected, "{fault}: {s}");
            assert!(s.get("failure").is_none(), "{fault}: {s}");
        }
        // Each sampled molecule was scored exactly once: the batch the fault interrupted was
        // scored by the restarted process only, and a molecule sampled again was a cache hit.
        assert_each_scored_once(&log, valid.iter().map(|s| s["smiles"].as_str().unwrap()));
        assert_counted(&out);
    }
}

#[test]
fn a_rejected_molecule_is_recorded_as_failed_with_the_scorers_message() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("scored.txt");
    let objective = objective(dir.path(), &[log.to_str().unwrap(), "reject"], 30.0, 3);
    let out = dir.path().join("run");
    let (err, ok) = train(&proxy, &objective, &out);
    assert!(ok, "{err}");
    let samples = common::read_jsonl(&out, "samples.jsonl");
    let refused: Vec<&Value> = samples
        .iter()
        .filter(|s| s["smiles"].as_str().unwrap().contains('N'))
        .collect();
    assert!(!refused.is_empty(), "the fragments give some nitrogen");
    for s in &refused {
        assert_eq!(s["reward"], 0.0, "{s}");
        assert!(s.get("components").is_none(), "{s}");
        let failure = s["failure"].as_str().unwrap();
        assert!(
            failure.contains("component `ext`") && failure.contains("nitrogen refused"),
            "{failure}"
        );
    }
    // `score` reports the same molecule as an error line with the scorer's message.
    let (out, err, ok) = fragflow(
        &[
            "score",
            "--objective",
            &objective,
            "--proxy",
            proxy.to_str().unwrap(),
        ],
        "CCO\nCCN\n",
    );
    assert!(ok, "{err}");
    let lines: Vec<Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines[0]["components"]["ext"]["raw"], 0.06);
    assert!(
        lines[1]["error"]
            .as_str()
            .unwrap()
            .contains("nitrogen refused"),
        "{}",
        lines[1]
    );
}

#[test]
fn a_crash_loop_fails_the_run_with_the_scorers_stderr_and_resume_continues_after_the_fix() {
    crash_loop_then_fix(&[]);
}

/// The same with `--pipeline`: the scoring thread's error reaches the learner, which fails the run
/// at the batch that could not be scored (it neither hangs nor learns on it).
#[test]
fn a_pipelined_crash_loop_fails_the_run_and_resume_continues_after_the_fix() {
    crash_loop_then_fix(&["--pipeline"]);
}

/// A crash-looping scorer fails a run of `extra` arguments at step 2 with the scorer's stderr; once
/// the fault is fixed, `--resume` ends the run with every molecule scored once.
fn crash_loop_then_fix(extra: &[&str]) {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("scored.txt");
    let bug = dir.path().join("bug");
    std::fs::write(&bug, "").unwrap();
    let args = [log.to_str().unwrap(), "crash", bug.to_str().unwrap()];
    let objective = objective(dir.path(), &args, 30.0, 2);
    let out = dir.path().join("run");
    let (err, ok) = train_with(&proxy, &objective, &out, STEPS, extra);
    assert!(!ok);
    assert!(
        err.contains("failed 2 time(s) in a row")
            && err.contains("fatal: model file missing")
            && err.contains("resume"),
        "{err}"
    );
    // Step 1 was scored and kept; step 2 counted nothing.
    assert_eq!(common::read_jsonl(&out, "samples.jsonl").len(), BATCH);
    // The fix; the run continues where it stopped.
    std::fs::remove_file(&bug).unwrap();
    let (_, err, ok) = fragflow(
        &[
            "train",
            "--resume",
            out.to_str().unwrap(),
            "--proxy",
            proxy.to_str().unwrap(),
        ],
        "",
    );
    assert!(ok, "{err}");
    let samples = common::read_jsonl(&out, "samples.jsonl");
    assert_eq!(samples.len(), STEPS * BATCH);
    let steps: Vec<u64> = samples
        .iter()
        .map(|s| s["step"].as_u64().unwrap())
        .collect();
    assert_eq!(steps.iter().filter(|&&s| s == 2).count(), BATCH);
    let valid = samples.iter().filter(|s| s["smiles"] != "");
    assert_each_scored_once(&log, valid.map(|s| s["smiles"].as_str().unwrap()));
}

/// The acceptance flow: the example scorer (QED by Python RDKit from PyPI) as a run's component,
/// launched over REST on a service that allows command scorers; its molecules carry the scorer's
/// values in the listing, the CSV and the molecule view the dashboard shows, and they equal the
/// built-in `qed` (both are RDKit 2022.09's `QED.qed`). A service without the flag refuses it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_example_scorer_trains_a_run_over_rest() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let Some(python) = common::rdkit_python() else {
        return;
    };
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/qed_scorer.py");
    let objective = serde_json::json!({"combine": "geometric", "component": [
        {"name": "qed_py", "kind": "command", "command": [python, example]},
        {"name": "qed", "kind": "qed"}]});
    let mut body = common::tiny_run(2);
    body["objective"] = objective.clone();
    body["mode_threshold"] = serde_json::json!(0.05);
    let client = reqwest::Client::new();

    let dir = tempfile::tempdir().unwrap();
    let refusing = common::Server::start(dir.path(), &proxy, &[]);
    let resp = common::post_json(&client, refusing.url("/api/runs"), body.clone()).await;
    assert_eq!(resp.status(), 403);
    let error: Value = resp.json().await.unwrap();
    assert!(
        error["detail"]
            .as_str()
            .unwrap()
            .contains("--allow-external-scorers"),
        "{error}"
    );
    assert!(refusing.terminate());

    let dir = tempfile::tempdir().unwrap();
    let server = common::Server::start(dir.path(), &proxy, &["--allow-external-scorers"]);
    let run = common::finished_run(&client, &server, body).await;
    let id = run["id"].as_i64().unwrap();
    let molecules =
        common::get_json(&client, server.url(&format!("/api/runs/{id}/molecules"))).await;
    let valid: Vec<&Value> = molecules
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["smiles"] != "")
        .collect();
    assert!(!valid.is_empty());
    for m in &valid {
        let python = m["components"]["qed_py"]["raw"].as_f64().unwrap();
        let ours = m["components"]["qed"]["raw"].as_f64().unwrap();
        assert!((python - ours).abs() < 1e-12, "{m}");
    }
    let rows = common::download_csv(
        &client,
        server.url(&format!("/api/runs/{id}/molecules.csv")),
        Some(&format!("run-{id}-molecules.csv")),
    )
    .await;
    assert!(rows[0].iter().any(|h| h == "qed_py_value"), "{:?}", rows[0]);
    let first = valid[0]["smiles"].as_str().unwrap();
    let detail = common::get_json(
        &client,
        reqwest::Url::parse_with_params(
            &server.url("/api/molecule"),
            &[("smiles", first), ("run", &id.to_string())],
        )
        .unwrap(),
    )
    .await;
    assert!(detail["components"]["qed_py"]["value"].is_f64(), "{detail}");
    assert!(server.terminate());
}

/// Over REST: a crash loop fails the run with the scorer's stderr in its error, and resuming it
/// after the fix finishes it with every step's molecules once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_crash_loop_fails_a_service_run_and_resume_finishes_it() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("scored.txt");
    let bug = dir.path().join("bug");
    std::fs::write(&bug, "").unwrap();
    let objective = serde_json::json!({"component": [{"name": "ext", "kind": "command",
        "command": ["python3", fault_scorer(), log, "crash", bug], "max_failures": 2}]});
    let mut body = common::tiny_run(4);
    body["objective"] = objective;
    let server = common::Server::start(dir.path(), &proxy, &["--allow-external-scorers"]);
    let client = reqwest::Client::new();
    let failed = common::failed_run(&client, &server, body).await;
    let url = server.url(&format!("/api/runs/{}", failed["id"]));
    let error = failed["error"].as_str().unwrap();
    assert!(
        error.contains("fatal: model file missing") && error.contains("2 time(s) in a row"),
        "{error}"
    );
    assert_eq!(failed["step"], 1, "{failed}");
    std::fs::remove_file(&bug).unwrap();
    let resp = common::post_json(&client, format!("{url}/resume"), Value::Null).await;
    assert_eq!(resp.status(), 202);
    common::wait_for(
        async || common::get_json(&client, &url).await["status"] == "finished",
        "the resumed run",
    )
    .await;
    let molecules = common::get_json(&client, format!("{url}/molecules?limit=1000")).await;
    let molecules = molecules.as_array().unwrap();
    assert_eq!(molecules.len(), 4 * 4);
    let valid = molecules.iter().filter(|m| m["smiles"] != "");
    assert_each_scored_once(&log, valid.map(|m| m["smiles"].as_str().unwrap()));
    assert!(server.terminate());
}

/// tests/scorers/http_scorer.py on a free loopback port, killed when dropped.
struct HttpScorerProcess {
    child: std::process::Child,
    url: String,
}

impl HttpScorerProcess {
    fn start(log: &Path, args: &[&str]) -> Self {
        use std::io::BufRead;
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scorers/http_scorer.py");
        let mut child = std::process::Command::new("python3")
            .arg(script)
            .arg(log)
            .args(args)
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut port = String::new();
        std::io::BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut port)
            .unwrap();
        let url = format!("http://127.0.0.1:{}/score", port.trim());
        HttpScorerProcess { child, url }
    }
}

impl Drop for HttpScorerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn http_objective(dir: &Path, keys: &str) -> String {
    let path = dir.join("objective.toml");
    std::fs::write(
        &path,
        format!("[[component]]\nname = \"ext\"\nkind = \"http\"\n{keys}\n"),
    )
    .unwrap();
    path.display().to_string()
}

#[test]
fn an_endpoint_that_fails_then_succeeds_is_retried_with_backoff_and_nothing_is_lost() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("scored.txt");
    let scorer = HttpScorerProcess::start(&log, &["--fail-first", "2"]);
    let objective = http_objective(
        dir.path(),
        &format!("url = {:?}\nmax_failures = 4", scorer.url),
    );
    let out = dir.path().join("run");
    let (err, ok) = train(&proxy, &objective, &out);
    assert!(ok, "{err}");
    assert_eq!(err.matches("sending the request again").count(), 2, "{err}");
    assert!(err.contains("HTTP 500"), "{err}");
    let samples = common::read_jsonl(&out, "samples.jsonl");
    assert_eq!(samples.len(), STEPS * BATCH);
    let valid = samples.iter().filter(|s| s["smiles"] != "");
    assert_each_scored_once(&log, valid.map(|s| s["smiles"].as_str().unwrap()));
    assert_counted(&out);
}

/// A request backing off holds no place under the component's concurrency limit: with concurrency
/// 1 and the endpoint's first reply a 500, a second call scoring at once (as the pipeline's next
/// batch does) is answered during the first's backoff (at least 0.125 s), before the retry. The
/// second call starts once the endpoint has answered the first request, so that the whole backoff
/// is its margin.
#[test]
fn a_request_backing_off_leaves_its_place_to_another() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("scored.txt");
    let scorer = HttpScorerProcess::start(&log, &["--fail-first", "1"]);
    let http = fragflow::reward::HttpScorer::new(
        "ext",
        fragflow::reward::HttpSettings {
            url: scorer.url.clone(),
            timeout: std::time::Duration::from_secs(30),
            max_failures: 3,
            concurrency: 1,
            max_batch: 1,
            token_env: None,
        },
    );
    std::thread::scope(|scope| {
        let first = scope.spawn(|| http.score(&["C".to_owned()]));
        let answered = log.with_extension("txt.requests");
        common::wait_until(
            "the endpoint's first answer",
            std::time::Duration::from_secs(30),
            std::time::Duration::from_millis(1),
            || answered.exists(),
        );
        let second = scope.spawn(|| http.score(&["CC".to_owned()]));
        assert!(first.join().unwrap().is_ok());
        assert!(second.join().unwrap().is_ok());
    });
    assert_eq!(std::fs::read_to_string(&log).unwrap(), "CC\nC\n");
}

#[test]
fn an_endpoint_gets_at_most_its_concurrency_and_every_molecule_once() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("scored.txt");
    let scorer = HttpScorerProcess::start(&log, &["--delay", "0.5"]);
    let objective = http_objective(
        dir.path(),
        &format!("url = {:?}\nconcurrency = 3\nmax_batch = 4", scorer.url),
    );
    let input: Vec<String> = (1..=40).map(|n| "C".repeat(n)).collect();
    let (out, err, ok) = fragflow(
        &[
            "score",
            "--objective",
            &objective,
            "--proxy",
            proxy.to_str().unwrap(),
        ],
        &(input.join("\n") + "\n"),
    );
    assert!(ok, "{err}");
    let lines: Vec<Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 40);
    for (n, line) in lines.iter().enumerate() {
        let expected = ((n + 1) as f64 / 50.0).min(1.0);
        assert_eq!(line["components"]["ext"]["raw"], expected, "{line}");
    }
    assert_each_scored_once(&log, input.iter().map(String::as_str));
    // Ten requests of 4, 0.5 s each: three in flight at a time, never more.
    let most = std::fs::read_to_string(dir.path().join("scored.txt.inflight")).unwrap();
    assert_eq!(most, "3");
}

/// The bearer token of an `http` component is read from the server's environment, sent to the
/// endpoint, and found nowhere else: not in the database, the run's files, the server's log, the
/// API's responses or the dashboard. A wrong token fails the run at once (HTTP 401 is not retried).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_endpoints_token_is_sent_and_never_stored_or_shown() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let token = format!("tok-{}-secret", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("scored.txt");
    let scorer = HttpScorerProcess::start(&log, &["--token", &token]);
    let mut command = common::Server::command(dir.path(), "127.0.0.1:0");
    command
        .arg("--proxy")
        .arg(&proxy)
        .arg("--allow-external-scorers")
        .env("FRAGFLOW_SCORER_TOKEN", &token)
        .env("FRAGFLOW_SCORER_WRONG", "not-the-token");
    let server = common::Server::spawn(command);
    let client = reqwest::Client::new();
    let objective = |variable: &str| {
        serde_json::json!({"component": [{"name": "ext", "kind": "http", "url": scorer.url,
            "token_env": variable, "max_failures": 5}]})
    };
    let mut body = common::tiny_run(3);
    body["objective"] = objective("FRAGFLOW_SCORER_TOKEN");
    let run = common::finished_run(&client, &server, body).await;
    let id = run["id"].as_i64().unwrap();
    assert!(std::fs::read_to_string(&log).unwrap().lines().count() > 0);

    let mut wrong = common::tiny_run(3);
    wrong["objective"] = objective("FRAGFLOW_SCORER_WRONG");
    // Another version: the first run's verdicts, cached, would spare it the endpoint.
    wrong["objective"]["component"][0]["version"] = "2".into();
    let error = common::failed_run(&client, &server, wrong).await["error"].to_string();
    assert!(
        error.contains("HTTP 401") && error.contains("1 time(s)"),
        "{error}"
    );
    // Another process's secrets are out of an objective's reach.
    let mut greedy = common::tiny_run(1);
    greedy["objective"] = objective("FRAGFLOW_TOKEN");
    let resp = common::post_json(&client, server.url("/api/runs"), greedy).await;
    assert_eq!(resp.status(), 400);

    let mut shown = String::new();
    for path in [
        "/".to_owned(),
        "/api/runs".to_owned(),
        format!("/api/runs/{id}"),
        format!("/api/runs/{id}/molecules"),
        format!("/api/runs/{id}/metrics"),
        "/api/openapi.json".to_owned(),
    ] {
        shown.push_str(
            &reqwest::get(server.url(&path))
                .await
                .unwrap()
                .text()
                .await
                .unwrap(),
        );
    }
    assert!(
        shown.contains("FRAGFLOW_SCORER_TOKEN"),
        "the variable's name is shown"
    );
    let server_log = server.stderr();
    assert!(server.terminate());
    assert!(!server_log.contains(&token), "{server_log}");
    let mut stored = Vec::new();
    for entry in walk(dir.path()) {
        if entry != log {
            stored.push((entry.clone(), std::fs::read(&entry).unwrap()));
        }
    }
    let needle = token.as_bytes();
    for (path, bytes) in &stored {
        assert!(
            !bytes.windows(needle.len()).any(|w| w == needle),
            "the token is in {}",
            path.display()
        );
    }
    assert!(!shown.contains(&token));
}

/// Every file under `dir`.
fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            files.extend(walk(&path));
        } else {
            files.push(path);
        }
    }
    files
}

/// The score cache (`--score-cache`, the service's database): a second run that samples the same
/// molecules (the same seed) calls the scorer for none of them and counts them all as cached;
/// changing the component's `version` makes it a new scorer, asked afresh.
#[test]
fn the_score_cache_serves_later_runs_until_the_version_changes() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("scored.txt");
    let objective = objective(dir.path(), &[log.to_str().unwrap()], 30.0, 3);
    let db = dir.path().join("scores.sqlite");
    let run = |name: &str, objective: &str| {
        let out = dir.path().join(name);
        let cache = ["--score-cache", db.to_str().unwrap()];
        let (err, ok) = train_with(&proxy, objective, &out, STEPS, &cache);
        assert!(ok, "{name}: {err}");
        out
    };
    let first = run("first", &objective);
    let lines = || std::fs::read_to_string(&log).unwrap().lines().count();
    let called = lines();
    assert!(called > 0);
    assert_counted(&first);
    let second = run("second", &objective);
    assert_eq!(lines(), called, "the second run called the scorer");
    let metrics = common::read_jsonl(&second, "metrics.jsonl");
    assert!(
        metrics.iter().all(|m| m["oracle_fresh"] == 0),
        "{metrics:?}"
    );
    assert_eq!(
        common::read_jsonl(&first, "samples.jsonl"),
        common::read_jsonl(&second, "samples.jsonl"),
        "cached scores are the scorer's"
    );
    let text = std::fs::read_to_string(&objective).unwrap() + "version = \"2\"\n";
    let versioned = dir.path().join("objective-v2.toml");
    std::fs::write(&versioned, text).unwrap();
    run("third", versioned.to_str().unwrap());
    assert_eq!(lines(), 2 * called, "a new version is a new scorer");
}

/// `--pipeline` with an external scorer: a scoring thread scores batch k + 1 while k is learned
/// (each batch's `policy_lag` says how stale its sampler was: 0, 1, then 2), and nothing changes
/// in what is scored: every molecule once, every verdict counted, the budget exact.
#[test]
fn a_pipelined_run_scores_ahead_and_keeps_the_budget() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("scored.txt");
    let objective = objective(dir.path(), &[log.to_str().unwrap()], 30.0, 3);
    let out = dir.path().join("run");
    let (err, ok) = train_with(&proxy, &objective, &out, 5, &["--pipeline"]);
    assert!(ok, "{err}");
    let metrics = common::read_jsonl(&out, "metrics.jsonl");
    let lags: Vec<u64> = metrics
        .iter()
        .map(|m| m["policy_lag"].as_u64().unwrap())
        .collect();
    assert_eq!(lags, [0, 1, 2, 2, 2]);
    let samples = common::read_jsonl(&out, "samples.jsonl");
    assert_eq!(samples.len(), 5 * BATCH);
    let valid = samples.iter().filter(|s| s["smiles"] != "");
    assert_each_scored_once(&log, valid.map(|s| s["smiles"].as_str().unwrap()));
    assert_counted(&out);

    let budgeted = dir.path().join("budgeted");
    let (err, ok) = train_with(
        &proxy,
        &objective,
        &budgeted,
        50,
        &["--pipeline", "--max-oracle-calls", "20"],
    );
    assert!(ok, "{err}");
    let last = common::read_jsonl(&budgeted, "metrics.jsonl")
        .pop()
        .unwrap();
    assert_eq!(last["unique_molecules"], 20, "{last}");
}

/// A pipelined run stopped (SIGTERM) after step k has a batch ahead being scored, or scored (the
/// scorer is slow: one always is); it finishes those verdicts, asks for no more, and keeps them in
/// its own directory (scores.sqlite, without `--score-cache`), so that `--resume`, which samples
/// those batches again, asks the scorer for none of them: over both processes every molecule is
/// scored once.
#[test]
fn a_stopped_pipelined_run_keeps_what_it_scored_ahead() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("scored.txt");
    let objective = objective(dir.path(), &[log.to_str().unwrap(), "slow"], 30.0, 3);
    let out = dir.path().join("run");
    let steps = 40;
    let (steps_text, batch) = (steps.to_string(), BATCH.to_string());
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_fragflow"))
        .args(["train", "--objective", &objective, "--steps", &steps_text])
        .args(["--batch-size", &batch, "--max-frags", "3", "--pipeline"])
        .args([
            "--out",
            out.to_str().unwrap(),
            "--proxy",
            proxy.to_str().unwrap(),
        ])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let metrics = out.join("metrics.jsonl");
    let learned = || std::fs::read_to_string(&metrics).map_or(0, |m| m.lines().count());
    common::wait_until(
        "two steps learned",
        std::time::Duration::from_secs(120),
        std::time::Duration::from_millis(20),
        || learned() >= 2,
    );
    // A stopped run exits 1 ("stopped by a signal ..., continue with --resume"), checkpointed.
    assert_eq!(common::terminate(&mut child).code(), Some(1));
    let stopped_at = common::read_jsonl(&out, "samples.jsonl");
    assert!(
        stopped_at.len() < steps * BATCH,
        "the run ended before the stop"
    );
    let kept: std::collections::BTreeSet<&str> = stopped_at
        .iter()
        .map(|s| s["smiles"].as_str().unwrap())
        .collect();
    let scored = std::fs::read_to_string(&log).unwrap();
    assert!(
        scored.lines().any(|s| !kept.contains(s)),
        "no molecule was scored ahead of the stop"
    );
    assert!(out.join("scores.sqlite").is_file());
    let resume = [
        "train",
        "--resume",
        out.to_str().unwrap(),
        "--proxy",
        proxy.to_str().unwrap(),
    ];
    let (_, err, ok) = fragflow(&resume, "");
    assert!(ok, "{err}");
    let samples = common::read_jsonl(&out, "samples.jsonl");
    assert_eq!(samples.len(), steps * BATCH);
    let valid = samples.iter().filter(|s| s["smiles"] != "");
    assert_each_scored_once(&log, valid.map(|s| s["smiles"].as_str().unwrap()));
}

/// A pipelined run over an endpoint: two batches' requests may be out at once (the next batch's
/// start while this one's last are answered), yet the component's concurrency holds across them,
/// and every molecule is still sent once.
#[test]
fn a_pipelined_run_keeps_an_endpoints_concurrency_across_batches() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("scored.txt");
    let scorer = HttpScorerProcess::start(&log, &["--delay", "0.2"]);
    let objective = http_objective(
        dir.path(),
        &format!("url = {:?}\nconcurrency = 3\nmax_batch = 1", scorer.url),
    );
    let out = dir.path().join("run");
    let (err, ok) = train_with(&proxy, &objective, &out, 6, &["--pipeline"]);
    assert!(ok, "{err}");
    let samples = common::read_jsonl(&out, "samples.jsonl");
    assert_eq!(samples.len(), 6 * BATCH);
    let valid = samples.iter().filter(|s| s["smiles"] != "");
    assert_each_scored_once(&log, valid.map(|s| s["smiles"].as_str().unwrap()));
    assert_counted(&out);
    let most = std::fs::read_to_string(dir.path().join("scored.txt.inflight")).unwrap();
    assert_eq!(most, "3");
}
