//! What a run's iterations write: the `metrics`, `molecules` and `modes` tables and the `events`
//! log that the streams replay (every row a client may see has its event, in the same transaction).

use serde::{Deserialize, Serialize};
use serde_json::Value;
use sqlx::any::AnyRow;
use sqlx::{FromRow, Row};

use super::status::RunStatus;
use super::{json_column, optional_json_column, Result, Store};
use crate::train::NewMode;
use crate::train::{RunSummary, SampledMolecule};

/// One event of a run's stream.
#[derive(Debug, Clone, Serialize)]
pub struct EventRow {
    pub id: i64,
    pub run: i64,
    pub kind: String,
    pub data: Value,
}

/// A molecule of an iteration, as stored.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
pub struct MoleculeRow {
    pub step: i64,
    pub seq: i64,
    pub smiles: String,
    pub reward: f64,
    pub proxy_raw: Option<f64>,
    pub num_frags: i64,
    #[schema(value_type = Object)]
    pub tree: Value,
    /// Each objective component's raw value and value (`{"<name>": {"raw": x, "value": y}}`), for
    /// a run with an objective of its own; absent under the sEH task's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub components: Option<Value>,
}

impl FromRow<'_, AnyRow> for MoleculeRow {
    fn from_row(row: &AnyRow) -> sqlx::Result<Self> {
        Ok(MoleculeRow {
            step: row.try_get("step")?,
            seq: row.try_get("seq")?,
            smiles: row.try_get("smiles")?,
            reward: row.try_get("reward")?,
            proxy_raw: row.try_get("proxy_raw")?,
            num_frags: row.try_get("num_frags")?,
            tree: json_column(row, "tree")?,
            components: optional_json_column(row, "components")?,
        })
    }
}

/// A mode found by a run.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct ModeRow {
    pub threshold: f64,
    pub smiles: String,
    pub reward: f64,
    pub step: i64,
    /// Each objective component's raw value and value, from the run's first sample of the
    /// molecule, for a run with an objective of its own; absent under the sEH task's.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub components: Option<Value>,
}

impl FromRow<'_, AnyRow> for ModeRow {
    fn from_row(row: &AnyRow) -> sqlx::Result<Self> {
        Ok(ModeRow {
            threshold: row.try_get("threshold")?,
            smiles: row.try_get("smiles")?,
            reward: row.try_get("reward")?,
            step: row.try_get("step")?,
            components: optional_json_column(row, "components")?,
        })
    }
}

/// What an iteration adds to the database.
#[derive(Debug, Clone)]
pub struct IterationRecord {
    pub step: i64,
    pub metrics: Value,
    pub molecules: Vec<MoleculeRow>,
    pub modes: Vec<NewMode>,
}

/// Which molecules of a run a listing returns: reward at least `min_reward`, step in
/// `step_from..=step_to` (each bound optional).
#[derive(Debug, Clone, Copy, Default)]
pub struct MoleculeFilter {
    pub min_reward: Option<f64>,
    pub step_from: Option<i64>,
    pub step_to: Option<i64>,
}

/// The order of a molecule listing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MoleculeOrder {
    /// Generation order: step, then position in the batch.
    #[default]
    Step,
    /// Reward descending (ties in generation order).
    Reward,
}

// The statements that bind an optional real (`Option<f64>`) are not kept prepared
// (`persistent(false)`): sqlx 0.8's Any driver sends a missing f64 to PostgreSQL as a float4 NULL,
// and a statement prepared that way then refuses a present f64 ("incorrect binary data format").
const MOLECULE_FILTER: &str = "run_id = $1 AND ($2 IS NULL OR reward >= $2) \
     AND ($3 IS NULL OR step >= $3) AND ($4 IS NULL OR step <= $4)";

