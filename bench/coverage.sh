#!/usr/bin/env bash
# Line coverage of slipcli/ (issue 18: >= 95 % with NUMBA_DISABLE_JIT=1); not part of CI.
#
# numba-compiled loops run as machine code, so coverage sees their lines only when numba is
# off. The whole suite with NUMBA_DISABLE_JIT=1 takes hours here (every estimate, fit,
# batch worker and MCAP walk in pure Python), so this measures in two passes and combines
# them:
#   1. the whole suite as CI runs it (compiled), worker processes and subprocesses included,
#      for every line outside the compiled loops;
#   2. with NUMBA_DISABLE_JIT=1, tests that drive the compiled loops on small inputs
#      (observer, integrator, Kalman filter and smoother, heading, planar layer, planar
#      simulator, MCAP record walk), so the loops' own lines are traced in Python. The
#      whole files took over 90 min in pure Python (house, 2026-12-14: 10 of 182 tests in
#      5 min at load 6.5), so it is a list of tests, one or a few per loop.
# A line counts as covered when either pass ran it. A loop line only the other tests reach
# counts as missed, so the figure is a lower bound of what the whole suite under
# NUMBA_DISABLE_JIT=1 would show. Also a lower bound: code run only in the batch's forked
# workers (killed when the batch ends) or called back from pyarrow's I/O threads (the
# .csv.gz reader's readinto) is not traced; tests/test_workers.py runs the former here.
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
sigterm = true
EOF
rm -f .coverage .coverage.*
# A failing test does not stop the measure (its lines still count); pytest's summary says so.
python -m coverage run --rcfile="$rc" -m pytest -q -p no:cacheprovider || true
loops=(
  tests/test_creep.py::test_compiled_observer_matches_literal_loop_in_the_creep_band
  tests/test_sre_rest.py::test_still_threshold_is_one_quantum_per_filter_tau
  tests/test_sre_rest.py::test_min_update_steps_gates_the_update
  tests/test_sre_rest.py::test_vo_weight_interpolates_at_the_pose_time
  tests/test_sre_rest.py::test_traction_sign_bounds_v_hat_by_the_wheels
  tests/test_sre_rest.py::test_fdr_gain_bounded_for_short_noisy_intervals
  tests/test_sre_rest.py::test_interval_that_began_at_rest_corrects_fdr
  tests/test_sre_rest.py::test_start_force_share_gates_leaving_rest
  tests/test_kalman.py::test_filter_matches_textbook_kalman_filter
  tests/test_kalman.py::test_smoother_equals_batch_least_squares
  tests/test_kalman.py::test_locked_wheels_sliding_are_not_rest
  tests/test_kalman.py::test_two_vo_poses_and_a_log_at_rest
  tests/test_kalman.py::test_without_vo_kalman_is_wheel_fused_A
  tests/test_planar.py::test_heading_filter_equals_textbook_kalman_and_rts
  tests/test_planar.py::test_heading_without_vo_or_gyro_is_wheel_odometry_yaw
  tests/test_planar.py::test_vo_along_track_is_the_arc_on_a_circle
  tests/test_planar.py::test_differential_drive_turn_in_place_follows_the_wheels
  tests/test_planar.py::test_planar_truth_is_the_integral_of_speed_along_heading
  tests/test_mcap_integrity.py::test_interleaved_topics_read_correctly
  tests/test_mcap_integrity.py::test_unchunked_file_reads_like_a_chunked_one
  tests/test_mcap_integrity.py::test_hand_made_damaged_chunks
)
NUMBA_DISABLE_JIT=1 python -m coverage run --rcfile="$rc" -m pytest -q -p no:cacheprovider \
  "${loops[@]}" || true
python -m coverage combine --rcfile="$rc" -q
python -m coverage report --rcfile="$rc" --show-missing --skip-covered
