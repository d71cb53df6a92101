//! `fragflow study`: the runs of a study file as separate `fragflow train` processes (`fragflow
//! control train` for a control study), J at a time.
//!
//! Re-running the same command continues: finished runs are skipped, stopped ones resume from their
//! checkpoints. A stopped study (Ctrl-C, SIGTERM, or its process killed: the children get SIGTERM
//! from the kernel when it dies) lets each child finish its iteration and checkpoint it, so no
//! finished iteration is redone.
//!
//! Elsewhere: `--submit URL` queues the runs in a service for its workers (study_submit.rs);
//! `--slurm` writes (and submits) a Slurm array whose task K runs `--task K`, this command for one
//! run of the study (study_slurm.rs).

use std::collections::VecDeque;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use fragflow::control::ControlConfig;
use fragflow::device::DeviceChoice;
use fragflow::run_dir::{RunConfig, RunDir, RunKind};
use fragflow::study::{
    kind_of, ControlStudy, Invocation, MoleculeStudy, PlannedRun, RunStatus, StudyRecord, StudyRun,
};
use fragflow::train::TrainConfig;

use super::lock::lock_file;
use super::proxy::ProxyArgs;
use super::stop::StopFlag;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The study file (see studies/*.toml).
    #[arg(long)]
    config: PathBuf,
    /// Runs at a time (default: one per core, each with one intra-op thread).
    #[arg(long)]
    jobs: Option<usize>,
    /// The study directory (default runs/studies/<name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Queue the runs in the service at this URL (`fragflow serve`; its workers execute them),
    /// follow them, then bring their data and report into --out.
    #[arg(long, value_name = "URL", conflicts_with_all = ["jobs", "slurm", "task"])]
    submit: Option<String>,
    /// The service's bearer token, for --submit.
    #[arg(long, env = "FRAGFLOW_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// Run the study as a Slurm job array (one task per run, requeued when preempted): writes
    /// <out>/study.sbatch and submits it with sbatch.
    #[arg(long, conflicts_with_all = ["task"])]
    slurm: bool,
    /// With --slurm: print the script (and write it) without submitting it.
    #[arg(long, requires = "slurm")]
    dry_run: bool,
    /// Run only the study's run number K (from 0), as a --slurm array task does.
    #[arg(long, value_name = "K")]
    task: Option<usize>,
    #[command(flatten)]
    proxy: ProxyArgs,
}

/// A run to start: fresh, or resumed from its checkpoint.
#[derive(Clone, Copy)]
struct Job {
    index: usize,
    resume: bool,
}

struct Running {
    index: usize,
    child: Child,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let started = Instant::now();
    let text = std::fs::read_to_string(&args.config)
        .with_context(|| format!("reading {}", args.config.display()))?;
    let study = Plan::parse(&text).with_context(|| format!("in {}", args.config.display()))?;
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs/studies").join(study.name()));
    if let Some(url) = &args.submit {
        anyhow::ensure!(
            study.kind() == RunKind::Molecule,
            "the service runs molecule studies; run a control study here or with --slurm"
        );
        return super::study_submit::submit(url, args.token.clone(), &text, &out);
    }
    if let Some(task) = args.task {
        anyhow::ensure!(
            task < study.len(),
            "--task {task}: the study has runs 0 to {}",
            study.len() - 1
        );
    }
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let _lock = lock_study(&out, args.task)?;
    // Resolve (and if need be download) the proxy once, not in every child; control runs have
    // none.
    args.proxy.device()?;
    let weights = match study.kind() {
        RunKind::Molecule => Some(args.proxy.weights()?),
        RunKind::Control => None,
    };
    let (mut record, mut queue) = plan_record(&study, &out, args.task)?;
    if args.slurm {
        return super::study_slurm::submit(
            &record,
            &args.config,
            &out,
            weights.as_deref(),
            args.proxy.device,
            args.jobs,
            args.dry_run,
        );
    }
    persist(&record, &out, args.task)?;
    let what = match args.task {
        Some(task) => format!("run {task} only"),
        None => format!("{jobs} at a time"),
    };
    eprintln!(
        "study {}: {} runs ({} finished), {what}, in {}",
        study.name(),
        record.runs.len(),
        finished(&record),
        out.display()
    );
    let supervisor = Supervisor {
        study: &study,
        out: &out,
        task: args.task,
        weights: weights.as_deref(),
        device: args.proxy.device,
        jobs,
        started,
    };
    let stop = StopFlag::install()?;
    supervisor.train(&mut record, &mut queue, &stop)?;
    supervisor.conclude(&record, stop.is_set())
}

/// Two study processes on one directory would train the same runs twice, so a study holds
/// study.lock; the tasks of a Slurm array each train their own run (`fragflow train` locks its run
/// directory) and take none.
fn lock_study(out: &Path, task: Option<usize>) -> anyhow::Result<Option<std::fs::File>> {
    match task {
        None => Ok(Some(lock_file(&out.join("study.lock"), || {
            format!(
                "another fragflow study is running in {}; wait for it or stop it first",
                out.display()
            )
        })?)),
        Some(_) => Ok(None),
    }
}

/// The study's record (study.json as found, this invocation added, every run's state read from its
/// directory) and the queue of runs this process is to train.
fn plan_record(
    study: &Plan,
    out: &Path,
    task: Option<usize>,
) -> anyhow::Result<(StudyRecord, VecDeque<Job>)> {
    let record = StudyRecord::read(out)
        .with_context(|| format!("reading {}", out.join(StudyRecord::FILE).display()))?;
    if let Some(r) = &record {
        if r.name != study.name() {
            bail!(
                "{} holds study {:?}, not {:?}; choose another --out",
                out.display(),
                r.name,
                study.name()
            );
        }
    }
    let mut queue = VecDeque::new();
    let mut runs = Vec::new();
    for index in 0..study.len() {
        let mut run = study.run(index);
        let (status, step) = study.existing_state(index, out)?;
        if status != RunStatus::Finished && task.is_none_or(|t| t == index) {
            queue.push_back(Job {
                index,
                resume: step > 0,
            });
        }
        run.status = status;
        run.step = step;
        runs.push(run);
    }
    let mut record = record.unwrap_or_else(|| StudyRecord {
        name: study.name().to_owned(),
        kind: study.kind(),
        invocations: Vec::new(),
        runs: Vec::new(),
    });
    record.invocations.push(Invocation {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        commit: env!("FRAGFLOW_BUILD_COMMIT").into(),
        machine: super::machine::describe(),
        elapsed_s: 0.0,
        started_unix_ms: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .ok()
            .map(|d| d.as_millis() as u64),
        task,
    });
    record.runs = runs;
    Ok((record, queue))
}

fn finished(record: &StudyRecord) -> usize {
    record
        .runs
        .iter()
        .filter(|r| r.status == RunStatus::Finished)
        .count()
}

/// One progress bar per run, under one MultiProgress.
fn progress_bars(
    multi: &indicatif::MultiProgress,
    record: &StudyRecord,
) -> Vec<indicatif::ProgressBar> {
    record
        .runs
        .iter()
        .map(|run| {
            let bar = multi.add(indicatif::ProgressBar::new(run.steps as u64));
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{prefix:40} [{bar:30}] {pos:>5}/{len} {msg}",
                )
                .expect("the progress template is valid")
                .progress_chars("=> "),
            );
            bar.set_prefix(run.name.clone());
            bar.set_position(run.step as u64);
            bar.set_message(format!("{:?}", run.status).to_lowercase());
            bar
        })
        .collect()
}

/// What the study process needs to start, follow and stop its runs.
struct Supervisor<'a> {
    study: &'a Plan,
    out: &'a Path,
    task: Option<usize>,
    weights: Option<&'a Path>,
    device: DeviceChoice,
    jobs: usize,
    started: Instant,
}

impl Supervisor<'_> {
    /// Runs the queue `jobs` at a time until it is empty or a stop is asked, following each run's
    /// progress; study.json is on disk at each status change and every 10 s.
    fn train(
        &self,
        record: &mut StudyRecord,
        queue: &mut VecDeque<Job>,
        stop: &StopFlag,
    ) -> anyhow::Result<()> {
        let multi = indicatif::MultiProgress::new();
        let bars = progress_bars(&multi, record);
        let say = |line: String| {
            if multi.is_hidden() {
                eprintln!("{line}");
            } else {
                multi.suspend(|| eprintln!("{line}"));
            }
        };
        let mut running: Vec<Running> = Vec::new();
        let mut last_write = Instant::now();
        // Under Slurm (a --slurm array task) the scheduler signals every process of the task, the
        // run's own included: one more SIGTERM from here would make it exit without its checkpoint.
        let mut forwarded = std::env::var_os("SLURM_JOB_ID").is_some();
        loop {
            if stop.is_set() && !forwarded {
                // The children are in their own process groups (a Ctrl-C or a group-wide signal
                // reaches only the study), so each gets exactly one SIGTERM, from here: a second
                // one would make it exit at once, without its checkpoint.
                for r in &running {
                    // SAFETY: kill has no memory effects; the pid is our own, not yet reaped child.
                    unsafe { libc::kill(r.child.id() as libc::pid_t, libc::SIGTERM) };
                }
                forwarded = true;
            }
            let mut changed = false;
            while running.len() < self.jobs && !stop.is_set() {
                let Some(job) = queue.pop_front() else { break };
                let bar = &bars[job.index];
                running.push(self.start(job, record, bar, &say)?);
                changed = true;
            }
            let mut still = Vec::new();
            for mut r in running.drain(..) {
                let bar = &bars[r.index];
                if self.poll(&mut r, record, bar, stop, &say)? {
                    changed = true;
                } else {
                    still.push(r);
                }
            }
            running = still;
            let done = running.is_empty() && (queue.is_empty() || stop.is_set());
            // A status change is on disk at once; step counts every 10 s.
            if done || changed || last_write.elapsed() > Duration::from_secs(10) {
                if let Some(now) = record.invocations.last_mut() {
                    now.elapsed_s = self.started.elapsed().as_secs_f64();
                }
                persist(record, self.out, self.task)?;
                last_write = Instant::now();
            }
            if done {
                break;
            }
            std::thread::sleep(Duration::from_millis(500));
        }
        for bar in &bars {
            bar.abandon();
        }
        Ok(())
    }

    /// Starts one run's process (fresh, or resumed from its checkpoint).
    fn start(
        &self,
        job: Job,
        record: &mut StudyRecord,
        bar: &indicatif::ProgressBar,
        say: &dyn Fn(String),
    ) -> anyhow::Result<Running> {
        let name = &record.runs[job.index].name;
        let child = self
            .study
            .spawn(job.index, self.out, job.resume, self.weights, self.device)?;
        say(format!(
            "{} {} (log: {})",
            if job.resume { "resuming" } else { "starting" },
            name,
            self.out.join(name).join("train.log").display()
        ));
        record.runs[job.index].status = RunStatus::Running;
        bar.set_message("running");
        Ok(Running {
            index: job.index,
            child,
        })
    }

    /// Reads a running run's progress; whether its process has ended (its status then set).
    fn poll(
        &self,
        r: &mut Running,
        record: &mut StudyRecord,
        bar: &indicatif::ProgressBar,
        stop: &StopFlag,
        say: &dyn Fn(String),
    ) -> anyhow::Result<bool> {
        let run = &mut record.runs[r.index];
        if let Some(last) = last_metrics(&self.out.join(&run.name)) {
            run.step = last["step"].as_u64().map_or(run.step, |s| s as usize);
            bar.set_message(self.study.progress(&last));
        }
        bar.set_position(run.step as u64);
        let Some(exit) = r
            .child
            .try_wait()
            .context("waiting for a training process")?
        else {
            return Ok(false);
        };
        run.status = if exit.success() {
            RunStatus::Finished
        } else if stop.is_set() {
            RunStatus::Interrupted
        } else {
            RunStatus::Failed
        };
        bar.set_message(format!("{:?}", run.status).to_lowercase());
        if run.status == RunStatus::Failed {
            say(format!(
                "{} failed ({exit}); see {}",
                run.name,
                self.out.join(&run.name).join("train.log").display()
            ));
        }
        Ok(true)
    }

    /// How the study ended, said plainly: an error where it stopped or a run failed.
    fn conclude(&self, record: &StudyRecord, stopped: bool) -> anyhow::Result<()> {
        let failed: Vec<&str> = record
            .runs
            .iter()
            .filter(|r| r.status == RunStatus::Failed)
            .map(|r| r.name.as_str())
            .collect();
        // With --task K only run K is this process's to finish.
        let unfinished = record
            .runs
            .iter()
            .enumerate()
            .any(|(i, r)| self.task.is_none_or(|t| t == i) && r.status != RunStatus::Finished);
        if stopped && unfinished {
            bail!(
                "study stopped; every run saved a checkpoint; run the same command again to continue"
            );
        }
        if !failed.is_empty() {
            bail!(
                "runs failed: {}; their train.log says why",
                failed.join(", ")
            );
        }
        match self.task {
            Some(task) => {
                // Other tasks may have finished meanwhile: count what study.json says now.
                let on_disk = StudyRecord::read(self.out).context("reading study.json")?;
                let now = on_disk.as_ref().unwrap_or(record);
                eprintln!(
                    "run {task} ({}) of study {} finished; {} of its {} runs are done",
                    record.runs[task].name,
                    self.study.name(),
                    finished(now),
                    now.runs.len()
                )
            }
            None => eprintln!(
                "study {} finished; write its report with: fragflow report {}",
                self.study.name(),
                self.out.display()
            ),
        }
        Ok(())
    }
}

/// Writes study.json: the whole record, or for `--task K` only run K's entry and this invocation,
/// merged under a lock into what the array's other tasks wrote.
fn persist(record: &StudyRecord, out: &Path, task: Option<usize>) -> anyhow::Result<()> {
    let Some(task) = task else {
        return record.write(out).context("writing study.json");
    };
    let lock = std::fs::File::create(out.join("study.json.lock"))
        .with_context(|| format!("creating {}", out.join("study.json.lock").display()))?;
    lock.lock().context("locking study.json")?;
    let mut on_disk = StudyRecord::read(out)
        .context("reading study.json")?
        .unwrap_or_else(|| record.clone());
    if on_disk.runs.len() != record.runs.len() {
        on_disk.runs = record.runs.clone();
    }
    on_disk.runs[task] = record.runs[task].clone();
    if let Some(now) = record.invocations.last() {
        on_disk.record_invocation(now);
    }
    on_disk.write(out).context("writing study.json")
}

/// A study's runs, by kind: each kind has its own training command and run directory.
enum Plan {
    Molecule(MoleculeStudy),
    Control(ControlStudy),
}

impl Plan {
    fn parse(text: &str) -> anyhow::Result<Plan> {
        Ok(match kind_of(text)? {
            RunKind::Molecule => Plan::Molecule(MoleculeStudy::from_toml(text)?),
            RunKind::Control => Plan::Control(ControlStudy::from_toml(text)?),
        })
    }

    fn name(&self) -> &str {
        match self {
            Plan::Molecule(study) => &study.name,
            Plan::Control(study) => &study.name,
        }
    }

    fn kind(&self) -> RunKind {
        match self {
            Plan::Molecule(_) => RunKind::Molecule,
            Plan::Control(_) => RunKind::Control,
        }
    }

    fn len(&self) -> usize {
        match self {
            Plan::Molecule(study) => study.runs.len(),
            Plan::Control(study) => study.runs.len(),
        }
    }

    /// Run `index` as study.json records it before anything is known of its directory.
    fn run(&self, index: usize) -> StudyRun {
        fn pending<C: RunConfig>(planned: &PlannedRun<C>) -> StudyRun {
            StudyRun {
                name: planned.name.clone(),
                group: planned.group.clone(),
                status: RunStatus::Pending,
                step: 0,
                steps: planned.config.steps(),
            }
        }
        match self {
            Plan::Molecule(study) => pending(&study.runs[index]),
            Plan::Control(study) => pending(&study.runs[index]),
        }
    }

    /// Where run `index`'s directory in `out` stands: its status and last checkpointed step.
    /// Refuses a directory made with another configuration, which the study would otherwise
    /// silently mix in.
    fn existing_state(&self, index: usize, out: &Path) -> anyhow::Result<(RunStatus, usize)> {
        let (dir, saved, steps) = match self {
            Plan::Molecule(study) => {
                let planned = &study.runs[index];
                let dir = out.join(&planned.name);
                let run = RunDir::new(&dir);
                let saved = match run.checkpoint_step() {
                    Some(step) => Some(
                        run.read_config::<TrainConfig>()?
                            .continues_as(&planned.config)
                            .then_some(step),
                    ),
                    None => None,
                };
                (dir, saved, planned.config.steps)
            }
            Plan::Control(study) => {
                let planned = &study.runs[index];
                let dir = out.join(&planned.name);
                let saved = fragflow::control::saved_state(&dir)?
                    .map(|(config, step)| config.continues_as(&planned.config).then_some(step));
                (dir, saved, planned.config.steps)
            }
        };
        match saved {
            None | Some(Some(0)) => Ok((RunStatus::Pending, 0)),
            Some(None) => bail!(
                "{} was trained with another configuration than the study now asks for; \
                 move it away or use another --out",
                dir.display()
            ),
            Some(Some(step)) if step >= steps => Ok((RunStatus::Finished, step)),
            Some(Some(step)) => Ok((RunStatus::Interrupted, step)),
        }
    }

    /// Starts run `index`'s training process, its stderr appended to the run's train.log.
    fn spawn(
        &self,
        index: usize,
        out: &Path,
        resume: bool,
        weights: Option<&Path>,
        device: DeviceChoice,
    ) -> anyhow::Result<Child> {
        let exe = std::env::current_exe().context("finding the fragflow binary")?;
        let (name, mut command) = match self {
            Plan::Molecule(study) => {
                let planned = &study.runs[index];
                let weights = weights.context("a molecule study needs the proxy's weights")?;
                let dir = out.join(&planned.name);
                std::fs::create_dir_all(&dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
                let mut command =
                    train_command(exe, &dir, &planned.config, resume, study.checkpoint_every)?;
                command.arg("--proxy").arg(weights);
                (&planned.name, command)
            }
            Plan::Control(study) => {
                let planned = &study.runs[index];
                let dir = out.join(&planned.name);
                std::fs::create_dir_all(&dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
                (&planned.name, control_command(exe, &dir, &planned.config))
            }
        };
        command.args(["--device", &device.to_string()]);
        let dir = out.join(name);
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(dir.join("train.log"))
            .with_context(|| format!("opening {}", dir.join("train.log").display()))?;
        command
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .process_group(0);
        // SAFETY: prctl is async-signal-safe, and the closure touches nothing else of the parent.
        unsafe {
            command.pre_exec(|| {
                // If the study process dies, however it dies, the run gets SIGTERM and checkpoints.
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        command
            .spawn()
            .with_context(|| format!("starting the training process of {name}"))
    }

    /// The progress bar's message from a run's last metrics line.
    fn progress(&self, last: &serde_json::Value) -> String {
        match self {
            Plan::Molecule(_) => format!(
                "median reward {:.3}  modes ≥0.875 {}  ≥0.9375 {}",
                last["reward_median"].as_f64().unwrap_or(0.0),
                last["modes_0875"],
                last["modes"]
            ),
            Plan::Control(_) => format!(
                "test reward {:.1}  temperature {:.3e}",
                last["test_reward"].as_f64().unwrap_or(0.0),
                last["temperature"].as_f64().unwrap_or(0.0)
            ),
        }
    }
}

/// `fragflow train` for a molecule run: fresh from the study's configuration, or resumed.
fn train_command(
    exe: PathBuf,
    dir: &Path,
    config: &TrainConfig,
    resume: bool,
    checkpoint_every: usize,
) -> anyhow::Result<Command> {
    let mut command = Command::new(exe);
    command.arg("train");
    if resume {
        command.arg("--resume").arg(dir);
        command.args(["--steps", &config.steps.to_string()]);
    } else {
        let path = dir.join("study-config.toml");
        std::fs::write(&path, config.to_toml())
            .with_context(|| format!("writing {}", path.display()))?;
        command.arg("--config").arg(&path).arg("--out").arg(dir);
    }
    command
        .args(["--threads", &config.threads.max(1).to_string()])
        .args(["--checkpoint-every", &checkpoint_every.to_string()]);
    Ok(command)
}

/// `fragflow control train` for a control run, every setting explicit (a number's text is its
/// shortest exact form), always with --resume: that starts a directory without a run afresh, and
/// continues one with a run from its checkpoint.
fn control_command(exe: PathBuf, dir: &Path, config: &ControlConfig) -> Command {
    let mut command = Command::new(exe);
    command
        .args(["control", "train", "--resume", "--threads", "1"])
        .args(["--task", config.task.as_str()])
        .args(["--scale", &config.scale.to_string()])
        .args(["--temperature", config.temperature.as_str()])
        .args(["--tau", &config.tau.to_string()])
        .args(["--alpha", &config.alpha.to_string()])
        .args([
            "--initial-temperature",
            &config.initial_temperature.to_string(),
        ])
        .args(["--steps", &config.steps.to_string()])
        .args(["--seed", &config.seed.to_string()])
        .args(["--epoch-steps", &config.epoch_steps.to_string()])
        .args(["--random-steps", &config.random_steps.to_string()])
        .args(["--start-training", &config.start_training.to_string()])
        .args(["--batch-size", &config.batch_size.to_string()])
        .args(["--eval-episodes", &config.eval_episodes.to_string()])
        .args([
            "--checkpoint-episodes",
            &config.checkpoint_episodes.to_string(),
        ])
        .args(["--update", config.update.as_str()])
        .arg("--out")
        .arg(dir);
    command
}

/// The last complete line of a run's metrics.jsonl.
fn last_metrics(dir: &Path) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(dir.join("metrics.jsonl")).ok()?;
    text.lines()
        .rev()
        .find_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
}
