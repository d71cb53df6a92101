//! Inputs taken whole or refused (score jobs, depictions), and a score job beside training.

use serde_json::json;

use crate::common::{self, finished_job, get_json, long_run, Server};

/// Defect 1: what RDKit alone reads as a prefix is each item's error, in its place; depict too.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn score_jobs_and_depictions_take_one_whole_smiles_or_refuse_it() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &proxy, &[]);
    let client = reqwest::Client::new();
    let mut inputs = common::NOT_ONE_WHOLE_SMILES.to_vec();
    inputs.push("CCO");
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
