//! The service's contract with its users, over real HTTP: inputs taken whole or refused, CSV
//! exports that are the whole result, parameters implemented or refused, jobs beside training,
//! a service that starts without proxy weights and takes them by upload, and run management.

mod common;

use common::{
    finished_job, finished_run, get_json, long_run, post_json, tiny_run, wait_for, Server,
};
use serde_json::{json, Value};

fn csv_rows(text: &str) -> Vec<Vec<String>> {
    csv::ReaderBuilder::new()
        .has_headers(false)
        .from_reader(text.as_bytes())
        .records()
        .map(|r| r.unwrap().iter().map(str::to_owned).collect())
        .collect()
}

/// Defect 1: what RDKit alone reads as a prefix is each item's error, in its place; depict too.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn score_jobs_and_depictions_take_one_whole_smiles_or_refuse_it() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &proxy, &[]);
    let client = reqwest::Client::new();
    let inputs = [
        "c1ccccc1\u{0}O",
        "CCéO",
        "CC\u{a0}O",
        "CCO c1ccccc1",
        "CCO\tjunk",
        "CCO",
    ];
    let job = finished_job(&client, &server, json!({"kind": "score", "smiles": inputs})).await;
    let results = get_json(&client, server.url(&format!("/api/jobs/{job}/results"))).await;
    let results = results.as_array().unwrap();
    assert_eq!(results.len(), inputs.len());
    for (i, (r, input)) in results.iter().zip(inputs).enumerate() {
        assert_eq!(
            (r["index"].as_u64(), r["input"].as_str()),
            (Some(i as u64), Some(input))
        );
        if i < 5 {
            assert!(
                r["error"].is_string() && r.get("reward").is_none(),
                "{input:?} was scored: {r}"
            );
        }
    }
    assert_eq!(results[5]["smiles"], "CCO");
    let depict = client
        .get(server.url("/api/depict"))
        .query(&[("smiles", "CCO c1ccccc1")])
        .send()
        .await
        .unwrap();
    assert_eq!(depict.status(), 400);
    let depict = client
        .get(server.url("/api/depict?smiles=c1ccccc1O"))
        .send()
        .await
        .unwrap();
    assert_eq!(depict.headers()["content-type"], "image/svg+xml");
    assert_eq!(depict.headers()["x-content-type-options"], "nosniff");
    let policy = depict.headers()["content-security-policy"]
        .to_str()
        .unwrap();
    assert!(
        policy.contains("default-src 'none'") && !policy.contains("script"),
        "{policy}"
    );
    for page in ["/", "/api/docs"] {
        let resp = client.get(server.url(page)).send().await.unwrap();
        let policy = resp.headers()["content-security-policy"]
            .to_str()
            .unwrap()
            .to_owned();
        assert!(
            policy.contains("script-src 'self'") && !policy.contains("unsafe-inline"),
            "{policy}"
        );
        let html = resp.text().await.unwrap();
        assert!(!html.contains("<script>"), "{page} has an inline script");
    }
}

