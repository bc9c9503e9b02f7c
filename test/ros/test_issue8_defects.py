"""Defects of the node suite found in review (issue 8), each pinned by a test that failed before its fix."""

from __future__ import annotations

import time

import numpy as np
import pytest
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from catheter_control.nodes.configuration_command import ConfigurationCommand
from catheter_control.nodes.tendon_drive import TendonDrive
from catheter_control.ros.conversions import configuration_message
from catheter_control.ros.interface import (
    CONFIGURATION_GOAL,
    LATCHED_QOS,
    PREDICTED_CONFIGURATION,
    SENSOR_STREAM_QOS,
    TENDON_COMMAND,
    TENDON_STATES,
)


def test_a_refused_tendon_command_is_reported_under_its_own_topic(harness):
    node = harness.add(TendonDrive(context=harness.context))
    probe = harness.node("probe")
    pub = probe.create_publisher(JointState, TENDON_COMMAND.name, TENDON_COMMAND.qos)
    assert harness.spin_until(lambda: pub.get_subscription_count() > 0)
    pub.publish(JointState(name=["tendon_0"], position=[0.001]))
    assert harness.spin_until(lambda: node.rejected == 1)
    # was "tendon_command refused: tendon_states: missing tendons ..."
    assert node.diagnostics.message.startswith("tendon_command refused: tendon_command: missing tendons")
    assert "tendon_states" not in node.diagnostics.message


def test_the_achieved_publish_rate_is_messages_over_time(harness):
    """Was a smoothed mean of 1/dt, which overstates the rate when ticks come late (288-333 Hz for 240-247 Hz).

    Checked on the node's own clock, whatever the machine's load: the rate reported is the number of messages
    published over a window of at least 1 s of ticks divided by that window's length, exactly."""
    node = harness.add(TendonDrive(context=harness.context))
    probe = harness.node("probe")
    stamps: list = []
    probe.create_subscription(JointState, TENDON_STATES.name, lambda msg: stamps.append(msg.header.stamp),
                              SENSOR_STREAM_QOS)
    deadline = time.monotonic() + 10.0
    while node.states_pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.01)  # matched before the first tick (no spinning yet: no tick, no message lost)
    assert node.states_pub.get_subscription_count() > 0
    ticks: list[float] = []  # the node's steady time at each tick, as its rate counts it
    count = node._count_tick

    def recorded(now: float) -> None:  # the tick reads its clock more than once: record what is counted
        ticks.append(now)
        count(now)

    node._count_tick = recorded
    rates: list[float] = []  # every new achieved rate, as a window closes
    assert harness.spin_until(lambda: (node.achieved_rate in rates[-1:] or rates.append(node.achieved_rate))
                              and len(set(rates) - {0.0}) >= 2, timeout=60.0)
    assert float(node.diagnostics.values["publish_rate_achieved_hz"]) == pytest.approx(node.achieved_rate, rel=1e-5)
    assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS  # no more ticks
    assert harness.spin_until(lambda: len(stamps) == len(ticks), timeout=10.0), (len(stamps), len(ticks))
    # one message per tick: the ticks are the messages, counted on the node's clock
    t = np.array(ticks)
    windows = set()
    for i in range(len(t)):  # a window opens at a tick and closes at the first tick >= 1 s later
        closing = np.flatnonzero(t[i:] - t[i] >= 1.0)
        if closing.size:
            j = i + int(closing[0])
            windows.add((j - i) / (t[j] - t[i]))
    reported = [r for r in rates if r > 0]
    assert all(r in windows for r in reported), (reported, sorted(windows)[:3], sorted(windows)[-3:])


def test_a_late_subscriber_gets_the_current_prediction_at_once(harness, fig8_goal):
    """predicted_configuration is transient local, depth 1: `ros2 topic echo --once` started late returns."""
    harness.add(ConfigurationCommand(context=harness.context))
    probe = harness.node("probe")
    goal = probe.create_publisher(Float64MultiArray, CONFIGURATION_GOAL.name, CONFIGURATION_GOAL.qos)
    early: list = []
    probe.create_subscription(Float64MultiArray, PREDICTED_CONFIGURATION.name, early.append, LATCHED_QOS)
    assert harness.spin_until(lambda: goal.get_subscription_count() > 0)
    goal.publish(configuration_message(np.zeros(9)))
    assert harness.spin_until(lambda: early)
    goal.publish(configuration_message(fig8_goal))
    assert harness.spin_until(lambda: len(early) == 2)
    late: list = []
    probe.create_subscription(Float64MultiArray, PREDICTED_CONFIGURATION.name, late.append, LATCHED_QOS)
    assert harness.spin_until(lambda: late, timeout=3.0)
    assert len(late) == 1 and list(late[0].data) == list(early[-1].data)  # the current one only


def test_a_rank_deficient_inverse_is_reported_on_diagnostics(harness):
    """The eq. 9 defect's catheter: the node commands ~mm (not ~1e9 m) and names the goal components it cannot reach."""
    import math

    from catheter_control.model import CatheterParameters, Section, Tendon

    def at(degrees):
        a = math.radians(degrees)
        return 2e-3 * np.array([math.cos(a), math.sin(a)])

    design = CatheterParameters(
        [Section(0.7, 8890.0, 10.0), Section(0.064, 530.0, 5.3e-4), Section(0.061, 530.0, 5.3e-4)],
        [Tendon("t0", 1, at(350.0), math.inf)] + [Tendon(f"t{k}", 2, at(a), math.inf)
                                                 for k, a in enumerate((96.0, 93.0, 152.0), start=1)])
    overrides = [Parameter(f"catheter.{k}", value=v) for k, v in design.to_ros_parameters().items()]
    node = harness.add(ConfigurationCommand(context=harness.context, parameter_overrides=overrides))
    probe = harness.node("probe")
    goal = probe.create_publisher(Float64MultiArray, CONFIGURATION_GOAL.name, CONFIGURATION_GOAL.qos)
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
