#!/usr/bin/env bash
# Installs what is missing, then runs every check CI runs: formatting, clippy, all tests (the
# service's on SQLite and on PostgreSQL; the reward components against Python RDKit, whose values
# scripts/rdkit-reference.sh computes first, and the example command scorer in its environment), and the service against its own OpenAPI document
# (scripts/schemathesis.sh).
# Every check runs even when an earlier one fails (and every test file, with --no-fail-fast), so one
# report shows everything that failed; the script then exits non-zero and names the failed checks.
# The golden tests read ../shared/golden beside the checkout, or FRAGFLOW_GOLDEN_DIR.
set -euo pipefail
cd "$(dirname "$0")/.."

scripts/bootstrap.sh --tests

# check CMD...: runs CMD, records it in `failed` if it fails, and never stops the script.
failed=()
check() {
    echo "test.sh: $*" >&2
    "$@" || failed+=("$*")
}
# Python RDKit's values of the reward components, for tests/descriptors.rs.
reference_dir="$(mktemp -d)"
trap 'rm -rf "$reference_dir"' EXIT
if scripts/rdkit-reference.sh "$reference_dir/rdkit.jsonl"; then
    export FRAGFLOW_RDKIT_REFERENCE="$reference_dir/rdkit.jsonl"
    # The same environment runs the example command scorer (tests/scorers.rs).
    FRAGFLOW_RDKIT_PYTHON="$(scripts/rdkit-reference.sh --python)"
    export FRAGFLOW_RDKIT_PYTHON
else
    failed+=("scripts/rdkit-reference.sh (tests/descriptors.rs fails without it)")
fi
check cargo fmt --all --check
check cargo clippy --workspace --all-targets --locked -- -D warnings
check cargo test --workspace --locked --no-fail-fast "$@"
# The service tests again on PostgreSQL (a throwaway server in a temporary directory; the store's
# unit tests above ran on both engines already).
check env FRAGFLOW_TEST_DB=postgres cargo test --locked --no-fail-fast --test server --test server_api --test compare --test hostile_use "$@"
# schemathesis needs the binary that the tests built; without it, its failure would say nothing new.
if cargo build --locked --profile test; then
    check scripts/schemathesis.sh target/debug/fragflow
else
    failed+=("cargo build --locked --profile test (schemathesis not run)")
fi

if ((${#failed[@]} > 0)); then
    echo "test.sh: FAILED: ${#failed[@]} check(s):" >&2
    printf '  %s\n' "${failed[@]}" >&2
    exit 1
fi
echo "test.sh: every check passed" >&2
