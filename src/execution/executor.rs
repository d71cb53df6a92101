//! Training runs and jobs on dedicated threads (libtorch and RDKit are blocking and not `Send`
//! across awaits). Runs take one of K run slots and jobs one of J job slots (the rest wait in order
//! of arrival, `slots`), so a short score job never queues behind a long training run.
//!
//! A run thread stores each iteration (metrics, molecules, new modes and their events) before
//! announcing it, and checkpoints every `checkpoint_every` steps and when it stops. After a crash the
//! run continues from its last checkpoint: the iterations since are recomputed exactly (sampling is
//! seeded by step, and libtorch's generator is held by one sampler at a time, `train::rng`) and
//! the database ignores what it already holds, so nothing acknowledged is lost or duplicated.

use std::collections::{HashMap, HashSet};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use serde_json::{json, Value};
use tokio::runtime::Handle;
use tokio::sync::broadcast;

use super::slots::{Slots, Ticket};
use super::weights::ProxyWeights;
use crate::reward::{
    map_parallel, prepare_input, score_prepared, InputBounds, Objective, Prepared, Scored, SehProxy,
};
use crate::run_dir::RunDir;
use crate::storage::{
    DatabaseScores, IterationRecord, JobRow, JobSpec, JobStatus, MoleculeRow, RunRow, RunStatus,
    Store,
};
use crate::train::{Driver, DriverError, Generator, Iteration, Outcome, Sink};

/// Why a run thread stops early.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stop {
    /// `POST /stop`: status `stopped`.
    User,
    /// Server shutdown: status `interrupted` (continued at the next start).
    Shutdown,
    /// Its lease ran out and another process took it over: this one stops writing at once.
    LeaseLost,
}

/// A run's stop request: the reason once asked (a run still waiting for a slot then leaves the
/// queue at once).
#[derive(Default)]
struct StopRequest {
    reason: Mutex<Option<Stop>>,
}

impl StopRequest {
    /// A lost lease overrides everything (nothing more is written); a user's stop overrides a
    /// shutdown's (the run ends `stopped`); a shutdown's overrides none.
    fn ask(&self, reason: Stop) {
        let mut current = self.reason.lock().expect("not poisoned");
        let rank = |r: Option<Stop>| match r {
            None => 0,
            Some(Stop::Shutdown) => 1,
            Some(Stop::User) => 2,
            Some(Stop::LeaseLost) => 3,
        };
        if rank(Some(reason)) > rank(*current) {
            *current = Some(reason);
        }
    }

    fn reason(&self) -> Option<Stop> {
        *self.reason.lock().expect("not poisoned")
    }
}

/// The active runs: their stop requests, and those to delete once stopped.
#[derive(Default)]
struct ActiveRuns {
    stops: HashMap<i64, Arc<StopRequest>>,
    to_delete: HashSet<i64>,
}

/// What the executor threads need, shared.
pub struct Executor {
    store: Store,
    handle: Handle,
    run_slots: Arc<Slots>,
    job_slots: Arc<Slots>,
    proxy: Arc<ProxyWeights>,
    /// Where runs and jobs compute.
    device: tch::Device,
    checkpoint_every: usize,
    /// What one input molecule of a score job may cost.
    input: InputBounds,
    /// New events of a run: its id (the SSE streams then read the database).
    events: broadcast::Sender<i64>,
    /// The runs that are queued or running.
    active: Mutex<ActiveRuns>,
    /// Jobs queued or running.
    active_jobs: Mutex<HashSet<i64>>,
    /// Evaluate jobs queued or running: job id -> the run they sample from.
    evaluating: Mutex<HashMap<i64, i64>>,
    threads: Mutex<Vec<JoinHandle<()>>>,
    shutting_down: AtomicBool,
    /// Set where several processes share the database: whose leases this process holds.
    lease: Option<LeaseHolder>,
    /// Jobs whose lease was lost: they stop after their current chunk and write nothing more.
    lost_jobs: Mutex<HashSet<i64>>,
    /// Jobs cancelled here (`POST /api/jobs/{id}/cancel`): they stop before their next item.
    cancelled_jobs: Mutex<HashSet<i64>>,
}

