//! Runs compared as a study report compares them: grouped by method (seeds of one configuration
//! together, `study::grouping`), each group's curve the interquartile mean across its seeds with the
//! interquartile range (`study::report::band_of`), and the report's final table per group
//! (`Report::group_finals`). The dashboard draws these; it aggregates nothing itself.

use std::collections::BTreeSet;

use axum::extract::State;
use axum::routing::get;
use axum::Json;
use axum::Router;
use serde::{Deserialize, Serialize};

use super::error::{ApiError, ApiQuery, ErrorBody};
use super::state::AppState;
use crate::storage::RunRow;
use crate::study::grouping::group_names;
use crate::study::report::{band_of, smoothed, GroupFinals, MetricsRow, RunData, Seed, XAxis};
use crate::study::{Report, StudyRecord, StudyRun};
use crate::train::EXTRA_MODE_THRESHOLDS;

/// This resource's routes: `/api/compare`, `/api/compare/finals`.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/api/compare", get(compare))
        .route("/api/compare/finals", get(finals))
}

/// Runs one comparison takes at most.
pub const MAX_RUNS: usize = 200;
/// The modes threshold when none is asked for: every run counts it.
const DEFAULT_THRESHOLD: f64 = 0.875;

/// The metrics a curve can show: name, title, and the value of a step (None where the run did
/// not log it). `modes` is counted at the comparison's threshold.
const METRICS: [(&str, &str); 13] = [
    ("reward_median", "median reward of the batch"),
    ("modes", "modes found"),
    ("reward_max", "max reward of the batch"),
    ("reward_mean", "mean reward of the batch"),
    ("unique_molecules", "unique molecules so far"),
    ("mean_frags", "fragments per molecule"),
    ("loss", "loss"),
    ("log_z", "log Z (TB) or V(s0)"),
    ("batch_similarity", "batch Tanimoto similarity"),
    ("ln_actions", "mean ln |A(s)| of visited states"),
    ("entropy", "policy entropy per state (nats)"),
    ("entropy_ratio", "entropy / ln |A(s)|"),
    ("auc_top10", "PMO AUC top-10 over oracle calls"),
];

/// Counts (and the AUC) so far, drawn unsmoothed as the report draws them (a moving average of a
/// cumulative quantity only lags it).
const CUMULATIVE: [&str; 3] = ["modes", "unique_molecules", "auc_top10"];

/// Which of a run's mode counts is the one at the comparison's threshold.
#[derive(Debug, Clone, Copy)]
enum ModesAt {
    At0875,
    Own,
    At1,
}

impl ModesAt {
    /// The count of `run` at `threshold`, if the run counts modes there.
    fn of(run: &RunRow, threshold: f64) -> Option<ModesAt> {
        if threshold == run.config.mode_threshold {
            Some(ModesAt::Own)
        } else if threshold == EXTRA_MODE_THRESHOLDS[0] {
            Some(ModesAt::At0875)
        } else if threshold == EXTRA_MODE_THRESHOLDS[1] {
            Some(ModesAt::At1)
        } else {
            None
        }
    }

    fn count(self, m: &MetricsRow) -> Option<f64> {
        match self {
            ModesAt::At0875 => Some(m.modes_0875 as f64),
            ModesAt::Own => Some(m.modes as f64),
            ModesAt::At1 => m.modes_1.map(|n| n as f64),
        }
    }
}

