#!/usr/bin/env bash
# Line coverage of slipcli/ (issue 18: >= 95 % with NUMBA_DISABLE_JIT=1); not part of CI.
#
# numba-compiled loops run as machine code, so coverage sees their lines only when numba is
# off. The whole suite with NUMBA_DISABLE_JIT=1 takes hours here (every estimate, fit,
# batch worker and MCAP walk in pure Python), so this measures in two passes and combines
# them:
#   1. the whole suite as CI runs it (compiled), worker processes and subprocesses included,
#      for every line outside the compiled loops;
#   2. with NUMBA_DISABLE_JIT=1, the test files that drive the compiled loops on small
#      inputs (observer, integrator, Kalman filter and smoother, heading, planar layer,
#      planar simulator, MCAP record walk), so the loops' own lines are traced in Python.
# A line counts as covered when either pass ran it. A loop line only the other test files
# reach counts as missed, so the figure is a lower bound of what the whole suite under
# NUMBA_DISABLE_JIT=1 would show.
#
# Run: bash bench/coverage.sh   (prints the table; leaves .coverage in the project folder)
set -euo pipefail
cd "$(dirname "$0")/.."
export MPLBACKEND=Agg
rc=$(mktemp)
trap 'rm -f "$rc"' EXIT
cat >"$rc" <<EOF
[run]
source = slipcli
parallel = true
patch = subprocess
concurrency = thread,multiprocessing
EOF
rm -f .coverage .coverage.*
# A failing test does not stop the measure (its lines still count); pytest's summary says so.
python -m coverage run --rcfile="$rc" -m pytest -q -p no:cacheprovider || true
NUMBA_DISABLE_JIT=1 python -m coverage run --rcfile="$rc" -m pytest -q -p no:cacheprovider \
  tests/test_constants.py tests/test_sre_rest.py tests/test_creep.py tests/test_kalman.py \
  tests/test_baselines.py tests/test_planar.py tests/test_sim.py tests/test_mcap_integrity.py \
  || true
python -m coverage combine --rcfile="$rc" -q
python -m coverage report --rcfile="$rc" --show-missing --skip-covered
