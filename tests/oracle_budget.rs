//! The oracle budget (issue 40): `max_oracle_calls` stops a run at exactly that many oracle calls
//! (distinct valid molecules scored), checkpointed, and `--resume` with a larger budget continues
//! to it; metrics.jsonl carries PMO's top-k AUCs, checked here against a direct transcription of
//! their definition over the run's own calls.

mod common;

use std::collections::HashSet;
use std::path::Path;

use common::fragflow;
use serde_json::Value;

fn train(proxy: &Path, out: &Path, steps: &str, extra: &[&str]) {
    let mut args = vec![
        "train",
        "--steps",
        steps,
        "--batch-size",
        "32",
        "--out",
        out.to_str().unwrap(),
        "--proxy",
        proxy.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let (_, err, ok) = fragflow(&args, "");
    assert!(ok, "{err}");
}

/// The run's calls in order: each valid SMILES at its first sample, with its reward.
fn calls(samples: &[Value]) -> Vec<f64> {
    let mut seen = HashSet::new();
    samples
        .iter()
        .filter(|s| s["smiles"] != "" && seen.insert(s["smiles"].as_str().unwrap().to_owned()))
        .map(|s| s["reward"].as_f64().unwrap())
        .collect()
}

/// PMO's `top_auc` (mol_opt, main/optimizer.py) written out directly: points every 100 calls of
/// the top-n mean over the calls so far, trapezoids from 0, the last segment to the last call,
/// flat to the budget, over the budget.
fn top_auc(calls: &[f64], top_n: usize, budget: usize) -> f64 {
    let top_mean = |prefix: &[f64]| {
        let mut v = prefix.to_vec();
        v.sort_by(|a, b| b.total_cmp(a));
        v.truncate(top_n);
        v.iter().sum::<f64>() / v.len() as f64
    };
    let (mut sum, mut prev, mut called) = (0.0, 0.0, 0);
    let mut idx = 100;
    while idx < calls.len().min(budget) {
        let now = top_mean(&calls[..idx]);
        sum += 100.0 * (now + prev) / 2.0;
        prev = now;
        called = idx;
        idx += 100;
    }
    let now = top_mean(calls);
    sum += (calls.len() - called) as f64 * (now + prev) / 2.0;
    if calls.len() < budget {
        sum += (budget - calls.len()) as f64 * now;
    }
    sum / budget as f64
}

#[test]
fn a_budget_stops_the_run_at_exactly_its_calls_and_resume_raises_it() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    train(&proxy, &out, "100", &["--max-oracle-calls", "500"]);
    let metrics = common::read_jsonl(&out, "metrics.jsonl");
    let last = metrics.last().unwrap();
    assert_eq!(last["unique_molecules"], 500, "{last}");
    assert!(metrics.len() < 100, "stopped by the budget, not the steps");
    let samples = common::read_jsonl(&out, "samples.jsonl");
    assert_eq!(calls(&samples).len(), 500);
    // The batch that reached the budget was cut there: the last sample is the 500th call's, or a
    // molecule already called or an invalid tree before it.
    let checkpoint: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("checkpoint.json")).unwrap())
            .unwrap();
    assert_eq!(checkpoint["step"], metrics.len());
    for k in [1, 10, 100] {
        let ours = last[format!("auc_top{k}")].as_f64().unwrap();
        let theirs = top_auc(&calls(&samples), k, 500);
        assert!((ours - theirs).abs() < 1e-12, "top-{k}: {ours} {theirs}");
    }

    let (_, err, ok) = fragflow(
        &[
            "train",
            "--resume",
            out.to_str().unwrap(),
            "--max-oracle-calls",
            "1000",
            "--proxy",
            proxy.to_str().unwrap(),
        ],
        "",
    );
    assert!(ok, "{err}");
    let metrics = common::read_jsonl(&out, "metrics.jsonl");
    let last = metrics.last().unwrap();
    assert_eq!(last["unique_molecules"], 1000, "{last}");
    let samples = common::read_jsonl(&out, "samples.jsonl");
    let made = calls(&samples);
    assert_eq!(made.len(), 1000);
    for k in [1, 10, 100] {
        let ours = last[format!("auc_top{k}")].as_f64().unwrap();
        let theirs = top_auc(&made, k, 1000);
        assert!((ours - theirs).abs() < 1e-12, "top-{k}: {ours} {theirs}");
    }
    // Without a budget the AUC is over the calls made.
    let free = dir.path().join("free");
    train(&proxy, &free, "3", &[]);
    let samples = common::read_jsonl(&free, "samples.jsonl");
    let made = calls(&samples);
    let last = common::read_jsonl(&free, "metrics.jsonl").pop().unwrap();
    let ours = last["auc_top10"].as_f64().unwrap();
    assert!((ours - top_auc(&made, 10, made.len())).abs() < 1e-12);
}

/// Over REST: `max_oracle_calls` in the run's body stops it there, finished, and a resume with a
/// larger budget continues to exactly that one; a budget out of range is refused whole.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_service_run_keeps_its_budget_and_resumes_to_a_larger_one() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = common::Server::start(dir.path(), &proxy, &[]);
    let client = reqwest::Client::new();
    let mut body = common::tiny_run(200);
    body["max_oracle_calls"] = 30.into();
    let run = common::finished_run(&client, &server, body.clone()).await;
    let id = run["id"].as_i64().unwrap();
    let url = server.url(&format!("/api/runs/{id}"));
    let metrics = common::get_json(&client, format!("{url}/metrics")).await;
    assert_eq!(
        metrics.as_array().unwrap().last().unwrap()["unique_molecules"],
        30
    );
    let resumed = common::post_json(
        &client,
        format!("{url}/resume"),
        serde_json::json!({"max_oracle_calls": 45}),
    )
    .await;
    assert_eq!(resumed.status(), 202);
    common::wait_for(
        async || common::get_json(&client, &url).await["status"] == "finished",
        "the resumed run",
    )
    .await;
    let metrics = common::get_json(&client, format!("{url}/metrics")).await;
    assert_eq!(
        metrics.as_array().unwrap().last().unwrap()["unique_molecules"],
        45
    );
    assert_eq!(
        common::get_json(&client, &url).await["config"]["max_oracle_calls"],
        45
    );
    body["max_oracle_calls"] = 0.into();
    let refused = common::post_json(&client, server.url("/api/runs"), body).await;
    assert_eq!(refused.status(), 400);
    assert!(server.terminate());
}
