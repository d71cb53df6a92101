//! Batch scoring of molecules with the sEH proxy: SMILES (or molecules already built) in, canonical
//! SMILES, raw proxy value and flat reward out, in input order, with an error in place of each
//! molecule that cannot be read. The one scoring path: `fragflow score`, score jobs, and (through
//! `train::score`) the molecules that training and sampling build from fragment trees.
//!
//! Input SMILES are bounded ([`InputBounds`]): their size before RDKit's work starts, and in the
//! service the time their preparation may take, so that no one input holds a worker.

use std::time::Duration;

use rayon::prelude::*;
use serde::Serialize;

use crate::chem::{Molecule, SmilesLimits};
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

/// One input line's molecule: its SMILES, and the name a `SMILES name` line or a JSON `name` field
/// gives it (returned with the score, never dropped).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InputLine {
    pub smiles: String,
    pub name: Option<String>,
}

/// Reads one input line, taken whole:
/// * a JSON object (a line starting with `{`, e.g. written by `fragflow assemble`): its string field
///   `smiles`, exactly as given, and its string field `name` if it has one;
/// * otherwise the line is one SMILES, whole; with `names` (the SMILES file convention of `.smi`
///   files) it is `SMILES<space or tab>name`: the SMILES ends at the first space or tab, and the
///   rest after the separating spaces and tabs, spaces included, is the name.
///
/// Nothing is cut silently: without `names`, a line with a space or tab is an error that says so.
pub fn smiles_of_line(line: &str, names: bool) -> Result<InputLine, String> {
    if line.trim().is_empty() {
        return Err("empty line".into());
    }
    if line.trim_start().starts_with('{') {
        let value: serde_json::Value =
            serde_json::from_str(line).map_err(|e| format!("malformed JSON: {e}"))?;
        let name = match value.get("name") {
            None | Some(serde_json::Value::Null) => None,
            Some(serde_json::Value::String(s)) => Some(s.clone()),
            Some(other) => return Err(format!("the field `name` must be a string, got {other}")),
        };
        return match (value.get("smiles"), value.get("error")) {
            (Some(serde_json::Value::String(s)), _) => Ok(InputLine {
                smiles: s.clone(),
                name,
            }),
            (_, Some(error)) => Err(format!("the input line is an error record: {error}")),
            _ => Err("the JSON object has no string field `smiles`".into()),
        };
    }
    let separator = line.find([' ', '\t']);
    match (separator, names) {
        (None, _) => Ok(InputLine {
            smiles: line.to_owned(),
            name: None,
        }),
        (Some(at), false) => Err(format!(
            "the line has a space or tab at character {}: a line is one SMILES; for \
             `SMILES name` lines (a .smi file) pass --names",
            line[..at].chars().count() + 1
        )),
        (Some(at), true) => {
            let name = line[at..].trim_start_matches([' ', '\t']);
            Ok(InputLine {
                smiles: line[..at].to_owned(),
                name: (!name.is_empty()).then(|| name.to_owned()),
            })
        }
    }
}

/// What one input molecule may cost: its size ([`SmilesLimits`]), and optionally the time its
/// preparation (parsing, canonical SMILES, featurisation) may take.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct InputBounds {
    pub limits: SmilesLimits,
    /// With a budget each molecule is prepared on a thread of its own; one that takes longer is an
    /// error in its place, and its thread is left to finish alone (its size bounds how long), so
    /// the caller moves on.
    pub budget: Option<Duration>,
}

impl InputBounds {
    /// The service's default: [`SmilesLimits::DEFAULT`], and 10 s to prepare one molecule (the
    /// largest allowed take well under a second).
    pub const SERVICE: InputBounds = InputBounds {
        limits: SmilesLimits::DEFAULT,
        budget: Some(Duration::from_secs(10)),
    };
}

