#!/usr/bin/env bash
# Sets up a fresh machine for radio-vipe and builds the release binaries.
#
#   scripts/setup.sh            install what the project needs, then build rvipe and rvipe-bench
#   scripts/setup.sh --deps     install only (what the tests need), no release build
#
# Idempotent: installed pieces are detected and skipped. Needs only the Rust toolchain
# (cargo) and the package registries; nothing is downloaded from anywhere else.
set -euo pipefail
cd "$(dirname "$0")/.."

say() { printf 'setup: %s\n' "$*" >&2; }

if ! command -v cargo >/dev/null 2>&1; then
    say "cargo not found: install the Rust toolchain (rustup) first"
    exit 1
fi
for component in rustfmt clippy; do
    if ! cargo "${component/rustfmt/fmt}" --version >/dev/null 2>&1; then
        if command -v rustup >/dev/null 2>&1; then
            say "adding rustup component $component"
            rustup component add "$component"
        else
            say "cargo $component missing and rustup unavailable"
            exit 1
        fi
    fi
done

# The foundation needs no system or Python packages; later capabilities (V4L2 capture,
# ONNX Runtime, the text encoder) add their installs here.

if [ "${1:-}" = "--deps" ]; then
    say "dependencies ready"
    exit 0
fi

say "building release binaries (rvipe, rvipe-bench)"
cargo build --release --locked -p rvipe -p rvipe-bench
say "ready: ./target/release/rvipe --help"
