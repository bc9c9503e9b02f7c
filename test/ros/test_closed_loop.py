"""configuration_command in-process (issue 10): the constrained method, tip goals and the closed
loop.

The loop test runs the real ``tendon_drive`` (linear plant) whose catheter is
stiffer than the commander's model — the mismatch every real catheter has —
and closes the loop on the plant's true tip published as ``tip_measured``
(with the camera's noise), so the commander's loop is tested on its own; the
whole chain through ``sim_camera`` and ``shape`` runs in the demo and the
system tests.
"""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Path
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from catheter_control.control.task_space import TipInverse
from catheter_control.model import SlackSolver, backbone
from catheter_control.model.scenarios import fig8_goal, fig9_goal
from catheter_control.model.tip import tip_kinematics
from catheter_control.nodes.configuration_command import ConfigurationCommand
from catheter_control.nodes.tendon_drive import TendonDrive
from catheter_control.ros.conversions import (
    configuration_from_message,
    configuration_message,
    path_from_message,
    pose_message,
    tangent_frame,
)
from catheter_control.ros.interface import (
    BASE_FRAME,
    CONFIGURATION_GOAL,
    CONFIGURATION_REFERENCE,
    PREDICTED_CONFIGURATION,
    SIM_TRUE_SHAPE,
    TENDON_COMMAND,
    TIP_GOAL,
    TIP_MEASURED,
    TRACKING_ERROR,
)
from ros_helpers import RecordingLogger

MIN_TENSION = 0.2  # N, the default pre-tension
BOUND = 1e-6  # N, the constrained inverse's bound tolerance


class Probe:
    """Publishes goals and collects what configuration_command publishes."""

    def __init__(self, harness) -> None:
        self.h = harness
        self.node = harness.node("loop_probe")
        self.goal = self.node.create_publisher(
            CONFIGURATION_GOAL.type, CONFIGURATION_GOAL.name, CONFIGURATION_GOAL.qos
        )
        self.tip_goal = self.node.create_publisher(TIP_GOAL.type, TIP_GOAL.name, TIP_GOAL.qos)
        self.tip_measured = self.node.create_publisher(
            TIP_MEASURED.type, TIP_MEASURED.name, TIP_MEASURED.qos
        )
        self.commands: list = []
        self.predicted: list = []
        self.references: list = []
        self.errors: list = []
        self.node.create_subscription(
            JointState, TENDON_COMMAND.name, self.commands.append, TENDON_COMMAND.qos
        )
        self.node.create_subscription(
            Float64MultiArray,
            PREDICTED_CONFIGURATION.name,
            self.predicted.append,
            PREDICTED_CONFIGURATION.qos,
        )
        self.node.create_subscription(
            Float64MultiArray,
            CONFIGURATION_REFERENCE.name,
            self.references.append,
            CONFIGURATION_REFERENCE.qos,
        )
        self.node.create_subscription(
            Vector3Stamped, TRACKING_ERROR.name, self.errors.append, TRACKING_ERROR.qos
        )

    def connected(self) -> bool:
        return self.h.spin_until(
            lambda: self.goal.get_subscription_count() > 0
            and self.tip_goal.get_subscription_count() > 0
        )

    def send_tip(self, position, tangent=(0.0, 1.0, 0.0), frame=BASE_FRAME) -> None:
        msg = pose_message(
            position,
            tangent_frame(np.asarray(tangent, float)),
            frame,
            self.node.get_clock().now().to_msg(),
        )
        self.tip_goal.publish(msg)


def angle_deg(model, q, section: int) -> float:
    return float(
        np.degrees(
            np.hypot(q[3 * section], q[3 * section + 1])
            * model.parameters.sections[section].length
        )
    )