/// Defects 3 and 4: each job kind has its own CSV columns; CSV is the whole result, streamed, with
/// a file name; JSON pages carry the total.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn csv_exports_are_whole_with_each_kind_s_columns() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &proxy, &[]);
    let client = reqwest::Client::new();
    let smiles: Vec<String> = (0..1500).map(|i| "C".repeat(1 + i % 9)).collect();
    let job = finished_job(&client, &server, json!({"kind": "score", "smiles": smiles})).await;
    let resp = client
        .get(server.url(&format!("/api/jobs/{job}/results?format=csv")))
        .send()
        .await
        .unwrap();
    assert_eq!(
        resp.headers()["content-disposition"],
        format!("attachment; filename=\"job-{job}-results.csv\"")
    );
    let rows = csv_rows(&resp.text().await.unwrap());
    assert_eq!(
        rows[0],
        ["index", "input", "smiles", "reward", "proxy_raw", "error"]
    );
    assert_eq!(rows.len(), 1 + 1500, "every result, not a page");
    assert!(rows[1..]
        .iter()
        .enumerate()
        .all(|(i, r)| r[0] == i.to_string() && r[1] == smiles[i]));
    let page = client
        .get(server.url(&format!("/api/jobs/{job}/results")))
        .send()
        .await
        .unwrap();
    assert_eq!(page.headers()["x-total-count"], "1500");
    assert_eq!(page.json::<Vec<Value>>().await.unwrap().len(), 100);
    let window = client
        .get(server.url(&format!(
            "/api/jobs/{job}/results?format=csv&limit=3&offset=1498"
        )))
        .send()
        .await
        .unwrap();
    let rows = csv_rows(&window.text().await.unwrap());
    assert_eq!(
        rows.iter().map(|r| r[0].as_str()).collect::<Vec<_>>(),
        ["index", "1498", "1499"]
    );

    let run = finished_run(&client, &server, tiny_run(3)).await;
    let id = run["id"].as_i64().unwrap();
    let eval = finished_job(
        &client,
        &server,
        json!({"kind": "evaluate", "run": id, "n": 5}),
    )
    .await;
    let rows = csv_rows(
        &client
            .get(server.url(&format!("/api/jobs/{eval}/results?format=csv")))
            .send()
            .await
            .unwrap()
            .text()
            .await
            .unwrap(),
    );
    assert_eq!(
        rows[0],
        [
            "index",
            "step",
            "smiles",
            "reward",
            "proxy_raw",
            "num_frags",
            "traj_len"
        ]
    );
    assert_eq!(rows.len(), 6);
    for (i, r) in rows[1..].iter().enumerate() {
        assert_eq!(
            (r[0].as_str(), r[1].as_str()),
            (i.to_string().as_str(), "3"),
            "{r:?}"
        );
        assert!(
            r[5].parse::<usize>().unwrap() <= 3 && r[6].parse::<usize>().unwrap() >= 1,
            "{r:?}"
        );
    }

    // A run's molecules: the whole CSV by default, and its order and filters as in JSON.
    let all = csv_rows(
        &client
            .get(server.url(&format!("/api/runs/{id}/molecules.csv")))
            .send()
            .await
            .unwrap()
            .text()
            .await
            .unwrap(),
    );
    assert_eq!(all.len(), 1 + 3 * 4);
    let best = csv_rows(
        &client
            .get(server.url(&format!(
                "/api/runs/{id}/molecules.csv?order=reward&limit=2"
            )))
            .send()
            .await
            .unwrap()
            .text()
            .await
            .unwrap(),
    );
    let mut rewards: Vec<f64> = all[1..].iter().map(|r| r[3].parse().unwrap()).collect();
    rewards.sort_by(|a, b| b.total_cmp(a));
    let top: Vec<f64> = best[1..].iter().map(|r| r[3].parse().unwrap()).collect();
    assert_eq!(top, rewards[..2]);
    let page = client
        .get(server.url(&format!("/api/runs/{id}/molecules?limit=5")))
        .send()
        .await
        .unwrap();
    assert_eq!(page.headers()["x-total-count"], "12");
    assert_eq!(page.json::<Vec<Value>>().await.unwrap().len(), 5);
}

/// Defect 5: a short job does not wait for a training run to end.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_score_job_runs_beside_a_training_run() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &proxy, &[]);
    let client = reqwest::Client::new();
    let run_url = long_run(&client, &server, 0).await;
    finished_job(
        &client,
        &server,
        json!({"kind": "score", "smiles": ["CCO", "c1ccccc1"]}),
    )
    .await;
    // The job finished while the run, far from its 100,000 steps, still trains: it did not wait.
    assert_eq!(get_json(&client, &run_url).await["status"], "running");
}

/// `serve --device auto` computes where `/api/health` says: the GPU when libtorch sees one, else the CPU;
/// a run and a sample work there either way.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serve_device_auto_computes_on_the_device_health_names() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &proxy, &["--device", "auto"]);
    let client = reqwest::Client::new();
    let health = get_json(&client, server.url("/api/health")).await;
    let expected = if tch::Cuda::is_available() {
        "cuda:0"
    } else {
        "cpu"
    };
    assert_eq!(health["device"], expected, "{health}");
    let run = finished_run(&client, &server, tiny_run(2)).await;
    let samples: Value = post_json(
        &client,
        server.url(&format!("/api/runs/{}/sample", run["id"])),
        json!({"n": 3, "seed": 1}),
    )
    .await
    .json()
    .await
    .unwrap();
    assert_eq!(samples.as_array().map(Vec::len), Some(3), "{samples}");
    let plain_dir = tempfile::tempdir().unwrap();
    let plain = Server::start(plain_dir.path(), &proxy, &[]);
    assert_eq!(
        get_json(&client, plain.url("/api/health")).await["device"],
        "cpu"
    );
}