impl Store {
    /// Stores an iteration: metrics, molecules, new modes and their events, atomically.
    pub async fn insert_iteration(&self, run: i64, it: &IterationRecord) -> Result<()> {
        let mut tx = self.begin_events().await?;
        let fresh = sqlx::query(
            "INSERT INTO metrics (run_id, step, data) VALUES ($1, $2, $3) ON CONFLICT DO NOTHING",
        )
        .bind(run)
        .bind(it.step)
        .bind(it.metrics.to_string())
        .execute(&mut *tx)
        .await?
        .rows_affected()
            == 1;
        if fresh {
            insert_event(&mut tx, run, "metrics", it.step, 0, &it.metrics).await?;
            // A batch's molecules, then their events, in as few statements as the parameter
            // limit allows (a round trip per row dominated the write on PostgreSQL).
            for chunk in it.molecules.chunks(ROWS_PER_STATEMENT) {
                let sql = format!(
                    "INSERT INTO molecules (run_id, step, seq, smiles, reward, proxy_raw, \
                     num_frags, tree, components) VALUES {} ON CONFLICT DO NOTHING",
                    placeholders(chunk.len(), 9)
                );
                let mut insert = sqlx::query(&sql);
                for m in chunk {
                    insert = insert
                        .bind(run)
                        .bind(m.step)
                        .bind(m.seq)
                        .bind(&m.smiles)
                        .bind(m.reward)
                        .bind(m.proxy_raw)
                        .bind(m.num_frags)
                        .bind(m.tree.to_string())
                        .bind(m.components.as_ref().map(Value::to_string));
                }
                insert.persistent(false).execute(&mut *tx).await?;
                let events = chunk
                    .iter()
                    .map(|m| Ok((m.seq, serde_json::to_value(m)?)))
                    .collect::<Result<Vec<_>>>()?;
                insert_events(&mut tx, run, "molecule", it.step, &events).await?;
            }
            for (k, mode) in it.modes.iter().enumerate() {
                sqlx::query("INSERT INTO modes (run_id, threshold, smiles, reward, step) VALUES ($1, $2, $3, $4, $5) ON CONFLICT DO NOTHING")
                    .bind(run)
                    .bind(mode.threshold)
                    .bind(&mode.smiles)
                    .bind(mode.reward)
                    .bind(it.step)
                    .execute(&mut *tx)
                    .await?;
                let data = serde_json::to_value(mode)?;
                insert_event(&mut tx, run, "mode", it.step, k as i64, &data).await?;
            }
            self.notify_events(&mut tx, run).await?;
        }
        sqlx::query(&format!(
            "UPDATE runs SET step = CASE WHEN step > $1 THEN step ELSE $1 END, updated_at = {} \
             WHERE id = $2",
            self.dialect.now()
        ))
        .bind(it.step)
        .bind(run)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(())
    }

    /// Events of a run after event id `after`, oldest first, at most `limit`.
    pub async fn events_after(&self, run: i64, after: i64, limit: i64) -> Result<Vec<EventRow>> {
        let rows = sqlx::query(
            "SELECT id, run_id, kind, data FROM events WHERE run_id = $1 AND id > $2 ORDER BY id LIMIT $3",
        )
        .bind(run)
        .bind(after)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(event_row).collect()
    }

    /// The progress of every run after event id `after`: its `status` and `metrics` events (no
    /// molecules, no modes), oldest first, at most `limit`.
    pub async fn progress_after(&self, after: i64, limit: i64) -> Result<Vec<EventRow>> {
        let rows = sqlx::query(
            "SELECT id, run_id, kind, data FROM events \
             WHERE kind IN ('status', 'metrics') AND id > $1 ORDER BY id LIMIT $2",
        )
        .bind(after)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(event_row).collect()
    }

    /// The molecules of a run that pass `filter`, in `order`, paginated.
    pub async fn molecules(
        &self,
        run: i64,
        filter: MoleculeFilter,
        order: MoleculeOrder,
        limit: i64,
        offset: i64,
    ) -> Result<Vec<MoleculeRow>> {
        let order = match order {
            MoleculeOrder::Reward => "reward DESC, step, seq",
            MoleculeOrder::Step => "step, seq",
        };
        Ok(sqlx::query_as(&format!("SELECT step, seq, smiles, reward, proxy_raw, num_frags, tree, components FROM molecules WHERE {MOLECULE_FILTER} ORDER BY {order} LIMIT $5 OFFSET $6"))
            .bind(run)
            .bind(filter.min_reward)
            .bind(filter.step_from)
            .bind(filter.step_to)
            .bind(limit)
            .bind(offset)
            .persistent(false)
            .fetch_all(&self.pool)
            .await?)
    }

    /// How many molecules of a run pass `filter`.
    pub async fn count_molecules(&self, run: i64, filter: MoleculeFilter) -> Result<i64> {
        Ok(sqlx::query(&format!(
            "SELECT COUNT(*) FROM molecules WHERE {MOLECULE_FILTER}"
        ))
        .bind(run)
        .bind(filter.min_reward)
        .bind(filter.step_from)
        .bind(filter.step_to)
        .persistent(false)
        .fetch_one(&self.pool)
        .await?
        .get(0))
    }

