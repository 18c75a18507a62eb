#!/usr/bin/env bash
# The latency/jitter test of the real-time loop on this machine, against cyclictest where it is
# installed (Debian: apt-get install rt-tests). Builds release binaries first.
# The loop runs without and with a spin before each deadline ([controller.rt] spin; --spin,
# default the config's spin, else 30us; --spin 0s for the first run only).
# Usage: scripts/jitter-test.sh [--period 1ms] [--duration 60s] [--out DIR] [--cpu N] [--config FILE] [--spin 30us]
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --bins -p controller -p plant-sim
args=("$@")
has() { for a in "${args[@]}"; do case "$a" in "$1"|"$1"=*) return 0 ;; esac; done; return 1; }
has --config || args=(--config configs/default.toml "${args[@]}")
has --out || args=(--out "runs/jitter-$(date -u +%Y%m%dT%H%M%SZ)" "${args[@]}")
exec "${CARGO_TARGET_DIR:-target}/release/controller" jitter-test "${args[@]}"