/// Defect 7: parameters are implemented or refused, the same way everywhere.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn query_parameters_filter_or_are_refused() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &proxy, &[]);
    let client = reqwest::Client::new();
    // A threshold low enough that the run finds modes.
    let mut body = tiny_run(4);
    body["mode_threshold"] = json!(0.05);
    let run = finished_run(&client, &server, body).await;
    let id = run["id"].as_i64().unwrap();
    assert_eq!(run["config"]["mode_threshold"], 0.05);
    let modes = get_json(
        &client,
        server.url(&format!("/api/runs/{id}/modes?threshold=0.05")),
    )
    .await;
    let modes = modes.as_array().unwrap();
    assert!(!modes.is_empty() && modes.iter().all(|m| m["threshold"] == 0.05));
    let all = get_json(&client, server.url(&format!("/api/runs/{id}/modes"))).await;
    assert!(all.as_array().unwrap().len() >= modes.len());

    let molecules = get_json(
        &client,
        server.url(&format!("/api/runs/{id}/molecules?limit=1000")),
    )
    .await;
    let molecules = molecules.as_array().unwrap();
    let url = format!("/api/runs/{id}/molecules?min_reward=0.2&step_from=2&step_to=3&limit=1000");
    let some = get_json(&client, server.url(&url)).await;
    let expected: Vec<&Value> = molecules
        .iter()
        .filter(|m| {
            let step = m["step"].as_i64().unwrap();
            m["reward"].as_f64().unwrap() >= 0.2 && (2..=3).contains(&step)
        })
        .collect();
    assert_eq!(
        some.as_array().unwrap().iter().collect::<Vec<_>>(),
        expected
    );

    let other = post_json(
        &client,
        server.url("/api/runs"),
        json!({"algo": "tb", "steps": 2, "batch_size": 2, "max_frags": 2}),
    )
    .await
    .json::<Value>()
    .await
    .unwrap();
    server_wait_finished(&client, &server, other["id"].as_i64().unwrap()).await;
    client
        .post(server.url(&format!("/api/runs/{}/resume", other["id"])))
        .json(&json!({"steps": 3}))
        .send()
        .await
        .unwrap();
    let finished = get_json(&client, server.url("/api/runs?status=finished")).await;
    assert!(finished
        .as_array()
        .unwrap()
        .iter()
        .all(|r| r["status"] == "finished"));
    for path in [
        format!("/api/runs/{id}/modes?threshold=0.3"),
        format!("/api/runs/{id}/modes?limit=3"),
        format!("/api/runs/{id}/metrics?foo=1"),
        format!("/api/runs/{id}/molecules?min_reward=abc"),
        format!("/api/runs/{id}?verbose=1"),
        "/api/runs?status=done".to_owned(),
        "/api/runs?colour=red".to_owned(),
        "/api/jobs?status=paused".to_owned(),
        "/api/health?x=1".to_owned(),
    ] {
        let resp = client.get(server.url(&path)).send().await.unwrap();
        assert_eq!(resp.status(), 400, "{path}");
        let body: Value = resp.json().await.unwrap();
        assert!(
            body["error"].is_string() && body["detail"].is_string(),
            "{path}: {body}"
        );
    }
}

async fn server_wait_finished(client: &reqwest::Client, server: &Server, id: i64) {
    let url = server.url(&format!("/api/runs/{id}"));
    wait_for(
        async || get_json(client, &url).await["status"] == "finished",
        "the run",
    )
    .await;
}

