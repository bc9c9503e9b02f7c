"""``foxglove_view``: the suite live in Foxglove, through the ``foxglove-sdk`` WebSocket server.

Serves ``ws://host:port`` (default ``ws://127.0.0.1:8765``: loopback only, so
the view of a lab's instrument is not on the lab's network unless asked with
``-p host:=...``; ``port`` 0 takes a free port). The URL it listens on is
logged at start and reported on ``/diagnostics`` (key ``url``). Channels
(:mod:`catheter_control.ros.foxglove`):

- ``/scene`` (``foxglove.SceneUpdate``), at ``rate``: the backbones in
  ``catheter_base`` as line strips, computed with
  :func:`catheter_control.model.backbone` (constant curvature, §II-A) from
  ``predicted_configuration`` (*commanded*: the q the command produces under
  the slack-aware model, eq. 8) and ``configuration_estimate`` (*estimated*:
  the slack estimator's forward kinematics with slack), drawn from
  ``shape/path`` (*measured*: the vision fit's backbone) and
  ``sim/true_shape`` (*true*: the simulated plant's); the marker bands (the
  centres of ``vision/points``' band points) as spheres; ``tip_goal`` as a
  sphere and an arrow along its tangent.
- ``/vision/points`` (``foxglove.PointCloud``), at most at ``rate``.
- ``/tendons/command`` and ``/tendons/measured`` (JSON): ``tendon_command``
  and ``tendon_states`` per tendon (position [m], tension [N], velocity
  [m/s]), at most at ``rate``, for the Plot panel
  (``/tendons/measured.tendon_0.position``).
- ``/diagnostics`` (``foxglove.Log``): every ``/diagnostics`` status of this
  namespace (``log_scope`` ``all``: of the whole graph), OK as info, WARN and
  STALE as warning, ERROR as error.

Every topic is relative, so ``--ros-args -r __ns:=/left`` views the catheter
in ``/left`` (give each view its own ``port``). The catheter (``catheter.*``)
is the suite's, for the backbones. A message that cannot be read (wrong
size, NaN, an axial strain >= 1, a malformed cloud) is logged (throttled),
counted and reported (WARN, ``refused.<topic>``), and the scene keeps the
last good one; every callback is guarded
(:func:`catheter_control.ros.guard.guarded`), so nothing a topic carries
stops the node. Nothing is encoded for a channel no client subscribes to.
"""

from __future__ import annotations

import ipaddress

import numpy as np
from rclpy.node import Node

from catheter_control.model import backbone
from catheter_control.model.schema import ParameterSpec
from catheter_control.ros.conversions import (
    configuration_from_message,
    path_from_message,
    points_from_message,
    tip_from_pose,
)
from catheter_control.ros.diagnostics import Diagnostics
from catheter_control.ros.foxglove import (
    FoxgloveView,
    backbone_entity,
    band_centres,
    bands_entity,
    configuration_text,
    goal_entity,
    log_messages,
    point_cloud,
    stamp_nanoseconds,
    tendon_message,
    tendon_values,
)
from catheter_control.ros.guard import guarded
from catheter_control.ros.interface import (
    BASE_FRAME,
    CONFIGURATION_ESTIMATE,
    DIAGNOSTICS,
    FOXGLOVE_VIEW,
    PREDICTED_CONFIGURATION,
    SHAPE_PATH,
    SIM_TRUE_SHAPE,
    TENDON_COMMAND,
    TENDON_STATES,
    TIP_GOAL,
    VISION_POINTS,
)
from catheter_control.ros.parameters import (
    ACCEPT,
    ParameterError,
    changed_values,
    declare_catheter,
    declare_parameters,
    guard_parameter_changes,
)
from catheter_control.ros.runner import run

