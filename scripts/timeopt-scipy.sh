#!/usr/bin/env bash
# Issue 22: the default time-optimal strategy of `controller trajopt` against scipy's SLSQP with
# exact gradients on the same problems (IBM 7535 from rest, 20 and 40 intervals of 10 RK4
# sub-steps; with and without friction), on this machine. Builds the controller in release if
# needed, installs numpy and scipy (pinned) into a virtual environment of its own under
# target/scipy-venv, checks the numpy RK4 map against Rust's solutions and the sensitivities
# against finite differences, then prints per problem the Rust t_f and median time (whole strategy,
# of RUNS runs), the time SLSQP takes to an iterate feasible and within 0.1 % of that t_f, and the
# ratio; rows as JSON in target/timeopt-scipy.json (or --out FILE).
#   scripts/timeopt-scipy.sh [--quick] [--runs R] [--out FILE] [--max-seconds S]
set -euo pipefail
cd "$(dirname "$0")/.."
NUMPY_VERSION=2.4.6
SCIPY_VERSION=1.17.1
target="${CARGO_TARGET_DIR:-target}"
cargo build --release -p controller
venv="target/scipy-venv"
py="$venv/bin/python"
want="numpy $NUMPY_VERSION scipy $SCIPY_VERSION"
have=$("$py" -c 'import numpy, scipy; print("numpy", numpy.__version__, "scipy", scipy.__version__)' \
  2>/dev/null || true)
if [ "$have" != "$want" ]; then
  echo "timeopt-scipy: installing $want into $venv" >&2
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --disable-pip-version-check \
    "numpy==$NUMPY_VERSION" "scipy==$SCIPY_VERSION"
fi
exec "$py" scripts/timeopt_scipy.py --bin "$target/release/controller" "$@"
