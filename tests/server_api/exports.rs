//! CSV exports that are the whole result, and query parameters implemented or refused.

use serde_json::{json, Value};

use crate::common::{
    self, csv_rows, download_csv, finished_job, finished_run, get_json, post_json, tiny_run,
    wait_until_finished, Server,
};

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
    let rows = download_csv(
        &client,
        server.url(&format!("/api/jobs/{job}/results?format=csv")),
        Some(&format!("job-{job}-results.csv")),
    )
    .await;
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
    let rows = download_csv(
        &client,
        server.url(&format!("/api/jobs/{eval}/results?format=csv")),
        None,
    )
    .await;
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
    let all = download_csv(
        &client,
        server.url(&format!("/api/runs/{id}/molecules.csv")),
        None,
    )
    .await;
    assert_eq!(all.len(), 1 + 3 * 4);
    let best = download_csv(
        &client,
        server.url(&format!(
            "/api/runs/{id}/molecules.csv?order=reward&limit=2"
        )),
        None,
    )
    .await;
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
    wait_until_finished(&client, &server, other["id"].as_i64().unwrap()).await;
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
