"""Issue 9: every node whose output depends on a stream reports it stale (WARN, naming it) and
stops using it.

Each test runs the stream, stops it, and expects WARN naming the stream within
``input_timeout`` plus a margin (the check runs every quarter timeout; the
margin covers a loaded 2-core machine), outputs of the old data stopped, and OK
again once the stream resumes.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import Float64MultiArray

from catheter_control.nodes.configuration_command import ConfigurationCommand
from catheter_control.nodes.shape import Shape
from catheter_control.nodes.sim_camera import SimCamera
from catheter_control.nodes.slack_estimator import SlackEstimator
from catheter_control.ros.conversions import (
    configuration_message,
    path_message,
    point_cloud_message,
    pose_message,
)
from catheter_control.ros.interface import COMMAND_QOS, SENSOR_QOS, SIM_TRUE_SHAPE
from catheter_control.sim.camera import SimulatedCamera, sampled_backbone
from ros_helpers import RecordingLogger


TIMEOUT = 0.3  # [s] input_timeout of the nodes under test
MARGIN = 1.0  # [s]
TENDONS = ["tendon_0", "tendon_1", "tendon_2", "tendon_3"]


def stream(harness, publish, duration: float, period: float = 0.02) -> None:
    """Call ``publish()`` every ``period`` [s] for ``duration`` [s], spinning in between."""
    end = time.monotonic() + duration
    while time.monotonic() < end:
        publish()
        harness.spin_for(period)


def stream_until(harness, publish, condition, timeout: float = 30.0, period: float = 0.02) -> bool:
    """Call ``publish()`` every ``period`` [s], spinning in between, until ``condition()`` holds or
    ``timeout`` [s]
    passes (a bound for a loaded machine, not a timing test); returns whether it held."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return True
        publish()
        harness.spin_for(period)
    return bool(condition())


def went_stale(harness, node, topic: str) -> float:
    """Spin until ``node`` reports ``topic`` stale; returns the seconds it took (asserts within the
    bound)."""
    start = time.monotonic()
    assert harness.spin_until(
        lambda: node.diagnostics.level == "WARN"
        and f"stale input: {topic}" in node.diagnostics.message,
        timeout=TIMEOUT + MARGIN,
    ), node.diagnostics.message
    assert node.diagnostics.values["stale_inputs"] == topic
    return time.monotonic() - start


def reading(value: float = 1e-3) -> JointState:
    return JointState(name=TENDONS, position=[value] * 4)


def test_slack_estimator_reports_stale_tendon_states_and_stops_estimating(harness):
    """After the drive died, slack_estimator kept reporting 'OK: all tendons taut' indefinitely."""
    node = harness.add(
        SlackEstimator(
            context=harness.context,
            parameter_overrides=[Parameter("input_timeout", value=TIMEOUT)],
        )
    )
    probe = harness.node("probe")
    pub = probe.create_publisher(JointState, "tendon_states", SENSOR_QOS)
    slack = []
    probe.create_subscription(JointState, "slack", slack.append, SENSOR_QOS)
    assert harness.spin_until(lambda: pub.get_subscription_count() > 0)
    assert stream_until(harness, lambda: pub.publish(reading()), lambda: slack)
    assert node.diagnostics.level == "OK" and node.diagnostics.message == "all tendons taut"
    went_stale(harness, node, "tendon_states")
    count, solved = (
        len(slack),
        node.solved,
    )  # the node's own count: an estimate may still be on its way
    harness.spin_for(0.2)
    assert node.solved == solved  # no estimate of old data
    stream(harness, lambda: pub.publish(reading()), 0.1)
    assert harness.spin_until(lambda: node.diagnostics.level == "OK")
    assert "stale" not in node.diagnostics.message and len(slack) > count


