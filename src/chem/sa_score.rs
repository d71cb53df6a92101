//! The synthetic-accessibility score of Ertl and Schuffenhauer (2009), as RDKit 2022.09's Contrib
//! `sascorer.calculateScore` computes it: from 1 (easy to make) to 10 (hard).
//!
//! raw = fragment score + complexity + symmetry, where
//! * fragment score: the mean, over the molecule's Morgan radius-2 environments counted with their
//!   multiplicity, of each environment's score in the published table (−4 when it is not there);
//! * complexity: −(n^1.005 − n) − log10(stereocentres + 1) − log10(spiro + 1)
//!   − log10(bridgeheads + 1) − (log10 2 if a ring has more than 8 atoms), n the heavy atoms;
//! * symmetry: ½ ln(n / distinct environments) when n exceeds them, else 0;
//!
//! then s = 11 − (raw + 5) / 6.5 · 9, smoothed above 8 to 8 + ln(s − 8), and clamped to [1, 10].
//!
//! The table (fpscores.pkl.gz, about 700,000 environments) is not ours to ship: it is read at run
//! time from RDKit's data, Debian's `rdkit-data` package or a Python RDKit installation.

use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

use super::ffi::bridge;
use super::{ChemError, Molecule};

/// Where Debian's `rdkit-data` installs the table.
pub const DEBIAN_SA_SCORES: &str = "/usr/share/RDKit/Contrib/SA_Score/fpscores.pkl.gz";

/// The fragment-score table of the SA score.
#[derive(Debug)]
pub struct SaScorer {
    scores: HashMap<u32, f64>,
}

impl SaScorer {
    /// The table's path: `FRAGFLOW_SA_SCORES`, else Debian's.
    pub fn default_path() -> PathBuf {
        std::env::var_os("FRAGFLOW_SA_SCORES")
            .map(PathBuf::from)
            .unwrap_or_else(|| PathBuf::from(DEBIAN_SA_SCORES))
    }

    /// The table at `path`, read once per process and shared.
    pub fn shared(path: &Path) -> Result<Arc<SaScorer>, ChemError> {
        static LOADED: OnceLock<Mutex<HashMap<PathBuf, Arc<SaScorer>>>> = OnceLock::new();
        let loaded = LOADED.get_or_init(Default::default);
        if let Some(scorer) = loaded.lock().unwrap_or_else(|e| e.into_inner()).get(path) {
            return Ok(Arc::clone(scorer));
        }
        let scorer = Arc::new(SaScorer::load(path)?);
        loaded
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(path.to_owned(), Arc::clone(&scorer));
        Ok(scorer)
    }

    /// Reads RDKit's fpscores.pkl.gz: a gzipped pickle of lists `[score, id, id, ...]`.
    pub fn load(path: &Path) -> Result<SaScorer, ChemError> {
        let fail = |reason: String| ChemError::SaScores {
            path: path.to_owned(),
            reason,
        };
        let file = std::fs::File::open(path).map_err(|e| {
            fail(format!(
                "{e}. Install Debian's rdkit-data (scripts/bootstrap.sh does), or set \
                 FRAGFLOW_SA_SCORES to RDKit's Contrib/SA_Score/fpscores.pkl.gz"
            ))
        })?;
        let mut bytes = Vec::new();
        flate2::read::GzDecoder::new(file)
            .read_to_end(&mut bytes)
            .map_err(|e| fail(format!("not a gzip file: {e}")))?;
        let rows: Vec<Vec<serde_pickle::Value>> =
            serde_pickle::from_slice(&bytes, serde_pickle::DeOptions::new())
                .map_err(|e| fail(format!("not a pickled list of lists: {e}")))?;
        let mut scores = HashMap::new();
        for (k, row) in rows.iter().enumerate() {
            let bad = || fail(format!("row {k} is not [score, id, ...]"));
            let (first, ids) = row.split_first().ok_or_else(bad)?;
            let score = match first {
                serde_pickle::Value::F64(x) => *x,
                serde_pickle::Value::I64(x) => *x as f64,
                _ => return Err(bad()),
            };
            for id in ids {
                let serde_pickle::Value::I64(id) = id else {
                    return Err(bad());
                };
                let id = u32::try_from(*id).map_err(|_| bad())?;
                scores.insert(id, score);
            }
        }
        if scores.is_empty() {
            return Err(fail("the table is empty".into()));
        }
        Ok(SaScorer { scores })
    }

    /// The molecule's SA score, in [1, 10].
    pub fn score(&self, mol: &Molecule) -> f64 {
        let environments = bridge::morgan_counts(mol.rd(), 2);
        let (mut total, mut count) = (0.0, 0u32);
        for e in &environments {
            total += self.scores.get(&e.id).copied().unwrap_or(-4.0) * f64::from(e.count);
            count += e.count;
        }
        let fragments = total / f64::from(count.max(1));
        let n = mol.num_atoms() as f64;
        let s = bridge::stereo_and_rings(mol.rd());
        let log_plus_one = |k: u32| (f64::from(k) + 1.0).log10();
        let macrocycle = if s.macrocycles > 0 { 2f64.log10() } else { 0.0 };
        let complexity = -(n.powf(1.005) - n)
            - log_plus_one(s.stereocentres)
            - log_plus_one(s.spiro_atoms)
            - log_plus_one(s.bridgehead_atoms)
            - macrocycle;
        let distinct = environments.len() as f64;
        let symmetry = if n > distinct {
            (n / distinct).ln() * 0.5
        } else {
            0.0
        };
        let raw = fragments + complexity + symmetry;
        let (min, max) = (-4.0, 2.5);
        let mut sa = 11.0 - (raw - min + 1.0) / (max - min) * 9.0;
        if sa > 8.0 {
            sa = 8.0 + (sa + 1.0 - 9.0).ln();
        }
        sa.clamp(1.0, 10.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_table_says_where_to_get_one() {
        let err = SaScorer::load(Path::new("/no/such/fpscores.pkl.gz")).unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("rdkit-data") && text.contains("FRAGFLOW_SA_SCORES"),
            "{text}"
        );
    }

    #[test]
    fn simple_molecules_are_easy_and_the_table_is_read_when_installed() {
        let path = SaScorer::default_path();
        if !path.is_file() {
            // scripts/bootstrap.sh installs it; CI must not skip.
            assert!(
                std::env::var_os("CI").is_none(),
                "no SA table at {}",
                path.display()
            );
            eprintln!("SKIPPED: no SA table at {}", path.display());
            return;
        }
        let scorer = SaScorer::load(&path).unwrap();
        assert!(scorer.scores.len() > 700_000, "{}", scorer.scores.len());
        let easy = scorer.score(&Molecule::from_smiles("CCO").unwrap());
        let hard = scorer.score(
            &Molecule::from_smiles("C[C@H]1C[C@@]23CC[C@H]4C5(C)CCC[C@@](C)(C5CC[C@]4(O)C2)C3C1")
                .unwrap(),
        );
        assert!(
            (1.0..3.0).contains(&easy) && hard > easy + 2.0,
            "{easy} {hard}"
        );
    }
}
