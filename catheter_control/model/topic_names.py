"""Plain names of the suite's topics, without ROS (docs/architecture.md §4).

:mod:`catheter_control.ros.interface` builds its ``Topic`` objects (type, QoS) from these names;
the algorithm layers that must name a topic without importing rclpy (the bag reader of
:mod:`catheter_control.identify.data`) take them from here, so each name is spelled once.
"""

#: Measured tendon displacements [m] (``sensor_msgs/JointState``).
TENDON_STATES = "tendon_states"
#: The tip pose fitted by the vision fit (``geometry_msgs/PoseStamped``, y axis = tangent).
TIP_MEASURED = "tip_measured"
#: The configuration measured by per-section arc fits (``std_msgs/Float64MultiArray``).
CONFIGURATION_MEASURED = "configuration_measured"
