# Source me: activates the workspace venv, sources the colcon workspace and keeps DDS on this machine.
#   source scripts/env.sh
_hopper_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ ! -x "$_hopper_root/.venv/bin/python" ]; then
  echo "env.sh: no venv at $_hopper_root/.venv; run 'make setup' first" >&2
  return 1 2>/dev/null || exit 1
fi
# shellcheck disable=SC1091
source "$_hopper_root/.venv/bin/activate"
# The venv is the ROS prefix (share/ament_index, lib/*.so): CMake and the ament index look there.
case ":${AMENT_PREFIX_PATH:-}:" in *":$VIRTUAL_ENV:"*) ;; *) export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}";; esac
case ":${CMAKE_PREFIX_PATH:-}:" in *":$VIRTUAL_ENV:"*) ;; *) export CMAKE_PREFIX_PATH="$VIRTUAL_ENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}";; esac
if [ -f "$_hopper_root/ros2_ws/install/setup.bash" ]; then
  # colcon's setup scripts read unset variables: allow that even when the caller runs with set -u.
  case $- in *u*) _hopper_nounset=1; set +u;; *) _hopper_nounset=;; esac
  # shellcheck disable=SC1091
  source "$_hopper_root/ros2_ws/install/setup.bash"
  [ -n "$_hopper_nounset" ] && set -u
  unset _hopper_nounset
fi
# DDS stays on this machine: Fast DDS gets only shared memory and UDP on 127.0.0.1 (the profile of
# hopper_common.dds); discovery range LOCALHOST alone left sockets on every interface, and with the
# profile it would add two of its own on 0.0.0.0, hence SYSTEM_DEFAULT. The default domain id is
# derived from the checkout path, so every terminal of this checkout shares it; tests, CI and the
# main job set their own unique ids.
export FASTRTPS_DEFAULT_PROFILES_FILE="$_hopper_root/ros2_ws/src/hopper_common/hopper_common/fastdds_loopback.xml"
export ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
if [ -z "${ROS_DOMAIN_ID:-}" ]; then
  ROS_DOMAIN_ID=$(( $(printf '%s' "$_hopper_root" | cksum | cut -d' ' -f1) % 90 + 10 ))
  export ROS_DOMAIN_ID
fi
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
# torch.compile's artifacts (the fused training step, hopper_learning.distill.fused_step) persist here
# between runs, so only the first run of a checkout compiles from scratch.
export TORCHINDUCTOR_CACHE_DIR="${TORCHINDUCTOR_CACHE_DIR:-$_hopper_root/.cache/torchinductor}"
unset _hopper_root
export RAY_USAGE_STATS_ENABLED=0  # Ray must not report usage statistics off this machine
