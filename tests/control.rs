//! Continuous control end to end: `fragflow control check` on dm_control's own episodes, and a
//! short SAC run that a resume reproduces exactly, and a tiny control study with its report.

mod common;

use std::process::Command;

fn fragflow(args: &[&str]) -> (String, String, bool) {
    let out = Command::new(env!("CARGO_BIN_EXE_fragflow"))
        .args(args)
        .output()
        .expect("the fragflow binary runs");
    (
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
        out.status.success(),
    )
}

#[test]
fn check_replays_the_golden_episodes_of_all_twelve_tasks() {
    let Some(golden) = common::golden_dir() else {
        return;
    };
    let dir = golden.join("dmc");
    let (out, err, ok) = fragflow(&["control", "check", "--golden", dir.to_str().unwrap()]);
    assert!(ok, "{out}\n{err}");
    let rows: Vec<&str> = out.lines().filter(|l| l.ends_with(" yes")).collect();
    assert_eq!(rows.len(), 12, "{out}");
    assert!(out.contains("all 12 tasks within 1e-6"), "{out}");
}

#[test]
fn check_fails_and_names_the_task_that_drifts() {
    let Some(golden) = common::golden_dir() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(golden.join("dmc/pendulum-swingup.jsonl")).unwrap();
    let mut episodes: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let rewards = episodes[0]["rewards"].as_array_mut().unwrap();
    rewards[10] = serde_json::json!(rewards[10].as_f64().unwrap() + 1e-3);
    let lines: Vec<String> = episodes.iter().map(|e| e.to_string()).collect();
    std::fs::write(tmp.path().join("pendulum-swingup.jsonl"), lines.join("\n")).unwrap();

    let dir = tmp.path().to_str().unwrap();
    let (out, err, ok) = fragflow(&["control", "check", "--golden", dir]);
    assert!(!ok);
    assert!(
        out.contains("pendulum-swingup") && out.contains(" NO"),
        "{out}"
    );
    assert!(err.contains("1 of 1 tasks exceed the tolerance"), "{err}");
    // A looser tolerance accepts the same drift.
    let (_, err, ok) = fragflow(&["control", "check", "--golden", dir, "--tolerance", "0.01"]);
    assert!(ok, "{err}");
}

/// The settings of the short cartpole-swingup runs below: two 1,000-step episodes, an epoch (and
/// an evaluation) after each, updates from step 200 on with a small batch (the default update:
/// fused on this CPU).
fn train_args<'a>(out: &'a str, steps: &'a str) -> Vec<&'a str> {
    vec![
        "control",
        "train",
        "--task",
        "cartpole-swingup",
        "--scale",
        "4",
        "--temperature",
        "uniform",
        "--steps",
        steps,
        "--seed",
        "3",
        "--epoch-steps",
        "1000",
        "--random-steps",
        "500",
        "--start-training",
        "200",
        "--batch-size",
        "64",
        "--eval-episodes",
        "3",
        "--out",
        out,
    ]
}

/// metrics.jsonl without the wall-clock field, the only one a resume may change.
fn metrics(dir: &std::path::Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|line| {
            let mut value: serde_json::Value = serde_json::from_str(line).unwrap();
            value.as_object_mut().unwrap().remove("elapsed_s");
            value
        })
        .collect()
}

fn checkpoint_files(dir: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    let at = dir.join("checkpoints/2000");
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(&at)
        .unwrap()
        .map(|entry| {
            let path = entry.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            (name, std::fs::read(&path).unwrap())
        })
        .collect();
    files.sort();
    for file in ["checkpoint.json", "replay.bin"] {
        files.push((file.into(), std::fs::read(dir.join(file)).unwrap()));
    }
    files
}

/// With autograd's update too, a resume is exact; and a run cannot be resumed with the other
/// update, whose results agree only to rounding.
#[test]
fn a_resumed_autograd_run_is_the_straight_run_and_keeps_its_update() {
    let tmp = tempfile::tempdir().unwrap();
    let (straight, resumed) = (tmp.path().join("straight"), tmp.path().join("resumed"));
    let (s, r) = (straight.to_str().unwrap(), resumed.to_str().unwrap());
    let with = |out, steps, extra: &[&'static str]| {
        let mut args = train_args(out, steps);
        args.extend(["--update", "autograd"]);
        args.extend(extra);
        args
    };
    let (out, err, ok) = fragflow(&with(s, "2000", &[]));
    assert!(ok, "{out}\n{err}");
    let (out, err, ok) = fragflow(&with(r, "1000", &[]));
    assert!(ok, "{out}\n{err}");
    let mut fused = train_args(r, "2000");
    fused.push("--resume");
    let (_, err, ok) = fragflow(&fused);
    assert!(!ok && err.contains("other settings"), "{err}");
    let (out, err, ok) = fragflow(&with(r, "2000", &["--resume"]));
    assert!(ok, "{out}\n{err}");
    assert_eq!(metrics(&resumed), metrics(&straight));
    assert!(
        checkpoint_files(&straight) == checkpoint_files(&resumed),
        "the checkpoints at step 2,000 differ"
    );
}

