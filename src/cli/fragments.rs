//! `fragflow fragments`: derives atoms.tsv and bonds.tsv from a fragments.tsv with RDKit.

use std::path::PathBuf;

use anyhow::Context;
use fragflow::env::{derive_tables, BENGIO2021_FRAGMENTS};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// fragments.tsv to derive from (default: the embedded Bengio et al. library).
    #[arg(long)]
    fragments: Option<PathBuf>,
    /// Write atoms.tsv and bonds.tsv into this directory instead of printing atoms.tsv.
    #[arg(long)]
    write: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let text = match &args.fragments {
        Some(path) => {
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?
        }
        None => BENGIO2021_FRAGMENTS.to_owned(),
    };
    let (atoms, bonds) = derive_tables(&text)?;
    match args.write {
        Some(dir) => {
            for (name, table) in [("atoms.tsv", &atoms), ("bonds.tsv", &bonds)] {
                let path = dir.join(name);
                std::fs::write(&path, table)
                    .with_context(|| format!("writing {}", path.display()))?;
                eprintln!("wrote {}", path.display());
            }
        }
        None => print!("{atoms}"),
    }
    Ok(())
}
