//! The fleet: PostgreSQL, one `serve --no-execute` and three `fragflow worker`s on a shared data
//! directory. Six runs and two score jobs go in over REST; one worker is SIGKILLed mid-run and
//! another mid-job; everything finishes on the survivors, with every molecule stored once and the
//! molecules stored before the kill unchanged, and a client following a run on the API server sees
//! its events without a gap or a duplicate.

mod common;

use std::collections::{BTreeMap, HashSet};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use common::{read_events, wait_for, Server};
use serde_json::{json, Value};

const STEPS: u64 = 24;
const BATCH: u64 = 4;
const JOB_SIZE: usize = 3000;

/// A `fragflow worker` process, killed when dropped.
struct Worker {
    child: Child,
}

impl Worker {
    fn start(db: &str, data: &Path, proxy: &Path) -> Worker {
        let mut child = Command::new(env!("CARGO_BIN_EXE_fragflow"))
            .args(["worker", "--checkpoint-every", "2", "--lease-seconds", "3"])
            .args(["--db", db])
            .arg("--data-dir")
            .arg(data)
            .arg("--proxy")
            .arg(proxy)
            .env("RUST_BACKTRACE", "0")
            .stderr(Stdio::piped())
            .spawn()
            .expect("the worker starts");
        let stderr = child.stderr.take().unwrap();
        // Drain its log so that it never blocks on a full pipe.
        std::thread::spawn(move || {
            use std::io::BufRead;
            for _ in std::io::BufReader::new(stderr).lines() {}
        });
        Worker { child }
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    fn kill(&mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The process id in a lease owner `host:pid:tag`.
fn pid_of(worker: &Value) -> Option<u32> {
    worker.as_str()?.split(':').nth(1)?.parse().ok()
}

async fn get(client: &reqwest::Client, url: &str) -> Value {
    let response = client.get(url).send().await.unwrap();
    assert_eq!(response.status(), 200, "{url}");
    response.json().await.unwrap()
}

async fn post(client: &reqwest::Client, url: &str, body: Value) -> Value {
    let response = client.post(url).json(&body).send().await.unwrap();
    assert!(
        response.status().is_success(),
        "{url}: {}",
        response.status()
    );
    response.json().await.unwrap()
}

/// (step, seq) → SMILES of every molecule the run has stored (all pages).
async fn molecules(client: &reqwest::Client, server: &Server, run: i64) -> Vec<Value> {
    let url = server.url(&format!("/api/runs/{run}/molecules?limit=1000"));
    get(client, &url).await.as_array().unwrap().clone()
}

fn keyed(molecules: &[Value]) -> BTreeMap<(i64, i64), Value> {
    molecules
        .iter()
        .map(|m| {
            let key = (m["step"].as_i64().unwrap(), m["seq"].as_i64().unwrap());
            (key, m.clone())
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fleet_finishes_everything_when_workers_die() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let Some(db) = fragflow::test_support::temp_postgres::fresh_database_for_tests() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    // The API server has no proxy weights (and could not download them): only the workers
    // need them.
    let server = Server::spawn({
        let mut command = Server::command_on(dir.path(), "127.0.0.1:0", db.as_ref());
        command
            .arg("--no-execute")
            .env("XDG_CACHE_HOME", dir.path().join("cache"))
            .env(
                "FRAGFLOW_PROXY_URL",
                "http://127.0.0.1:1/best_params.pkl.gz",
            );
        command
    });
    let client = reqwest::Client::new();
    let health = get(&client, &server.url("/api/health")).await;
    assert_eq!(
        (&health["executes"], &health["proxy"]["status"]),
        (&json!(false), &json!("missing")),
        "{health}"
    );
    let mut workers: Vec<Worker> = (0..3).map(|_| Worker::start(&db, &data, &proxy)).collect();

    let mut runs = Vec::new();
    for seed in 0..6 {
        let body = json!({"algo": "pcl", "decoupled": true, "alpha": 1.0, "steps": STEPS,
            "batch_size": BATCH, "max_frags": 3, "seed": seed});
        let run = post(&client, &server.url("/api/runs"), body).await;
        runs.push(run["id"].as_i64().unwrap());
    }
    let smiles: Vec<String> = ["CCO", "c1ccccc1O", "CC(=O)Nc1ccc(O)cc1", "not a molecule"]
        .iter()
        .cycle()
        .take(JOB_SIZE)
        .map(|s| s.to_string())
        .collect();
    let mut jobs = Vec::new();
    for _ in 0..2 {
        let job = post(
            &client,
            &server.url("/api/jobs"),
            json!({"kind": "score", "smiles": smiles}),
        )
        .await;
        jobs.push(job["id"].as_i64().unwrap());
    }

    // A client follows each run on the API server from its first event to its last.
    let followers: Vec<_> = runs
        .iter()
        .map(|run| {
            let (client, url) = (
                client.clone(),
                server.url(&format!("/api/runs/{run}/events")),
            );
            tokio::spawn(async move { read_events(&client, &url, None, usize::MAX).await })
        })
        .collect();

    // Kill the worker of a run in mid-training, keeping what the run had stored by then.
    let mut victim = None;
    wait_for(
        async || {
            for &run in &runs {
                let row = get(&client, &server.url(&format!("/api/runs/{run}"))).await;
                let step = row["step"].as_i64().unwrap();
                if row["status"] == "running" && (3..STEPS as i64 - 4).contains(&step) {
                    if let Some(pid) = pid_of(&row["worker"]) {
                        victim = Some((run, pid));
                        return true;
                    }
                }
            }
            false
        },
        "a run in mid-training",
    )
    .await;
    let (killed_run, pid) = victim.unwrap();
    let before = molecules(&client, &server, killed_run).await;
    let index = workers.iter().position(|w| w.pid() == pid).unwrap();
    workers[index].kill();
    assert!(!before.is_empty());

    // Kill the worker of a job in mid-scoring (another worker).
    let mut job_victim = None;
    wait_for(
        async || {
            for &job in &jobs {
                let row = get(&client, &server.url(&format!("/api/jobs/{job}"))).await;
                let done = row["done"].as_i64().unwrap();
                let alive = pid_of(&row["worker"]).filter(|&p| p != pid);
                if row["status"] == "running" && done > 0 && done < JOB_SIZE as i64 {
                    if let Some(pid) = alive {
                        job_victim = Some((job, pid));
                        return true;
                    }
                }
            }
            false
        },
        "a job in mid-scoring",
    )
    .await;
    let (_, job_pid) = job_victim.unwrap();
    let index = workers.iter().position(|w| w.pid() == job_pid).unwrap();
    workers[index].kill();

    // The survivor finishes everything.
    wait_for(
        async || {
            let mut done = true;
            for &run in &runs {
                let row = get(&client, &server.url(&format!("/api/runs/{run}"))).await;
                assert!(
                    !["failed", "stopped"].contains(&row["status"].as_str().unwrap()),
                    "{row}"
                );
                done &= row["status"] == "finished";
            }
            for &job in &jobs {
                let row = get(&client, &server.url(&format!("/api/jobs/{job}"))).await;
                assert_ne!(row["status"], "failed", "{row}");
                done &= row["status"] == "finished";
            }
            done
        },
        "every run and job to finish",
    )
    .await;

    for &run in &runs {
        let stored = molecules(&client, &server, run).await;
        assert_eq!(stored.len() as u64, STEPS * BATCH, "run {run}");
        let keys = keyed(&stored);
        assert_eq!(
            keys.len(),
            stored.len(),
            "run {run}: a molecule stored twice"
        );
        let expected: HashSet<(i64, i64)> = (1..=STEPS as i64)
            .flat_map(|step| (0..BATCH as i64).map(move |seq| (step, seq)))
            .collect();
        assert_eq!(keys.keys().copied().collect::<HashSet<_>>(), expected);
    }
    let after = keyed(&molecules(&client, &server, killed_run).await);
    for (key, molecule) in keyed(&before) {
        assert_eq!(after[&key], molecule, "run {killed_run}: {key:?} changed");
    }
    for &job in &jobs {
        let mut indices: Vec<i64> = Vec::new();
        for offset in (0..JOB_SIZE).step_by(1000) {
            let url = format!("/api/jobs/{job}/results?limit=1000&offset={offset}");
            let page = get(&client, &server.url(&url)).await;
            indices.extend(
                page.as_array()
                    .unwrap()
                    .iter()
                    .map(|r| r["index"].as_i64().unwrap()),
            );
        }
        assert_eq!(
            indices,
            (0..JOB_SIZE as i64).collect::<Vec<_>>(),
            "job {job}"
        );
    }

    // Each follower saw its run's whole log, in order, each event once: what a replay from the
    // start gives now, with every molecule of the run as stored. The killed run's log shows it
    // running twice: on the killed worker, then on the one that took it over.
    for (&run, follower) in runs.iter().zip(followers) {
        let followed = tokio::time::timeout(Duration::from_secs(60), follower)
            .await
            .expect("hang guard: a followed stream ends after the run's final status, within 60 s")
            .unwrap();
        let url = server.url(&format!("/api/runs/{run}/events"));
        let replay = read_events(&client, &url, None, usize::MAX).await;
        let ids = |events: &[(i64, String, Value)]| events.iter().map(|e| e.0).collect::<Vec<_>>();
        assert_eq!(ids(&followed), ids(&replay), "run {run}");
        assert!(ids(&followed).windows(2).all(|w| w[0] < w[1]), "run {run}");
        let streamed: Vec<&Value> = followed
            .iter()
            .filter(|e| e.1 == "molecule")
            .map(|e| &e.2)
            .collect();
        assert_eq!(streamed.len() as u64, STEPS * BATCH, "run {run}");
        let stored = keyed(&molecules(&client, &server, run).await);
        for m in streamed {
            let key = (m["step"].as_i64().unwrap(), m["seq"].as_i64().unwrap());
            assert_eq!(&stored[&key], m, "run {run}");
        }
        let starts = followed
            .iter()
            .filter(|e| e.1 == "status" && e.2["status"] == "running")
            .count();
        if run == killed_run {
            assert!(starts >= 2, "run {run} ran {starts} times");
        }
    }
    assert!(server.terminate());
}

/// `fragflow study --submit URL` queues a study in the service (on PostgreSQL, its own worker
/// executes it), follows it to the end and brings its data into --out, where `fragflow report`
/// reports it as a study run here.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_study_submitted_to_the_service_reports_like_one_run_here() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let Some(db) = fragflow::test_support::temp_postgres::fresh_database_for_tests() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = Server::spawn({
        let mut command = Server::command_on(dir.path(), "127.0.0.1:0", db.as_ref());
        command.arg("--proxy").arg(&proxy);
        command
    });
    let config = dir.path().join("two.toml");
    std::fs::write(
        &config,
        "name = \"two\"\nseeds = [0, 1]\n[base]\nsteps = 3\nbatch_size = 4\nmax_frags = 3\n\
         [[methods]]\nname = \"tb\"\nalgo = \"tb\"\n",
    )
    .unwrap();
    let out = dir.path().join("two");
    let submitted = tokio::task::spawn_blocking({
        let (config, out, base) = (config.clone(), out.clone(), server.base.clone());
        move || {
            Command::new(env!("CARGO_BIN_EXE_fragflow"))
                .args(["study", "--submit", &base, "--config"])
                .arg(&config)
                .arg("--out")
                .arg(&out)
                .output()
                .unwrap()
        }
    })
    .await
    .unwrap();
    let stderr = String::from_utf8_lossy(&submitted.stderr);
    assert!(submitted.status.success(), "{stderr}");
    assert!(stderr.contains("fragflow report"), "{stderr}");
    let table = common::report(&out, None);
    assert!(table.contains("| tb | 2 |"), "{table}");
    for seed in 0..2 {
        let metrics = std::fs::read_to_string(out.join(format!("tb-seed{seed}/metrics.jsonl")));
        assert_eq!(metrics.unwrap().lines().count(), 3);
    }
    assert!(out.join("report.md").is_file() && out.join("median_reward.png").is_file());
    assert!(server.terminate());
}
