//! `fragflow bench control`: SAC environment steps per second with one update per step, on one
//! thread, split into acting, physics, replay, critic, actor and temperature; optionally the same
//! work done the reference's way (bench/reference_control.py: JAX with jit-compiled updates on
//! dm_control's suite) in the same run, with the ratio. It also times the update's large matrix
//! products on their own: an implementation of the spec's update in float32 on the same BLAS cannot
//! take less time per step than they do, so their time bounds the ratio it could reach.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use fragflow::control::networks::{normal_noise, HIDDEN};
use fragflow::control::replay::{to_f32, Replay};
use fragflow::control::sac::Agent;
use fragflow::control::temperature::temperature;
use fragflow::control::{Regime, Update};
use fragflow::device::DeviceChoice;
use fragflow_dmc::{default_suite_dir, ActionScale, Environment, TaskName};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;
use tch::{Device, Kind, Tensor};

use super::reference::Reference;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[arg(long, default_value = "cartpole-swingup")]
    task: TaskName,
    #[arg(long, default_value_t = 1.0)]
    scale: f64,
    /// The regime (a learned one times the temperature update too).
    #[arg(long, default_value = "uniform")]
    temperature: Regime,
    /// Measured steps (each with one update).
    #[arg(long, default_value_t = 2_000)]
    steps: usize,
    /// Random-action steps that fill the replay buffer first (not measured).
    #[arg(long, default_value_t = 1_000)]
    warmup: usize,
    #[arg(long, default_value_t = 256)]
    batch_size: usize,
    /// The update's gradients: auto (fused on the CPU, as `control train` does), fused or autograd.
    #[arg(long, default_value = "auto")]
    update: Update,
    /// Measure this many times, alternating with the reference, and report the median round.
    #[arg(long, default_value_t = 1)]
    rounds: usize,
    #[arg(long, default_value_t = 107)]
    seed: u64,
    /// Also run bench/reference_control.py on the same work (its environment is set up on first use
    /// by bench/setup_control_reference.sh) and print the ratio.
    #[arg(long)]
    vs_reference: bool,
    /// Another reference script than bench/reference_control.py.
    #[arg(long)]
    reference_script: Option<PathBuf>,
    #[arg(long, env = "FRAGFLOW_DEVICE", default_value_t = DeviceChoice::Cpu)]
    device: DeviceChoice,
    /// dm_control's suite folder (default: the one scripts/bootstrap.sh installed).
    #[arg(long)]
    suite: Option<PathBuf>,
}

const PARTS: [&str; 6] = [
    "acting",
    "physics",
    "replay",
    "critic",
    "actor",
    "temperature",
];