/// A process that executes work leased from a shared database (`fragflow worker`, or `serve` on
/// PostgreSQL).
#[derive(Debug, Clone)]
pub struct LeaseHolder {
    /// The name its leases are under (host, process id and a random part).
    pub owner: String,
    /// Its own data directory's `runs/`: where it finds a run's checkpoints, whatever directory
    /// the process that created the run had.
    pub runs_dir: PathBuf,
}

/// How many runs and jobs execute at once.
#[derive(Debug, Clone, Copy)]
pub struct Capacity {
    pub runs: usize,
    pub jobs: usize,
}

/// How runs and jobs execute: how often a run checkpoints, and what one input molecule of a score
/// job may cost.
#[derive(Debug, Clone, Copy)]
pub struct WorkSettings {
    pub checkpoint_every: usize,
    pub input: InputBounds,
}

impl Executor {
    pub fn new(
        store: Store,
        capacity: Capacity,
        proxy: Arc<ProxyWeights>,
        device: tch::Device,
        work: WorkSettings,
        events: broadcast::Sender<i64>,
        lease: Option<LeaseHolder>,
    ) -> Arc<Self> {
        Arc::new(Executor {
            store,
            handle: Handle::current(),
            run_slots: Slots::new(capacity.runs),
            job_slots: Slots::new(capacity.jobs),
            proxy,
            device,
            checkpoint_every: work.checkpoint_every.max(1),
            input: work.input,
            events,
            active: Mutex::new(ActiveRuns::default()),
            active_jobs: Mutex::new(HashSet::new()),
            evaluating: Mutex::new(HashMap::new()),
            threads: Mutex::new(Vec::new()),
            shutting_down: AtomicBool::new(false),
            lease,
            lost_jobs: Mutex::new(HashSet::new()),
            cancelled_jobs: Mutex::new(HashSet::new()),
        })
    }

    pub fn store(&self) -> &Store {
        &self.store
    }

    /// The ids of the runs queued or running here.
    pub fn active_run_ids(&self) -> Vec<i64> {
        let active = self.active.lock().expect("not poisoned");
        active.stops.keys().copied().collect()
    }

    /// The ids of the jobs queued or running here.
    pub fn active_job_ids(&self) -> Vec<i64> {
        let jobs = self.active_jobs.lock().expect("not poisoned");
        jobs.iter().copied().collect()
    }

    /// Another process took the run over: it stops at once, writing nothing more.
    pub fn lose_run(&self, run: i64) {
        if let Some(request) = self.active.lock().expect("not poisoned").stops.get(&run) {
            request.ask(Stop::LeaseLost);
        }
    }

    /// Another process took the job over: it stops after its current chunk, writing nothing more.
    pub fn lose_job(&self, job: i64) {
        self.lost_jobs.lock().expect("not poisoned").insert(job);
    }

    fn job_lost(&self, job: i64) -> bool {
        self.lost_jobs.lock().expect("not poisoned").contains(&job)
    }

    /// The job was cancelled (its status is stored already): if it executes here, it stops before
    /// its next item, keeping the results it has.
    pub fn cancel_job(&self, job: i64) {
        if self.is_job_active(job) {
            self.cancelled_jobs
                .lock()
                .expect("not poisoned")
                .insert(job);
        }
    }

    fn job_cancelled_here(&self, job: i64) -> bool {
        self.cancelled_jobs
            .lock()
            .expect("not poisoned")
            .contains(&job)
    }

    /// Where this process finds a run's directory: the one stored, or under its own data
    /// directory when it leases work from a shared database.
    fn run_dir(&self, run: &RunRow) -> String {
        match &self.lease {
            Some(lease) => lease
                .runs_dir
                .join(run.id.to_string())
                .display()
                .to_string(),
            None => run.dir.clone(),
        }
    }

