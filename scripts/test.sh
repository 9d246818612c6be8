#!/usr/bin/env bash
# The README's test command: set up if needed, then `colcon test` over every package.
# Shows pytest's own summary lines, and exits non-zero on any failing or erroring test, on a package
# that ran no test, and on a build failure.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/scripts/setup.sh"
# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"
# A domain id unique to this run: tests inside pick their own per process on top of this range.
export ROS_DOMAIN_ID=$(( $$ % 90 + 10 ))
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
cd "$ROOT/ros2_ws"
rm -rf build/*/pytest.xml build/*/test_results
status=0
# Sequential: the DDS timing tests (100 Hz rate, lockstep) must not share the 2 cores with PyBullet suites.
colcon --log-base log test --build-base build --install-base install --executor sequential \
  --event-handlers console_direct+ --return-code-on-test-failure \
  --pytest-args -p no:cacheprovider -q "$@" || status=$?
"$VIRTUAL_ENV/bin/python" "$ROOT/scripts/check_test_results.py" build || status=1
"$VIRTUAL_ENV/bin/python" "$ROOT/scripts/check_docker.py" || status=1
exit $status