fn value(metric: &str, modes: Option<ModesAt>, m: &MetricsRow) -> Option<f64> {
    let mech = m.mechanism.as_ref();
    match metric {
        "reward_median" => Some(m.reward_median),
        "modes" => modes.and_then(|at| at.count(m)),
        "reward_max" => m.reward_max,
        "reward_mean" => m.reward_mean,
        "unique_molecules" => Some(m.unique_molecules as f64),
        "mean_frags" => Some(m.mean_frags),
        "loss" => m.loss,
        "log_z" => m.log_z,
        "batch_similarity" => m.batch_similarity,
        "ln_actions" => mech.and_then(|x| x.ln_actions),
        "entropy" => mech.and_then(|x| x.entropy),
        "entropy_ratio" => mech.and_then(|x| x.entropy_ratio),
        "auc_top10" => m.auc_top10,
        _ => None,
    }
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct RunsQuery {
    /// Comma-separated run ids (default: every run).
    #[param(pattern = "^[0-9]+(,[0-9]+)*$")]
    pub runs: Option<String>,
}

/// The runs asked for (every run by default), oldest first.
pub(super) async fn selected_runs(
    s: &AppState,
    runs: Option<&str>,
) -> Result<Vec<RunRow>, ApiError> {
    let all = s.store.runs().await?;
    let Some(list) = runs else {
        if all.len() > MAX_RUNS {
            return Err(ApiError::bad_request(format!(
                "there are {} runs; name at most {MAX_RUNS} with `runs`",
                all.len()
            )));
        }
        return Ok(all);
    };
    let mut ids = BTreeSet::new();
    for part in list.split(',') {
        let id: i64 = part
            .trim()
            .parse()
            .map_err(|_| ApiError::bad_request(format!("runs: {part:?} is not a run id")))?;
        ids.insert(id);
    }
    if ids.len() > MAX_RUNS {
        return Err(ApiError::bad_request(format!(
            "runs: at most {MAX_RUNS} runs, got {}",
            ids.len()
        )));
    }
    let chosen: Vec<RunRow> = all.into_iter().filter(|r| ids.contains(&r.id)).collect();
    if let Some(missing) = ids.iter().find(|id| !chosen.iter().any(|r| r.id == **id)) {
        return Err(ApiError::not_found(format!("no run {missing}")));
    }
    Ok(chosen)
}

/// The runs in groups ([`grouped`]), with the service's study names.
pub(super) async fn groups_of<'a>(
    s: &AppState,
    runs: &'a [RunRow],
) -> Result<Vec<(String, Vec<&'a RunRow>)>, ApiError> {
    Ok(grouped(runs, &s.store.study_names().await?))
}

/// The runs in groups, in the order of their first run: a study's runs by their group in the
/// study (its seeds), other runs by method (`study::grouping`). Two groups of the same name (two
/// studies' `tb`) are told apart by their study's name from `studies` (id, name), and by its id
/// where two studies share a name too.
fn grouped<'a>(runs: &'a [RunRow], studies: &[(i64, String)]) -> Vec<(String, Vec<&'a RunRow>)> {
    let by_method = group_names(&runs.iter().map(|r| &r.config).collect::<Vec<_>>());
    // Keyed by (study, group name): a study's groups are its own.
    type Key = (Option<i64>, String);
    let mut groups: Vec<(Key, Vec<&RunRow>)> = Vec::new();
    for (run, method) in runs.iter().zip(by_method) {
        let key = match (&run.study_id, &run.study_group) {
            (Some(study), Some(group)) => (Some(*study), group.clone()),
            _ => (None, method),
        };
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, members)) => members.push(run),
            None => groups.push((key, vec![run])),
        }
    }
    let names: Vec<&String> = groups.iter().map(|((_, name), _)| name).collect();
    let shared = |name: &String| names.iter().filter(|n| **n == name).count() > 1;
    let study_name = |id: i64| studies.iter().find(|(s, _)| *s == id).map(|(_, n)| n);
    let name_taken_twice = |name: &String| studies.iter().filter(|(_, n)| n == name).count() > 1;
    groups
        .iter()
        .map(|((study, name), members)| {
            let name = match study.map(|id| (id, study_name(id))) {
                Some((_, Some(study))) if shared(name) && !name_taken_twice(study) => {
                    format!("{name} ({study})")
                }
                Some((id, Some(study))) if shared(name) => format!("{name} ({study} #{id})"),
                Some((id, None)) if shared(name) => format!("{name} (study {id})"),
                _ => name.clone(),
            };
            (name, members.clone())
        })
        .collect()
}

