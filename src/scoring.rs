//! Batch scoring of molecules with the sEH proxy: SMILES in, canonical SMILES, raw proxy value and
//! flat reward out, in input order, with a typed error in place of each molecule that cannot be read.
//! The `score` command and, later, the service's evaluation jobs are thin layers over this.

use rayon::prelude::*;
use serde::Serialize;

use crate::chem::Molecule;
use crate::models::{flat_reward, ProxyGraph, SehProxy};

/// Default number of molecules per forward pass.
pub const DEFAULT_BATCH: usize = 64;

/// One scored molecule.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scored {
    /// RDKit canonical SMILES.
    pub smiles: String,
    pub proxy_raw: f32,
    /// clip(proxy_raw / 8, 1e-4, 100).
    pub reward: f32,
}

/// Reads the SMILES of one input line: a bare SMILES (the first whitespace-separated field, as in
/// .smi files), or a JSON object with a `smiles` field (e.g. a line written by `fragflow assemble`).
pub fn smiles_of_line(line: &str) -> Result<String, String> {
    let line = line.trim();
    if line.is_empty() {
        return Err("empty line".into());
    }
    if !line.starts_with('{') {
        return Ok(line
            .split_whitespace()
            .next()
            .unwrap_or_default()
            .to_owned());
    }
    let value: serde_json::Value =
        serde_json::from_str(line).map_err(|e| format!("malformed JSON: {e}"))?;
    match (value.get("smiles"), value.get("error")) {
        (Some(serde_json::Value::String(s)), _) => Ok(s.clone()),
        (_, Some(error)) => Err(format!("the input line is an error record: {error}")),
        _ => Err("the JSON object has no string field `smiles`".into()),
    }
}

/// Scores SMILES strings with `proxy`, `batch` molecules per forward pass; parsing and featurisation
/// run in parallel on rayon's threads. One result per input, in order.
pub fn score_smiles(
    proxy: &SehProxy,
    smiles: &[String],
    batch: usize,
) -> Vec<Result<Scored, String>> {
    let prepared = map_parallel(smiles, |s| {
        let mol = Molecule::from_smiles(s).map_err(|e| e.to_string())?;
        Ok((mol.canonical_smiles(), ProxyGraph::from_molecule(&mol)))
    });
    score_prepared(proxy, prepared, batch)
}

/// `items.map(f)` on rayon's threads, or inline when rayon has a single thread (a one-thread pool adds
/// only a hand-off to another thread, and another core's cold cache, to every call).
pub fn map_parallel<T: Sync, U: Send>(items: &[T], f: impl Fn(&T) -> U + Sync + Send) -> Vec<U> {
    if rayon::current_num_threads() <= 1 {
        items.iter().map(f).collect()
    } else {
        items.par_iter().map(f).collect()
    }
}

/// Scores molecules already featurised (e.g. built from fragment trees), `batch` per forward pass.
pub fn score_prepared(
    proxy: &SehProxy,
    prepared: Vec<Result<(String, ProxyGraph), String>>,
    batch: usize,
) -> Vec<Result<Scored, String>> {
    let valid: Vec<&ProxyGraph> = prepared
        .iter()
        .filter_map(|p| p.as_ref().ok().map(|(_, g)| g))
        .collect();
    let mut values = Vec::with_capacity(valid.len());
    for chunk in valid.chunks(batch.max(1)) {
        values.extend(proxy.predict(chunk));
    }
    let mut values = values.into_iter();
    prepared
        .into_iter()
        .map(|p| {
            let (smiles, _) = p?;
            let proxy_raw = values.next().expect("one value per valid molecule");
            Ok(Scored {
                smiles,
                proxy_raw,
                reward: flat_reward(proxy_raw),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn input_lines() {
        assert_eq!(smiles_of_line("CCO ethanol\n").unwrap(), "CCO");
        assert_eq!(
            smiles_of_line(r#"{"smiles": "c1ccccc1", "x": 1}"#).unwrap(),
            "c1ccccc1"
        );
        assert!(smiles_of_line("   ").unwrap_err().contains("empty"));
        assert!(smiles_of_line(r#"{"line": 3, "error": "bad"}"#)
            .unwrap_err()
            .contains("error record"));
        assert!(smiles_of_line(r#"{"smiles": 3}"#).is_err());
        assert!(smiles_of_line("{not json")
            .unwrap_err()
            .contains("malformed JSON"));
    }
}
