#!/usr/bin/env bash
# The README's test command: set up if needed, then `colcon test` over every package.
# Shows pytest's own summary lines, and exits non-zero on any failing or erroring test, on a package
# that ran no test, and on a build failure.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/scripts/setup.sh"
# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"
# The run's own ROS domain id comes from the tests' allocator (hopper_common.testing.domains: ids
# 100-232, each held by a lock file while its holder lives, disjoint from the 10-99 that env.sh
# derives for terminals); every pytest process inside claims one of its own the same way.
# env.sh made DDS loopback-only (FASTRTPS_DEFAULT_PROFILES_FILE); the tests check it holds.
with_test_domain=("$VIRTUAL_ENV/bin/python" -m hopper_common.testing.domains --)
status=0
# The linter first (ruff.toml: line length, import order, pyflakes, complexity): its findings fail the run.
echo "[test] ruff check (ruff.toml)"
(cd "$ROOT" && "$VIRTUAL_ENV/bin/python" -m ruff check --output-format concise .) || status=1
cd "$ROOT/ros2_ws"
rm -rf build/*/pytest.xml build/*/test_results
# Reruns: only the tests marked `multiprocess` (the harness's pytest plugin gives them up to two; a
# first sample is now and then lost to discovery races, each end of a topic matching separately); a
# rerun shows in pytest's summary ("N rerun"). Deterministic tests are never rerun.
# Sequential: the DDS timing tests (100 Hz rate, lockstep) must not share the 2 cores with PyBullet suites.
"${with_test_domain[@]}" colcon --log-base log test --build-base build --install-base install --executor sequential \
  --event-handlers console_direct+ --return-code-on-test-failure \
  --pytest-args -p no:cacheprovider -q "$@" || status=$?
"$VIRTUAL_ENV/bin/python" "$ROOT/scripts/check_test_results.py" build || status=1
"$VIRTUAL_ENV/bin/python" "$ROOT/scripts/check_docker.py" || status=1
exit $status
