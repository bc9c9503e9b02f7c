"""CatheterClient in-process: the settle tolerance is the running drive's, services, goals without
a commander."""

from __future__ import annotations

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import Vector3Stamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter
from rclpy.time import Time

from catheter_control.model import InverseKinematics
from catheter_control.nodes.tendon_drive import TendonDrive
from catheter_control.ros.client import CatheterClient, ClientError
from catheter_control.ros.conversions import (
    configuration_message,
    joint_state_message,
    path_message,
    pose_message,
    tangent_frame,
    tip_from_pose,
)
from catheter_control.ros.interface import (
    BASE_FRAME,
    CONFIGURATION_REFERENCE,
    DEFAULT_NAMESPACE,
    SIM_TRUE_SHAPE,
    SLACK,
    TENDON_COMMAND,
    TENDON_STATES,
    TIP_GOAL,
    TIP_MEASURED,
    TRACKING_ERROR,
)
from catheter_control.drive.spool import SpoolParameters

from ros_helpers import TENDONS, RosHarness

#: A spool unlike the default: softer servo (kp 0.9 instead of 1.8 N m/rad) on a larger spool (8
#: mm, not 5 mm), i.e. a steady-state error r^2 / kp about five times the default's per newton; the
#: paper's PD servo (no tension feed-forward), whose droop under load the settle tolerance must
#: cover.
OTHER_SPOOL = [
    Parameter("kp", value=0.9),
    Parameter("spool_radius", value=8e-3),
    Parameter("tension_feedforward", value=False),
]


@pytest.fixture
def suite():
    """A tendon drive with OTHER_SPOOL in /catheter and a client spun by the same executor."""
    h = RosHarness()
    drive = h.add(
        TendonDrive(
            context=h.context,
            namespace=DEFAULT_NAMESPACE,
            parameter_overrides=[*OTHER_SPOOL, Parameter("torque_sensor_noise", value=0.0)],
        )
    )
    client = CatheterClient(context=h.context, executor=h.executor)
    yield h, drive, client
    client.close()
    h.close()


def test_spool_parameters_and_tolerance_are_the_running_drives(suite):
    h, drive, client = suite
    spool = client.spool_parameters()
    assert spool == drive.backend.spool_parameters
    assert spool.kp == 0.9 and spool.spool_radius == 8e-3
    assert spool != SpoolParameters()
    # the tolerance of a 1 N load: the drive's servo error (r^2 T / kp) with 20 % margin, plus 5
    # counts
    expected = float(spool.steady_state_error(1.2)) + 5 * spool.count_displacement
    default = SpoolParameters()
    assert client.settle_tolerance([1.0, 0.5]) == pytest.approx(expected, rel=1e-12)
    assert client.settle_tolerance([1.0]) > 2.5 * (
        float(default.steady_state_error(1.2)) + 5 * default.count_displacement
    )


def test_settles_with_the_drives_tolerance_where_a_default_spool_would_not(
    suite, default_model, fig8_goal
):
    h, drive, client = suite
    # stands in for configuration_command: the Fig. 8 command with its model tensions, re-published
    # at 50 Hz
    commander = h.add(
        rclpy.create_node("commander_probe", namespace=DEFAULT_NAMESPACE, context=h.context)
    )
    command_pub = commander.create_publisher(
        TENDON_COMMAND.type, TENDON_COMMAND.name, TENDON_COMMAND.qos
    )
    solution = InverseKinematics(default_model).solve(fig8_goal)
    target, tensions = solution.displacements, solution.predicted.tensions
    commander.create_timer(
        0.02,
        lambda: command_pub.publish(
            joint_state_message(
                drive.names, commander.get_clock().now().to_msg(), target, effort=tensions
            )
        ),
    )

    assert client.wait_until_settled(
        timeout=10.0
    )  # tolerance from the drive's parameters and the command's tensions
    state, command = client.tendon_states(), client.latest_command()
    assert state.names == command.names == tuple(drive.names)
    assert command.effort == pytest.approx(tensions)
    error = np.abs(state.position - command.position).max()
    assert error <= client.settle_tolerance()
    # the defect: a tolerance from a default SpoolParameters() is below the servo error of this
    # drive, so a client computing it that way waits for a settle that never comes
    default = SpoolParameters()
    default_tolerance = (
        float(default.steady_state_error(1.2 * tensions.max())) + 5 * default.count_displacement
    )
    assert error > default_tolerance
    assert not client.wait_until_settled(timeout=0.5, tolerance=default_tolerance)