#[test]
fn a_resumed_sac_run_is_the_straight_run() {
    let tmp = tempfile::tempdir().unwrap();
    let straight = tmp.path().join("straight");
    let resumed = tmp.path().join("resumed");
    let (s, r) = (straight.to_str().unwrap(), resumed.to_str().unwrap());

    let (out, err, ok) = fragflow(&train_args(s, "2000"));
    assert!(ok, "{out}\n{err}");
    assert!(out.contains("finished 2000 steps"), "{out}");

    // The first half, then the same run resumed from its step-1,000 checkpoint to the end.
    let (out, err, ok) = fragflow(&train_args(r, "1000"));
    assert!(ok, "{out}\n{err}");
    let (_, err, ok) = fragflow(&train_args(r, "2000"));
    assert!(!ok, "a second start without --resume is refused");
    assert!(err.contains("pass --resume"), "{err}");
    let mut resume = train_args(r, "2000");
    resume.push("--resume");
    let (out, err, ok) = fragflow(&resume);
    assert!(ok, "{out}\n{err}");

    let lines = metrics(&straight);
    assert_eq!(lines.len(), 2);
    assert_eq!(lines[1]["updates"], 1000);
    assert!(lines[1]["entropy"].is_number() && lines[1]["temperature"].is_number());
    assert_eq!(metrics(&resumed), lines);
    assert!(
        checkpoint_files(&straight) == checkpoint_files(&resumed),
        "the checkpoints at step 2,000 differ"
    );

    // Resuming to fewer steps than the checkpoint's is refused, and changes nothing.
    let mut shorter = train_args(r, "1000");
    shorter.push("--resume");
    let (_, err, ok) = fragflow(&shorter);
    assert!(!ok && err.contains("not shorten"), "{err}");
    let (_, err, ok) = fragflow(&resume);
    assert!(ok, "{err}");
}

const TINY_STUDY: &str = r#"
name = "tiny-dmc"
kind = "control"
seeds = [5]

[base]
task = "cartpole-swingup"
steps = 1000
epoch_steps = 500
random_steps = 500
start_training = 200
batch_size = 32
eval_episodes = 2

[[methods]]
name = "decoupled"
temperature = "decoupled"
scale = [1.0, 4.0]
"#;

#[test]
fn a_control_study_runs_its_grid_and_reports_it() {
    let tmp = tempfile::tempdir().unwrap();
    let config = tmp.path().join("tiny-dmc.toml");
    std::fs::write(&config, TINY_STUDY).unwrap();
    let (study_dir, report_dir) = (tmp.path().join("study"), tmp.path().join("report"));
    let study = [
        "study",
        "--config",
        config.to_str().unwrap(),
        "--out",
        study_dir.to_str().unwrap(),
        "--jobs",
        "2",
    ];
    let (out, err, ok) = fragflow(&study);
    assert!(ok, "{out}\n{err}");
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(study_dir.join("study.json")).unwrap())
            .unwrap();
    assert_eq!(record["kind"], "control");
    let runs = record["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    for run in runs {
        assert_eq!(run["status"], "finished", "{record}");
        assert_eq!(run["step"], 1000, "{record}");
        let dir = study_dir.join(run["name"].as_str().unwrap());
        assert_eq!(metrics(&dir).len(), 2, "{}", dir.display());
    }
    let scale4 = study_dir.join("decoupled-scale4-seed5");
    let config_text = std::fs::read_to_string(scale4.join("config.toml")).unwrap();
    assert!(config_text.contains("scale = 4.0"), "{config_text}");

    // Run again: everything is finished, nothing is trained again.
    let before = std::fs::read(scale4.join("checkpoint.json")).unwrap();
    let (_, err, ok) = fragflow(&study);
    assert!(ok && err.contains("2 runs (2 finished)"), "{err}");
    assert_eq!(
        std::fs::read(scale4.join("checkpoint.json")).unwrap(),
        before
    );

    let (out, err, ok) = fragflow(&[
        "report",
        study_dir.to_str().unwrap(),
        "--out",
        report_dir.to_str().unwrap(),
    ]);
    assert!(ok, "{out}\n{err}");
    assert!(
        out.contains("| decoupled-scale4 | cartpole-swingup | 4 |"),
        "{out}"
    );
    let md = std::fs::read_to_string(report_dir.join("report.md")).unwrap();
    assert!(md.contains("| s = 1 | s = 4 |"), "{md}");
    for file in [
        "cartpole-swingup-scale1-test_reward.png",
        "cartpole-swingup-scale4-temperature.png",
        "study.json",
        "decoupled-scale1-seed5/metrics.jsonl",
    ] {
        assert!(report_dir.join(file).is_file(), "{file}");
    }
    // The copied data alone regenerates the report.
    let (again, err, ok) = fragflow(&["report", report_dir.to_str().unwrap()]);
    assert!(ok, "{err}");
    assert_eq!(again, out);
}
