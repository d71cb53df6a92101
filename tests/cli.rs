//! The `fragflow` binary end to end: `random` piped into `assemble`, and bad input line by line.

mod common;

use common::fragflow;

use std::io::Write;
use std::process::Command;

use serde_json::{json, Value};

fn lines(text: &str) -> Vec<Value> {
    text.lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn random_is_reproducible_and_assembles_back() {
    let (first, _, ok) = fragflow(
        &["random", "-n", "200", "--seed", "5", "--max-frags", "6"],
        "",
    );
    assert!(ok);
    let (second, _, _) = fragflow(
        &["random", "-n", "200", "--seed", "5", "--max-frags", "6"],
        "",
    );
    assert_eq!(first, second, "same seed, same molecules");
    let molecules = lines(&first);
    assert_eq!(molecules.len(), 200);
    assert!(molecules
        .iter()
        .all(|m| m["frags"].as_array().unwrap().len() <= 6));

    // From the actions alone, and from the tree alone, assemble gives back the same SMILES.
    let from_actions: String = molecules
        .iter()
        .map(|m| format!("{}\n", json!({"actions": m["actions"]})))
        .collect();
    let from_trees: String = molecules
        .iter()
        .map(|m| format!("{}\n", json!({"frags": m["frags"], "edges": m["edges"]})))
        .collect();
    for input in [from_actions, from_trees] {
        let (out, _, ok) = fragflow(&["assemble"], &input);
        assert!(ok);
        let out = lines(&out);
        assert_eq!(out.len(), molecules.len());
        for (m, o) in molecules.iter().zip(&out) {
            assert_eq!(o["smiles"], m["smiles"], "{o}");
            assert_eq!(o["num_atoms"], m["num_atoms"]);
        }
    }
}

#[test]
fn assemble_reports_every_bad_line_and_keeps_the_others() {
    let good = json!({"id": "phenylpiperidinol", "frags": [65, 9, 43], "edges": [
        {"a": 0, "b": 1, "a_stem": 0, "b_stem": 2}, {"a": 1, "b": 2, "a_stem": 0, "b_stem": 0}]});
    let actions = json!({"actions": [["AddNode", 0, 65], ["AddNode", 0, 9], ["SetEdgeAttr", 0, 1, 0, 0],
        ["SetEdgeAttr", 0, 1, 1, 2], ["AddNode", 1, 43], ["SetEdgeAttr", 1, 2, 2, 0],
        ["SetEdgeAttr", 1, 2, 1, 0], ["Stop"]]});
    let cases: Vec<(String, Option<&str>)> = vec![
        (good.to_string(), None),
        ("{\"frags\": [65, ".into(), Some("malformed JSON")),
        (json!({"frags": [65, 72], "edges": [{"a": 0, "b": 1, "a_stem": 0, "b_stem": 0}]}).to_string(),
            Some("unknown fragment index 72")),
        (json!({"frags": [65, 9], "edges": [{"a": 0, "b": 1, "a_stem": 0, "b_stem": 3}]}).to_string(),
            Some("stem 3 does not exist")),
        (json!({"frags": [65, 9], "edges": [{"a": 0, "b": 2, "a_stem": 0, "b_stem": 0}]}).to_string(),
            Some("refers to node 2")),
        (json!({"actions": [["AddNode", 0, 65], ["SetEdgeAttr", 0, 1, 0, 0]]}).to_string(),
            Some("no edge (0, 1)")),
        (json!({"actions": [["AddNode", 0, 43], ["AddNode", 0, 43], ["AddNode", 0, 43]]}).to_string(),
            Some("already has as many edges as stems")),
        (json!({"actions": [["Fly", 0]]}).to_string(), Some("unknown action")),
        (json!({"actions": [["AddNode", 0, 65], ["Stop"], ["AddNode", 0, 1]]}).to_string(),
            Some("must be the last")),
        (json!({"frags": [65, 9], "edges": [{"a": 0, "b": 1, "a_stem": 0}]}).to_string(),
            Some("no stem set")),
        (json!({"frags": [65, 9], "edges": [{"a": 0, "b": 1, "a_stem": 0, "b_stem": 0, "a_atom": 3}]})
            .to_string(), Some("a_atom is 3")),
        ("[1, 2]".into(), Some("expected a JSON object")),
        ("".into(), Some("empty line")),
        (json!({"smiles": "CCO"}).to_string(), Some("needs `frags`")),
        (actions.to_string(), None),
    ];
    let input: String = cases.iter().map(|(l, _)| format!("{l}\n")).collect();
    let (out, _, ok) = fragflow(&["assemble"], &input);
    assert!(ok, "assemble never fails on bad lines");
    let out = lines(&out);
    assert_eq!(out.len(), cases.len(), "one output line per input line");
    for (k, ((_, expected), got)) in cases.iter().zip(&out).enumerate() {
        match expected {
            None => {
                assert_eq!(
                    got["smiles"],
                    "OC1CCN(c2ccccc2)CC1",
                    "line {}: {got}",
                    k + 1
                );
                assert_eq!(got["num_atoms"], 13);
            }
            Some(needle) => {
                assert_eq!(got["line"], k + 1, "{got}");
                let error = got["error"].as_str().unwrap();
                assert!(
                    error.contains(needle),
                    "line {}: {error:?} lacks {needle:?}",
                    k + 1
                );
            }
        }
    }
    assert_eq!(out[0]["id"], "phenylpiperidinol", "input fields are kept");
    assert_eq!(
        out[14]["num_actions"],
        json!([72, 73, 153, 147, 145, 147, 146, 145])
    );
}

#[test]
fn bad_arguments_fail_with_a_message() {
    let (_, err, ok) = fragflow(&["random", "-n", "1", "--max-frags", "12"], "");
    assert!(!ok);
    assert!(err.contains("max-frags"), "{err}");
    let (_, err, ok) = fragflow(&["assemble", "--input", "/nonexistent/file.jsonl"], "");
    assert!(!ok);
    assert!(err.contains("/nonexistent/file.jsonl"), "{err}");
}

#[test]
fn score_writes_one_record_per_line_in_order() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let garbage = "Q".repeat(100_000);
    let input = format!(
        "CCO\nC1CC(\n\nc1ccccc1 benzene\n{garbage}\n{}\n{}\nOC1CCN(c2ccccc2)CC1\n",
        json!({"smiles": "OC1CCN(c2ccccc2)CC1", "id": 7}),
        json!({"line": 3, "error": "from assemble"}),
    );
    let proxy = proxy.to_str().unwrap();
    let (out, err, ok) = fragflow(&["score", "--proxy", proxy, "--batch", "2"], &input);
    assert!(ok, "{err}");
    let out = lines(&out);
    assert_eq!(out.len(), 8, "one record per input line");
    for (k, record) in out.iter().enumerate() {
        assert_eq!(record["line"], k + 1);
    }
    assert_eq!(out[0]["smiles"], "CCO");
    assert!((out[0]["proxy_raw"].as_f64().unwrap() - 0.02731).abs() < 1e-4);
    assert!(out[1]["error"].as_str().unwrap().contains("does not parse"));
    assert_eq!(out[2]["error"], "empty line");
    assert!(
        out[3]["error"].as_str().unwrap().contains("--names"),
        "a line is one SMILES unless --names: {}",
        out[3]
    );
    let long = out[4]["error"].as_str().unwrap();
    assert!(
        long.len() < 300 && long.contains("100000 characters"),
        "{long}"
    );
    assert_eq!(out[5]["smiles"], "OC1CCN(c2ccccc2)CC1");
    assert!((out[5]["reward"].as_f64().unwrap() - 0.328888).abs() < 1e-5);
    assert!(out[6]["error"].as_str().unwrap().contains("error record"));
    // The same molecule in another batch: equal up to float summation order.
    let (a, b) = (
        out[7]["proxy_raw"].as_f64().unwrap(),
        out[5]["proxy_raw"].as_f64().unwrap(),
    );
    assert!((a - b).abs() <= 1e-5, "{a} vs {b}");

    let (csv, _, ok) = fragflow(
        &["score", "--proxy", proxy, "--format", "csv"],
        "CCO\nC1CC(\n",
    );
    assert!(ok);
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows[0], "line,smiles,proxy_raw,reward,error");
    assert!(rows[1].starts_with("1,CCO,0.0273"));
    assert!(rows[2].starts_with("2,,,,") && rows[2].contains("does not parse"));
}