/// Seconds per step of each part, and steps per second over the whole.
struct Figures {
    split: [f64; 6],
    steps_per_second: f64,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.steps >= 1 && args.warmup >= 1 && args.batch_size >= 1 && args.rounds >= 1,
        "--steps, --warmup, --batch-size and --rounds must be at least 1"
    );
    anyhow::ensure!(
        args.scale.is_finite() && args.scale > 0.0,
        "--scale must be a positive number, not {}",
        args.scale
    );
    tch::set_num_threads(1);
    let pinned = pin_to_one_cpu().context("pinning the benchmark to one CPU")?;
    let device = args.device.resolve()?;
    let suite = args.suite.clone().unwrap_or_else(default_suite_dir);
    println!(
        "fragflow bench control: {} at scale {}, {} temperature, {} steps after {} random ones, \
         one update of batch {} per step, 1 thread{}",
        args.task,
        args.scale,
        args.temperature,
        args.steps,
        args.warmup,
        args.batch_size,
        match pinned {
            Some(cpu) => format!(" on CPU {cpu} (the reference too)"),
            None => String::new(),
        }
    );
    let products = Products::of_update(args.temperature.is_dynamic());
    let mut rounds = Vec::with_capacity(args.rounds);
    for round in 1..=args.rounds {
        let ours = measure(&args, &suite, device)?;
        let floor = products.seconds(args.batch_size as i64, device);
        let reference = if args.vs_reference {
            Some(reference(&args)?)
        } else {
            None
        };
        if args.rounds > 1 {
            match &reference {
                Some(r) => println!(
                    "round {round}: fragflow {:.1} steps/s, reference {:.1}, ratio {:.2}x",
                    ours.steps_per_second,
                    r.steps_per_second,
                    ours.steps_per_second / r.steps_per_second
                ),
                None => println!(
                    "round {round}: fragflow {:.1} steps/s",
                    ours.steps_per_second
                ),
            }
        }
        rounds.push((ours, floor, reference));
    }
    // The round with the median ratio (or fragflow's median speed), reported whole: a shared
    // machine's speed drifts by tens of percent over minutes, and each round's figures were taken
    // minutes apart at most.
    let key = |(ours, _, reference): &(Figures, f64, Option<Figures>)| {
        ours.steps_per_second / reference.as_ref().map_or(1.0, |r| r.steps_per_second)
    };
    rounds.sort_by(|a, b| key(a).total_cmp(&key(b)));
    let (ours, floor, reference) = rounds.swap_remove(rounds.len() / 2);
    if args.rounds > 1 {
        println!("\nthe median round:");
    }
    println!(
        "\nseconds per step (ms)   fragflow{}",
        if reference.is_some() {
            "   reference   ratio"
        } else {
            ""
        }
    );
    for (i, part) in PARTS.iter().enumerate() {
        let mine = ours.split[i] * 1e3;
        match &reference {
            Some(r) => println!(
                "  {part:<20} {mine:>9.3}   {:>9.3}   {:>5.2}x",
                r.split[i] * 1e3,
                r.split[i] / ours.split[i]
            ),
            None => println!("  {part:<20} {mine:>9.3}"),
        }
    }
    println!(
        "\nsteps per second with updates: fragflow {:.1}",
        ours.steps_per_second
    );
    if let Some(r) = &reference {
        println!(
            "                               reference {:.1} (one jit-compiled update per step)\n\
             ratio {:.2}x",
            r.steps_per_second,
            ours.steps_per_second / r.steps_per_second
        );
    }
    let flops = 2.0 * (args.batch_size as f64) * (HIDDEN * HIDDEN) as f64 * products.total() as f64;
    println!(
        "\nthe update's {} products of [{}, {HIDDEN}] by [{HIDDEN}, {HIDDEN}] alone, each on operands \
         of its own, in libtorch's BLAS with nothing else: {:.3} ms per step ({:.0} GFLOP/s), so at \
         most {:.1} steps/s for an implementation of this update in float32 on this BLAS; \
         fragflow's whole step is {:.2}x these products",
        products.total(),
        args.batch_size,
        floor * 1e3,
        flops / floor / 1e9,
        1.0 / floor,
        1.0 / ours.steps_per_second / floor
    );
    if let Some(r) = &reference {
        println!(
            "the reference's whole step over these products alone: {:.2}x, the highest ratio an \
             implementation in float32 on this BLAS could reach against it on this machine",
            1.0 / r.steps_per_second / floor
        );
    }
    Ok(())
}

/// Pins this thread, and so the reference it starts (a child inherits the mask), to the first CPU
/// it may run on; the CPU's number. Without it the reference is not on one thread: JAX runs XLA's
/// work beside Python's on a second core (about 150 % CPU), which a one-thread comparison must not
/// allow. None where Linux's affinity calls do not exist.
fn pin_to_one_cpu() -> std::io::Result<Option<usize>> {
    #[cfg(target_os = "linux")]
    {
        let size = std::mem::size_of::<libc::cpu_set_t>();
        // SAFETY: cpu_set_t is a plain bit set for which all zeros is the empty set; the calls
        // read and write exactly `size` bytes of the sets passed, and pid 0 is this thread.
        unsafe {
            let mut allowed: libc::cpu_set_t = std::mem::zeroed();
            if libc::sched_getaffinity(0, size, &mut allowed) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            let Some(cpu) = (0..libc::CPU_SETSIZE as usize).find(|&c| libc::CPU_ISSET(c, &allowed))
            else {
                return Ok(None);
            };
            let mut one: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut one);
            if libc::sched_setaffinity(0, size, &one) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(Some(cpu))
        }
    }
    #[cfg(not(target_os = "linux"))]
    Ok(None)
}

