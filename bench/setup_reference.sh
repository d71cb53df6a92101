#!/usr/bin/env bash
# A throwaway virtual environment for the reference proxy benchmark (bench/reference_proxy.py):
# and bench/reference_train.py: PyTorch 2.13 (the full PyPI wheel: importing torch from Python loads its CUDA libraries, about
# 4.7 GB), PyTorch Geometric, RDKit 2022.09 and safetensors from PyPI. Idempotent; prints the environment's python
# on stdout.
set -euo pipefail
VENV="${FRAGFLOW_REFERENCE_VENV:-${XDG_CACHE_HOME:-$HOME/.cache}/fragflow/reference-venv}"
if [[ ! -x "$VENV/bin/python" ]] || ! "$VENV/bin/python" -c 'import torch, torch_geometric, rdkit, safetensors' 2>/dev/null; then
    echo "setting up the reference environment in $VENV" >&2
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install -q torch==2.13.0 torch_geometric==2.6.1 rdkit==2022.9.5 "numpy<2" safetensors >&2
fi
echo "$VENV/bin/python"
