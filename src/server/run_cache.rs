//! What the comparison reads of many runs at once, kept between requests: each run's metrics
//! parsed into the report's rows (appended as new steps are stored, so a dashboard polling 50 runs
//! reads only what is new), and run summaries per step (also stored for finished runs, which no
//! longer change).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::storage::{RunRow, RunStatus, Store};
use crate::study::report::MetricsRow;
use crate::train::RunSummary;

use super::ApiError;

/// Parsed metrics and summaries per run id. Stored metrics are never rewritten (a redone
/// iteration inserts nothing), so rows once read stay true; a summary is kept with the step it
/// summarises and the run's status then.
#[derive(Default)]
pub struct RunCache {
    metrics: Mutex<HashMap<i64, Arc<Vec<MetricsRow>>>>,
    summaries: Mutex<HashMap<i64, (i64, RunStatus, RunSummary)>>,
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

    /// The run's summary (the report's top molecules and fragment counts) at its current step: the
    /// one already made for that step, else the stored one when it covers the run's last step or the
    /// run is finished (an imported study's runs have only that), else computed from its molecules by
    /// the report's code, and stored once the run is finished. The final table and the distributions
    /// both ask for it on every refresh of the page.
    pub async fn summary(&self, store: &Store, run: &RunRow) -> Result<RunSummary, ApiError> {
        if let Some((step, status, summary)) = self.summaries().get(&run.id) {
            // The status too: a run that has just finished gets its summary stored.
            if (*step, *status) == (run.step, run.status) {
                return Ok(summary.clone());
            }
        }
        let summary = match store.summary(run.id).await? {
            Some((step, summary)) if step == run.step || run.status == RunStatus::Finished => {
                summary
            }
            _ => {
                let molecules = store.sampled_molecules(run.id, run.step).await?;
                let summary =
                    tokio::task::spawn_blocking(move || RunSummary::from_molecules(&molecules))
                        .await
                        .map_err(ApiError::internal)?;
                if run.status == RunStatus::Finished {
                    store.put_summary(run.id, &summary).await?;
                }
                summary
            }
        };
        self.summaries()
            .insert(run.id, (run.step, run.status, summary.clone()));
        Ok(summary)
    }

    fn summaries(&self) -> std::sync::MutexGuard<'_, HashMap<i64, (i64, RunStatus, RunSummary)>> {
        self.summaries.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<i64, Arc<Vec<MetricsRow>>>> {
        self.metrics.lock().unwrap_or_else(|e| e.into_inner())
    }
}