/// The update's products of a hidden layer by a hidden layer, [B, 256] × [256, 256], which every
/// implementation of the spec's update must do whatever it fuses around them (the first and last
/// layers' products, [B, n + k] × [n + k, 256] and [B, 256] × [256, 2k], are small beside them):
/// - critic step: the actor on s′ and both target critics (3 forward), both critics on (s, a)
///   (2 forward), and back through both (2 weight gradients, 2 gradients of the first hidden layer);
/// - actor step: the actor and both critics on (s, ã) (3 forward), back through both critics to ã
///   (2 hidden-layer gradients) and through the actor (1 weight gradient, 1 hidden-layer gradient);
/// - a learned temperature: the updated actor on s (1 forward).
struct Products {
    /// h Wᵀ.
    forward: usize,
    /// ∂L/∂h = ∂L/∂z · W.
    hidden_gradient: usize,
    /// ∂L/∂W = (∂L/∂z)ᵀ h.
    weight_gradient: usize,
}

impl Products {
    fn of_update(learned_temperature: bool) -> Self {
        Products {
            forward: 8 + usize::from(learned_temperature),
            hidden_gradient: 5,
            weight_gradient: 3,
        }
    }

    fn total(&self) -> usize {
        self.forward + self.hidden_gradient + self.weight_gradient
    }

    /// Seconds per update for these products alone, each with operands and an output of its own
    /// (allocated once), as in an update: the same two operands over and over would stay in the
    /// core's cache, which an update's seventeen different ones (about 13 MB) do not, and would
    /// run faster than an update ever can (the README gives the difference).
    fn seconds(&self, batch: i64, device: Device) -> f64 {
        let options = (Kind::Float, device);
        let total = self.total();
        let inputs: Vec<Tensor> = (0..total)
            .map(|_| Tensor::randn([batch, HIDDEN], options))
            .collect();
        let weights: Vec<Tensor> = (0..total)
            .map(|_| Tensor::randn([HIDDEN, HIDDEN], options))
            .collect();
        let outputs: Vec<Tensor> = (0..total)
            .map(|_| Tensor::zeros([batch, HIDDEN], options))
            .collect();
        let weight_gradients: Vec<Tensor> = (0..self.weight_gradient)
            .map(|_| Tensor::zeros([HIDDEN, HIDDEN], options))
            .collect();
        let update = || {
            let mut i = 0;
            for _ in 0..self.forward {
                let _ = inputs[i].mm_out(&outputs[i], &weights[i].tr());
                i += 1;
            }
            for _ in 0..self.hidden_gradient {
                let _ = inputs[i].mm_out(&outputs[i], &weights[i]);
                i += 1;
            }
            for dw in &weight_gradients {
                let _ = inputs[i].tr().mm_out(dw, &outputs[i]);
                i += 1;
            }
            // Reading one value waits for a GPU's queue; on the CPU it costs nothing.
            outputs[0].double_value(&[0, 0])
        };
        tch::no_grad(|| {
            for _ in 0..20 {
                update();
            }
            let repeats = 300;
            let start = Instant::now();
            for _ in 0..repeats {
                update();
            }
            start.elapsed().as_secs_f64() / repeats as f64
        })
    }
}

