"""``sim_camera``: the simulated vision system — the plant's true backbone -> a labelled point
cloud.

Subscribes ``sim/true_shape`` (nav_msgs/Path from the simulated drive: the
true backbone, ``m K + 1`` poses, K per section, pose y axis = tangent) and
publishes ``vision/points`` (PointCloud2 ``x, y, z, marker`` in
``catheter_base``) at ``rate`` from the newest shape, with the noise,
outliers, gaps and missing bands its parameters give
(:class:`catheter_control.sim.SimulatedCamera`). A real vision pipeline
replaces this node and nothing else.

A true shape that is not a backbone of this catheter (poses not in the
``m K + 1`` layout, NaN, a zero quaternion, a length beyond twice the
catheter's, e.g. in mm) is refused and the last good shape kept. When
``sim/true_shape`` is older than ``input_timeout`` the node reports it stale
(WARN) and stops publishing clouds of the old shape until it resumes. Every
callback is guarded (:func:`catheter_control.ros.guard.guarded`).

Timing, as a real camera's: each frame captures the newest shape at the
frame time and is published ``latency`` [s] later (a vision pipeline's
processing delay), stamped with the exposure (``header.stamp`` = the stamp
of the true shape it shows, so a consumer sees how old it is and can pair it
with the encoders of that instant); frames stay in capture order
(:class:`catheter_control.sim.camera.DelayLine`). ``paused`` stops the
camera: no frame is captured and those in flight are dropped, so no cloud
is published while paused; unpausing resumes capturing from the first true
shape stamped after the resume (never one the stopped camera did not see),
its cloud ``latency`` later. Both are live.
"""

from __future__ import annotations

import numpy as np
from rclpy.node import Node

from catheter_control.model.schema import ParameterSpec
from catheter_control.ros.conversions import path_from_message, point_cloud_message
from catheter_control.ros.diagnostics import Diagnostics
from catheter_control.ros.guard import InputWatch, guarded
from catheter_control.ros.interface import BASE_FRAME, SIM_TRUE_SHAPE, VISION_POINTS
from catheter_control.ros.parameters import (
    ACCEPT,
    changed_values,
    declare_catheter,
    declare_parameters,
    guard_parameter_changes,
    ParameterError,
)
from catheter_control.ros.runner import run
from catheter_control.sim.camera import (
    CAMERA_SCHEMA,
    DelayLine,
    camera_defaults,
    camera_from_parameters,
    curve_from_samples,
)

#: The node's own parameters (live); the camera's are CAMERA_SCHEMA.
SCHEMA = (
    ParameterSpec(
        "rate", "double", "frame rate of vision/points", "Hz", 0.1, 1e3, read_only=False
    ),
    ParameterSpec(
        "input_timeout",
        "double",
        "sim/true_shape older than this is reported stale (WARN) and no cloud "
        "of it is published; longer than the drive's true_shape period",
        "s",
        1e-3,
        3600.0,
        read_only=False,
    ),
    ParameterSpec(
        "latency",
        "double",
        "delay from a frame's capture to its publication (the cloud is stamped with "
        "the capture time)",
        "s",
        0.0,
        10.0,
        read_only=False,
    ),
    ParameterSpec(
        "paused",
        "bool",
        "camera stopped: no frame captured, frames in flight dropped, no cloud published",
        read_only=False,
    ),
)
#: The node's defaults.
DEFAULTS = {"rate": 30.0, "input_timeout": 1.0, "latency": 0.0, "paused": False}


