//! `fragflow parity lockstep`: fifty (by default) updates of fragflow's learner and of the paper
//! code's, on one sequence of batches from one set of initial weights (issue 36, item 4). fragflow
//! samples each batch with its EMA model and learns on it; bench/lockstep_reference.py feeds the
//! same trajectories and log-rewards to the paper code's SEHFragTrainer (`construct_batch`,
//! `train_batch`) and, after each update, compares every parameter, Adam's two moments and step
//! count, and the EMA sampling model with fragflow's. One update on the same batch was already
//! equal; this checks what one update cannot: Adam's moment history and bias correction, the
//! learning-rate schedules, per-tensor clipping, the log Z group and the EMA's timing. float32
//! rounding (about 1e-6 relative) growing slowly is what agreement looks like.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use fragflow::env::FragmentMdp;
use fragflow::reward::log_reward;
use fragflow::run_dir::RunDir;
use fragflow::study::plots::curves;
use fragflow::train::{Algo, TrainOverrides, Trainer};
use serde::Deserialize;
use serde_json::{json, Value};

use super::proxy::ProxyArgs;
use super::reference::{trajectory_json, Reference};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// tb (the paper code's TB) or pcl (its TSQL).
    #[arg(long, value_enum, default_value_t = Algo::Pcl)]
    algo: Algo,
    /// Decoupled temperature (the paper code's `decoupled_entropy`).
    #[arg(long)]
    decoupled: bool,
    /// Reward scale α (the paper code's `sql_alpha`; default: the objective's, as `fragflow train`).
    #[arg(long)]
    alpha: Option<f64>,
    /// Updates in lockstep.
    #[arg(long, default_value_t = 50)]
    steps: usize,
    /// fragflow's seed (initial weights and sampling); the paper code's learner draws nothing.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The network with GENConv's bias (PyG 2.0.3's); without the flag PyG 2.3.1's, which the
    /// paper code's environment runs.
    #[arg(long)]
    genconv_bias: bool,
    /// The paper code environment's python (../shared/reference/setup.sh builds it).
    #[arg(long, env = "FRAGFLOW_REFERENCE_PYTHON")]
    python: Option<PathBuf>,
    /// The reference script (default: bench/lockstep_reference.py of this checkout).
    #[arg(long)]
    reference_script: Option<PathBuf>,
    /// Keep the batches and per-update checkpoints here (about 36 MB an update) instead of in a
    /// temporary directory.
    #[arg(long)]
    keep: Option<PathBuf>,
    /// The --keep directory holds an earlier run's batches and checkpoints: compare them again
    /// without training (the flags that set the run are then ignored).
    #[arg(long, requires = "keep")]
    reuse: bool,
    /// Where lockstep.md (the table), lockstep.json (every figure) and lockstep.png go.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    proxy: ProxyArgs,
}

/// One quantity's difference after an update (bench/lockstep_reference.py `compare`): the relative
/// L2 difference over all tensors together (of the change since the initial weights, for weights),
/// and the tensor that differs most on its own.
#[derive(Debug, Deserialize)]
struct Compared {
    rel: f64,
    worst: f64,
    worst_tensor: Option<String>,
}

/// A scalar both learners report for the update (computed before it).
#[derive(Debug, Deserialize)]
struct Pair {
    fragflow: f64,
    paper_code: Option<f64>,
}

#[derive(Debug, Deserialize)]
struct AdamStep {
    fragflow: i64,
    paper_code_min: i64,
    paper_code_max: i64,
}

/// The paper code's state after an update against a target's.
#[derive(Debug, Deserialize)]
struct Measured {
    /// θ without TransformerConv's key biases, whose gradient is 0 in exact arithmetic (a softmax
    /// ignores a shift common to its inputs), so that Adam moves them by ±lr on rounding noise.
    theta_without_key_bias: Compared,
    log_z_params: Compared,
    adam_m: Compared,
    adam_v: Compared,
    sampling: Compared,
    adam_step: AdamStep,
}

