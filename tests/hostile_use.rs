//! The service under hostile and careless use, over real HTTP: an input that would hold a worker
//! for good is refused in its place, a job is cancelled between items, a shutdown ends the open
//! streams and interrupts the runs, names are bounded, CSV cells never run as formulas, and a
//! restart without weights shows no run as running.

mod common;

use common::{finished_job, get_json, long_run, post_json, tiny_run, wait_for, Server};
use serde_json::{json, Value};

/// A job's results as JSON, in input order.
async fn results(client: &reqwest::Client, server: &Server, job: i64) -> Vec<Value> {
    get_json(
        client,
        server.url(&format!("/api/jobs/{job}/results?limit=1000")),
    )
    .await
    .as_array()
    .unwrap()
    .clone()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_oversized_smiles_is_an_error_in_its_place_and_the_next_job_runs() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &proxy, &[]);
    let client = reqwest::Client::new();
    // 100,000 carbons took RDKit over 11 minutes; 500 carbons parse, but are over the atom limit.
    let job = finished_job(
        &client,
        &server,
        json!({"kind": "score", "smiles": ["C".repeat(100_000), "C".repeat(500), "CCO"]}),
    )
    .await;
    let rows = results(&client, &server, job).await;
    assert_eq!(rows.len(), 3);
    let error = rows[0]["error"].as_str().unwrap();
    assert!(
        error.contains("SMILES of 100000 characters") && error.contains("at most 500"),
        "{error}"
    );
    assert!(
        rows[0]["input"].as_str().unwrap().len() == 100_000,
        "the input is kept whole"
    );
    let error = rows[1]["error"].as_str().unwrap();
    assert!(
        error.contains("500 heavy atoms") && error.contains("at most 150"),
        "{error}"
    );
    assert_eq!(rows[2]["smiles"], "CCO");
    // The next job runs.
    let next = finished_job(
        &client,
        &server,
        json!({"kind": "score", "smiles": ["c1ccccc1"]}),
    )
    .await;
    assert_eq!(
        results(&client, &server, next).await[0]["smiles"],
        "c1ccccc1"
    );
    // The depiction and the molecule view refuse the same input with a 400 that says why.
    let resp = client
        .get(server.url("/api/depict"))
        .query(&[("smiles", "C".repeat(501))])
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 400);
    let body: Value = resp.json().await.unwrap();
    assert!(
        body["detail"]
            .as_str()
            .unwrap()
            .contains("SMILES of 501 characters"),
        "{body}"
    );
}

/// A job of 1,000 items, 64 fast ones and then slow ones (500 carbons each: RDKit parses them before
/// the atom limit refuses them), cancelled once its first chunk is stored: it stops within its
/// second chunk, keeps its results, in order, and frees its slot for the next job.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cancelled_job_stops_between_items_and_keeps_its_results() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &proxy, &["--max-concurrent-jobs", "1"]);
    let client = reqwest::Client::new();
    let mut smiles = vec!["CCO".to_owned(); 64];
    smiles.extend(std::iter::repeat_n("C".repeat(500), 936));
    let job: Value = post_json(
        &client,
        server.url("/api/jobs"),
        json!({"kind": "score", "smiles": smiles}),
    )
    .await
    .json()
    .await
    .unwrap();
    let url = server.url(&format!("/api/jobs/{}", job["id"]));
    wait_for(
        async || get_json(&client, &url).await["done"].as_i64() >= Some(64),
        "the job's first chunk",
    )
    .await;
    let resp = client.post(format!("{url}/cancel")).send().await.unwrap();
    assert_eq!(resp.status(), 200);
    let cancelled: Value = resp.json().await.unwrap();
    assert_eq!(cancelled["status"], "cancelled");
    // With one job slot, the next job runs only once the cancelled one has let go of it.
    finished_job(
        &client,
        &server,
        json!({"kind": "score", "smiles": ["CCO"]}),
    )
    .await;
    let after = get_json(&client, &url).await;
    assert_eq!(after["status"], "cancelled", "{after}");
    let done = after["done"].as_i64().unwrap();
    assert!(
        (64..128).contains(&done),
        "stopped within its second chunk: {done} results"
    );
    let rows = results(&client, &server, job["id"].as_i64().unwrap()).await;
    let indices: Vec<i64> = rows.iter().map(|r| r["index"].as_i64().unwrap()).collect();
    assert_eq!(indices, (0..done).collect::<Vec<_>>());
    // Cancelling again, or deleting, a cancelled job is a conflict; an unknown job is not found.
    let again = client.delete(&url).send().await.unwrap();
    assert_eq!(again.status(), 409);
    let body: Value = again.json().await.unwrap();
    assert!(
        body["detail"].as_str().unwrap().contains("is cancelled"),
        "{body}"
    );
    let missing = client
        .post(server.url("/api/jobs/999999/cancel"))
        .send()
        .await
        .unwrap();
    assert_eq!(missing.status(), 404);
}

