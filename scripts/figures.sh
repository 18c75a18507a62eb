#!/usr/bin/env bash
# Reproduce the thesis's figures from scratch as run reports (docs/figures.md says what they show):
#
# - the X-Y tracking runs with the digital tracker at T = 60, 100, 200 ms and with the
#   perturbation controller at 100 ms (tracker chapter, Figs. 3.1-3.10);
# - the IBM 7535 time-optimal trajectory with its switching functions (time-optimal chapter,
#   Figs. 2-8);
# - the LQG compensator at 70 ms, angles measured and full state, and the nominal input open loop
#   (LQG chapter, Figs. 5-9);
# - the X-Y tracker on the time-optimal references of the 5 A and 8 A bounds at 100 ms (Figs. 3.6,
#   3.7-3.10: below 1 cm);
# - the realizable X-Y scenarios at 60, 100 and 200 ms (Figs. 3.3-3.5: the plant is the design's
#   model), over the bus with the plant process recording the true state every 10 ms between the
#   samples, and their comparison 60 vs 200 ms; the same scenario sampled unequally (50 ms over
#   the first and last 0.2 s, 100 ms between: thesis (19c)) against the uniform 100 ms;
# - comparisons: tracker 60 vs 200 ms, tracker vs perturbation controller at 100 ms, LQG angles vs
#   full state, LQG vs open loop;
# - Monte Carlo over 1000 realizations of each LQG scenario (the initial state, system and
#   measurement noise drawn per realization): the envelope of the tracking error and the
#   estimation error's sample deviation beside the predictor's.
#
# Usage: scripts/figures.sh [OUT_DIR]   (default runs/figures; it is emptied first)
# The gain tables these configs use (tables/*.rctl) are removed first so that they are designed
# anew; FIGURES_KEEP_TABLES=1 keeps them. Open OUT_DIR/index.html.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-runs/figures}
rm -rf "$out"
mkdir -p "$out"
cargo build --release --bins -p controller -p plant-sim
bin=./target/release/controller
export RUST_LOG=${RUST_LOG:-warn}

if [ "${FIGURES_KEEP_TABLES:-0}" != 1 ]; then
  rm -f tables/xy-tracker.rctl tables/xy-perturbation.rctl tables/xy-tracker-timeopt.rctl \
    tables/xy-tracker-timeopt-8A.rctl tables/xy-tracker-realizable-60ms.rctl \
    tables/xy-tracker-realizable-100ms.rctl tables/xy-tracker-realizable-200ms.rctl \
    tables/xy-tracker-realizable-unequal.rctl tables/ibm7535-lqg-angles.rctl tables/ibm7535-lqg-full.rctl
fi

# Progress: each step says its number of the total, the time so far and an estimate of the
# time left (the mean step so far times the steps left: the Monte Carlo steps are the longest).
total_steps=22
step_no=0
started=$SECONDS
step() {
  step_no=$((step_no + 1))
  local spent=$((SECONDS - started)) left="?"
  if [ "$step_no" -gt 1 ]; then
    left="~$((spent * (total_steps - step_no + 1) / (step_no - 1)))s"
  fi
  echo "== [$step_no/$total_steps, ${spent}s, $left left] $*"
}

# One scenario: lock-step in process (deterministic), its summary as text, its report.
run() {
  local name=$1 config=$2
  step "$name ($config)"
  "$bin" launch --config "$config" --in-process --instance "fig-$name-$$" --out "$out/$name" \
    > "$out/$name.txt"
  cat "$out/$name.txt"
  "$bin" report "$out/$name" > /dev/null
}
# One scenario over the bus with its plant process (lock-step): what only the plant publishes,
# the true state between the samples, reaches the run directory.
run_pair() {
  local name=$1 config=$2
  step "$name ($config, with the plant process)"
  "$bin" launch --config "$config" --instance "fig-$name-$$" --out "$out/$name" \
    > "$out/$name.txt"
  cat "$out/$name.txt"
  "$bin" report "$out/$name" > /dev/null
}
compare() {
  local name=$1 a=$2 b=$3
  step "compare $name: $a vs $b"
  "$bin" compare "$out/$a" "$out/$b" --out "$out/$name" > /dev/null
}

run xy-tracker-60ms configs/xy-tracker-60ms.toml
run xy-tracker-100ms configs/xy-tracker-100ms.toml
run xy-tracker-200ms configs/xy-tracker-200ms.toml
run xy-perturbation-100ms configs/xy-perturbation-100ms.toml
compare compare-tracker-60-200ms xy-tracker-60ms xy-tracker-200ms
compare compare-tracker-perturbation-100ms xy-tracker-100ms xy-perturbation-100ms
run xy-tracker-timeopt-100ms configs/xy-tracker-timeopt-100ms.toml
run xy-tracker-timeopt-8A-100ms configs/xy-tracker-timeopt-8A-100ms.toml
for t in 60 100 200; do
  run_pair "xy-tracker-realizable-${t}ms" "configs/xy-tracker-realizable-${t}ms.toml"
