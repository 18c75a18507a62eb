#!/usr/bin/env bash
# The control plane's load against the loops (issue 21, item 7). Runs the default pair in real
# time twice in this one run, each held after its motion (--stay) at --period for --duration:
# once quiet, once under a `stats` flood (`controller plane-flood`, a test tool: --connections
# opened at once, --rate requests/s over all of them). Prints the deadline misses of each window
# (the loop's counter before and after it) and their difference (goal 0), each run's outcome,
# and the flood's refusals as the client saw them and as the daemon counted them (`status`
# `plane`). Builds release binaries first; writes everything into DIR (default runs/plane-flood-<UTC>).
# Usage: scripts/plane-flood.sh [--duration 10s] [--connections 50] [--rate 10000] [--period 1ms]
#                               [--config FILE] [--out DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --bins -p controller -p plant-sim
bin="${CARGO_TARGET_DIR:-target}/release/controller"
duration=10s connections=50 rate=10000 period=1ms config=configs/default.toml
out="runs/plane-flood-$(date -u +%Y%m%dT%H%M%SZ)"
while [ $# -gt 0 ]; do
    case "$1" in
        --duration) duration=$2 ;;
        --connections) connections=$2 ;;
        --rate) rate=$2 ;;
        --period) period=$2 ;;
        --config) config=$2 ;;
        --out) out=$2 ;;
        *) echo "plane-flood.sh: unknown option $1 (see the usage at the top of the script)" >&2; exit 2 ;;
    esac
    shift 2
done
mkdir -p "$out"
if [[ "$duration" != *s ]] || [[ "${duration%s}" == *[!0-9.]* ]]; then
    echo "plane-flood.sh: --duration is in seconds, e.g. 10s" >&2
    exit 2
fi

# The first number of a JSON field in one line of JSON.
field() { grep -o "\"$1\":[0-9.]*" | head -1 | cut -d: -f2; }
ctl() { "$bin" ctl --instance "$instance" --json "$@"; }
# Wait (up to 60 s) until `status` matches.
wait_status() {
    for _ in $(seq 600); do
        if ctl status 2>/dev/null | grep -q "$1"; then return 0; fi
        sleep 0.1
    done
    echo "plane-flood.sh: instance $instance never showed $1" >&2
    return 1
}

# One run: quiet or flood. Sets window_misses, run_misses, outcome.
one_run() {
    local name=$1
    instance="plane-flood-$$-$name"
    RUST_LOG=warn "$bin" launch --config "$config" --instance "$instance" --stay --no-record \
        --out "$out/$name" --json >"$out/$name-summary.json" 2>"$out/$name.log" &
    local pid=$!
    wait_status '"ok":true'
    wait_status '"state":"holding"'
    ctl set-period "$period" >"$out/$name-set-period.json"
    local before after
    before=$(ctl status | field deadline_misses)
    if [ "$name" = flood ]; then
        "$bin" plane-flood --instance "$instance" --connections "$connections" --rate "$rate" \
            --duration "$duration" --json >"$out/flood-client.json"
    else
        sleep "${duration%s}"
    fi
    # The plane's own limit may refuse the first look after a flood: a few tries.
    for _ in $(seq 50); do
        ctl status >"$out/$name-status.json" 2>/dev/null && break
        sleep 0.1
    done
    after=$(field deadline_misses <"$out/$name-status.json")
    window_misses=$((after - before))
    ctl stop >/dev/null
    local rc=0
    wait "$pid" || rc=$?
    run_misses=$(field missed_deadlines <"$out/$name-summary.json")
    outcome=$(grep -o '"outcome":"[a-z_]*"' "$out/$name-summary.json" | cut -d'"' -f4)
    echo "$name: $duration held at $period: deadline misses $window_misses in the window ($run_misses in the whole run), outcome $outcome, exit $rc"
}

one_run quiet
quiet=$window_misses
one_run flood
flooded=$window_misses
c="$out/flood-client.json"
s="$out/flood-status.json"
echo "difference: $((flooded - quiet)) deadline misses (flood - quiet; goal 0)"
echo "flood client: $(field requests_sent <"$c") stats requests sent ($(field achieved_per_s <"$c" | cut -d. -f1)/s asked $rate/s on $connections connections): $(field replies_ok <"$c") answered, $(field replies_rate_limited <"$c") rate_limited, $(field no_reply <"$c") unanswered; $(field connections_refused <"$c") connections refused (too_many_connections); largest reply $(field ok_reply_bytes_max <"$c") bytes"
echo "daemon counted: connections_refused $(field connections_refused <"$s"), requests $(field requests <"$s"), requests_refused $(field requests_refused <"$s") ($(field requests_refused_daemon <"$s") by the daemon-wide limit)"
echo "files: $out"