/// Input that RDKit alone reads as a prefix (a NUL, non-ASCII characters, a space or a tab end its
/// SMILES) is an error in its place, as text lines and as JSONL; `--names` reads `SMILES name`
/// lines and returns the name.
#[test]
fn score_refuses_what_is_not_one_whole_smiles() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let proxy = proxy.to_str().unwrap();
    let mut inputs = common::NOT_ONE_WHOLE_SMILES.to_vec();
    inputs.push("CéC");
    let text: String = inputs.iter().map(|s| format!("{s}\n")).collect();
    let jsonl: String = inputs
        .iter()
        .map(|s| format!("{}\n", json!({ "smiles": s })))
        .collect();
    for input in [text, jsonl] {
        let (out, err, ok) = fragflow(&["score", "--proxy", proxy], &format!("{input}CCO\n"));
        assert!(ok, "{err}");
        let out = lines(&out);
        assert_eq!(out.len(), inputs.len() + 1);
        for (k, record) in out[..inputs.len()].iter().enumerate() {
            assert_eq!(record["line"], k + 1);
            assert!(
                record["error"].is_string() && record.get("smiles").is_none(),
                "{:?} was scored: {record}",
                inputs[k]
            );
        }
        assert_eq!(out[inputs.len()]["smiles"], "CCO");
    }
    let (out, err, ok) = fragflow(
        &["score", "--proxy", proxy, "--names"],
        "c1ccccc1 benzene\nCCO\tethanol, 95 %\nCéC name\nCCO\n",
    );
    assert!(ok, "{err}");
    let out = lines(&out);
    assert_eq!(
        (&out[0]["smiles"], &out[0]["name"]),
        (&json!("c1ccccc1"), &json!("benzene"))
    );
    assert!((out[0]["proxy_raw"].as_f64().unwrap() - 0.92876).abs() < 1e-4);
    assert_eq!(out[1]["name"], "ethanol, 95 %");
    assert!(out[2]["error"].as_str().unwrap().contains("U+00E9"));
    assert_eq!(
        out[2]["name"], "name",
        "the name of a line in error is kept too"
    );
    assert!(out[3].get("name").is_none());
    let (csv, _, ok) = fragflow(
        &["score", "--proxy", proxy, "--names", "--format", "csv"],
        "CCO ethanol\n",
    );
    assert!(ok);
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows[0], "line,name,smiles,proxy_raw,reward,error");
    assert!(rows[1].starts_with("1,ethanol,CCO,0.0273"), "{}", rows[1]);
}