    pub fn is_active(&self, run: i64) -> bool {
        self.active
            .lock()
            .expect("not poisoned")
            .stops
            .contains_key(&run)
    }

    /// Runs queued or running.
    pub fn active_runs(&self) -> usize {
        self.active.lock().expect("not poisoned").stops.len()
    }

    pub fn is_job_active(&self, job: i64) -> bool {
        self.active_jobs
            .lock()
            .expect("not poisoned")
            .contains(&job)
    }

    /// Whether an evaluate job queued or running samples from `run`.
    pub fn evaluating(&self, run: i64) -> bool {
        self.evaluating
            .lock()
            .expect("not poisoned")
            .values()
            .any(|&r| r == run)
    }

    /// Starts (or continues from its checkpoint) a run on its own thread, unless it is active
    /// already.
    pub fn launch(self: &Arc<Self>, run: RunRow) {
        let stop = Arc::new(StopRequest::default());
        {
            let mut active = self.active.lock().expect("not poisoned");
            if active.stops.contains_key(&run.id) {
                return;
            }
            active.stops.insert(run.id, stop.clone());
        }
        let ticket = self.run_slots.ticket();
        let me = self.clone();
        let thread = std::thread::spawn(move || {
            let (id, dir) = (run.id, me.run_dir(&run));
            // A panic is a failed run, not a run left `running` with no thread.
            let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                me.run_thread(run, ticket, &stop)
            }))
            .unwrap_or_else(|_| Err(anyhow::anyhow!("the run's thread panicked (see the log)")));
            let (status, error) = match outcome {
                // Whatever the driver made of it (the sink refuses to write once it is lost).
                _ if stop.reason() == Some(Stop::LeaseLost) => (None, None),
                Ok(None) => (Some(RunStatus::Finished), None),
                Ok(Some(Stop::User)) => (Some(RunStatus::Stopped), None),
                Ok(Some(Stop::Shutdown)) => (Some(RunStatus::Interrupted), None),
                Ok(Some(Stop::LeaseLost)) => (None, None),
                Err(e) => (Some(RunStatus::Failed), Some(format!("{e:#}"))),
            };
            if let Some(status) = status {
                if let Err(e) =
                    me.handle
                        .block_on(me.store.set_run_status(id, status, error.as_deref()))
                {
                    tracing::error!("run {id}: could not store its final status: {e}");
                }
                if let Some(lease) = &me.lease {
                    if let Err(e) = me.handle.block_on(me.store.release_run(id, &lease.owner)) {
                        tracing::error!("run {id}: could not give its lease back: {e}");
                    }
                }
            } else {
                tracing::warn!("run {id}: its lease ran out and another process took it over");
            }
            // Inactive only once its status is stored: whoever waits for it sees the run at rest.
            let delete = {
                let mut active = me.active.lock().expect("not poisoned");
                active.stops.remove(&id);
                active.to_delete.remove(&id)
            };
            if delete {
                if let Err(e) = me.handle.block_on(delete_run(&me.store, id, &dir)) {
                    tracing::error!("run {id}: deleting it: {e:#}");
                }
            }
            let _ = me.events.send(id);
        });
        self.threads.lock().expect("not poisoned").push(thread);
    }

    /// Asks a queued or running run to stop after its current iteration; false if it is not active.
    pub fn stop(&self, run: i64) -> bool {
        match self.active.lock().expect("not poisoned").stops.get(&run) {
            Some(request) => {
                request.ask(Stop::User);
                true
            }
            None => false,
        }
    }

    /// If the run is active: asks it to stop and to be deleted when its thread ends (true). If it
    /// is not, nothing (false): the caller deletes it. The run must be marked `deleting` in the
    /// database first, so that a crash in between still deletes it at the next start.
    pub fn delete_when_stopped(&self, run: i64) -> bool {
        let mut active = self.active.lock().expect("not poisoned");
        match active.stops.get(&run) {
            Some(request) => {
                request.ask(Stop::User);
                active.to_delete.insert(run);
                true
            }
            None => false,
        }
    }

    /// The database's score cache, shared by every run and job of the service and its workers.
    fn score_store(&self) -> Arc<DatabaseScores> {
        DatabaseScores::new(self.store.clone(), self.handle.clone())
    }

    fn run_thread(
        &self,
        run: RunRow,
        ticket: Ticket,
        stop: &StopRequest,
    ) -> anyhow::Result<Option<Stop>> {
        // A slot in order of arrival, unless a stop comes first.
        let Some(_slot) = self.run_slots.wait(ticket, || stop.reason().is_some()) else {
            return Ok(stop.reason());
        };
        if let Some(reason) = stop.reason() {
            return Ok(Some(reason));
        }
        let proxy_path = self.proxy.path()?;
        self.handle
            .block_on(self.store.set_run_status(run.id, RunStatus::Running, None))?;
        let _ = self.events.send(run.id);
        let mut config = run.config.clone();
        // The run's `steps` column is what resume raises (and keeps `config.steps` equal to).
        config.steps = run.steps as usize;
        let proxy = SehProxy::load(&proxy_path, self.device)?;
        let mut sink = StoreSink {
            executor: self,
            run: run.id,
            stop,
        };
        let dir = RunDir::new(self.run_dir(&run));
        let mut driver = Driver::open(
            config,
            proxy,
            self.device,
            dir,
            self.checkpoint_every,
            &mut sink,
        )?;
        driver.set_score_store(self.score_store());
        // A lost lease is not a stop: the driver would checkpoint, over the new holder's files.
        let asked = || matches!(stop.reason(), Some(Stop::User | Stop::Shutdown));
        let outcome = driver.run(&mut sink, &asked, &mut |_| {})?;
        Ok(match outcome {
            Outcome::Finished => None,
            Outcome::Stopped => stop.reason(),
        })
    }

    /// Starts a job on its own thread (continuing after the results it already has).
    pub fn launch_job(self: &Arc<Self>, job: JobRow) {
        if !self
            .active_jobs
            .lock()
            .expect("not poisoned")
            .insert(job.id)
        {
            return;
        }
        let ticket = self.job_slots.ticket();
        if let JobSpec::Evaluate { run, .. } = job.input {
            self.evaluating
                .lock()
                .expect("not poisoned")
                .insert(job.id, run);
        }
        let me = self.clone();
        let thread = std::thread::spawn(move || {
            let id = job.id;
            let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                me.job_thread(&job, ticket)
            }))
            .unwrap_or_else(|_| Err(anyhow::anyhow!("the job's thread panicked (see the log)")));
            let (status, error) = match result {
                Ok(()) => (JobStatus::Finished, None),
                Err(e) => (JobStatus::Failed, Some(format!("{e:#}"))),
            };
            // A job stopped by a shutdown stays unfinished and continues at the next start (here
            // or, leased, on another worker); one whose lease was lost belongs to another.
            let lost = me.job_lost(id);
            let interrupted =
                me.shutting_down.load(Ordering::SeqCst) && status == JobStatus::Failed;
            if !interrupted && !lost {
                if let Err(e) =
                    me.handle
                        .block_on(me.store.set_job_status(id, status, error.as_deref()))
                {
                    tracing::error!("job {id}: could not store its status: {e}");
                }
            }
            if let (Some(lease), false) = (&me.lease, lost) {
                if let Err(e) = me.handle.block_on(me.store.release_job(id, &lease.owner)) {
                    tracing::error!("job {id}: could not give its lease back: {e}");
                }
            }
            me.lost_jobs.lock().expect("not poisoned").remove(&id);
            me.cancelled_jobs.lock().expect("not poisoned").remove(&id);
            me.evaluating.lock().expect("not poisoned").remove(&id);
            me.active_jobs.lock().expect("not poisoned").remove(&id);
        });
        self.threads.lock().expect("not poisoned").push(thread);
    }

    /// Whether the job was cancelled: here (checked before every item), or in the database by
    /// another process (checked before every chunk, on the fleet).
    fn job_cancelled(&self, job: i64) -> anyhow::Result<bool> {
        if self.job_cancelled_here(job) {
            return Ok(true);
        }
        let stored = self.handle.block_on(self.store.job(job))?;
        Ok(stored.is_none_or(|j| j.status == JobStatus::Cancelled))
    }

    fn job_thread(&self, job: &JobRow, ticket: Ticket) -> anyhow::Result<()> {
        let shutting_down = || self.shutting_down.load(Ordering::SeqCst) || self.job_lost(job.id);
        let cancelled_here = || self.job_cancelled_here(job.id);
        let Some(_slot) = self
            .job_slots
            .wait(ticket, || shutting_down() || cancelled_here())
        else {
            anyhow::ensure!(cancelled_here(), "shutting down");
            return Ok(());
        };
        if self.job_cancelled(job.id)? {
            return Ok(());
        }
        let proxy_path = self.proxy.path()?;
        self.handle
            .block_on(self.store.set_job_status(job.id, JobStatus::Running, None))?;
        let proxy = SehProxy::load(&proxy_path, self.device)?;
        let mut done = self.handle.block_on(self.store.job_done(job.id))? as usize;
        let total = job.total as usize;
        const CHUNK: usize = 64;
        match &job.input {
            JobSpec::Score { smiles, objective } => {
                let objective = match objective {
                    Some(config) => Objective::new(config.clone(), Some(proxy))?,
                    None => Objective::seh(proxy),
                };
                objective.set_score_store(self.score_store());
                let preparer = objective.preparer();
                while done < total {
                    anyhow::ensure!(!shutting_down(), "shutting down");
                    if self.job_cancelled(job.id)? {
                        return Ok(());
                    }
                    let end = (done + CHUNK).min(total);
                    // Each item first asks whether the job was cancelled meanwhile; the chunk then
                    // keeps the items prepared before that, in order.
                    let prepared: Vec<Option<Prepared>> = map_parallel(&smiles[done..end], |s| {
                        (!cancelled_here()).then(|| prepare_input(&preparer, s, &self.input))
                    });
                    let ready = prepared.iter().take_while(|p| p.is_some()).count();
                    let end = done + ready;
                    let (scored, _) = score_prepared(
                        &objective,
                        prepared.into_iter().flatten().take(ready).collect(),
                        CHUNK,
                    )?;
                    let results: Vec<(i64, Value)> = scored
                        .into_iter()
                        .enumerate()
                        .map(|(k, r)| {
                            let i = done + k;
                            let value = match r {
                                Ok(Scored {
                                    smiles: canonical,
                                    failure: Some(why),
                                    ..
                                }) => json!({"input": smiles[i], "smiles": canonical, "error": why}),
                                Ok(s) => {
                                    let mut value = json!({"input": smiles[i], "smiles": s.smiles, "proxy_raw": s.proxy_raw, "reward": s.reward});
                                    if let Some(components) = s.components_json() {
                                        value["components"] = components;
                                    }
                                    value
                                }
                                Err(e) => json!({"input": smiles[i], "error": e}),
                            };
                            (i as i64, value)
                        })
                        .collect();
                    self.handle
                        .block_on(self.store.insert_job_results(job.id, &results))?;
                    done = end;
                    if cancelled_here() {
                        return Ok(());
                    }
                }
            }
            JobSpec::Evaluate { run, .. } => {
                let run = self
                    .handle
                    .block_on(self.store.run(*run))?
                    .ok_or_else(|| anyhow::anyhow!("run {run} was deleted"))?;
                let generator = Generator::from_checkpoint(
                    &RunDir::new(self.run_dir(&run)),
                    self.device,
                    None,
                )?;
                // The molecules are scored as the run trained: under its objective.
                let objective = generator.objective(proxy)?;
                objective.set_score_store(self.score_store());
                while done < total {
                    anyhow::ensure!(!shutting_down(), "shutting down");
                    if self.job_cancelled(job.id)? {
                        return Ok(());
                    }
                    let n = CHUNK.min(total - done);
                    // Each chunk's seed is its position, so a resumed job draws what it would have.
                    let samples = generator.generate(n, done as i64, &objective)?;
                    let results: Vec<(i64, Value)> = samples
                        .iter()
                        .enumerate()
                        .map(|(k, s)| {
                            (
                                (done + k) as i64,
                                serde_json::to_value(s).unwrap_or(Value::Null),
                            )
                        })
                        .collect();
                    self.handle
                        .block_on(self.store.insert_job_results(job.id, &results))?;
                    done += n;
                }
            }
        }
        Ok(())
    }

    /// Graceful shutdown: every run checkpoints and is marked `interrupted`; jobs stop after their
    /// current chunk (their results so far are stored); waits for all threads.
    pub fn shutdown(&self) {
        self.shutting_down.store(true, Ordering::SeqCst);
        for request in self.active.lock().expect("not poisoned").stops.values() {
            request.ask(Stop::Shutdown);
        }
        let threads: Vec<JoinHandle<()>> =
            std::mem::take(&mut *self.threads.lock().expect("not poisoned"));
        for t in threads {
            let _ = t.join();
        }
    }
}

