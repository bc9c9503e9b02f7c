"""``shape``: the vision point cloud -> fitted backbone, per-section arcs and the measured
configuration (§IV-A).

Subscribes ``vision/points`` (sensor_msgs/PointCloud2 with fields ``x, y, z,
marker`` in ``catheter_base``), fits it with
:func:`catheter_control.sensing.fit_shape` and publishes ``shape/path``
(nav_msgs/Path, proximal to distal, poses carrying the tangent frame: the
pose's y axis is the tangent), ``shape/markers`` (visualization_msgs/MarkerArray:
backbone line strip, one line strip per fitted section arc, a sphere per
marker band, for RViz/Foxglove) and ``configuration_measured`` (the goal's
layout; NaN where a value is not observable, e.g. section 0's axial strain,
whose proximal end the camera does not see) and ``tip_measured``
(geometry_msgs/PoseStamped: position = the fit's tip, orientation with its
y axis along the tip tangent, the smallest rotation from ``catheter_base``'s
y, since the roll about the tangent is not observable). All are stamped with
the cloud's stamp (the camera's capture time), so a consumer sees the
measurement's age, camera latency included. ``tip_measured`` is published
only for a *registered* fit (band 1 seen): an unregistered fit's frames and
tip are not registered to ``catheter_base`` (the band that registers them is
not in view), so a closed-loop tip controller must not take it for one.
A cloud that cannot be fitted is
logged and reported (WARN), nothing is published for it, and the last good
shape is reported stale. Clouds implausible for the catheter (more than
``max_points``, an extent beyond ``max_extent``, a fit beyond
``max_curvature``/``max_axial_strain``) are refused before the work they
would cost. ``vision/points`` older than ``input_timeout`` is reported stale
(WARN; nothing is published without clouds). Every callback is guarded
(:func:`catheter_control.ros.guard.guarded`): an unexpected failure is
logged and reported (ERROR), and the node keeps running.
"""

from __future__ import annotations

from rclpy.node import Node

from catheter_control.model.schema import ParameterSpec
from catheter_control.ros.conversions import (
    configuration_message,
    markers_message,
    path_message,
    points_from_message,
    pose_message,
    tangent_frame,
)
from catheter_control.ros.diagnostics import Diagnostics
from catheter_control.ros.guard import InputWatch, guarded
from catheter_control.ros.interface import (
    BASE_FRAME,
    CONFIGURATION_MEASURED,
    SHAPE_MARKERS,
    SHAPE_PATH,
    TIP_MEASURED,
    VISION_POINTS,
)
from catheter_control.ros.parameters import (
    ACCEPT,
    changed_values,
    declare_catheter,
    declare_parameters,
    guard_parameter_changes,
    reject,
)
from catheter_control.ros.runner import run
from catheter_control.sensing import FIT_SCHEMA, ShapeFit, ShapeFitError, fit_defaults, fit_shape

#: The node's own parameter (live); the fit's are FIT_SCHEMA.
SCHEMA = (
    ParameterSpec(
        "input_timeout",
        "double",
        "vision/points older than this is reported stale (WARN); "
        "longer than the camera's frame period",
        "s",
        1e-3,
        3600.0,
        read_only=False,
    ),
)