#[test]
fn score_without_weights_fails_and_says_what_to_pass() {
    let (_, err, ok) = fragflow(&["score", "--proxy", "/no/such/proxy.safetensors"], "CCO\n");
    assert!(!ok);
    assert!(
        err.contains("/no/such/proxy.safetensors") && err.contains("--proxy PATH"),
        "{err}"
    );
}

#[test]
fn hypergrid_writes_csv_png_and_table() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (table, err, ok) = fragflow(&["hypergrid", "--dims", "2..4", "--out", out], "");
    assert!(ok, "{err}");
    assert!(
        table.contains("6.7333") && table.contains("6.1962"),
        "{table}"
    );
    let csv = std::fs::read_to_string(dir.path().join("hypergrid.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows[0], "n,method,expected_length,iterations,converged");
    assert_eq!(rows.len(), 1 + 3 * 3);
    assert!(rows.contains(&"2,shortest_path,6.000000,0,true"), "{csv}");
    assert!(
        rows.iter().any(|r| r.starts_with("4,decoupled_sql,12.130")),
        "{csv}"
    );
    let png = std::fs::read(dir.path().join("hypergrid.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let (_, err, ok) = fragflow(&["hypergrid", "--dims", "5..2"], "");
    assert!(!ok && err.contains("A <= B"), "{err}");
}

/// The bf16 slowdown is told once by each front door that builds a network (train, sample), from
/// the one place in the library, and only on a CPU that would emulate bf16.
#[test]
fn train_and_sample_warn_once_where_bf16_is_emulated() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let emulated = !std::fs::read_to_string("/proc/cpuinfo")
        .unwrap_or_default()
        .contains("avx512_bf16");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let (out_s, proxy_s) = (out.to_str().unwrap(), proxy.to_str().unwrap());
    let warning = "no bfloat16 instructions";
    let (_, err, ok) = fragflow(
        &[
            "train",
            "--algo",
            "tb",
            "--steps",
            "1",
            "--batch-size",
            "2",
            "--max-frags",
            "2",
            "--precision",
            "bf16",
            "--out",
            out_s,
            "--proxy",
            proxy_s,
        ],
        "",
    );
    assert!(ok, "{err}");
    assert_eq!(err.matches(warning).count(), usize::from(emulated), "{err}");
    let (_, err, ok) = fragflow(
        &[
            "sample",
            "--checkpoint",
            out_s,
            "-n",
            "2",
            "--precision",
            "bf16",
            "--proxy",
            proxy_s,
        ],
        "",
    );
    assert!(ok, "{err}");
    assert_eq!(err.matches(warning).count(), usize::from(emulated), "{err}");
}

#[test]
fn train_writes_a_run_directory() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("c.toml");
    std::fs::write(&config, "max_frags = 3\nbatch_size = 3\n").unwrap();
    let out = dir.path().join("run");
    let args = [
        "train",
        "--config",
        config.to_str().unwrap(),
        "--algo",
        "pcl",
        "--decoupled",
        "--alpha",
        "1",
        "--steps",
        "2",
        "--out",
        out.to_str().unwrap(),
        "--proxy",
        proxy.to_str().unwrap(),
    ];
    let (_, err, ok) = fragflow(&args, "");
    assert!(ok, "{err}");
    let metrics = lines(&std::fs::read_to_string(out.join("metrics.jsonl")).unwrap());
    assert_eq!(metrics.len(), 2);
    assert_eq!(metrics[1]["step"], 2);
    assert_eq!(metrics[1]["trajectories"], 6);
    let samples = lines(&std::fs::read_to_string(out.join("samples.jsonl")).unwrap());
    assert_eq!(samples.len(), 6);
    assert!(samples
        .iter()
        .all(|s| s["num_frags"].as_u64().unwrap() <= 3));
    let resolved = std::fs::read_to_string(out.join("config.toml")).unwrap();
    assert!(
        resolved.contains("algo = \"pcl\"") && resolved.contains("decoupled = true"),
        "{resolved}"
    );
    assert!(
        out.join("model.safetensors").is_file() && out.join("sampling_model.safetensors").is_file()
    );
    // Sampling from the run: n records with a molecule, its reward and its tree, reproducible.
    let sample = |seed: &str| {
        let (text, err, ok) = fragflow(
            &[
                "sample",
                "--checkpoint",
                out.to_str().unwrap(),
                "-n",
                "5",
                "--seed",
                seed,
                "--proxy",
                proxy.to_str().unwrap(),
            ],
            "",
        );
        assert!(ok, "{err}");
        lines(&text)
    };
    let drawn = sample("1");
    assert_eq!(drawn.len(), 5);
    for s in &drawn {
        assert_eq!(s["step"], 2);
        assert!(s["num_frags"].as_u64().unwrap() <= 3);
        assert!(s["tree"]["frags"].is_array());
        let reward = s["reward"].as_f64().unwrap();
        assert!(s["smiles"].as_str().unwrap().is_empty() || reward > 0.0);
    }
    assert_eq!(drawn, sample("1"));
    let (_, err, ok) = fragflow(
        &[
            "sample",
            "--checkpoint",
            "/no/such/run",
            "--proxy",
            proxy.to_str().unwrap(),
        ],
        "",
    );
    assert!(!ok && err.contains("/no/such/run"), "{err}");
    let (_, err, ok) = fragflow(&["train", "--config", "/no/such.toml"], "");
    assert!(!ok && err.contains("/no/such.toml"), "{err}");
    // Bad values are refused before any work (no proxy is even looked for).
    for (flags, needle) in [
        (&["--alpha", "-1"][..], "alpha must be between 1e-6 and 1e6"),
        (&["--batch-size", "0"][..], "batch_size"),
        (&["--algo", "ppo"][..], "invalid value 'ppo'"),
    ] {
        let mut args = vec!["train", "--proxy", "/nonexistent"];
        args.extend_from_slice(flags);
        let (_, err, ok) = fragflow(&args, "");
        assert!(!ok && err.contains(needle), "{flags:?}: {err}");
    }
    assert!(
        samples[0]["tree"]["frags"].is_array(),
        "samples carry their tree"
    );
}

#[test]
fn modes_of_the_golden_sample() {
    let Some(dir) = common::golden_dir() else {
        return;
    };
    let input = dir.join("seh_proxy_sample.jsonl");
    let golden: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("modes_sample.json")).unwrap())
            .unwrap();
    for (threshold, expected) in golden["modes_on_this_sample"].as_object().unwrap() {
        let (out, err, ok) = fragflow(
            &[
                "modes",
                "--input",
                input.to_str().unwrap(),
                "--threshold",
                threshold,
            ],
            "",
        );
        assert!(ok, "{err}");
        let report: Value = serde_json::from_str(&out).unwrap();
        assert_eq!(
            report["num_candidates"], expected["num_candidates"],
            "threshold {threshold}"
        );
        assert_eq!(
            report["num_modes"], expected["num_modes"],
            "threshold {threshold}"
        );
        assert_eq!(report["skipped"], json!([]));
    }
    let (out, _, ok) = fragflow(
        &["modes"],
        "{\"smiles\": \"CCO\", \"reward\": 0.95}\nnot json\n",
    );
    assert!(ok);
    let report: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(report["num_modes"], 1);
    assert_eq!(report["skipped"][0]["line"], 2);
}