fn measure(args: &Args, suite: &std::path::Path, device: tch::Device) -> anyhow::Result<Figures> {
    let mut env = Environment::new(args.task, suite)
        .with_context(|| format!("loading {} from {}", args.task, suite.display()))?;
    let (n, k) = (env.observation_size(), env.action_size());
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let regime = temperature(args.temperature, k, args.scale, 0.25, 0.77, 0.2);
    let fused = args.update.is_fused_on(device);
    let mut agent = Agent::new(n, k, args.scale, regime, device, fused, &mut rng)?;
    let observation = env.reset(&mut rng)?;
    let mut rollout = Rollout {
        env,
        replay: Replay::new(n, k),
        observation,
        scale: ActionScale(args.scale),
    };
    for _ in 0..args.warmup {
        let action: Vec<f32> = (0..k)
            .map(|_| rng.gen_range(-args.scale..=args.scale) as f32)
            .collect();
        rollout.step(&action, &mut rng)?;
    }

    let mut split = [0.0; 6];
    let start = Instant::now();
    for _ in 0..args.steps {
        let t0 = Instant::now();
        let obs = Tensor::from_slice(&to_f32(&rollout.observation))
            .view([1, n as i64])
            .to_device(device);
        let epsilon = normal_noise(&mut rng, 1, k, device);
        let action = agent.act(&obs, Some(&epsilon));
        let t1 = Instant::now();
        rollout.step(&action, &mut rng)?;
        let t2 = Instant::now();
        let batch = rollout.replay.sample(args.batch_size, &mut rng, device);
        let t3 = Instant::now();
        agent.critic_step(&batch, &mut rng);
        agent.update_targets();
        let t4 = Instant::now();
        agent.actor_step(&batch, &mut rng);
        let t5 = Instant::now();
        agent.temperature_step(&batch, &mut rng);
        let t6 = Instant::now();
        for (i, (a, b)) in [(t0, t1), (t1, t2), (t2, t3), (t3, t4), (t4, t5), (t5, t6)]
            .into_iter()
            .enumerate()
        {
            split[i] += (b - a).as_secs_f64();
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    Ok(Figures {
        split: split.map(|s| s / args.steps as f64),
        steps_per_second: args.steps as f64 / seconds,
    })
}

/// The environment and the buffer its transitions go to.
struct Rollout {
    env: Environment,
    replay: Replay,
    observation: Vec<f64>,
    scale: ActionScale,
}

impl Rollout {
    fn step(&mut self, action: &[f32], rng: &mut ChaCha8Rng) -> anyhow::Result<()> {
        let agent_action: Vec<f64> = action.iter().map(|&a| a as f64).collect();
        let time_step = self.env.step(&self.scale.to_task(&agent_action));
        let next = to_f32(&time_step.observation);
        let reward = time_step.reward as f32;
        self.replay
            .push(&to_f32(&self.observation), action, reward, &next, false);
        self.observation = if time_step.last {
            self.env.reset(rng)?
        } else {
            time_step.observation
        };
        Ok(())
    }
}

fn reference(args: &Args) -> anyhow::Result<Figures> {
    let script = Reference::locate(
        args.reference_script.as_deref(),
        "reference_control.py",
        "setup_control_reference.sh",
    )?;
    let report = script.run(|c| {
        c.args(["--task", args.task.as_str()])
            .args(["--scale", &args.scale.to_string()])
            .args(["--steps", &args.steps.to_string()])
            .args(["--warmup", &args.warmup.to_string()])
            .args(["--batch-size", &args.batch_size.to_string()])
            .args(["--seed", &args.seed.to_string()]);
        if args.temperature.is_dynamic() {
            c.arg("--learned");
        }
        c
    })?;
    let number = |v: &Value| v.as_f64().context("the reference's report lacks a figure");
    let mut split = [0.0; 6];
    for (i, part) in PARTS.iter().enumerate() {
        split[i] = number(&report["split_seconds_per_step"][part])?;
    }
    Ok(Figures {
        split,
        steps_per_second: number(&report["steps_per_second"])?,
    })
}