class Shape(Node):
    """Shape-sensing node (docs/architecture.md §4)."""

    def __init__(self, **kwargs) -> None:
        # kwargs go to Node (context, namespace, parameter_overrides): tests run nodes in-process
        super().__init__("shape", **kwargs)
        model = declare_catheter(self)
        self.section_lengths = [s.length for s in model.parameters.sections]
        self.outer_radius = model.parameters.outer_radius
        self.settings, _ = declare_parameters(
            self, FIT_SCHEMA, fit_defaults(self.section_lengths, self.outer_radius)
        )
        own, _ = declare_parameters(
            self, SCHEMA, {"input_timeout": 1.0}
        )  # 30 Hz camera: 30 frames missed
        self.settings.update(own)
        self.last: ShapeFit | None = None
        self.last_stamp = None
        self.refused = 0
        self.path_pub = self.create_publisher(SHAPE_PATH.type, SHAPE_PATH.name, SHAPE_PATH.qos)
        self.markers_pub = self.create_publisher(
            SHAPE_MARKERS.type, SHAPE_MARKERS.name, SHAPE_MARKERS.qos
        )
        self.measured_pub = self.create_publisher(
            CONFIGURATION_MEASURED.type, CONFIGURATION_MEASURED.name, CONFIGURATION_MEASURED.qos
        )
        self.tip_pub = self.create_publisher(
            TIP_MEASURED.type, TIP_MEASURED.name, TIP_MEASURED.qos
        )
        self.unregistered = 0  # fits without band 1: no tip_measured
        self.diagnostics = Diagnostics(self)
        self.diagnostics.set("OK", f"waiting for {VISION_POINTS.name}")
        self.watch = InputWatch(
            self, self.diagnostics, {VISION_POINTS.name: self.settings["input_timeout"]}
        )
        self.create_subscription(
            VISION_POINTS.type,
            VISION_POINTS.name,
            guarded(self, self.diagnostics, VISION_POINTS.name)(self.on_points),
            VISION_POINTS.qos,
        )
        guard_parameter_changes(self, self.diagnostics, self.on_parameters)

    def on_points(self, msg) -> None:
        self.watch.seen(VISION_POINTS.name)
        s = self.settings
        try:
            xyz, marker = points_from_message(msg, max_points=s["max_points"])
            fit = fit_shape(
                xyz,
                marker,
                section_lengths=self.section_lengths,
                outer_radius=self.outer_radius,
                surface=s["surface_points"],
                spacing=s["spacing"],
                min_points=s["min_points"],
                max_points=s["max_points"],
                max_extent=s["max_extent"],
                max_curvature=s["max_curvature"],
                max_axial_strain=s["max_axial_strain"],
            )
        except (ValueError, ShapeFitError) as exc:
            self.refused += 1
            self.get_logger().warning(
                f"cloud not fitted, last shape kept (stale): {exc}", throttle_duration_sec=1.0
            )
            stale = "none yet" if self.last_stamp is None else "stale"
            self.watch.report(
                "WARN",
                f"cloud not fitted ({exc}); last good shape: {stale}",
                {"refused_clouds": self.refused, "last_good_stale": self.last is not None},
            )
            return
        self.last, self.last_stamp = fit, msg.header.stamp
        frame_id = msg.header.frame_id or BASE_FRAME
        self.path_pub.publish(path_message(fit.points, fit.frames, frame_id, msg.header.stamp))
        self.markers_pub.publish(
            markers_message(fit, frame_id, msg.header.stamp, self.outer_radius)
        )
        self.measured_pub.publish(configuration_message(fit.configuration))
        if fit.registered:
            self.tip_pub.publish(
                pose_message(
                    fit.tip_position, tangent_frame(fit.tip_direction), frame_id, msg.header.stamp
                )
            )
        else:
            self.unregistered += 1
        self.watch.report(
            "OK" if fit.registered else "WARN",
            "shape fitted"
            if fit.registered
            else f"shape fitted, not registered (band 1 not seen): no {TIP_MEASURED.name}",
            {
                "residual_m": fit.residual,
                "inliers": fit.n_inliers,
                "points": len(xyz),
                "sections_fitted": [s.index for s in fit.sections],
                "refused_clouds": self.refused,
                "unregistered_fits": self.unregistered,
            },
        )

    def on_parameters(self, parameters):
        # types and ranges are the descriptors' (ROS refuses those before this runs)
        values = changed_values(parameters)
        settings = {**self.settings, **{k: v for k, v in values.items() if k in self.settings}}
        if settings["min_points"] > settings["max_points"]:
            return reject(
                f"min_points {settings['min_points']} exceeds max_points "
                f"{settings['max_points']}; "
                f"expected min_points <= max_points"
            )
        if settings["input_timeout"] != self.settings["input_timeout"]:
            self.watch.set_timeout(settings["input_timeout"])
        self.settings = settings
        return ACCEPT


def main(args=None) -> int:
    return run(Shape, "shape", args)


if __name__ == "__main__":
    raise SystemExit(main())