/// A decoupled-PCL configuration on the MDP of at most 3 fragments, written to `dir/c.toml`.
fn tiny_decoupled_pcl(
    dir: &std::path::Path,
    alpha: f64,
    batch_size: usize,
    seed: u64,
) -> std::path::PathBuf {
    let config = dir.join("c.toml");
    std::fs::write(
        &config,
        format!(
            "algo = \"pcl\"\ndecoupled = true\nalpha = {alpha:?}\nmax_frags = 3\nbatch_size = {batch_size}\nseed = {seed}\n"
        ),
    )
    .unwrap();
    config
}

/// `bench train --from-checkpoint` times the run's own configuration from its trained weights.
#[test]
fn bench_train_starts_from_a_checkpoint() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let proxy = proxy.to_str().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let config = tiny_decoupled_pcl(dir.path(), 3.0, 5, 2);
    let run = dir.path().join("run");
    let run = run.to_str().unwrap();
    let (_, err, ok) = fragflow(
        &[
            "train",
            "--proxy",
            proxy,
            "--config",
            config.to_str().unwrap(),
            "--steps",
            "2",
            "--out",
            run,
        ],
        "",
    );
    assert!(ok, "{err}");
    let (out, err, ok) = fragflow(
        &[
            "bench",
            "train",
            "--proxy",
            proxy,
            "--from-checkpoint",
            run,
            "--warmup",
            "0",
            "--iterations",
            "1",
        ],
        "",
    );
    assert!(ok, "{err}");
    assert!(
        out.starts_with(&format!(
            "fragflow bench train: Pcl decoupled from {run} (step 2), batch 5,"
        )),
        "{out}"
    );
    // One timed iteration of the run's 5 trajectories: states, the split, 5 / total trajectories/s
    // (the row "fragflow fp32 …": the run's own precision).
    let row: Vec<f64> = out
        .lines()
        .find(|l| l.starts_with("fragflow fp32 "))
        .unwrap()
        .split_whitespace()
        .skip(2)
        .map(|x| x.parse().unwrap())
        .collect();
    assert!((5.0..=5.0 * 8.0).contains(&row[0]), "states: {out}");
    assert!((row[6] - 5.0 / row[5]).abs() < 0.05 * row[6], "{out}");
    let (_, err, ok) = fragflow(
        &[
            "bench",
            "train",
            "--proxy",
            proxy,
            "--from-checkpoint",
            run,
            "--alpha",
            "1",
        ],
        "",
    );
    assert!(!ok && err.contains("--alpha"), "{err}");
}

/// Killing a run after a checkpoint and resuming it gives the same iterations as a straight run.
#[test]
fn resume_continues_exactly() {
    resumes_exactly("");
}

