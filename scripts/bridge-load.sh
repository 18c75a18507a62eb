#!/usr/bin/env bash
# What the fleet bridge costs a real-time pair, and what a status costs across it:
#  1. the soak (configs/soak-1khz.toml, 1 kHz) without a bridge and with one serving it (a
#     bridge on loopback, `--allow-insecure`, and a `robotctl-bridge watch` client subscribed
#     to everything it publishes), in rounds whose order alternates (plain-bridge,
#     bridge-plain, ...): each run's deadline misses, stalls (wake-ups late by a period or
#     more), steal time, and the bridge's CPU (its utime + stime over the run's wall time);
#  2. `status` round trips through the bridge (Zenoh query -> bridge -> daemon socket) and, in
#     the same run, straight to the daemon's socket: p50/p99 and their ratios.
# The goals: no deadline miss added, under 1 % of a CPU per pair at the default decimation.
# The machine is shared and noisy: read the totals over the rounds, with the steal beside them.
# Usage: scripts/bridge-load.sh [--duration 60s] [--rounds 2] [--count 500] [--out DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
duration=60s
rounds=2
count=500
config=configs/soak-1khz.toml
out="runs/bridge-load-$(date -u +%Y%m%dT%H%M%SZ)"
while [ $# -gt 0 ]; do
  case "$1" in
    --duration) duration=$2; shift 2 ;;
    --rounds) rounds=$2; shift 2 ;;
    --count) count=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    *) echo "bridge-load.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
case "$rounds" in ''|*[!0-9]*|0) echo "bridge-load.sh: --rounds wants a positive integer, not '$rounds'" >&2; exit 2 ;; esac
cargo build --release --bins -p controller -p plant-sim -p robotctl-bridge
mkdir -p "$out"
# Its own socket directory: the bridge serves the pairs of this script only.
export XDG_RUNTIME_DIR
XDG_RUNTIME_DIR=$(mktemp -d)
trap 'rm -rf "$XDG_RUNTIME_DIR"' EXIT
python3 - "$out" "$config" "$duration" "$rounds" "$count" <<'PY'
import json, os, signal, socket, subprocess, sys, time

out, config, duration, rounds, count = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5])
bin_dir = "./target/release"
hz = os.sysconf("SC_CLK_TCK")
host = f"bench-{os.getpid()}"

def free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p

port = free_port()
scouting = "scouting: { multicast: { enabled: false }, gossip: { enabled: false } }"
bridge_cfg = os.path.join(out, "bridge.json5")
client_cfg = os.path.join(out, "client.json5")
with open(bridge_cfg, "w") as f:
    f.write(f'{{ mode: "peer", listen: {{ endpoints: ["tcp/127.0.0.1:{port}"] }}, connect: {{ endpoints: [] }}, {scouting} }}\n')
with open(client_cfg, "w") as f:
    f.write(f'{{ mode: "peer", listen: {{ endpoints: [] }}, connect: {{ endpoints: ["tcp/127.0.0.1:{port}"] }}, {scouting} }}\n')

def steal_ticks():
    with open("/proc/stat") as f:
        fields = f.readline().split()
    return int(fields[8]) if len(fields) > 8 else 0

def cpu_s(pid):
    # /proc/<pid>/stat: utime and stime are fields 14 and 15 (after the command in parentheses).
    with open(f"/proc/{pid}/stat") as f:
        rest = f.read().rsplit(")", 1)[1].split()
    return (int(rest[11]) + int(rest[12])) / hz

