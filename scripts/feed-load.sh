#!/usr/bin/env bash
# What the live view costs the real-time pair: the same soak without the live view and with it
# (the daemon's Foxglove server and one Foxglove WebSocket client on every channel, one
# `subscribe` client of the plane: `controller soak --live-view`), in rounds on the same
# machine. The order alternates from round to round (plain-live, live-plain, ...), so that a
# drift of the machine's load over the invocation does not favour one side.
#
# Per run it prints what the pair measured and what the machine did around it:
#   misses      deadlines missed (ticks skipped: one stall of 7 ms at 1 kHz is 7 misses)
#   stalls      wake-ups late by a period or more (each one stall, whatever its length;
#               from histograms.json's wake-up latency)
#   wake p99/max  the loop's wake-up latency
#   steal_ms    CPU time the hypervisor took from this virtual machine's vCPUs during the run
#               (/proc/stat's steal; 0 on bare metal)
#   cpu_ms      CPU time of the soak's processes (the daemon, its plant, the live clients)
# and at the end each side's totals and the live view's over the plain's. The machine is shared
# and noisy: read the totals over several rounds, not one run, and set the misses beside steal.
# Usage: scripts/feed-load.sh [--duration 60s] [--rounds 3] [--config FILE] [--out DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
duration=60s
rounds=3
config=configs/soak-1khz.toml
out="runs/feed-load-$(date -u +%Y%m%dT%H%M%SZ)"
while [ $# -gt 0 ]; do
  case "$1" in
    --duration) duration=$2; shift 2 ;;
    --rounds) rounds=$2; shift 2 ;;
    --config) config=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    *) echo "feed-load.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
case "$rounds" in ''|*[!0-9]*|0) echo "feed-load.sh: --rounds wants a positive integer, not '$rounds'" >&2; exit 2 ;; esac
cargo build --release --bins -p controller -p plant-sim
mkdir -p "$out"
python3 - "$out" "$config" "$duration" "$rounds" <<'PY'
import json, os, subprocess, sys, time

out, config, duration, rounds = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])

def steal_ticks():
    # /proc/stat's first line: cpu user nice system idle iowait irq softirq steal ...
    with open("/proc/stat") as f:
        fields = f.readline().split()
    return int(fields[8]) if len(fields) > 8 else 0

hz = os.sysconf("SC_CLK_TCK")

def soak(view, where):
    cmd = ["./target/release/controller", "soak", "--config", config, "--duration", duration,
           "--out", where, "--json"]
    if view == "live":
        cmd.append("--live-view")
    steal0 = steal_ticks()
    t0 = time.monotonic()
    with open(f"{where}.json", "w") as stdout:
        proc = subprocess.Popen(cmd, stdout=stdout)
        _, status, usage = os.wait4(proc.pid, 0)
    wall = time.monotonic() - t0
    steal_ms = (steal_ticks() - steal0) * 1000.0 / hz
    # The soak's own CPU and that of the children it waited for (the plant).
    cpu_ms = (usage.ru_utime + usage.ru_stime) * 1000.0
    with open(f"{where}.json") as f:
        rep = json.load(f)
    s = rep["summary"]
    try:
        periods = s["gain_table"]["periods_s"]
        period_us = min(periods) * 1e6
    except (KeyError, TypeError, ValueError):
        period_us = s["period_s"] * 1e6
    stalls = None
    hist = os.path.join(where, "run", "histograms.json")
    if os.path.exists(hist):
        with open(hist) as f:
            buckets = json.load(f)["figures"]["wakeup_latency"]
        stalls = sum(c for v, c in buckets if v >= period_us * 1e3)
    wake = s.get("wake_latency_us") or {}
    return {
        "view": view,
        "ticks": s["ticks"] + s["approach_ticks"],
        "misses": s["missed_deadlines"],
        "stalls": stalls,
        "wake_p99_us": wake.get("p99"),
        "wake_max_us": wake.get("max"),
        "steal_ms": steal_ms,
        "cpu_ms": cpu_ms,
        "wall_s": wall,
        "exit": status,
        "failures": rep.get("failures", []),
        "live_view": rep.get("live_view"),
    }

runs = []
for r in range(rounds):
    order = ("plain", "live") if r % 2 == 0 else ("live", "plain")
    for view in order:
        where = os.path.join(out, f"round{r + 1}-{view}")
        print(f"feed-load: round {r + 1}/{rounds}, {view} ...", file=sys.stderr, flush=True)
        run = soak(view, where)
        run["round"] = r + 1
        runs.append(run)

def num(v, fmt):
    return format(v, fmt) if isinstance(v, (int, float)) else "-"

head = f"{'round':>5} {'view':>6} {'ticks':>7} {'misses':>7} {'stalls':>7} {'wake p99 us':>12} {'wake max us':>12} {'steal ms':>9} {'cpu ms':>8}"
print(head)
for x in runs:
    print(f"{x['round']:>5} {x['view']:>6} {x['ticks']:>7} {x['misses']:>7} {num(x['stalls'], 'd'):>7} "
          f"{num(x['wake_p99_us'], '.1f'):>12} {num(x['wake_max_us'], '.1f'):>12} "
          f"{num(x['steal_ms'], '.0f'):>9} {num(x['cpu_ms'], '.0f'):>8}")

def total(view, key):
    vals = [x[key] for x in runs if x["view"] == view and isinstance(x[key], (int, float))]
    return sum(vals) if vals else None

print()
print(f"{'totals':24}{'without':>12}{'with live view':>16}{'ratio':>8}")
for key, label in [("ticks", "ticks"), ("misses", "deadline misses"), ("stalls", "stalls (late >= T)"),
                   ("steal_ms", "steal (ms)"), ("cpu_ms", "CPU of the pair (ms)")]:
    a, b = total("plain", key), total("live", key)
    ratio = f"{b / a:8.2f}" if a and b is not None else "       -"
    fa = num(a, ".0f") if isinstance(a, float) else str(a)
    fb = num(b, ".0f") if isinstance(b, float) else str(b)
    print(f"{label:24}{fa:>12}{fb:>16}{ratio}")
p99 = {v: sorted(x["wake_p99_us"] for x in runs if x["view"] == v and x["wake_p99_us"] is not None) for v in ("plain", "live")}
med = {v: (p[len(p) // 2] if p else None) for v, p in p99.items()}
if med["plain"] and med["live"]:
    print(f"{'wake-up p99, median (us)':24}{med['plain']:>12.1f}{med['live']:>16.1f}{med['live'] / med['plain']:8.2f}")
for x in runs:
    v = x["live_view"]
    if v:
        print(f"round {x['round']} live view: {v.get('foxglove_messages')} Foxglove messages on "
              f"{v.get('foxglove_channels')} channels, {v.get('subscribe_lines')} subscribe lines "
              f"({v.get('subscribe_missed')} missed)")
added = (total("live", "misses") or 0) - (total("plain", "misses") or 0)
print(f"deadline misses added by the live view over {rounds} round(s): {added} (goal 0)")
for x in runs:
    for f in x["failures"]:
        print(f"round {x['round']} {x['view']}: failure: {f}")
with open(os.path.join(out, "feed-load.json"), "w") as f:
    json.dump({"schema": "robotctl.feed-load.v1", "config": config, "duration": duration,
               "rounds": rounds, "runs": runs}, f, indent=1)
print(f"feed-load: {out}/feed-load.json", file=sys.stderr)
PY
