cmake_minimum_required(VERSION 3.8)
project(tf2_msgs)

# Only the message /tf and /tf_static carry, under its standard name and with its standard definition
# (so its type hash is the one every ROS 2 tool expects). No registry here serves ros-jazzy-tf2-msgs;
# where the distribution's tf2_msgs is installed, skip this package (colcon --packages-skip tf2_msgs).
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