/// A pipelined run too, resumed to more steps than it was started with: the batches of steps 3 to
/// 5 are sampled after 0, 0 and 1 updates as in the straight run (lags 2, 3, 3), from the weights
/// its checkpoint kept.
#[test]
fn a_pipelined_run_resumes_exactly() {
    if let Some(lags) = resumes_exactly("pipeline = true\npipeline_depth = 3\n") {
        assert_eq!(lags, [0, 1, 2, 3, 3]);
    }
}

/// A tiny decoupled PCL run (with `extra` config lines) run straight to 5 steps, and run to 2,
/// killed while writing step 3 and resumed to 5: the same metrics and samples. Returns the
/// straight run's `policy_lag`s (None without the proxy weights).
fn resumes_exactly(extra: &str) -> Option<Vec<u64>> {
    let proxy = common::proxy_dir()?;
    let proxy = proxy.to_str().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let config = tiny_decoupled_pcl(dir.path(), 1.0, 3, 5);
    let mut text = std::fs::read_to_string(&config).unwrap();
    text.push_str(extra);
    std::fs::write(&config, text).unwrap();
    let train = |extra: &[&str]| {
        let mut args = vec!["train", "--proxy", proxy, "--checkpoint-every", "2"];
        args.extend_from_slice(extra);
        let (_, err, ok) = fragflow(&args, "");
        assert!(ok, "{err}");
    };
    let (straight, split) = (dir.path().join("straight"), dir.path().join("split"));
    let c = config.to_str().unwrap();
    train(&[
        "--config",
        c,
        "--steps",
        "5",
        "--out",
        straight.to_str().unwrap(),
    ]);
    train(&[
        "--config",
        c,
        "--steps",
        "2",
        "--out",
        split.to_str().unwrap(),
    ]);
    // As if killed during step 3: its lines are written, its checkpoint is not.
    for name in ["metrics.jsonl", "samples.jsonl"] {
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(split.join(name))
            .unwrap();
        writeln!(f, "{}", json!({"step": 3, "smiles": "CCO", "reward": 0.5})).unwrap();
    }
    let (_, err, ok) = fragflow(
        &[
            "train",
            "--proxy",
            proxy,
            "--steps",
            "2",
            "--out",
            split.to_str().unwrap(),
        ],
        "",
    );
    assert!(
        !ok && err.contains("--resume"),
        "a new run must not overwrite a run: {err}"
    );
    train(&["--resume", split.to_str().unwrap(), "--steps", "5"]);
    let strip = |path: std::path::PathBuf| -> Vec<Value> {
        lines(&std::fs::read_to_string(path).unwrap())
            .into_iter()
            .map(|mut v| {
                for key in ["sample_s", "reward_s", "learn_s"] {
                    v.as_object_mut().unwrap().remove(key);
                }
                v
            })
            .collect()
    };
    assert_eq!(
        strip(split.join("metrics.jsonl")),
        strip(straight.join("metrics.jsonl"))
    );
    assert_eq!(
        strip(split.join("samples.jsonl")),
        strip(straight.join("samples.jsonl"))
    );
    let lags = strip(straight.join("metrics.jsonl"))
        .iter()
        .map(|m| m["policy_lag"].as_u64().unwrap())
        .collect();
    Some(lags)
}

/// `fragflow proxy install`: a known file lands in the cache that every command reads; any other
/// file is refused with both checksums named.
#[test]
fn proxy_install_puts_a_known_file_into_the_cache() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let cache = tempfile::tempdir().unwrap();
    let install = |file: &std::path::Path| {
        Command::new(env!("CARGO_BIN_EXE_fragflow"))
            .args(["proxy", "install"])
            .arg(file)
            .env("XDG_CACHE_HOME", cache.path())
            .output()
            .unwrap()
    };
    let out = install(&proxy.join("bengio2021flow_proxy.safetensors"));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let installed = cache
        .path()
        .join("fragflow/proxy/bengio2021flow_proxy.safetensors");
    assert!(installed.is_file());
    assert!(String::from_utf8_lossy(&out.stdout).contains(installed.to_str().unwrap()));
    let bogus = cache.path().join("weights.pkl.gz");
    std::fs::write(&bogus, b"not the weights").unwrap();
    let out = install(&bogus);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("SHA-256") && err.contains("f76ab480"), "{err}");
}

/// A GPU that is not there is refused with the fix, by every command that computes, before a run
/// directory is made; an unknown device name is refused by the parser.
#[test]
fn a_missing_gpu_is_a_clear_error() {
    if tch::Cuda::is_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let out = out.to_str().unwrap();
    for args in [
        vec![
            "train", "--algo", "tb", "--steps", "1", "--device", "cuda", "--out", out,
        ],
        vec!["serve", "--device", "cuda:1", "--data-dir", out],
        vec!["score", "--device", "cuda"],
    ] {
        let (_, stderr, ok) = fragflow(&args, "CCO\n");
        assert!(!ok, "{args:?} succeeded");
        assert!(
            stderr.contains("libtorch sees no CUDA device") && stderr.contains("--device cpu"),
            "{args:?}: {stderr}"
        );
    }
    assert!(
        !std::path::Path::new(out).exists(),
        "a run directory was made"
    );
    let (_, stderr, ok) = fragflow(&["train", "--device", "gpu"], "");
    assert!(
        !ok && stderr.contains("cpu, cuda, cuda:N or auto"),
        "{stderr}"
    );
}

