//! The twelve tasks against dm_control's own episodes (the golden set, `FRAGFLOW_GOLDEN_DIR/dmc`, by
//! default ../shared/golden/dmc beside the checkout): every observation, reward, discount and final
//! state within 1e-6.

use std::path::PathBuf;

use fragflow_dmc::golden::check_dir;
use fragflow_dmc::{default_suite_dir, TaskName};

fn golden_dir() -> Option<PathBuf> {
    let root = std::env::var_os("FRAGFLOW_GOLDEN_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../../shared/golden"
            ))
        });
    let dir = root.join("dmc");
    if dir.is_dir() {
        Some(dir)
    } else if std::env::var_os("CI").is_some() || std::env::var_os("FRAGFLOW_GOLDEN_DIR").is_some()
    {
        panic!(
            "the golden DeepMind Control episodes are missing at {}",
            dir.display()
        );
    } else {
        eprintln!(
            "SKIPPED: no golden episodes at {} (set FRAGFLOW_GOLDEN_DIR)",
            dir.display()
        );
        None
    }
}

#[test]
fn every_task_replays_dm_controls_episodes() {
    let Some(dir) = golden_dir() else { return };
    let diffs = check_dir(&dir, &default_suite_dir()).unwrap();
    for d in &diffs {
        eprintln!(
            "{:<18} episodes {} steps {:>4}  observation {:.1e}  reward {:.1e}  discount {:.1e}  state {:.1e}",
            d.task.as_str(), d.episodes, d.steps, d.observation, d.reward, d.discount, d.state
        );
    }
    let tasks: Vec<TaskName> = diffs.iter().map(|d| d.task).collect();
    assert_eq!(
        tasks,
        TaskName::ALL.to_vec(),
        "every task has golden episodes"
    );
    for d in &diffs {
        assert!(d.episodes >= 2, "{}", d.task);
        assert!(d.largest() <= 1e-6, "{}: {d:?}", d.task);
    }
}
