//! `fragflow assemble`: fragment trees or action lists (JSONL) → molecules (canonical SMILES).

use std::io::{BufWriter, Write};
use std::path::PathBuf;

use anyhow::Context;
use fragflow::env::{ActionRecord, EnvError, FragmentMdp, MoleculeBuilder, TreeRecord};
use rayon::prelude::*;
use serde_json::{json, Map, Value};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// JSONL input (default: standard input).
    #[arg(long)]
    input: Option<PathBuf>,
}

/// Lines processed in parallel at a time; output order is input order.
const CHUNK: usize = 4096;

pub fn run(args: Args) -> anyhow::Result<()> {
    let (mut reader, _) = super::lines::open_input(args.input.as_deref())?;
    let mdp = FragmentMdp::bengio2021();
    let stdout = std::io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    let (mut line_no, mut bytes_read) = (0, 0);
    loop {
        let chunk = super::lines::read_chunk(&mut reader, CHUNK, &mut line_no, &mut bytes_read)?;
        if chunk.is_empty() {
            break;
        }
        let lines: Vec<String> = chunk
            .into_par_iter()
            .map_init(
                || MoleculeBuilder::new(mdp.library()).map_err(|e| e.to_string()),
                |builder, (k, text)| {
                    let result = builder
                        .as_ref()
                        .map_err(Clone::clone)
                        .and_then(|b| text.and_then(|t| assemble_line(&mdp, b, &t)));
                    match result {
                        Ok(value) => value.to_string(),
                        Err(error) => json!({"line": k, "error": error}).to_string(),
                    }
                },
            )
            .collect();
        for line in lines {
            writeln!(out, "{line}").context("writing to stdout")?;
        }
    }
    out.flush().context("writing to stdout")?;
    Ok(())
}

/// One input line to its output object: the input plus `smiles`, `num_atoms` and, when `actions` are
/// given, `num_actions` (|A(s_t)| of the state each action is taken in).
fn assemble_line(
    mdp: &FragmentMdp,
    builder: &MoleculeBuilder,
    text: &str,
) -> Result<Value, String> {
    if text.trim().is_empty() {
        return Err("empty line".into());
    }
    let mut object: Map<String, Value> = match serde_json::from_str(text) {
        Ok(Value::Object(map)) => map,
        Ok(other) => return Err(format!("expected a JSON object, got {other}")),
        Err(e) => return Err(format!("malformed JSON: {e}")),
    };
    let tree = match object.get("frags") {
        Some(frags) => {
            let record =
                json!({"frags": frags, "edges": object.get("edges").unwrap_or(&json!([]))});
            let record: TreeRecord =
                serde_json::from_value(record).map_err(|e| format!("invalid tree: {e}"))?;
            Some(record.to_state(mdp).map_err(|e| e.to_string())?)
        }
        None if object.contains_key("edges") => return Err("`edges` given without `frags`".into()),
        None => None,
    };
    let replay = match object.get("actions") {
        Some(Value::Null) | None => None,
        Some(actions) => {
            let records: Vec<ActionRecord> = serde_json::from_value(actions.clone())
                .map_err(|e| format!("invalid actions: {e}"))?;
            Some(mdp.replay(&records).map_err(|e| e.to_string())?)
        }
    };
    let state = match (tree, &replay) {
        (Some(tree), Some((_, last))) if &tree != last => {
            return Err(EnvError::ActionsDisagree.to_string())
        }
        (Some(tree), _) => tree,
        (None, Some((_, last))) => last.clone(),
        (None, None) => return Err("a line needs `frags` and `edges`, or `actions`".into()),
    };
    if let Some(e) = state.edges().iter().find(|e| !e.is_complete()) {
        let node = if e.u_attach.is_none() { e.u } else { e.v };
        return Err(EnvError::Incomplete {
            a: usize::from(e.u),
            b: usize::from(e.v),
            node: usize::from(node),
        }
        .to_string());
    }
    let (mol, smiles) = builder
        .canonical_smiles(&state)
        .map_err(|e| e.to_string())?;
    object.insert("smiles".into(), json!(smiles));
    object.insert("num_atoms".into(), json!(mol.num_atoms()));
    if let Some((states, _)) = replay {
        let counts: Vec<usize> = states.iter().map(|s| mdp.num_actions(s)).collect();
        object.insert("num_actions".into(), json!(counts));
    }
    Ok(Value::Object(object))
}
