//! `fragflow study` on a tiny grid: killed mid-way (SIGKILL of the study process) and re-run with
//! the same command, it continues without redoing a finished iteration; then `fragflow report`
//! regenerates the same report from the committed-size summaries alone.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const TINY: &str = r#"
name = "tiny"
seeds = [0]
checkpoint_every = 50

[base]
steps = 3
batch_size = 4
max_frags = 3

[[methods]]
name = "tb"
algo = "tb"

[[methods]]
name = "pcl"
algo = "pcl"
alpha = 1.0
steps = 100
"#;

fn study(config: &Path, out: &Path, proxy: &Path) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_fragflow"));
    command
        .arg("study")
        .arg("--config")
        .arg(config)
        .arg("--out")
        .arg(out)
        .args(["--jobs", "1"])
        .arg("--proxy")
        .arg(proxy)
        .env("RUST_BACKTRACE", "0")
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    command
}

fn read(path: PathBuf) -> String {
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn steps(metrics: &str) -> Vec<u64> {
    metrics
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["step"]
                .as_u64()
                .unwrap()
        })
        .collect()
}

#[test]
fn a_killed_study_continues_where_it_stopped_and_its_report_regenerates() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let config = tmp.path().join("tiny.toml");
    std::fs::write(&config, TINY).unwrap();
    let out = tmp.path().join("study");
    let (tb, pcl) = (out.join("tb-seed0"), out.join("pcl-seed0"));

    // First invocation: tb finishes, pcl gets a few steps in; then the study is SIGKILLed.
    let mut first = study(&config, &out, &proxy).spawn().unwrap();
    let metric_lines = |dir: &Path| {
        std::fs::read_to_string(dir.join("metrics.jsonl")).map_or(0, |t| t.lines().count())
    };
    let every = Duration::from_millis(50);
    common::wait_until("pcl's second step", Duration::from_secs(300), every, || {
        metric_lines(&pcl) >= 2
    });
    first.kill().unwrap();
    first.wait().unwrap();
    // The kernel sends the orphaned run SIGTERM; it completes its iteration and checkpoints.
    common::wait_until("pcl to stop", Duration::from_secs(120), every, || {
        std::fs::read_to_string(pcl.join("train.log"))
            .is_ok_and(|t| t.contains("stopped by a signal"))
    });
    let tb_metrics = read(tb.join("metrics.jsonl"));
    let tb_modified = std::fs::metadata(tb.join("metrics.jsonl"))
        .unwrap()
        .modified()
        .unwrap();
    assert_eq!(steps(&tb_metrics), [1, 2, 3]);
    let pcl_before = read(pcl.join("metrics.jsonl"));
    let k = steps(&pcl_before).len() as u64;
    assert!((2..100).contains(&k), "pcl stopped after {k} steps");
    let checkpoint: serde_json::Value =
        serde_json::from_str(&read(pcl.join("checkpoint.json"))).unwrap();
    assert_eq!(
        checkpoint["step"], k,
        "every finished iteration is in the checkpoint"
    );
    let record: serde_json::Value = serde_json::from_str(&read(out.join("study.json"))).unwrap();
    assert_eq!(record["runs"][0]["status"], "finished");

    // The same command again: tb is skipped, pcl resumes at step k and finishes.
    let second = study(&config, &out, &proxy).output().unwrap();
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert!(second.status.success(), "{stderr}");
    assert!(stderr.contains("2 runs (1 finished)"), "{stderr}");
    assert!(stderr.contains("resuming pcl-seed0"), "{stderr}");
    assert!(
        !stderr.contains("tb-seed0 (log"),
        "tb was started again: {stderr}"
    );
    assert_eq!(read(tb.join("metrics.jsonl")), tb_metrics);
    assert_eq!(
        std::fs::metadata(tb.join("metrics.jsonl"))
            .unwrap()
            .modified()
            .unwrap(),
        tb_modified
    );
    let log = read(pcl.join("train.log"));
    assert!(log.contains(&format!("at step {k}\n")), "{log}");
    let pcl_after = read(pcl.join("metrics.jsonl"));
    assert_eq!(steps(&pcl_after), (1..=100).collect::<Vec<_>>());
    assert!(
        pcl_after.starts_with(&pcl_before),
        "the steps before the kill were rewritten"
    );
    let record: serde_json::Value = serde_json::from_str(&read(out.join("study.json"))).unwrap();
    assert!(record["runs"]
        .as_array()
        .unwrap()
        .iter()
        .all(|r| r["status"] == "finished"));
    // Each invocation names the commit its binary was built from, not the checkout's HEAD now.
    let invocations = record["invocations"].as_array().unwrap();
    assert_eq!(invocations.len(), 2);
    assert!(invocations
        .iter()
        .all(|i| i["commit"] == env!("FRAGFLOW_BUILD_COMMIT")));

    // A third invocation has nothing to do.
    let third = study(&config, &out, &proxy).output().unwrap();
    assert!(third.status.success());
    assert!(String::from_utf8_lossy(&third.stderr).contains("2 runs (2 finished)"));

    // The report from the full runs, then from the copied summaries alone: the same report.
    let (summaries, again) = (tmp.path().join("summaries"), tmp.path().join("again"));
    common::report(&out, Some(&summaries));
    assert!(!summaries.join("pcl-seed0/samples.jsonl").exists());
    common::report(&summaries, Some(&again));
    let md = read(summaries.join("report.md"));
    assert_eq!(read(again.join("report.md")), md);
    for needle in [
        "| tb | 1 | 3 |",
        "| pcl | 1 | 100 |",
        "| pcl-seed0 | Finished | 100/100 |",
    ] {
        assert!(md.contains(needle), "{needle} not in\n{md}");
    }
    for png in [
        "median_reward.png",
        "modes_0875.png",
        "modes_09375.png",
        "fragments.png",
    ] {
        let bytes = std::fs::read(again.join(png)).unwrap();
        assert!(bytes.starts_with(b"\x89PNG") && bytes.len() > 5000, "{png}");
    }
}

