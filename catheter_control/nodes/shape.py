"""``shape``: the vision point cloud -> fitted backbone, per-section arcs and the measured configuration (§IV-A).

Subscribes ``vision/points`` (sensor_msgs/PointCloud2 with fields ``x, y, z,
marker`` in ``catheter_base``), fits it with
:func:`catheter_control.sensing.fit_shape` and publishes ``shape/path``
(nav_msgs/Path, proximal to distal, poses carrying the tangent frame: the
pose's y axis is the tangent), ``shape/markers`` (visualization_msgs/MarkerArray:
backbone line strip, one line strip per fitted section arc, a sphere per
marker band, for RViz/Foxglove) and ``configuration_measured`` (the goal's
layout; NaN where a value is not observable, e.g. section 0's axial strain,
whose proximal end the camera does not see). A cloud that cannot be fitted is
logged and reported (WARN), nothing is published for it, and the last good
shape is reported stale.
"""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Point, PoseStamped
from nav_msgs.msg import Path
from rclpy.node import Node
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import ColorRGBA, Float64MultiArray
from visualization_msgs.msg import Marker, MarkerArray

from catheter_control.nodes.common import (
    ACCEPT,
    SENSOR_QOS,
    Diagnostics,
    configuration_message,
    declare,
    declare_catheter,
    descriptor,
    points_from_message,
    reject,
    run,
)
from catheter_control.sensing import ShapeFit, ShapeFitError, fit_shape

_SECTION_COLOURS = [(0.6, 0.6, 0.6), (0.1, 0.5, 1.0), (1.0, 0.4, 0.1), (0.2, 0.8, 0.3), (0.8, 0.2, 0.8)]


class Shape(Node):
    """Shape-sensing node (architecture.md §4)."""

    def __init__(self, **kwargs) -> None:
        # kwargs go to Node (context, namespace, parameter_overrides): tests run nodes in-process
        super().__init__("shape", **kwargs)
        model = declare_catheter(self)
        self.section_lengths = [s.length for s in model.parameters.sections]
        self.outer_radius = model.parameters.outer_radius
        self.surface = declare(self, "surface_points", True, descriptor(
            "the cloud's points lie on the catheter surface (true) or on its backbone (false)"))
        self.spacing = declare(self, "spacing", 1e-3, descriptor("spacing of the resampled backbone [m]",
                                                                   floating=(1e-5, 0.05)))
        self.min_points = declare(self, "min_points", 30, descriptor("fewest points a cloud must have",
                                                                      integer=(6, 1_000_000)))
        self.last: ShapeFit | None = None
        self.last_stamp = None
        self.refused = 0
        self.path_pub = self.create_publisher(Path, "shape/path", SENSOR_QOS)
        self.markers_pub = self.create_publisher(MarkerArray, "shape/markers", SENSOR_QOS)
        self.measured_pub = self.create_publisher(Float64MultiArray, "configuration_measured", SENSOR_QOS)
        self.create_subscription(PointCloud2, "vision/points", self.on_points, SENSOR_QOS)
        self.diagnostics = Diagnostics(self)
        self.diagnostics.set("OK", "waiting for vision/points")
        self.add_on_set_parameters_callback(self.on_parameters)

    def on_points(self, msg: PointCloud2) -> None:
        try:
            xyz, marker = points_from_message(msg)
            fit = fit_shape(xyz, marker, section_lengths=self.section_lengths, outer_radius=self.outer_radius,
                            surface=self.surface, spacing=self.spacing, min_points=self.min_points)
        except (ValueError, ShapeFitError) as exc:
            self.refused += 1
            self.get_logger().warning(f"cloud not fitted, last shape kept (stale): {exc}", throttle_duration_sec=1.0)
            stale = "none yet" if self.last_stamp is None else "stale"
            self.diagnostics.set("WARN", f"cloud not fitted ({exc}); last good shape: {stale}",
                                 {"refused_clouds": self.refused, "last_good_stale": self.last is not None})
            return
        self.last, self.last_stamp = fit, msg.header.stamp
        frame_id = msg.header.frame_id or "catheter_base"
        self.path_pub.publish(path_message(fit, frame_id, msg.header.stamp))
        self.markers_pub.publish(markers_message(fit, frame_id, msg.header.stamp, self.outer_radius))
        self.measured_pub.publish(configuration_message(fit.configuration))
        self.diagnostics.set("OK" if fit.registered else "WARN",
                             "shape fitted" if fit.registered else "shape fitted, not registered (band 1 not seen)",
                             {"residual_m": fit.residual, "inliers": fit.n_inliers, "points": len(xyz),
                              "sections_fitted": [s.index for s in fit.sections], "refused_clouds": self.refused})

    def on_parameters(self, parameters):
        for p in parameters:
            if p.name == "spacing" and not (isinstance(p.value, float) and p.value > 0):
                return reject(f"spacing: expected a length > 0 [m], got {p.value!r}")
        for p in parameters:
            if p.name == "spacing":
                self.spacing = p.value
            elif p.name == "surface_points":
                self.surface = p.value
            elif p.name == "min_points":
                self.min_points = p.value
        return ACCEPT


def path_message(fit: ShapeFit, frame_id: str, stamp) -> Path:
    """The fitted backbone as a Path; each pose's orientation is the tangent frame (y = tangent)."""
    path = Path()
    path.header.frame_id, path.header.stamp = frame_id, stamp
    quaternions = Rotation.from_matrix(fit.frames).as_quat()
    for p, quat in zip(fit.points, quaternions):
        pose = PoseStamped()
        pose.header = path.header
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = map(float, p)
        o = pose.pose.orientation
        o.x, o.y, o.z, o.w = map(float, quat)
        path.poses.append(pose)
    return path


def markers_message(fit: ShapeFit, frame_id: str, stamp, radius: float) -> MarkerArray:
    """Backbone line strip, per-section arcs and marker bands for RViz/Foxglove."""
    out = MarkerArray()

    def marker(ns: str, ident: int, kind: int, colour, scale: float) -> Marker:
        m = Marker()
        m.header.frame_id, m.header.stamp = frame_id, stamp
        m.ns, m.id, m.type, m.action = ns, ident, kind, Marker.ADD
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = scale
        m.color = ColorRGBA(r=float(colour[0]), g=float(colour[1]), b=float(colour[2]), a=1.0)
        return m

    strip = marker("backbone", 0, Marker.LINE_STRIP, (1.0, 1.0, 1.0), 0.5 * radius)
    strip.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in fit.points[::2]]
    out.markers.append(strip)
    for section in fit.sections:
        inside = (fit.arc_length >= np.nan_to_num(_start(fit, section.index))) & \
                 (fit.arc_length <= np.nan_to_num(fit.band_arc_lengths[section.index], nan=np.inf))
        arc = marker("sections", section.index, Marker.LINE_STRIP,
                     _SECTION_COLOURS[section.index % len(_SECTION_COLOURS)], 2 * radius)
        arc.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in fit.points[inside]]
        out.markers.append(arc)
        band = marker("bands", section.index, Marker.SPHERE, (1.0, 0.9, 0.0), 3 * radius)
        band.pose.position = Point(x=float(section.end[0]), y=float(section.end[1]), z=float(section.end[2]))
        out.markers.append(band)
    return out


def _start(fit: ShapeFit, index: int) -> float:
    return 0.0 if index == 0 else float(fit.band_arc_lengths[index - 1])


def main(args=None) -> int:
    return run(Shape, "shape", args)


if __name__ == "__main__":
    raise SystemExit(main())