/// Defect 8: without weights the service starts, says so, refuses what needs them with the fix,
/// and takes them by upload (checked), after which a run launches: no restart.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_weights_the_service_starts_and_an_upload_enables_it() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let mut command = Server::command_without_weights(dir.path());
    command.args(["--token", "s3cret"]);
    let server = Server::spawn(command);
    let client = reqwest::Client::new();
    let health = get_json(&client, server.url("/api/health")).await;
    assert_eq!(health["proxy"]["status"], "missing", "{health}");
    assert_eq!(health["executes"], true, "{health}");
    assert!(health["proxy"]["fix"]
        .as_str()
        .unwrap()
        .contains("POST /api/proxy"));
    let auth = ("Authorization", "Bearer s3cret");
    let refused = client
        .post(server.url("/api/runs"))
        .header(auth.0, auth.1)
        .json(&tiny_run(2))
        .send()
        .await
        .unwrap();
    assert_eq!(refused.status(), 503);
    let body: Value = refused.json().await.unwrap();
    assert_eq!(body["error"], "proxy_missing");
    assert!(
        body["detail"]
            .as_str()
            .unwrap()
            .contains("fragflow proxy install"),
        "{body}"
    );
    let job = client
        .post(server.url("/api/jobs"))
        .header(auth.0, auth.1)
        .json(&json!({"kind": "score", "smiles": ["CCO"]}))
        .send()
        .await
        .unwrap();
    assert_eq!(job.status(), 503);

    let weights = std::fs::read(proxy.join("bengio2021flow_proxy.pkl.gz")).unwrap();
    let upload = |bytes: Vec<u8>, authorised: bool| {
        let mut req = client
            .post(server.url("/api/proxy"))
            .header("Content-Type", "application/octet-stream")
            .body(bytes);
        if authorised {
            req = req.header(auth.0, auth.1);
        }
        req.send()
    };
    assert_eq!(upload(weights.clone(), false).await.unwrap().status(), 401);
    let bad = upload(b"not the weights".to_vec(), true).await.unwrap();
    assert_eq!(bad.status(), 400);
    assert_eq!(
        get_json(&client, server.url("/api/proxy")).await["status"],
        "missing"
    );
    let ok = upload(weights, true).await.unwrap();
    assert_eq!(ok.status(), 200);
    assert_eq!(ok.json::<Value>().await.unwrap()["status"], "ready");
    assert!(dir
        .path()
        .join("cache/fragflow/proxy/best_params.pkl.gz")
        .is_file());
    let run: Value = client
        .post(server.url("/api/runs"))
        .header(auth.0, auth.1)
        .json(&tiny_run(2))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    server_wait_finished(&client, &server, run["id"].as_i64().unwrap()).await;
}