/// Scores SMILES strings with `proxy`, `batch` molecules per forward pass; parsing and featurisation
/// run in parallel on rayon's threads. One result per input, in order.
pub fn score_smiles(
    proxy: &SehProxy,
    smiles: &[String],
    batch: usize,
    bounds: &InputBounds,
) -> Vec<Result<Scored, String>> {
    let prepared = map_parallel(smiles, |s| prepare_input(s, bounds));
    score_prepared(proxy, prepared, batch)
}

/// One input SMILES ready for the proxy, within `bounds`, or why not.
pub fn prepare_input(smiles: &str, bounds: &InputBounds) -> Prepared {
    let limits = bounds.limits;
    let prepare = move |smiles: &str| {
        let mol = Molecule::from_input_smiles(smiles, &limits).map_err(|e| e.to_string())?;
        Ok((mol.canonical_smiles(), ProxyGraph::from_molecule(&mol)))
    };
    let Some(budget) = bounds.budget else {
        return prepare(smiles);
    };
    let (tx, rx) = std::sync::mpsc::sync_channel(1);
    let owned = smiles.to_owned();
    let spawned = std::thread::Builder::new()
        .name("prepare-molecule".into())
        .spawn(move || {
            let _ = tx.send(prepare(&owned));
        });
    if let Err(e) = spawned {
        return Err(format!(
            "could not start a thread to prepare the molecule: {e}"
        ));
    }
    rx.recv_timeout(budget).unwrap_or_else(|e| match e {
        std::sync::mpsc::RecvTimeoutError::Timeout => Err(format!(
            "preparing this molecule took longer than the per-item budget of {:.1} s",
            budget.as_secs_f64()
        )),
        std::sync::mpsc::RecvTimeoutError::Disconnected => {
            Err("preparing this molecule failed (its thread panicked; see the log)".into())
        }
    })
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

/// A molecule ready for the proxy: its canonical SMILES and graph, or why there is none.
pub type Prepared = Result<(String, ProxyGraph), String>;

/// Scores molecules already featurised (e.g. built from fragment trees), `batch` per forward pass.
pub fn score_prepared(
    proxy: &SehProxy,
    prepared: Vec<Prepared>,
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
        let line = |smiles: &str, name: Option<&str>| {
            Ok(InputLine {
                smiles: smiles.into(),
                name: name.map(Into::into),
            })
        };
        assert_eq!(smiles_of_line("CCO", false), line("CCO", None));
        assert_eq!(smiles_of_line("CCO", true), line("CCO", None));
        assert_eq!(
            smiles_of_line("CCO ethanol, 95 %", true),
            line("CCO", Some("ethanol, 95 %"))
        );
        assert_eq!(
            smiles_of_line("CCO\t\tjunk", true),
            line("CCO", Some("junk"))
        );
        assert_eq!(smiles_of_line("CCO ", true), line("CCO", None));
        let err = smiles_of_line("CCO ethanol", false).unwrap_err();
        assert!(
            err.contains("character 4") && err.contains("--names"),
            "{err}"
        );
        // Not a separator: left in the SMILES, which then fails to parse as a whole.
        assert_eq!(smiles_of_line("CC\u{a0}O", true), line("CC\u{a0}O", None));
        assert_eq!(
            smiles_of_line(r#"{"smiles": "c1ccccc1", "x": 1}"#, false),
            line("c1ccccc1", None)
        );
        assert_eq!(
            smiles_of_line(r#"{"smiles": "CCO c1ccccc1", "name": "two"}"#, true),
            line("CCO c1ccccc1", Some("two"))
        );
        assert!(smiles_of_line("   ", false).unwrap_err().contains("empty"));
        assert!(smiles_of_line(r#"{"line": 3, "error": "bad"}"#, false)
            .unwrap_err()
            .contains("error record"));
        assert!(smiles_of_line(r#"{"smiles": 3}"#, false).is_err());
        assert!(smiles_of_line(r#"{"smiles": "C", "name": 3}"#, false).is_err());
        assert!(smiles_of_line("{not json", false)
            .unwrap_err()
            .contains("malformed JSON"));
    }
}