/// A stored run's status as a study record names it.
fn study_status(status: crate::storage::RunStatus) -> crate::study::RunStatus {
    use crate::storage::RunStatus as Stored;
    use crate::study::RunStatus as InStudy;
    match status {
        Stored::Queued => InStudy::Pending,
        Stored::Running => InStudy::Running,
        Stored::Finished => InStudy::Finished,
        Stored::Failed => InStudy::Failed,
        Stored::Stopped | Stored::Interrupted => InStudy::Interrupted,
    }
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct CompareQuery {
    /// Comma-separated run ids (default: every run).
    #[param(pattern = "^[0-9]+(,[0-9]+)*$")]
    pub runs: Option<String>,
    /// Comma-separated metrics, one chart each (default `reward_median,modes`): reward_median,
    /// modes, reward_max, reward_mean, unique_molecules, mean_frags, loss, log_z,
    /// batch_similarity, ln_actions, entropy, entropy_ratio, auc_top10. (Its pattern, from the
    /// list: `openapi`.)
    pub metrics: Option<String>,
    /// The flat-reward threshold of `modes` (default 0.875): 0.875 and 1 are counted by every run,
    /// any other by the runs launched with it as their `mode_threshold`.
    pub threshold: Option<f64>,
    /// Trailing moving average over this many steps per seed, before aggregating (1 to 1000,
    /// default 1: none); not of the cumulative counts (modes, unique molecules).
    #[param(minimum = 1, maximum = 1000)]
    pub smooth: Option<usize>,
    /// The x axis (default trajectories).
    pub x: Option<XAxis>,
    /// At most this many points per curve, evenly spaced over the steps, the last always kept
    /// (10 to 5000, default 400).
    #[param(minimum = 10, maximum = 5000)]
    pub points: Option<usize>,
    /// Also each run's own curve (default false).
    pub lines: Option<bool>,
}

/// A curve across seeds, as columns: null where a step has no value.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct BandColumns {
    pub x: Vec<Option<f64>>,
    /// The interquartile mean across seeds (the mean with fewer than four).
    pub iqm: Vec<Option<f64>>,
    /// The 25th and 75th percentiles.
    pub q25: Vec<Option<f64>>,
    pub q75: Vec<Option<f64>>,
}

/// One run's own curve.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct RunLine {
    pub run: i64,
    pub x: Vec<Option<f64>>,
    pub y: Vec<Option<f64>>,
}

/// One metric of one group.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct GroupCurve {
    pub band: BandColumns,
    /// Each run's curve, when `lines` was asked for.
    pub lines: Vec<RunLine>,
}

/// One chart: a metric, a curve per group (in `groups`' order).
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct Chart {
    pub metric: String,
    pub title: String,
    pub curves: Vec<GroupCurve>,
}

/// A group of runs: the seeds of one method.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct GroupRuns {
    pub name: String,
    pub runs: Vec<i64>,
    /// Runs left out of the `modes` curve: they do not count modes at the threshold.
    pub not_counted: Vec<i64>,
}

/// A run's last step, as the runs table shows it.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct RunLatest {
    pub run: i64,
    /// Its index in `groups`.
    pub group: usize,
    pub step: usize,
    pub reward_median: Option<f64>,
    /// Modes at the threshold (null when the run does not count it).
    pub modes: Option<f64>,
}

/// The comparison of runs.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct Comparison {
    /// The newest event's id when this was computed: `/api/events?after=` from here streams
    /// what comes next.
    pub last_event: i64,
    pub threshold: f64,
    /// The thresholds at which at least one of the runs counts modes.
    pub thresholds: Vec<f64>,
    pub x: XAxis,
    pub smooth: usize,
    pub groups: Vec<GroupRuns>,
    pub charts: Vec<Chart>,
    /// Every run's last step, in run order.
    pub runs: Vec<RunLatest>,
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// Every `k`-th index of `0..len` with the last one, so that at most `points` remain.
fn thinned(len: usize, points: usize) -> Vec<usize> {
    if len == 0 {
        return Vec::new();
    }
    let k = len.div_ceil(points.max(1));
    let mut idx: Vec<usize> = (0..len).step_by(k).collect();
    if idx.last() != Some(&(len - 1)) {
        idx.push(len - 1);
    }
    idx
}

/// How a comparison's curves are drawn.
struct Drawing {
    x: XAxis,
    smooth: usize,
    points: usize,
    lines: bool,
    threshold: f64,
}