/// Defects 9 and 10: Location headers, one source of truth for steps, the config's own names,
/// neutral wording, names, tags, deletion, job listings, metrics and modes as CSV, 405 as JSON.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn runs_are_managed_as_users_expect() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let mut command = Server::command(dir.path(), "localhost:0");
    command
        .arg("--proxy")
        .arg(&proxy)
        .args(["--token", "s3cret"]);
    let server = Server::spawn(command);
    let client = reqwest::Client::new();
    // The Bearer scheme in any case.
    let auth = ("Authorization", "bEaReR s3cret");
    let mut body = tiny_run(2);
    body["name"] = json!("<b>first</b>");
    body["tags"] = json!(["sweep", "α=1"]);
    let resp = client
        .post(server.url("/api/runs"))
        .header(auth.0, auth.1)
        .json(&body)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 201);
    let location = resp.headers()["location"].to_str().unwrap().to_owned();
    let run: Value = resp.json().await.unwrap();
    let id = run["id"].as_i64().unwrap();
    assert_eq!(location, format!("/api/runs/{id}"));
    assert_eq!(
        (&run["name"], &run["tags"]),
        (&json!("<b>first</b>"), &json!(["sweep", "α=1"]))
    );
    server_wait_finished(&client, &server, id).await;
    let resumed: Value = client
        .post(server.url(&format!("/api/runs/{id}/resume")))
        .header(auth.0, auth.1)
        .json(&json!({"steps": 3}))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(
        (&resumed["steps"], &resumed["config"]["steps"]),
        (&json!(3), &json!(3))
    );
    server_wait_finished(&client, &server, id).await;
    // Sampling is bounded: of four large requests at once, two are served and the others refused.
    let sample = || {
        client
            .post(server.url(&format!("/api/runs/{id}/sample")))
            .header(auth.0, auth.1)
            .json(&json!({"n": 1000}))
            .send()
    };
    let statuses: Vec<u16> = futures_util::future::join_all((0..4).map(|_| sample()))
        .await
        .into_iter()
        .map(|r| r.unwrap().status().as_u16())
        .collect();
    assert!(
        statuses.contains(&200) && statuses.contains(&429),
        "{statuses:?}"
    );
    let tagged = get_json(&client, server.url("/api/runs?tag=sweep")).await;
    assert_eq!(tagged.as_array().unwrap().len(), 1);

    let tb = client
        .post(server.url("/api/runs"))
        .header(auth.0, auth.1)
        .json(&json!({"algo": "tb", "decoupled": true, "steps": 3}))
        .send()
        .await
        .unwrap();
    assert_eq!(tb.status(), 400);
    let detail = tb.json::<Value>().await.unwrap()["detail"]
        .as_str()
        .unwrap()
        .to_owned();
    assert!(!detail.contains("--"), "CLI wording over HTTP: {detail}");

    let metrics = client
        .get(server.url(&format!("/api/runs/{id}/metrics.csv")))
        .send()
        .await
        .unwrap();
    assert_eq!(
        metrics.headers()["content-disposition"],
        format!("attachment; filename=\"run-{id}-metrics.csv\"")
    );
    let rows = csv_rows(&metrics.text().await.unwrap());
    assert_eq!(rows[0][..3], ["step", "loss", "log_z"]);
    assert_eq!(rows.len(), 1 + 3);
    let modes = csv_rows(
        &client
            .get(server.url(&format!("/api/runs/{id}/modes.csv")))
            .send()
            .await
            .unwrap()
            .text()
            .await
            .unwrap(),
    );
    assert_eq!(modes[0], ["threshold", "smiles", "reward", "step"]);

    finished_job_with(
        &client,
        &server,
        auth,
        json!({"kind": "score", "smiles": ["CCO"]}),
    )
    .await;
    let jobs = client
        .get(server.url("/api/jobs?status=finished"))
        .send()
        .await
        .unwrap();
    assert_eq!(jobs.headers()["x-total-count"], "1");
    assert_eq!(jobs.json::<Vec<Value>>().await.unwrap()[0]["kind"], "score");

    let run_dir = dir.path().join(format!("data/runs/{id}"));
    assert!(run_dir.join("checkpoint.json").is_file());
    let unauthorised = client
        .delete(server.url(&format!("/api/runs/{id}")))
        .send()
        .await
        .unwrap();
    assert_eq!(unauthorised.status(), 401);
    let deleted = client
        .delete(server.url(&format!("/api/runs/{id}")))
        .header(auth.0, auth.1)
        .send()
        .await
        .unwrap();
    assert_eq!(deleted.status(), 204);
    assert!(!run_dir.exists());
    assert_eq!(
        client
            .get(server.url(&format!("/api/runs/{id}")))
            .send()
            .await
            .unwrap()
            .status(),
        404
    );
    // A running run, and one queued behind it, are hidden at once and deleted when their threads
    // stop: the queued one at once, the running one when its iteration ends.
    let long: Value = client
        .post(server.url("/api/runs"))
        .header(auth.0, auth.1)
        .json(&tiny_run(100_000))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let queued: Value = client
        .post(server.url("/api/runs"))
        .header(auth.0, auth.1)
        .json(&tiny_run(5))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let long_url = server.url(&format!("/api/runs/{}", long["id"]));
    wait_for(
        async || get_json(&client, &long_url).await["step"].as_i64().unwrap() >= 1,
        "a step",
    )
    .await;
    let queued_url = server.url(&format!("/api/runs/{}", queued["id"]));
    let long_now = get_json(&client, &long_url).await;
    assert_eq!(long_now["status"], "running", "{long_now}");
    assert_eq!(get_json(&client, &queued_url).await["status"], "queued");
    let deleted = client
        .delete(&queued_url)
        .header(auth.0, auth.1)
        .send()
        .await
        .unwrap();
    // A queued run waits on a thread of the server (deleted when it leaves the queue), or on
    // PostgreSQL in the queue that workers claim from (deleted at once).
    let at_once = common::on_postgres();
    assert_eq!(deleted.status(), if at_once { 204 } else { 202 });
    assert_eq!(client.get(&queued_url).send().await.unwrap().status(), 404);
    let deleted = client
        .delete(&long_url)
        .header(auth.0, auth.1)
        .send()
        .await
        .unwrap();
    assert_eq!(deleted.status(), 202);
    assert_eq!(client.get(&long_url).send().await.unwrap().status(), 404);
    let long_dir = dir.path().join(format!("data/runs/{}", long["id"]));
    wait_for(
        async || !long_dir.exists(),
        "the running run's directory to go",
    )
    .await;
    let listed = get_json(&client, server.url("/api/runs")).await;
    assert!(listed
        .as_array()
        .unwrap()
        .iter()
        .all(|r| r["id"] != long["id"] && r["id"] != queued["id"]));

    let wrong = client
        .put(server.url("/api/runs"))
        .header(auth.0, auth.1)
        .send()
        .await
        .unwrap();
    assert_eq!(wrong.status(), 405);
    assert_eq!(
        wrong.json::<Value>().await.unwrap()["error"],
        "method_not_allowed"
    );
    let no_type = client
        .post(server.url("/api/runs"))
        .header(auth.0, auth.1)
        .body("{}")
        .send()
        .await
        .unwrap();
    assert_eq!(no_type.status(), 415);
    assert!(no_type.json::<Value>().await.unwrap()["error"].is_string());
    let whole_number = client
        .post(server.url("/api/runs"))
        .header(auth.0, auth.1)
        .json(&json!({"algo": "tb", "steps": 2.0, "batch_size": 2.0, "max_frags": 2}))
        .send()
        .await
        .unwrap();
    assert_eq!(whole_number.status(), 201, "12.0 is the integer 12");
    let fraction = client
        .post(server.url("/api/runs"))
        .header(auth.0, auth.1)
        .json(&json!({"algo": "tb", "steps": 2.5}))
        .send()
        .await
        .unwrap();
    assert_eq!(fraction.status(), 422);
}

