<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hopper_learning</name>
  <version>0.1.0</version>
  <description>Offline learning from recorded bags: local linear-Gaussian dynamics with GMM and ridge priors, KL-constrained iLQR, distillation into torque and feedback networks, experiments.</description>
  <maintainer email="dev@hopper.local">hopper dev</maintainer>
  <license>BSD-3-Clause</license>

  <exec_depend>hopper_common</exec_depend>
  <!-- nominal_traj_plot reads recorded episodes with hopper_controller.episode -->
  <exec_depend>hopper_controller</exec_depend>
  <exec_depend>hopper_driver</exec_depend>
  <exec_depend>hopper_emulator</exec_depend>
  <exec_depend>hopper_msgs</exec_depend>
  <exec_depend>hopper_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-sklearn</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-rerunfailures</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
