#!/usr/bin/env bash
# Installs what fragflow needs on a Debian 12 machine, idempotently: when everything is present it
# only checks and returns in well under a second.
#
#   System packages: RDKit (librdkit-dev, 2022.09; rdkit-data for the SA score's fragment table) and
#   the Boost headers its headers include, a C++ compiler for the cxx bridge, the font the plots embed
#   (DejaVu Sans); npm (Debian's, unless one is installed already). With --tests also Debian's Chromium and chromedriver for the dashboard's
#   browser test (tests/dashboard.rs) and PostgreSQL (the service tests' second engine).
#   The dashboard's front-end libraries (uPlot): `npm ci` from web/package-lock.json into
#   web/node_modules, which the build embeds into the binary; again only when the lockfile changed.
#   Rust: an existing toolchain, with rustfmt and clippy for --tests (https://rustup.rs if missing).
#   libtorch 2.13 (for tch 0.26): the PyPI torch wheel, installed once into a virtual environment in
#   the user's cache and linked into the checkout as .libtorch (read by .cargo/config.toml). With a
#   GPU (nvidia-smi present) the full CUDA wheel is installed; otherwise only the CPU part and the two
#   CUDA runtime libraries that libtorch_cpu.so itself links against (1.2 GB instead of 4.7 GB).
#   MuJoCo 4.0.1 and dm_control 1.0.52's task files, from the same registry, linked as .mujoco.
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PACKAGES=(librdkit-dev rdkit-data libboost-dev libboost-serialization-dev g++ pkg-config python3
    python3-venv fonts-dejavu-core)
# What only the tests need (`--tests`, as scripts/test.sh passes): the browser for the dashboard's
# test and `ss` (iproute2) to count its connections, a PostgreSQL server that the service tests
# start in a temporary directory, and Slurm (slurmctld + slurmd) for the one-node cluster of
# tests/slurm.rs.
TEST_PACKAGES=(chromium chromium-driver iproute2 postgresql slurm-wlm)
if [[ "${1:-}" == "--tests" ]]; then
    APT_PACKAGES+=("${TEST_PACKAGES[@]}")
fi
TORCH_VERSION=2.13.0
TORCH_VENV="${XDG_CACHE_HOME:-$HOME/.cache}/fragflow/libtorch-$TORCH_VERSION"

missing=()
for pkg in "${APT_PACKAGES[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed"; then
        missing+=("$pkg")
    fi
done
# Any npm will do (a NodeSource nodejs ships its own; Debian's npm package would conflict with it).
command -v npm >/dev/null || missing+=(npm)

if ((${#missing[@]} > 0)); then
    echo "bootstrap: installing ${missing[*]}" >&2
    SUDO=""
    if [[ $(id -u) -ne 0 ]]; then
        command -v sudo >/dev/null || { echo "bootstrap: need root or sudo to install ${missing[*]}" >&2; exit 1; }
        SUDO="sudo"
    fi
    export DEBIAN_FRONTEND=noninteractive
    $SUDO apt-get update -qq
    $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

if ! command -v cargo >/dev/null; then
    echo "bootstrap: no Rust toolchain found; install one with rustup (https://rustup.rs), then re-run" >&2
    exit 1
fi
# The checks need rustfmt and clippy; a build does not (the rust image has a minimal toolchain).
rust_tools=()
[[ "${1:-}" == "--tests" ]] && rust_tools=(rustfmt clippy)
for tool in "${rust_tools[@]}"; do
    if ! cargo "${tool/rustfmt/fmt}" --version >/dev/null 2>&1; then
        if command -v rustup >/dev/null; then
            rustup component add "$tool"
        else
            echo "bootstrap: cargo $tool is missing; install the $tool component" >&2
            exit 1
        fi
    fi
done

# libtorch from the torch wheel.
site_packages() { "$TORCH_VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])'; }
if [[ ! -x "$TORCH_VENV/bin/python" ]] || [[ ! -f "$(site_packages)/torch/lib/libtorch_cpu.so" ]]; then
    echo "bootstrap: installing libtorch $TORCH_VERSION (PyPI torch wheel) into $TORCH_VENV" >&2
    python3 -m venv "$TORCH_VENV"
    if command -v nvidia-smi >/dev/null 2>&1; then
        "$TORCH_VENV/bin/pip" install -q "torch==$TORCH_VERSION"
    else
        "$TORCH_VENV/bin/pip" install -q --no-deps "torch==$TORCH_VERSION" \
            nvidia-cuda-runtime==13.0.96 nvidia-cuda-cupti==13.0.85
    fi
fi
torch_dir="$(site_packages)/torch"
if [[ "$(readlink .libtorch 2>/dev/null)" != "$torch_dir" ]]; then
    ln -sfn "$torch_dir" .libtorch
fi

# MuJoCo 4.0.1 and dm_control 1.0.52 (continuous control): the build compiles against the mujoco
# wheel's headers and links its libmujoco.so.4.0.1, and the tasks load dm_control's MJCF files. Only
# the wheels' files are needed (nothing imports them from Python), so they go without their
# dependencies into a folder of the user's cache, linked into the checkout as .mujoco.
MUJOCO_VERSION=4.0.1
DM_CONTROL_VERSION=1.0.52
MUJOCO_SITE="${XDG_CACHE_HOME:-$HOME/.cache}/fragflow/mujoco-$MUJOCO_VERSION-dm_control-$DM_CONTROL_VERSION"
if [[ ! -f "$MUJOCO_SITE/mujoco/libmujoco.so.$MUJOCO_VERSION" || ! -f "$MUJOCO_SITE/dm_control/suite/cartpole.xml" ]]; then
    echo "bootstrap: installing MuJoCo $MUJOCO_VERSION and dm_control $DM_CONTROL_VERSION's task files into $MUJOCO_SITE" >&2
    rm -rf "$MUJOCO_SITE.partial"
    "$TORCH_VENV/bin/pip" install -q --no-deps --target "$MUJOCO_SITE.partial" \
        "mujoco==$MUJOCO_VERSION" "mujoco-core==$MUJOCO_VERSION" "dm-control==$DM_CONTROL_VERSION"
    rm -rf "$MUJOCO_SITE"
    mv "$MUJOCO_SITE.partial" "$MUJOCO_SITE"
fi
if [[ "$(readlink .mujoco 2>/dev/null)" != "$MUJOCO_SITE" ]]; then
    ln -sfn "$MUJOCO_SITE" .mujoco
fi

# The dashboard's libraries: npm records what it installed in node_modules/.package-lock.json.
if [[ ! -f web/node_modules/.package-lock.json || web/package-lock.json -nt web/node_modules/.package-lock.json ]]; then
    echo "bootstrap: installing the dashboard's libraries (npm ci in web/)" >&2
    npm ci --prefix web --no-audit --no-fund --loglevel=error >/dev/null
fi
