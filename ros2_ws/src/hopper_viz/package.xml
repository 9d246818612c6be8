<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hopper_viz</name>
  <version>0.1.0</version>
  <description>Foxglove views of the hopper: a viewer node serving the stack over the Foxglove SDK's WebSocket server (its own process, beside the control loop), the same channels written from a bag, and a layout for both.</description>
  <maintainer email="dev@hopper.local">hopper dev</maintainer>
  <license>BSD-3-Clause</license>

  <exec_depend>hopper_common</exec_depend>
  <exec_depend>hopper_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-rerunfailures</test_depend>
  <test_depend>python3-yaml</test_depend>
  <test_depend>python3-websockets-pip</test_depend>
  <test_depend>python3-protobuf</test_depend>
  <test_depend>hopper_sim</test_depend>
  <test_depend>hopper_controller</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