def test_constrained_method_keeps_every_tendon_taut_on_fig8(harness, default_model):
    node = harness.add(
        ConfigurationCommand(
            context=harness.context, parameter_overrides=[Parameter("method", value="constrained")]
        )
    )
    probe = Probe(harness)
    assert probe.connected()
    probe.goal.publish(configuration_message(fig8_goal(default_model)))
    assert harness.spin_until(lambda: probe.commands and probe.predicted and probe.references)
    command = probe.commands[-1]
    assert (
        min(command.effort) >= MIN_TENSION - BOUND
    )  # every tendon taut, as the model predicts it
    predicted = configuration_from_message(probe.predicted[-1], 3)
    assert angle_deg(default_model, predicted, 1) <= 0.5  # eq. 9 gives 3.1 deg through slack
    assert abs(angle_deg(default_model, predicted, 2) - 90.0) <= 1.0
    slack = SlackSolver(default_model).solve(np.array(command.position))
    assert slack.slack_tendons == ()  # what the slack-aware model predicts equals A y
    assert np.allclose(slack.configuration, predicted, atol=1e-9)
    # 89.8 deg, not 90: with tendon_2 on its pre-tension floor the goal is not exactly reachable
    # taut, and says so
    assert node.diagnostics.level == "WARN" and "every tendon taut" in node.diagnostics.message
    assert "tendon_2 min" in node.diagnostics.values["tension_bounds_active"]


def test_tip_goal_is_commanded_through_the_task_space_inverse(harness, default_model):
    node = harness.add(ConfigurationCommand(context=harness.context))
    probe = Probe(harness)
    assert probe.connected()
    target = backbone(default_model, fig9_goal(default_model)).tip_position
    probe.send_tip(target)
    assert harness.spin_until(lambda: probe.commands and probe.references)
    command = np.array(probe.commands[-1].position)
    assert min(probe.commands[-1].effort) >= MIN_TENSION - BOUND
    reached = SlackSolver(default_model).solve(command)
    assert reached.slack_tendons == ()
    tip = backbone(default_model, reached.configuration).tip_position
    assert np.linalg.norm(tip - target) <= node.commander.settings["tip_tolerance"] * 1.01
    reference = configuration_from_message(probe.references[-1], 3)
    assert np.allclose(reference, reached.configuration, atol=1e-9)
    assert node.diagnostics.values["tip_goal_reachable"] == "True"
    # the same answer as the library's (the command line's) task-space inverse from the same start
    expected = TipInverse(default_model).solve(target)
    assert np.allclose(command, expected.displacements, atol=1e-7)


def test_an_unreachable_tip_goal_is_answered_with_the_closest_reachable_tip_and_a_warning(
    harness, default_model
):
    node = harness.add(ConfigurationCommand(context=harness.context))
    probe = Probe(harness)
    assert probe.connected()
    probe.send_tip([0.0, -0.2, 0.0])  # behind the base
    assert harness.spin_until(lambda: probe.commands)
    assert node.diagnostics.level == "WARN" and "unreachable" in node.diagnostics.message
    effort = np.array(probe.commands[-1].effort)
    assert effort.min() >= MIN_TENSION - BOUND and effort.max() <= 20.0 + BOUND
    position = np.array(probe.commands[-1].position)
    assert position.min() >= -0.005 - 1e-12 and position.max() <= 0.02 + 1e-12


@pytest.mark.parametrize(
    "mutate, reason",
    [
        (lambda m: setattr(m.header, "frame_id", "world"), "expected a pose in frame"),
        (lambda m: setattr(m.pose.position, "x", float("nan")), "position.x"),
        (lambda m: [setattr(m.pose.orientation, k, 0.0) for k in "xyzw"], "zero quaternion"),
    ],
)
def test_bad_tip_goals_are_refused_and_the_last_command_kept(
    harness, default_model, mutate, reason
):
    node = harness.add(ConfigurationCommand(context=harness.context))
    probe = Probe(harness)
    assert probe.connected()
    probe.goal.publish(configuration_message(fig8_goal(default_model)))
    assert harness.spin_until(lambda: probe.commands)
    good = node.commander.command.copy()
    msg = pose_message(
        [0.0, 0.8, 0.01], np.eye(3), BASE_FRAME, probe.node.get_clock().now().to_msg()
    )
    mutate(msg)
    probe.tip_goal.publish(msg)
    assert harness.spin_until(lambda: node.rejected == 1)
    assert reason in node.diagnostics.message and node.diagnostics.level == "WARN"
    assert np.array_equal(node.commander.command, good)


