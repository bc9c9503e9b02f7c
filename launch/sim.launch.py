"""The simulated node suite on a ROS 2 Jazzy install: ``ros2 launch catheter_control sim.launch.py``.

Arguments: ``params_file`` (default: the installed config/catheter.yaml),
``record`` (a bag path; empty = no recording), ``storage`` (mcap | sqlite3).
The same suite as the package's pure-Python launcher ``catheter_sim``.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

# In start order, as the launcher (catheter_control.tools.launcher.NODES): sim_camera turns the drive's
# sim/true_shape into vision/points.
NODES = ("tendon_drive", "sim_camera", "slack_estimator", "shape", "configuration_command")


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory("catheter_control"), "config", "catheter.yaml")
    params = LaunchConfiguration("params_file")
    record = LaunchConfiguration("record")
    actions = [
        DeclareLaunchArgument("params_file", default_value=default_params, description="ROS 2 parameter file"),
        DeclareLaunchArgument("record", default_value="", description="bag path; empty: no recording"),
        DeclareLaunchArgument("storage", default_value="mcap", description="bag storage: mcap | sqlite3"),
        # A simulation must never talk to a real robot (architecture.md section 6).
        SetEnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"),
    ]
    actions += [
        Node(package="catheter_control", executable=name, name=name, namespace="catheter", parameters=[params],
             output="screen")
        for name in NODES
    ]
    actions.append(Node(
        package="catheter_control", executable="bag_recorder", name="bag_recorder", namespace="catheter",
        parameters=[params, {"output": record, "storage": LaunchConfiguration("storage")}], output="screen",
        condition=IfCondition(PythonExpression(["'", record, "' != ''"])),
    ))
    return LaunchDescription(actions)