def test_slack_estimator_decimated_stops_on_stale_readings(harness):
    node = harness.add(
        SlackEstimator(
            context=harness.context,
            parameter_overrides=[
                Parameter("input_timeout", value=TIMEOUT),
                Parameter("estimate_rate", value=50.0),
            ],
        )
    )
    probe = harness.node("probe")
    pub = probe.create_publisher(JointState, "tendon_states", SENSOR_QOS)
    assert harness.spin_until(lambda: pub.get_subscription_count() > 0)
    stream(harness, lambda: pub.publish(reading()), 0.2)
    went_stale(harness, node, "tendon_states")
    solved = node.solved
    node.latest = (
        reading()
    )  # a reading left over from before the stream stopped is not solved once stale
    harness.spin_for(0.1)
    assert node.solved == solved


def test_shape_reports_stale_vision_points(harness, default_model, fig8_goal):
    node = harness.add(
        Shape(
            context=harness.context,
            parameter_overrides=[Parameter("input_timeout", value=TIMEOUT)],
        )
    )
    probe = harness.node("probe")
    pub = probe.create_publisher(PointCloud2, "vision/points", SENSOR_QOS)
    xyz, marker = SimulatedCamera(default_model, seed=5).points(fig8_goal)
    cloud = point_cloud_message(xyz, marker, "catheter_base", probe.get_clock().now().to_msg())
    assert harness.spin_until(lambda: pub.get_subscription_count() > 0)
    stream(harness, lambda: pub.publish(cloud), 0.2, period=0.05)
    assert node.diagnostics.level == "OK" and node.diagnostics.message == "shape fitted"
    went_stale(harness, node, "vision/points")
    assert "shape fitted" in node.diagnostics.message  # the last status, marked stale
    pub.publish(cloud)
    assert harness.spin_until(
        lambda: node.diagnostics.level == "OK" and node.diagnostics.message == "shape fitted"
    )


def true_shape(model, q) -> Path:
    curve = sampled_backbone(model, q)
    from builtin_interfaces.msg import Time

    return path_message(curve.positions, curve.rotations, "catheter_base", Time())


def test_sim_camera_stops_publishing_clouds_of_an_old_shape(harness, default_model, fig8_goal):
    node = harness.add(
        SimCamera(
            context=harness.context,
            parameter_overrides=[
                Parameter("input_timeout", value=TIMEOUT),
                Parameter("rate", value=50.0),
            ],
        )
    )
    probe = harness.node("probe")
    pub = probe.create_publisher(Path, SIM_TRUE_SHAPE.name, SIM_TRUE_SHAPE.qos)
    clouds = []
    probe.create_subscription(PointCloud2, "vision/points", clouds.append, SENSOR_QOS)
    shape = true_shape(default_model, fig8_goal)
    assert harness.spin_until(lambda: pub.get_subscription_count() > 0)
    assert stream_until(harness, lambda: pub.publish(shape), lambda: clouds, period=0.03)
    assert node.diagnostics.level == "OK"
    went_stale(harness, node, "sim/true_shape")
    frames = node.frames  # the node's own count: a cloud published before may still be on its way
    harness.spin_for(0.2)
    assert node.frames == frames  # no cloud of the old shape
    count = len(clouds)
    stream(harness, lambda: pub.publish(shape), 0.2, period=0.03)
    assert harness.spin_until(lambda: node.diagnostics.level == "OK" and len(clouds) > count)


def test_configuration_command_reports_stale_tendon_states_and_refuses_a_ramp_from_them(
    harness, fig8_goal
):
    node = harness.add(
        ConfigurationCommand(
            context=harness.context,
            parameter_overrides=[
                Parameter("input_timeout", value=TIMEOUT),
                Parameter("max_tendon_speed", value=0.02),
            ],
        )
    )
    probe = harness.node("probe")
    states = probe.create_publisher(JointState, "tendon_states", SENSOR_QOS)
    goals = probe.create_publisher(Float64MultiArray, "configuration_goal", COMMAND_QOS)
    assert harness.spin_until(
        lambda: states.get_subscription_count() > 0 and goals.get_subscription_count() > 0
    )
    stream(harness, lambda: states.publish(reading(0.002)), 0.2)
    assert node.diagnostics.level == "OK"
    went_stale(harness, node, "tendon_states")
    goals.publish(configuration_message(fig8_goal))
    assert harness.spin_until(lambda: node.rejected == 1)
    assert "tendon_states stale" in node.diagnostics.message and node.commander.command is None
    stream(harness, lambda: states.publish(reading(0.002)), 0.1)
    assert harness.spin_until(lambda: "stale input" not in node.diagnostics.message)
    goals.publish(configuration_message(fig8_goal))
    assert harness.spin_until(lambda: node.commander.command is not None)
    assert (
        np.abs(node.commander.command - 0.002).max() < 0.02 * 0.05
    )  # the ramp starts at the fresh reading