def test_a_refused_parameter_change_changes_nothing(harness):
    node = harness.add(ConfigurationCommand(context=harness.context))
    before = dict(node.commander.settings)
    result = node.set_parameters_atomically(
        [Parameter("feedback", value="tip"), Parameter("min_tension", value=30.0)]
    )
    assert not result.successful and "tension_limit" in result.reason
    assert node.commander.settings == before and node.commander.feedback is None
    assert node.get_parameter("feedback").value == "none"
    assert not node.set_parameters([Parameter("feedback", value="vision")])[
        0
    ].successful  # not a mode


class TipFromTruth:
    """Publishes the plant's true tip (``sim/true_shape``'s last pose) as ``tip_measured``, with
    camera noise."""

    def __init__(self, probe: Probe, noise: float = 0.2e-3, seed: int = 3) -> None:
        self.probe, self.noise, self.rng = probe, noise, np.random.default_rng(seed)
        self.paused = False
        self.true_tips: list = []
        probe.node.create_subscription(Path, SIM_TRUE_SHAPE.name, self.on_path, SIM_TRUE_SHAPE.qos)

    def on_path(self, msg: Path) -> None:
        points, frames = path_from_message(msg)
        self.true_tips.append(points[-1])
        if self.paused:
            return
        measured = points[-1] + self.rng.normal(0.0, self.noise, 3)
        self.probe.tip_measured.publish(
            pose_message(measured, frames[-1], BASE_FRAME, msg.header.stamp)
        )


def test_tip_feedback_removes_a_model_mismatch_on_the_linear_plant(harness, default_model):
    """The plant's sections are 30 % stiffer than the commander's model: open loop misses, the tip
    loop does not."""
    catheter = default_model.parameters.to_ros_parameters()
    catheter["section_bending_stiffness"] = [
        v * (1.3 if i else 1.0) for i, v in enumerate(catheter["section_bending_stiffness"])
    ]
    drive = harness.add(
        TendonDrive(
            context=harness.context,
            parameter_overrides=[
                *(Parameter(f"catheter.{k}", value=v) for k, v in catheter.items()),
                Parameter("true_shape_rate", value=30.0),
                # its loop shares this executor with the commander and the test's camera (never so
                # in the suite): on a loaded machine their callbacks hold its tick past the default
                # 0.25 s (test_drive_safety tests the watchdog)
                Parameter("enable_on_start", value=True),
                Parameter("loop_timeout", value=5.0),
            ],
        )
    )
    node = harness.add(
        ConfigurationCommand(
            context=harness.context, parameter_overrides=[Parameter("method", value="constrained")]
        )
    )
    probe = Probe(harness)
    camera = TipFromTruth(probe)
    assert probe.connected()
    goal = fig9_goal(default_model)
    goal_tip = tip_kinematics(default_model, goal, jacobian=False).position
    probe.goal.publish(configuration_message(goal))
    assert harness.spin_until(lambda: len(camera.true_tips) > 30, timeout=20.0)
    harness.spin_for(1.5)  # the spools settle
    open_loop = np.linalg.norm(np.mean(camera.true_tips[-10:], axis=0) - goal_tip)
    assert open_loop > 1e-3  # the mismatch is visible: > 1 mm
    assert probe.errors  # tracking_error is published open loop too
    assert node.set_parameters([Parameter("feedback", value="tip")])[0].successful
    # the last second: the steady state (true tip; the 0.2 mm measurement noise is integrated with
    # gain 3/s), reached in ~4 s here; waited for (a loaded machine runs fewer loop iterations per
    # second)
    count = len(camera.true_tips)

    def converged() -> bool:
        tips = np.array(camera.true_tips[-30:])
        return (
            len(camera.true_tips) > count + 30
            and np.linalg.norm(tips.mean(axis=0) - goal_tip) <= 0.2e-3
            and np.linalg.norm(tips - goal_tip, axis=1).max() <= 1e-3
        )

    harness.spin_until(converged, timeout=60.0)
    closed = np.linalg.norm(np.array(camera.true_tips[-30:]) - goal_tip, axis=1)
    assert np.linalg.norm(np.mean(camera.true_tips[-30:], axis=0) - goal_tip) <= 0.2e-3, (
        open_loop,
        closed,
        drive.diagnostics.message,
    )
    assert closed.max() <= 1e-3, (open_loop, closed)
    efforts = np.array([c.effort for c in probe.commands[-60:]])
    assert efforts.min() >= MIN_TENSION - BOUND and efforts.max() <= 20.0 + BOUND
    # the camera stops: the correction is held and the node says the measurement is stale
    camera.paused = True
    harness.spin_for(0.2)  # frames already on their way arrive
    correction = node.commander.feedback.correction.copy()
    harness.spin_for(node.commander.settings["feedback_timeout"] + 0.5)
    assert np.array_equal(node.commander.feedback.correction, correction)
    assert node.diagnostics.level == "WARN" and TIP_MEASURED.name in node.diagnostics.message
    camera.paused = False
    assert harness.spin_until(lambda: node.diagnostics.level == "OK", timeout=3.0)


