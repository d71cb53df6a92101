#!/usr/bin/env bash
# The paper code's side of the parity comparison (docs/results/paper-code-parity): its own trainer,
# unchanged, through bench/train_paper_code.py (../shared/reference/train_paper_code.py made to
# resume), 400 iterations of 64 molecules on one thread with 0 data-loader workers. Decoupled TSQL alpha = 10 with seeds 1-5 and TB with seeds 1-3
# (seed 0 is unseeded in that code), interleaved so that both methods have seeds early.
#
#   bench/paper_code_runs.sh OUT [PYTHON] [STEPS]
#
# OUT: where each run's directory goes (OUT/dpcl-seedK, OUT/tb-seedK); PYTHON: the reference
# environment's interpreter (../shared/reference/setup.sh builds it; default
# ~/.cache/fragflow-reference/venv/bin/python). Resumable: a run whose metrics.jsonl holds STEPS
# iterations is skipped, one cut off goes on from its last resume file (every 5 iterations), one
# without a resume file (made by the original script) starts again.
# FRAGFLOW_PAPER_RUNS="tb-seed1 dpcl-seed2" picks runs of that list (in its order), e.g. one per free core.
set -euo pipefail
out=${1:?usage: paper_code_runs.sh OUT [PYTHON] [STEPS]}
python=${2:-$HOME/.cache/fragflow-reference/venv/bin/python}
steps=${3:-400}
here=$(cd "$(dirname "$0")" && pwd)
trainer=${FRAGFLOW_REFERENCE_TRAINER:-$here/train_paper_code.py}
[ -x "$python" ] || { echo "paper_code_runs.sh: no reference interpreter at $python (run ../shared/reference/setup.sh)" >&2; exit 1; }
[ -f "$trainer" ] || { echo "paper_code_runs.sh: no $trainer (set FRAGFLOW_REFERENCE_TRAINER)" >&2; exit 1; }
mkdir -p "$out"
all="dpcl-seed1 tb-seed1 dpcl-seed2 tb-seed2 dpcl-seed3 tb-seed3 dpcl-seed4 dpcl-seed5"
runs=${FRAGFLOW_PAPER_RUNS:-$all}
for run in $runs; do
  case " $all " in
    *" $run "*) ;;
    *) echo "paper_code_runs.sh: no run $run (the runs: $all)" >&2; exit 1 ;;
  esac
  dir=$out/$run
  if [ -f "$dir/metrics.jsonl" ] && [ "$(wc -l < "$dir/metrics.jsonl")" -ge "$steps" ]; then
    echo "paper_code_runs.sh: $run has $steps iterations; skipped" >&2
    continue
  fi
  seed=${run##*-seed}
  case $run in
    dpcl-*) method=(--algo TSQL --decoupled --alpha 10) ;;
    tb-*) method=(--algo TB) ;;
  esac
  [ -f "$dir/resume.pt" ] || rm -rf "$dir" "$dir.log"
  echo "paper_code_runs.sh: $run: $python $trainer ${method[*]} --steps $steps --seed $seed --workers 0 --threads 1 --out $dir" >&2
  start=$(date +%s)
  "$python" "$trainer" "${method[@]}" --steps "$steps" --seed "$seed" --workers 0 --threads 1 --out "$dir" \
    >> "$dir.log" 2>&1
  echo "paper_code_runs.sh: $run done in $(( $(date +%s) - start )) s" >&2
done