SCHEMA = (
    ParameterSpec(
        "host",
        "string",
        "address the Foxglove WebSocket server binds (127.0.0.1: this machine only)",
    ),
    ParameterSpec(
        "port",
        "integer",
        "TCP port of the WebSocket server (0: any free port; the URL is logged and "
        "reported on /diagnostics)",
        "",
        0,
        65535,
    ),
    ParameterSpec(
        "rate",
        "double",
        "scene rate; the cloud and the tendon channels are sent at most this often",
        "Hz",
        0.1,
        200.0,
        read_only=False,
    ),
    ParameterSpec(
        "max_points",
        "integer",
        "most points a vision/points cloud may have (refused before it is read)",
        "",
        1,
        10_000_000,
        read_only=False,
    ),
    ParameterSpec(
        "log_scope",
        "string",
        "which /diagnostics statuses become Foxglove logs: this node's namespace's " "or all",
        choices=("namespace", "all"),
        read_only=False,
    ),
)
DEFAULTS = {
    "host": "127.0.0.1",
    "port": 8765,
    "rate": 30.0,
    "max_points": 1_000_000,
    "log_scope": "namespace",
}

#: The backbones computed from a configuration: scene name -> topic.
CONFIGURATION_BACKBONES = {
    "commanded": PREDICTED_CONFIGURATION,
    "estimated": CONFIGURATION_ESTIMATE,
}
#: The backbones drawn from a Path: scene name -> topic.
PATH_BACKBONES = {"measured": SHAPE_PATH, "true": SIM_TRUE_SHAPE}