impl Drawing {
    /// A group's curve of `metric` over the seeds that have it: runs without a step yet (queued)
    /// would cut every band to nothing, and runs that count no modes at the threshold have no
    /// modes curve.
    fn group_curve<'a>(
        &self,
        metric: &str,
        members: &[&'a RunRow],
        rows: impl Fn(&RunRow) -> &'a [MetricsRow],
    ) -> GroupCurve {
        let seeds: Vec<(&RunRow, &[MetricsRow])> = members
            .iter()
            .map(|r| (*r, rows(r)))
            .filter(|(r, rows)| {
                !rows.is_empty() && (metric != "modes" || ModesAt::of(r, self.threshold).is_some())
            })
            .collect();
        self.curve(metric, &seeds)
    }

    /// One metric of a group: the band across `seeds` (each run with its metrics), thinned to
    /// at most `points`, and each run's own line when asked for.
    fn curve(&self, metric: &str, seeds: &[(&RunRow, &[MetricsRow])]) -> GroupCurve {
        let smooth = if CUMULATIVE.contains(&metric) {
            1
        } else {
            self.smooth
        };
        let values: Vec<_> = seeds
            .iter()
            .map(|(run, _)| {
                let at = ModesAt::of(run, self.threshold);
                move |m: &MetricsRow| value(metric, at, m).unwrap_or(f64::NAN)
            })
            .collect();
        let seeds: Vec<(&RunRow, Seed)> = seeds
            .iter()
            .zip(&values)
            .map(|((run, rows), value)| {
                let seed = Seed {
                    metrics: rows,
                    value,
                };
                (*run, seed)
            })
            .collect();
        let band = band_of(
            &seeds.iter().map(|(_, s)| *s).collect::<Vec<_>>(),
            self.x,
            smooth,
        );
        let keep = thinned(band.len(), self.points);
        let column = |f: fn(&(f64, f64, f64, f64)) -> f64| {
            keep.iter().map(|&i| finite(f(&band[i]))).collect()
        };
        let band = BandColumns {
            x: column(|b| b.0),
            iqm: column(|b| b.1),
            q25: column(|b| b.2),
            q75: column(|b| b.3),
        };
        let lines = if self.lines {
            seeds
                .iter()
                .map(|(run, seed)| {
                    let xs = self.x.values(seed.metrics);
                    let ys = smoothed(seed.metrics, seed.value, smooth);
                    let keep = thinned(seed.metrics.len(), self.points);
                    RunLine {
                        run: run.id,
                        x: keep.iter().map(|&i| finite(xs[i])).collect(),
                        y: keep.iter().map(|&i| finite(ys[i])).collect(),
                    }
                })
                .collect()
        } else {
            Vec::new()
        };
        GroupCurve { band, lines }
    }
}

/// Groups' curves of the asked metrics, IQM across seeds with the IQR, as `fragflow report`
/// aggregates them (there against trajectories, here against any x).
#[utoipa::path(get, path = "/api/compare", tag = "compare", params(CompareQuery),
    responses(
        (status = 200, body = Comparison, description = "The groups and their curves"),
        (status = 400, body = ErrorBody, description = "Unknown parameter or metric, a bad value, or a threshold no run counts"),
        (status = 404, body = ErrorBody, description = "A named run does not exist")))]
