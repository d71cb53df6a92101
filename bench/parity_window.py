"""Per-seed means of one batch metric over an iteration window, for both sides of the parity
comparison, with a two-sided Mann-Whitney U p-value (scipy). It only averages what `fragflow
metrics` computed (each run's batch_metrics.jsonl), so both sides are still measured by one code.

    python bench/parity_window.py PAPER_DIR FRAGFLOW_DIR [--key reward_median] [--from 2] [--to 20]

PAPER_DIR and FRAGFLOW_DIR hold `<method>-seed<k>/batch_metrics.jsonl` (e.g. dpcl-seed6 and
decoupled-pcl-seed6); every run of each directory is taken.
"""
import argparse
import glob
import json
import os

from scipy.stats import mannwhitneyu

ap = argparse.ArgumentParser()
ap.add_argument("paper")
ap.add_argument("fragflow")
ap.add_argument("--key", default="reward_median")
ap.add_argument("--from", dest="lo", type=int, default=2)
ap.add_argument("--to", dest="hi", type=int, default=20)
args = ap.parse_args()


def window_means(directory):
    means = {}
    for path in sorted(glob.glob(os.path.join(directory, "*-seed*", "batch_metrics.jsonl"))):
        rows = [json.loads(line) for line in open(path)]
        window = [r[args.key] for r in rows if args.lo <= r["step"] <= args.hi]
        if len(window) != args.hi - args.lo + 1:
            raise SystemExit(f"{path}: {len(window)} iterations in {args.lo}-{args.hi}, not all of them")
        means[os.path.basename(os.path.dirname(path))] = sum(window) / len(window)
    if len(means) < 2:
        raise SystemExit(f"{directory}: fewer than two runs")
    return means


sides = {"paper code": window_means(args.paper), "fragflow": window_means(args.fragflow)}
for side, means in sides.items():
    values = sorted(means.values())
    print(f"{side}: {len(values)} runs, {args.key} over iterations {args.lo}-{args.hi}: median "
          f"{values[len(values) // 2]:.3f}, range [{values[0]:.3f}, {values[-1]:.3f}]; "
          + ", ".join(f"{run} {m:.3f}" for run, m in means.items()))
u = mannwhitneyu(list(sides["paper code"].values()), list(sides["fragflow"].values()), alternative="two-sided")
print(f"Mann-Whitney U = {u.statistic:.1f}, two-sided p = {u.pvalue:.3f}")
