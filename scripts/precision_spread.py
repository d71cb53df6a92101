#!/usr/bin/env python3
"""bf16 against the spread of fp32's seeds, every 100 iterations, from a precision study's runs.

For each objective and checkpoint step: the median reward (mean of the batch medians over the 20
iterations up to that step: one batch's median is noise) and the modes found so far (reward >= 0.9375
and >= 0.875), for every fp32 seed and every bf16 seed; "within" says whether the bf16 seeds' mean lies
in [min, max] of the fp32 seeds.

    python3 scripts/precision_spread.py runs/studies/precision > docs/results/precision/spread.md
"""
import json
import sys
from pathlib import Path

WINDOW = 20


def load(run):
    return [json.loads(line) for line in (run / "metrics.jsonl").open()]


def at(metrics, step, key):
    if key == "reward_median":
        window = [m[key] for m in metrics if step - WINDOW < m["step"] <= step]
        return sum(window) / len(window)
    return next(m[key] for m in metrics if m["step"] == step)


def main(study):
    runs = sorted(p for p in Path(study).iterdir() if (p / "metrics.jsonl").exists())
    objectives = sorted({r.name.rsplit("-", 2)[0] for r in runs})
    print("| objective | step | metric | fp32 seeds | bf16 seeds | bf16 mean within fp32's range |")
    print("|---|---:|---|---|---|---|")
    all_within = True
    for objective in objectives:
        seeds = {
            p: [load(r) for r in runs if r.name.startswith(f"{objective}-{p}-seed")]
            for p in ("fp32", "bf16")
        }
        last = min(m[-1]["step"] for ms in seeds.values() for m in ms)
        for step in range(100, last + 1, 100):
            for key, label in [
                ("reward_median", "median reward"),
                ("modes", "modes ≥ 0.9375"),
                ("modes_0875", "modes ≥ 0.875"),
            ]:
                fp32 = [at(m, step, key) for m in seeds["fp32"]]
                bf16 = [at(m, step, key) for m in seeds["bf16"]]
                mean = sum(bf16) / len(bf16)
                within = min(fp32) <= mean <= max(fp32)
                all_within &= within
                fmt = (lambda v: f"{v:.3f}") if key == "reward_median" else (lambda v: f"{v:.0f}")
                print(
                    f"| {objective} | {step} | {label} | {', '.join(map(fmt, fp32))} | "
                    f"{', '.join(map(fmt, bf16))} | {'yes' if within else '**no**'} |"
                )
    print()
    print("Every bf16 mean within fp32's seeds:", "yes" if all_within else "no")


if __name__ == "__main__":
    main(sys.argv[1])
