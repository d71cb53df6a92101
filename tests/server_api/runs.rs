//! Run management as users expect it, and the queue cap under parallel creates.

use serde_json::{json, Value};

use crate::common::{
    self, download_csv, get_json, post_json, tiny_run, wait_for, wait_until_finished, Server,
};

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
    // The method's one name, as the comparison and the dashboard show it.
    assert_eq!(run["method"], "pcl decoupled α=1");
    wait_until_finished(&client, &server, id).await;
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
    wait_until_finished(&client, &server, id).await;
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

    let rows = download_csv(
        &client,
        server.url(&format!("/api/runs/{id}/metrics.csv")),
        Some(&format!("run-{id}-metrics.csv")),
    )
    .await;
    assert_eq!(rows[0][..3], ["step", "loss", "log_z"]);
    assert_eq!(rows.len(), 1 + 3);
    let modes = download_csv(
        &client,
        server.url(&format!("/api/runs/{id}/modes.csv")),
        None,
    )
    .await;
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

/// Issue 39: a run launched over REST with the shipped multi-objective objective trains under it,
/// stores it, and its molecules carry each component's values in the JSON listing, the CSV export
/// and a sample; a bad objective is refused with the component named.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_run_with_its_own_objective_shows_its_component_values() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let objective = common::example_objective_json();
    let dir = tempfile::tempdir().unwrap();
    let mut command = Server::command(dir.path(), "127.0.0.1:0");
    command.arg("--proxy").arg(&proxy);
    let server = Server::spawn(command);
    let client = reqwest::Client::new();
    let names = ["seh", "qed", "sa", "mw"];

    let mut bad = tiny_run(1);
    bad["objective"] =
        json!({"component": [{"name": "q", "kind": "qed"}, {"name": "q", "kind": "sa"}]});
    let resp = post_json(&client, server.url("/api/runs"), bad).await;
    assert_eq!(resp.status(), 400);
    let error: Value = resp.json().await.unwrap();
    assert!(
        error["detail"].as_str().unwrap().contains("both named `q`"),
        "{error}"
    );

    let mut body = tiny_run(2);
    body["objective"] = objective.clone();
    body["mode_threshold"] = json!(0.05);
    let run = common::finished_run(&client, &server, body).await;
    let id = run["id"].as_i64().unwrap();
    assert_eq!(run["config"]["objective"], objective);
    // Its modes carry the values of their first sample, in JSON and in the CSV.
    let modes = get_json(
        &client,
        server.url(&format!("/api/runs/{id}/modes?threshold=0.05")),
    )
    .await;
    let modes = modes.as_array().unwrap();
    assert!(!modes.is_empty());
    assert!(modes
        .iter()
        .all(|m| names.iter().all(|n| m["components"][n]["value"].is_f64())));
    let rows = download_csv(
        &client,
        server.url(&format!("/api/runs/{id}/modes.csv?threshold=0.05")),
        Some(&format!("run-{id}-modes.csv")),
    )
    .await;
    assert_eq!(rows[0][4..6], ["seh_raw", "seh_value"]);
    assert_eq!(rows.len(), modes.len() + 1);
    assert_eq!(
        rows[1][7],
        modes[0]["components"]["qed"]["value"].to_string()
    );
    let molecules = get_json(&client, server.url(&format!("/api/runs/{id}/molecules"))).await;
    let molecules = molecules.as_array().unwrap();
    assert_eq!(molecules.len(), 8);
    let valid: Vec<&Value> = molecules.iter().filter(|m| m["smiles"] != "").collect();
    assert!(!valid.is_empty());
    for m in &valid {
        for name in names {
            assert!(m["components"][name]["value"].is_f64(), "{m}");
        }
    }
    let rows = download_csv(
        &client,
        server.url(&format!("/api/runs/{id}/molecules.csv?order=step")),
        Some(&format!("run-{id}-molecules.csv")),
    )
    .await;
    assert_eq!(
        rows[0][6..],
        [
            "seh_raw",
            "seh_value",
            "qed_raw",
            "qed_value",
            "sa_raw",
            "sa_value",
            "mw_raw",
            "mw_value"
        ]
    );
    assert_eq!(rows.len(), 9);
    let first = molecules
        .iter()
        .find(|m| m["step"] == 1 && m["seq"] == 0)
        .unwrap();
    let row = rows.iter().find(|r| r[0] == "1" && r[1] == "0").unwrap();
    if first["smiles"] != "" {
        assert_eq!(row[8], first["components"]["qed"]["raw"].to_string());
    }
    let sampled: Value = post_json(
        &client,
        server.url(&format!("/api/runs/{id}/sample")),
        json!({"n": 4}),
    )
    .await
    .json()
    .await
    .unwrap();
    let sampled = sampled.as_array().unwrap();
    assert!(sampled
        .iter()
        .filter(|s| s["smiles"] != "")
        .all(|s| names.iter().all(|n| s["components"][n]["raw"].is_f64())));

    // A score job under the same objective: the components in JSON and as CSV columns.
    let job = common::finished_job(
        &client,
        &server,
        json!({"kind": "score", "smiles": ["CC(=O)Oc1ccccc1C(=O)O", "C1CC("], "objective": objective}),
    )
    .await;
    let results = get_json(&client, server.url(&format!("/api/jobs/{job}/results"))).await;
    let aspirin = &results[0]["components"];
    assert!(
        (aspirin["qed"]["raw"].as_f64().unwrap() - 0.5501).abs() < 1e-3,
        "{results}"
    );
    assert!(results[1]["error"].is_string() && results[1].get("components").is_none());
    let rows = download_csv(
        &client,
        server.url(&format!("/api/jobs/{job}/results?format=csv")),
        None,
    )
    .await;
    assert_eq!(rows[0][6..8], ["seh_raw", "seh_value"]);
    assert_eq!(rows[1][8], aspirin["qed"]["raw"].to_string());
    assert!(rows[2][6..].iter().all(String::is_empty));
    let mut refused = json!({"kind": "score", "smiles": ["C"], "objective": objective});
    refused["objective"]["component"][1]["kind"] = json!("similarity");
    let resp = post_json(&client, server.url("/api/jobs"), refused).await;
    assert_eq!(resp.status(), 400);
    let error: Value = resp.json().await.unwrap();
    assert!(
        error["detail"].as_str().unwrap().contains("needs `smiles`"),
        "{error}"
    );
    assert!(server.terminate());
}