def test_input_timeout_is_live(harness):
    node = harness.add(
        SlackEstimator(
            context=harness.context, parameter_overrides=[Parameter("input_timeout", value=60.0)]
        )
    )
    probe = harness.node("probe")
    pub = probe.create_publisher(JointState, "tendon_states", SENSOR_QOS)
    assert harness.spin_until(lambda: pub.get_subscription_count() > 0)
    stream(harness, lambda: pub.publish(reading()), 0.1)
    harness.spin_for(0.4)
    assert node.diagnostics.level == "OK"  # 60 s: not stale yet
    assert node.set_parameters([Parameter("input_timeout", value=TIMEOUT)])[0].successful
    went_stale(harness, node, "tendon_states")


@pytest.mark.parametrize(
    "feedback, topic, other",
    [
        ("tip", "tip_measured", "configuration_measured"),
        ("configuration", "configuration_measured", "tip_measured"),
    ],
)
def test_a_feedback_stream_never_received_is_stale_logged_once_and_clears_when_it_comes(
    harness, monkeypatch, fig8_goal, feedback, topic, other
):
    """Issue 16: ``feedback: tip`` with no ``tip_measured`` ever ran open loop, no WARN,
    ``stale_inputs`` none."""
    node = harness.add(
        ConfigurationCommand(
            context=harness.context,
            parameter_overrides=[
                Parameter("feedback", value=feedback),
                Parameter("feedback_timeout", value=TIMEOUT),
            ],
        )
    )
    log = RecordingLogger(node.get_logger())
    monkeypatch.setattr(node, "get_logger", lambda: log)
    assert harness.spin_until(
        lambda: f"stale input: {topic} (never received" in node.diagnostics.message,
        timeout=TIMEOUT + MARGIN,
    ), node.diagnostics.message
    assert node.diagnostics.level == "WARN" and node.diagnostics.values["stale_inputs"] == topic
    assert harness.spin_until(lambda: log.warnings)
    harness.spin_for(4 * TIMEOUT)  # many checks of the watch: still one line (rate-limited)
    said = [m for m in log.warnings if topic in m]
    assert len(said) == 1 and "never received" in said[0], log.warnings
    # the stream comes: no longer stale
    probe = harness.node("probe")
    if feedback == "tip":
        pub = probe.create_publisher(PoseStamped, topic, SENSOR_QOS)
        send = lambda: pub.publish(  # noqa: E731
            pose_message(
                np.array([0.0, 0.8, 0.0]),
                np.eye(3),
                "catheter_base",
                probe.get_clock().now().to_msg(),
            )
        )
    else:
        pub = probe.create_publisher(Float64MultiArray, topic, SENSOR_QOS)
        send = lambda: pub.publish(configuration_message(fig8_goal))  # noqa: E731
    assert harness.spin_until(lambda: pub.get_subscription_count() > 0)
    stream(harness, send, 0.1)
    assert harness.spin_until(lambda: node.diagnostics.values.get("stale_inputs") == "none")
    # the loop switched off: the stream is not needed, so not stale; switched to the other: that
    # one is
    assert node.set_parameters([Parameter("feedback", value="none")])[0].successful
    harness.spin_for(TIMEOUT + 0.2)
    assert node.diagnostics.values.get("stale_inputs") == "none"
    other_mode = "configuration" if feedback == "tip" else "tip"
    assert node.set_parameters([Parameter("feedback", value=other_mode)])[0].successful
    assert harness.spin_until(
        lambda: f"stale input: {other} (never received" in node.diagnostics.message,
        timeout=TIMEOUT + MARGIN,
    ), node.diagnostics.message