/// `train --help` documents every run flag with the default a run gets (the training defaults).
#[test]
fn train_help_states_each_default() {
    let (help, _, ok) = fragflow(&["train", "--help"], "");
    assert!(ok);
    let defaults = fragflow::train::TrainConfig::default();
    for (flag, default) in [
        ("--algo", "tb".to_owned()),
        ("--steps", defaults.steps.to_string()),
        ("--seed", defaults.seed.to_string()),
        ("--batch-size", defaults.batch_size.to_string()),
        ("--max-frags", defaults.max_frags.to_string()),
    ] {
        // Each flag's entry: its line, then its description, up to the next flag's.
        let line = help
            .split("\n\n")
            .find(|entry| entry.trim_start().starts_with(&format!("{flag} ")))
            .unwrap_or_else(|| panic!("{flag} is not documented:\n{help}"));
        assert!(
            line.contains(&format!("[default: {default}]")),
            "{flag}: {line}"
        );
    }
}

/// A run that cannot start (no weights) leaves nothing behind; without a terminal, a run logs
/// its progress line by line, and `--max-frags` bounds its molecules.
#[test]
fn train_without_a_terminal_logs_progress_and_a_failed_start_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never");
    let (_, err, ok) = fragflow(
        &[
            "train",
            "--steps",
            "2",
            "--out",
            out.to_str().unwrap(),
            "--proxy",
            "/no/such/proxy.safetensors",
        ],
        "",
    );
    assert!(!ok, "{err}");
    assert!(
        !out.exists(),
        "a run that never started left {}",
        out.display()
    );
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let out = dir.path().join("run");
    let (_, err, ok) = fragflow(
        &[
            "train",
            "--steps",
            "3",
            "--batch-size",
            "2",
            "--max-frags",
            "2",
            "--out",
            out.to_str().unwrap(),
            "--proxy",
            proxy.to_str().unwrap(),
        ],
        "",
    );
    assert!(ok, "{err}");
    for step in 1..=3 {
        assert!(
            err.lines()
                .any(|l| l.starts_with(&format!("step {step}/3  loss "))),
            "{err}"
        );
    }
    for sample in common::read_jsonl(&out, "samples.jsonl") {
        assert!(sample["num_frags"].as_u64().unwrap() <= 2, "{sample}");
    }
}

#[test]
fn serve_says_when_a_host_name_does_not_resolve() {
    let (_, err, ok) = fragflow(&["serve", "--addr", "no-such-host.invalid:8110"], "");
    assert!(!ok);
    assert!(
        err.contains("the host name \"no-such-host.invalid\" does not resolve")
            && err.contains("[::1]:8110"),
        "{err}"
    );
    let (_, err, ok) = fragflow(&["serve", "--addr", "localhost:port"], "");
    assert!(!ok);
    assert!(err.contains("the port \"port\" is not a number"), "{err}");
}

/// `fragflow metrics` recomputes from a run's samples exactly what its trainer logged: the one
/// metric code that measures fragflow's runs and the paper code's alike.
#[test]
fn metrics_from_samples_are_the_trainers_own() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let (_, err, ok) = fragflow(
        &[
            "train",
            "--algo",
            "pcl",
            "--decoupled",
            "--steps",
            "4",
            "--batch-size",
            "16",
            "--max-frags",
            "4",
            "--out",
            out.to_str().unwrap(),
            "--proxy",
            proxy.to_str().unwrap(),
        ],
        "",
    );
    assert!(ok, "{err}");
    let samples = out.join("samples.jsonl");
    let (text, err, ok) = fragflow(&["metrics", "--samples", samples.to_str().unwrap()], "");
    assert!(ok, "{err}");
    let recomputed = lines(&text);
    let logged = common::read_jsonl(&out, "metrics.jsonl");
    assert_eq!(recomputed.len(), logged.len());
    for (ours, theirs) in recomputed.iter().zip(&logged) {
        for (key, logged_key) in [
            ("step", "step"),
            ("modes_0875", "modes_0875"),
            ("modes_09375", "modes"),
            ("batch_similarity", "batch_similarity"),
            ("reward_median", "reward_median"),
            ("mean_frags", "mean_frags"),
            ("unique_molecules", "unique_molecules"),
        ] {
            assert_eq!(ours[key], theirs[logged_key], "{key}: {ours} vs {theirs}");
        }
        let (a, b) = (
            ours["reward_mean"].as_f64().unwrap(),
            theirs["reward_mean"].as_f64().unwrap(),
        );
        assert!((a - b).abs() < 1e-12, "reward_mean {a} vs {b}");
    }
}

/// The shipped multi-objective example (issue 39): its path in the checkout.
fn moo_objective() -> String {
    common::example_objective().display().to_string()
}

/// The flat reward of a molecule's components under the example's weighted geometric mean (all
/// weights 1): clip(Π v_i^(1/4), 1e-4, 100).
fn geometric_reward(components: &Value) -> f64 {
    let values: Vec<f64> = ["seh", "qed", "sa", "mw"]
        .iter()
        .map(|name| components[name]["value"].as_f64().unwrap().max(0.0))
        .collect();
    values
        .iter()
        .map(|v| v.powf(0.25))
        .product::<f64>()
        .clamp(1e-4, 100.0)
}

