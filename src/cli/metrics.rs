//! `fragflow metrics`: per-iteration metrics recomputed from a samples file, fragflow's or the
//! paper code's, by one code (`study::batch_metrics`).

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use fragflow::study::batch_metrics::{batch_metrics, read_batches};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A run's samples.jsonl: fragflow's (a molecule per line) or the paper code's
    /// (`train_paper_code.py`: an iteration per line).
    #[arg(long)]
    samples: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&args.samples)
        .with_context(|| format!("reading {}", args.samples.display()))?;
    let batches = read_batches(&text).with_context(|| format!("{}", args.samples.display()))?;
    let metrics = batch_metrics(&batches).with_context(|| format!("{}", args.samples.display()))?;
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    for m in metrics {
        writeln!(out, "{}", serde_json::to_string(&m)?)?;
    }
    out.flush().context("writing to stdout")
}
