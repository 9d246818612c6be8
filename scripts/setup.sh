#!/usr/bin/env bash
# Set up the workspace from nothing: venv (Python 3.11) with the pinned wheels, the two repairs the
# ROS wheels need for interface packages, the workspace's minimal `ros2` command, and a colcon build.
# Idempotent: with requirements.txt unchanged, only the (incremental) colcon build runs.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
PYTHON="${PYTHON:-python3.11}"
log() { printf '[setup] %s\n' "$*"; }

if [ ! -x "$VENV/bin/python" ]; then
  command -v "$PYTHON" >/dev/null || { echo "setup: $PYTHON not found; install Python 3.11" >&2; exit 1; }
  log "creating venv $VENV with $($PYTHON --version)"
  "$PYTHON" -m venv "$VENV"
fi

stamp="$VENV/.hopper-setup.sha256"
want="$(cat "$ROOT/requirements.txt" "$ROOT/scripts/setup.sh" "$ROOT/scripts/repair_ros_wheels.py" \
        "$ROOT/scripts/ros2" | sha256sum | cut -d' ' -f1)"
if [ "$(cat "$stamp" 2>/dev/null || true)" != "$want" ]; then
  log "installing pinned requirements (first run: about 1-2 minutes)"
  start=$SECONDS
  "$VENV/bin/python" -m pip install --disable-pip-version-check -q -r "$ROOT/requirements.txt" 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
  log "pip install took $((SECONDS - start)) s"
  "$VENV/bin/python" "$ROOT/scripts/repair_ros_wheels.py"
  # The project's own minimal `ros2`, only where no real ros2cli exists (a real install wins).
  if [ -x /opt/ros/jazzy/bin/ros2 ] || "$VENV/bin/python" -c "import ros2cli" 2>/dev/null; then
    log "a real ros2cli is installed; not adding the workspace's minimal ros2"
    rm -f "$VENV/bin/ros2"
  else
    install -m 0755 "$ROOT/scripts/ros2" "$VENV/bin/ros2"
  fi
  echo "$want" > "$stamp"
else
  log "venv up to date ($VENV)"
fi

# The fused training step compiles C++ (torch.compile); without a compiler training runs the slower reference.
if command -v "${CXX:-g++}" >/dev/null; then
  log "C++ compiler for the fused training step: $(command -v "${CXX:-g++}")"
else
  log "no C++ compiler (${CXX:-g++}): training will use the eager reference step (install g++ / build-essential)"
fi

# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"
cd "$ROOT/ros2_ws"
start=$SECONDS
if ! colcon --log-base log build --build-base build --install-base install \
    --cmake-args -DBUILD_TESTING=ON -DPython3_EXECUTABLE="$VIRTUAL_ENV/bin/python" \
    --event-handlers console_cohesion- status- summary+; then
  echo "setup: colcon build failed; see ros2_ws/log/latest_build" >&2
  exit 1
fi
log "colcon build took $((SECONDS - start)) s; source scripts/env.sh to use the workspace"
