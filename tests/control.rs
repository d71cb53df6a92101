//! Continuous control end to end: `fragflow control check` on dm_control's own episodes.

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
