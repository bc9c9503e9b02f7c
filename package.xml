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

  <!-- ROS packages the package imports (rclpy, the message and service packages,
       rosidl_adapter's name rules) and the launch file's (launch, launch_ros) -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosidl_adapter</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>

  <!-- Python libraries with rosdep keys (ros/rosdistro rosdep/python.yaml; the *-pip keys
       install from PyPI) -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <exec_depend>canopen-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!--
    No rosdep key exists for these (rosdep/base.yaml, rosdep/python.yaml), so they are
    not declared here: an unknown key makes `rosdep install` fail. They come from pip
    (setup.py install_requires, pinned in requirements.txt):
      osqp, mcap, zstandard, lz4, foxglove-sdk
    e.g. pip install osqp mcap zstandard lz4 foxglove-sdk
  -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-websockets</test_depend>
  <test_depend>mcap-ros2-support</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
