#!/bin/bash
# Source ROS and the workspace, keep DDS on this host, then run the given command.
set -e
source /opt/ros/jazzy/setup.bash
source /hopper/ros2_ws/install/setup.bash
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
exec "$@"