def test_drive_services(suite):
    h, drive, client = suite
    assert client.estop().success
    assert h.spin_until(lambda: drive.supervisor.fault_reason == "estop")
    assert client.reset_fault().success
    assert client.enable().success
    assert h.spin_until(lambda: drive.supervisor.mode.name == "ENABLED")
    assert client.enable(False).success
    assert drive.supervisor.mode.name == "DISABLED"


def test_goal_without_a_commander_says_so(suite):
    h, drive, client = suite
    with pytest.raises(ClientError, match="no subscriber of /catheter/configuration_goal"):
        client.send_goal(np.zeros(9), timeout=0.3)
    with pytest.raises(ClientError, match="no goal sent"):
        client.wait_for_command(timeout=0.1)


# ------------------------------------------------------------------ task space, closed loop (issue
# 10)
@pytest.fixture
def probe():
    """A client and a probe node standing in for the suite's publishers (no drive: the probe owns
    every stream)."""
    h = RosHarness()
    node = h.add(rclpy.create_node("suite_probe", namespace=DEFAULT_NAMESPACE, context=h.context))
    client = CatheterClient(context=h.context, executor=h.executor, tendon_names=TENDONS)
    yield h, node, client
    client.close()
    h.close()


def _publish(h, client, publisher, topic, msg) -> None:
    before = client.count(topic)
    publisher.publish(msg)
    assert h.spin_until(lambda: client.count(topic) > before), f"{topic.name} did not arrive"


def _stamp(seconds: float):
    return Time(nanoseconds=int(round(seconds * 1e9))).to_msg()


def test_tip_goal_is_a_pose_in_the_base_frame_with_the_tangent_as_y_axis(probe):
    h, node, client = probe
    received = []
    node.create_subscription(TIP_GOAL.type, TIP_GOAL.name, received.append, TIP_GOAL.qos)
    tangent = np.array([0.3, 0.2, 0.9])
    client.send_tip_goal([0.01, 0.82, 0.05], tangent)
    assert h.spin_until(lambda: received)
    position, direction = tip_from_pose(received[-1], TIP_GOAL.name, BASE_FRAME)
    assert received[-1].header.frame_id == BASE_FRAME
    assert position == pytest.approx([0.01, 0.82, 0.05], abs=1e-15)
    assert direction == pytest.approx(tangent / np.linalg.norm(tangent), abs=1e-12)
    client.send_tip_goal([0.0, 0.8, 0.0])  # no tangent: the identity (the straight catheter's +y)
    assert h.spin_until(lambda: len(received) == 2)
    assert tip_from_pose(received[-1], TIP_GOAL.name, BASE_FRAME)[1] == pytest.approx(
        [0, 1, 0], abs=1e-15
    )


@pytest.mark.parametrize(
    "position, tangent, match",
    [
        ([0.0, np.nan, 0.0], None, "position: expected 3 finite values"),
        ([0.0, 0.8], None, "position: expected 3 finite values"),
        ("far", None, "position: expected 3 finite values"),
        ([0.0, 0.8, 0.0], [0.0, 0.0, 0.0], "tangent: expected a non-zero direction"),
        ([0.0, 0.8, 0.0], [0.0, np.inf, 0.0], "tangent: expected 3 finite values"),
    ],
)
def test_bad_tip_goal_is_refused_naming_the_field(probe, position, tangent, match):
    h, node, client = probe
    received = []
    node.create_subscription(TIP_GOAL.type, TIP_GOAL.name, received.append, TIP_GOAL.qos)
    with pytest.raises(ValueError, match=match):
        client.send_tip_goal(position, tangent)
    h.spin_for(0.1)
    assert not received