/// Follows an SSE stream until it ends; the names of its events, in order.
async fn event_names(client: reqwest::Client, url: String) -> Vec<String> {
    use futures_util::StreamExt;
    let resp = client.get(url).send().await.unwrap();
    assert_eq!(resp.status(), 200);
    let mut body = resp.bytes_stream();
    let mut text = String::new();
    while let Some(chunk) = body.next().await {
        text.push_str(&String::from_utf8_lossy(&chunk.unwrap()));
    }
    text.lines()
        .filter_map(|l| l.strip_prefix("event:"))
        .map(|e| e.trim().to_owned())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_ends_open_streams_and_interrupts_the_run() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &proxy, &[]);
    let client = reqwest::Client::new();
    let run_url = long_run(&client, &server, 2).await;
    // What every dashboard tab holds open, and a follower of the run.
    let progress = tokio::spawn(event_names(client.clone(), server.url("/api/events")));
    let followed = tokio::spawn(event_names(client.clone(), format!("{run_url}/events")));
    tokio::time::sleep(std::time::Duration::from_millis(500)).await;
    assert!(
        server.terminate(),
        "the server exits successfully on SIGTERM"
    );
    for (what, stream) in [("/api/events", progress), ("the run's events", followed)] {
        let names = tokio::time::timeout(std::time::Duration::from_secs(60), stream)
            .await
            .expect("hang guard: the stream ended within 60 s of the server's exit")
            .unwrap();
        assert_eq!(
            names.last().map(String::as_str),
            Some("shutdown"),
            "{what}: {names:?}"
        );
        assert!(names.iter().any(|n| n == "metrics"), "{what}: {names:?}");
    }
    // Restarted without weights, the run waits, interrupted at the step it checkpointed.
    let server = Server::spawn(Server::command_without_weights(dir.path()));
    let id = run_url.rsplit('/').next().unwrap();
    let run = get_json(&client, server.url(&format!("/api/runs/{id}"))).await;
    assert_eq!(run["status"], "interrupted", "{run}");
    assert!(run["step"].as_i64().unwrap() >= 2, "{run}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restart_without_weights_shows_no_run_running() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    // On PostgreSQL a killed server's run is taken back once its lease runs out: 1 s here.
    let lease = ["--lease-seconds", "1"];
    let server = Server::start(dir.path(), &proxy, &lease);
    let client = reqwest::Client::new();
    let run_url = long_run(&client, &server, 3).await;
    let id = run_url.rsplit('/').next().unwrap().to_owned();
    // Killed mid-run: its row still says `running`.
    server.kill();
    let mut command = Server::command_without_weights(dir.path());
    command.args(lease);
    let server = Server::spawn(command);
    let url = server.url(&format!("/api/runs/{id}"));
    wait_for(
        async || get_json(&client, &url).await["status"] != "running",
        "the killed run to be queued again",
    )
    .await;
    let run = get_json(&client, &url).await;
    assert_eq!(run["status"], "queued", "waiting for the weights: {run}");
    assert!(run["step"].as_i64().unwrap() >= 3, "{run}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn names_are_bounded_and_never_echoed_whole() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::spawn(Server::command_without_weights(dir.path()));
    let client = reqwest::Client::new();
    let study = |name: &str| json!({"toml": format!("name = \"{name}\"\nseeds = [0]\n[[methods]]\nname = \"tb\"\nalgo = \"tb\"\nsteps = 2\n")});
    for (name, needle) in [
        ("y".repeat(100_000), "(100000 characters)"),
        ("..".to_owned(), "not \".\" or \"..\""),
        (".".to_owned(), "the study's name must be"),
        ("a/b".to_owned(), "the study's name must be"),
    ] {
        let resp = post_json(&client, server.url("/api/studies"), study(&name)).await;
        assert_eq!(resp.status(), 400, "{}", name.len());
        let text = resp.text().await.unwrap();
        assert!(text.len() < 400, "the error echoes {} bytes", text.len());
        let body: Value = serde_json::from_str(&text).unwrap();
        let detail = body["detail"].as_str().unwrap();
        assert!(detail.contains(needle), "{detail}");
    }
    let mut long_name = tiny_run(3);
    long_name["name"] = json!("n".repeat(101));
    let resp = post_json(&client, server.url("/api/runs"), long_name).await;
    assert_eq!(resp.status(), 400);
    let text = resp.text().await.unwrap();
    assert!(
        text.len() < 400 && text.contains("(101 characters)"),
        "{text}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn csv_cells_never_run_as_formulas() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &proxy, &[]);
    let client = reqwest::Client::new();
    let inputs = ["=cmd|' /C calc'!A0", "+1+1", "-2+3", "@SUM(A1)", "CCO"];
    let job = finished_job(&client, &server, json!({"kind": "score", "smiles": inputs})).await;
    let text = client
        .get(server.url(&format!("/api/jobs/{job}/results?format=csv")))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let rows = common::csv_rows(&text)[1..].to_vec();
    let written: Vec<&str> = rows.iter().map(|r| r[1].as_str()).collect();
    assert_eq!(
        written,
        ["'=cmd|' /C calc'!A0", "'+1+1", "'-2+3", "'@SUM(A1)", "CCO"]
    );
    // Numbers stay numbers.
    let reward: f64 = rows[4][3].parse().unwrap();
    assert!(reward > 0.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn values_that_make_no_sense_are_refused_with_json_errors() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &proxy, &[]);
    let client = reqwest::Client::new();
    let refused = async |body: Value, needle: &str| {
        let resp = post_json(&client, server.url("/api/runs"), body.clone()).await;
        assert_eq!(resp.status(), 400, "{body}");
        let error: Value = resp.json().await.unwrap();
        let detail = error["detail"].as_str().unwrap();
        assert!(detail.contains(needle), "{body}: {detail}");
    };
    for threshold in [-1.0, 0.0, 1e30] {
        let mut body = tiny_run(3);
        body["mode_threshold"] = json!(threshold);
        refused(
            body,
            "mode_threshold is a flat reward: it must be in (0, 100]",
        )
        .await;
    }
    let mut body = tiny_run(3);
    body["alpha"] = json!(1e-320);
    refused(body, "alpha must be between 1e-6 and 1e6").await;
    // Trajectory balance has no α: one given for it is refused, not stored unused.
    refused(
        json!({"algo": "tb", "alpha": 0.5, "steps": 3}),
        "trajectory balance has no temperature: alpha needs algo pcl or sql",
    )
    .await;
    // A wrong field is told in words: the field and what it must be, no line and column.
    let mut body = tiny_run(3);
    body["steps"] = json!(-5);
    let resp = post_json(&client, server.url("/api/runs"), body).await;
    assert_eq!(resp.status(), 422);
    let error: Value = resp.json().await.unwrap();
    assert_eq!(
        error["detail"], "steps: must be a whole number, at least 0, got -5",
        "{error}"
    );
    // Resuming to more steps than any run may have is a bad request, not a conflict.
    let run = common::finished_run(&client, &server, tiny_run(2)).await;
    let resume = server.url(&format!("/api/runs/{}/resume", run["id"]));
    let resp = post_json(&client, &resume, json!({"steps": 100_001})).await;
    assert_eq!(resp.status(), 400);
    // Wrong fields are 422 there as in every JSON body; a body that is not JSON is 400.
    let resp = post_json(&client, &resume, json!({"steps": "many"})).await;
    assert_eq!(resp.status(), 422);
    let resp = client.post(&resume).body("{").send().await.unwrap();
    assert_eq!(resp.status(), 400);
    // An upload over the limit is refused with a JSON error like every other refusal.
    let resp = client
        .post(server.url("/api/proxy"))
        .header("content-type", "application/octet-stream")
        .body(vec![0u8; 17 << 20])
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 413);
    // The rest of the body was read and thrown away, and the connection is not reused.
    assert_eq!(resp.headers()["connection"], "close");
    let error: Value = resp.json().await.unwrap();
    assert_eq!(error["error"], "payload_too_large", "{error}");
    // Health says which weights file, never where it is.
    let health = get_json(&client, server.url("/api/health")).await;
    assert_eq!(health["proxy"]["status"], "ready", "{health}");
    assert!(health["proxy"].get("path").is_none(), "{health}");
    assert!(
        !health.to_string().contains(proxy.to_str().unwrap()),
        "{health}"
    );
}
