#!/usr/bin/env bash
# The README's main job: set up, then run sim_node + policy_node + the recorder as separate ROS
# processes for 10 s from x0^1 and leave PHVS, a GIF and the nominal-trajectory plot in out/.
#   make run                 # the bundled feedback policy
#   make run ARGS=--train    # learn the policy from nothing first (the whole training pipeline)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/scripts/setup.sh"
# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"
# A domain id of its own from the tests' allocator (hopper_common.testing.domains, ids 100-232, held
# until the job exits), so the job never joins a graph of the user's terminals (10-99) or of a test.
unset ROS_DOMAIN_ID
exec "$VIRTUAL_ENV/bin/python" -m hopper_common.testing -- python "$ROOT/scripts/main_job.py" "$@"
