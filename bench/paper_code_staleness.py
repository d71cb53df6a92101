"""How many updates old the paper code's sampling model is for each batch it learns, with its own
trainer and its data-loader workers (issue 36, item 7).

    python paper_code_staleness.py --workers 8 --steps 60 --out DIR [--algo TSQL --decoupled --alpha 10]

The trainer is SEHFragTrainer as ../shared/reference/train_paper_code.py builds it, unchanged, with
`num_data_loader_workers` = --workers. With workers, each worker builds whole batches ahead (the
DataLoader keeps two per worker in flight) while the main process learns; the workers' forward
passes are served by a thread of the main process on the live EMA sampling model
(utils/multiprocessing_proxy.py), so a batch is sampled by whatever the EMA model is while its
trajectories grow. This script counts the updates done, gives the sampling model a method that
returns that count (the workers reach it through the same proxy), and has each worker ask it just
before and just after it samples a batch. For the batch learned as update k (k - 1 updates done):
staleness from (k - 1) - after to (k - 1) - before.

Writes DIR/staleness.jsonl, one line per update: {"update", "updates_before_sampling",
"updates_after_sampling", "staleness_min", "staleness_max", "learn_s"}.
"""
import argparse
import json
import os
import sys
import time

ap = argparse.ArgumentParser()
ap.add_argument("--algo", choices=["TB", "TSQL"], default="TSQL")
ap.add_argument("--decoupled", action="store_true")
ap.add_argument("--alpha", type=float, default=10.0)
ap.add_argument("--workers", type=int, default=8)
ap.add_argument("--steps", type=int, default=60)
ap.add_argument("--seed", type=int, default=1)
ap.add_argument("--threads", type=int, default=1)
ap.add_argument("--out", required=True)
args = ap.parse_args()
for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[k] = str(args.threads)

import torch
torch.set_num_threads(args.threads)
from gflownet.tasks.seh_frag import SEHFragTrainer
from gflownet.train import cycle
from paper_code_bridge import paper_code_hps

os.makedirs(args.out, exist_ok=True)
hps = paper_code_hps(args.algo, args.alpha, args.decoupled, args.seed, args.workers,
                     os.path.join(args.out, "log"), args.steps)
trainer = SEHFragTrainer(hps, torch.device("cpu"))

updates = [0]
# Reached by the workers through the model proxy, answered in the main process.
trainer.sampling_model.updates_done = lambda: updates[0]

make = trainer.algo.create_training_data_from_own_samples
construct = trainer.algo.construct_batch


def sample_and_count(model, n, cond_info, random_action_prob):
    ask = getattr(model, "updates_done", lambda: updates[0])  # the proxy in a worker, else the model
    before = ask()
    trajs = make(model, n, cond_info, random_action_prob)
    after = ask()
    for t in trajs:
        t["updates_between"] = (before, after)
    return trajs


def construct_and_count(trajs, cond_info, log_rewards):
    batch = construct(trajs, cond_info, log_rewards)
    batch.updates_between = torch.tensor(trajs[0]["updates_between"])
    return batch


trainer.algo.create_training_data_from_own_samples = sample_and_count
trainer.algo.construct_batch = construct_and_count

loader = trainer.build_training_data_loader()
out = open(os.path.join(args.out, "staleness.jsonl"), "w")
for it, batch in zip(range(1, args.steps + 1), cycle(loader)):
    before, after = (int(x) for x in batch.updates_between)
    done = updates[0]
    trainer.set_rp(it)
    t0 = time.time()
    trainer.train_batch(batch, it, it)
    updates[0] += 1
    out.write(json.dumps({"update": it, "updates_before_sampling": before, "updates_after_sampling": after,
                          "staleness_min": done - after, "staleness_max": done - before,
                          "learn_s": time.time() - t0}) + "\n")
    out.flush()
    sys.stderr.write(f"paper_code_staleness.py: update {it}: sampled {done - after} to {done - before} updates ago\n")
for keepalive in trainer.keepalive:
    keepalive.set()
print("done", args.out, flush=True)
