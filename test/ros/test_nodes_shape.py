"""The shape node in-process: vision/points in, configuration_measured and shape/path out; bad
clouds."""

from __future__ import annotations

import math

import numpy as np
import pytest
import rclpy
from nav_msgs.msg import Path
from rclpy.parameter import Parameter
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import MarkerArray

from catheter_control.ros.conversions import point_cloud_message, points_from_message
from catheter_control.ros.interface import SENSOR_QOS
from catheter_control.nodes.shape import Shape
from catheter_control.sim.camera import SimulatedCamera


def probe(harness):
    node = harness.node("camera_probe")
    pub = node.create_publisher(PointCloud2, "vision/points", SENSOR_QOS)
    got = {"measured": [], "path": [], "markers": []}
    node.create_subscription(
        Float64MultiArray, "configuration_measured", got["measured"].append, SENSOR_QOS
    )
    node.create_subscription(Path, "shape/path", got["path"].append, SENSOR_QOS)
    node.create_subscription(MarkerArray, "shape/markers", got["markers"].append, SENSOR_QOS)
    return node, pub, got


def test_cloud_in_measured_configuration_and_path_out(harness, default_model, fig8_goal):
    shape = harness.add(Shape(context=harness.context))
    node, pub, got = probe(harness)
    xyz, marker = SimulatedCamera(default_model, seed=5, shuffle=True).points(fig8_goal)
    assert harness.spin_until(lambda: pub.get_subscription_count() > 0)
    pub.publish(point_cloud_message(xyz, marker, "catheter_base", node.get_clock().now().to_msg()))
    assert harness.spin_until(lambda: got["measured"] and got["path"] and got["markers"])
    q = np.array(got["measured"][0].data)
    assert q[6] == pytest.approx(fig8_goal[6], rel=0.02) and abs(q[7]) < 0.5
    assert math.isnan(q[2])  # section 0's strain is not observable
    path = got["path"][0]
    assert path.header.frame_id == "catheter_base" and len(path.poses) > 50
    last = path.poses[-1].pose.position
    assert last.z == pytest.approx(0.0388, abs=1e-3) and last.y == pytest.approx(
        0.8028, abs=1.5e-3
    )
    assert {m.ns for m in got["markers"][0].markers} == {"backbone", "sections", "bands"}
    assert shape.diagnostics.level == "OK"


def _cloud(xyz, marker, fields=("x", "y", "z", "marker")):
    msg = (
        point_cloud_message(xyz, marker, "catheter_base", None)
        if xyz is not None
        else PointCloud2()
    )
    if fields != ("x", "y", "z", "marker"):
        msg.fields = [f for f in msg.fields if f.name in fields]
    return msg


@pytest.mark.parametrize(
    "make, reason",
    [
        (lambda xyz, mk: _cloud(xyz[:0], mk[:0]), "the cloud is empty"),
        (lambda xyz, mk: _cloud(xyz, mk, fields=("x", "y", "z")), "missing field(s) ['marker']"),
        (
            lambda xyz, mk: _cloud(np.where(np.arange(len(xyz))[:, None] == 3, np.nan, xyz), mk),
            "NaN or inf",
        ),
        (lambda xyz, mk: _cloud(xyz[:10], mk[:10]), "too few points"),
        (lambda xyz, mk: _cloud(np.zeros_like(xyz), mk), "coincident"),
        (lambda xyz, mk: _cloud(xyz, np.where(mk > 1, 0.0, mk)), "fewer than two marker bands"),
    ],
)
def test_bad_clouds_keep_the_node_running_and_the_last_shape(
    harness, default_model, fig8_goal, make, reason
):
    shape = harness.add(Shape(context=harness.context))
    node, pub, got = probe(harness)
    xyz, marker = SimulatedCamera(default_model, seed=5).points(fig8_goal)
    assert harness.spin_until(lambda: pub.get_subscription_count() > 0)
    pub.publish(point_cloud_message(xyz, marker, "catheter_base", node.get_clock().now().to_msg()))
    assert harness.spin_until(lambda: got["measured"])
    good = shape.last
    bad = make(xyz, marker)
    bad.header.stamp = node.get_clock().now().to_msg()
    pub.publish(bad)
    assert harness.spin_until(lambda: shape.refused == 1)
    assert reason in shape.diagnostics.message and shape.diagnostics.level == "WARN"
    assert "stale" in shape.diagnostics.message and shape.last is good
    assert len(got["measured"]) == 1  # nothing made up for the bad cloud
    pub.publish(point_cloud_message(xyz, marker, "catheter_base", node.get_clock().now().to_msg()))
    assert harness.spin_until(lambda: len(got["measured"]) == 2)  # still running


