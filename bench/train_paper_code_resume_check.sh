#!/usr/bin/env bash
# Checks that bench/train_paper_code.py resumes exactly: one run of STEPS iterations straight through,
# and one cut off after 2 iterations with a half-written third (a line in each JSONL file past the
# resume file, as a kill between writing an iteration and saving it leaves), then resumed to STEPS.
# Every iteration's metrics (but its timings) and every sampled molecule must be equal.
#
#   bench/train_paper_code_resume_check.sh [PYTHON] [ALGO] [STEPS]
#
# PYTHON: the reference environment's interpreter (default ~/.cache/fragflow-reference/venv/bin/python);
# ALGO: TSQL (decoupled, alpha 10; the default) or TB; STEPS: default 5.
set -euo pipefail
python=${1:-$HOME/.cache/fragflow-reference/venv/bin/python}
algo=${2:-TSQL}
steps=${3:-5}
here=$(cd "$(dirname "$0")" && pwd)
[ -x "$python" ] || { echo "train_paper_code_resume_check.sh: no reference interpreter at $python (run ../shared/reference/setup.sh)" >&2; exit 1; }
case $algo in
  TSQL) method=(--algo TSQL --decoupled --alpha 10) ;;
  TB) method=(--algo TB) ;;
  *) echo "train_paper_code_resume_check.sh: ALGO is TSQL or TB, not $algo" >&2; exit 1 ;;
esac
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
run() { "$python" "$here/train_paper_code.py" "${method[@]}" --seed 1 --workers 0 --threads 1 --checkpoint-every 2 "$@" > /dev/null; }
run --steps "$steps" --out "$work/straight"
run --steps 2 --out "$work/resumed"
for f in metrics samples; do echo '{"step": 3, "half-written": true}' >> "$work/resumed/$f.jsonl"; done
run --steps "$steps" --out "$work/resumed"
"$python" - "$work/straight" "$work/resumed" "$steps" <<'PY'
import json, sys
straight, resumed, steps = sys.argv[1], sys.argv[2], int(sys.argv[3])
def read(d, f, drop=()):
    return [{k: v for k, v in json.loads(l).items() if k not in drop} for l in open(f"{d}/{f}.jsonl")]
for f, drop in (("metrics", ("sample_s", "learn_s")), ("samples", ())):
    a, b = read(straight, f, drop), read(resumed, f, drop)
    if len(a) != steps or len(b) != steps:
        sys.exit(f"{f}.jsonl: {len(a)} iterations straight, {len(b)} resumed, expected {steps}")
    for x, y in zip(a, b):
        if x != y:
            sys.exit(f"{f}.jsonl differs at iteration {x['step']}:\n straight {x}\n resumed  {y}")
print(f"resumed run equals the straight one: {steps} iterations, every metric and molecule")
PY
