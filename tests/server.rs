//! The service over real HTTP on 127.0.0.1: the `fragflow serve` binary on a random port, driven with
//! reqwest. A short run followed live, streams resumed with Last-Event-ID, sampling, a score job; a
//! server killed with SIGKILL mid-run and mid-job; a table of malformed requests.

mod common;

use std::time::Duration;

use common::{get_as, read_events, tiny_run, wait_for, Server};

use serde_json::{json, Value};

async fn all_molecules(client: &reqwest::Client, server: &Server, run: i64) -> Vec<Value> {
    let url = server.url(&format!("/api/runs/{run}/molecules?limit=1000"));
    get_as(client, url).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_run_streams_what_the_database_holds_and_streams_resume_without_gaps() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &proxy, &[]);
    let client = reqwest::Client::new();
    let run: Value = client
        .post(server.url("/api/runs"))
        .json(&tiny_run(8))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let id = run["id"].as_i64().unwrap();
    assert_eq!(run["status"], "queued");
    let events_url = server.url(&format!("/api/runs/{id}/events"));
    // Mid-run: the first connection leaves after a few events, the second resumes from the last id
    // it saw and follows the run to its end.
    let first = read_events(&client, &events_url, None, 6).await;
    let running: Value = get_as(&client, server.url(&format!("/api/runs/{id}"))).await;
    let second = read_events(
        &client,
        &events_url,
        Some(first.last().unwrap().0),
        usize::MAX,
    )
    .await;
    let events = read_events(&client, &events_url, None, usize::MAX).await;
    assert_ne!(
        running["status"], "finished",
        "the reconnection happened mid-run"
    );
    assert_eq!([first, second].concat(), events, "no gap, no duplicate");
    let statuses: Vec<&str> = events
        .iter()
        .filter(|e| e.1 == "status")
        .map(|e| e.2["status"].as_str().unwrap())
        .collect();
    assert_eq!(statuses, ["queued", "running", "finished"]);
    assert!(events.windows(2).all(|w| w[0].0 < w[1].0), "ids increase");
    assert_eq!(events.iter().filter(|e| e.1 == "metrics").count(), 8);
    // Every streamed molecule is in the database and vice versa.
    let key = |v: &Value| {
        (
            v["step"].as_i64().unwrap(),
            v["seq"].as_i64().unwrap(),
            v["smiles"].as_str().unwrap().to_owned(),
        )
    };
    let mut streamed: Vec<_> = events
        .iter()
        .filter(|e| e.1 == "molecule")
        .map(|e| key(&e.2))
        .collect();
    let mut stored: Vec<_> = all_molecules(&client, &server, id)
        .await
        .iter()
        .map(key)
        .collect();
    streamed.sort();
    stored.sort();
    assert_eq!(streamed.len(), 32);
    assert_eq!(streamed, stored);
    // Reconnecting after any event replays exactly the rest.
    for cut in [0, 5, events.len() / 2, events.len() - 2] {
        let rest = read_events(&client, &events_url, Some(events[cut].0), usize::MAX).await;
        assert_eq!(
            rest,
            events[cut + 1..].to_vec(),
            "after event {}",
            events[cut].0
        );
    }
    // The progress stream of all runs: this run's status and metrics events, nothing else, each
    // with its run; it stays open, so it is read for as many events as there are.
    let progress: Vec<(i64, String, Value)> = events
        .iter()
        .filter(|e| e.1 == "status" || e.1 == "metrics")
        .map(|(n, kind, data)| {
            let mut data = data.clone();
            data["run"] = json!(id);
            (*n, kind.clone(), data)
        })
        .collect();
    let progress_url = server.url("/api/events");
    let open_stream = |after, count| {
        let read = read_events(&client, &progress_url, after, count);
        async move {
            tokio::time::timeout(Duration::from_secs(120), read)
                .await
                .expect("hang guard: the progress stream sent every event within 120 s")
        }
    };
    assert_eq!(open_stream(None, progress.len()).await, progress);
    let after = progress[4].0;
    let rest = open_stream(Some(after), progress.len() - 5).await;
    assert_eq!(rest, progress[5..].to_vec(), "resumes after event {after}");
    // Sampling from the finished run's checkpoint.
    let samples: Vec<Value> = client
        .post(server.url(&format!("/api/runs/{id}/sample")))
        .json(&json!({"n": 3}))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(samples.len(), 3);
    assert!(samples
        .iter()
        .all(|s| s["tree"]["frags"].is_array() && s["step"] == 8));
    // A score job: one result per input, in order, errors included.
    let inputs = ["CCO", "not a molecule", "c1ccccc1O", "C1CC", "O=C=O"];
    let job: Value = client
        .post(server.url("/api/jobs"))
        .json(&json!({"kind": "score", "smiles": inputs}))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let job_url = server.url(&format!("/api/jobs/{}", job["id"]));
    wait_for(
        async || {
            let j: Value = get_as(&client, &job_url).await;
            j["status"] == "finished"
        },
        "the score job",
    )
    .await;
    let results: Vec<Value> = get_as(&client, format!("{job_url}/results")).await;
    assert_eq!(results.len(), inputs.len());
    for (i, (r, input)) in results.iter().zip(inputs).enumerate() {
        assert_eq!(
            (r["index"].as_u64(), r["input"].as_str()),
            (Some(i as u64), Some(input))
        );
        assert_eq!(r["error"].is_string(), i == 1 || i == 3, "{r}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn nothing_acknowledged_is_lost_when_the_server_is_killed() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let client = reqwest::Client::new();
    let server = Server::start(dir.path(), &proxy, &[]);
    let run: Value = client
        .post(server.url("/api/runs"))
        .json(&tiny_run(40))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let id = run["id"].as_i64().unwrap();
    let run_url = server.url(&format!("/api/runs/{id}"));
    wait_for(
        async || {
            let r: Value = get_as(&client, &run_url).await;
            r["step"].as_i64().unwrap() >= 3
        },
        "three steps",
    )
    .await;
    let before = all_molecules(&client, &server, id).await;
    server.kill();
    assert!(before.len() < 40 * 4, "the run was still going when killed");

    // A job killed mid-way too.
    let server = Server::start(dir.path(), &proxy, &[]);
    let smiles: Vec<String> = (0..3000).map(|i| "C".repeat(1 + i % 12)).collect();
    let job: Value = client
        .post(server.url("/api/jobs"))
        .json(&json!({"kind": "score", "smiles": smiles}))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let job_path = format!("/api/jobs/{}", job["id"]);
    wait_for(
        async || {
            let j: Value = get_as(&client, server.url(&job_path)).await;
            j["done"].as_i64().unwrap() >= 64
        },
        "the first results",
    )
    .await;
    let partial: Vec<Value> = get_as(
        &client,
        server.url(&format!("{job_path}/results?limit=1000")),
    )
    .await;
    server.kill();
    assert!(partial.len() < 3000, "the job was still going when killed");

    let server = Server::start(dir.path(), &proxy, &[]);
    wait_for(
        async || {
            let r: Value = get_as(&client, server.url(&format!("/api/runs/{id}"))).await;
            let j: Value = get_as(&client, server.url(&job_path)).await;
            r["status"] == "finished" && j["status"] == "finished"
        },
        "the run and the job to finish after the restart",
    )
    .await;
    let after = all_molecules(&client, &server, id).await;
    assert_eq!(after.len(), 40 * 4, "every step's molecules, once");
    for m in &before {
        assert!(after.contains(m), "acknowledged molecule lost: {m}");
    }
    let mut results = Vec::new();
    for offset in (0..3000).step_by(1000) {
        let page: Vec<Value> = get_as(
            &client,
            server.url(&format!("{job_path}/results?limit=1000&offset={offset}")),
        )
        .await;
        results.extend(page);
    }
    assert_eq!(results.len(), 3000);
    assert!(results
        .iter()
        .enumerate()
        .all(|(i, r)| r["index"] == i as u64));
    assert_eq!(&results[..partial.len()], &partial[..]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_checkpoints_runs_as_interrupted_and_a_restart_continues_them() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let client = reqwest::Client::new();
    let server = Server::start(dir.path(), &proxy, &[]);
    let run: Value = client
        .post(server.url("/api/runs"))
        .json(&tiny_run(30))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let id = run["id"].as_i64().unwrap();
    wait_for(
        async || {
            let r: Value = get_as(&client, server.url(&format!("/api/runs/{id}"))).await;
            r["step"].as_i64().unwrap() >= 2
        },
        "two steps",
    )
    .await;
    assert!(server.terminate(), "a clean exit after SIGTERM");
    let server = Server::start(dir.path(), &proxy, &[]);
    let run_url = server.url(&format!("/api/runs/{id}"));
    wait_for(
        async || {
            let r: Value = get_as(&client, &run_url).await;
            r["status"] == "finished"
        },
        "the continued run",
    )
    .await;
    let events = read_events(
        &client,
        &server.url(&format!("/api/runs/{id}/events")),
        None,
        usize::MAX,
    )
    .await;
    let statuses: Vec<&str> = events
        .iter()
        .filter(|e| e.1 == "status")
        .map(|e| e.2["status"].as_str().unwrap())
        .collect();
    assert_eq!(
        statuses,
        ["queued", "running", "interrupted", "running", "finished"]
    );
    assert_eq!(all_molecules(&client, &server, id).await.len(), 30 * 4);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_requests_get_json_errors_and_the_server_keeps_serving() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(
        dir.path(),
        &proxy,
        &["--token", "s3cret", "--max-body-bytes", "4096"],
    );
    let client = reqwest::Client::new();
    let auth = "Bearer s3cret";
    let huge = format!(
        "{{\"kind\": \"score\", \"smiles\": [\"{}\"]}}",
        "C".repeat(10_000)
    );
    // (method, path, body, authorised, expected status)
    let cases: Vec<(&str, String, Option<String>, bool, u16)> = vec![
        ("POST", "/api/runs".into(), Some("{".into()), true, 400),
        ("POST", "/api/runs".into(), Some("[]".into()), true, 422),
        ("POST", "/api/runs".into(), Some("{}".into()), true, 422),
        (
            "POST",
            "/api/runs".into(),
            Some(r#"{"algo": "ppo", "steps": 3}"#.into()),
            true,
            422,
        ),
        (
            "POST",
            "/api/runs".into(),
            Some(r#"{"algo": "pcl", "steps": -3}"#.into()),
            true,
            422,
        ),
        (
            "POST",
            "/api/runs".into(),
            Some(r#"{"algo": "pcl", "steps": 0}"#.into()),
            true,
            400,
        ),
        (
            "POST",
            "/api/runs".into(),
            Some(r#"{"algo": "pcl", "steps": 1000000}"#.into()),
            true,
            400,
        ),
        (
            "POST",
            "/api/runs".into(),
            Some(r#"{"algo": "pcl", "steps": "ten"}"#.into()),
            true,
            422,
        ),
        (
            "POST",
            "/api/runs".into(),
            Some(r#"{"algo": "pcl", "steps": 3, "alpha": -1}"#.into()),
            true,
            400,
        ),
        (
            "POST",
            "/api/runs".into(),
            Some(r#"{"algo": "pcl", "steps": 3, "batch_size": 0}"#.into()),
            true,
            400,
        ),
        (
            "POST",
            "/api/runs".into(),
            Some(r#"{"algo": "pcl", "steps": 3, "batch_size": 100000}"#.into()),
            true,
            400,
        ),
        (
            "POST",
            "/api/runs".into(),
            Some(r#"{"algo": "tb", "steps": 3, "decoupled": true}"#.into()),
            true,
            400,
        ),
        (
            "POST",
            "/api/runs".into(),
            Some(r#"{"algo": "pcl", "steps": 3, "max_frags": 12}"#.into()),
            true,
            400,
        ),
        (
            "POST",
            "/api/runs".into(),
            Some(r#"{"algo": "pcl", "steps": 3, "colour": "red"}"#.into()),
            true,
            422,
        ),
        (
            "POST",
            "/api/runs".into(),
            Some(r#"{"algo": "pcl", "steps": 3}"#.into()),
            false,
            401,
        ),
        (
            "POST",
            "/api/jobs".into(),
            Some(r#"{"kind": "score", "smiles": ["CCO"]}"#.into()),
            false,
            401,
        ),
        ("POST", "/api/jobs".into(), Some(huge), true, 413),
        (
            "POST",
            "/api/jobs".into(),
            Some(r#"{"kind": "score", "smiles": []}"#.into()),
            true,
            400,
        ),
        (
            "POST",
            "/api/jobs".into(),
            Some(r#"{"kind": "score", "smiles": "CCO"}"#.into()),
            true,
            422,
        ),
        (
            "POST",
            "/api/jobs".into(),
            Some(r#"{"kind": "dance"}"#.into()),
            true,
            422,
        ),
        (
            "POST",
            "/api/jobs".into(),
            Some(r#"{"kind": "evaluate", "run": 999, "n": 5}"#.into()),
            true,
            404,
        ),
        (
            "POST",
            "/api/jobs".into(),
            Some(r#"{"kind": "evaluate", "run": 1, "n": 0}"#.into()),
            true,
            400,
        ),
        ("GET", "/api/runs/999".into(), None, true, 404),
        ("GET", "/api/runs/abc".into(), None, true, 400),
        ("GET", "/api/runs/999/events".into(), None, true, 404),
        ("GET", "/api/runs/999/molecules".into(), None, true, 404),
        ("GET", "/api/runs/999/modes".into(), None, true, 404),
        ("POST", "/api/runs/999/stop".into(), None, true, 404),
        ("POST", "/api/runs/999/resume".into(), None, true, 404),
        (
            "POST",
            "/api/runs/999/sample".into(),
            Some(r#"{"n": 3}"#.into()),
            true,
            404,
        ),
        ("GET", "/api/jobs/999".into(), None, true, 404),
        ("GET", "/api/jobs/999/results".into(), None, true, 404),
        ("GET", "/api/nowhere".into(), None, true, 404),
        ("GET", "/api/depict?smiles=C1CC".into(), None, true, 400),
        ("GET", "/api/depict".into(), None, true, 400),
    ];
    assert!(cases.len() >= 30);
    for (method, path, body, authorised, expected) in &cases {
        let mut req = client.request(method.parse().unwrap(), server.url(path));
        if *authorised {
            req = req.header("Authorization", auth);
        }
        if let Some(b) = body {
            req = req
                .header("Content-Type", "application/json")
                .body(b.clone());
        }
        let resp = req.send().await.unwrap();
        let status = resp.status().as_u16();
        let text = resp.text().await.unwrap();
        assert_eq!(status, *expected, "{method} {path} {body:?}: {text}");
        let value: Value = serde_json::from_str(&text)
            .unwrap_or_else(|_| panic!("{method} {path}: not JSON: {text}"));
        assert!(
            value["error"].is_string() && value["detail"].is_string(),
            "{text}"
        );
    }
    // Still serving, and a valid run with the token is accepted; listing needs no token.
    let health = client.get(server.url("/api/health")).send().await.unwrap();
    assert_eq!(health.status(), 200);
    let ok = client
        .post(server.url("/api/runs"))
        .header("Authorization", auth)
        .json(&tiny_run(1))
        .send()
        .await
        .unwrap();
    assert_eq!(ok.status(), 201);
    let runs: Vec<Value> = get_as(&client, server.url("/api/runs")).await;
    assert_eq!(runs.len(), 1);
}
