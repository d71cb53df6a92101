"""The paper code's learner in lockstep with fragflow's, for `fragflow parity lockstep` (issue 36, item 4).

    python lockstep_reference.py DIR [--threads 1]

DIR is what `fragflow parity lockstep` wrote: lockstep.json (algo, decoupled, alpha, genconv_bias,
steps), step-0/ (fragflow's initial weights), and per update k = 1..steps batch-k.json (the trajectories
fragflow sampled and learned on, with their log-rewards and fragflow's loss and log Z) and step-k/
(fragflow's model, EMA sampling model and Adam state after update k).

The paper code's SEHFragTrainer is built as ../shared/reference/train_paper_code.py builds it, its
model and sampling model get fragflow's initial weights, and each batch goes through its own
`construct_batch` and `train_batch` (loss, backward, per-tensor clipping, its two Adams, both learning
rate schedules, the EMA), unchanged: it learns on fragflow's trajectories instead of sampling its own.
After each update every parameter, Adam's two moments and step count, and the sampling model are
compared with fragflow's (`compare`: relative L2 differences over all tensors together, of the
weights' changes since the initial weights, and of the moments; and the tensor that differs most).
Then each update is done again from fragflow's state before it (weights, EMA model, both Adams'
moments and step counts, both learning-rate schedules: `start_from`), so that what one update
does differently is seen apart from the drift the updates before it left (float32 rounding makes
the two learners drift apart: a weight whose gradient is at rounding level moves by +-lr either way).
Per-element maxima would say little: Adam's first steps move every element by about lr whatever the
size of its gradient, so elements whose gradient is at float32 rounding (TransformerConv's key bias,
whose gradient is 0 in exact arithmetic since a softmax ignores a shift common to its inputs) move
by +-lr on each side with signs that rounding picks.

A fourth pass starts the paper code from fragflow's state after update 1 and compares it with the
free pass (the first update's difference carried forward by the paper code's own updates).

Prints one JSON object on stdout: {"torch", "pyg", "rows": [...]}.
"""
import json
import os
import shutil
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from paper_code_bridge import arguments, NAMES, load_weights, mapped, paper_code_trainer, to_trajectory

args = arguments()
import torch
import torch_geometric
from safetensors.torch import load_file, save_file

setting = json.load(open(os.path.join(args.dir, "lockstep.json")))
trainer = paper_code_trainer(setting, "lockstep_reference.py")
initial = os.path.join(args.dir, "step-0")
load_weights(trainer.model, os.path.join(initial, "model.safetensors"))
load_weights(trainer.sampling_model, os.path.join(initial, "sampling_model.safetensors"))

params = dict(trainer.model.named_parameters())
optimizer_of = {id(p): opt for opt in (trainer.opt, trainer.opt_Z) for g in opt.param_groups for p in g["params"]}


def compare(pairs, origin=None):
    """How far the paper code's tensors are from fragflow's, over (name, fragflow, paper code) triples.

    "rel": ||ref - ff|| / ||ff|| over all tensors together (L2); with `origin` (name -> tensor) the
    differences of the changes since it, ||(ref - o) - (ff - o)|| / ||ff - o||, since weights are
    dominated by their initialisation and a difference in what was learned would hide under it.
    "worst": the tensor with the largest such ratio on its own, and that ratio (tensors whose
    fragflow value or change is 0 are skipped there); "largest_shares": the three tensors that make
    most of the squared difference, with their shares. "elements": how many elements differ by
    more than `tolerance`, if given."""
    num = den = 0.0
    worst = (0.0, None)
    shares = []
    for name, ours, theirs in pairs:
        base = origin[name] if origin is not None else torch.zeros_like(ours)
        d = float((theirs - ours).double().norm()) ** 2
        n = float((ours - base).double().norm()) ** 2
        num, den = num + d, den + n
        shares.append((d, name))
        if n > 0 and (d / n) ** 0.5 > worst[0]:
            worst = ((d / n) ** 0.5, name)
    top = [{"tensor": name, "share": d / num} for d, name in sorted(shares, reverse=True)[:3]] if num > 0 else []
    return {"rel": (num / den) ** 0.5 if den > 0 else num ** 0.5, "worst": worst[0], "worst_tensor": worst[1],
            "largest_shares": top}


def elements_apart(pairs, tolerance):
    """Elements (of all tensors) where |ref - ff| > tolerance, and the total."""
    apart = total = 0
    for _, ours, theirs in pairs:
        apart += int(((theirs - ours).abs() > tolerance).sum())
        total += ours.numel()
    return {"apart": apart, "of": total, "tolerance": tolerance}