done
compare compare-realizable-60-200ms xy-tracker-realizable-60ms xy-tracker-realizable-200ms
run_pair xy-tracker-realizable-unequal configs/xy-tracker-realizable-unequal.toml
compare compare-realizable-unequal-100ms xy-tracker-realizable-unequal xy-tracker-realizable-100ms

step "IBM 7535 time-optimal motion 0 -> 0.975 rad (bang-bang, Pontryagin test)"
mkdir -p "$out/ibm7535-timeopt"
"$bin" bangbang --model ibm7535 --x0 0,0,0,0 --xf 0.975,0,0,0 --initial-signs +,- \
  --switches 1,2 --out "$out/ibm7535-timeopt/trajectory.csv" \
  --switching-out "$out/ibm7535-timeopt/switching.csv" --json \
  > "$out/ibm7535-timeopt/bangbang.json"
cat "$out/ibm7535-timeopt/bangbang.json"
echo
"$bin" plot-trajectory --trajectory "$out/ibm7535-timeopt/trajectory.csv" \
  --switching "$out/ibm7535-timeopt/switching.csv" --out "$out/ibm7535-timeopt" > /dev/null

run ibm7535-lqg-70ms configs/ibm7535-lqg-70ms.toml
run ibm7535-lqg-70ms-full configs/ibm7535-lqg-70ms-full.toml
run ibm7535-lqg-70ms-open-loop configs/ibm7535-lqg-70ms-open-loop.toml
compare compare-lqg-angles-full ibm7535-lqg-70ms ibm7535-lqg-70ms-full
compare compare-lqg-open-loop ibm7535-lqg-70ms ibm7535-lqg-70ms-open-loop

# Monte Carlo: 1000 realizations of each LQG scenario (seed 1, every core).
for name in ibm7535-lqg-70ms ibm7535-lqg-70ms-full; do
  step "montecarlo $name"
  "$bin" montecarlo --config "configs/$name.toml" --runs 1000 --out "$out/montecarlo-$name" \
    > "$out/montecarlo-$name.txt"
  cat "$out/montecarlo-$name.txt"
done

# The index: a link to every report, with each run's summary text.
{
  echo '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>robotctl: the thesis figures</title>'
  echo '<style>body{font-family:sans-serif;max-width:1000px;margin:2em auto}pre{font-size:80%;background:#f6f6f6;padding:6px}</style></head><body>'
  echo '<h1>The thesis figures, reproduced</h1><p>Made by <code>scripts/figures.sh</code>; what they show against the published figures: <code>docs/figures.md</code>.</p>'
  echo '<h2>Runs</h2><ul>'
  for name in xy-tracker-60ms xy-tracker-100ms xy-tracker-200ms xy-perturbation-100ms \
    xy-tracker-timeopt-100ms xy-tracker-timeopt-8A-100ms xy-tracker-realizable-60ms \
    xy-tracker-realizable-100ms xy-tracker-realizable-200ms xy-tracker-realizable-unequal ibm7535-lqg-70ms ibm7535-lqg-70ms-full ibm7535-lqg-70ms-open-loop; do
    echo "<li><a href=\"$name/report/report.html\">$name</a><pre>"
    sed -e 's/&/\&amp;/g' -e 's/</\&lt;/g' "$out/$name.txt"
    echo '</pre></li>'
  done
  echo '</ul><h2>Comparisons</h2><ul>'
  for name in compare-tracker-60-200ms compare-tracker-perturbation-100ms \
    compare-realizable-60-200ms compare-realizable-unequal-100ms compare-lqg-angles-full compare-lqg-open-loop; do
    echo "<li><a href=\"$name/compare.html\">$name</a></li>"
  done
  echo '</ul><h2>Time-optimal</h2><ul><li><a href="ibm7535-timeopt/index.html">IBM 7535 bang-bang motion and switching functions</a></li></ul>'
  echo '<h2>Monte Carlo</h2><ul>'
  for name in ibm7535-lqg-70ms ibm7535-lqg-70ms-full; do
    echo "<li>$name<br><img src=\"montecarlo-$name/envelope.png\" style=\"max-width:100%\"><pre>"
    sed -e 's/&/\&amp;/g' -e 's/</\&lt;/g' "$out/montecarlo-$name.txt"
    echo '</pre></li>'
  done
  echo '</ul>'
  echo '</body></html>'
} > "$out/index.html"
if [ "$step_no" != "$total_steps" ]; then
  echo "figures.sh: $step_no steps, not the $total_steps its estimate counts: correct total_steps" >&2
fi
echo "figures: $out/index.html ($((SECONDS - started)) s)"
