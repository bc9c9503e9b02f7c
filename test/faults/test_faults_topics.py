"""Fault kinds on every input topic of configuration_command, slack_estimator, shape and sim_camera
(issue 9).

Each kind: a good message first (the node's output appears), then the bad
one. The node must refuse it with a reason naming the field (WARN on
``/diagnostics``), publish nothing made up from it, keep its last good output
and state, let no exception out of a callback (the guard would report ERROR
and count ``callback_failures``), and still answer the next good message.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState, PointField
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from catheter_control.model import InverseKinematics
from catheter_control.nodes.configuration_command import ConfigurationCommand
from catheter_control.nodes.shape import Shape
from catheter_control.nodes.sim_camera import SimCamera
from catheter_control.nodes.slack_estimator import SlackEstimator
from catheter_control.ros.conversions import (
    configuration_message,
    path_message,
    point_cloud_message,
)
from catheter_control.ros.interface import (
    CONFIGURATION_GOAL,
    CONFIGURATION_MEASURED,
    SIM_TRUE_SHAPE,
    SLACK,
    TENDON_COMMAND,
    TENDON_STATES,
    VISION_POINTS,
)
from catheter_control.sim.camera import SimulatedCamera, sampled_backbone

from ros_helpers import RosHarness

GOAL = "topics: configuration_goal"
STATES = "topics: tendon_states"
POINTS = "topics: vision/points"
TRUE_SHAPE = "topics: sim/true_shape"
TENDONS = ["tendon_0", "tendon_1", "tendon_2", "tendon_3"]


def kind(area: str, words: str, *args, slow: bool = False):
    marks = [pytest.mark.fault(area, words)] + ([pytest.mark.slow_fault] if slow else [])
    return pytest.param(*args, marks=marks, id=words)


class Rig:
    """A node under test, a probe that publishes its input and collects its output, and the checks
    of a kind."""

    def __init__(self, harness: RosHarness, node, topic, output, refused) -> None:
        self.harness, self.node, self.refused = harness, node, refused
        self.probe = harness.node("fault_probe")
        self.pub = self.probe.create_publisher(topic.type, topic.name, topic.qos)
        self.out: list = []
        self.probe.create_subscription(output.type, output.name, self.out.append, output.qos)
        assert harness.spin_until(lambda: self.pub.get_subscription_count() > 0)

    def good(self, msg) -> None:
        """Publish a good message; its output must appear."""
        count = len(self.out)
        self.pub.publish(msg)
        assert self.harness.spin_until(
            lambda: len(self.out) > count
        ), "no output for a good message"

    def bad(self, msg, reason: str) -> None:
        """Publish a bad message: refused with ``reason`` in the status, no callback failure."""
        before = self.refused()
        self.pub.publish(msg)
        assert self.harness.spin_until(
            lambda: self.refused() > before
        ), "the bad message was not refused"
        d = self.node.diagnostics
        assert d.level == "WARN", (d.level, d.message)
        assert reason in d.message, d.message
        assert (
            "callback_failures" not in d.values
        )  # nothing escaped a callback: the guard caught nothing


# ------------------------------------------------------------------------------------
# configuration_goal
def goal(values, layout=True) -> Float64MultiArray:
    values = np.asarray(values, dtype=float)
    return configuration_message(values) if layout else Float64MultiArray(data=values.tolist())


def with_layout(change) -> Float64MultiArray:
    msg = configuration_message(np.zeros(9))
    change(msg)
    return msg


def _q(index, value):
    q = np.zeros(9)
    q[index] = value
    return q


GOAL_KINDS = [
    kind(GOAL, "too few values", goal(np.zeros(8), layout=False), "data: expected 9 values"),
    kind(GOAL, "too many values", goal(np.zeros(12), layout=False), "data: expected 9 values"),
    kind(GOAL, "empty message", Float64MultiArray(), "data: expected 9 values"),
    kind(GOAL, "NaN value", goal(_q(3, math.nan)), "data[3] (section 1 kappa_x) = nan"),
    kind(GOAL, "inf value", goal(_q(5, math.inf)), "data[5] (section 1 axial_strain) = inf"),
    kind(GOAL, "curvature 1e300", goal(_q(6, 1e300)), "goal section 2 kappa_x = 1e+300 1/m"),
    kind(GOAL, "curvature -1e300", goal(_q(7, -1e300)), "goal section 2 kappa_z = -1e+300 1/m"),
    kind(
        GOAL,
        "both curvatures near the float maximum (overflow of |kappa|)",
        goal(np.r_[0, 0, 0, 1.7e308, 1.7e308, 0, 0, 0, 0]),
        "goal section 1 kappa_x = 1.7e+308 1/m",
    ),
    kind(GOAL, "axial strain 1e300", goal(_q(8, 1e300)), "goal section 2 axial_strain = 1e+300"),
    kind(
        GOAL,
        "axial strain in percent instead of a fraction",
        goal(_q(5, 1.0)),
        "goal section 1 axial_strain = 1: expected |axial strain| <= axial_strain_limit 0.2",
    ),
    kind(
        GOAL,
        "layout dims of the wrong sizes",
        with_layout(lambda m: setattr(m.layout.dim[0], "size", 4)),
        "layout.dim: expected dims",
    ),
    kind(
        GOAL,
        "layout with one dim only",
        with_layout(
            lambda m: setattr(
                m.layout, "dim", [MultiArrayDimension(label="section", size=3, stride=9)]
            )
        ),
        "layout.dim: expected dims",
    ),
    kind(
        GOAL,
        "layout labels swapped",
        with_layout(
            lambda m: [
                setattr(m.layout.dim[0], "label", "kappa_x,kappa_z," "axial_strain"),
                setattr(m.layout.dim[1], "label", "section"),
            ]
        ),
        "layout.dim[0].label: expected 'section'",
    ),
    kind(
        GOAL,
        "layout stride wrong",
        with_layout(lambda m: setattr(m.layout.dim[1], "stride", 2)),
        "layout.dim[1].stride: expected 3",
    ),
    kind(
        GOAL,
        "layout data_offset non-zero",
        with_layout(lambda m: setattr(m.layout, "data_offset", 1)),
        "layout.data_offset: expected 0, got 1",
    ),
]


@pytest.mark.parametrize("bad, reason", GOAL_KINDS)
def test_goal_faults(harness, fig8_goal, bad, reason):
    node = harness.add(ConfigurationCommand(context=harness.context))
    rig = Rig(harness, node, CONFIGURATION_GOAL, TENDON_COMMAND, lambda: node.rejected)
    rig.good(goal(fig8_goal))
    good = node.commander.command.copy()
    rig.bad(bad, reason)
    assert np.array_equal(node.commander.command, good)  # the last good command stands
    rig.out.clear()
    assert harness.spin_until(lambda: len(rig.out) >= 2)  # and is still re-published to the drive
    assert all(np.array_equal(m.position, good) for m in rig.out)
    rig.good(goal(np.zeros(9)))  # alive


@pytest.mark.fault(GOAL, "flood of goals at high rate")
@pytest.mark.slow_fault
def test_a_flood_of_goals(harness, default_model, fig8_goal):
    """2000 goals as fast as they can be published: the node keeps up or drops (bounded queue),
    never dies,
    and ends commanding the newest goal."""
    node = harness.add(ConfigurationCommand(context=harness.context))
    rig = Rig(harness, node, CONFIGURATION_GOAL, TENDON_COMMAND, lambda: node.rejected)
    rig.good(goal(fig8_goal))
    for k in range(2000):
        rig.pub.publish(goal(fig8_goal * (k % 100) / 100.0))
        if k % 50 == 0:
            harness.executor.spin_once(timeout_sec=0.0)
    last = fig8_goal * 0.99
    rig.pub.publish(goal(last))
    target = InverseKinematics(default_model).solve(last).displacements
    assert harness.spin_until(
        lambda: np.allclose(node.commander.command, target, rtol=0, atol=1e-12), timeout=30.0
    )
    assert node.rejected == 0 and node.diagnostics.level in ("OK", "WARN")
    assert "callback_failures" not in node.diagnostics.values


# -----------------------------------------------------------------------------------------
# tendon_states
def states(names=TENDONS, positions=(1e-3, 1e-3, 1e-3, 1e-3)) -> JointState:
    return JointState(name=list(names), position=[float(p) for p in positions])


STATE_KINDS = [
    kind(STATES, "a tendon missing", states(TENDONS[:3], [1e-3] * 3), "missing tendons tendon_3"),
    kind(STATES, "fewer positions than names", states(TENDONS, []), "4 names but 0 positions"),
    kind(
        STATES, "more positions than names", states(TENDONS, [1e-3] * 5), "4 names but 5 positions"
    ),
    kind(
        STATES,
        "empty message",
        JointState(),
        "missing tendons tendon_0, tendon_1, tendon_2, tendon_3",
    ),
    kind(
        STATES,
        "duplicated tendon name",
        states(TENDONS + ["tendon_2"], [1e-3] * 5),
        "name: duplicated tendon_2",
    ),
    kind(
        STATES,
        "NaN position",
        states(positions=(1e-3, math.nan, 1e-3, 1e-3)),
        "position of tendon_1 non-finite",
    ),
    kind(
        STATES,
        "inf position",
        states(positions=(1e-3, 1e-3, 1e-3, -math.inf)),
        "position of tendon_3 non-finite",
    ),
    kind(
        STATES,
        "position 1e300",
        states(positions=(1e300, 1e-3, 1e-3, 1e-3)),
        "position of tendon_0 = [1e+300] m",
    ),
    kind(
        STATES,
        "position -1e300",
        states(positions=(1e-3, -1e300, 1e-3, 1e-3)),
        "position of tendon_1 = [-1e+300] m",
    ),
    kind(
        STATES, "position 1e308", states(positions=(1e-3, 1e-3, 1e308, 1e-3)), "(max_displacement)"
    ),
    kind(
        STATES,
        "positions in mm instead of m",
        states(positions=(1.0, 2.0, 1.0, 3.0)),
        "position of tendon_0, tendon_1, tendon_2, tendon_3 = [1.0, 2.0, 1.0, 3.0] m, expected "
        "|position| <= "
        "0.0825 m",
    ),
]


@pytest.mark.parametrize("bad, reason", STATE_KINDS)
def test_tendon_state_faults(harness, bad, reason):
    node = harness.add(SlackEstimator(context=harness.context))
    rig = Rig(harness, node, TENDON_STATES, SLACK, lambda: node.rejected)
    rig.good(states())
    count = len(rig.out)
    rig.bad(bad, reason)
    harness.spin_for(0.05)
    assert len(rig.out) == count  # no estimate of a bad reading
    rig.good(states(positions=(2e-3, 0.0, 0.0, 1e-3)))


@pytest.mark.fault(STATES, "stream stops (the drive died)")
def test_tendon_states_stop(harness):
    node = harness.add(
        SlackEstimator(
            context=harness.context, parameter_overrides=[Parameter("input_timeout", value=0.2)]
        )
    )
    rig = Rig(harness, node, TENDON_STATES, SLACK, lambda: node.rejected)
    rig.good(states())
    assert harness.spin_until(
        lambda: "stale input: tendon_states" in node.diagnostics.message, timeout=1.5
    )
    assert node.diagnostics.level == "WARN"
    count = len(rig.out)
    harness.spin_for(0.2)
    assert len(rig.out) == count
    rig.good(states())
    assert harness.spin_until(lambda: node.diagnostics.level == "OK")


@pytest.mark.fault(STATES, "malformed readings while ramping from the measured position")
def test_configuration_command_ignores_malformed_states(harness, fig8_goal):
    """configuration_command keeps the last good measured position: a bad reading is not a ramp's
    start."""
    node = harness.add(ConfigurationCommand(context=harness.context))
    rig = Rig(harness, node, TENDON_STATES, TENDON_COMMAND, lambda: 0)
    rig.pub.publish(states(positions=(2e-3, 0.0, 1e-3, 0.0)))
    assert harness.spin_until(lambda: node.measured is not None)
    good = node.measured.copy()
    for bad in (states(positions=(math.nan, 0, 0, 0)), states(TENDONS[:2], [0, 0]), JointState()):
        rig.pub.publish(bad)
    harness.spin_for(0.1)
    assert (
        np.array_equal(node.measured, good) and "callback_failures" not in node.diagnostics.values
    )


# ------------------------------------------------------------------------------------------
# vision/points
@pytest.fixture(scope="module")
def cloud(request):
    from catheter_control.model import BeamConfigurationModel, default_parameters

    model = BeamConfigurationModel(default_parameters())
    q = np.zeros(9)
    q[6] = (math.pi / 2) / 0.061
    return SimulatedCamera(model, seed=5).points(q)


def field(msg, name):
    return next(f for f in msg.fields if f.name == name)


def _msg(xyz, marker):
    with np.errstate(
        over="ignore"
    ):  # -1e300 is -inf in float32: the kind is a cloud that holds it
        return point_cloud_message(
            np.asarray(xyz, dtype=float), np.asarray(marker, dtype=float), "catheter_base", Time()
        )


def _edit(change):
    def make(xyz, marker):
        msg = _msg(xyz, marker)
        change(msg)
        return msg

    return make


def _points(transform):
    return lambda xyz, marker: _msg(transform(np.asarray(xyz, dtype=float)), marker)


def _labels(transform):
    return lambda xyz, marker: _msg(xyz, transform(marker))


def _half_far(xyz):
    out = xyz.copy()
    out[::2] = 1e30
    return out


def _big_endian_flag(msg):
    msg.is_bigendian = True  # the data stay little-endian: every value garbage


def _swap_to_big_endian(msg):
    cloud = np.frombuffer(bytes(msg.data), dtype=[(n, "<f4") for n in ("x", "y", "z", "marker")])
    msg.data = cloud.astype([(n, ">f4") for n in ("x", "y", "z", "marker")]).tobytes()
    msg.is_bigendian = True


POINT_KINDS = [
    kind(
        POINTS,
        "missing field marker",
        _edit(lambda m: setattr(m, "fields", m.fields[:3])),
        "missing field(s) ['marker']",
    ),
    kind(
        POINTS,
        "missing field y",
        _edit(lambda m: setattr(m, "fields", [m.fields[0]] + m.fields[2:])),
        "missing field(s) ['y']",
    ),
    kind(
        POINTS,
        "coordinate field declared INT32",
        _edit(lambda m: setattr(field(m, "y"), "datatype", PointField.INT32)),
        "field 'y' has datatype INT32; expected FLOAT32 or FLOAT64",
    ),
    kind(
        POINTS,
        "unknown datatype code",
        _edit(lambda m: setattr(field(m, "marker"), "datatype", 42)),
        "field 'marker' has datatype unknown datatype 42",
    ),
    kind(
        POINTS,
        "field count 3",
        _edit(lambda m: setattr(field(m, "x"), "count", 3)),
        "field 'x' has count 3; expected one number",
    ),
    kind(
        POINTS,
        "field count 0",
        _edit(lambda m: setattr(field(m, "z"), "count", 0)),
        "field 'z' has count 0",
    ),
    kind(
        POINTS, "point_step 0", _edit(lambda m: setattr(m, "point_step", 0)), "beyond point_step 0"
    ),
    kind(
        POINTS,
        "point_step too small",
        _edit(lambda m: setattr(m, "point_step", 12)),
        "field 'marker' at offset 12 (4 bytes) lies beyond point_step 12",
    ),
    kind(
        POINTS,
        "row_step inconsistent",
        _edit(lambda m: setattr(m, "row_step", m.row_step - 16)),
        "is less than width x point_step",
    ),
    kind(
        POINTS,
        "data shorter than declared",
        _edit(lambda m: setattr(m, "data", bytes(m.data)[:-5])),
        "expected row_step x height",
    ),
    kind(
        POINTS,
        "data longer than declared",
        _edit(lambda m: setattr(m, "data", bytes(m.data) + b"\0" * 16)),
        "expected row_step x height",
    ),
    kind(
        POINTS,
        "height x width overflow",
        _edit(lambda m: (setattr(m, "height", 2**32 - 1), setattr(m, "width", 2**32 - 1))),
        "expected at most 1000000 (max_points)",
    ),
    kind(POINTS, "big-endian flag on little-endian data", _edit(_big_endian_flag), "points: "),
    kind(
        POINTS,
        "duplicated field names",
        _edit(
            lambda m: setattr(
                m,
                "fields",
                list(m.fields)
                + [PointField(name="z", offset=0, datatype=PointField.FLOAT32, count=1)],
            )
        ),
        "duplicated field name(s) ['z']",
    ),
    kind(
        POINTS,
        "field offset beyond point_step",
        _edit(lambda m: setattr(field(m, "z"), "offset", 100)),
        "field 'z' at offset 100 (4 bytes) lies beyond point_step 16",
    ),
    kind(
        POINTS,
        "overlapping fields",
        _edit(lambda m: setattr(field(m, "z"), "offset", 6)),
        "fields 'y' and 'z' overlap",
    ),
    kind(POINTS, "0 points", lambda xyz, mk: _msg(xyz[:0], mk[:0]), "the cloud is empty"),
    kind(
        POINTS,
        "1 point",
        lambda xyz, mk: _msg(xyz[:1], mk[:1]),
        "too few points (1; at least 30 needed)",
    ),
    kind(
        POINTS,
        "all points identical",
        _points(lambda xyz: np.repeat(xyz[:1], len(xyz), axis=0)),
        "coincident",
    ),
    kind(POINTS, "all labels 0", _labels(np.zeros_like), "fewer than two marker bands seen"),
    kind(
        POINTS,
        "labels beyond the number of sections",
        _labels(lambda mk: np.where(mk == 3, 7, mk)),
        "expected integer labels 0..3, got e.g. [7.0",
    ),
    kind(
        POINTS,
        "negative labels",
        _labels(lambda mk: np.where(mk == 0, -1, mk)),
        "expected integer labels 0..3",
    ),
    kind(
        POINTS, "fractional labels", _labels(lambda mk: mk + 0.5), "expected integer labels 0..3"
    ),
    kind(
        POINTS,
        "NaN points",
        _points(lambda xyz: np.where(np.arange(len(xyz))[:, None] % 7 == 0, np.nan, xyz)),
        "hold NaN or inf",
    ),
    kind(
        POINTS,
        "inf points",
        _points(lambda xyz: np.where(np.arange(len(xyz))[:, None] == 3, np.inf, xyz)),
        "hold NaN or inf",
    ),
    kind(
        POINTS,
        "coordinates in mm instead of m",
        _points(lambda xyz: xyz * 1e3),
        "(max_extent, about the catheter's length; coordinates in metres?)",
    ),
    kind(
        POINTS,
        "coordinates quantised to 1 cm",
        _points(lambda xyz: np.round(xyz / 0.01) * 0.01),
        "degenerate",
    ),
    kind(
        POINTS,
        "a random cloud",
        _points(lambda xyz: np.random.default_rng(0).uniform(-1, 1, xyz.shape)),
        "cloud extent",
    ),
    kind(
        POINTS,
        "a random cloud the size of the catheter",
        _points(lambda xyz: np.random.default_rng(1).uniform(-0.05, 0.05, xyz.shape)),
        "cloud not fitted",
    ),
    kind(POINTS, "half the points at 1e30", _points(_half_far), "cloud extent 1.732e+30 m"),
    kind(
        POINTS,
        "points at -1e300 (beyond float32)",
        _points(lambda xyz: np.where(np.arange(len(xyz))[:, None] == 0, -1e300, xyz)),
        "hold NaN or inf",
    ),
    kind(
        POINTS,
        "stretched x1e4 along y (unbounded work)",
        _points(lambda xyz: xyz * [1, 1e4, 1]),
        "max_extent",
    ),
    kind(
        POINTS,
        "stretched x2 along y (implausible fit)",
        _points(lambda xyz: xyz * [1, 2, 1]),
        "(max_axial_strain): not a shape of this catheter",
    ),
]


@pytest.mark.parametrize("make, reason", POINT_KINDS)
def test_cloud_faults(harness, cloud, make, reason):
    node = harness.add(Shape(context=harness.context))
    rig = Rig(harness, node, VISION_POINTS, CONFIGURATION_MEASURED, lambda: node.refused)
    xyz, marker = cloud
    rig.good(_msg(xyz, marker))
    good, count = node.last, len(rig.out)
    rig.bad(make(xyz, marker), reason)
    assert node.last is good and len(rig.out) == count  # the last good shape kept, nothing made up
    assert "last good shape: stale" in node.diagnostics.message
    rig.good(_msg(xyz, marker))


@pytest.mark.fault(POINTS, "a big-endian cloud (correctly swapped) is read, not refused")
def test_a_true_big_endian_cloud_is_fitted(harness, cloud):
    node = harness.add(Shape(context=harness.context))
    rig = Rig(harness, node, VISION_POINTS, CONFIGURATION_MEASURED, lambda: node.refused)
    xyz, marker = cloud
    rig.good(_msg(xyz, marker))
    little = np.array(rig.out[-1].data)
    msg = _msg(xyz, marker)
    _swap_to_big_endian(msg)
    rig.good(msg)
    assert np.array_equal(np.array(rig.out[-1].data), little, equal_nan=True) and node.refused == 0


@pytest.mark.fault(POINTS, "more points than max_points")
def test_more_points_than_max_points(harness, cloud):
    node = harness.add(
        Shape(context=harness.context, parameter_overrides=[Parameter("max_points", value=1000)])
    )
    rig = Rig(harness, node, VISION_POINTS, CONFIGURATION_MEASURED, lambda: node.refused)
    xyz, marker = cloud
    rig.good(_msg(xyz[::2], marker[::2]))
    rig.bad(_msg(xyz, marker), f"{len(xyz)} points, expected at most 1000 (max_points)")


@pytest.mark.fault(POINTS, "stream stops (the camera died)")
def test_vision_points_stop(harness, cloud):
    node = harness.add(
        Shape(context=harness.context, parameter_overrides=[Parameter("input_timeout", value=0.2)])
    )
    rig = Rig(harness, node, VISION_POINTS, CONFIGURATION_MEASURED, lambda: node.refused)
    rig.good(_msg(*cloud))
    assert harness.spin_until(
        lambda: "stale input: vision/points" in node.diagnostics.message, timeout=1.5
    )
    assert node.diagnostics.level == "WARN"
    rig.good(_msg(*cloud))
    assert node.diagnostics.level == "OK"


# ---------------------------------------------------------------------------------------
# sim/true_shape
@pytest.fixture(scope="module")
def backbone():
    from catheter_control.model import BeamConfigurationModel, default_parameters

    model = BeamConfigurationModel(default_parameters())
    q = np.zeros(9)
    q[6] = (math.pi / 2) / 0.061
    curve = sampled_backbone(model, q)
    return curve.positions, curve.rotations


def _path(positions, rotations):
    return path_message(
        np.asarray(positions, dtype=float),
        np.asarray(rotations, dtype=float),
        "catheter_base",
        Time(),
    )


def _path_edit(change):
    def make(positions, rotations):
        msg = _path(positions, rotations)
        change(msg)
        return msg

    return make


def _pose_value(index, attribute, value):
    def change(msg):
        pose = msg.poses[index].pose
        part, name = attribute.split(".")
        setattr(getattr(pose, part), name, value)

    return change


def _zero_quaternion(msg):
    o = msg.poses[5].pose.orientation
    o.x = o.y = o.z = o.w = 0.0


TRUE_SHAPE_KINDS = [
    kind(
        TRUE_SHAPE,
        "0 poses",
        _path_edit(lambda m: setattr(m, "poses", [])),
        "at least 2 poses, got 0",
    ),
    kind(
        TRUE_SHAPE,
        "1 pose",
        _path_edit(lambda m: setattr(m, "poses", m.poses[:1])),
        "at least 2 poses, got 1",
    ),
    kind(
        TRUE_SHAPE,
        "wrong pose count (not m K + 1)",
        _path_edit(lambda m: setattr(m, "poses", m.poses[:-1])),
        "expected 3 * K + 1 nodes",
    ),
    kind(
        TRUE_SHAPE,
        "NaN position",
        _path_edit(_pose_value(7, "position.y", math.nan)),
        "non-finite pose values at poses [7]",
    ),
    kind(
        TRUE_SHAPE,
        "inf position",
        _path_edit(_pose_value(9, "position.x", -math.inf)),
        "non-finite pose values at poses [9]",
    ),
    kind(
        TRUE_SHAPE,
        "NaN quaternion",
        _path_edit(_pose_value(3, "orientation.w", math.nan)),
        "non-finite pose values at poses [3]",
    ),
    kind(
        TRUE_SHAPE,
        "zero quaternion",
        _path_edit(_zero_quaternion),
        "zero orientation quaternion at poses [5]",
    ),
    kind(
        TRUE_SHAPE,
        "positions in mm instead of m",
        lambda p, r: _path(p * 1e3, r),
        "expected within twice the catheter's length 1.65 m (positions in metres?)",
    ),
    kind(
        TRUE_SHAPE,
        "position 1e300",
        _path_edit(_pose_value(4, "position.z", 1e300)),
        "a pose 1e+300 m from",
    ),
    kind(
        TRUE_SHAPE,
        "position -1e300",
        _path_edit(_pose_value(4, "position.z", -1e300)),
        "a pose 1e+300 m from",
    ),
    kind(
        TRUE_SHAPE,
        "coincident consecutive poses",
        lambda p, r: _path(np.repeat(p[:1], len(p), axis=0), r),
        "expected distinct consecutive nodes",
    ),
    kind(
        TRUE_SHAPE,
        "a zigzag far longer than the catheter",
        lambda p, r: _path(
            p + np.where(np.arange(len(p))[:, None] % 2 == 0, 0.0, 0.5) * [1, 0, 0], r
        ),
        "backbone length",
    ),
]


@pytest.mark.parametrize("make, reason", TRUE_SHAPE_KINDS)
def test_true_shape_faults(harness, backbone, make, reason):
    node = harness.add(
        SimCamera(context=harness.context, parameter_overrides=[Parameter("rate", value=50.0)])
    )
    rig = Rig(harness, node, SIM_TRUE_SHAPE, VISION_POINTS, lambda: node.refused)
    rig.good(_path(*backbone))
    good = node.curve
    rig.bad(make(*backbone), reason)
    assert node.curve is good  # clouds go on from the last good shape
    count = len(rig.out)
    assert harness.spin_until(lambda: len(rig.out) > count)
    assert "callback_failures" not in node.diagnostics.values
    rig.good(_path(*backbone))


@pytest.mark.fault(TRUE_SHAPE, "stream stops (the drive died): no clouds of an old shape")
def test_true_shape_stops(harness, backbone):
    node = harness.add(
        SimCamera(
            context=harness.context,
            parameter_overrides=[
                Parameter("rate", value=50.0),
                Parameter("input_timeout", value=0.2),
            ],
        )
    )
    rig = Rig(harness, node, SIM_TRUE_SHAPE, VISION_POINTS, lambda: node.refused)
    rig.good(_path(*backbone))
    assert harness.spin_until(
        lambda: "stale input: sim/true_shape" in node.diagnostics.message, timeout=1.5
    )
    harness.spin_for(0.05)
    count = len(rig.out)
    harness.spin_for(0.2)
    assert len(rig.out) == count
    start = time.monotonic()
    while time.monotonic() - start < 0.2:
        rig.pub.publish(_path(*backbone))
        harness.spin_for(0.03)
    assert len(rig.out) > count and node.diagnostics.level == "OK"
