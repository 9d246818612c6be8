<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hopper_ros2cli</name>
  <version>0.1.0</version>
  <description>A minimal ros2 command (run, pkg, interface, topic, service, node, param, bag) for workspaces where ros2cli is not installed; defers to the real ros2cli when it is.</description>
  <maintainer email="dev@hopper.local">hopper dev</maintainer>
  <license>BSD-3-Clause</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>hopper_common</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-rerunfailures</test_depend>
  <test_depend>std_msgs</test_depend>
  <test_depend>std_srvs</test_depend>
  <test_depend>hopper_sim</test_depend>
  <test_depend>hopper_controller</test_depend>
  <test_depend>hopper_driver</test_depend>
  <test_depend>hopper_emulator</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