def _drive(harness, **parameters):
    # in-process, one executor thread runs both nodes: a long tip solve must not look like a
    # stalled drive loop
    return harness.add(
        TendonDrive(
            context=harness.context,
            parameter_overrides=[
                Parameter("enable_on_start", value=True),
                Parameter("loop_timeout", value=10.0),
                *(Parameter(k, value=v) for k, v in parameters.items()),
            ],
        )
    )


def test_the_commander_bounds_itself_by_the_drives_live_tension_limit_less_the_margin(
    harness, default_model, monkeypatch
):
    """Issue 16 §1: the commander's 20 N against the drive's 20 N is refused: ERROR naming both and
    the margin,
    /diagnostics ERROR, and the safe value (16 N) bounds every command; the drive's limit lowered
    live follows."""
    node = harness.add(
        ConfigurationCommand(
            context=harness.context, parameter_overrides=[Parameter("tension_limit", value=20.0)]
        )
    )
    errors = RecordingLogger(node.get_logger())
    monkeypatch.setattr(node, "get_logger", lambda: errors)
    assert (
        node.commander.settings["tension_limit"] == 20.0 and node.drive_limits is None
    )  # no drive yet
    drive = _drive(harness)
    assert harness.spin_until(lambda: node.drive_limits is not None, timeout=10.0)
    assert node.commander.settings["tension_limit"] == pytest.approx(16.0)
    assert (
        node.get_parameter("tension_limit").value == 20.0
    )  # the parameter is the user's; the bound is safe
    assert any(
        "configuration_command tension_limit 20 N" in e
        and "tendon_drive tension_limit 20 N" in e
        and "20%" in e
        for e in errors.errors
    ), errors.errors
    assert (
        node.diagnostics.level == "ERROR"
        and node.diagnostics.values["drive_limits"] == "margin violated"
    )
    probe = Probe(harness)
    assert probe.connected()
    probe.send_tip([0.0, -0.2, 0.0])  # unreachable: a tendon on the bound
    assert harness.spin_until(
        lambda: probe.commands and max(probe.commands[-1].effort) >= 16.0 - 1e-3
    )
    assert max(probe.commands[-1].effort) <= 16.0 + BOUND
    assert (
        node.diagnostics.level == "ERROR" and "limits:" in node.diagnostics.message
    )  # the status keeps saying so
    # a live change into the drive's limit is refused; the drive's limit lowered live bounds the
    # commander
    assert not node.set_parameters([Parameter("tension_limit", value=19.0)])[0].successful
    assert drive.set_parameters([Parameter("tension_limit", value=10.0)])[0].successful
    assert harness.spin_until(
        lambda: node.commander.settings["tension_limit"] == pytest.approx(8.0), timeout=10.0
    )
    assert drive.supervisor.fault_reason == ""


def test_within_the_margin_nothing_is_reported_and_a_live_change_beyond_it_is_refused(harness):
    node = harness.add(ConfigurationCommand(context=harness.context))
    _drive(harness)
    assert harness.spin_until(lambda: node.margin is not None, timeout=10.0)
    assert node.margin.ok and node.commander.settings["tension_limit"] == 16.0
    result = node.set_parameters([Parameter("tension_limit", value=18.0)])[0]
    assert not result.successful and "at most 16 N" in result.reason
    assert (
        node.commander.settings["tension_limit"] == 16.0
        and node.get_parameter("tension_limit").value == 16.0
    )
    assert node.set_parameters([Parameter("tension_limit", value=15.0)])[0].successful
    assert node.commander.settings["tension_limit"] == 15.0
