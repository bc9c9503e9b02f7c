"""Glue to Foxglove (``foxglove-sdk``): the suite's messages and arrays as Foxglove schemas, and
the WebSocket server.

The live view (``foxglove_view``) shows the catheter in the
Foxglove app through the SDK's WebSocket server (the Foxglove WebSocket
protocol, subprotocol ``foxglove.sdk.v1``). Its channels:

======================  =========================  ==========
================================================ channel                 schema
encoding    content
======================  =========================  ==========
================================================ ``/scene``              ``foxglove.SceneUpdate``
protobuf    backbones (commanded, estimated, measured, true)
                                                               as line strips, the marker bands as
                                                               spheres, the tip goal as a sphere
                                                               and an arrow along its
                                                               tangent; frame ``catheter_base`` [m]
``/vision/points`` ``foxglove.PointCloud`` protobuf the camera's cloud: ``x, y, z, marker``
(float32) ``/tendons/command`` JSON schema json per tendon ``position`` [m], ``tension`` [N]
``/tendons/measured`` JSON schema json per tendon ``position`` [m], ``velocity`` [m/s],
                                                               ``tension`` [N]
``/diagnostics``        ``foxglove.Log``           protobuf    one Log per ``/diagnostics`` status
(level mapped) ======================  =========================  ==========
================================================

The tendon channels carry one object per update with a field per tendon, so
that Foxglove's Plot panel addresses ``/tendons/measured.tendon_0.position``.
Each backbone entity carries, as metadata, the ROS topic it was drawn from
and (for those computed from a configuration with
:func:`catheter_control.model.backbone`) the configuration itself, in
full precision (JSON): hovering it in Foxglove shows the q it draws, and a
test can recompute its tip. No ROS spin here: the node (``nodes/foxglove_view.py``)
feeds :class:`FoxgloveView` the converted values.
"""

from __future__ import annotations

import json
import threading
from typing import Mapping, Sequence

import foxglove
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from foxglove.channels import LogChannel, PointCloudChannel, SceneUpdateChannel
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    KeyValuePair,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    PackedElementField,
    PackedElementFieldNumericType,
    Point3,
    PointCloud,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState

from catheter_control.ros.conversions import displacements_from_joint_state, tangent_frame

#: Foxglove channel (topic) names. Not ROS topics: one server per view, so they carry no namespace.
SCENE_CHANNEL = "/scene"
POINTS_CHANNEL = "/vision/points"
TENDON_COMMAND_CHANNEL = "/tendons/command"
TENDON_MEASURED_CHANNEL = "/tendons/measured"
LOG_CHANNEL = "/diagnostics"
CHANNELS = (
    SCENE_CHANNEL,
    POINTS_CHANNEL,
    TENDON_COMMAND_CHANNEL,
    TENDON_MEASURED_CHANNEL,
    LOG_CHANNEL,
)

#: The backbones of the scene, in drawing order, with their colours (RGBA): distinct hues a
#: colour-blind viewer tells apart (Okabe-Ito: blue, orange, bluish green, grey for the ground
#: truth).
BACKBONES = ("commanded", "estimated", "measured", "true")
BACKBONE_COLOURS = {
    "commanded": (0.0, 0.45, 0.70, 1.0),
    "estimated": (0.90, 0.62, 0.0, 1.0),
    "measured": (0.0, 0.62, 0.45, 1.0),
    "true": (0.6, 0.6, 0.6, 0.8),
}
BAND_COLOUR = (0.94, 0.89, 0.26, 1.0)
GOAL_COLOUR = (0.84, 0.37, 0.0, 1.0)
#: Scene entity ids: ``backbone/<name>``, ``bands``, ``tip_goal``.
BACKBONE_ID = "backbone/{}"
BANDS_ID = "bands"
GOAL_ID = "tip_goal"

#: Foxglove log level of each DiagnosticStatus level (STALE: a warning, the input behind it went
#: quiet). (Keyed by the level's number: rclpy gives a ``byte`` field as a one-byte ``bytes``.)
LOG_LEVELS = {
    DiagnosticStatus.OK[0]: LogLevel.Info,
    DiagnosticStatus.WARN[0]: LogLevel.Warning,
    DiagnosticStatus.ERROR[0]: LogLevel.Error,
    DiagnosticStatus.STALE[0]: LogLevel.Warning,
}
#: WebSocket subprotocol of the SDK's server (the Foxglove WebSocket protocol).
SUBPROTOCOL = "foxglove.sdk.v1"

_X_TO_Y = Rotation.from_rotvec(
    [0.0, 0.0, np.pi / 2]
)  # turns +x onto +y: an arrow (along +x) onto a pose's y