/// Every committed study report (docs/results/<study>/) is what `fragflow report` makes of the
/// committed run summaries beside it.
#[test]
fn committed_reports_regenerate_from_their_summaries() {
    let results = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/results");
    for entry in std::fs::read_dir(&results).unwrap() {
        let dir = entry.unwrap().path();
        if !dir.join("study.json").is_file() {
            continue;
        }
        let tmp = tempfile::tempdir().unwrap();
        common::report(&dir, Some(tmp.path()));
        assert_eq!(
            read(tmp.path().join("report.md")),
            read(dir.join("report.md")),
            "{} does not regenerate",
            dir.display()
        );
    }
}

const TWO_RUNS: &str = r#"
name = "two"
seeds = [0]
checkpoint_every = 2

[base]
steps = 3
batch_size = 4
max_frags = 3

[[methods]]
name = "tb"
algo = "tb"

[[methods]]
name = "pcl"
algo = "pcl"
alpha = 1.0
"#;

/// `--slurm --dry-run` writes the array script (one task per run, requeued when preempted) and
/// study.json; the script itself, run by bash as Slurm would run it, once per task and both at
/// once, trains each task's run; `fragflow report` then reports both.
#[test]
fn a_slurm_array_script_trains_one_run_per_task() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let config = tmp.path().join("two.toml");
    std::fs::write(&config, TWO_RUNS).unwrap();
    let out = tmp.path().join("study");
    let dry = Command::new(env!("CARGO_BIN_EXE_fragflow"))
        .args(["study", "--slurm", "--dry-run", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .arg("--proxy")
        .arg(&proxy)
        .output()
        .unwrap();
    assert!(dry.status.success(), "{dry:?}");
    let printed = String::from_utf8(dry.stdout).unwrap();
    assert_eq!(printed, read(out.join("study.sbatch")));
    for line in [
        "#SBATCH --array=0-1",
        "#SBATCH --requeue",
        "#SBATCH --cpus-per-task=1",
    ] {
        assert!(printed.lines().any(|l| l == line), "{line}\n{printed}");
    }
    assert!(
        printed.contains("--task \"$SLURM_ARRAY_TASK_ID\""),
        "{printed}"
    );
    let record: serde_json::Value = serde_json::from_str(&read(out.join("study.json"))).unwrap();
    assert_eq!(record["runs"][0]["status"], "pending");
    assert_eq!(record["runs"][1]["name"], "pcl-seed0");

    let tasks: Vec<_> = (0..2)
        .map(|task| {
            Command::new("bash")
                .arg(out.join("study.sbatch"))
                .env("SLURM_ARRAY_TASK_ID", task.to_string())
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    for task in tasks {
        let done = task.wait_with_output().unwrap();
        assert!(
            done.status.success(),
            "{}",
            String::from_utf8_lossy(&done.stderr)
        );
    }
    let record: serde_json::Value = serde_json::from_str(&read(out.join("study.json"))).unwrap();
    for run in 0..2 {
        assert_eq!(record["runs"][run]["status"], "finished", "{record}");
    }
    // Both tasks ran at once and each wrote its own invocation, with its time, beside the
    // submission's.
    let mut tasks: Vec<_> = record["invocations"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|i| i["elapsed_s"].as_f64().unwrap() > 0.0)
        .map(|i| i["task"].as_u64().unwrap())
        .collect();
    tasks.sort();
    assert_eq!(tasks, [0, 1], "{record}");
    for dir in ["tb-seed0", "pcl-seed0"] {
        assert_eq!(steps(&read(out.join(dir).join("metrics.jsonl"))), [1, 2, 3]);
    }
    let table = common::report(&out, None);
    assert!(
        table.contains("| tb |") && table.contains("| pcl |"),
        "{table}"
    );
    let md = read(out.join("report.md"));
    assert!(md.contains("over 3 invocation(s)"), "{md}");
}

/// Every study file the checkout ships describes a study (each run's configuration valid).
#[test]
fn the_shipped_studies_parse() {
    let studies = Path::new(env!("CARGO_MANIFEST_DIR")).join("studies");
    for entry in std::fs::read_dir(&studies).unwrap() {
        let path = entry.unwrap().path();
        let text = read(path.clone());
        let parsed = match fragflow::study::plan::kind_of(&text).unwrap() {
            fragflow::run_dir::RunKind::Molecule => {
                fragflow::study::plan::MoleculeStudy::from_toml(&text).map(|s| s.runs.len())
            }
            fragflow::run_dir::RunKind::Control => {
                fragflow::study::plan::ControlStudy::from_toml(&text).map(|s| s.runs.len())
            }
        };
        assert!(parsed.is_ok(), "{}: {:?}", path.display(), parsed.err());
    }
    let moo = read(studies.join("seh-moo.toml"));
    let study = fragflow::study::plan::MoleculeStudy::from_toml(&moo).unwrap();
    assert_eq!(study.runs.len(), 2 * 5 * 3);
    assert_eq!(
        study.runs[3].config.objective.label(),
        "geometric(seh×4, qed, sa, mw)"
    );
}

/// Issue 39: a study whose objective is a grid axis reports each group's Pareto front and
/// hypervolume, each method's over its objectives, and a test between the methods' per-run
/// hypervolumes.
#[test]
fn a_multi_objective_study_reports_its_fronts() {
    let Some(proxy) = common::proxy_dir() else {
        return;
    };
    let objective = |weight: u32| {
        format!(
            "{{ component = [{{ name = \"qed\", kind = \"qed\", weight = {weight} }}, \
             {{ name = \"sa\", kind = \"sa\", transform = {{ kind = \"linear\", low = 10, high = 1 }} }}] }}"
        )
    };
    let text = format!(
        "name = \"moo\"\nseeds = [0, 1]\n[base]\nsteps = 2\nbatch_size = 8\nmax_frags = 3\n\
         [[methods]]\nname = \"tb\"\nalgo = \"tb\"\nobjective = [{}, {}]\n\
         [[methods]]\nname = \"pcl\"\nalgo = \"pcl\"\ndecoupled = true\nobjective = [{}, {}]\n",
        objective(1),
        objective(3),
        objective(1),
        objective(3)
    );
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("moo.toml");
    std::fs::write(&config, text).unwrap();
    let out = dir.path().join("out");
    let status = study(&config, &out, &proxy).status().unwrap();
    assert!(status.success());
    // The report writes each run's summary.json from its samples.
    let report = common::report(&out, None);
    let summary: serde_json::Value =
        serde_json::from_str(&read(out.join("tb-objective2-seed1/summary.json"))).unwrap();
    assert_eq!(summary["components"], serde_json::json!(["qed", "sa"]));
    let front = summary["front"].as_array().unwrap();
    assert!(!front.is_empty());
    // No molecule of the front beats another on both components.
    for a in front {
        for b in front {
            let (a, b) = (&a["values"], &b["values"]);
            let beats = a[0].as_f64() >= b[0].as_f64() && a[1].as_f64() >= b[1].as_f64() && a != b;
            assert!(!beats, "{a} dominates {b}");
        }
    }
    let md = read(out.join("report.md"));
    assert!(md.contains("## Objective space"), "{report}");
    assert!(md.contains("](fronts_1.png)") && out.join("fronts_1.png").is_file());
    for group in [
        "| tb-objective1 | qed, sa |",
        "| tb-objective2 | qed, sa |",
        "| tb | 2 | 4 |",
        "| pcl | 2 | 4 |",
        "* tb against pcl: U = ",
        " of 16, two-sided p = ",
    ] {
        assert!(md.contains(group), "{group} not in:\n{md}");
    }
}
