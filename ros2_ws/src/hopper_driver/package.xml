<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hopper_driver</name>
  <version>0.1.0</version>
  <description>CAN driver node for the real hopper (BLMC board, encoders, rail height ADC, OptoForce foot sensor) and its encoder calibration.</description>
  <maintainer email="dev@hopper.local">hopper dev</maintainer>
  <license>BSD-3-Clause</license>

  <exec_depend>hopper_common</exec_depend>
  <exec_depend>hopper_msgs</exec_depend>
  <!-- emulate:=true (and the calibrate command's emulated mode) import the hopper_emulator package when it is installed;
       it depends on this one, so it is not declared here: the robot's install has no emulator,
       hopper_sim or PyBullet (test_driver_without_pybullet.py). -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
