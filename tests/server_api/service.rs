//! The service itself: its device, starting without proxy weights and taking them by upload, and
//! its token.

use serde_json::{json, Value};

use crate::common::{
    self, finished_run, get_json, post_json, tiny_run, wait_until_finished, Server,
};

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
    wait_until_finished(&client, &server, run["id"].as_i64().unwrap()).await;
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
