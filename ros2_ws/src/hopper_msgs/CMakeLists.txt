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
  "msg/RobotClaim.msg"
  "srv/ResetState.srv"
  "srv/SetTerrain.srv"
  DEPENDENCIES std_msgs
)

if(BUILD_TESTING)
  find_package(ament_cmake_pytest REQUIRED)
  ament_add_pytest_test(test_interfaces_cross_process test/test_interfaces_cross_process.py
    TIMEOUT 120)
endif()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