def scalar(info, *keys):
    for k in keys:
        if k in info:
            return float(info[k])
    return None


def checkpoint(step):
    """fragflow's model, sampling model and Adam state after `step` updates."""
    saved = os.path.join(args.dir, f"step-{step}")
    return tuple(load_file(os.path.join(saved, f)) for f in
                 ("model.safetensors", "sampling_model.safetensors", "optimizer.safetensors"))


def start_from(step):
    """Puts fragflow's state after `step` updates into the paper code's trainer: both models, both
    Adams' moments and step counts, and both learning-rate schedules."""
    model, sampling, adam = checkpoint(step)
    trainer.model.load_state_dict(mapped(model), strict=True)
    trainer.sampling_model.load_state_dict(mapped(sampling), strict=True)
    t = int(adam["step"].reshape(-1)[0])
    for name in model:
        p = params[NAMES[name]]
        opt = optimizer_of[id(p)]
        m, v = adam[f"m.{name}"], adam[f"v.{name}"]
        if t == 0 or (not m.any() and not v.any()):
            opt.state.pop(p, None)  # never updated: torch keeps no state for it
        else:
            opt.state[p] = {"step": torch.tensor(float(t)), "exp_avg": m.clone(), "exp_avg_sq": v.clone()}
    for opt, sched in ((trainer.opt, trainer.lr_sched), (trainer.opt_Z, trainer.lr_sched_Z)):
        sched.last_epoch = t
        for group, base, factor in zip(opt.param_groups, sched.base_lrs, sched.lr_lambdas):
            group["lr"] = base * factor(t)


def update(step):
    """The paper code's update `step` on fragflow's batch; its info dict, the batch, conversion mismatches."""
    dump = json.load(open(os.path.join(args.dir, f"batch-{step}.json")))
    converted = [to_trajectory(trainer.ctx, trainer.env, t) for t in dump["trajectories"]]
    trajs = [t for t, _ in converted]
    log_rewards = torch.tensor([t["log_reward"] for t in dump["trajectories"]], dtype=torch.float32)
    batch = trainer.algo.construct_batch(trajs, torch.zeros((len(trajs), trainer.hps["num_thermometer_dim"])),
                                         log_rewards)
    batch.num_offline, batch.num_online = 0, len(trajs)
    trainer.set_rp(step)
    info = trainer.train_batch(batch, step, step)
    return dump, info, batch, sum(m for _, m in converted)


def snapshot():
    """The paper code's state in the layout of fragflow's checkpoint (fragflow's names; Adam's
    moments as m.NAME and v.NAME, 0 where torch keeps no state; "step" the largest step count),
    and each tensor's Adam step count (0 without state)."""
    ref_model, ref_sampling = trainer.model.state_dict(), trainer.sampling_model.state_dict()
    names = [k for k in NAMES if NAMES[k] in ref_model]
    adam, steps = {}, []
    for name in names:
        p = params[NAMES[name]]
        state = optimizer_of[id(p)].state.get(p, {})
        adam[f"m.{name}"] = state.get("exp_avg", torch.zeros_like(p)).clone()
        adam[f"v.{name}"] = state.get("exp_avg_sq", torch.zeros_like(p)).clone()
        steps.append(int(state["step"]) if "step" in state else 0)
    adam["step"] = torch.tensor([max(steps, default=0)])
    return ({n: ref_model[NAMES[n]].clone() for n in names}, {n: ref_sampling[NAMES[n]].clone() for n in names},
            adam, steps)


# TransformerConv's key bias adds q_i . b to every score of query i: the softmax ignores it, so its
# gradient is 0 in exact arithmetic and what Adam does with its rounding noise says nothing.
def key_bias(name):
    return name.startswith("layers.") and name.endswith(".k.bias")


