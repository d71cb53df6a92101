//! `fragflow modes`: the diverse high-reward modes of a molecule file.

use std::path::PathBuf;

use anyhow::Context;
use fragflow::train::{diverse_modes, Mode};
use serde_json::{json, Value};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// JSONL with `smiles` and `reward` on every line (e.g. samples.jsonl, or the output of `score`).
    #[arg(long)]
    input: Option<PathBuf>,
    /// Reward threshold on the proxy / 8 scale (0.9375 = raw proxy 7.5).
    #[arg(long, default_value_t = 0.9375)]
    threshold: f64,
    /// A candidate is a new mode when its Tanimoto similarity to every mode is below this.
    #[arg(long, default_value_t = 0.7)]
    similarity: f64,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let (mut reader, _) = super::lines::open_input(args.input.as_deref())?;
    let (mut line_no, mut bytes) = (0, 0);
    let (mut molecules, mut skipped) = (Vec::new(), Vec::new());
    loop {
        let chunk = super::lines::read_chunk(&mut reader, 4096, &mut line_no, &mut bytes)?;
        if chunk.is_empty() {
            break;
        }
        for (k, text) in chunk {
            let parsed = text.and_then(|t| {
                let v: Value =
                    serde_json::from_str(&t).map_err(|e| format!("malformed JSON: {e}"))?;
                match (
                    v.get("smiles").and_then(Value::as_str),
                    v.get("reward").and_then(Value::as_f64),
                ) {
                    (Some(s), Some(r)) if !s.is_empty() => Ok(Mode {
                        smiles: s.to_owned(),
                        reward: r,
                    }),
                    _ => Err("needs a non-empty string `smiles` and a number `reward`".to_owned()),
                }
            });
            match parsed {
                Ok(m) => molecules.push(m),
                Err(error) => skipped.push(json!({"line": k, "error": error})),
            }
        }
    }
    let report = diverse_modes(&molecules, args.threshold, args.similarity)
        .context("computing fingerprints")?;
    let mut out = serde_json::to_value(&report)?;
    out["skipped"] = Value::Array(skipped);
    println!("{out}");
    Ok(())
}
