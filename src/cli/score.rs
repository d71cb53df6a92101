use std::io::{BufWriter, Stdout, Write};
use std::path::PathBuf;

use anyhow::Context;
use fragflow::scoring::{score_smiles, smiles_of_line, Scored, DEFAULT_BATCH};
use serde_json::json;

use super::proxy::ProxyArgs;

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum Format {
    Jsonl,
    Csv,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input: one SMILES per line, or JSONL with a `smiles` field (default: standard input).
    #[arg(long)]
    input: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "jsonl")]
    format: Format,
    /// Molecules per forward pass.
    #[arg(long, default_value_t = DEFAULT_BATCH)]
    batch: usize,
    #[command(flatten)]
    proxy: ProxyArgs,
}

/// Lines read (and scored) at a time.
const CHUNK: usize = 4096;

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.batch >= 1, "--batch must be at least 1");
    let proxy = args.proxy.load()?;
    let (mut reader, size) = super::lines::open_input(args.input.as_deref())?;
    let bar = match size {
        Some(bytes) => super::progress_bar(bytes, "bytes"),
        None => indicatif::ProgressBar::new_spinner(),
    };
    let mut out = Output::new(args.format)?;
    let (mut line_no, mut bytes_read) = (0, 0);
    loop {
        let chunk = super::lines::read_chunk(&mut reader, CHUNK, &mut line_no, &mut bytes_read)?;
        if chunk.is_empty() {
            break;
        }
        let inputs: Vec<(usize, Result<String, String>)> = chunk
            .into_iter()
            .map(|(k, text)| (k, text.and_then(|t| smiles_of_line(&t))))
            .collect();
        let smiles: Vec<String> = inputs
            .iter()
            .filter_map(|(_, s)| s.as_ref().ok().cloned())
            .collect();
        let mut scored = score_smiles(&proxy, &smiles, args.batch).into_iter();
        for (k, input) in inputs {
            out.write(
                k,
                input.and_then(|_| scored.next().expect("one score per SMILES")),
            )?;
        }
        bar.set_position(bytes_read);
    }
    bar.finish_and_clear();
    out.flush()
}

/// Records in the chosen format on standard output.
enum Output {
    Jsonl(BufWriter<Stdout>),
    Csv(Box<csv::Writer<Stdout>>),
}

impl Output {
    fn new(format: Format) -> anyhow::Result<Self> {
        Ok(match format {
            Format::Jsonl => Output::Jsonl(BufWriter::new(std::io::stdout())),
            Format::Csv => {
                let mut w = csv::Writer::from_writer(std::io::stdout());
                w.write_record(["line", "smiles", "proxy_raw", "reward", "error"])?;
                Output::Csv(Box::new(w))
            }
        })
    }

    fn write(&mut self, line: usize, result: Result<Scored, String>) -> anyhow::Result<()> {
        match (self, result) {
            (Output::Jsonl(w), Ok(s)) => writeln!(
                w,
                "{}",
                json!({"line": line, "smiles": s.smiles, "proxy_raw": s.proxy_raw, "reward": s.reward})
            )?,
            (Output::Jsonl(w), Err(e)) => writeln!(w, "{}", json!({"line": line, "error": e}))?,
            (Output::Csv(w), Ok(s)) => w.write_record([
                line.to_string(),
                s.smiles,
                s.proxy_raw.to_string(),
                s.reward.to_string(),
                String::new(),
            ])?,
            (Output::Csv(w), Err(e)) => w.write_record([
                line.to_string(),
                String::new(),
                String::new(),
                String::new(),
                e,
            ])?,
        }
        Ok(())
    }

    fn flush(&mut self) -> anyhow::Result<()> {
        match self {
            Output::Jsonl(w) => w.flush(),
            Output::Csv(w) => w.flush(),
        }
        .context("writing to stdout")
    }
}
