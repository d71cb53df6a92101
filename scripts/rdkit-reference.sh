#!/usr/bin/env bash
# Python RDKit's values of the built-in reward components on the golden molecules, for
# tests/descriptors.rs: RDKit 2022.09 from PyPI (the series of Debian's librdkit-dev that fragflow
# links) in a throwaway virtual environment in the user's cache, running scripts/rdkit_descriptors.py.
# Part of the README's test command (scripts/test.sh), which passes the output to the tests as
# FRAGFLOW_RDKIT_REFERENCE.
#
#   scripts/rdkit-reference.sh OUT.jsonl [MOLECULES.jsonl]
#   scripts/rdkit-reference.sh --python      # only set up the environment and print its python
#                                            # (bench/setup_rdkit_reference.sh, for bench objective)
#
# MOLECULES defaults to FRAGFLOW_GOLDEN_DIR/seh_proxy_sample.jsonl (or ../shared/golden's).
set -euo pipefail
cd "$(dirname "$0")/.."

out="${1:?usage: scripts/rdkit-reference.sh OUT.jsonl [MOLECULES.jsonl] | --python}"
molecules="${2:-${FRAGFLOW_GOLDEN_DIR:-../shared/golden}/seh_proxy_sample.jsonl}"
VERSION=2022.9.5
# Its wheels were built against NumPy 1 and do not import under NumPy 2.
NUMPY="numpy<2"
VENV="${XDG_CACHE_HOME:-$HOME/.cache}/fragflow/rdkit-$VERSION"
if [[ ! -f "$VENV/installed" ]]; then
    echo "rdkit-reference: installing rdkit $VERSION into $VENV" >&2
    rm -rf "$VENV"
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install -q "rdkit==$VERSION" "$NUMPY" >&2
    touch "$VENV/installed"
fi
if [[ "$out" == "--python" ]]; then
    echo "$VENV/bin/python"
    exit 0
fi
"$VENV/bin/python" scripts/rdkit_descriptors.py "$molecules" "$out"
