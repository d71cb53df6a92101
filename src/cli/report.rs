//! `fragflow report`: a study directory's report.md and figures, from its runs' own files.

use std::path::{Path, PathBuf};

use anyhow::Context;
use fragflow::run_dir::RunDir;
use fragflow::run_dir::RunKind;
use fragflow::study::control_report::ControlReport;
use fragflow::study::figures::write_report;
use fragflow::study::{Report, StudyRecord};
use fragflow::train::RunSummary;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The study directory (the --out of `fragflow study`, or committed results).
    dir: PathBuf,
    /// Where to write report.md and the PNGs (default: the study directory). Another directory
    /// also receives each run's summary (config.toml, metrics.jsonl, modes.jsonl, summary.json)
    /// and study.json: what `fragflow report` needs to regenerate the report, without samples.
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let record = StudyRecord::read(&args.dir)
        .with_context(|| format!("reading {}", args.dir.join(StudyRecord::FILE).display()))?;
    if record.is_some_and(|r| r.kind == RunKind::Control) {
        return control(args);
    }
    let report = Report::load(&args.dir)
        .with_context(|| format!("reading the study in {}", args.dir.display()))?;
    let out = args.out.clone().unwrap_or_else(|| args.dir.clone());
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    if out != args.dir {
        copy_summaries(&args.dir, &out, &report)?;
    }
    let figures = write_report(&report, &out)
        .with_context(|| format!("writing the report into {}", out.display()))?;
    let path = out.join("report.md");
    println!("{}", report.group_table());
    eprintln!("wrote {} and {} figures", path.display(), figures.len());
    Ok(())
}

/// A control study's report: its runs' config.toml and metrics.jsonl are all it needs (and all
/// that another --out receives, beside study.json).
fn control(args: Args) -> anyhow::Result<()> {
    let report = ControlReport::load(&args.dir)
        .with_context(|| format!("reading the study in {}", args.dir.display()))?;
    let out = args.out.clone().unwrap_or_else(|| args.dir.clone());
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    if out != args.dir {
        copy(
            args.dir.join(StudyRecord::FILE),
            out.join(StudyRecord::FILE),
        )?;
        for data in &report.runs {
            let (from, to) = (args.dir.join(&data.run.name), out.join(&data.run.name));
            std::fs::create_dir_all(&to).with_context(|| format!("creating {}", to.display()))?;
            for file in ["config.toml", "metrics.jsonl"] {
                copy(from.join(file), to.join(file))?;
            }
        }
    }
    let figures = report
        .write(&out)
        .with_context(|| format!("writing the report into {}", out.display()))?;
    println!("{}", report.final_table());
    eprintln!(
        "wrote {} and {} figures",
        out.join("report.md").display(),
        figures.len()
    );
    Ok(())
}

fn copy(from: PathBuf, to: PathBuf) -> anyhow::Result<u64> {
    std::fs::copy(&from, &to)
        .with_context(|| format!("copying {} to {}", from.display(), to.display()))
}

/// Copies what regenerates the report into `out`: study.json and, per run, its small files.
fn copy_summaries(dir: &Path, out: &Path, report: &Report) -> anyhow::Result<()> {
    copy(dir.join(StudyRecord::FILE), out.join(StudyRecord::FILE))?;
    for data in &report.runs {
        let (from, to) = (dir.join(&data.run.name), out.join(&data.run.name));
        std::fs::create_dir_all(&to).with_context(|| format!("creating {}", to.display()))?;
        for file in [RunDir::CONFIG, RunDir::METRICS, RunSummary::FILE] {
            copy(from.join(file), to.join(file))?;
        }
        if from.join(RunDir::MODES).is_file() {
            copy(from.join(RunDir::MODES), to.join(RunDir::MODES))?;
        }
    }
    Ok(())
}
