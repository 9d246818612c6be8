cmake_minimum_required(VERSION 3.8)
project(hopper_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/HopperState.msg"
  "msg/TorqueCommand.msg"
  "msg/PolicyOutput.msg"
  "msg/Terrain.msg"
  "srv/ResetState.srv"
  "srv/SetTerrain.srv"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
