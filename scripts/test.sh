#!/usr/bin/env bash
# Installs what is missing, then runs every check CI runs: formatting, clippy, all tests, and the
# service against its own OpenAPI document (scripts/schemathesis.sh).
# The golden tests read ../shared/golden beside the checkout, or FRAGFLOW_GOLDEN_DIR.
set -euo pipefail
cd "$(dirname "$0")/.."

scripts/bootstrap.sh
cargo fmt --check
cargo clippy --all-targets --locked -- -D warnings
cargo test --locked "$@"
cargo build --locked
scripts/schemathesis.sh target/debug/fragflow
