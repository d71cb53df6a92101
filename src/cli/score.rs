//! `fragflow score`: SMILES lines (or JSONL records) → canonical SMILES, proxy value and reward
//! (and with `--objective`, each component's raw value and value), as JSONL or CSV, one output line
//! per input line.

use std::io::{BufWriter, Stdout, Write};
use std::path::PathBuf;

use anyhow::Context;
use fragflow::csv_cell::cell;
use fragflow::reward::{
    score_smiles, smiles_of_line, InputBounds, InputLine, Scored, DEFAULT_BATCH,
};
use serde_json::json;

use super::objective::ObjectiveArgs;
use super::proxy::ProxyArgs;

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum Format {
    Jsonl,
    Csv,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input: one SMILES per line, or JSONL with a `smiles` (and optional `name`) field (default:
    /// standard input). A line is one whole SMILES; anything else on it is an error for that line.
    #[arg(long)]
    input: Option<PathBuf>,
    /// Lines are `SMILES<space or tab>name`, as in .smi files: the SMILES ends at the first space
    /// or tab, the rest of the line is the molecule's name, returned as `name` with its score.
    #[arg(long)]
    names: bool,
    #[arg(long, value_enum, default_value = "jsonl")]
    format: Format,
    /// Molecules per forward pass.
    #[arg(long, default_value_t = DEFAULT_BATCH)]
    batch: usize,
    #[command(flatten)]
    limits: super::input_bounds::SmilesLimitArgs,
    #[command(flatten)]
    objective: ObjectiveArgs,
    #[command(flatten)]
    proxy: ProxyArgs,
}

/// Lines read (and scored) at a time.
const CHUNK: usize = 4096;

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.batch >= 1, "--batch must be at least 1");
    let bounds = InputBounds {
        limits: args.limits.limits()?,
        budget: None,
    };
    let objective = args.objective.load(&args.proxy)?;
    let cache = args.objective.score_cache_or(None)?;
    if let Some(cache) = &cache {
        objective.set_score_store(cache.store.clone());
    }
    let columns: Vec<String> = if objective.is_explicit() {
        objective
            .config()
            .value_columns()
            .into_iter()
            .map(|(header, _, _)| header)
            .collect()
    } else {
        Vec::new()
    };
    let (mut reader, size) = super::lines::open_input(args.input.as_deref())?;
    let bar = match size {
        Some(bytes) => super::output::progress_bar(bytes, "bytes"),
        None => indicatif::ProgressBar::new_spinner(),
    };
    let mut out = Output::new(args.format, args.names, &columns)?;
    let (mut line_no, mut bytes_read) = (0, 0);
    loop {
        let chunk = super::lines::read_chunk(&mut reader, CHUNK, &mut line_no, &mut bytes_read)?;
        if chunk.is_empty() {
            break;
        }
        let inputs: Vec<(usize, Result<InputLine, String>)> = chunk
            .into_iter()
            .map(|(k, text)| (k, text.and_then(|t| smiles_of_line(&t, args.names))))
            .collect();
        let smiles: Vec<String> = inputs
            .iter()
            .filter_map(|(_, s)| s.as_ref().ok().map(|l| l.smiles.clone()))
            .collect();
        let mut scored = score_smiles(&objective, &smiles, args.batch, &bounds)
            .context("scoring the molecules")?
            .into_iter();
        for (k, input) in inputs {
            let name = input.as_ref().ok().and_then(|l| l.name.clone());
            let result = input.and_then(|_| scored.next().expect("one score per SMILES"));
            out.write(k, name, result)?;
        }
        bar.set_position(bytes_read);
    }
    bar.finish_and_clear();
    out.flush()
}

/// Records in the chosen format on standard output; with `--names`, each carries its line's name.
/// With a user's objective, each also carries its components' values: in JSONL as `components`
/// (`{"<name>": {"raw": x, "value": y}}`), in CSV as the columns `<name>_raw` and `<name>_value`
/// after today's.
enum Output {
    Jsonl(BufWriter<Stdout>),
    Csv {
        writer: Box<csv::Writer<Stdout>>,
        names: bool,
        /// How many component-value columns follow the fixed ones.
        value_columns: usize,
    },
}

impl Output {
    /// `columns`: the component values' CSV headers (`ObjectiveConfig::value_columns`).
    fn new(format: Format, names: bool, columns: &[String]) -> anyhow::Result<Self> {
        Ok(match format {
            Format::Jsonl => Output::Jsonl(BufWriter::new(std::io::stdout())),
            Format::Csv => {
                let mut writer = csv::Writer::from_writer(std::io::stdout());
                let mut header: Vec<String> = ["line", "smiles", "proxy_raw", "reward", "error"]
                    .map(str::to_owned)
                    .into();
                if names {
                    header.insert(1, "name".into());
                }
                header.extend(columns.iter().cloned());
                writer.write_record(header)?;
                Output::Csv {
                    writer: Box::new(writer),
                    names,
                    value_columns: columns.len(),
                }
            }
        })
    }

    fn write(
        &mut self,
        line: usize,
        name: Option<String>,
        result: Result<Scored, String>,
    ) -> anyhow::Result<()> {
        match self {
            Output::Jsonl(w) => {
                let mut record = match result {
                    Ok(s) => {
                        let mut record = json!({"line": line, "smiles": s.smiles, "proxy_raw": s.proxy_raw, "reward": s.reward});
                        if let Some(components) = s.components_json() {
                            record["components"] = components;
                        }
                        record
                    }
                    Err(e) => json!({"line": line, "error": e}),
                };
                if let Some(name) = name {
                    record["name"] = name.into();
                }
                writeln!(w, "{record}")?;
            }
            Output::Csv {
                writer,
                names,
                value_columns,
            } => {
                let mut row = match result {
                    Ok(s) => {
                        let mut row = vec![
                            line.to_string(),
                            s.smiles,
                            s.proxy_raw.to_string(),
                            s.reward.to_string(),
                            String::new(),
                        ];
                        for (_, v) in s.components.iter().flat_map(|c| &c.0) {
                            row.push(v.raw.to_string());
                            row.push(v.value.to_string());
                        }
                        row
                    }
                    Err(e) => {
                        let mut row = vec![
                            line.to_string(),
                            String::new(),
                            String::new(),
                            String::new(),
                            e,
                        ];
                        row.resize(row.len() + *value_columns, String::new());
                        row
                    }
                };
                if *names {
                    row.insert(1, name.unwrap_or_default());
                }
                writer.write_record(row.iter().map(|f| cell(f).into_owned()))?;
            }
        }
        Ok(())
    }

    fn flush(&mut self) -> anyhow::Result<()> {
        match self {
            Output::Jsonl(w) => w.flush(),
            Output::Csv { writer, .. } => writer.flush(),
        }
        .context("writing to stdout")
    }
}
