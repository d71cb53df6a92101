//! `fragflow study --slurm`: a study as a Slurm job array, as the paper's studies ran. Task K runs
//! `fragflow study --task K`, the study's run K, in the study directory (which must be on storage
//! every node sees). A preempted task gets SIGTERM, checkpoints, and is requeued (`--requeue`); the
//! requeued task resumes from the checkpoint. Submitting the same script again continues what is
//! unfinished (finished runs end at once), as re-running `fragflow study` does.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::Context;
use fragflow::device::DeviceChoice;
use fragflow::study::StudyRecord;

/// The script's file name in the study directory.
pub const SCRIPT: &str = "study.sbatch";

/// Writes study.json and the array script into `out`; submits it with sbatch unless `dry_run`
/// (then prints it).
pub fn submit(
    record: &StudyRecord,
    config: &Path,
    out: &Path,
    weights: Option<&Path>,
    device: DeviceChoice,
    at_once: Option<usize>,
    dry_run: bool,
) -> anyhow::Result<()> {
    let absolute = |p: &Path| -> anyhow::Result<PathBuf> {
        std::path::absolute(p).with_context(|| format!("resolving {}", p.display()))
    };
    let script = script(&ArrayJob {
        name: &record.name,
        runs: record.runs.len(),
        at_once,
        exe: &std::env::current_exe().context("finding the fragflow binary")?,
        config: &absolute(config)?,
        out: &absolute(out)?,
        weights: weights.map(absolute).transpose()?.as_deref(),
        device,
    });
    record.write(out).context("writing study.json")?;
    let path = out.join(SCRIPT);
    std::fs::write(&path, &script).with_context(|| format!("writing {}", path.display()))?;
    if dry_run {
        print!("{script}");
        eprintln!(
            "wrote {} (not submitted: --dry-run); submit it with: sbatch {}",
            path.display(),
            path.display()
        );
        return Ok(());
    }
    let submitted = Command::new("sbatch")
        .arg("--parsable")
        .arg(&path)
        .output()
        .context("running sbatch (is Slurm installed here? --dry-run writes the script only)")?;
    anyhow::ensure!(
        submitted.status.success(),
        "sbatch refused {}: {}",
        path.display(),
        String::from_utf8_lossy(&submitted.stderr).trim()
    );
    let job = String::from_utf8_lossy(&submitted.stdout).trim().to_owned();
    eprintln!(
        "submitted study {} as Slurm job array {job} ({} tasks); follow it with `squeue -j {job}` \
         and the logs in {}; then: fragflow report {}",
        record.name,
        record.runs.len(),
        out.display(),
        out.display()
    );
    Ok(())
}

/// What the array script runs.
struct ArrayJob<'a> {
    name: &'a str,
    runs: usize,
    /// Tasks running at once (`--jobs`), if limited.
    at_once: Option<usize>,
    exe: &'a Path,
    config: &'a Path,
    out: &'a Path,
    /// The proxy's weights (molecule studies; control runs have no proxy).
    weights: Option<&'a Path>,
    device: DeviceChoice,
}

/// The sbatch script: one task per run, one core each (each run trains on one thread), requeued
/// when preempted; SIGTERM goes to the task's `fragflow study` (the script execs it), which has its
/// run checkpoint. Its log goes beside the run's own train.log.
fn script(job: &ArrayJob) -> String {
    let quote = |p: &Path| shell_quote(&p.display().to_string());
    let limit = job.at_once.map_or(String::new(), |j| format!("%{j}"));
    format!(
        "#!/bin/bash\n\
         # fragflow study {name}: one Slurm array task per run (written by fragflow study --slurm).\n\
         #SBATCH --job-name={job_name}\n\
         #SBATCH --array=0-{last}{limit}\n\
         #SBATCH --ntasks=1\n\
         #SBATCH --cpus-per-task=1\n\
         #SBATCH --requeue\n\
         #SBATCH --open-mode=append\n\
         #SBATCH --output={log}\n\
         exec {exe} study --config {config} --out {out} --task \"$SLURM_ARRAY_TASK_ID\" \\\n    \
         {proxy}--device {device}\n",
        name = job.name,
        job_name = shell_quote(&format!("fragflow-{}", job.name)),
        last = job.runs.saturating_sub(1),
        log = quote(&job.out.join("slurm-%A_%a.log")),
        exe = quote(job.exe),
        config = quote(job.config),
        out = quote(job.out),
        proxy = job
            .weights
            .map_or(String::new(), |w| format!("--proxy {} ", quote(w))),
        device = job.device,
    )
}

fn shell_quote(text: &str) -> String {
    if text
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || "/._-%+=:".contains(c))
    {
        text.to_owned()
    } else {
        format!("'{}'", text.replace('\'', r"'\''"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_script_is_an_array_of_one_task_per_run_requeued_when_preempted() {
        let script = script(&ArrayJob {
            name: "paper-sEH",
            runs: 9,
            at_once: Some(4),
            exe: Path::new("/opt/fragflow/bin/fragflow"),
            config: Path::new("/shared/studies/paper sEH.toml"),
            out: Path::new("/shared/out"),
            weights: Some(Path::new("/shared/proxy.safetensors")),
            device: DeviceChoice::Cpu,
        });
        assert!(script.starts_with("#!/bin/bash\n"));
        for line in [
            "#SBATCH --job-name=fragflow-paper-sEH",
            "#SBATCH --array=0-8%4",
            "#SBATCH --requeue",
            "#SBATCH --output=/shared/out/slurm-%A_%a.log",
            "exec /opt/fragflow/bin/fragflow study --config '/shared/studies/paper sEH.toml' \
             --out /shared/out --task \"$SLURM_ARRAY_TASK_ID\" \\",
            "    --proxy /shared/proxy.safetensors --device cpu",
        ] {
            assert!(script.lines().any(|l| l == line), "{line}\n{script}");
        }
    }

    #[test]
    fn a_control_studys_tasks_have_no_proxy() {
        let script = script(&ArrayJob {
            name: "dmc-static",
            runs: 18,
            at_once: None,
            exe: Path::new("/opt/fragflow/bin/fragflow"),
            config: Path::new("/shared/studies/dmc-static.toml"),
            out: Path::new("/shared/out"),
            weights: None,
            device: DeviceChoice::Cpu,
        });
        assert!(
            script.lines().any(|l| l == "#SBATCH --array=0-17"),
            "{script}"
        );
        assert!(script.lines().any(|l| l == "    --device cpu"), "{script}");
        assert!(!script.contains("--proxy"), "{script}");
    }
}
