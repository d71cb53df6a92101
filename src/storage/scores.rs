//! The `scores` table: the score cache's shared half (crate::reward::cache), each external scorer's
//! verdict on a molecule under the scorer's identity and the canonical SMILES, written once.

use std::sync::Arc;

use sqlx::Row;
use tokio::runtime::Handle;

use super::{Result, Store};
use crate::reward::{ScoreStore, Verdict};

/// SMILES per lookup query (SQLite takes at most 32,766 parameters).
const LOOKUP_CHUNK: usize = 500;

impl Store {
    /// The stored verdicts of `scorer` on each SMILES, in order (None where there is none).
    pub async fn cached_scores(
        &self,
        scorer: &str,
        smiles: &[String],
    ) -> Result<Vec<Option<Verdict>>> {
        let mut found = std::collections::HashMap::new();
        for chunk in smiles.chunks(LOOKUP_CHUNK) {
            let places: Vec<String> = (0..chunk.len()).map(|k| format!("${}", k + 2)).collect();
            let sql = format!(
                "SELECT smiles, score, error FROM scores WHERE scorer = $1 AND smiles IN ({})",
                places.join(", ")
            );
            let mut query = sqlx::query(&sql).bind(scorer);
            for s in chunk {
                query = query.bind(s);
            }
            for row in query.fetch_all(&self.pool).await? {
                let smiles: String = row.try_get(0)?;
                let score: Option<f64> = row.try_get(1)?;
                let error: Option<String> = row.try_get(2)?;
                let verdict = match (score, error) {
                    (Some(x), _) => Ok(x),
                    (None, error) => Err(error.unwrap_or_default()),
                };
                found.insert(smiles, verdict);
            }
        }
        Ok(smiles.iter().map(|s| found.get(s).cloned()).collect())
    }

    /// Stores verdicts of `scorer` in one transaction; one already stored is kept.
    pub async fn store_scores(&self, scorer: &str, verdicts: &[(String, Verdict)]) -> Result<()> {
        let mut tx = self.pool.begin().await?;
        let now = self.dialect.now();
        let sql = format!(
            "INSERT INTO scores (scorer, smiles, score, error, created_at) \
             VALUES ($1, $2, $3, $4, {now}) ON CONFLICT DO NOTHING"
        );
        for (smiles, verdict) in verdicts {
            let (score, error) = match verdict {
                Ok(x) => (Some(*x), None),
                Err(why) => (None, Some(why.as_str())),
            };
            sqlx::query(&sql)
                .bind(scorer)
                .bind(smiles)
                .bind(score)
                .bind(error)
                .execute(&mut *tx)
                .await?;
        }
        tx.commit().await?;
        Ok(())
    }
}

/// The database as a [`ScoreStore`], for scoring on threads outside the async runtime (a run's or
/// a job's thread, the CLI's main thread): each call waits on `handle`.
pub struct DatabaseScores {
    store: Store,
    handle: Handle,
}

impl DatabaseScores {
    pub fn new(store: Store, handle: Handle) -> Arc<Self> {
        Arc::new(DatabaseScores { store, handle })
    }
}

impl ScoreStore for DatabaseScores {
    fn get(
        &self,
        scorer: &str,
        smiles: &[String],
    ) -> std::result::Result<Vec<Option<Verdict>>, String> {
        self.handle
            .block_on(self.store.cached_scores(scorer, smiles))
            .map_err(|e| e.to_string())
    }

    fn put(&self, scorer: &str, verdicts: &[(String, Verdict)]) -> std::result::Result<(), String> {
        self.handle
            .block_on(self.store.store_scores(scorer, verdicts))
            .map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::test_stores;

    /// A verdict is stored once (a later writer's is not taken), a rejection with its reason, and
    /// only under its scorer; on each engine.
    #[tokio::test]
    async fn verdicts_are_kept_once() {
        let dir = tempfile::tempdir().unwrap();
        for store in test_stores(dir.path()).await {
            let smiles = vec!["CCO".to_owned(), "C".to_owned(), "N".to_owned()];
            assert_eq!(
                store.cached_scores("a", &smiles).await.unwrap(),
                vec![None, None, None]
            );
            store
                .store_scores(
                    "a",
                    &[
                        ("CCO".into(), Ok(0.25)),
                        ("C".into(), Err("no conformer".into())),
                    ],
                )
                .await
                .unwrap();
            store
                .store_scores("a", &[("CCO".into(), Ok(0.5))])
                .await
                .unwrap();
            assert_eq!(
                store.cached_scores("a", &smiles).await.unwrap(),
                vec![Some(Ok(0.25)), Some(Err("no conformer".into())), None]
            );
            assert_eq!(
                store.cached_scores("b", &smiles[..1]).await.unwrap(),
                vec![None]
            );
            // More SMILES than one query takes.
            let many: Vec<String> = (0..1200).map(|n| "C".repeat(n + 1)).collect();
            let verdicts: Vec<(String, super::Verdict)> = many
                .iter()
                .map(|s| (s.clone(), Ok(s.len() as f64)))
                .collect();
            store.store_scores("c", &verdicts).await.unwrap();
            let read = store.cached_scores("c", &many).await.unwrap();
            assert!(read
                .iter()
                .zip(&many)
                .all(|(v, s)| *v == Some(Ok(s.len() as f64))));
        }
    }
}
