#!/usr/bin/env bash
# The environment of bench/reference_objective.py: Python RDKit 2022.09, the one tests/descriptors.rs
# compares with (scripts/rdkit-reference.sh makes it); prints its python.
set -euo pipefail
exec "$(dirname "$0")/../scripts/rdkit-reference.sh" --python