def loopback(host: str) -> bool:
    """Whether ``host`` names this machine only (127.0.0.0/8, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # a host name: it may resolve anywhere
        return False


class FoxgloveViewNode(Node):
    """The live Foxglove view of one catheter (docs/architecture.md §4 topics in, Foxglove schemas
    out)."""

    def __init__(self, **kwargs) -> None:
        # kwargs go to Node (context, namespace, parameter_overrides): tests run nodes in-process
        super().__init__(FOXGLOVE_VIEW, **kwargs)
        self.model = declare_catheter(self)
        self.settings, _ = declare_parameters(self, SCHEMA, DEFAULTS)
        self.names = list(self.model.tendon_names)
        self.radius = self.model.parameters.outer_radius
        self.diagnostics = Diagnostics(self)
        try:
            self.view = FoxgloveView(
                self.settings["host"],
                self.settings["port"],
                self.get_fully_qualified_name(),
                self.names,
            )
        except OSError as exc:
            raise ParameterError(
                f"host/port: {exc}; expected an address of this machine and a free port "
                f"(port 0: any)"
            ) from None
        self.get_logger().info(
            f"Foxglove view at {self.view.url} (open it in Foxglove: Open connection, "
            f"Foxglove WebSocket)"
        )
        if not loopback(self.settings["host"]):
            # the server has no authentication: anyone who reaches the address sees the instrument
            self.get_logger().warning(
                f"host {self.settings['host']!r} is not a loopback address: the view is "
                f"reachable from the network, without authentication"
            )
        # the newest good input of each kind; a refused message leaves it as it was (last good
        # scene)
        self.pending: dict[
            str, tuple[np.ndarray, int]
        ] = {}  # configuration not yet turned into a backbone
        self.backbones: dict[
            str, tuple[np.ndarray, int, dict]
        ] = {}  # name -> (points, stamp [ns], metadata)
        self.frames: dict[str, str] = {}
        self.cloud = None  # (xyz, marker, frame_id, stamp [ns]), new since the last tick or None
        self.bands = None  # (centres, frame_id, stamp [ns])
        self.goal = None  # (position, tangent, stamp [ns])
        self.tendons: dict[bool, tuple[dict, int] | None] = {
            False: None,
            True: None,
        }  # measured? -> new message
        self.received = {t.name: 0 for t in self._topics()}
        self.refused = {t.name: 0 for t in self._topics()}
        self.bad: set[str] = set()  # topics whose newest message was refused
        self.sent = {"scenes": 0, "clouds": 0, "tendon_messages": 0, "logs": 0}
        handlers = (
            (PREDICTED_CONFIGURATION, self.on_configuration),
            (CONFIGURATION_ESTIMATE, self.on_configuration),
            (SHAPE_PATH, self.on_path),
            (SIM_TRUE_SHAPE, self.on_path),
            (VISION_POINTS, self.on_points),
            (TIP_GOAL, self.on_goal),
            (TENDON_COMMAND, self.on_tendons),
            (TENDON_STATES, self.on_tendons),
            (DIAGNOSTICS, self.on_diagnostics),
        )
        for topic, handler in handlers:
            callback = guarded(self, self.diagnostics, topic.name)(
                lambda msg, t=topic, h=handler: h(t, msg)
            )
            self.create_subscription(topic.type, topic.name, callback, topic.qos)
        guard_parameter_changes(self, self.diagnostics, self.on_parameters)
        self.timer = self._scene_timer(self.settings["rate"])
        self._report()

    @staticmethod
    def _topics():
        return (
            PREDICTED_CONFIGURATION,
            CONFIGURATION_ESTIMATE,
            SHAPE_PATH,
            SIM_TRUE_SHAPE,
            VISION_POINTS,
            TIP_GOAL,
            TENDON_COMMAND,
            TENDON_STATES,
            DIAGNOSTICS,
        )

    # ------------------------------------------------------------------ inputs
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _refuse(self, topic: str, exc: Exception) -> None:
        """A message that cannot be shown: logged (throttled), counted, reported; the last good one
        stays."""
        self.refused[topic] += 1
        self.bad.add(topic)
        self.get_logger().warning(
            f"{topic} refused, last good view kept: {exc}", throttle_duration_sec=1.0
        )
        self._report(f"{topic} refused ({exc}); last good view kept")

    def _accepted(self, topic: str) -> None:
        self.received[topic] += 1
        if topic in self.bad:
            self.bad.discard(topic)
            self._report()

    def on_configuration(self, topic, msg) -> None:
        try:
            q = configuration_from_message(msg, self.model.n_sections, topic.name)
        except ValueError as exc:
            return self._refuse(topic.name, exc)
        # the backbone is computed at the scene's rate, not the estimator's (and refused there if
        # it cannot be)
        name = next(n for n, t in CONFIGURATION_BACKBONES.items() if t is topic)
        self.pending[name] = (
            q,
            self._now_ns(),
        )  # Float64MultiArray has no stamp: the time it arrived
        self._accepted(topic.name)

    def on_path(self, topic, msg) -> None:
        try:
            points, _ = path_from_message(msg, topic.name)
        except ValueError as exc:
            return self._refuse(topic.name, exc)
        name = next(n for n, t in PATH_BACKBONES.items() if t is topic)
        self.backbones[name] = (
            points,
            stamp_nanoseconds(msg.header.stamp),
            {"source": topic.name},
        )
        self.frames[name] = msg.header.frame_id or BASE_FRAME
        self._accepted(topic.name)

    def on_points(self, topic, msg) -> None:
        try:
            xyz, marker = points_from_message(msg, max_points=self.settings["max_points"])
            if not (np.isfinite(xyz).all() and np.isfinite(marker).all()):
                raise ValueError(
                    f"{topic.name}: non-finite x, y, z or marker; expected finite values"
                )
        except ValueError as exc:
            return self._refuse(topic.name, exc)
        self.cloud = (
            xyz,
            marker,
            msg.header.frame_id or BASE_FRAME,
            stamp_nanoseconds(msg.header.stamp),
        )
        self._accepted(topic.name)

    def on_goal(self, topic, msg) -> None:
        try:
            position, tangent = tip_from_pose(msg, topic.name, BASE_FRAME)
        except ValueError as exc:
            return self._refuse(topic.name, exc)
        self.goal = (position, tangent, stamp_nanoseconds(msg.header.stamp) or self._now_ns())
        self._accepted(topic.name)

    def on_tendons(self, topic, msg) -> None:
        measured = topic is TENDON_STATES
        try:
            values = tendon_values(msg, self.names, topic.name, velocity=measured)
        except ValueError as exc:
            return self._refuse(topic.name, exc)
        self.tendons[measured] = (values, stamp_nanoseconds(msg.header.stamp) or self._now_ns())
        self._accepted(topic.name)

    def on_diagnostics(self, topic, msg) -> None:
        self.received[topic.name] += 1
        namespace = self.get_namespace().strip("/")
        prefix = f"{namespace}/" if namespace and self.settings["log_scope"] == "namespace" else ""
        self.sent["logs"] += self.view.publish_logs(log_messages(msg, prefix), self._now_ns())

    # ------------------------------------------------------------------ output
    def on_timer(self) -> None:
        now = self._now_ns()
        for name, (q, stamp) in list(self.pending.items()):
            del self.pending[name]
            topic = CONFIGURATION_BACKBONES[name].name
            try:
                shape = backbone(self.model, q)
            except ValueError as exc:  # e.g. an axial strain >= 1: no backbone to draw
                self._refuse(topic, exc)
                continue
            self.backbones[name] = (
                shape.points,
                stamp,
                {"source": topic, "configuration": configuration_text(q)},
            )
            self.frames[name] = BASE_FRAME
        if self.cloud is not None:
            xyz, marker, frame_id, stamp = self.cloud
            self.cloud = None
            self.bands = (band_centres(xyz, marker, self.model.n_sections), frame_id, stamp)
            self.sent["clouds"] += self.view.publish_points(
                point_cloud(xyz, marker, frame_id, stamp), now
            )
        for measured, update in self.tendons.items():
            if update is not None:
                self.tendons[measured] = None
                self.sent["tendon_messages"] += self.view.publish_tendons(
                    measured, tendon_message(*update), now
                )
        if self.view.publish_scene(self._entities(), now):
            self.sent["scenes"] += 1

    def _entities(self) -> list:
        entities = [
            backbone_entity(name, points, self.frames[name], stamp, self.radius, metadata)
            for name, (points, stamp, metadata) in sorted(self.backbones.items())
        ]
        if self.bands is not None and len(self.bands[0]):
            centres, frame_id, stamp = self.bands
            entities.append(bands_entity(centres, 3.0 * self.radius, frame_id, stamp))
        if self.goal is not None:
            position, tangent, stamp = self.goal
            entities.append(goal_entity(position, tangent, 2.0 * self.radius, BASE_FRAME, stamp))
        return entities

    def _report(self, message: str | None = None) -> None:
        level = "WARN" if self.bad else "OK"
        if message is None:
            message = (
                f"refused the newest message of {', '.join(sorted(self.bad))}; last good view kept"
                if self.bad
                else f"serving {self.view.url}"
            )
        values = {
            "url": self.view.url,
            "subscriptions": self.view.subscriptions.total(),
            **self.sent,
            **{f"received.{t}": n for t, n in self.received.items()},
            **{f"refused.{t}": n for t, n in self.refused.items()},
        }
        self.diagnostics.set(level, message, values)

    def _scene_timer(self, rate: float):
        def tick():
            self.on_timer()
            self._report(
                self.diagnostics.message
            )  # the counts change every tick, the level only on refusals

        return self.create_timer(1.0 / rate, guarded(self, self.diagnostics, "scene timer")(tick))

    def on_parameters(self, parameters):
        # types, ranges and choices are the descriptors' (ROS refuses those before this runs)
        values = changed_values(parameters)
        if "rate" in values:
            # the new timer first: if it cannot be made, the old one still runs
            timer = self._scene_timer(values["rate"])
            self.destroy_timer(self.timer)
            self.timer = timer
        self.settings.update({k: v for k, v in values.items() if k in self.settings})
        return ACCEPT

    def destroy_node(self) -> None:
        view = getattr(self, "view", None)
        if view is not None:
            view.close()
            self.view = None
        super().destroy_node()


def main(args=None) -> int:
    return run(FoxgloveViewNode, FOXGLOVE_VIEW, args)


if __name__ == "__main__":
    raise SystemExit(main())