    /// (SMILES, reward) of a run's molecules up to `step`, in generation order (for resuming).
    pub async fn molecules_up_to(&self, run: i64, step: i64) -> Result<Vec<(String, f64)>> {
        Ok(sqlx::query("SELECT smiles, reward FROM molecules WHERE run_id = $1 AND step <= $2 ORDER BY step, seq")
            .bind(run)
            .bind(step)
            .fetch_all(&self.pool)
            .await?
            .into_iter()
            .map(|r| (r.get(0), r.get(1)))
            .collect())
    }

    /// A run's modes, of every threshold it counts or of one, by threshold and reward descending.
    pub async fn modes(&self, run: i64, threshold: Option<f64>) -> Result<Vec<ModeRow>> {
        Ok(sqlx::query_as(
            "SELECT m.threshold, m.smiles, m.reward, m.step, \
             (SELECT c.components FROM molecules c WHERE c.run_id = m.run_id AND c.smiles = m.smiles \
              ORDER BY c.step, c.seq LIMIT 1) AS components \
             FROM modes m WHERE m.run_id = $1 AND ($2 IS NULL OR m.threshold = $2) \
             ORDER BY m.threshold, m.reward DESC, m.smiles",
        )
            .bind(run)
            .bind(threshold)
            .persistent(false)
            .fetch_all(&self.pool)
            .await?)
    }

    /// A run's metrics after `step`, in step order.
    pub async fn metrics_after(&self, run: i64, step: i64) -> Result<Vec<Value>> {
        sqlx::query("SELECT data FROM metrics WHERE run_id = $1 AND step > $2 ORDER BY step")
            .bind(run)
            .bind(step)
            .fetch_all(&self.pool)
            .await?
            .into_iter()
            .map(|r| Ok(serde_json::from_str(r.get::<&str, _>(0))?))
            .collect()
    }

    /// What a run summary reads of every molecule of a run, up to `step`.
    pub async fn sampled_molecules(&self, run: i64, step: i64) -> Result<Vec<SampledMolecule>> {
        Ok(sqlx::query(
            "SELECT step, smiles, reward, num_frags, components FROM molecules WHERE run_id = $1 AND step <= $2",
        )
        .bind(run)
        .bind(step)
        .fetch_all(&self.pool)
        .await?
        .into_iter()
        .map(|r| {
            Ok(SampledMolecule {
                step: r.get::<i64, _>(0) as usize,
                smiles: r.get(1),
                reward: r.get(2),
                num_frags: r.get::<i64, _>(3) as usize,
                components: optional_json_column(&r, "components")?,
            })
        })
        .collect::<sqlx::Result<_>>()?)
    }

    /// How many of a run's valid molecules from `from_step` on have a reward in each bin of
    /// `width` (bin k = [k·width, (k + 1)·width)): (bin, count) for the bins that have any.
    pub async fn reward_histogram(
        &self,
        run: i64,
        from_step: i64,
        width: f64,
    ) -> Result<Vec<(i64, i64)>> {
        Ok(sqlx::query(&format!(
            "SELECT {} AS bin, COUNT(*) FROM molecules \
             WHERE run_id = $1 AND step >= $2 AND smiles != '' GROUP BY bin ORDER BY bin",
            self.dialect.floor_nonnegative("reward / $3")
        ))
        .bind(run)
        .bind(from_step)
        .bind(width)
        .fetch_all(&self.pool)
        .await?
        .into_iter()
        .map(|r| (r.get(0), r.get(1)))
        .collect())
    }

    /// The run's stored summary and the step it summarises, if any.
    pub async fn summary(&self, run: i64) -> Result<Option<(i64, RunSummary)>> {
        sqlx::query("SELECT step, data FROM run_summaries WHERE run_id = $1")
            .bind(run)
            .fetch_optional(&self.pool)
            .await?
            .map(|r| Ok((r.get(0), serde_json::from_str(r.get::<&str, _>(1))?)))
            .transpose()
    }

