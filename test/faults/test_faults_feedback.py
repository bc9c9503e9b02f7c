"""Fault kinds on configuration_command's task-space and closed-loop inputs (issue 10).

``tip_goal`` faults are refused with a reason naming the field and the last
good command stays. Measurement faults (``tip_measured``,
``configuration_measured``) are not integrated: the correction and the
command stay exactly as they were, the node WARNs with the reason, nothing
escapes a callback, and the next good measurement is used.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from catheter_control.model import backbone
from catheter_control.model.scenarios import fig9_goal
from catheter_control.nodes.configuration_command import ConfigurationCommand
from catheter_control.nodes.tendon_drive import TendonDrive
from catheter_control.ros.conversions import configuration_message, pose_message, tangent_frame
from catheter_control.ros.interface import (
    BASE_FRAME,
    CONFIGURATION_GOAL,
    CONFIGURATION_MEASURED,
    TENDON_STATES,
    TIP_GOAL,
    TIP_MEASURED,
)

TIP_GOAL_AREA = "topics: tip_goal"
TIP_AREA = "topics: tip_measured"
CONFIGURATION_AREA = "topics: configuration_measured"


def kind(area: str, words: str, *args):
    return pytest.param(*args, marks=[pytest.mark.fault(area, words)], id=words)


def _stamp(node, offset: float = 0.0) -> Time:
    ns = node.get_clock().now().nanoseconds + int(offset * 1e9)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _pose(node, position, offset: float = 0.0, frame: str = BASE_FRAME):
    return pose_message(
        np.asarray(position, float),
        tangent_frame(np.array([0.0, 1.0, 0.0])),
        frame,
        _stamp(node, offset),
    )


def _set(msg, path: str, value):
    target = msg
    *parents, leaf = path.split(".")
    for name in parents:
        target = getattr(target, name)
    setattr(target, leaf, value)
    return msg


class Loop:
    """configuration_command with a goal commanded, and a probe publishing its inputs."""

    def __init__(self, harness, default_model, feedback: str, **parameters) -> None:
        self.h = harness
        self.node = harness.add(
            ConfigurationCommand(
                context=harness.context,
                parameter_overrides=[
                    Parameter("method", value="constrained"),
                    Parameter("feedback", value=feedback),
                    *(Parameter(k, value=v) for k, v in parameters.items()),
                ],
            )
        )
        self.probe = harness.node("feedback_fault_probe")
        self.pubs = {
            t.name: self.probe.create_publisher(t.type, t.name, t.qos)
            for t in (CONFIGURATION_GOAL, TIP_GOAL, TIP_MEASURED, CONFIGURATION_MEASURED)
        }
        assert harness.spin_until(
            lambda: all(p.get_subscription_count() > 0 for p in self.pubs.values())
        )
        self.goal = fig9_goal(default_model)
        self.tip = backbone(default_model, self.goal).tip_position
        self.pubs[CONFIGURATION_GOAL.name].publish(configuration_message(self.goal))
        assert harness.spin_until(lambda: self.node.commander.command is not None)

    def good_tip(self, error: float = 0.3e-3) -> None:
        before = self.node.feedback_counts["accepted"]
        self.pubs[TIP_MEASURED.name].publish(_pose(self.node, self.tip + [error, 0.0, 0.0]))
        assert self.h.spin_until(lambda: self.node.feedback_counts["accepted"] > before)

    def bad(self, topic: str, msg, reason: str) -> None:
        node = self.node
        correction, command = (
            node.commander.feedback.correction.copy(),
            node.commander.command.copy(),
        )
        before = node.feedback_counts["rejected"]
        self.pubs[topic].publish(msg)
        assert self.h.spin_until(lambda: node.feedback_counts["rejected"] > before), "not refused"
        d = node.diagnostics
        assert d.level == "WARN" and reason in d.message, (d.level, d.message)
        assert "callback_failures" not in d.values
        assert np.array_equal(node.commander.feedback.correction, correction)  # nothing integrated
        assert np.array_equal(node.commander.command, command)


# ------------------------------------------------------------------------------------------
# tip_goal
TIP_GOAL_KINDS = [
    kind(
        TIP_GOAL_AREA,
        "NaN position",
        lambda n: _set(_pose(n, [0, 0.8, 0.01]), "pose.position.y", math.nan),
        "position.y",
    ),
    kind(
        TIP_GOAL_AREA,
        "inf position",
        lambda n: _set(_pose(n, [0, 0.8, 0.01]), "pose.position.z", math.inf),
        "position.z",
    ),
    kind(
        TIP_GOAL_AREA,
        "NaN orientation",
        lambda n: _set(_pose(n, [0, 0.8, 0.01]), "pose.orientation.w", math.nan),
        "orientation.w",
    ),
    kind(
        TIP_GOAL_AREA,
        "zero quaternion",
        lambda n: [_set(_pose(n, [0, 0.8, 0.01]), f"pose.orientation.{k}", 0.0) for k in "xyzw"][
            -1
        ],
        "zero quaternion",
    ),
    kind(
        TIP_GOAL_AREA,
        "pose in another frame",
        lambda n: _pose(n, [0, 0.8, 0.01], frame="world"),
        "expected a pose in frame 'catheter_base'",
    ),
    kind(
        TIP_GOAL_AREA,
        "position in millimetres",
        lambda n: _pose(n, [0.0, 800.0, 10.0]),
        "expected a tip within twice the catheter's length",
    ),
    kind(
        TIP_GOAL_AREA,
        "position 1e300",
        lambda n: _pose(n, [1e300, 0.0, 0.0]),
        "expected a tip within twice the catheter's length",
    ),
]


@pytest.mark.parametrize("make, reason", TIP_GOAL_KINDS)
def test_tip_goal_faults(harness, default_model, make, reason):
    loop = Loop(harness, default_model, "none")
    node = loop.node
    good = node.commander.command.copy()
    before = node.rejected
    loop.pubs[TIP_GOAL.name].publish(make(loop.probe))
    assert harness.spin_until(lambda: node.rejected > before)
    assert (
        node.diagnostics.level == "WARN" and reason in node.diagnostics.message
    ), node.diagnostics.message
    assert "callback_failures" not in node.diagnostics.values
    assert np.array_equal(node.commander.command, good)
    loop.pubs[TIP_GOAL.name].publish(
        _pose(loop.probe, loop.tip)
    )  # alive: the next good goal is commanded
    assert harness.spin_until(
        lambda: not np.array_equal(node.commander.command, good)
        or node.diagnostics.message.startswith("tip goal")
    )


# --------------------------------------------------------------------------------------
# tip_measured
TIP_KINDS = [
    kind(
        TIP_AREA,
        "NaN tip",
        lambda loop: _set(_pose(loop.probe, loop.tip), "pose.position.x", math.nan),
        "position.x",
    ),
    kind(
        TIP_AREA,
        "tip in another frame",
        lambda loop: _pose(loop.probe, loop.tip, frame="camera"),
        "expected a pose in frame",
    ),
    kind(
        TIP_AREA,
        "zero quaternion",
        lambda loop: [
            _set(_pose(loop.probe, loop.tip), f"pose.orientation.{k}", 0.0) for k in "xyzw"
        ][-1],
        "zero quaternion",
    ),
    kind(
        TIP_AREA,
        "stamp older than feedback_timeout",
        lambda loop: _pose(loop.probe, loop.tip, offset=-5.0),
        "stale",
    ),
    kind(
        TIP_AREA,
        "stamp in the future",
        lambda loop: _pose(loop.probe, loop.tip, offset=5.0),
        "future",
    ),
    kind(
        TIP_AREA,
        "one-frame jump of 10 mm (outlier)",
        lambda loop: _pose(loop.probe, loop.tip + [0.01, 0.0, 0.0]),
        "outlier",
    ),
]


@pytest.mark.parametrize("make, reason", TIP_KINDS)
def test_tip_measurement_faults(harness, default_model, make, reason):
    loop = Loop(harness, default_model, "tip")
    loop.good_tip()
    loop.good_tip()
    loop.bad(TIP_MEASURED.name, make(loop), reason)
    loop.good_tip()  # the next good one is used


@pytest.mark.fault(TIP_AREA, "the same frame delivered twice")
def test_a_repeated_tip_measurement_is_not_integrated_twice(harness, default_model):
    loop = Loop(harness, default_model, "tip")
    loop.good_tip()
    msg = _pose(loop.probe, loop.tip + [0.3e-3, 0.0, 0.0])
    loop.pubs[TIP_MEASURED.name].publish(msg)
    assert harness.spin_until(lambda: loop.node.feedback_counts["accepted"] >= 2)
    loop.bad(TIP_MEASURED.name, msg, "not newer")


# ----------------------------------------------------------------------------
# configuration_measured
def _measured(values) -> Float64MultiArray:
    return configuration_message(np.asarray(values, dtype=float))


CONFIGURATION_KINDS = [
    kind(
        CONFIGURATION_AREA,
        "too few values",
        lambda g: Float64MultiArray(data=[0.0] * 8),
        "expected 9 values",
    ),
    kind(
        CONFIGURATION_AREA,
        "inf value",
        lambda g: _measured(np.r_[g[:4], math.inf, g[5:]]),
        "section 1 kappa_z",
    ),
    kind(
        CONFIGURATION_AREA,
        "nothing observable (all NaN)",
        lambda g: _measured(np.full(9, math.nan)),
        "nothing observable",
    ),
    kind(
        CONFIGURATION_AREA,
        "one-frame curvature jump of 20 1/m (outlier)",
        lambda g: _measured(np.r_[g[:6], g[6] + 20.0, g[7:]]),
        "outlier",
    ),
]


@pytest.mark.parametrize("make, reason", CONFIGURATION_KINDS)
def test_configuration_measurement_faults(harness, default_model, make, reason):
    loop = Loop(harness, default_model, "configuration")
    node = loop.node
    near = loop.goal.copy()
    near[3] += 0.05

    def good() -> None:
        before = node.feedback_counts["accepted"]
        loop.pubs[CONFIGURATION_MEASURED.name].publish(_measured(near))
        assert harness.spin_until(lambda: node.feedback_counts["accepted"] > before)

    good()
    good()
    loop.bad(CONFIGURATION_MEASURED.name, make(loop.goal), reason)
    good()


# ------------------------------------------------------------------ zero-mean noise just past the
# gate (issue 16 §3) Every other sample of +-a (2a past the gate) was rejected, compared with the
# last accepted one, and the correction ran to feedback_max_correction. Every step here is exactly
# max_step, so one step of the loop is k max_step |P a| (P = I for configuration feedback, A (J
# A)^+ for the tip): an unbiased gate moves the correction by one step and back; a gate that takes
# one sign only adds a step every two samples, SAMPLES / 2 steps in all. The bound is two steps:
# the tip loop's Jacobian follows the correction, which adds a second-order drift per pair of
# samples of ~(k dt |P a|) / (curvature scale) of a step, 2 % here (20 pairs: 0.4 step).
NOISE = dict(feedback_gain=30.0, feedback_max_step=0.01, feedback_max_rate=1e4)
SAMPLES = 40


def _pace(loop: Loop, seen: int) -> None:
    """Wait until the node has taken ``seen`` measurements and its clock is 1.5 max_step past it:
    every step is
    then exactly max_step (configuration_measured carries no stamp; the node stamps it on
    arrival)."""
    node = loop.node
    assert loop.h.spin_until(
        lambda: sum(node.feedback_counts.values()) >= seen
    ), node.feedback_counts
    until = node.get_clock().now().nanoseconds + int(1.5 * NOISE["feedback_max_step"] * 1e9)
    assert loop.h.spin_until(lambda: node.get_clock().now().nanoseconds >= until)


@pytest.mark.fault(
    CONFIGURATION_AREA, "zero-mean noise +-4 1/m on one entry, just past the 5 1/m gate"
)
def test_alternating_configuration_noise_just_past_the_gate_does_not_wind_up(
    harness, default_model
):
    loop = Loop(harness, default_model, "configuration", **NOISE)
    node, a = loop.node, 4.0
    fb = node.commander.feedback
    assert 2 * a > fb.outlier_threshold >= a
    one_step = NOISE["feedback_gain"] * NOISE["feedback_max_step"] * a
    assert (
        one_step * SAMPLES / 2 > fb.max_correction
    )  # a gate that takes one sign only would reach the bound
    largest = 0.0
    for k in range(SAMPLES):
        _pace(loop, k)
        measured = loop.goal.copy()
        measured[3] += (-1) ** k * a
        loop.pubs[CONFIGURATION_MEASURED.name].publish(_measured(measured))
        assert harness.spin_until(lambda: sum(node.feedback_counts.values()) > k)
        largest = max(largest, float(np.abs(node.commander.feedback.correction).max()))
    assert largest <= 2 * one_step, (largest, one_step, node.feedback_counts)
    assert node.feedback_counts["rejected"] == 0  # zero-mean noise is not an outlier


@pytest.mark.fault(TIP_AREA, "zero-mean noise +-1.5 mm along x, just past the 2 mm gate")
def test_alternating_tip_noise_just_past_the_gate_does_not_wind_up(harness, default_model):
    # the default gain and max_step; stamps max_step apart, the node's timeout long enough for all
    # of them
    loop = Loop(harness, default_model, "tip", feedback_timeout=60.0)
    node, a = loop.node, 1.5e-3
    fb = node.commander.feedback
    assert 2 * a > fb.outlier_threshold >= a
    one_step = (
        fb.gain
        * fb.max_step
        * float(np.abs(fb.step_direction(node.commander.last.predicted, [a, 0.0, 0.0])).max())
    )
    assert (
        SAMPLES / 2 >= 5 * 2
    )  # a gate that takes one sign only would pass the bound five times over
    start = node.get_clock().now().nanoseconds
    largest = 0.0
    for k in range(SAMPLES):
        ns = start + k * int(fb.max_step * 1e9)
        msg = pose_message(
            loop.tip + [(-1) ** k * a, 0.0, 0.0],
            tangent_frame(np.array([0.0, 1.0, 0.0])),
            BASE_FRAME,
            Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000),
        )
        loop.pubs[TIP_MEASURED.name].publish(msg)
        assert harness.spin_until(lambda: sum(node.feedback_counts.values()) > k)
        largest = max(largest, float(np.abs(node.commander.feedback.correction).max()))
    assert largest <= 2 * one_step, (largest, one_step, node.feedback_counts)
    assert node.feedback_counts["rejected"] == 0


# --------------------------------------------------------------- a feedback stream that never
# comes (issue 16 §3)
@pytest.mark.parametrize(
    "feedback, topic",
    [
        pytest.param(
            "tip",
            TIP_MEASURED.name,
            marks=[pytest.mark.fault(TIP_AREA, "feedback: tip, no tip_measured ever")],
            id="tip",
        ),
        pytest.param(
            "configuration",
            CONFIGURATION_MEASURED.name,
            marks=[
                pytest.mark.fault(
                    CONFIGURATION_AREA, "feedback: configuration, no configuration_measured ever"
                )
            ],
            id="configuration",
        ),
    ],
)
def test_a_feedback_stream_that_never_arrives_is_reported(harness, default_model, feedback, topic):
    """The loop ran open with no word: now the stream is stale ("never received") within
    feedback_timeout."""
    loop = Loop(harness, default_model, feedback, feedback_timeout=0.3)
    node = loop.node
    assert harness.spin_until(
        lambda: node.diagnostics.level == "WARN"
        and f"stale input: {topic} (never received" in node.diagnostics.message,
        timeout=10.0,
    ), (node.diagnostics.level, node.diagnostics.message)
    assert node.diagnostics.values["stale_inputs"] == topic


# ------------------------------------------------------------------- the commander within the
# drive's limits (§1)
@pytest.mark.fault(
    TIP_GOAL_AREA, "unreachable tip goal with the default limits (commander and drive)"
)
@pytest.mark.parametrize(
    "position", [[0.0, -0.2, 0.0], [0.0, 0.3, 0.3]], ids=["behind the base", "far up"]
)
def test_an_unreachable_tip_goal_with_the_defaults_never_latches_the_drives_tension_fault(
    harness, position
):
    """Both at 20 N, the commander put a tendon on its bound and the drive read 20.01 N:
    ``tension_limit`` latched.
    The commander's default stays TENSION_MARGIN below the drive's."""
    # in-process, one executor thread runs both nodes: a long tip solve must not look like a
    # stalled drive loop
    drive = harness.add(
        TendonDrive(
            context=harness.context,
            parameter_overrides=[
                Parameter("enable_on_start", value=True),
                Parameter("loop_timeout", value=10.0),
            ],
        )
    )
    node = harness.add(ConfigurationCommand(context=harness.context))
    probe = harness.node("margin_probe")
    goals = probe.create_publisher(TIP_GOAL.type, TIP_GOAL.name, TIP_GOAL.qos)
    states: list = []
    probe.create_subscription(JointState, TENDON_STATES.name, states.append, TENDON_STATES.qos)
    assert harness.spin_until(lambda: goals.get_subscription_count() > 0 and states, timeout=10.0)
    goals.publish(_pose(probe, position))
    assert harness.spin_until(lambda: node.commander.command is not None, timeout=10.0)
    limit = node.commander.settings["tension_limit"]
    assert (
        max(node.commander.last.tensions) >= limit - 1e-3
    )  # the goal holds a tendon on the commander's bound

    def settled() -> bool:
        return (
            bool(states)
            and np.abs(np.array(states[-1].position) - node.commander.command).max() < 2e-5
        )

    assert harness.spin_until(settled, timeout=20.0), (
        drive.supervisor.fault_reason,
        drive.diagnostics.message,
    )
    harness.spin_for(0.5)  # held there: noise and the servo's settling
    assert (
        drive.supervisor.fault_reason == ""
    ), drive.diagnostics.message  # a latched fault stays latched
    measured = np.array([s.effort for s in states[-50:]])
    assert measured.max() >= limit - 0.5 and measured.max() < drive.limits.tension_limit
