#!/usr/bin/env bash
# The README's test command: set up if needed, then `colcon test` over every package.
# Shows pytest's own summary lines, and exits non-zero on any failing or erroring test, on a package
# that ran no test, on an unexpected skip, and on a build failure.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/scripts/setup.sh"
# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"
# The run's own ROS domain id comes from the tests' allocator (hopper_common.testing.domains: ids
# 100-232, each held by a lock file while its holder lives, disjoint from the 10-99 that env.sh
# derives for terminals); every pytest process inside claims one of its own the same way.
# env.sh made DDS loopback-only (FASTRTPS_DEFAULT_PROFILES_FILE); the tests check it holds.
with_test_domain=("$VIRTUAL_ENV/bin/python" -m hopper_common.testing --)
status=0
# The linter first (ruff.toml: line length, import order, pyflakes, complexity): its findings fail the run.
echo "[test] ruff check (ruff.toml)"
(cd "$ROOT" && "$VIRTUAL_ENV/bin/python" -m ruff check --output-format concise .) || status=1
cd "$ROOT/ros2_ws"
rm -rf build/*/pytest.xml build/*/test_results
colcon_test() {  # colcon_test LOG_BASE EVENT_HANDLER COLCON_ARGS... -- PYTEST_ARGS...
  local log_base="$1" handler="$2"
  shift 2
  "${with_test_domain[@]}" colcon --log-base "$log_base" test --build-base build --install-base install \
    --event-handlers "$handler" --return-code-on-test-failure "$@"
}
keep_results() {  # colcon writes build/PKG/pytest.xml anew on each run: keep this phase's as test_results/
  local phase="$1" report
  for report in build/*/pytest.xml; do
    [ -e "$report" ] || continue
    mkdir -p "${report%/pytest.xml}/test_results/$phase"
    mv "$report" "${report%/pytest.xml}/test_results/$phase/pytest.xml"
  done
}
# Reruns: only the tests marked `multiprocess` (the harness's pytest plugin gives them up to two; a
# first sample is now and then lost to discovery races, each end of a topic matching separately); a
# rerun shows in pytest's summary ("N rerun"). Deterministic tests are never rerun.
# Phase 1, both cores: every test that starts no DDS peer and bounds no wall-clock time (neither
# `multiprocess` nor `realtime`). hopper_learning (the longest suite) runs beside the other packages.
pytest_args=(-p no:cacheprovider -q "$@")
others=$(colcon list --names-only | grep -vx hopper_learning | tr '\n' ' ')
echo "[test] phase 1: tests without DDS peers or wall-clock bounds (hopper_learning beside the other packages)"
phase1=0
colcon_test log/phase1-learning console_cohesion+ --packages-select hopper_learning \
  --pytest-args "${pytest_args[@]}" -m "not multiprocess and not realtime" & learning_job=$!
# shellcheck disable=SC2086
colcon_test log/phase1-others console_cohesion+ --executor sequential --packages-select $others \
  --pytest-args "${pytest_args[@]}" -m "not multiprocess and not realtime" || phase1=$?
wait "$learning_job" || phase1=$?
[ "$phase1" -eq 0 ] || status=$phase1
keep_results no-dds-peers
# Phase 2, sequential and alone: the multi-process DDS tests (100 Hz rates, lockstep, e-stop latency)
# and the wall-clock ones must not share the 2 cores with PyBullet suites.
echo "[test] phase 2: multi-process DDS tests and wall-clock tests, one package at a time"
colcon_test log console_direct+ --executor sequential --pytest-args "${pytest_args[@]}" -m "multiprocess or realtime" || status=$?
keep_results multiprocess
"$VIRTUAL_ENV/bin/python" "$ROOT/scripts/check_test_results.py" build || status=1
"$VIRTUAL_ENV/bin/python" "$ROOT/scripts/check_docker.py" || status=1
exit $status
