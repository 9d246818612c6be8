#!/usr/bin/env bash
# Identification against the CAN-level emulated robot over ROS, one fresh driver_node per true damping:
#   [TORQUE_SCALE=1.0] scripts/identify_emulated.sh OUT_DIR [DAMPING ...]   (default 0.005 0.01 0.02 0.03, both joints)
# Each value: driver_node emulate:=true on the test stand with that hidden damping, `excite` (4 s of
# robot time), `identify`; prints a markdown table of identified vs true. Needs the built workspace.
set -euo pipefail
out=${1:?usage: identify_emulated.sh OUT_DIR [DAMPING ...]}
shift
values=("${@:-0.005 0.01 0.02 0.03}")
read -r -a values <<<"${values[*]}"
here=$(cd "$(dirname "$0")" && pwd)
# shellcheck disable=SC1091
source "$here/env.sh" >/dev/null
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-105}
scale=${TORQUE_SCALE:-1.0}
mkdir -p "$out"
rows=()
for d in "${values[@]}"; do
    run="$out/d$d"
    rm -rf "$run" && mkdir -p "$run"
    ros2 run hopper_driver driver_node --ros-args -p emulate:=true -p stamp_source:=steps \
        -p emulator_test_stand:=0.5 -p "emulator_joint_damping:=[$d, $d]" -p "emulator_torque_scale:=$scale" >"$run/driver.log" 2>&1 &
    driver=$!
    ros2 run hopper_learning excite --bag "$run/bag" --duration 4 >"$run/excite.log" 2>&1 || { kill -INT $driver; cat "$run/excite.log"; exit 1; }
    kill -INT $driver && wait $driver || true
    ros2 run hopper_learning identify --bags "$run/bag" --out "$run/robot.yaml" | tee "$run/identify.log"
    cell() { grep -o "$1 damping \[N m s/rad\] = [^ ]* +- [^ ]*" "$run/identify.log" |
             awk -v t="$d" '{printf "%s ± %s (%+.1f %%)", $7, $9, 100 * ($7 - t) / t}'; }
    fitted=$(grep -o 'torque scale = [^ ]* +- [^ ]*' "$run/identify.log" | awk '{print $4 " ± " $6}')
    rows+=("| $d | $(cell hip) | $(cell knee) | $fitted |")
done
echo
echo "| true damping (hip = knee) | identified hip (error) | identified knee (error) | torque scale (true $scale) |"
echo "|---|---|---|---|"
printf '%s\n' "${rows[@]}"
