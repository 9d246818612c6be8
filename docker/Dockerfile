# The hopper stack on a real ROS 2 Jazzy install (apt), with ros2cli, launch and rosbag2.
# Build from the repository root:  docker build -f docker/Dockerfile -t hopper .
# Not built on the development machines (no Docker engine there); CI checks it statically
# (scripts/check_docker.py): it parses, the files it copies exist, its pip pins are requirements.txt's.
FROM ros:jazzy-ros-base

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV DEBIAN_FRONTEND=noninteractive

# ROS from apt instead of the PyPI wheels; Ubuntu's numpy, which the apt ROS packages are built against.
RUN apt-get update && apt-get install -y --no-install-recommends \
        build-essential python3-pip python3-numpy python3-yaml \
        ros-jazzy-common-interfaces ros-jazzy-rosbag2 ros-jazzy-rosbag2-storage-mcap \
        ros-jazzy-ros2cli-common-extensions ros-jazzy-launch-ros \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /hopper
COPY requirements.txt /hopper/requirements.txt
# Every non-ROS pin of requirements.txt. pybullet has no cp312 wheel: pip compiles it (several minutes).
RUN grep -vE '^(ros-jazzy-|colcon-|numpy==)' requirements.txt > /tmp/requirements-docker.txt \
    && pip3 install --no-cache-dir --break-system-packages -r /tmp/requirements-docker.txt

COPY ros2_ws/src /hopper/ros2_ws/src
# ros-base carries the distribution's tf2_msgs: the workspace's copy of its TFMessage (for pip-only
# machines) is skipped so that nothing shadows it.
RUN source /opt/ros/jazzy/setup.bash \
    && cd /hopper/ros2_ws \
    && colcon build --packages-skip tf2_msgs --event-handlers console_cohesion-

COPY docker/entrypoint.sh /hopper/docker/entrypoint.sh
ENV ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
ENTRYPOINT ["/hopper/docker/entrypoint.sh"]
CMD ["ros2", "run", "hopper_sim", "sim_node"]
