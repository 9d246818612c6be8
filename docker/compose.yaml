# sim_node and policy_node in two containers on one host.
#   docker compose -f docker/compose.yaml up --build
# Host networking + host IPC with LOCALHOST discovery keeps DDS on this machine while the two
# containers still see each other (Fast DDS uses shared memory between them).
x-hopper: &hopper
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: hopper:latest
  network_mode: host
  ipc: host
  environment:
    ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST
    ROS_DOMAIN_ID: "${ROS_DOMAIN_ID:-42}"

services:
  sim:
    <<: *hopper
    command: ["ros2", "run", "hopper_sim", "sim_node", "--ros-args", "--params-file",
              "/hopper/ros2_ws/install/hopper_sim/share/hopper_sim/config/sim_node.yaml"]
  policy:
    <<: *hopper
    depends_on: [sim]
    command: ["ros2", "run", "hopper_controller", "policy_node"]