def test_point_cloud_round_trip():
    xyz = np.random.default_rng(1).normal(size=(40, 3)).astype(np.float32)
    marker = np.arange(40, dtype=np.float32) % 4
    back, labels = points_from_message(point_cloud_message(xyz, marker, "catheter_base", None))
    assert back == pytest.approx(xyz.astype(float)) and labels.tolist() == marker.tolist()
    msg = point_cloud_message(xyz, marker, "catheter_base", None)
    msg.fields[3].datatype = PointField.FLOAT64
    msg.fields[3].count = 3
    with pytest.raises(ValueError, match="field 'marker'"):
        points_from_message(msg)


# ---------------------------------------------- issue 9: a node never dies on input; clouds
# bounded before the work
def _publish_good(harness, node, pub, got, xyz, marker):
    pub.publish(point_cloud_message(xyz, marker, "catheter_base", node.get_clock().now().to_msg()))
    count = len(got["measured"])
    assert harness.spin_until(lambda: len(got["measured"]) > count)


def _ordinary_looking(xyz):
    half = xyz.copy()
    half[::2] = 1e30
    return {
        "millimetres": xyz * 1e3,
        "quantised to 1 cm": np.round(xyz / 0.01) * 0.01,
        "random": np.random.default_rng(0).uniform(-1.0, 1.0, xyz.shape),
        "half the points at 1e30": half,
        "stretched x1e4 along y": xyz * [1.0, 1e4, 1.0],
    }


@pytest.mark.parametrize(
    "kind",
    [
        "millimetres",
        "quantised to 1 cm",
        "random",
        "half the points at 1e30",
        "stretched x1e4 along y",
    ],
)
def test_ordinary_looking_clouds_do_not_kill_the_node(harness, default_model, fig8_goal, kind):
    """These killed the node (IndexError out of the callback) or were 'fitted' with strain -1e4:
    refused, WARN."""
    shape = harness.add(Shape(context=harness.context))
    node, pub, got = probe(harness)
    xyz, marker = SimulatedCamera(default_model, seed=5).points(fig8_goal)
    assert harness.spin_until(lambda: pub.get_subscription_count() > 0)
    _publish_good(harness, node, pub, got, xyz, marker)
    good = shape.last
    pub.publish(
        point_cloud_message(
            _ordinary_looking(xyz)[kind], marker, "catheter_base", node.get_clock().now().to_msg()
        )
    )
    assert harness.spin_until(lambda: shape.refused == 1)
    assert shape.diagnostics.level == "WARN" and "cloud not fitted" in shape.diagnostics.message
    assert shape.last is good and len(got["measured"]) == 1
    _publish_good(harness, node, pub, got, xyz, marker)  # alive


def _field(msg, name):
    return next(f for f in msg.fields if f.name == name)


def test_an_int32_coordinate_field_is_refused_before_it_is_read(default_model, fig8_goal):
    """A y field declared INT32 was read as metres (18 GB of backbone): coordinates must be
    FLOAT32/FLOAT64."""
    xyz, marker = SimulatedCamera(default_model, seed=5).points(fig8_goal)
    msg = point_cloud_message(xyz, marker, "catheter_base", None)
    _field(msg, "y").datatype = PointField.INT32
    with pytest.raises(
        ValueError, match="field 'y' has datatype INT32; expected FLOAT32 or FLOAT64"
    ):
        points_from_message(msg)


def _structurally(kind):
    xyz = np.random.default_rng(1).normal(size=(40, 3)).astype(np.float32) * 0.01
    msg = point_cloud_message(xyz, np.arange(40) % 4, "catheter_base", None)
    if kind == "duplicated field":
        msg.fields = list(msg.fields) + [
            PointField(name="x", offset=0, datatype=PointField.FLOAT32, count=1)
        ]
    elif kind == "offset beyond point_step":
        _field(msg, "marker").offset = 14
    elif kind == "point_step 0":
        msg.point_step = 0
    elif kind == "point_step too small":
        msg.point_step = 8
    elif kind == "row_step inconsistent":
        msg.row_step = 10
    elif kind == "data shorter than declared":
        msg.data = bytes(msg.data)[:-16]
    elif kind == "height x width overflow":
        msg.height, msg.width = 2**31, 2**31
    elif kind == "overlapping fields":
        _field(msg, "y").offset = 2
    return msg


@pytest.mark.parametrize(
    "kind, reason",
    [
        ("duplicated field", r"duplicated field name\(s\) \['x'\]"),
        ("offset beyond point_step", "field 'marker' at offset 14 .* beyond point_step 16"),
        ("point_step 0", "beyond point_step 0"),
        ("point_step too small", "field 'z' at offset 8 .* beyond point_step 8"),
        ("row_step inconsistent", "row_step 10 is less than width x point_step = 640"),
        (
            "data shorter than declared",
            "data has 624 bytes; expected row_step x height = 640 x 1 = 640",
        ),
        (
            "height x width overflow",
            r"4611686018427387904 points, expected at most 1000000 \(max_points\)",
        ),
        ("overlapping fields", "fields 'x' and 'y' overlap"),
    ],
)
def test_structural_cloud_faults_are_refused_naming_the_field(kind, reason):
    with pytest.raises(ValueError, match=reason):
        points_from_message(_structurally(kind), max_points=1_000_000)


