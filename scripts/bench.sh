#!/usr/bin/env bash
# Every benchmark script, one after the other (they compete for the 2 cores otherwise); each prints
# medians and ratios measured within its own run. Output also goes to out/bench/<name>.txt.
#   make bench                       # all
#   ./scripts/bench.sh bench_sim     # one (name without .py); extra args go to it
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"
# Each benchmark that starts ROS nodes claims its own domain id from the tests' allocator
# (hopper_common.testing.domains), away from the terminals' 10-99.
unset ROS_DOMAIN_ID
mkdir -p "$ROOT/out/bench"
if [ $# -gt 0 ]; then
  name="$1"; shift
  python "$ROOT/benchmarks/$name.py" "$@" | tee "$ROOT/out/bench/$name.txt"
  exit "${PIPESTATUS[0]}"
fi
status=0
for script in "$ROOT"/benchmarks/bench_*.py; do
  name="$(basename "$script" .py)"
  echo "=== $name"
  python "$script" | tee "$ROOT/out/bench/$name.txt" || status=1
done
exit $status
