#!/usr/bin/env bash
# The main job (until the service lands): installs what is missing, builds fragflow, samples molecules
# with the uniform random policy of the fragment MDP and assembles them back into canonical SMILES.
#   scripts/run.sh [N]   (default 100 molecules; output: runs/random.jsonl and runs/assembled.jsonl)
set -euo pipefail
cd "$(dirname "$0")/.."

scripts/bootstrap.sh
cargo build --release --locked
n=${1:-100}
mkdir -p runs
target/release/fragflow random -n "$n" --seed 0 >runs/random.jsonl
target/release/fragflow assemble --input runs/random.jsonl >runs/assembled.jsonl
echo "sampled $n molecules: runs/random.jsonl; assembled: runs/assembled.jsonl" >&2
head -n 5 runs/assembled.jsonl | cut -c1-160