#[test]
fn score_with_an_objective_writes_each_components_values() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let proxy = proxy.to_str().unwrap();
    let objective = moo_objective();
    let input = "CCO\nC1CC(\nCC(=O)Oc1ccccc1C(=O)O\n";
    let (out, err, ok) = fragflow(
        &["score", "--proxy", proxy, "--objective", &objective],
        input,
    );
    assert!(ok, "{err}");
    let out = lines(&out);
    assert_eq!(out.len(), 3);
    assert!(out[1]["error"].as_str().unwrap().contains("does not parse"));
    for record in [&out[0], &out[2]] {
        let c = &record["components"];
        // seh's raw value is the proxy's output / 8; sa's value is (10 - sa) / 9.
        let proxy_raw = record["proxy_raw"].as_f64().unwrap();
        assert!((c["seh"]["raw"].as_f64().unwrap() - proxy_raw / 8.0).abs() < 1e-6);
        let sa = c["sa"]["raw"].as_f64().unwrap();
        assert!((c["sa"]["value"].as_f64().unwrap() - (10.0 - sa) / 9.0).abs() < 1e-12);
        let reward = record["reward"].as_f64().unwrap();
        assert!(
            (reward - geometric_reward(c)).abs() < 1e-6 * reward.max(1e-4),
            "{record}"
        );
    }
    // Aspirin: MolWt 180.16, RDKit's QED 0.550.
    let aspirin = &out[2]["components"];
    assert!((aspirin["mw"]["raw"].as_f64().unwrap() - 180.159).abs() < 1e-3);
    assert!((aspirin["qed"]["raw"].as_f64().unwrap() - 0.5501).abs() < 1e-3);

    let (csv, err, ok) = fragflow(
        &[
            "score",
            "--proxy",
            proxy,
            "--objective",
            &objective,
            "--format",
            "csv",
        ],
        input,
    );
    assert!(ok, "{err}");
    let rows = common::csv_rows(&csv);
    assert_eq!(
        rows[0],
        [
            "line",
            "smiles",
            "proxy_raw",
            "reward",
            "error",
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
    assert!(rows.iter().all(|r| r.len() == rows[0].len()));
    assert_eq!(rows[3][7], out[2]["components"]["qed"]["raw"].to_string());
    // Without --objective, the output is the sEH task's as it always was: no components.
    let (plain, _, ok) = fragflow(&["score", "--proxy", proxy], "CCO\n");
    assert!(ok);
    assert!(lines(&plain)[0].get("components").is_none());

    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "[[component]]\nname = \"w\"\nkind = \"mw\"\ntransform = { kind = \"sigmoid\", low = 5, high = 1 }\n",
    )
    .unwrap();
    let (_, err, ok) = fragflow(
        &[
            "score",
            "--proxy",
            proxy,
            "--objective",
            bad.to_str().unwrap(),
        ],
        "CCO\n",
    );
    assert!(!ok);
    assert!(
        err.contains("component 0") && err.contains("`transform`") && err.contains("`low`"),
        "{err}"
    );
}

#[test]
fn a_run_trains_samples_and_resumes_under_its_objective() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let proxy = proxy.to_str().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let out = out.to_str().unwrap();
    let objective = moo_objective();
    let (_, err, ok) = fragflow(
        &[
            "train",
            "--objective",
            &objective,
            "--steps",
            "2",
            "--batch-size",
            "4",
            "--max-frags",
            "3",
            "--out",
            out,
            "--proxy",
            proxy,
        ],
        "",
    );
    assert!(ok, "{err}");
    let config = std::fs::read_to_string(dir.path().join("run/config.toml")).unwrap();
    assert!(
        config.contains("[[objective.component]]") && config.contains("kind = \"qed\""),
        "{config}"
    );
    let check = |samples: &[Value]| {
        for s in samples.iter().filter(|s| s["smiles"] != "") {
            let reward = s["reward"].as_f64().unwrap();
            let expected = geometric_reward(&s["components"]);
            assert!((reward - expected).abs() < 1e-6 * reward.max(1e-4), "{s}");
        }
        assert!(samples.iter().any(|s| s["smiles"] != ""));
    };
    let samples = lines(&std::fs::read_to_string(dir.path().join("run/samples.jsonl")).unwrap());
    assert_eq!(samples.len(), 8);
    check(&samples);
    // Resuming keeps the run's objective (config.toml's), and sampling scores under it too.
    let (_, err, ok) = fragflow(
        &["train", "--resume", out, "--steps", "3", "--proxy", proxy],
        "",
    );
    assert!(ok, "{err}");
    let samples = lines(&std::fs::read_to_string(dir.path().join("run/samples.jsonl")).unwrap());
    assert_eq!(samples.len(), 12);
    check(&samples[8..]);
    let (drawn, err, ok) = fragflow(
        &["sample", "--checkpoint", out, "-n", "4", "--proxy", proxy],
        "",
    );
    assert!(ok, "{err}");
    let drawn = lines(&drawn);
    check(&drawn);
    // `sample --objective` draws the same molecules from the run's policy and scores them under
    // the other objective: here QED alone, so each reward is the molecule's QED.
    let qed = dir.path().join("qed.toml");
    std::fs::write(
        &qed,
        "combine = \"sum\"\n[[component]]\nname = \"drug-likeness\"\nkind = \"qed\"\nweight = 1.0\n",
    )
    .unwrap();
    let (rescored, err, ok) = fragflow(
        &[
            "sample",
            "--checkpoint",
            out,
            "-n",
            "4",
            "--proxy",
            proxy,
            "--objective",
            qed.to_str().unwrap(),
        ],
        "",
    );
    assert!(ok, "{err}");
    let rescored = lines(&rescored);
    assert_eq!(rescored.len(), drawn.len());
    for (a, b) in drawn.iter().zip(&rescored) {
        assert_eq!(a["smiles"], b["smiles"]);
        if b["smiles"] == "" {
            continue;
        }
        let components = b["components"].as_object().unwrap();
        assert_eq!(components.len(), 1, "{b}");
        let qed = components["drug-likeness"]["raw"].as_f64().unwrap();
        assert_eq!(qed, a["components"]["qed"]["raw"].as_f64().unwrap());
        assert!(
            (b["reward"].as_f64().unwrap() - qed.clamp(1e-4, 100.0)).abs() < 1e-6,
            "{b}"
        );
    }
}