def test_a_big_endian_cloud_is_read_as_such():
    xyz = np.random.default_rng(1).normal(size=(40, 3)).astype(np.float32)
    marker = (np.arange(40) % 4).astype(np.float32)
    msg = point_cloud_message(xyz, marker, "catheter_base", None)
    cloud = np.frombuffer(
        bytes(msg.data), dtype=np.dtype([(n, "<f4") for n in ("x", "y", "z", "marker")])
    )
    msg.data = cloud.astype([(n, ">f4") for n in ("x", "y", "z", "marker")]).tobytes()
    msg.is_bigendian = True
    back, labels = points_from_message(msg)
    assert back == pytest.approx(xyz.astype(float)) and labels.tolist() == marker.tolist()


def test_an_organised_cloud_with_row_padding_is_read():
    xyz = np.random.default_rng(2).normal(size=(12, 3)).astype(np.float32)
    marker = (np.arange(12) % 4).astype(np.float32)
    flat = point_cloud_message(xyz, marker, "catheter_base", None)
    rows = [
        bytes(flat.data)[r * 64 : (r + 1) * 64] + b"\0" * 8 for r in range(3)
    ]  # 3 rows of 4 points, 8 B padding
    flat.height, flat.width, flat.row_step, flat.data = 3, 4, 72, b"".join(rows)
    back, labels = points_from_message(flat)
    assert back == pytest.approx(xyz.astype(float)) and labels.tolist() == marker.tolist()


def test_the_max_points_parameter_refuses_a_big_cloud(harness, default_model, fig8_goal):
    shape = harness.add(
        Shape(context=harness.context, parameter_overrides=[Parameter("max_points", value=500)])
    )
    node, pub, got = probe(harness)
    xyz, marker = SimulatedCamera(default_model, seed=5).points(fig8_goal)
    assert harness.spin_until(lambda: pub.get_subscription_count() > 0)
    pub.publish(point_cloud_message(xyz, marker, "catheter_base", node.get_clock().now().to_msg()))
    assert harness.spin_until(lambda: shape.refused == 1)
    assert f"= {len(xyz)} points, expected at most 500 (max_points)" in shape.diagnostics.message
    assert shape.set_parameters([Parameter("max_points", value=100_000)])[0].successful
    _publish_good(harness, node, pub, got, xyz, marker)
    assert not shape.set_parameters([Parameter("min_points", value=200_000)])[
        0
    ].successful  # > max_points
    assert shape.get_parameter("min_points").value == 30


def test_an_unexpected_failure_in_a_callback_is_caught_reported_and_the_last_shape_kept(
    harness, default_model, fig8_goal, monkeypatch
):
    """The guard: any exception out of the callback is logged, ERROR on /diagnostics naming the
    input, node alive."""
    import catheter_control.nodes.shape as shape_module

    shape = harness.add(Shape(context=harness.context))
    node, pub, got = probe(harness)
    xyz, marker = SimulatedCamera(default_model, seed=5).points(fig8_goal)
    assert harness.spin_until(lambda: pub.get_subscription_count() > 0)
    _publish_good(harness, node, pub, got, xyz, marker)
    good = shape.last
    real = shape_module.fit_shape
    monkeypatch.setattr(
        shape_module, "fit_shape", lambda *a, **k: [][0]
    )  # an IndexError the fit did not foresee
    pub.publish(point_cloud_message(xyz, marker, "catheter_base", node.get_clock().now().to_msg()))
    assert harness.spin_until(lambda: shape.diagnostics.level == "ERROR")
    message = shape.diagnostics.message
    assert message.startswith("vision/points: callback failed") and "IndexError" in message
    assert shape.diagnostics.values["callback_failures"] == "1" and shape.last is good
    monkeypatch.setattr(shape_module, "fit_shape", real)
    _publish_good(harness, node, pub, got, xyz, marker)
    assert shape.diagnostics.level == "OK"


