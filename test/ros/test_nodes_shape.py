"""The shape node in-process: vision/points in, configuration_measured and shape/path out; bad clouds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from nav_msgs.msg import Path
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import MarkerArray

from catheter_control.ros.conversions import point_cloud_message, points_from_message
from catheter_control.ros.interface import SENSOR_QOS
from catheter_control.nodes.shape import Shape
from catheter_control.sim.camera import SimulatedCamera

from ros_helpers import RosHarness


@pytest.fixture
def harness():
    h = RosHarness()
    yield h
    h.close()


def probe(harness):
    node = harness.node("camera_probe")
    pub = node.create_publisher(PointCloud2, "vision/points", SENSOR_QOS)
    got = {"measured": [], "path": [], "markers": []}
    node.create_subscription(Float64MultiArray, "configuration_measured", got["measured"].append, SENSOR_QOS)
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
    assert last.z == pytest.approx(0.0388, abs=1e-3) and last.y == pytest.approx(0.8028, abs=1.5e-3)
    assert {m.ns for m in got["markers"][0].markers} == {"backbone", "sections", "bands"}
    assert shape.diagnostics.level == "OK"


def _cloud(xyz, marker, fields=("x", "y", "z", "marker")):
    msg = point_cloud_message(xyz, marker, "catheter_base", None) if xyz is not None else PointCloud2()
    if fields != ("x", "y", "z", "marker"):
        msg.fields = [f for f in msg.fields if f.name in fields]
    return msg


@pytest.mark.parametrize("make, reason", [
    (lambda xyz, mk: _cloud(xyz[:0], mk[:0]), "the cloud is empty"),
    (lambda xyz, mk: _cloud(xyz, mk, fields=("x", "y", "z")), "missing field(s) ['marker']"),
    (lambda xyz, mk: _cloud(np.where(np.arange(len(xyz))[:, None] == 3, np.nan, xyz), mk), "NaN or inf"),
    (lambda xyz, mk: _cloud(xyz[:10], mk[:10]), "too few points"),
    (lambda xyz, mk: _cloud(np.zeros_like(xyz), mk), "coincident"),
    (lambda xyz, mk: _cloud(xyz, np.where(mk > 1, 0.0, mk)), "fewer than two marker bands"),
])
def test_bad_clouds_keep_the_node_running_and_the_last_shape(harness, default_model, fig8_goal, make, reason):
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
