<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hopper_common</name>
  <version>0.1.0</version>
  <description>Facts every hopper package shares, defined once: the robot parameter sets of the paper,
    the 7-D state layout, topic and service names, rosbag2 MCAP bag I/O, the policy file format and
    the one way nodes declare and check their parameters, the loopback-only Fast DDS profile. Pure Python, no rclpy, except
    node_parameters_ros (the rclpy glue every node uses).</description>
  <maintainer email="dev@hopper.local">hopper dev</maintainer>
  <license>BSD-3-Clause</license>

  <exec_depend>hopper_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- pip-only (requirements.txt): rosbags, mcap, mcap-ros2-support, safetensors -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-mcap-ros2-support-pip</exec_depend>
  <exec_depend>python3-safetensors-pip</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- only hopper_common.node_parameters_ros imports these -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-rerunfailures</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