/// The update done again from fragflow's state before it, and its loss.
#[derive(Debug, Deserialize)]
struct Resynced {
    #[serde(flatten)]
    measured: Measured,
    loss: Option<f64>,
}

/// What the reference script reports for one update: the batch, both learners' loss and log Z,
/// and four comparisons. `free`: the paper code's learner on its own from the initial weights,
/// against fragflow's. `resynced`: the update from fragflow's state before it, against fragflow's
/// (what one update does differently, without the drift of those before). `control`: the paper
/// code against itself from initial weights one float32 ulp away (the drift rounding alone makes).
/// `kick`: the paper code from fragflow's state after update 1 against its own free pass (what
/// the first update did differently, carried forward by the paper code's updates alone).
#[derive(Debug, Deserialize)]
struct Row {
    step: usize,
    states: usize,
    conversion_mismatches: usize,
    loss: Pair,
    log_z: Pair,
    free: Measured,
    resynced: Resynced,
    control: Measured,
    kick: Measured,
}

#[derive(Debug, Deserialize)]
struct Report {
    torch: String,
    pyg: String,
    rows: Vec<Row>,
}

/// The run's setting, as the reference script reads it from lockstep.json.
#[derive(Debug, serde::Serialize, Deserialize)]
struct Setting {
    algo: Algo,
    decoupled: bool,
    alpha: f64,
    genconv_bias: bool,
    seed: u64,
    steps: usize,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let reference = Reference::paper_code(
        args.python.as_deref(),
        args.reference_script.as_deref(),
        "lockstep_reference.py",
    )?;
    let temporary;
    let dump = match &args.keep {
        Some(dir) => dir.clone(),
        None => {
            temporary = tempfile::tempdir()?;
            temporary.path().to_owned()
        }
    };
    std::fs::create_dir_all(&dump).with_context(|| format!("creating {}", dump.display()))?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let setting_path = dump.join("lockstep.json");
    let setting: Setting = if args.reuse {
        let text = std::fs::read(&setting_path).with_context(|| {
            format!(
                "--reuse: reading {} (written by an earlier run with --keep)",
                setting_path.display()
            )
        })?;
        serde_json::from_slice(&text)
            .with_context(|| format!("reading {}", setting_path.display()))?
    } else {
        let setting = sample_and_learn(&args, &dump)?;
        std::fs::write(&setting_path, serde_json::to_vec(&setting)?)?;
        setting
    };
    eprintln!(
        "fragflow parity lockstep: the paper code learns the {} batches now (four passes)",
        setting.steps
    );
    let raw = reference.run(|command| {
        command
            .arg(&dump)
            .args(["--threads", &args.proxy.threads.max(1).to_string()])
            // Its progress, as it goes.
            .stderr(std::process::Stdio::inherit())
    })?;
    let report: Report =
        serde_json::from_value(raw.clone()).context("reading the reference's lockstep rows")?;
    anyhow::ensure!(
        report.rows.len() == setting.steps,
        "the reference reported {} updates of {}",
        report.rows.len(),
        setting.steps
    );
    let title = format!(
        "{:?}{} alpha = {}, seed {}, genconv_bias = {}: fragflow {} against the paper code (torch {}, PyG {})",
        setting.algo,
        if setting.decoupled { " decoupled" } else { "" },
        setting.alpha,
        setting.seed,
        setting.genconv_bias,
        env!("CARGO_PKG_VERSION"),
        report.torch,
        report.pyg
    );
    let table = markdown(&title, &report.rows);
    print!("{table}");
    std::fs::write(args.out.join("lockstep.md"), &table)?;
    std::fs::write(
        args.out.join("lockstep.json"),
        serde_json::to_vec_pretty(&json!({"setting": setting, "title": title, "report": raw}))?,
    )?;
    plot(&args.out.join("lockstep.png"), &report.rows)?;
    eprintln!(
        "wrote {} (lockstep.md, lockstep.json, lockstep.png)",
        args.out.display()
    );
    Ok(())
}

