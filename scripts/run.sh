#!/usr/bin/env bash
# The main job: installs what is missing, builds fragflow and starts the service with its dashboard
# on embedded defaults: http://127.0.0.1:8080/, the SQLite database and run directories under
# ./fragflow-data. The sEH proxy weights come from --proxy / FRAGFLOW_PROXY, else they are
# downloaded once into the user's cache. Extra arguments go to `fragflow serve` (see --help).
#   scripts/run.sh [--addr 127.0.0.1:8080] [--max-concurrent-runs K] [--token TOKEN] ...
set -euo pipefail
cd "$(dirname "$0")/.."

scripts/bootstrap.sh
cargo build --release --locked
exec target/release/fragflow serve "$@"