/// Issue 39: `POST /api/studies` takes objectives as a study file does: `[base.objective]` for every
/// run, or a list of objectives in a method as a grid axis; each run stores its own.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_study_over_rest_gives_each_run_its_objective() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &proxy, &[]);
    let client = reqwest::Client::new();
    let qed = |weight: f64| {
        json!({"combine": "sum", "component": [
            {"name": "qed", "kind": "qed", "weight": weight},
            {"name": "sa", "kind": "sa", "weight": 1.0,
                "transform": {"kind": "linear", "low": 10.0, "high": 1.0}}]})
    };
    let study = json!({"study": {
    "name": "moo", "seeds": [0],
    "base": {"steps": 1, "batch_size": 4, "max_frags": 3, "objective": qed(1.0)},
    "methods": [
        {"name": "tb", "algo": "tb"},
        {"name": "pcl", "algo": "pcl", "objective": [qed(1.0), qed(3.0)]},
    ]}});
    let resp = post_json(&client, server.url("/api/studies"), study).await;
    assert_eq!(resp.status(), 201, "{}", resp.text().await.unwrap());
    let created: Value = resp.json().await.unwrap();
    let runs = created["runs"].as_array().unwrap();
    let by_name: Vec<(&str, &Value)> = runs
        .iter()
        .map(|r| (r["name"].as_str().unwrap(), &r["config"]["objective"]))
        .collect();
    assert_eq!(by_name.len(), 3, "{created}");
    assert_eq!(by_name[0].1, &qed(1.0), "{created}");
    assert!(
        by_name[1].0.contains("objective1") && by_name[1].1 == &qed(1.0),
        "{created}"
    );
    assert!(
        by_name[2].0.contains("objective2") && by_name[2].1 == &qed(3.0),
        "{created}"
    );
    // An objective the grid cannot make is refused whole, with the component named.
    let bad = json!({"study": {"name": "bad", "seeds": [0],
        "base": {"steps": 1, "objective": {"component": [{"name": "x", "kind": "tent"}]}},
        "methods": [{"name": "tb", "algo": "tb"}]}});
    let resp = post_json(&client, server.url("/api/studies"), bad).await;
    assert_eq!(resp.status(), 400);
    let runs = get_json(&client, server.url("/api/runs")).await;
    assert_eq!(runs.as_array().unwrap().len(), 3);
    assert!(server.terminate());
}