def timestamp(nanoseconds: int) -> Timestamp:
    """A Foxglove Timestamp of ``nanoseconds`` since the epoch (ROS time)."""
    sec, nsec = divmod(int(nanoseconds), 1_000_000_000)
    return Timestamp(sec, nsec)


def stamp_nanoseconds(stamp) -> int:
    """``builtin_interfaces/Time`` as nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def colour(rgba: Sequence[float]) -> Color:
    r, g, b, a = (float(v) for v in rgba)
    return Color(r=r, g=g, b=b, a=a)


def _pose(position: np.ndarray, rotation: Rotation | None = None) -> Pose:
    x, y, z, w = (
        (0.0, 0.0, 0.0, 1.0) if rotation is None else (float(v) for v in rotation.as_quat())
    )
    return Pose(
        position=Vector3(x=float(position[0]), y=float(position[1]), z=float(position[2])),
        orientation=Quaternion(x=x, y=y, z=z, w=w),
    )


def backbone_entity(
    name: str,
    points: np.ndarray,
    frame_id: str,
    stamp_ns: int,
    thickness: float,
    metadata: Mapping[str, str],
) -> SceneEntity:
    """One backbone as a line strip entity ``backbone/<name>``.

    Parameters
    ----------
    name : str
        One of :data:`BACKBONES` (its colour).
    points : ndarray, shape (N, 3)
        Backbone points, proximal to distal, in ``frame_id`` [m]; sent as doubles, unchanged.
    frame_id : str
        Their frame (``catheter_base``).
    stamp_ns : int
        Time of the source message [ns].
    thickness : float
        Line width [m] (in the scene, not in pixels).
    metadata : mapping
        Key-values shown with the entity (source topic, configuration).
    """
    line = LinePrimitive(
        type=LinePrimitiveLineType.LineStrip,
        pose=_pose(np.zeros(3)),
        thickness=float(thickness),
        scale_invariant=False,
        points=[Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in points],
        color=colour(BACKBONE_COLOURS[name]),
    )
    return SceneEntity(
        timestamp=timestamp(stamp_ns),
        frame_id=frame_id,
        id=BACKBONE_ID.format(name),
        metadata=[KeyValuePair(key=k, value=v) for k, v in metadata.items()],
        lines=[line],
    )


def band_centres(xyz: np.ndarray, marker: np.ndarray, n_sections: int) -> np.ndarray:
    """The centre [m] of each marker band seen in a cloud (mean of its points; marker i+1 = band at
    section i's end).

    Returns
    -------
    ndarray, shape (k, 3)
        One row per band with at least one point, proximal to distal.
    """
    centres = [
        xyz[marker == i + 1].mean(axis=0) for i in range(n_sections) if np.any(marker == i + 1)
    ]
    return np.array(centres).reshape(-1, 3)


def bands_entity(
    centres: np.ndarray, diameter: float, frame_id: str, stamp_ns: int
) -> SceneEntity:
    """The marker bands as spheres of ``diameter`` [m] at ``centres`` (k, 3) [m]."""
    size = Vector3(x=float(diameter), y=float(diameter), z=float(diameter))
    spheres = [
        SpherePrimitive(pose=_pose(c), size=size, color=colour(BAND_COLOUR)) for c in centres
    ]
    return SceneEntity(
        timestamp=timestamp(stamp_ns), frame_id=frame_id, id=BANDS_ID, spheres=spheres
    )


def goal_entity(
    position: np.ndarray, tangent: np.ndarray, size: float, frame_id: str, stamp_ns: int
) -> SceneEntity:
    """The tip goal: a sphere of diameter ``size`` [m] at ``position`` [m], an arrow of 5 ``size``
    along ``tangent``."""
    t = np.asarray(tangent, dtype=float)
    t = t / np.linalg.norm(t)
    # +x onto +y, then the suite's frame of the tangent (y column = tangent): the arrow points
    # along it
    y_to_t = Rotation.from_matrix(tangent_frame(t))
    arrow = ArrowPrimitive(
        pose=_pose(position, y_to_t * _X_TO_Y),
        shaft_length=4.0 * size,
        shaft_diameter=0.3 * size,
        head_length=size,
        head_diameter=0.6 * size,
        color=colour(GOAL_COLOUR),
    )
    sphere = SpherePrimitive(
        pose=_pose(position),
        size=Vector3(x=float(size), y=float(size), z=float(size)),
        color=colour(GOAL_COLOUR),
    )
    return SceneEntity(
        timestamp=timestamp(stamp_ns),
        frame_id=frame_id,
        id=GOAL_ID,
        arrows=[arrow],
        spheres=[sphere],
    )


#: PointCloud layout of ``/vision/points``: x, y, z, marker as little-endian float32, 16 bytes a
#: point.
_CLOUD_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("marker", "<f4")])


def point_cloud(xyz: np.ndarray, marker: np.ndarray, frame_id: str, stamp_ns: int) -> PointCloud:
    """A cloud (``xyz`` (N, 3) [m], ``marker`` (N,)) as a Foxglove PointCloud with fields x, y, z,
    marker (float32)."""
    cloud = np.empty(len(xyz), dtype=_CLOUD_DTYPE)
    cloud["x"], cloud["y"], cloud["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    cloud["marker"] = marker
    fields = [
        PackedElementField(
            name=name,
            offset=_CLOUD_DTYPE.fields[name][1],
            type=PackedElementFieldNumericType.Float32,
        )
        for name in _CLOUD_DTYPE.names
    ]
    return PointCloud(
        timestamp=timestamp(stamp_ns),
        frame_id=frame_id,
        pose=_pose(np.zeros(3)),
        point_stride=_CLOUD_DTYPE.itemsize,
        fields=fields,
        data=cloud.tobytes(),
    )


def tendon_values(
    msg: JointState, names: Sequence[str], topic: str, velocity: bool = False
) -> dict[str, dict]:
    """``{tendon: {"position" [m], "tension" [N] (and "velocity" [m/s])}}`` of a JointState, in
    ``names`` order.

    ``effort`` (tension) and ``velocity`` may be empty (unknown: the key is left
    out, a plot shows a gap); otherwise one finite value per name.

    Raises
    ------
    ValueError
        Naming ``topic``: a missing or duplicated tendon, a position count other than the names',
        an ``effort``/``velocity`` of another length, a non-finite value.
    """
    position = displacements_from_joint_state(msg, names, topic)
    index = {n: i for i, n in enumerate(msg.name)}
    optional = {"tension": msg.effort}
    if velocity:
        optional["velocity"] = msg.velocity
    values = {n: {"position": float(p)} for n, p in zip(names, position)}
    for key, array in optional.items():
        if len(array) == 0:
            continue
        field = "effort" if key == "tension" else key
        if len(array) != len(msg.name):
            raise ValueError(
                f"{topic}: {field}: {len(msg.name)} names but {len(array)} values; "
                "expected one per "
                f"name or none"
            )
        picked = np.array([array[index[n]] for n in names], dtype=float)
        if not np.isfinite(picked).all():
            raise ValueError(
                f"{topic}: {field} non-finite: expected finite values, got {picked.tolist()}"
            )
        for n, v in zip(names, picked):
            values[n][key] = float(v)
    return values


def tendon_schema(title: str, names: Sequence[str], velocity: bool = False) -> dict:
    """The JSON schema of a tendon channel: ``timestamp`` and one object per tendon (position,
    tension[, velocity])."""
    quantity = {"position": "displacement [m], positive = pulled", "tension": "tension [N]"}
    if velocity:
        quantity["velocity"] = "velocity [m/s]"
    tendon = {
        "type": "object",
        "properties": {k: {"type": "number", "description": d} for k, d in quantity.items()},
        "required": ["position"],
    }
    stamp = {
        "type": "object",
        "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
    }
    return {
        "type": "object",
        "title": title,
        "properties": {"timestamp": stamp, **{n: tendon for n in names}},
        "required": ["timestamp", *names],
    }


def tendon_message(values: Mapping[str, Mapping[str, float]], stamp_ns: int) -> dict:
    """A tendon channel's message: ``{"timestamp": {"sec", "nsec"}, "<tendon>": {...}, ...}``."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return {"timestamp": {"sec": sec, "nsec": nsec}, **{n: dict(v) for n, v in values.items()}}


def log_messages(msg: DiagnosticArray, prefix: str = "") -> list[Log]:
    """One Foxglove Log per status of ``msg`` whose name starts with ``prefix`` ("" for all).

    The level is mapped by :data:`LOG_LEVELS`, ``name`` is the status's name
    (``<namespace>/<node>``), the message is the status's message followed by its
    key-values; the stamp is the array's header stamp.
    """
    stamp = timestamp(stamp_nanoseconds(msg.header.stamp))
    logs = []
    for status in msg.status:
        if not status.name.startswith(prefix):
            continue
        values = ", ".join(f"{kv.key}={kv.value}" for kv in status.values)
        text = f"{status.message} [{values}]" if values else status.message
        number = (
            status.level[0] if isinstance(status.level, (bytes, bytearray)) else int(status.level)
        )
        level = LOG_LEVELS.get(number, LogLevel.Unknown)
        logs.append(Log(timestamp=stamp, level=level, message=text, name=status.name))
    return logs


def configuration_text(configuration: np.ndarray) -> str:
    """``q`` as JSON (Python's shortest round-trip float repr: the exact doubles)."""
    return json.dumps([float(v) for v in configuration])


class _Subscriptions:
    """A ``ServerListener``: counts the clients' subscriptions per channel (called from the
    server's threads)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.by_topic: dict[str, int] = {}

    def on_subscribe(self, client, channel) -> None:
        with self._lock:
            self.by_topic[channel.topic] = self.by_topic.get(channel.topic, 0) + 1

    def on_unsubscribe(self, client, channel) -> None:
        with self._lock:
            self.by_topic[channel.topic] = max(0, self.by_topic.get(channel.topic, 0) - 1)

    def total(self) -> int:
        with self._lock:
            return sum(self.by_topic.values())


class FoxgloveView:
    """The Foxglove WebSocket server of one view and its channels (:data:`CHANNELS`).

    Each view has its own ``foxglove.Context``, so that several views (two
    catheters, or tests) in one process keep their channels apart.

    Parameters
    ----------
    host : str
        Address to bind (``127.0.0.1``: loopback only).
    port : int
        TCP port; 0 picks a free one (:attr:`port` says which).
    name : str
        Server name shown by Foxglove (the node's full name).
    tendon_names : sequence of str
        The tendons (the fields of the tendon channels).

    Raises
    ------
    OSError
        The server could not listen on ``host:port`` (address in use, unknown host).
    """

    def __init__(self, host: str, port: int, name: str, tendon_names: Sequence[str]) -> None:
        self.context = foxglove.Context()
        self.subscriptions = _Subscriptions()
        try:
            self.server = foxglove.start_server(
                name=name,
                host=host,
                port=int(port),
                context=self.context,
                server_listener=self.subscriptions,
            )
        except Exception as exc:  # the SDK raises RuntimeError for a bind failure
            raise OSError(f"could not listen on ws://{host}:{port}: {exc}") from exc
        self.host = host
        self.scene = SceneUpdateChannel(SCENE_CHANNEL, context=self.context)
        self.points = PointCloudChannel(POINTS_CHANNEL, context=self.context)
        self.log = LogChannel(LOG_CHANNEL, context=self.context)
        self.tendon_command = foxglove.Channel(
            TENDON_COMMAND_CHANNEL,
            schema=tendon_schema("catheter_control.TendonCommand", tendon_names),
            context=self.context,
        )
        self.tendon_measured = foxglove.Channel(
            TENDON_MEASURED_CHANNEL,
            schema=tendon_schema("catheter_control.TendonStates", tendon_names, True),
            context=self.context,
        )

    @property
    def port(self) -> int:
        """The port the server listens on."""
        return self.server.port

    @property
    def url(self) -> str:
        """``ws://host:port``: what to open in Foxglove."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def publish_scene(self, entities: Sequence[SceneEntity], log_time_ns: int) -> bool:
        """Send one SceneUpdate of ``entities`` (same id: replaces the previous); False if no
        client listens."""
        if not self.scene.has_sinks():
            return False
        self.scene.log(SceneUpdate(entities=list(entities)), log_time=int(log_time_ns))
        return True

    def publish_points(self, cloud: PointCloud, log_time_ns: int) -> bool:
        if not self.points.has_sinks():
            return False
        self.points.log(cloud, log_time=int(log_time_ns))
        return True

    def publish_tendons(self, measured: bool, message: dict, log_time_ns: int) -> bool:
        """Send a tendon message (:func:`tendon_message`) on the command (or ``measured``)
        channel."""
        channel = self.tendon_measured if measured else self.tendon_command
        if not channel.has_sinks():
            return False
        channel.log(message, log_time=int(log_time_ns))
        return True

    def publish_logs(self, logs: Sequence[Log], log_time_ns: int) -> int:
        """Send each Log; the number sent (0 if no client listens)."""
        if not self.log.has_sinks():
            return 0
        for entry in logs:
            self.log.log(entry, log_time=int(log_time_ns))
        return len(logs)

    def close(self) -> None:
        """Stop the server (clients are disconnected) and close the channels."""
        for channel in (
            self.scene,
            self.points,
            self.log,
            self.tendon_command,
            self.tendon_measured,
        ):
            channel.close()
        self.server.stop()
