//! `fragflow study --slurm` on a real one-node Slurm cluster (slurmctld + slurmd started by the
//! test): a two-run study submitted as a job array finishes and reports; one of its tasks, requeued
//! mid-run as a preemption would requeue it, checkpoints on Slurm's SIGTERM and its second start
//! continues from that checkpoint, redoing no finished step.

mod common;

use std::process::Command;
use std::time::Duration;

use common::slurm::Slurm;

const STUDY: &str = r#"
name = "two"
seeds = [0]
checkpoint_every = 1000

[base]
batch_size = 4
max_frags = 3

[[methods]]
name = "tb"
algo = "tb"
steps = 3

[[methods]]
name = "pcl"
algo = "pcl"
alpha = 1.0
steps = 150
"#;

fn steps(dir: &std::path::Path) -> Vec<u64> {
    std::fs::read_to_string(dir.join("metrics.jsonl"))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .map(|v| v["step"].as_u64().unwrap())
        .collect()
}

fn wait(what: &str, slurm: &Slurm, done: impl FnMut() -> bool) {
    let what = format!(
        "{what} (the cluster's logs are in {})",
        slurm.dir().display()
    );
    common::wait_until(
        &what,
        Duration::from_secs(300),
        Duration::from_millis(100),
        done,
    );
}

#[test]
fn a_study_runs_as_a_slurm_array_and_a_requeued_task_resumes() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let Some(slurm) = Slurm::start() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let config = tmp.path().join("two.toml");
    std::fs::write(&config, STUDY).unwrap();
    let out = tmp.path().join("study");
    let submitted = Command::new(env!("CARGO_BIN_EXE_fragflow"))
        .args(["study", "--slurm", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .arg("--proxy")
        .arg(&proxy)
        .env("SLURM_CONF", slurm.conf())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&submitted.stderr);
    assert!(submitted.status.success(), "{stderr}");
    let job = stderr
        .split("as Slurm job array ")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .unwrap_or_else(|| panic!("no job id in: {stderr}"))
        .to_owned();

    // Task 1 (pcl) is requeued mid-run: Slurm sends it SIGTERM, it checkpoints, and it starts again.
    let pcl = out.join("pcl-seed0");
    wait("pcl's fifth step", &slurm, || steps(&pcl).len() >= 5);
    let requeued = slurm
        .command("scontrol")
        .args(["requeue", &format!("{job}_1")])
        .output()
        .unwrap();
    assert!(requeued.status.success(), "{requeued:?}");
    // Slurm holds a requeued task back for a while (against requeue storms); start it now.
    let task = format!("{job}_1");
    wait("the requeued task to be pending", &slurm, || {
        let state = slurm
            .command("squeue")
            .args(["-h", "-j", &task, "-o", "%t"])
            .output()
            .unwrap();
        String::from_utf8_lossy(&state.stdout).trim() == "PD"
    });
    let released = slurm
        .command("scontrol")
        .args(["update", &format!("JobId={task}"), "StartTime=now"])
        .output()
        .unwrap();
    assert!(released.status.success(), "{released:?}");
    wait("the array to finish", &slurm, || !slurm.active(&job));

    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("study.json")).unwrap()).unwrap();
    for run in 0..2 {
        assert_eq!(record["runs"][run]["status"], "finished", "{record}");
    }
    assert_eq!(steps(&out.join("tb-seed0")), [1, 2, 3]);
    assert_eq!(steps(&pcl), (1..=150).collect::<Vec<_>>());
    let log = std::fs::read_to_string(out.join(format!("slurm-{job}_1.log"))).unwrap();
    assert!(log.contains("resuming pcl-seed0"), "{log}");
    let train_log = std::fs::read_to_string(pcl.join("train.log")).unwrap();
    assert!(train_log.contains("stopped by a signal"), "{train_log}");

    let table = common::report(&out, None);
    assert!(table.contains("| pcl | 1 |"), "{table}");
}
