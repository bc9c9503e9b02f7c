"""configuration_command's outputs: the latched current prediction, a rank-deficient inverse on
/diagnostics (defects found in review, issue 8; each test failed before its fix)."""

from __future__ import annotations

import numpy as np
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from catheter_control.nodes.configuration_command import ConfigurationCommand
from catheter_control.ros.conversions import configuration_message
from catheter_control.ros.interface import (
    CONFIGURATION_GOAL,
    LATCHED_QOS,
    PREDICTED_CONFIGURATION,
    TENDON_COMMAND,
)


def test_a_late_subscriber_gets_the_current_prediction_at_once(harness, fig8_goal):
    """predicted_configuration is transient local, depth 1: `ros2 topic echo --once` started late
    returns."""
    harness.add(ConfigurationCommand(context=harness.context))
    probe = harness.node("probe")
    goal = probe.create_publisher(
        Float64MultiArray, CONFIGURATION_GOAL.name, CONFIGURATION_GOAL.qos
    )
    early: list = []
    probe.create_subscription(
        Float64MultiArray, PREDICTED_CONFIGURATION.name, early.append, LATCHED_QOS
    )
    assert harness.spin_until(lambda: goal.get_subscription_count() > 0)
    goal.publish(configuration_message(np.zeros(9)))
    assert harness.spin_until(lambda: early)
    goal.publish(configuration_message(fig8_goal))
    assert harness.spin_until(lambda: len(early) == 2)
    late: list = []
    probe.create_subscription(
        Float64MultiArray, PREDICTED_CONFIGURATION.name, late.append, LATCHED_QOS
    )
    assert harness.spin_until(lambda: late, timeout=3.0)
    assert len(late) == 1 and list(late[0].data) == list(early[-1].data)  # the current one only


def test_a_rank_deficient_inverse_is_reported_on_diagnostics(harness):
    """The eq. 9 defect's catheter: the node commands ~mm (not ~1e9 m) and names the goal
    components it cannot reach."""
    import math

    from catheter_control.model import CatheterParameters, Section, Tendon

    def at(degrees):
        a = math.radians(degrees)
        return 2e-3 * np.array([math.cos(a), math.sin(a)])

    design = CatheterParameters(
        [Section(0.7, 8890.0, 10.0), Section(0.064, 530.0, 5.3e-4), Section(0.061, 530.0, 5.3e-4)],
        [Tendon("t0", 1, at(350.0), math.inf)]
        + [
            Tendon(f"t{k}", 2, at(a), math.inf) for k, a in enumerate((96.0, 93.0, 152.0), start=1)
        ],
    )
    overrides = [
        Parameter(f"catheter.{k}", value=v) for k, v in design.to_ros_parameters().items()
    ]
    node = harness.add(
        ConfigurationCommand(context=harness.context, parameter_overrides=overrides)
    )
    probe = harness.node("probe")
    goal = probe.create_publisher(
        Float64MultiArray, CONFIGURATION_GOAL.name, CONFIGURATION_GOAL.qos
    )
    commands: list = []
    probe.create_subscription(JointState, TENDON_COMMAND.name, commands.append, TENDON_COMMAND.qos)
    assert harness.spin_until(lambda: goal.get_subscription_count() > 0)
    q = np.zeros(9)
    q[6] = (math.pi / 2) / 0.061  # Fig. 8
    goal.publish(configuration_message(q))
    assert harness.spin_until(lambda: commands)
    assert np.abs(commands[-1].position).max() < 0.01  # was ~7.1e9 m
    assert node.diagnostics.level == "WARN" and "unreachable" in node.diagnostics.message
    assert node.diagnostics.values["rank_deficient"] == "True"
    assert "section 1 kappa_x" in node.diagnostics.values["unreachable_goal_components"]