def test_tip_goal_without_a_commander_says_so(probe):
    h, node, client = probe
    with pytest.raises(ClientError, match="no subscriber of /catheter/tip_goal"):
        client.send_tip_goal([0.0, 0.8, 0.0], timeout=0.3)


def test_latest_tip_tracking_error_reference_and_true_tip(probe):
    h, node, client = probe
    assert (
        client.tip_measured() is None
        and client.tracking_error() is None
        and client.true_tip() is None
    )
    assert client.configuration_reference() is None and client.true_shape() is None
    tip_pub = node.create_publisher(TIP_MEASURED.type, TIP_MEASURED.name, TIP_MEASURED.qos)
    error_pub = node.create_publisher(TRACKING_ERROR.type, TRACKING_ERROR.name, TRACKING_ERROR.qos)
    true_pub = node.create_publisher(SIM_TRUE_SHAPE.type, SIM_TRUE_SHAPE.name, SIM_TRUE_SHAPE.qos)
    reference_pub = node.create_publisher(
        CONFIGURATION_REFERENCE.type, CONFIGURATION_REFERENCE.name, CONFIGURATION_REFERENCE.qos
    )
    tangent = np.array([0.0, 0.6, 0.8])
    _publish(
        h,
        client,
        tip_pub,
        TIP_MEASURED,
        pose_message([0.01, 0.8, 0.03], tangent_frame(tangent), BASE_FRAME, _stamp(12.5)),
    )
    seen = client.tip_measured()
    assert seen.position == pytest.approx([0.01, 0.8, 0.03]) and seen.tangent == pytest.approx(
        tangent
    )
    assert seen.stamp == pytest.approx(12.5)
    error = Vector3Stamped()
    error.vector.x, error.vector.y, error.vector.z = 1e-3, -2e-3, 3e-4
    _publish(h, client, error_pub, TRACKING_ERROR, error)
    assert client.tracking_error() == pytest.approx([1e-3, -2e-3, 3e-4])
    points = np.array([[0.0, 0.0, 0.0], [0.0, 0.5, 0.0], [0.002, 0.82, 0.04]])
    _publish(
        h,
        client,
        true_pub,
        SIM_TRUE_SHAPE,
        path_message(points, np.repeat(np.eye(3)[None], 3, axis=0), BASE_FRAME, _stamp(1.0)),
    )
    assert client.true_tip() == pytest.approx(points[-1])
    assert client.true_shape()[0] == pytest.approx(points)
    q = np.arange(9.0) * 0.5
    _publish(h, client, reference_pub, CONFIGURATION_REFERENCE, configuration_message(q))
    assert client.configuration_reference() == pytest.approx(q)


