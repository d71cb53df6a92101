#!/usr/bin/env bash
# Installs what is missing, then runs every check CI runs: formatting, clippy, all tests (the
# service's on SQLite and on PostgreSQL), and the service against its own OpenAPI document
# (scripts/schemathesis.sh).
# The golden tests read ../shared/golden beside the checkout, or FRAGFLOW_GOLDEN_DIR.
set -euo pipefail
cd "$(dirname "$0")/.."

scripts/bootstrap.sh --tests
cargo fmt --all --check
cargo clippy --workspace --all-targets --locked -- -D warnings
cargo test --workspace --locked "$@"
# The service tests again on PostgreSQL (a throwaway server in a temporary directory; the store's
# unit tests above ran on both engines already).
FRAGFLOW_TEST_DB=postgres cargo test --locked --test server --test server_api --test compare "$@"
cargo build --locked --profile test
scripts/schemathesis.sh target/debug/fragflow
