#!/usr/bin/env bash
# Does lock-step predict real time? `controller fidelity --no-noise` RUNS times (default 5) on
# the default config at 10 ms and at 1 ms and on the soak config at 1 ms, in release; prints each
# run's max ratio (the largest real-time - lock-step difference at the samples of the motion over
# the lock-step run's largest tracking error) and how many runs met the goal (0.10 at 10 ms,
# 0.25 at 1 ms). The runs are kept under runs/fidelity-check-<UTC>/.
set -euo pipefail
cd "$(dirname "$0")/.."
runs="${1:-5}"
cargo build --release -p controller -p plant-sim
bin="${CARGO_TARGET_DIR:-target}/release/controller"
root="runs/fidelity-check-$(date -u +%Y%m%dT%H%M%SZ)"
mkdir -p "$root"
check() {
  local name="$1" config="$2" period="$3" goal="$4" pass=0 ratios=()
  for i in $(seq 1 "$runs"); do
    local dir="$root/$name-$i"
    "$bin" fidelity --config "$config" --period "$period" --no-noise --out "$dir" \
      --instance "fidelity-check-$$-$name-$i" > "$dir.txt" 2> "$dir.log" || {
      echo "$name run $i failed: see $dir.log"; ratios+=(failed); continue; }
    local r
    r=$(grep -o '"max_ratio": *[0-9.eE+-]*' "$dir/fidelity.json" | head -1 | sed 's/.*: *//')
    ratios+=("$r")
    if awk -v r="$r" -v g="$goal" 'BEGIN { exit !(r <= g) }'; then pass=$((pass + 1)); fi
  done
  echo "$name (period $period, goal <= $goal): ratios ${ratios[*]}; $pass of $runs met the goal"
}
check default-10ms configs/default.toml 10ms 0.10
check default-1ms configs/default.toml 1ms 0.25
check soak-1ms configs/soak-1khz.toml 1ms 0.25
echo "runs in $root"