class SimCamera(Node):
    """Simulated camera node (docs/architecture.md §7)."""

    def __init__(self, **kwargs) -> None:
        # kwargs go to Node (context, namespace, parameter_overrides): tests run nodes in-process
        super().__init__("sim_camera", **kwargs)
        self.model = declare_catheter(self)
        self.settings, _ = declare_parameters(self, SCHEMA, DEFAULTS)
        self.length = sum(s.length for s in self.model.parameters.sections)
        defaults = {**camera_defaults(), "seed": 1}
        values, _ = declare_parameters(self, CAMERA_SCHEMA, defaults)
        try:
            self.camera = camera_from_parameters(self.model, values)
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        self.curve = None  # the newest true backbone
        self.curve_stamp = None  # its stamp
        self.refused = 0
        self.frames = 0  # clouds published
        self.dropped = 0  # frames in flight dropped by a pause
        self._paused_before = self.settings["paused"]
        self._resumed_ns = (
            0  # ROS time [ns] the camera last resumed: no frame of a shape stamped before it
        )
        self.in_flight = DelayLine()  # captured clouds waiting for their latency
        self.release_timer = None
        self.points_pub = self.create_publisher(
            VISION_POINTS.type, VISION_POINTS.name, VISION_POINTS.qos
        )
        self.diagnostics = Diagnostics(self)
        self.diagnostics.set("OK", f"waiting for {SIM_TRUE_SHAPE.name}")
        self.watch = InputWatch(
            self, self.diagnostics, {SIM_TRUE_SHAPE.name: self.settings["input_timeout"]}
        )
        self.create_subscription(
            SIM_TRUE_SHAPE.type,
            SIM_TRUE_SHAPE.name,
            guarded(self, self.diagnostics, SIM_TRUE_SHAPE.name)(self.on_true_shape),
            SIM_TRUE_SHAPE.qos,
        )
        guard_parameter_changes(self, self.diagnostics, self.on_parameters)
        self.timer = self._frame_timer(self.settings["rate"])

    def on_true_shape(self, msg) -> None:
        self.watch.seen(SIM_TRUE_SHAPE.name)
        try:
            points, frames = path_from_message(msg, SIM_TRUE_SHAPE.name)
            # a backbone of this catheter: not in mm, no far point (the camera's work and cloud
            # follow its length)
            reach = float(np.abs(points).max())
            if reach > 2.0 * self.length:
                raise ValueError(
                    f"{SIM_TRUE_SHAPE.name}: a pose {reach:.4g} m from catheter_base, "
                    "expected within "
                    f"twice the catheter's length {2.0 * self.length:.4g} m (positions in metres?)"
                )
            curve = curve_from_samples(points, frames, self.model.n_sections)
            length = float(curve.arc_length[-1])
            if (
                not length <= 2.0 * self.length
            ):  # a zigzag of poses near the base: its cloud would follow it
                raise ValueError(
                    f"{SIM_TRUE_SHAPE.name}: backbone length {length:.4g} m, expected at most "
                    f"twice the catheter's length {2.0 * self.length:.4g} m"
                )
        except ValueError as exc:
            self.refused += 1
            self.get_logger().warning(
                f"{SIM_TRUE_SHAPE.name} refused, last shape kept: {exc}", throttle_duration_sec=1.0
            )
            self.watch.report(
                "WARN",
                f"{SIM_TRUE_SHAPE.name} refused: {exc}",
                {"refused_shapes": self.refused, "frames": self.frames},
            )
            return
        self.curve = curve
        # the instant the shape existed: what a real camera's exposure stamp says (its age counts
        # from then)
        self.curve_stamp = (
            msg.header.stamp
            if (msg.header.stamp.sec or msg.header.stamp.nanosec)
            else self.get_clock().now().to_msg()
        )

    def on_frame(self) -> None:
        if self.settings["paused"]:
            return  # a stopped camera captures nothing
        if self.curve is None or self.watch.is_stale(SIM_TRUE_SHAPE.name):
            return  # no cloud of an old shape: the watch reports the stale input
        if _nanoseconds(self.curve_stamp) < self._resumed_ns:
            return  # a shape from before the camera resumed: it never saw that scene
        capture = self.get_clock().now()
        # the configuration is only checked when the backbone is given: the shape is the curve's
        xyz, marker = self.camera.points(np.zeros(self.model.configuration_size), curve=self.curve)
        # stamped with the exposure: the instant of the shape it shows (the true shape's stamp)
        cloud = point_cloud_message(xyz, marker, BASE_FRAME, self.curve_stamp)
        if self.settings["latency"] == 0.0 and not len(self.in_flight):
            self._publish(cloud)
            return
        self.in_flight.push(capture.nanoseconds * 1e-9, cloud, self.settings["latency"])
        self._arm_release()

    def on_release(self) -> None:
        """Publish the clouds whose latency has passed; re-arm for the next one."""
        self._cancel_release()
        for _, cloud in self.in_flight.pop_due(self.get_clock().now().nanoseconds * 1e-9):
            self._publish(cloud)
        self._arm_release()

    def _publish(self, cloud) -> None:
        self.points_pub.publish(cloud)
        self.frames += 1
        if self.diagnostics.level != "OK" or self.frames == 1:
            self.watch.report("OK", "publishing", self._values())

    def _values(self) -> dict:
        return {
            "frames": self.frames,
            "refused_shapes": self.refused,
            "latency_s": self.settings["latency"],
            "paused": self.settings["paused"],
            "in_flight": len(self.in_flight),
            "dropped_frames": self.dropped,
        }

    def _arm_release(self) -> None:
        """One timer at a time, for the oldest cloud in flight (one-shot: it cancels itself when it
        fires)."""
        if self.release_timer is not None or self.in_flight.next_release is None:
            return
        delay = self.in_flight.next_release - self.get_clock().now().nanoseconds * 1e-9
        self.release_timer = self.create_timer(
            max(delay, 1e-6), guarded(self, self.diagnostics, "release timer")(self.on_release)
        )

    def _cancel_release(self) -> None:
        if self.release_timer is not None:
            self.destroy_timer(self.release_timer)
            self.release_timer = None

    def on_parameters(self, parameters):
        # type and range are the descriptor's (ROS refuses those before this runs)
        values = changed_values(parameters)
        if "rate" in values:
            self.destroy_timer(self.timer)
            self.timer = self._frame_timer(values["rate"])
            self.settings["rate"] = values["rate"]
        if "input_timeout" in values:
            self.watch.set_timeout(values["input_timeout"])
            self.settings["input_timeout"] = values["input_timeout"]
        if "latency" in values:  # frames in flight keep the release they were captured for
            self.settings["latency"] = values["latency"]
        if "paused" in values:
            self.settings["paused"] = values["paused"]
            if values["paused"]:
                self._cancel_release()
                self.dropped += self.in_flight.clear()
            elif self._paused_before:
                self._resumed_ns = (
                    self.get_clock().now().nanoseconds
                )  # captures start again from now
            self._paused_before = values["paused"]
            self.watch.report(
                "WARN" if values["paused"] else "OK",
                "paused: no clouds" if values["paused"] else "resumed",
                self._values(),
            )
        return ACCEPT

    def _frame_timer(self, rate: float):
        return self.create_timer(
            1.0 / rate, guarded(self, self.diagnostics, "frame timer")(self.on_frame)
        )


def _nanoseconds(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def main(args=None) -> int:
    return run(SimCamera, "sim_camera", args)


if __name__ == "__main__":
    raise SystemExit(main())