    /// Stores (or replaces) a run's summary.
    pub async fn put_summary(&self, run: i64, summary: &RunSummary) -> Result<()> {
        sqlx::query(
            "INSERT INTO run_summaries (run_id, step, data) VALUES ($1, $2, $3) \
             ON CONFLICT (run_id) DO UPDATE SET step = excluded.step, data = excluded.data",
        )
        .bind(run)
        .bind(summary.step as i64)
        .bind(serde_json::to_string(summary)?)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Every mode with this SMILES, of any run and threshold: (run, mode), by run and threshold.
    pub async fn modes_with_smiles(&self, smiles: &str) -> Result<Vec<(i64, ModeRow)>> {
        Ok(sqlx::query(
            "SELECT m.run_id, m.threshold, m.smiles, m.reward, m.step FROM modes m \
             JOIN runs r ON r.id = m.run_id WHERE m.smiles = $1 AND r.deleting = 0 \
             ORDER BY m.run_id, m.threshold",
        )
        .bind(smiles)
        .fetch_all(&self.pool)
        .await?
        .into_iter()
        .map(|r| {
            let mode = ModeRow {
                threshold: r.get(1),
                smiles: r.get(2),
                reward: r.get(3),
                step: r.get(4),
                components: None,
            };
            (r.get(0), mode)
        })
        .collect())
    }

    /// The first molecule of a run with this SMILES (its tree), if the run sampled it.
    pub async fn first_molecule(&self, run: i64, smiles: &str) -> Result<Option<MoleculeRow>> {
        Ok(sqlx::query_as(
            "SELECT step, seq, smiles, reward, proxy_raw, num_frags, tree, components FROM molecules \
             WHERE run_id = $1 AND smiles = $2 ORDER BY step, seq LIMIT 1",
        )
        .bind(run)
        .bind(smiles)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// The id of the newest event (0 when there is none): where a stream of what comes next starts.
    pub async fn last_event_id(&self) -> Result<i64> {
        Ok(sqlx::query("SELECT COALESCE(MAX(id), 0) FROM events")
            .fetch_one(&self.pool)
            .await?
            .get(0))
    }

    pub async fn metrics(&self, run: i64) -> Result<Vec<Value>> {
        sqlx::query("SELECT data FROM metrics WHERE run_id = $1 ORDER BY step")
            .bind(run)
            .fetch_all(&self.pool)
            .await?
            .into_iter()
            .map(|r| Ok(serde_json::from_str(r.get::<&str, _>(0))?))
            .collect()
    }
}

/// Rows per multi-row INSERT: 8 parameters each stays far below SQLite's 32,766 and
/// PostgreSQL's 65,535.
const ROWS_PER_STATEMENT: usize = 256;

/// `($1, ..., $cols), ($cols+1, ...), ...`: the VALUES of a `rows`-row insert.
fn placeholders(rows: usize, cols: usize) -> String {
    (0..rows)
        .map(|r| {
            let row: Vec<String> = (1..=cols).map(|c| format!("${}", r * cols + c)).collect();
            format!("({})", row.join(", "))
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// Events of one kind and step, (seq, data) each, in one statement, ids in the given order.
async fn insert_events(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    run: i64,
    kind: &str,
    step: i64,
    events: &[(i64, Value)],
) -> Result<()> {
    if events.is_empty() {
        return Ok(());
    }
    let sql = format!(
        "INSERT INTO events (run_id, kind, step, seq, data) VALUES {} ON CONFLICT DO NOTHING",
        placeholders(events.len(), 5)
    );
    let mut insert = sqlx::query(&sql);
    for (seq, data) in events {
        insert = insert
            .bind(run)
            .bind(kind)
            .bind(step)
            .bind(*seq)
            .bind(data.to_string());
    }
    insert.execute(&mut **tx).await?;
    Ok(())
}

pub(super) async fn insert_event(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    run: i64,
    kind: &str,
    step: i64,
    seq: i64,
    data: &Value,
) -> Result<()> {
    insert_events(tx, run, kind, step, &[(seq, data.clone())]).await
}

/// Status events are never deduplicated: seq is one more than the run's status events so far.
pub(super) async fn insert_status(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    run: i64,
    step: i64,
    status: RunStatus,
) -> Result<()> {
    let seq: i64 = sqlx::query("SELECT COUNT(*) FROM events WHERE run_id = $1 AND kind = 'status'")
        .bind(run)
        .fetch_one(&mut **tx)
        .await?
        .get(0);
    insert_event(
        tx,
        run,
        "status",
        step,
        seq,
        &serde_json::json!({"status": status.as_str(), "step": step}),
    )
    .await
}

fn event_row(r: &AnyRow) -> Result<EventRow> {
    Ok(EventRow {
        id: r.get(0),
        run: r.get(1),
        kind: r.get(2),
        data: serde_json::from_str(r.get::<&str, _>(3))?,
    })
}