pub async fn compare(
    State(s): State<AppState>,
    ApiQuery(q): ApiQuery<CompareQuery>,
) -> Result<Json<Comparison>, ApiError> {
    let (metrics, titles) = chosen_metrics(q.metrics.as_deref())?;
    let smooth = q.smooth.unwrap_or(1);
    let points = q.points.unwrap_or(400);
    if !(1..=1000).contains(&smooth) || !(10..=5000).contains(&points) {
        return Err(ApiError::bad_request(
            "smooth must be 1 to 1000 and points 10 to 5000",
        ));
    }
    let threshold = q.threshold.unwrap_or(DEFAULT_THRESHOLD);
    let x = q.x.unwrap_or_default();
    // Read before the data, so that a stream from here misses nothing the data lacks.
    let last_event = s.store.last_event_id().await?;
    let runs = selected_runs(&s, q.runs.as_deref()).await?;
    let thresholds = counted_thresholds(&runs);
    if metrics.contains(&"modes")
        && !runs.is_empty()
        && runs.iter().all(|r| ModesAt::of(r, threshold).is_none())
    {
        return Err(ApiError::bad_request(format!(
            "no run counts modes at {threshold}; the runs count them at {thresholds:?}"
        )));
    }
    let mut data = std::collections::HashMap::with_capacity(runs.len());
    for run in &runs {
        data.insert(run.id, s.cache.metrics(&s.store, run.id).await?);
    }
    let groups = groups_of(&s, &runs).await?;
    let mut charts: Vec<Chart> = metrics
        .iter()
        .zip(&titles)
        .map(|(m, t)| Chart {
            metric: m.to_string(),
            title: t.to_string(),
            curves: Vec::new(),
        })
        .collect();
    let drawing = Drawing {
        x,
        smooth,
        points,
        lines: q.lines.unwrap_or(false),
        threshold,
    };
    let mut group_runs = Vec::new();
    let mut latest = Vec::new();
    for (g, (name, members)) in groups.iter().enumerate() {
        let of = |run: &RunRow| &data[&run.id][..];
        for chart in &mut charts {
            chart
                .curves
                .push(drawing.group_curve(&chart.metric, members, of));
        }
        latest.extend(
            members
                .iter()
                .map(|run| RunLatest::of(run, g, of(run), threshold)),
        );
        group_runs.push(GroupRuns {
            name: name.clone(),
            runs: members.iter().map(|r| r.id).collect(),
            not_counted: members
                .iter()
                .filter(|r| ModesAt::of(r, threshold).is_none())
                .map(|r| r.id)
                .collect(),
        });
    }
    Ok(Json(Comparison {
        last_event,
        threshold,
        thresholds,
        x,
        smooth,
        groups: group_runs,
        charts,
        runs: {
            latest.sort_by_key(|l| l.run);
            latest
        },
    }))
}

/// The names a comparison's `metrics` takes.
pub(super) fn metric_names() -> Vec<&'static str> {
    METRICS.iter().map(|(name, _)| *name).collect()
}

/// The metrics asked for (`reward_median,modes` by default), each named once and known, with their
/// titles.
fn chosen_metrics(list: Option<&str>) -> Result<(Vec<&str>, Vec<&'static str>), ApiError> {
    let metrics: Vec<&str> = match list {
        None => vec!["reward_median", "modes"],
        Some(list) => list.split(',').map(str::trim).collect(),
    };
    if (1..metrics.len()).any(|i| metrics[..i].contains(&metrics[i])) {
        return Err(ApiError::bad_request(
            "metrics: name each metric at most once",
        ));
    }
    let titles = metrics
        .iter()
        .map(|m| {
            METRICS
                .iter()
                .find(|(name, _)| name == m)
                .map(|(_, title)| *title)
                .ok_or_else(|| {
                    ApiError::bad_request(format!(
                        "metrics: no metric {m:?} (known: {})",
                        metric_names().join(", ")
                    ))
                })
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok((metrics, titles))
}

/// Every threshold some run counts modes at, in order: the fixed ones and each run's own.
fn counted_thresholds(runs: &[RunRow]) -> Vec<f64> {
    let mut thresholds: Vec<f64> = EXTRA_MODE_THRESHOLDS.to_vec();
    thresholds.extend(runs.iter().map(|r| r.config.mode_threshold));
    thresholds.sort_by(f64::total_cmp);
    thresholds.dedup();
    thresholds
}

impl RunLatest {
    /// Where a run stands: its last step's median reward and modes at `threshold`.
    fn of(run: &RunRow, group: usize, rows: &[MetricsRow], threshold: f64) -> RunLatest {
        let last = rows.last();
        RunLatest {
            run: run.id,
            group,
            step: last.map_or(0, |m| m.step),
            reward_median: last.map(|m| m.reward_median),
            modes: last.and_then(|m| ModesAt::of(run, threshold)?.count(m)),
        }
    }
}

/// The runs as a study report sees them: grouped by method, with their metrics and summaries.
pub(super) async fn report_of(s: &AppState, runs: &[RunRow]) -> Result<Report, ApiError> {
    let mut data = Vec::new();
    let mut record = Vec::new();
    for (group, members) in groups_of(s, runs).await? {
        for run in members {
            // A study's runs keep their names there (unique in the study); others go by id.
            let name = match (&run.study_id, &run.name) {
                (Some(_), Some(name)) => name.clone(),
                (_, Some(name)) => format!("#{} {name}", run.id),
                (_, None) => format!("#{}", run.id),
            };
            let study_run = StudyRun {
                name,
                group: group.clone(),
                status: study_status(run.status),
                step: run.step as usize,
                steps: run.steps as usize,
            };
            record.push(study_run.clone());
            // The report aggregates the runs that have a step.
            let metrics = s.cache.metrics(&s.store, run.id).await?;
            if metrics.is_empty() {
                continue;
            }
            data.push(RunData {
                run: study_run,
                config: run.config.clone(),
                metrics: metrics.as_ref().clone(),
                summary: s.cache.summary(&s.store, run).await?,
            });
        }
    }
    Ok(Report {
        record: StudyRecord {
            name: "service".into(),
            kind: Default::default(),
            invocations: Vec::new(),
            runs: record,
        },
        runs: data,
    })
}

/// The final numbers per group, as `fragflow report`'s table has them (each column with every
/// seed's value): modes, final median reward, top-10 and top-100 means, fragments, unique molecules,
/// time and throughput.
#[utoipa::path(get, path = "/api/compare/finals", tag = "compare", params(RunsQuery),
    responses(
        (status = 200, body = Vec<GroupFinals>, description = "Per group, runs with at least one step"),
        (status = 400, body = ErrorBody, description = "Unknown parameter or a bad run list"),
        (status = 404, body = ErrorBody, description = "A named run does not exist")))]
