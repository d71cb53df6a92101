#!/usr/bin/env bash
# A throwaway virtual environment for the reference control benchmark (bench/reference_control.py):
# JAX on the CPU, optax, and dm_control 1.0.52 with mujoco 4.0.1 (the versions of the golden
# episodes) from PyPI. Idempotent; prints the environment's python on stdout.
set -euo pipefail
VENV="${FRAGFLOW_CONTROL_REFERENCE_VENV:-${XDG_CACHE_HOME:-$HOME/.cache}/fragflow/control-reference-venv}"
if [[ ! -x "$VENV/bin/python" ]] || ! "$VENV/bin/python" -c 'import jax, optax, dm_control, mujoco' 2>/dev/null; then
    echo "setting up the reference control environment in $VENV" >&2
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install -q "jax[cpu]==0.10.2" "optax==0.2.9" dm_control==1.0.52 mujoco==4.0.1 >&2
fi
echo "$VENV/bin/python"