/// fragflow's side: `steps` iterations of a fresh trainer, each batch (trajectories, log-rewards,
/// loss, log Z) as DIR/batch-K.json and the checkpoint after it as DIR/step-K (step-0: the initial
/// weights).
fn sample_and_learn(args: &Args, dump: &Path) -> anyhow::Result<Setting> {
    anyhow::ensure!(args.steps >= 1, "--steps must be at least 1");
    anyhow::ensure!(
        args.algo != Algo::Sql,
        "the paper code's learner has no counterpart of fragflow's one-step sql here: use tb or pcl"
    );
    let config = TrainOverrides {
        algo: Some(args.algo),
        decoupled: Some(args.decoupled),
        alpha: args.alpha,
        steps: Some(args.steps),
        seed: Some(args.seed),
        batch_size: Some(64),
        genconv_bias: Some(args.genconv_bias),
        threads: Some(args.proxy.threads.max(1)),
        ..TrainOverrides::default()
    }
    .build()
    .context("invalid configuration")?;
    let proxy = args.proxy.load()?;
    let device = proxy.device();
    let mut trainer = Trainer::new(config.clone(), proxy, device)?;
    let mdp = FragmentMdp::bengio2021().with_max_frags(config.max_frags)?;
    let save = |trainer: &Trainer, step: usize| -> anyhow::Result<()> {
        let dir = dump.join(format!("step-{step}"));
        std::fs::create_dir_all(&dir)?;
        trainer
            .save(&RunDir::new(&dir))
            .with_context(|| format!("saving update {step}"))
    };
    save(&trainer, 0)?;
    let bar = super::output::progress_bar(args.steps as u64, "fragflow updates");
    for step in 1..=args.steps {
        let it = trainer.iterate()?;
        let trajectories: Vec<Value> = it
            .trajectories
            .iter()
            .zip(&it.samples)
            .map(|(t, s)| {
                let valid = !s.smiles.is_empty() && s.failure.is_none();
                trajectory_json(
                    &mdp,
                    t,
                    &s.smiles,
                    log_reward(valid.then_some(s.reward), config.beta),
                )
            })
            .collect();
        let batch = json!({
            "trajectories": trajectories,
            "loss": it.metrics.loss,
            "log_z": it.metrics.log_z,
        });
        std::fs::write(
            dump.join(format!("batch-{step}.json")),
            serde_json::to_vec(&batch)?,
        )?;
        save(&trainer, step)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(Setting {
        algo: config.algo,
        decoupled: config.decoupled,
        alpha: config.alpha,
        genconv_bias: config.genconv_bias,
        seed: config.seed,
        steps: args.steps,
    })
}

/// |a − b| / |b|, or |a − b| where b is 0; NaN where the paper code reported nothing.
fn relative(pair: &Pair) -> f64 {
    match pair.paper_code {
        Some(theirs) if pair.fragflow != 0.0 => {
            (theirs - pair.fragflow).abs() / pair.fragflow.abs()
        }
        Some(theirs) => (theirs - pair.fragflow).abs(),
        None => f64::NAN,
    }
}

/// The table: one row per update, then where each comparison differed most.
fn markdown(title: &str, rows: &[Row]) -> String {
    let mut s = format!(
        "Lockstep, {title}.\n\n\
         Relative differences after each update, L2 over all tensors together: of the change of θ (without \
         TransformerConv's key biases, whose gradient is 0 in exact arithmetic) and of the EMA sampling model, of \
         Adam's moments, and of the loss and log Z the update computed. Free: the paper code's learner on its own from \
         the initial weights, against fragflow's. Re-synced: the update done from fragflow's state before it \
         (weights, EMA model, moments, step counts, learning rates), against fragflow's. Control: the paper code \
         against itself, from initial weights one float32 ulp away. Kick: the paper code from fragflow's state after \
         update 1, against the free pass (the first update's difference carried forward by the paper code alone).\n\n\
         | update | states | loss, free | loss, re-synced | log Z, free | θ change: free | re-synced | control | kick | Adam m: free | re-synced | control | kick | Adam v, re-synced | EMA change, re-synced | log Z head, re-synced | Adam steps (fragflow; paper code) | conversion mismatches |\n\
         | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: |\n"
    );
    for r in rows {
        let resynced_loss = Pair {
            fragflow: r.loss.fragflow,
            paper_code: r.resynced.loss,
        };
        let re = &r.resynced.measured;
        let _ = writeln!(
            s,
            "| {} | {} | {:.1e} | {:.1e} | {:.1e} | {:.1e} | {:.1e} | {:.1e} | {:.1e} | {:.1e} | {:.1e} | {:.1e} | {:.1e} | {:.1e} | {:.1e} | {:.1e} | {}; {}-{} | {} |",
            r.step,
            r.states,
            relative(&r.loss),
            relative(&resynced_loss),
            relative(&r.log_z),
            r.free.theta_without_key_bias.rel,
            re.theta_without_key_bias.rel,
            r.control.theta_without_key_bias.rel,
            r.kick.theta_without_key_bias.rel,
            r.free.adam_m.rel,
            re.adam_m.rel,
            r.control.adam_m.rel,
            r.kick.adam_m.rel,
            re.adam_v.rel,
            re.sampling.rel,
            re.log_z_params.rel,
            re.adam_step.fragflow,
            re.adam_step.paper_code_min,
            re.adam_step.paper_code_max,
            r.conversion_mismatches
        );
    }
    let worst = |f: &dyn Fn(&Row) -> &Compared| {
        rows.iter()
            .map(|r| (r.step, f(r)))
            .max_by(|a, b| a.1.rel.total_cmp(&b.1.rel))
            .map(|(step, c)| {
                format!(
                    "{:.2e} at update {step} (the tensor furthest apart: {}, {:.2e})",
                    c.rel,
                    c.worst_tensor.as_deref().unwrap_or("none"),
                    c.worst
                )
            })
            .unwrap_or_default()
    };
    let _ = writeln!(
        s,
        "\nLargest over the updates, re-synced: θ change {}; Adam m {}; Adam v {}; EMA change {}. \
         Free: θ change {}; Adam m {}. Control: θ change {}; Adam m {}. Kick: θ change {}; Adam m {}.",
        worst(&|r| &r.resynced.measured.theta_without_key_bias),
        worst(&|r| &r.resynced.measured.adam_m),
        worst(&|r| &r.resynced.measured.adam_v),
        worst(&|r| &r.resynced.measured.sampling),
        worst(&|r| &r.free.theta_without_key_bias),
        worst(&|r| &r.free.adam_m),
        worst(&|r| &r.control.theta_without_key_bias),
        worst(&|r| &r.control.adam_m),
        worst(&|r| &r.kick.theta_without_key_bias),
        worst(&|r| &r.kick.adam_m),
    );
    s
}

/// log10 of each quantity's relative difference against the update (exact agreement drawn at −12).
fn plot(path: &Path, rows: &[Row]) -> anyhow::Result<()> {
    let line = |f: &dyn Fn(&Row) -> f64| -> fragflow::study::report::Band {
        rows.iter()
            .map(|r| {
                let y = f(r).max(1e-12).log10();
                (r.step as f64, y, y, y)
            })
            .collect()
    };
    let groups = [
        (
            "θ change, free",
            line(&|r| r.free.theta_without_key_bias.rel),
        ),
        (
            "θ change, re-synced",
            line(&|r| r.resynced.measured.theta_without_key_bias.rel),
        ),
        (
            "θ change, control",
            line(&|r| r.control.theta_without_key_bias.rel),
        ),
        ("Adam m, free", line(&|r| r.free.adam_m.rel)),
        (
            "Adam m, re-synced",
            line(&|r| r.resynced.measured.adam_m.rel),
        ),
        ("Adam m, control", line(&|r| r.control.adam_m.rel)),
        (
            "θ change, kick control",
            line(&|r| r.kick.theta_without_key_bias.rel),
        ),
        ("loss, free", line(&|r| relative(&r.loss))),
    ];
    curves(
        path,
        "fragflow against the paper code, updates in lockstep",
        "update",
        "log10 relative difference",
        &groups,
    )?;
    Ok(())
}