pub async fn finals(
    State(s): State<AppState>,
    ApiQuery(q): ApiQuery<RunsQuery>,
) -> Result<Json<Vec<GroupFinals>>, ApiError> {
    let runs = selected_runs(&s, q.runs.as_deref()).await?;
    Ok(Json(report_of(&s, &runs).await?.group_finals()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(id: i64, algo: crate::train::Algo, study: Option<(i64, &str)>) -> RunRow {
        RunRow {
            id,
            name: None,
            tags: Vec::new(),
            config: crate::train::TrainConfig {
                algo,
                seed: id as u64,
                ..Default::default()
            },
            status: crate::storage::RunStatus::Finished,
            step: 1,
            steps: 1,
            dir: String::new(),
            error: None,
            created_at: String::new(),
            updated_at: String::new(),
            study_id: study.map(|(s, _)| s),
            study_group: study.map(|(_, g)| g.to_owned()),
            method: String::new(),
            objective: String::new(),
            worker: None,
        }
    }

    #[test]
    fn studies_keep_their_groups_and_two_of_one_name_are_told_apart() {
        use crate::train::Algo::{Pcl, Tb};
        let runs = [
            row(1, Tb, None),
            row(2, Tb, None),
            row(3, Tb, Some((1, "tb"))),
            row(4, Pcl, Some((1, "pcl-a"))),
            row(5, Tb, Some((1, "tb"))),
            row(6, Pcl, None),
        ];
        let groups = |studies: &[(i64, String)]| -> Vec<(String, Vec<i64>)> {
            grouped(&runs, studies)
                .into_iter()
                .map(|(name, members)| (name, members.iter().map(|r| r.id).collect()))
                .collect()
        };
        let expected = [
            ("tb", vec![1, 2]),
            ("tb (paper)", vec![3, 5]),
            ("pcl-a", vec![4]),
            ("pcl α=0.01", vec![6]),
        ];
        let found = groups(&[(1, "paper".into())]);
        assert_eq!(found.len(), expected.len());
        for ((name, ids), (want, want_ids)) in found.iter().zip(&expected) {
            assert_eq!((name.as_str(), ids), (*want, want_ids));
        }
        // Two studies of one name: the id tells them apart.
        let found = groups(&[(1, "paper".into()), (2, "paper".into())]);
        assert_eq!(found[1].0, "tb (paper #1)");
    }

    #[test]
    fn thinning_keeps_the_last_point_and_at_most_the_asked_number() {
        assert_eq!(thinned(0, 10), Vec::<usize>::new());
        assert_eq!(thinned(5, 10), vec![0, 1, 2, 3, 4]);
        let idx = thinned(1500, 400);
        assert!(idx.len() <= 401, "{}", idx.len());
        assert_eq!(idx[0], 0);
        assert_eq!(*idx.last().unwrap(), 1499);
    }
}