def measure(target, origin_model, origin_sampling):
    """The paper code's state now against `target` (a checkpoint's model, sampling model and Adam
    state, in fragflow's names); weight changes from the origins."""
    model, sampling, adam = target
    ref_model, ref_sampling, ref_adam, adam_steps = snapshot()
    moments = {key: [(n, adam[f"{key}.{n}"], ref_adam[f"{key}.{n}"]) for n in model] for key in ("m", "v")}
    thetas = [(n, t, ref_model[n]) for n, t in model.items()]
    return {
        "theta": compare(thetas, origin_model),
        "theta_without_key_bias": compare([x for x in thetas if not key_bias(x[0])], origin_model),
        "theta_elements": elements_apart(thetas, 0.1 * trainer.hps["learning_rate"]),
        "log_z_params": compare([x for x in thetas if x[0].startswith("log_z")], origin_model),
        "adam_m": compare(moments["m"]),
        "adam_v": compare(moments["v"]),
        "sampling": compare([(n, t, ref_sampling[n]) for n, t in sampling.items()], origin_sampling),
        "adam_step": {"fragflow": int(adam["step"].reshape(-1)[0]), "paper_code_min": min(adam_steps),
                      "paper_code_max": max(adam_steps)},
        "lr": {"paper_code": trainer.opt.param_groups[0]["lr"],
               "paper_code_log_z": trainer.opt_Z.param_groups[0]["lr"]},
    }


# Free-running: the paper code's learner on its own from the initial weights, fed fragflow's batches.
rows = []
initial_model, initial_sampling, _ = checkpoint(0)
own = tempfile.mkdtemp(prefix="lockstep-paper-code-")
for step in range(1, setting["steps"] + 1):
    dump, info, batch, mismatches = update(step)
    rows.append({
        "step": step,
        "states": int(batch.traj_lens.sum()),
        "conversion_mismatches": mismatches,
        "loss": {"fragflow": dump["loss"], "paper_code": scalar(info, "loss", "mean_loss")},
        "log_z": {"fragflow": dump["log_z"], "paper_code": scalar(info, "logZ", "mean_target")},
        "free": measure(checkpoint(step), initial_model, initial_sampling),
    })
    for part, tensors in zip(("model", "sampling", "adam"), snapshot()[:3]):
        save_file(tensors, os.path.join(own, f"{part}-{step}.safetensors"))
    sys.stderr.write(f"lockstep_reference.py: free-running update {step}: "
                     f"theta's change {rows[-1]['free']['theta']['rel']:.2e} apart\n")

# Re-synchronised: each update from fragflow's state before it, so that what one update does
# differently is seen without the drift of the updates before.
for row in rows:
    step = row["step"]
    start_from(step - 1)
    before_model, before_sampling, _ = checkpoint(step - 1)
    _, info, _, _ = update(step)
    row["resynced"] = measure(checkpoint(step), before_model, before_sampling)
    row["resynced"]["loss"] = scalar(info, "loss", "mean_loss")
    sys.stderr.write(f"lockstep_reference.py: re-synchronised update {step}: "
                     f"its change {row['resynced']['theta']['rel']:.2e} apart\n")

# The rounding control: the paper code against itself, its initial weights moved by one float32
# ulp (each element times 1 + 2^-23 or 1 - 2^-23, at random): how far float32 rounding alone takes
# two runs of one code apart over the same batches.
start_from(0)
generator = torch.Generator().manual_seed(0)
with torch.no_grad():
    for p in list(trainer.model.parameters()) + list(trainer.sampling_model.parameters()):
        sign = torch.randint(0, 2, p.shape, generator=generator).float() * 2 - 1
        p.mul_(1 + sign * 2.0 ** -23)
for row in rows:
    step = row["step"]
    update(step)
    target = tuple(load_file(os.path.join(own, f"{part}-{step}.safetensors")) for part in ("model", "sampling", "adam"))
    row["control"] = measure(target, initial_model, initial_sampling)
    sys.stderr.write(f"lockstep_reference.py: rounding control, update {step}: "
                     f"theta's change {row['control']['theta']['rel']:.2e} apart\n")

# The first update's kick carried forward: the paper code from fragflow's state after update 1,
# against the paper code's free pass. From update 2 on both are the paper code on the same batches,
# apart at first by what update 1 did differently (Adam's first step is the sign of each gradient,
# so elements whose gradient is at rounding level move by +-lr either way): if this pass ends as far
# from the free pass as fragflow does, the free drift is that kick amplified by the paper code's own
# updates, not anything fragflow's later updates do differently.
start_from(1)
for row in rows:
    step = row["step"]
    if step > 1:
        update(step)
    target = tuple(load_file(os.path.join(own, f"{part}-{step}.safetensors")) for part in ("model", "sampling", "adam"))
    row["kick"] = measure(target, initial_model, initial_sampling)
    sys.stderr.write(f"lockstep_reference.py: first-kick control, update {step}: "
                     f"theta's change {row['kick']['theta']['rel']:.2e} apart\n")
shutil.rmtree(own)

print(json.dumps({"torch": torch.__version__, "pyg": torch_geometric.__version__, "rows": rows}))
