#!/usr/bin/env bash
# Installs what fragflow needs on a Debian 12 machine, idempotently: when everything is present it
# only checks and returns in well under a second.
#
#   System packages: RDKit (librdkit-dev, 2022.09) and the Boost headers its headers include, a C++
#   compiler for the cxx bridge.
#   Rust: an existing toolchain with rustfmt and clippy (https://rustup.rs if missing).
set -euo pipefail

APT_PACKAGES=(librdkit-dev libboost-dev libboost-serialization-dev g++ pkg-config)

missing=()
for pkg in "${APT_PACKAGES[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed"; then
        missing+=("$pkg")
    fi
done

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
for tool in rustfmt clippy; do
    if ! cargo "${tool/rustfmt/fmt}" --version >/dev/null 2>&1; then
        if command -v rustup >/dev/null; then
            rustup component add "$tool"
        else
            echo "bootstrap: cargo $tool is missing; install the $tool component" >&2
            exit 1
        fi
    fi
done
