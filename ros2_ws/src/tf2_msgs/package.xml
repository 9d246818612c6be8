<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tf2_msgs</name>
  <version>0.1.0</version>
  <description>The tf2_msgs/msg/TFMessage interface of /tf and /tf_static, built from its standard
    one-line definition because no package registry reachable here serves ROS 2 Jazzy's tf2_msgs.
    Only TFMessage: the tf2 services and actions are not used by the stack. Skip this package where
    the distribution's tf2_msgs is installed.</description>
  <maintainer email="dev@hopper.local">hopper dev</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>geometry_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
