//! Batch scoring of molecules under an [`Objective`]: SMILES (or molecules already built) in,
//! canonical SMILES, the components' values and the flat reward out, in input order, with an error in
//! place of each molecule that cannot be read. The one scoring path: `fragflow score`, score jobs, and
//! (through `train::score`) the molecules that training and sampling build from fragment trees.
//!
//! Input SMILES are bounded ([`InputBounds`]): their size before RDKit's work starts, and in the
//! service the time their preparation may take, so that no one input holds a worker.

use std::collections::HashSet;
use std::sync::Arc;
use std::time::Duration;

use rayon::prelude::*;

use crate::chem::{Molecule, SmilesLimits};

use super::cache::OracleCounts;
use super::external::{ExternalSlot, Verdicts};
use super::objective::{ComponentValues, Objective, PreparedMolecule, Preparer};
use super::protocol::ScorerError;
use super::ProxyGraph;

/// Default number of molecules per forward pass.
pub const DEFAULT_BATCH: usize = 64;

/// One scored molecule.
#[derive(Debug, Clone, PartialEq)]
pub struct Scored {
    /// RDKit canonical SMILES.
    pub smiles: String,
    /// The sEH proxy's output y; NaN when the objective does not use the proxy.
    pub proxy_raw: f32,
    /// The objective's flat reward (for the sEH task, clip(proxy_raw / 8, 1e-4, 100)).
    pub reward: f32,
    /// Each component's values, when a user gave the objective (none for a failed molecule).
    pub components: Option<ComponentValues>,
    /// Why an external scorer gave the molecule no score: it is then worth what an invalid
    /// molecule is (reward 0, the illegal log-reward in training), and reported as failed.
    pub failure: Option<String>,
}

