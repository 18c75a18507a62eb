#!/usr/bin/env bash
# Build both binaries (release) and launch a controller+plant pair.
# Usage: scripts/launch.sh [--config FILE] [other `controller launch` flags]
# Without --config it runs configs/default.toml.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --bins -p controller -p plant-sim
args=("$@")
has_config=0
for a in "${args[@]}"; do
  case "$a" in --config|--config=*) has_config=1 ;; esac
done
if [ "$has_config" = 0 ]; then
  args=(--config configs/default.toml "${args[@]}")
fi
exec "${CARGO_TARGET_DIR:-target}/release/controller" launch "${args[@]}"