def test_recording_measures_errors_against_the_goal_active_at_capture_time(probe):
    """The vision tip is compared with the goal of its capture stamp, not of its arrival: a
    measurement taken
    before a new goal but arriving after it is still an error to the old goal."""
    h, node, client = probe
    node.create_subscription(TIP_GOAL.type, TIP_GOAL.name, lambda msg: None, TIP_GOAL.qos)
    tip_pub = node.create_publisher(TIP_MEASURED.type, TIP_MEASURED.name, TIP_MEASURED.qos)
    true_pub = node.create_publisher(SIM_TRUE_SHAPE.type, SIM_TRUE_SHAPE.name, SIM_TRUE_SHAPE.qos)
    states_pub = node.create_publisher(TENDON_STATES.type, TENDON_STATES.name, TENDON_STATES.qos)
    slack_pub = node.create_publisher(SLACK.type, SLACK.name, SLACK.qos)
    g0, g1 = np.array([0.0, 0.8, 0.05]), np.array([0.01, 0.8, 0.05])

    def tip(position, stamp):
        _publish(
            h,
            client,
            tip_pub,
            TIP_MEASURED,
            pose_message(position, np.eye(3), BASE_FRAME, _stamp(stamp)),
        )

    def true(position, stamp):
        points = np.array([[0.0, 0.0, 0.0], position])
        _publish(
            h,
            client,
            true_pub,
            SIM_TRUE_SHAPE,
            path_message(points, np.repeat(np.eye(3)[None], 2, axis=0), BASE_FRAME, _stamp(stamp)),
        )

    tip(g0, client.now())  # before the recording: not in it
    client.start_recording(goal_tip=g0)
    start = client.now()
    tip(g0 + [1e-3, 0, 0], start + 0.01)
    true(g0 + [0, 0, 4e-4], start + 0.01)
    _publish(
        h,
        client,
        states_pub,
        TENDON_STATES,
        joint_state_message(
            TENDONS, _stamp(start + 0.01), np.zeros(4), effort=np.array([0.5, 6.5, 0.2, 1.0])
        ),
    )
    _publish(
        h,
        client,
        slack_pub,
        SLACK,
        joint_state_message(TENDONS, _stamp(start + 0.01), np.array([0.0, 0.0, 3e-5, 0.0])),
    )
    h.spin_for(0.05)
    captured_before_goal = client.now()
    h.spin_for(0.05)
    client.send_tip_goal(g1)
    after = client.now() + 0.01
    tip(g1 + [0, 2e-3, 0], after)
    tip(g0 + [0, 0, 3e-3], captured_before_goal)  # arrives last, taken before g1 went out
    true(g1 + [5e-4, 0, 0], after)
    record = client.stop_recording()
    assert not client.recording

    times, errors = record.vision_error()
    assert errors.tolist() == pytest.approx(
        [1e-3, 3e-3, 2e-3], abs=1e-12
    )  # sorted by capture stamp
    assert np.all(np.diff(times) > 0) and times[0] >= 0
    assert record.true_error()[1].tolist() == pytest.approx([4e-4, 5e-4], abs=1e-12)
    np.testing.assert_allclose(record.goal_tip, [g0, g1], atol=1e-15)
    assert record.max_tension() == pytest.approx(6.5) and record.min_tension() == pytest.approx(
        0.2
    )
    assert record.slack_tendons() == ("tendon_2",)
    assert record.slack_tendons(threshold=1e-4) == ()
    later = record.between(times[1] + 1e-6)
    assert later.vision_error()[1].tolist() == pytest.approx([2e-3], abs=1e-12)
    assert later.tensions.shape == (0, 4)
    with pytest.raises(ClientError, match="not recording"):
        client.stop_recording()


def test_set_feedback_sets_gains_before_the_mode_and_reports_refusals(probe):
    h, node, client = probe
    # stands in for configuration_command's parameters: refuses a gain <= 0 as the node's range
    # does
    commander = h.add(
        rclpy.create_node("configuration_command", namespace=DEFAULT_NAMESPACE, context=h.context)
    )
    commander.declare_parameter("feedback", "none")
    commander.declare_parameter("feedback_gain", 1.0)
    commander.declare_parameter("feedback_timeout", 0.5)
    order = []

    def on_set(parameters):
        order.extend(p.name for p in parameters)
        bad = [p for p in parameters if p.name == "feedback_gain" and p.value <= 0]
        return SetParametersResult(
            successful=not bad, reason="feedback_gain: expected > 0" if bad else ""
        )

    commander.add_on_set_parameters_callback(on_set)
    client.set_feedback("tip", gain=4.0, feedback_timeout=0.25)
    assert commander.get_parameter("feedback").value == "tip"
    assert commander.get_parameter("feedback_gain").value == 4.0
    assert commander.get_parameter("feedback_timeout").value == 0.25
    assert order[-1] == "feedback" and set(order[:-1]) == {"feedback_gain", "feedback_timeout"}
    with pytest.raises(ClientError, match="refused feedback_gain: feedback_gain: expected > 0"):
        client.set_feedback("configuration", gain=-1.0)
    assert (
        commander.get_parameter("feedback").value == "tip"
    )  # the mode did not switch with a refused gain
    with pytest.raises(ValueError, match="mode: expected one of none, configuration, tip"):
        client.set_feedback("closed")