async fn finished_job_with(
    client: &reqwest::Client,
    server: &Server,
    auth: (&str, &str),
    body: Value,
) {
    let job: Value = client
        .post(server.url("/api/jobs"))
        .header(auth.0, auth.1)
        .json(&body)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let url = server.url(&format!("/api/jobs/{}", job["id"]));
    wait_for(
        async || get_json(client, &url).await["status"] == "finished",
        "the job",
    )
    .await;
}

/// Defect 9: a token of whitespace only is refused at start.
#[test]
fn a_blank_token_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = Server::command(dir.path(), "127.0.0.1:0")
        .args(["--token", "   ", "--proxy", "/nonexistent"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--token"), "{err}");
}

/// The queue cap holds under concurrency: 50 creations at once with `--max-queued-runs 4` make
/// exactly 4 runs (the cap is checked in the creating transaction), the rest 429 with a JSON body.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fifty_parallel_creates_never_pass_the_queue_cap() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &proxy, &["--max-queued-runs", "4"]);
    let client = reqwest::Client::new();
    let creates = (0..50).map(|_| post_json(&client, server.url("/api/runs"), tiny_run(100_000)));
    let responses = futures_util::future::join_all(creates).await;
    let mut created = 0;
    for resp in responses {
        match resp.status().as_u16() {
            201 => created += 1,
            429 => {
                let body: Value = resp.json().await.unwrap();
                assert_eq!(body["error"], "too_many_runs", "{body}");
            }
            other => panic!("status {other}: {}", resp.text().await.unwrap()),
        }
    }
    assert_eq!(created, 4);
    let runs = get_json(&client, server.url("/api/runs")).await;
    assert_eq!(runs.as_array().unwrap().len(), 4, "{runs}");
    // A study that would pass the cap is refused whole.
    let study = json!({"toml": "name = \"s\"\nseeds = [0]\n[[methods]]\nname = \"tb\"\nalgo = \"tb\"\nsteps = 2\n"});
    let resp = post_json(&client, server.url("/api/studies"), study).await;
    assert_eq!(resp.status(), 429);
    assert_eq!(
        get_json(&client, server.url("/api/runs"))
            .await
            .as_array()
            .unwrap()
            .len(),
        4
    );
}
