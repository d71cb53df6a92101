#!/usr/bin/env python3
"""Checks fragflow's PMO AUCs (metrics.jsonl's auc_top1/10/100) against PMO's own `top_auc`, run
unchanged from a checkout of their repository (wenhao-gao/mol_opt, main/optimizer.py), on the
same calls: each valid molecule of samples.jsonl at its first sample, with its reward.

    bench/pmo_auc_check.py RUN_DIR MOL_OPT_GIT_DIR [BUDGET]

The function is read from the repository's HEAD at run time (never copied here) and evaluated
alone with numpy; BUDGET is the run's max_oracle_calls (default: its calls). Needs numpy only.
"""
import ast
import json
import subprocess
import sys

import numpy as np

run, git_dir = sys.argv[1], sys.argv[2]
source = subprocess.run(["git", "--git-dir", git_dir, "show", "HEAD:main/optimizer.py"],
                        check=True, capture_output=True, text=True).stdout
tree = ast.parse(source)
(function,) = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "top_auc"]
scope = {"np": np}
exec(compile(ast.Module(body=[function], type_ignores=[]), "mol_opt/main/optimizer.py", "exec"), scope)
top_auc = scope["top_auc"]

buffer = {}
with open(f"{run}/samples.jsonl") as f:
    for line in f:
        s = json.loads(line)
        if s["smiles"] and s["smiles"] not in buffer:
            buffer[s["smiles"]] = [s["reward"], len(buffer) + 1]
with open(f"{run}/metrics.jsonl") as f:
    last = [json.loads(line) for line in f][-1]
budget = int(sys.argv[3]) if len(sys.argv) > 3 else len(buffer)
print(f"{len(buffer)} calls, budget {budget}")
worst = 0.0
for k in (1, 10, 100):
    theirs = top_auc(buffer, k, True, 100, budget)
    ours = last[f"auc_top{k}"]
    worst = max(worst, abs(ours - theirs))
    print(f"top-{k}: fragflow {ours:.15f}  mol_opt {theirs:.15f}  difference {ours - theirs:.1e}")
sys.exit(0 if worst < 1e-12 else 1)
