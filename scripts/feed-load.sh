#!/usr/bin/env bash
# What the live view costs the real-time pair: the same soak twice in one invocation, back to
# back on the same machine — without the live view, then with it (the daemon's Foxglove server
# and one Foxglove WebSocket client on every channel, one `subscribe` client of the plane,
# `controller soak --live-view`). Prints each run's deadline misses and wake-up latency, and
# the second over the first (the goal: no deadline miss added). The machine is shared and
# noisy: read the ratio, not the absolute figures, and run it more than once.
# Usage: scripts/feed-load.sh [--duration 60s] [--config FILE] [--out DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
duration=60s
config=configs/soak-1khz.toml
out="runs/feed-load-$(date -u +%Y%m%dT%H%M%SZ)"
while [ $# -gt 0 ]; do
  case "$1" in
    --duration) duration=$2; shift 2 ;;
    --config) config=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    *) echo "feed-load.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
cargo build --release --bins -p controller -p plant-sim
mkdir -p "$out"
for view in plain live; do
  extra=()
  [ "$view" = live ] && extra=(--live-view)
  ./target/release/controller soak --config "$config" --duration "$duration" \
    --out "$out/$view" --json "${extra[@]}" > "$out/$view.json" || true
done
python3 - "$out" <<'PY'
import json, sys
out = sys.argv[1]
r = {v: json.load(open(f"{out}/{v}.json")) for v in ("plain", "live")}
def fig(rep, k):
    w = rep["summary"].get("wake_latency_us") or {}
    return w.get(k)
print(f"{'':24}{'without':>12}{'with live view':>16}{'ratio':>8}")
for name, get in [
    ("ticks", lambda s: s["summary"]["ticks"] + s["summary"]["approach_ticks"]),
    ("deadline misses", lambda s: s["summary"]["missed_deadlines"]),
    ("wake-up p50 (us)", lambda s: fig(s, "p50")),
    ("wake-up p99 (us)", lambda s: fig(s, "p99")),
    ("wake-up max (us)", lambda s: fig(s, "max")),
]:
    a, b = get(r["plain"]), get(r["live"])
    ok = isinstance(a, (int, float)) and isinstance(b, (int, float))
    ratio = f"{b / a:8.2f}" if ok and a else "       -"
    print(f"{name:24}{str(a):>12}{str(b):>16}{ratio}")
v = r["live"].get("live_view") or {}
print(f"live view: {v.get('foxglove_messages')} Foxglove messages on {v.get('foxglove_channels')} channels, "
      f"{v.get('subscribe_lines')} subscribe lines ({v.get('subscribe_missed')} missed)")
added = r["live"]["summary"]["missed_deadlines"] - r["plain"]["summary"]["missed_deadlines"]
print(f"deadline misses added by the live view: {added} (goal 0)")
for v in ("plain", "live"):
    for f in r[v]["failures"]:
        print(f"{v}: failure: {f}")
PY
