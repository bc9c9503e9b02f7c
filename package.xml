<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>catheter_control</name>
  <version>0.1.0</version>
  <description>
    Configuration control of tendon-driven continuum catheters: the coupled
    beam configuration model with slack-aware kinematics (Camarillo, Carlson,
    Salisbury, IEEE T-RO 2009), a simulated catheter, sensing, tendon-drive
    nodes, a pure-Python launcher, demo and recorder tools.
  </description>
  <maintainer email="maintainer@example.com">catheter_control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <!--
    osqp and rosbags have no rosdep keys in ros/rosdistro (rosdep/python.yaml)
    at the time of writing, so they are not declared here: an unknown key makes
    `rosdep install` fail. Install them with pip (see requirements.txt):
      pip install osqp rosbags
    Add <exec_depend>python3-osqp-pip</exec_depend> /
    <exec_depend>python3-rosbags-pip</exec_depend> once such keys exist.
  -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