def test_the_guard_lets_the_shutdown_path_through(harness):
    """An exception raised while the context shuts down is not a fault: it propagates for the
    runner to end quietly."""
    from catheter_control.ros.diagnostics import Diagnostics
    from catheter_control.ros.guard import guarded
    from rclpy.executors import ExternalShutdownException

    node = harness.node("guarded")
    diagnostics = Diagnostics(node)

    def fail(exc):
        raise exc

    with pytest.raises(ExternalShutdownException):
        guarded(node, diagnostics, "topic")(fail)(ExternalShutdownException())
    assert diagnostics.level == "OK"
    wrapped = guarded(node, diagnostics, "topic", fallback=lambda exc: "refused")(fail)
    assert wrapped(RuntimeError("boom")) == "refused" and wrapped.failures == 1
    assert diagnostics.level == "ERROR" and "topic: callback failed" in diagnostics.message
    other = rclpy.Context()
    rclpy.init(context=other)
    dying = rclpy.create_node("dying", context=other)
    rclpy.shutdown(context=other)
    with pytest.raises(RuntimeError, match="context invalid"):
        guarded(dying, None, "topic")(fail)(RuntimeError("context invalid"))
    dying.destroy_node()


def test_a_parameter_callback_that_raises_refuses_the_change_and_applies_nothing(harness):
    """guard_parameter_changes: the nodes' parameter callback, when it fails, answers a refusal
    naming the error (not None, which rclpy cannot answer), the value stays, and the failure is on
    /diagnostics."""
    from catheter_control.ros.diagnostics import Diagnostics
    from catheter_control.ros.parameters import guard_parameter_changes
    from rclpy.parameter import Parameter

    node = harness.node("refusing")
    node.declare_parameter("gain", 1.0)
    diagnostics = Diagnostics(node)

    def check(parameters):
        raise ValueError("gain: the check itself broke")

    guard_parameter_changes(node, diagnostics, check)
    result = node.set_parameters([Parameter("gain", value=2.0)])[0]
    assert not result.successful
    assert result.reason.startswith("parameters: refused, nothing applied (ValueError: gain:")
    assert node.get_parameter("gain").value == 1.0
    assert diagnostics.level == "ERROR" and "parameters: callback failed" in diagnostics.message


# ------------------------------------------------- issue 10: tip_measured
def test_tip_measured_is_the_fitted_tip_pose_stamped_with_the_cloud(
    harness, default_model, fig8_goal
):
    from geometry_msgs.msg import PoseStamped
    from scipy.spatial.transform import Rotation

    from catheter_control.model import backbone

    harness.add(Shape(context=harness.context))
    node, pub, got = probe(harness)
    tips = []
    node.create_subscription(PoseStamped, "tip_measured", tips.append, SENSOR_QOS)
    xyz, marker = SimulatedCamera(default_model, seed=5, shuffle=True).points(
        fig8_goal
    )  # 0.2 mm noise
    assert harness.spin_until(lambda: pub.get_subscription_count() > 0)
    stamp = node.get_clock().now().to_msg()
    stamp.sec -= 1  # an old capture: the pose carries the cloud's stamp, not the fit's time
    pub.publish(point_cloud_message(xyz, marker, "catheter_base", stamp))
    assert harness.spin_until(lambda: tips)
    tip = tips[0]
    assert tip.header.frame_id == "catheter_base" and tip.header.stamp == stamp
    truth = backbone(default_model, fig8_goal)
    p, o = tip.pose.position, tip.pose.orientation
    # the fit's accuracy on such clouds (test_sensing: tip <= 0.3 mm, tangent to ~1 deg)
    assert (
        np.linalg.norm(
            [p.x - truth.tip_position[0], p.y - truth.tip_position[1], p.z - truth.tip_position[2]]
        )
        <= 0.3e-3
    )
    rotation = Rotation.from_quat([o.x, o.y, o.z, o.w]).as_matrix()
    assert rotation[:, 1] == pytest.approx(
        truth.tip_direction, abs=0.02
    )  # y axis = tangent (here ~ +z)
    assert rotation.T @ rotation == pytest.approx(np.eye(3), abs=1e-9)


def test_no_tip_measured_from_an_unregistered_fit(harness, default_model, fig8_goal):
    from geometry_msgs.msg import PoseStamped

    shape = harness.add(Shape(context=harness.context))
    node, pub, got = probe(harness)
    tips = []
    node.create_subscription(PoseStamped, "tip_measured", tips.append, SENSOR_QOS)
    xyz, marker = SimulatedCamera(default_model, seed=5, missing_bands=(1,)).points(fig8_goal)
    assert harness.spin_until(lambda: pub.get_subscription_count() > 0)
    pub.publish(point_cloud_message(xyz, marker, "catheter_base", node.get_clock().now().to_msg()))
    assert harness.spin_until(lambda: got["measured"])
    harness.spin_for(0.2)
    assert not tips and not shape.last.registered
    assert shape.diagnostics.level == "WARN" and "no tip_measured" in shape.diagnostics.message
    xyz, marker = SimulatedCamera(default_model, seed=5).points(fig8_goal)  # band 1 back in view
    pub.publish(point_cloud_message(xyz, marker, "catheter_base", node.get_clock().now().to_msg()))
    assert harness.spin_until(lambda: tips)
