<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hopper_emulator</name>
  <version>0.1.0</version>
  <description>The hopper emulated at the CAN level (BLMC board, encoders, rail height ADC, OptoForce foot sensor) on hopper_sim's PyBullet physics: the emulator console script, the lockstep rig with the driver, and driver_node's emulate:=true.</description>
  <maintainer email="dev@hopper.local">hopper dev</maintainer>
  <license>BSD-3-Clause</license>

  <exec_depend>hopper_common</exec_depend>
  <exec_depend>hopper_driver</exec_depend>
  <exec_depend>hopper_sim</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-pybullet</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-rerunfailures</test_depend>
  <test_depend>python3-yaml</test_depend>
  <test_depend>hopper_controller</test_depend>
  <test_depend>hopper_msgs</test_depend>
  <test_depend>rclpy</test_depend>
  <test_depend>diagnostic_msgs</test_depend>
  <test_depend>sensor_msgs</test_depend>
  <test_depend>std_msgs</test_depend>
  <test_depend>std_srvs</test_depend>
  <test_depend>rosgraph_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
