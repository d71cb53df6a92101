//! What the comparison reads of many runs at once, kept between requests: each run's metrics
//! parsed into the report's rows (appended as new steps are stored, so a dashboard polling 50 runs
//! reads only what is new), and run summaries (stored for finished runs, which no longer change).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::storage::{RunRow, RunStatus, Store};
use crate::study::report::MetricsRow;
use crate::study::RunSummary;

use super::ApiError;

/// Parsed metrics per run id (the cache's only state: summaries live in the database). Stored
/// metrics are never rewritten (a redone iteration inserts nothing), so rows once read stay true.
#[derive(Default)]
pub struct RunCache {
    metrics: Mutex<HashMap<i64, Arc<Vec<MetricsRow>>>>,
}

impl RunCache {
    /// The run's metrics, one row per step in step order, reading from the store only the steps
    /// after those already parsed.
    pub async fn metrics(&self, store: &Store, run: i64) -> Result<Arc<Vec<MetricsRow>>, ApiError> {
        let cached = self.lock().get(&run).cloned().unwrap_or_default();
        let fresh = store.metrics_after(run, cached.len() as i64).await?;
        if fresh.is_empty() {
            return Ok(cached);
        }
        let mut rows = cached.as_ref().clone();
        for value in fresh {
            let row: MetricsRow = serde_json::from_value(value).map_err(|e| {
                ApiError::internal(format!(
                    "run {run}: a stored metrics row does not read: {e}"
                ))
            })?;
            // Another request may have appended the same steps meanwhile.
            if row.step == rows.len() + 1 {
                rows.push(row);
            }
        }
        let rows = Arc::new(rows);
        let mut map = self.lock();
        let keep = map.get(&run).is_some_and(|c| c.len() >= rows.len());
        if !keep {
            map.insert(run, rows.clone());
        }
        Ok(rows)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<i64, Arc<Vec<MetricsRow>>>> {
        self.metrics.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The run's summary (the report's top molecules and fragment counts): the stored one when it
/// covers the run's last step or the run is finished (an imported study's runs have only that),
/// else computed from its molecules by the report's code, and stored once the run is finished.
pub async fn summary(store: &Store, run: &RunRow) -> Result<RunSummary, ApiError> {
    if let Some((step, summary)) = store.summary(run.id).await? {
        if step == run.step || run.status == RunStatus::Finished {
            return Ok(summary);
        }
    }
    let molecules = store.sampled_molecules(run.id, run.step).await?;
    let summary = tokio::task::spawn_blocking(move || RunSummary::from_molecules(&molecules))
        .await
        .map_err(ApiError::internal)?;
    if run.status == RunStatus::Finished {
        store.put_summary(run.id, &summary).await?;
    }
    Ok(summary)
}