impl Scored {
    /// `{"<name>": {"raw": x, "value": y}, ...}`, when the objective was a user's.
    pub fn components_json(&self) -> Option<serde_json::Value> {
        self.components
            .as_ref()
            .map(|c| serde_json::to_value(c).expect("component values serialise"))
    }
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

/// Scores SMILES strings under `objective`, `batch` molecules per forward pass of the proxy; parsing,
/// featurisation and RDKit's components run in parallel on rayon's threads. One result per input,
/// in order: a molecule an external scorer rejected is an error with the scorer's message. An
/// external scorer that cannot score at all is the error of the whole call.
pub fn score_smiles(
    objective: &Objective,
    smiles: &[String],
    batch: usize,
    bounds: &InputBounds,
) -> Result<Vec<Result<Scored, String>>, ScorerError> {
    let preparer = objective.preparer();
    let prepared = map_parallel(smiles, |s| prepare_input(&preparer, s, bounds));
    Ok(score_prepared(objective, prepared, batch)?
        .0
        .into_iter()
        .map(|scored| match scored {
            Ok(Scored {
                failure: Some(why), ..
            }) => Err(why),
            other => other,
        })
        .collect())
}

/// One input SMILES ready for the batch step, within `bounds`, or why not.
pub fn prepare_input(preparer: &Arc<Preparer>, smiles: &str, bounds: &InputBounds) -> Prepared {
    let limits = bounds.limits;
    let prepare = move |preparer: &Preparer, smiles: &str| {
        let mol = Molecule::from_input_smiles(smiles, &limits).map_err(|e| e.to_string())?;
        Ok(preparer.prepare(&mol, mol.canonical_smiles()))
    };
    let Some(budget) = bounds.budget else {
        return prepare(preparer, smiles);
    };
    let (tx, rx) = std::sync::mpsc::sync_channel(1);
    let owned = smiles.to_owned();
    let preparer = Arc::clone(preparer);
    let spawned = std::thread::Builder::new()
        .name("prepare-molecule".into())
        .spawn(move || {
            let _ = tx.send(prepare(&preparer, &owned));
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

/// A molecule ready for the batch step, or why there is none.
pub type Prepared = Result<PreparedMolecule, String>;

/// Scores prepared molecules (SMILES read, or trees built), the proxy on `batch` of them per forward
/// pass, then each external scorer on the molecules still standing, through the objective's score
/// cache (one request per scorer for the distinct SMILES it has no verdict on). Also returns how the
/// external verdicts were had. The three steps, [`proxy_pass`], [`crate::reward::External::verdicts`] and
/// [`combine`], may also be taken apart (train::pipeline).
pub fn score_prepared(
    objective: &Objective,
    prepared: Vec<Prepared>,
    batch: usize,
) -> Result<(Vec<Result<Scored, String>>, OracleCounts), ScorerError> {
    let proxied = proxy_pass(objective, prepared, batch);
    let verdicts = objective
        .external()
        .verdicts(&proxied.smiles(), &HashSet::new())?;
    Ok(combine(objective, proxied, verdicts))
}

/// Prepared molecules after the proxy's forward passes: its value for each molecule with a graph,
/// in order.
pub struct Proxied {
    prepared: Vec<Prepared>,
    proxy_values: Vec<f32>,
}

impl Proxied {
    /// Each molecule's canonical SMILES (None where there is no molecule): what the external
    /// scorers are asked about.
    pub fn smiles(&self) -> Vec<Option<String>> {
        self.prepared
            .iter()
            .map(|p| p.as_ref().ok().map(|m| m.smiles.clone()))
            .collect()
    }
}

/// The proxy on the molecules' graphs, `batch` per forward pass (nothing without an `seh`
/// component).
pub fn proxy_pass(objective: &Objective, prepared: Vec<Prepared>, batch: usize) -> Proxied {
    let proxy_values = match objective.proxy() {
        Some(proxy) => {
            let graphs: Vec<&ProxyGraph> = prepared
                .iter()
                .filter_map(|p| p.as_ref().ok().and_then(|m| m.graph.as_ref()))
                .collect();
            let mut values = Vec::with_capacity(graphs.len());
            for chunk in graphs.chunks(batch.max(1)) {
                values.extend(proxy.predict(chunk));
            }
            values
        }
        None => Vec::new(),
    };
    Proxied {
        prepared,
        proxy_values,
    }
}

/// The molecules' component values and rewards from the proxy's values and the external verdicts
/// (none deferred): a molecule an external scorer rejected is a [`Scored`] with its `failure`.
pub fn combine(
    objective: &Objective,
    proxied: Proxied,
    verdicts: Verdicts,
) -> (Vec<Result<Scored, String>>, OracleCounts) {
    let Proxied {
        mut prepared,
        proxy_values,
    } = proxied;
    let mut proxy_values = proxy_values.into_iter();
    let seh = objective.seh_slots();
    let names: Vec<String> = objective.component_names().map(str::to_owned).collect();
    let mut failures: Vec<Option<String>> = vec![None; prepared.len()];
    let external = objective.external();
    for (ExternalSlot { slot, .. }, entries) in external.slots.iter().zip(verdicts.per_slot) {
        for (i, verdict) in entries {
            match (verdict, &mut prepared[i]) {
                (Some(Ok(x)), Ok(m)) => m.raw[*slot] = x,
                (Some(Err(why)), _) => {
                    failures[i].get_or_insert(format!("component `{}`: {why}", names[*slot]));
                }
                (None, _) | (Some(Ok(_)), Err(_)) => {}
            }
        }
    }
    let scored = prepared
        .into_iter()
        .zip(failures)
        .map(|(p, failure)| {
            let PreparedMolecule {
                smiles,
                graph,
                mut raw,
            } = p?;
            let proxy_raw = match graph {
                Some(_) => proxy_values.next().expect("one proxy value per graph"),
                None => f32::NAN,
            };
            if let Some(why) = failure {
                return Ok(Scored {
                    smiles,
                    proxy_raw,
                    reward: 0.0,
                    components: None,
                    failure: Some(why),
                });
            }
            for &k in &seh {
                raw[k] = f64::from(proxy_raw) / 8.0;
            }
            let (values, reward) = objective.combine(&raw);
            Ok(Scored {
                smiles,
                proxy_raw,
                reward,
                components: objective
                    .is_explicit()
                    .then(|| ComponentValues(names.iter().cloned().zip(values).collect())),
                failure: None,
            })
        })
        .collect();
    (scored, verdicts.counts)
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