/// Issue 39: a mode in modes.jsonl carries its components' values, as its sample does.
#[test]
fn a_runs_modes_carry_their_component_values() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("config.toml");
    std::fs::write(&config, "mode_threshold = 0.05\n").unwrap();
    let out = dir.path().join("run");
    let objective = moo_objective();
    let (_, err, ok) = fragflow(
        &[
            "train",
            "--config",
            config.to_str().unwrap(),
            "--objective",
            &objective,
            "--steps",
            "2",
            "--batch-size",
            "4",
            "--max-frags",
            "3",
            "--out",
            out.to_str().unwrap(),
            "--proxy",
            proxy.to_str().unwrap(),
        ],
        "",
    );
    assert!(ok, "{err}");
    let samples = common::read_jsonl(&out, "samples.jsonl");
    let modes = common::read_jsonl(&out, "modes.jsonl");
    assert!(!modes.is_empty());
    for m in &modes {
        let sample = samples.iter().find(|s| s["smiles"] == m["smiles"]).unwrap();
        assert_eq!(m["components"], sample["components"], "{m}");
    }
}

/// `fragflow parity runs` on the paper code's committed runs against themselves: every value is
/// the same on both sides, U is half of n², p is 1, runs that stopped short of a horizon give no
/// value there, the sides go by the names given, and the figures are written.
#[test]
fn parity_runs_of_the_paper_codes_runs_against_themselves() {
    let committed = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("docs/results/paper-code-parity/paper-code");
    let dir = tempfile::tempdir().unwrap();
    // The committed runs cut to 200 iterations (seeds 1 to 3) and 80 (seeds 4 and 5): what the test
    // expects stays true as the runs grow.
    let runs = dir.path().join("paper-code");
    for (seed, keep) in [(1, 200), (2, 200), (3, 200), (4, 80), (5, 80)] {
        let run = format!("dpcl-seed{seed}");
        let text =
            std::fs::read_to_string(committed.join(&run).join("batch_metrics.jsonl")).unwrap();
        let lines: Vec<&str> = text.lines().take(keep).collect();
        assert_eq!(
            lines.len(),
            keep,
            "{run} is committed to {keep} iterations at least"
        );
        std::fs::create_dir_all(runs.join(&run)).unwrap();
        std::fs::write(
            runs.join(&run).join("batch_metrics.jsonl"),
            lines.join("\n") + "\n",
        )
        .unwrap();
    }
    let runs = runs.to_str().unwrap();
    let out = dir.path().join("out");
    let (table, err, ok) = fragflow(
        &[
            "parity",
            "runs",
            "--paper",
            runs,
            "--fragflow",
            runs,
            "--method",
            "dpcl=dpcl",
            "--at",
            "10,200",
            "--out",
            out.to_str().unwrap(),
            "--names",
            "first side,second side",
        ],
        "",
    );
    assert!(ok, "{err}");
    assert!(table.contains("| modes ≥ 0.875 at H | 200 |"), "{table}");
    assert!(
        table.contains("| metric | H | first side | second side | U | p |"),
        "{table}"
    );
    let text = std::fs::read_to_string(out.join("runs.json")).unwrap();
    let comparisons: Vec<Value> = serde_json::from_str(&text).unwrap();
    assert_eq!(comparisons.len(), 2 * 6);
    for c in &comparisons {
        let (ours, theirs) = (&c["fragflow"], &c["paper_code"]);
        assert_eq!(ours, theirs, "{c}");
        let n = theirs["values"].as_array().unwrap().len() as f64;
        assert_eq!(c["u"].as_f64(), Some(n * n / 2.0), "{c}");
        assert_eq!(c["p"].as_f64(), Some(1.0), "{c}");
    }
    // Seeds 4 and 5 stop before iteration 200: three seeds there, five at 10.
    let seeds = |at: u64| {
        comparisons
            .iter()
            .find(|c| c["at"] == at && c["metric"] == "modes_0875")
            .map(|c| c["paper_code"]["seeds"].clone())
    };
    assert_eq!(seeds(10), Some(json!([1, 2, 3, 4, 5])));
    assert_eq!(seeds(200), Some(json!([1, 2, 3])));
    for key in [
        "modes_0875",
        "batch_similarity",
        "reward_median",
        "mean_frags",
    ] {
        assert!(out.join(format!("dpcl-{key}.png")).is_file(), "{key}");
    }
}