def start_bridge(tag):
    log = open(os.path.join(out, f"{tag}-bridge.log"), "w")
    b = subprocess.Popen([f"{bin_dir}/robotctl-bridge", "serve", "--allow-insecure", "--host", host,
                          "--zenoh-config", bridge_cfg], stdout=subprocess.DEVNULL, stderr=log)
    w = subprocess.Popen([f"{bin_dir}/robotctl-bridge", "watch", "--count-only", "--zenoh-config", client_cfg],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    time.sleep(1.0)
    return b, w

def stop(p):
    p.send_signal(signal.SIGINT)
    try:
        return p.communicate(timeout=10)[0]
    except subprocess.TimeoutExpired:
        p.kill()
        return p.communicate()[0]

def soak_run(view, where):
    try:
        return soak(view, where)
    except Exception as e:  # one failed run is reported, the others kept
        return {"view": view, "ticks": 0, "misses": 0, "stalls": None, "wake_p99_us": None,
                "steal_ms": 0.0, "bridge_cpu_percent": None, "messages_watched": None, "wall_s": 0.0,
                "failures": [f"the run failed: {e!r}"]}

def soak(view, where):
    bridge = watcher = None
    if view == "bridge":
        bridge, watcher = start_bridge(os.path.basename(where))
        cpu0 = cpu_s(bridge.pid)
    steal0 = steal_ticks()
    t0 = time.monotonic()
    with open(f"{where}.json", "w") as stdout:
        subprocess.run([f"{bin_dir}/controller", "soak", "--config", config, "--duration", duration,
                        "--out", where, "--json"], stdout=stdout)
    wall = time.monotonic() - t0
    steal_ms = (steal_ticks() - steal0) * 1000.0 / hz
    bridge_cpu = watched = None
    if bridge:
        bridge_cpu = (cpu_s(bridge.pid) - cpu0) / wall * 100.0
        stop(bridge)
        text = stop(watcher) or "{}"
        if not text.strip():
            text = "{}"
        try:
            watched = sum(json.loads(text.strip().splitlines()[-1]).values())
        except (ValueError, IndexError):
            watched = None
    with open(f"{where}.json") as f:
        rep = json.load(f)
    if bridge and not watched:
        rep.setdefault("failures", []).append("the watch client received nothing: the bridge did not serve the soak")
    s = rep["summary"]
    period_us = min(s["gain_table"]["periods_s"]) * 1e6
    stalls = None
    hist = os.path.join(where, "run", "histograms.json")
    if os.path.exists(hist):
        with open(hist) as f:
            stalls = sum(c for v, c in json.load(f)["figures"]["wakeup_latency"] if v >= period_us * 1e3)
    return {"view": view, "ticks": s["ticks"] + s["approach_ticks"], "misses": s["missed_deadlines"],
            "stalls": stalls, "wake_p99_us": (s.get("wake_latency_us") or {}).get("p99"),
            "steal_ms": steal_ms, "bridge_cpu_percent": bridge_cpu, "messages_watched": watched,
            "wall_s": wall, "failures": rep.get("failures", [])}

runs = []
for r in range(rounds):
    for view in (("plain", "bridge") if r % 2 == 0 else ("bridge", "plain")):
        print(f"bridge-load: round {r + 1}/{rounds}, {view} ...", file=sys.stderr, flush=True)
        x = soak_run(view, os.path.join(out, f"round{r + 1}-{view}"))
        x["round"] = r + 1
        runs.append(x)

def num(v, fmt):
    return format(v, fmt) if isinstance(v, (int, float)) else "-"

print(f"{'round':>5} {'view':>7} {'ticks':>7} {'misses':>7} {'stalls':>7} {'wake p99 us':>12} {'steal ms':>9} {'bridge CPU %':>13} {'watched':>8}")
for x in runs:
    print(f"{x['round']:>5} {x['view']:>7} {x['ticks']:>7} {x['misses']:>7} {num(x['stalls'], 'd'):>7} "
          f"{num(x['wake_p99_us'], '.1f'):>12} {num(x['steal_ms'], '.0f'):>9} "
          f"{num(x['bridge_cpu_percent'], '.2f'):>13} {num(x['messages_watched'], 'd'):>8}")
tot = lambda v, k: sum(x[k] or 0 for x in runs if x["view"] == v)
print(f"deadline misses: {tot('plain', 'misses')} without the bridge, {tot('bridge', 'misses')} with it "
      f"(added: {tot('bridge', 'misses') - tot('plain', 'misses')}, goal 0); stalls {tot('plain', 'stalls')} / {tot('bridge', 'stalls')}; "
      f"steal {tot('plain', 'steal_ms'):.0f} / {tot('bridge', 'steal_ms'):.0f} ms")
cpus = [x["bridge_cpu_percent"] for x in runs if x["bridge_cpu_percent"] is not None]
if cpus:
    print(f"bridge CPU per pair: {sum(cpus) / len(cpus):.2f} % of one CPU (goal < 1 %)")

# 2. Status latency across the bridge, against the socket, on a pair that waits for arm.
instance = f"bench-lat-{os.getpid()}"
lat_dir = os.path.join(out, "latency")
daemon = subprocess.Popen([f"{bin_dir}/controller", "launch", "--config", "configs/default.toml", "--instance", instance,
                           "--wait", "--stay", "--out", lat_dir, "--plant-bin", f"{bin_dir}/plant-sim"],
                          stdout=subprocess.DEVNULL, stderr=open(os.path.join(out, "latency-daemon.log"), "w"))
bridge, watcher = start_bridge("latency")
latency = None
try:
    # Served: the pair's status answers through the bridge.
    for _ in range(120):
        p = subprocess.run([f"{bin_dir}/robotctl-bridge", "ctl", "--json", "--timeout", "2s", "--zenoh-config",
                            client_cfg, f"{host}/{instance}", "status"], capture_output=True, text=True)
        if p.returncode == 0:
            break
        time.sleep(0.5)
    p = subprocess.run([f"{bin_dir}/robotctl-bridge", "latency", "--count", str(count), "--zenoh-config", client_cfg,
                        f"{host}/{instance}"], capture_output=True, text=True)
    if p.returncode == 0:
        latency = json.loads(p.stdout)
    else:
        print(f"status latency failed: {p.stderr.strip()}", file=sys.stderr)
finally:
    stop(watcher)
    stop(bridge)
    subprocess.run([f"{bin_dir}/controller", "ctl", "--instance", instance, "stop"], capture_output=True)
    try:
        daemon.wait(timeout=30)
    except subprocess.TimeoutExpired:
        daemon.kill()
if latency and latency["through_bridge_us"]["p50"] is not None and latency["direct_us"]["p50"] is not None:
    b, d = latency["through_bridge_us"], latency["direct_us"]
    print(f"status round trip ({b['count']} each): through the bridge p50 {b['p50']:.0f} us p99 {b['p99']:.0f} us; "
          f"the socket directly p50 {d['p50']:.0f} us p99 {d['p99']:.0f} us; ratios p50 {latency['p50_ratio']:.2f} p99 {latency['p99_ratio']:.2f}"
          f" (not counted: {latency['refused'] or 'none'})")
else:
    print("status latency: the bridge never answered (see latency-bridge.log)")
for x in runs:
    for f in x["failures"]:
        print(f"round {x['round']} {x['view']}: failure: {f}")
with open(os.path.join(out, "bridge-load.json"), "w") as f:
    json.dump({"schema": "robotctl.bridge-load.v1", "config": config, "duration": duration, "rounds": rounds,
               "runs": runs, "status_latency": latency}, f, indent=1)
print(f"bridge-load: {out}/bridge-load.json", file=sys.stderr)
PY