/// Deletes a run's rows (one transaction), then its directory.
pub async fn delete_run(store: &Store, id: i64, dir: &str) -> anyhow::Result<()> {
    store.delete_run(id).await?;
    let dir = PathBuf::from(dir);
    let removed = tokio::task::spawn_blocking(move || match std::fs::remove_dir_all(&dir) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
        _ => Ok(()),
    })
    .await?;
    Ok(removed?)
}

/// A run's iterations into the database (one transaction each), then announced to its streams.
struct StoreSink<'a> {
    executor: &'a Executor,
    run: i64,
    stop: &'a StopRequest,
}

impl Sink for StoreSink<'_> {
    /// The database keeps what it holds: the iterations redone after the checkpoint are identical
    /// and inserted nothing twice (its unique keys).
    fn rewind(&mut self, step: usize) -> Result<Vec<(String, f64)>, DriverError> {
        let e = self.executor;
        e.handle
            .block_on(e.store.molecules_up_to(self.run, step as i64))
            .map_err(|err| DriverError::Sink(err.to_string()))
    }

    fn record(&mut self, it: &Iteration) -> Result<(), DriverError> {
        let failed = |e: &dyn std::fmt::Display| DriverError::Sink(e.to_string());
        if self.stop.reason() == Some(Stop::LeaseLost) {
            return Err(failed(&"the run's lease was lost to another process"));
        }
        let record = IterationRecord {
            step: it.metrics.step as i64,
            metrics: serde_json::to_value(&it.metrics).map_err(|e| failed(&e))?,
            molecules: it
                .samples
                .iter()
                .enumerate()
                .map(|(seq, s)| MoleculeRow {
                    step: s.step as i64,
                    seq: seq as i64,
                    smiles: s.smiles.clone(),
                    reward: s.reward,
                    proxy_raw: s.proxy_raw.is_finite().then_some(s.proxy_raw),
                    num_frags: s.num_frags as i64,
                    tree: serde_json::to_value(&s.tree).unwrap_or(Value::Null),
                    components: s
                        .components
                        .as_ref()
                        .and_then(|c| serde_json::to_value(c).ok()),
                })
                .collect(),
            modes: it.new_modes.clone(),
        };
        let e = self.executor;
        e.handle
            .block_on(e.store.insert_iteration(self.run, &record))
            .map_err(|err| failed(&err))?;
        let _ = e.events.send(self.run);
        Ok(())
    }
}
