"""``sim_camera``: the simulated vision system — the plant's true backbone -> a labelled point cloud.

Subscribes ``sim/true_shape`` (nav_msgs/Path from the simulated drive: the
true backbone, ``m K + 1`` poses, K per section, pose y axis = tangent) and
publishes ``vision/points`` (PointCloud2 ``x, y, z, marker`` in
``catheter_base``) at ``rate`` from the newest shape, with the noise,
outliers, gaps and missing bands its parameters give
(:class:`catheter_control.sim.SimulatedCamera`). A real vision pipeline
replaces this node and nothing else.
"""

from __future__ import annotations

import numpy as np
from rclpy.node import Node

from catheter_control.model.schema import ParameterSpec
from catheter_control.ros.conversions import path_from_message, point_cloud_message
from catheter_control.ros.diagnostics import Diagnostics
from catheter_control.ros.interface import BASE_FRAME, SIM_TRUE_SHAPE, VISION_POINTS
from catheter_control.ros.parameters import (
    ACCEPT,
    ParameterError,
    changed_values,
    declare_catheter,
    declare_parameters,
)
from catheter_control.ros.runner import run
from catheter_control.sim.camera import CAMERA_SCHEMA, camera_defaults, camera_from_parameters, curve_from_samples

#: The node's own parameter (live); the camera's are CAMERA_SCHEMA.
SCHEMA = (ParameterSpec("rate", "double", "frame rate of vision/points", "Hz", 0.1, 1e3, read_only=False),)


class SimCamera(Node):
    """Simulated camera node (architecture.md §7)."""

    def __init__(self, **kwargs) -> None:
        # kwargs go to Node (context, namespace, parameter_overrides): tests run nodes in-process
        super().__init__("sim_camera", **kwargs)
        self.model = declare_catheter(self)
        self.settings, _ = declare_parameters(self, SCHEMA, {"rate": 30.0})
        defaults = {**camera_defaults(), "seed": 1}
        values, _ = declare_parameters(self, CAMERA_SCHEMA, defaults)
        try:
            self.camera = camera_from_parameters(self.model, values)
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        self.curve = None  # the newest true backbone
        self.refused = 0
        self.frames = 0
        self.points_pub = self.create_publisher(VISION_POINTS.type, VISION_POINTS.name, VISION_POINTS.qos)
        self.create_subscription(SIM_TRUE_SHAPE.type, SIM_TRUE_SHAPE.name, self.on_true_shape, SIM_TRUE_SHAPE.qos)
        self.diagnostics = Diagnostics(self)
        self.diagnostics.set("OK", f"waiting for {SIM_TRUE_SHAPE.name}")
        self.add_on_set_parameters_callback(self.on_parameters)
        self.timer = self.create_timer(1.0 / self.settings["rate"], self.on_frame)

    def on_true_shape(self, msg) -> None:
        try:
            points, frames = path_from_message(msg, SIM_TRUE_SHAPE.name)
            self.curve = curve_from_samples(points, frames, self.model.n_sections)
        except ValueError as exc:
            self.refused += 1
            self.get_logger().warning(f"{SIM_TRUE_SHAPE.name} refused, last shape kept: {exc}",
                                      throttle_duration_sec=1.0)
            self.diagnostics.set("WARN", f"{SIM_TRUE_SHAPE.name} refused: {exc}", {"refused_shapes": self.refused})

    def on_frame(self) -> None:
        if self.curve is None:
            return
        # the configuration is only checked when the backbone is given: the shape is the curve's
        xyz, marker = self.camera.points(np.zeros(self.model.configuration_size), curve=self.curve)
        self.points_pub.publish(point_cloud_message(xyz, marker, BASE_FRAME, self.get_clock().now().to_msg()))
        self.frames += 1
        if self.diagnostics.level != "OK" or self.frames == 1:
            self.diagnostics.set("OK", "publishing", {"frames": self.frames, "refused_shapes": self.refused})

    def on_parameters(self, parameters):
        # type and range are the descriptor's (ROS refuses those before this runs)
        values = changed_values(parameters)
        if "rate" in values:
            self.destroy_timer(self.timer)
            self.timer = self.create_timer(1.0 / values["rate"], self.on_frame)
            self.settings["rate"] = values["rate"]
        return ACCEPT


def main(args=None) -> int:
    return run(SimCamera, "sim_camera", args)


if __name__ == "__main__":
    raise SystemExit(main())
